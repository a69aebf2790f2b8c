"""Benchmark of the learned tubes (issue 6; thesis Tables 5.2, 5.3, 5.6, 5.7, 6.1), JSON out. Every number is measured in this run.

    python tools/bench/learning.py --json OUT.json [--quick] [--model MODEL.npz|MODEL.pt] [--dd-model MODEL.npz|MODEL.pt]
                                   [--baseline-epochs N] [--baseline-seeds N] [--baseline-train N] [--baseline-val N]
                                   [--baseline-hidden N] [--baseline-head N] [--baseline-lr-decay F] [--baseline-device DEV]
                                   [--seeds N] [--skip-baselines] [--skip-window]

Times are process CPU time (every timed path runs on one thread; wall clock also counts whatever else the machine
runs), medians of repeated rounds. Keys:
- ``dataset_8000_s``: wall time of the generation + annotation of 8000 training trajectories (§5.2.3) on a Dask
  LocalCluster of one worker per core (cluster start excluded), and ``dataset_8000_worker_cpu_s``, the CPU time the
  workers spent (``--quick``: 1000).
- ``gru_test_mae_rq_m`` / ``_u`` / ``_ru``: eq. 5.2 of the model (default: the shipped one; ``model_network``: its
  kind, hidden size and head width) on a fresh test set of 1000 trajectories (d_l = 2 s; ``--quick``: 200), seed
  777 (not the card's).
- ``baselines``: GRU, LSTM, RNN and MLP trained here with an equal budget — the same data (``--baseline-train`` /
  ``--baseline-val`` trajectories, default 2000 / 500; quick 256 / 64), hidden ``--baseline-hidden`` (default 64;
  head ``--baseline-head``, default the hidden size), batch 128, TBPTT 60, the lr of §5.3.2 (cosine decay to
  ``--baseline-lr-decay`` × lr, default 1: constant as the thesis) and the same number of epochs
  (``--baseline-epochs``, default 12; quick 15), best-validation weights — each kind once per training seed
  (``--baseline-seeds``, default 3: seeds 0, 1, 2; quick 1), on ``--baseline-device`` (default cpu), and their val
  and test MAEs (per seed, mean, sample std); ``ordering`` / ``ordering_val``: the kinds by mean test / val
  MAE_{r_q}; ``ordering_ok``: GRU ≤ LSTM < RNN < MLP in mean test MAE_{r_q} (Table 5.2);
  ``gru_minus_lstm_test_mae_rq_m``: the mean difference with its standard error over the seeds (``_se``; null for
  one seed), to tell an ordering from training noise. The shipped model's recipe, for a converged comparison:
  ``--baseline-train 8000 --baseline-val 2000 --baseline-epochs 70 --baseline-head 32 --baseline-lr-decay 0.05``
  (20–30 CPU-minutes per recurrent model); the thesis's: ``--baseline-train 8000 --baseline-val 2000
  --baseline-hidden 512 --baseline-epochs 200 --baseline-device cuda`` (≈ 560 CPU-s per epoch and model at hidden
  512 here: a GPU job).
- ``infer_ms``: single-trajectory inference CPU time of the shipped GRU (NumPy/numba engine, the default, and
  ``_torch``) and of the trained baselines for 100, 200 and 300 states, beside the exact engine (``exact_*``, Euler,
  tubes from S₀) and scipy ``solve_ivp`` RK45 (dopri5, the same augmented ODE); ``gru_100_cpu_ms``,
  ``exact_100_ms``; ``gru_100_batched_ms_per_traj`` (B = 512) beside the torch engine and
  ``exact_100_batched_ms_per_traj``; ``gru_100_batched_forward_ms_per_traj``: the network alone (scaled inputs in;
  the batched keys are medians of 5 calls).
- ``dd_*``: the shipped diff-drive GRU on fresh val (v_magn 1.0) and test (1.1) sets, and its inference times beside
  the exact engine and dopri5 (Tables 5.6, 5.7).
- ``window_deep_sarrt_time_s`` / ``_cpu_s`` and ``window_sarrt_time_s`` / ``_cpu_s``: median planning time on
  missions/window.toml over the seeds (same iteration budget and cap; DeepSARRT gets the loaded model), with
  ``*_solved``, the DeepSARRT input-filter share, its exact path checks and rejections, and ``*_exact_pass_rate``
  (share of the returned plans whose exact tubes pass); ``window_deep_sarrt_alg62_*`` is DeepSARRT with the thesis's
  checks only (no inflation, no exact verification), for the pass rate without our safeguards; ``*_ompl``: the
  same planners without goal connection (the thesis's OMPL trees, ``--seeds-ompl`` seeds).
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path[0] = str(ROOT)  # the repository's packages, not an installed flightsamp
from flightsamp.learning.dataset import TRAINING_INTEGRATOR, DatasetConfig, generate_split, local_client  # noqa: E402
from tools.bench._report import write_json  # noqa: E402


def median_ms(fn, repeat: int, number: int) -> tuple[float, float]:
    """Median and spread over ``repeat`` rounds of the process CPU time per call, ms (every timed path is one thread)."""
    fn()
    s = []
    for _ in range(repeat):
        t0 = time.process_time()
        for _ in range(number):
            fn()
        s.append((time.process_time() - t0) / number * 1e3)
    return statistics.median(s), (statistics.pstdev(s) if len(s) > 1 else 0.0)


def solve_ivp_ms(cl, traj, repeat: int) -> float:
    from scipy.integrate import solve_ivp

    f, y0 = cl.augmented_ode(traj)
    return median_ms(lambda: solve_ivp(f, (0, traj.duration_s), y0, method="RK45", rtol=1e-6, t_eval=traj.time_s), repeat, 1)[0]


def worker_cpu_s(client) -> float:
    """Process CPU time summed over the Dask workers, s."""
    return float(sum(client.run(time.process_time).values()))


def inference_table(prefix: str, cl, desired, models: dict, rep: int, num: int, dopri_repeat: int, layout=None) -> dict:
    """Single-trajectory times for 100/200/300 states: exact engine, each model, scipy RK45 (Tables 5.3, 5.7)."""
    from flightsamp.layout import QUADROTOR_DESIRED
    from flightsamp.trajectory import DesiredTrajectory

    infer = {}
    for n in (100, 200, 300):
        traj = DesiredTrajectory(desired[:n].astype(np.float64), 0.05, layout or QUADROTOR_DESIRED)
        S0 = cl.initial_conditions(traj)
        infer[f"{prefix}exact_{n}"] = median_ms(lambda traj=traj, S0=S0: cl.tubes(traj, S0), rep, num)
        for name, bk in models.items():
            infer[f"{prefix}{name}_{n}"] = median_ms(lambda bk=bk, traj=traj: bk.predict(traj), rep, num)
        infer[f"{prefix}dopri5_{n}"] = (solve_ivp_ms(cl, traj, dopri_repeat), 0.0)
    return infer


def window(out: dict, a, model) -> None:
    """DeepSARRT beside SARRT on missions/window.toml: the same seeds, iteration budget and cap (keys in the docstring).

    DeepSARRT gets the loaded model (``model``), so its times exclude loading the checkpoint (≈ 0.1 s)."""
    from flightsamp.planning.base import Problem, StopCondition
    from flightsamp.planning.registry import planner_class
    from flightsamp.worlds import load_mission

    seeds = list(range(a.seeds or (2 if a.quick else 5)))
    max_it, cap = (20000, 60.0) if a.quick else (40000, 60.0)
    with Problem.from_mission(load_mission(ROOT / "missions/window.toml"), integrator=TRAINING_INTEGRATOR) as p:
        planner_class("sarrt")(p).solve(np.random.default_rng(0), StopCondition(5, None))
        runs = [("deep_sarrt", "deep_sarrt", {"model": model}, seeds),
                ("deep_sarrt_alg62", "deep_sarrt", {"model": model, "inflate": False, "verify": False}, seeds),  # the thesis's checks only
                ("sarrt", "sarrt", {}, seeds)]
        n_og = a.seeds_ompl if a.seeds_ompl is not None else (0 if a.quick else 5)
        og = list(range(n_og))
        if og:  # the same without goal connection: the thesis's OMPL trees (where the unverified plan failed before)
            runs += [("deep_sarrt_ompl", "deep_sarrt", {"model": model, "goal_connection": False}, og),
                     ("deep_sarrt_alg62_ompl", "deep_sarrt", {"model": model, "inflate": False, "verify": False,
                                                              "goal_connection": False}, og),
                     ("sarrt_ompl", "sarrt", {"goal_connection": False}, og)]
        for name, planner, kw, seeds_run in runs:
            times, cpus, solved, extra, robust = [], [], 0, [], []
            for s in seeds_run:
                c0 = time.process_time()
                r = planner_class(planner)(p, **kw).solve(np.random.default_rng(s), StopCondition(max_it, cap))
                if r.solved:
                    solved += 1
                    times.append(r.stats.wall_time_s)
                    cpus.append(time.process_time() - c0)
                    robust.append(bool(r.robust))
                extra.append(r.stats.extra)
            out[f"window_{name}_time_s"] = statistics.median(times) if times else None
            out[f"window_{name}_cpu_s"] = statistics.median(cpus) if cpus else None
            out[f"window_{name}_times_s"] = times
            out[f"window_{name}_solved"] = f"{solved}/{len(seeds_run)}"
            out[f"window_{name}_cpu_s_per_seed"] = cpus
            out[f"window_{name}_exact_robust"] = robust
            out[f"window_{name}_exact_pass_rate"] = (sum(robust) / len(robust)) if robust else None
            if name.startswith("deep_sarrt"):
                pred = sum(x.get("predictions", 0) for x in extra)
                out[f"window_{name}_input_filter_share"] = sum(x.get("input_rejections", 0) for x in extra) / max(pred, 1)
                out[f"window_{name}_exact_path_checks"] = [x.get("exact_path_checks", 0) for x in extra]
                out[f"window_{name}_exact_path_rejections"] = [x.get("exact_path_rejections", 0) for x in extra]
    out["window_budget"] = {"max_iterations": max_it, "time_cap_s": cap, "seeds": len(seeds), "seeds_ompl": n_og}


def baselines(a, tr, va, test, nets: dict, train, TrainConfig, LearnedTubeBackend) -> dict:
    """Table 5.2 at an equal budget: every kind trained once per seed on the same data (keys in the docstring).
    ``nets`` receives each kind's seed-0 backend (for the inference table)."""
    epochs = a.baseline_epochs or (15 if a.quick else 12)
    seeds = list(range(max(1, a.baseline_seeds or (1 if a.quick else 3))))
    base = {}
    for kind in ("gru", "lstm", "rnn", "mlp"):
        runs = []
        for seed in seeds:
            ck = train(tr, va, TrainConfig(kind=kind, hidden=a.baseline_hidden, head=a.baseline_head, epochs=epochs, tbptt=60,
                                           seed=seed, lr_decay_final=a.baseline_lr_decay, device=a.baseline_device))
            bk = LearnedTubeBackend(ck)
            mt, mv = bk.evaluate(test), bk.evaluate(va)
            runs.append({"seed": seed, "test_mae_rq_m": mt["mae_rq_m"], "test_mae_u": mt["mae_u"], "test_mae_ru": mt["mae_ru"],
                         "val_mae_rq_m": mv["mae_rq_m"], "val_mae_u": mv["mae_u"], "val_mae_ru": mv["mae_ru"],
                         "epochs": ck.info["epochs_run"], "best_epoch": ck.info["best_epoch"], "steps": ck.info["steps"],
                         "best_val_loss": ck.info["best_val_loss"], "train_time_s": ck.info["train_time_s"]})
            if seed == 0:
                nets[kind] = bk
        summary = {"lr": ck.info["lr"], "n_parameters": ck.info["n_parameters"], "runs": runs}
        for key in ("test_mae_rq_m", "test_mae_u", "test_mae_ru", "val_mae_rq_m", "val_mae_u", "val_mae_ru"):
            vals = [r[key] for r in runs]
            summary[key] = statistics.fmean(vals)
            summary[key + "_std"] = statistics.stdev(vals) if len(vals) > 1 else None
        base[kind] = summary
    e = {k: v["test_mae_rq_m"] for k, v in base.items()}
    ev = {k: v["val_mae_rq_m"] for k, v in base.items()}
    n = len(seeds)
    diff = e["gru"] - e["lstm"]
    se = None
    if n > 1:
        se = math.sqrt((base["gru"]["test_mae_rq_m_std"] ** 2 + base["lstm"]["test_mae_rq_m_std"] ** 2) / n)
    head = a.baseline_head or a.baseline_hidden
    return {
        "baselines": {"budget": f"{epochs} epochs each (same data, batch 128, TBPTT 60, lr of §5.3.2 with cosine decay to "
                                f"{a.baseline_lr_decay:g} x lr, seeds {seeds})",
                      "train_n": len(tr), "val_n": len(va), "hidden": a.baseline_hidden, "head": head, "seeds": n,
                      "device": a.baseline_device, **base},
        "ordering_ok": bool(e["gru"] <= e["lstm"] < e["rnn"] < e["mlp"]),
        "ordering": sorted(e, key=e.get),
        "ordering_val": sorted(ev, key=ev.get),
        "gru_minus_lstm_test_mae_rq_m": diff,
        "gru_minus_lstm_test_mae_rq_m_se": se,
    }


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", required=True)
    ap.add_argument("--quick", action="store_true", help="about 4 minutes: smaller sets, short baseline training")
    ap.add_argument("--model", default=None, help="model, .npz or .pt (default: the shipped model)")
    ap.add_argument("--dd-model", default=None, help="diff-drive model, .npz or .pt (default: the shipped one)")
    ap.add_argument("--baseline-epochs", type=int, default=None, help="epochs per baseline, the same for all (default 12; quick 15)")
    ap.add_argument("--baseline-seeds", type=int, default=None, help="training seeds per baseline kind (default 3; quick 1)")
    ap.add_argument("--baseline-train", type=int, default=None, help="baseline training trajectories (default 2000; quick 256)")
    ap.add_argument("--baseline-val", type=int, default=None, help="baseline validation trajectories (default 500; quick 64)")
    ap.add_argument("--baseline-hidden", type=int, default=64, help="hidden size of the baselines (default 64; thesis 512)")
    ap.add_argument("--baseline-head", type=int, default=None, help="width of the baselines' MLP head (default: hidden)")
    ap.add_argument("--baseline-device", default="cpu", help="torch device the baselines train on (default cpu; cuda)")
    ap.add_argument("--baseline-lr-decay", type=float, default=1.0, help="cosine lr decay to lr * F over the epochs (default 1: constant)")
    ap.add_argument("--seeds", type=int, default=None, help="window plans per planner (default 5; quick 2)")
    ap.add_argument("--skip-baselines", action="store_true")
    ap.add_argument("--skip-window", action="store_true")
    ap.add_argument("--window-only", action="store_true", help="only the window planning comparison")
    ap.add_argument("--seeds-ompl", type=int, default=None, help="window plans without goal connection (default 5; quick 0)")
    return ap


@dataclass
class _Sets:
    """The data sets of one run (each a generated split): ``test`` for the shipped model, ``tr``/``va`` for the
    baselines, ``dd_val``/``dd_test`` for the diff-drive model; ``n_test`` trajectories per test set."""

    test: object
    tr: object
    va: object
    dd_val: object
    dd_test: object
    n_test: int


def _datasets(a, quick: bool, cfg, dd_cfg, out: dict) -> _Sets:
    """Generate the run's data sets on a Dask LocalCluster, timing the training-set generation into ``out``
    (``dataset_N_s`` wall, ``dataset_N_worker_cpu_s``, ``dataset_workers``)."""
    n_data = 1000 if quick else 8000
    client = local_client()
    try:
        generate_split(DatasetConfig(d_max=1.0), "train", 4, seed=0, client=client, chunk_size=1)  # warm the workers
        c0, t0 = worker_cpu_s(client), time.perf_counter()
        generate_split(cfg, "train", n_data, seed=0, client=client)
        out[f"dataset_{n_data}_s"] = time.perf_counter() - t0
        out[f"dataset_{n_data}_worker_cpu_s"] = worker_cpu_s(client) - c0
        out["dataset_workers"] = len(client.scheduler_info()["workers"])
        n_test = 200 if quick else 1000
        test = generate_split(cfg, "test", n_test, seed=777, client=client)
        n_tr = a.baseline_train or (256 if quick else 2000)
        n_va = a.baseline_val or (64 if quick else 500)
        tr = generate_split(cfg, "train", n_tr, seed=778, client=client)
        va = generate_split(cfg, "val", n_va, seed=778, client=client)
        dd_val = generate_split(dd_cfg, "val", n_test, seed=777, client=client)
        dd_test = generate_split(dd_cfg, "test", n_test, seed=777, client=client)
    finally:
        cluster = client.cluster
        client.close()
        cluster.close()
    return _Sets(test, tr, va, dd_val, dd_test, n_test)


def _inference_keys(a, quick: bool, be, nets: dict, test, n_test: int, rep: int, num: int) -> dict:
    """Inference times, ms of process CPU time (Tables 5.3 / 5.7): one trajectory through each model, the exact engine
    and dopri5 (``infer_ms``), and 512 trajectories batched (``*_batched_ms_per_traj``)."""
    from flightsamp.learning.backend import LearnedTubeBackend
    from flightsamp.systems.quadrotor import quadrotor_lee
    from flightsamp.trajectory import DesiredTrajectory

    out = {}
    cl = quadrotor_lee(integrator=TRAINING_INTEGRATOR)
    models = {"gru_shipped": be, "gru_shipped_torch": LearnedTubeBackend.load(a.model, engine="torch")}
    models.update({f"{k}_h{a.baseline_hidden}": v for k, v in nets.items()})
    infer = inference_table("", cl, test.desired[0], models, rep, num, 1 if quick else 3)
    out["infer_ms"] = {k: {"median": v[0], "std": v[1]} for k, v in infer.items()}
    out["gru_100_cpu_ms"] = infer["gru_shipped_100"][0]
    out["gru_100_torch_cpu_ms"] = infer["gru_shipped_torch_100"][0]
    out["exact_100_ms"] = infer["exact_100"][0]
    out["dopri5_100_ms"] = infer["dopri5_100"][0]
    B = 512
    trajs = [DesiredTrajectory(test.desired[i % n_test, :100].astype(np.float64), 0.05) for i in range(B)]
    out["gru_100_batched_ms_per_traj"] = median_ms(lambda: be.predict_batch(trajs), 5, 1)[0] / B
    if be.fast is not None:  # the network alone on the scaled inputs (the rest is the backend's sampling and unscaling)
        xs = be.scaling.inputs(np.stack([test.desired[i % n_test, :100] for i in range(B)]))
        out["gru_100_batched_forward_ms_per_traj"] = median_ms(lambda: be.fast(xs), 5, 1)[0] / B
    out["gru_100_batched_torch_ms_per_traj"] = median_ms(lambda: models["gru_shipped_torch"].predict_batch(trajs), 3, 1)[0] / B
    out["exact_100_batched_ms_per_traj"] = median_ms(lambda: cl.tubes_batch(trajs), 3, 1)[0] / B
    return out


def _diff_drive_keys(a, quick: bool, dd_val, dd_test, rep: int, num: int) -> dict:
    """The diff-drive model (Tables 5.6, 5.7; ``--dd-model``, default the shipped one) on fresh val / test sets
    (v_magn 1.0 / 1.1): its errors (m, and the inputs' units) and inference times (ms); empty without the model file."""
    from flightsamp.learning.backend import SHIPPED_DD_MODEL, LearnedTubeBackend
    from flightsamp.systems.diff_drive import diff_drive_dfl

    out = {}
    dd_path = a.dd_model or SHIPPED_DD_MODEL
    if Path(dd_path).exists():
        dd = LearnedTubeBackend.load(dd_path)
        mv, mt = dd.evaluate(dd_val), dd.evaluate(dd_test)
        out["dd_model"] = str(Path(dd_path).relative_to(ROOT) if Path(dd_path).is_relative_to(ROOT) else dd_path)
        for split, mm in (("val", mv), ("test", mt)):
            for k in ("mae_rq_m", "mae_u", "mae_ru", "mean_norm_rq_m", "mean_norm_u", "mean_norm_ru"):
                out[f"dd_gru_{split}_{k}"] = mm[k]
        dcl = diff_drive_dfl(integrator=TRAINING_INTEGRATOR)
        from flightsamp.layout import DIFF_DRIVE_DESIRED

        dinf = inference_table("dd_", dcl, dd_val.desired[0], {"gru": dd}, rep, num, 1 if quick else 3, DIFF_DRIVE_DESIRED)
        out["dd_infer_ms"] = {k: {"median": v[0], "std": v[1]} for k, v in dinf.items()}
        out["dd_gru_100_cpu_ms"] = dinf["dd_gru_100"][0]
        out["dd_exact_100_ms"] = dinf["dd_exact_100"][0]
    return out


#: The keys :func:`main` prints (the JSON holds every key).
SUMMARY_KEYS = (
    "dataset_8000_s", "dataset_8000_worker_cpu_s", "dataset_1000_s", "dataset_1000_worker_cpu_s", "gru_test_mae_rq_m",
    "gru_100_cpu_ms", "gru_100_torch_cpu_ms", "exact_100_ms", "dopri5_100_ms", "gru_100_batched_ms_per_traj",
    "gru_100_batched_forward_ms_per_traj", "gru_100_batched_torch_ms_per_traj", "exact_100_batched_ms_per_traj",
    "ordering", "ordering_val", "ordering_ok", "gru_minus_lstm_test_mae_rq_m", "gru_minus_lstm_test_mae_rq_m_se",
    "dd_gru_test_mae_rq_m",
    "dd_gru_100_cpu_ms", "dd_exact_100_ms", "window_deep_sarrt_time_s", "window_sarrt_time_s", "window_deep_sarrt_solved",
    "window_sarrt_solved", "window_deep_sarrt_exact_pass_rate", "window_deep_sarrt_alg62_exact_pass_rate",
)


def main(argv=None) -> int:
    a = _parser().parse_args(argv)
    import torch

    torch.set_num_threads(1)
    from flightsamp.learning.backend import LearnedTubeBackend
    from flightsamp.learning.train import TrainConfig, train

    quick = a.quick
    if a.window_only:
        out = {"quick": quick, "machine_cores": os.cpu_count(), "timing": "process CPU time (*_cpu_s) and wall time (*_time_s)"}
        window(out, a, LearnedTubeBackend.load(a.model))
        write_json(a.json, out)
        for k, v in out.items():
            print(f"{k:36s} {v}")
        return 0
    out: dict = {"quick": quick, "machine_cores": os.cpu_count(), "torch_threads": 1,
                 "timing": "process CPU time (single-threaded paths), median of rounds"}
    t_start = time.perf_counter()
    cfg = DatasetConfig()
    dd_cfg = DatasetConfig(system="diff_drive")

    # ---- dataset generation on Dask
    sets = _datasets(a, quick, cfg, dd_cfg, out)
    test, n_test = sets.test, sets.n_test

    # ---- the shipped (or given) model on a fresh test set
    be = LearnedTubeBackend.load(a.model)
    m = be.evaluate(test)
    out.update({"model": str(be.path.relative_to(ROOT) if be.path.is_relative_to(ROOT) else be.path), "test_n": n_test,
                "model_network": be.model.config(),
                "gru_test_mae_rq_m": m["mae_rq_m"], "gru_test_mae_u": m["mae_u"], "gru_test_mae_ru": m["mae_ru"],
                "test_mean_norm_rq_m": m["mean_norm_rq_m"], "test_mean_norm_u": m["mean_norm_u"], "test_mean_norm_ru": m["mean_norm_ru"]})

    # ---- baselines at an equal budget: the same data, hidden size, epochs and schedule for every kind
    nets = {}
    if not a.skip_baselines:
        out.update(baselines(a, sets.tr, sets.va, test, nets, train, TrainConfig, LearnedTubeBackend))

    rep, num = (5, 20) if quick else (7, 50)
    out.update(_inference_keys(a, quick, be, nets, test, n_test, rep, num))
    out.update(_diff_drive_keys(a, quick, sets.dd_val, sets.dd_test, rep, num))

    # ---- window: DeepSARRT beside SARRT
    if not a.skip_window:
        window(out, a, be)
    out["wall_s"] = time.perf_counter() - t_start
    write_json(a.json, out)
    for k in SUMMARY_KEYS:
        if k in out:
            print(f"{k:36s} {out[k]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
