"""Benchmark of the robust local accuracy optimisers and of the ring-catching mission (issue 7), JSON out.

    python tools/bench/optimizers.py --json OUT.json [--quick] [--plot OUT.png] [--runs N] [--time-limit S]
                                     [--no-ring | --ring-only] [--ring-seeds N] [--ring-time-limit S] [--rollouts N]

Every number is measured in this run. Initial plans: SARRT (exact tubes, the thesis uses DeepSARRT), seeds 0 … runs−1,
RK3 tubes; cost eq. 6.1 at the goal (position, attitude and angular-velocity radii, §6.2.4); stop at 1 % convergence
(patience 50 iterations) or the time limit (thesis Figs. 6.5–6.7).

Keys:
- ``final_cost_<opt>_<world>`` / ``time_s_<opt>_<world>``: mean over the runs of the best cost and of the time to the
  last improvement, for opt in shortcut, stomp, extended_shortcut (Gaussian, K = 1, δ = 0.1 m), cobyla, and world in
  free_space, window_obstacle, corridor (``--quick``: free_space and corridor, 2 runs, 4 s); ``initial_cost_<world>``;
  ``curves``: per optimiser and world, the best cost of each run on a common time grid (mean and std).
- ``gains_study``: SAShortcut on free_space with the trajectory only, the gains only and both (Fig. 6.8): final cost and
  goal position radius (max over x, y, z) of each.
- ring catching (every run but ``--quick`` and ``--no-ring``; ``--ring-only`` skips the rest): pieces by SARRT* (first solution), A-Optim by
  SAShortcut on trajectory and gains with the perch-tip cost (ring 1's mass on the perch for ring 2,
  ``AccuracyCost.payloads``), ``--ring-time-limit`` s or ``--ring-patience`` iterations without a 1 % gain.
  ``ring_radius_reduction``: 1 − (largest position radius of the perch tip in the ring planes, lateral and vertical,
  over both rings) optimised / initial — the end effector whose position uncertainty the ring task minimises
  (§6.3.2, Fig. 6.12); ``ring_body_radius_reduction``: the same for the body origin over x, y, z (the component along
  the ring axis included, which does not decide a catch); ``ring_in_plane_radius_reduction``: the body origin in the
  ring planes; ``ring_tip_error_reduction``: the cost's λ (tip bias + radius). ``ring_success_optimized`` /
  ``ring_success_unoptimized``: share of ``--rollouts`` (≥ 100) SIL rollouts that catch both rings, true parameters
  uniform in the δp ellipsoid (the thesis's success-rate draws, §4.1.5.1, and the set the tubes bound; also as
  ``ring_success_*_ellipsoid``), ring masses uniform in their ranges; ``ring_success_*_box``: parameters uniform in the
  δp box (corners √6 farther out than the ellipsoid), the harsher check. ``ring_miss_m_*``, ``ring_error`` when the
  list_d pieces could not be planned. These keys are for plans whose tubes bound the ellipsoid (the mission's default
  ``[uncertainty] set``); ``ring_box_set`` holds the same keys for plans made with box tubes (``set = "box"``: planners'
  tubes and A-Optim's radii r_i = Σ_j |Π_ij| δp_j), with ``ring_box_set_ring_success_optimized_box`` (box plans, box
  draws) beside them. ``--ring-sets`` picks which of the two are made (default both); ``--ring-gain-range LO,HI`` the
  gains A-Optim may take, × nominal (default the thesis's 0.5,1.5, §6.2.4). ``tube_coverage_<plan>_<draws>`` /
  ``worst_tube_ratio_<plan>_<draws>``: share of the rollouts inside the plan's own tubes at every sample, and the worst
  |Δq|/r.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT)]

OPTIMIZERS = {
    "shortcut": {},
    "stomp": {"rollouts": 10, "sigma": 0.2},
    "extended_shortcut": {"k": 1, "delta": 0.1, "sampling": "gaussian"},
    "cobyla": {},
}


def _initial(problem, mission, seed):
    from flightsamp.optimize.aoptim import plan_list_d
    from flightsamp.planning.base import StopCondition
    from flightsamp.planning.sarrt import SARRT

    for s in range(seed, seed + 20):  # the next seed when SARRT fails within its budget
        lp = plan_list_d(problem, mission.list_d, SARRT, np.random.default_rng(s), StopCondition(max_iterations=6000, time_limit_s=20))
        if lp.solved:
            return lp.candidate
    raise RuntimeError(f"{mission.name}: no robust initial plan")


def compare(worlds, runs, time_limit, grid_n=40):
    from flightsamp.optimize.aoptim import accuracy_problem, base_problem
    from flightsamp.optimize.base import OptimizeStop
    from flightsamp.optimize.registry import optimizer_class
    from flightsamp.worlds import load_mission

    out, curves = {}, {}
    for w in worlds:
        m = load_mission(ROOT / "missions" / f"{w}.toml")
        with base_problem(m, integrator="rk3") as p:
            ap = accuracy_problem(p, m)
            starts = [_initial(p, m, 100 * r) for r in range(runs)]
            out[f"initial_cost_{w}"] = float(np.mean([ap.evaluate([s])[0].cost for s in starts]))
            grid = np.linspace(0.0, time_limit, grid_n)
            for name, kw in OPTIMIZERS.items():
                finals, times, rows = [], [], []
                for r, s in enumerate(starts):
                    res = optimizer_class(name)(**kw).minimize(ap, s, np.random.default_rng(r),
                                                               OptimizeStop(max_iterations=None, time_limit_s=time_limit))
                    h = np.array(res.history)
                    finals.append(res.fun)
                    times.append(float(h[-1, 1]))
                    rows.append([float(h[h[:, 1] <= t, 2].min()) for t in grid])
                rows = np.array(rows)
                out[f"final_cost_{name}_{w}"] = float(np.mean(finals))
                out[f"final_cost_std_{name}_{w}"] = float(np.std(finals))
                out[f"time_s_{name}_{w}"] = float(np.mean(times))
                out[f"time_s_std_{name}_{w}"] = float(np.std(times))
                curves[f"{name}_{w}"] = {"t_s": grid.tolist(), "mean": rows.mean(0).tolist(), "std": rows.std(0).tolist()}
                print(f"{w:16s} {name:18s} cost {out[f'initial_cost_{w}']:.4f} -> {np.mean(finals):.4f} "
                      f"(± {np.std(finals):.4f}), last improvement at {np.mean(times):.2f} s", flush=True)
    out["curves"] = curves
    return out


def gains_study(time_limit):
    from flightsamp.optimize.aoptim import accuracy_problem, base_problem
    from flightsamp.optimize.base import OptimizeStop
    from flightsamp.optimize.shortcut_gains import SAShortcutGains
    from flightsamp.worlds import load_mission

    m = load_mission(ROOT / "missions" / "free_space.toml")
    out = {}
    with base_problem(m, integrator="rk3") as p:
        ap = accuracy_problem(p, m)
        s = _initial(p, m, 0)
        ev = ap.evaluate([s])[0]
        k = s.target_samples()[-1]
        out["initial"] = {"cost": ev.cost, "goal_position_radius_m": float(ev.tubes.r_pos[k].max())}
        for label, ot, og in (("trajectory", True, False), ("gains", False, True), ("both", True, True)):
            res = SAShortcutGains(optimize_trajectory=ot, optimize_gains=og, batch=4).minimize(
                ap, s, np.random.default_rng(0), OptimizeStop(max_iterations=None, time_limit_s=time_limit))
            kr = res.candidate.target_samples()[-1]
            out[label] = {"cost": float(res.fun), "goal_position_radius_m": float(res.evaluation.tubes.r_pos[kr].max()),
                          "iterations": int(res.nit)}
            print(f"gains study {label:10s}: cost {res.fun:.4f}, goal position radius {out[label]['goal_position_radius_m']:.4f} m")
    return out


def in_plane_radius(r_pos, normal) -> float:
    """Half-width of the position box ``r_pos`` (x, y, z, m) in the ring plane: the larger of its lateral extent
    Σ|l_i| r_i along l = e_z × n and its vertical extent r_z (what threading the ring depends on)."""
    n = np.asarray(normal, dtype=float)
    lateral = abs(n[1]) * r_pos[0] + abs(n[0]) * r_pos[1]
    return float(max(lateral, r_pos[2]))


def tip_in_plane_radius(tubes, k, tip_body_m, normal) -> float:
    """Largest position radius of the perch tip (∂(x + R t_B)/∂p, no bias; eq. 3.8 or the box's Σ_j |·| δp_j after the
    tubes' uncertainty set) at sample ``k`` along the ring plane's lateral and vertical directions, m."""
    from flightsamp.optimize.base import _SL, body_point_sensitivity, ring_plane_basis
    from flightsamp.sensitivity.tubes import radii

    U = ring_plane_basis(normal)
    S = body_point_sensitivity(tubes.q_n[k], tubes.Pi[k][_SL["pos"]], tubes.Pi[k][_SL["quat"]], tip_body_m)
    return float(radii(U @ S, tubes.uncertainty.delta, tubes.uncertainty.set).max())


def ring_one(time_limit, rollouts, piece_time_s, seed, patience, uncertainty_set="ellipsoid", gain_range=(0.5, 1.5)):
    """One ring-catching plan (seed): robust pieces by SARRT* (first solution), A-Optim by SAShortcut on trajectory and
    gains, then the SIL Monte Carlo of the initial and the optimised plan (ellipsoid draws, the keys; box draws, the
    ``_box`` keys), ring masses uniform in their ranges. ``uncertainty_set``: the set the tubes of the planners and of
    A-Optim bound (the mission's ``[uncertainty] set``); ``gain_range``: A-Optim's gains in [lo, hi] × nominal."""
    from flightsamp.sim.monte_carlo import MonteCarloConfig, ValidationProblem, run_monte_carlo
    from flightsamp.sim.success import OUTCOME_CODES, Outcome

    from flightsamp.optimize.aoptim import accuracy_problem, base_problem, plan_list_d
    from flightsamp.optimize.base import OptimizeStop
    from flightsamp.optimize.shortcut_gains import SAShortcutGains
    from flightsamp.planning.base import StopCondition
    from flightsamp.planning.sarrt import SARRTStar
    from flightsamp.worlds import load_mission

    m = load_mission(ROOT / "missions" / "ring_catching.toml")
    m = dataclasses.replace(m, uncertainty=m.uncertainty.with_set(uncertainty_set))
    out = {"seed": seed, "ring_replans": [], "ring_uncertainty_set": uncertainty_set}
    with base_problem(m, integrator="rk4") as p:
        ap = accuracy_problem(p, m)
        # as a user would: a plan A-Optim cannot make robust with the caught rings on the perch (its pieces were
        # planned without their masses) is not flown; plan again with the next seed (seed + 100 k, at most 3 tries)
        for attempt in range(3):
            s = seed + 100 * attempt
            t0, c0 = time.perf_counter(), time.process_time()
            lp = plan_list_d(p, m.list_d, SARRTStar, np.random.default_rng(s),
                             StopCondition(max_iterations=20000, time_limit_s=piece_time_s, first_solution=True))
            out["ring_plan_time_s"] = time.perf_counter() - t0
            out["ring_plan_cpu_s"] = time.process_time() - c0
            if not lp.solved:
                out["ring_error"] = lp.message
                print(f"ring seed {s}:", lp.message)
                return out
            c0 = time.process_time()
            res = SAShortcutGains(optimize_gains=True, gain_range=gain_range).minimize(ap, lp.candidate, np.random.default_rng(s),
                                                                OptimizeStop(max_iterations=None, time_limit_s=time_limit, patience=patience))
            out["ring_optimize_cpu_s"] = time.process_time() - c0
            out["ring_optimizer"] = {"message": res.message, "iterations": int(res.nit), "accepted": int(res.naccepted)}
            if res.success:
                break
            out["ring_replans"].append({"seed": s, "message": res.message})
            print(f"ring seed {s}: {res.message}; planning again", flush=True)
        else:
            out["ring_error"] = f"no plan robust with the caught rings in 3 tries: {res.message}"
            return out
        out["ring_plan_seed"] = s
        evs = {"unoptimized": ap.evaluate([lp.candidate])[0], "optimized": res.evaluation}
        rings = [m.ring(m.list_d[t].ring) for t in ap.targets]
        rmax, rplane, rtip, miss = {}, {}, {}, {}
        for key, ev in evs.items():
            idx = [ev.candidate.target_samples()[t] for t in ap.targets]
            t = ev.tubes
            assert p.checker.check(t.q_n, t.r_pos, t.u_n, t.r_u).feasible, f"{key} plan is not robust"
            rmax[key] = float(t.r_pos[idx].max())
            rplane[key] = max(in_plane_radius(t.r_pos[k], r.normal) for k, r in zip(idx, rings))
            rtip[key] = max(tip_in_plane_radius(t, k, ap.cost.tip_body_m, r.normal) for k, r in zip(idx, rings))
            out[f"ring_tip_radius_m_{key}"] = rtip[key]
            vp = ValidationProblem(m, ev.candidate.desired, ev.candidate.gains, m.uncertainty, q_n=t.q_n, r_q=t.r_q)
            # ellipsoid tubes bound the δp ellipsoid (W = diag δ², §4.1.5.1), the draws of the other benches and of the keys;
            # the box (its corners √n times farther out) is the harsher check, and the set box tubes bound
            rep = run_monte_carlo(vp, rollouts=rollouts, seed=seed, config=MonteCarloConfig(draws="ellipsoid"))
            box = run_monte_carlo(vp, rollouts=rollouts, seed=seed, config=MonteCarloConfig(draws="box"))
            out[f"ring_success_{key}"] = out[f"ring_success_{key}_ellipsoid"] = float(rep["ring_success_rate"])
            out[f"success_rate_{key}"] = float(rep["success_rate"])
            out[f"ring_success_{key}_box"] = float(box["ring_success_rate"])
            out[f"success_rate_{key}_box"] = float(box["success_rate"])
            for draws, r in (("ellipsoid", rep), ("box", box)):  # share of the rollouts inside the plan's tubes at every sample
                out[f"tube_coverage_{key}_{draws}"] = r["tube_coverage"]
                out[f"worst_tube_ratio_{key}_{draws}"] = r["worst_tube_ratio"]
            out[f"ring_catch_rate_{key}"] = rep["ring_catch_rate"]
            out[f"ring_catch_rate_{key}_box"] = box["ring_catch_rate"]
            out[f"ring_miss_m_{key}"] = rep["ring_miss_m"]
            out[f"outcomes_{key}"] = rep["outcomes"]
            out[f"obstacles_hit_{key}"] = rep["obstacles_hit"]
            out[f"outcomes_{key}_box"] = box["outcomes"]
            out[f"ring_position_radius_m_{key}"] = t.r_pos[idx].tolist()
            out[f"ring_in_plane_radius_m_{key}"] = rplane[key]
            out[f"ring_tip_error_m_{key}"] = ev.radii.tolist()  # per ring: lateral, vertical |offset| + radius of the tip
            out[f"ring_gains_{key}"] = {f: list(getattr(ev.candidate.gains, f)) for f in ("k_x", "k_v", "k_R", "k_omega")}
            miss[key] = np.asarray(rep.per_rollout["ring_miss_m"], dtype=float).tolist()
            # what the ring size makes of it: the rollouts that would succeed with a larger inner radius (both tips within
            # it, and nothing else failed: no divergence, collision or saturation)
            o = np.asarray(rep.per_rollout["outcome"])
            other = np.isin(o, [OUTCOME_CODES.index(x) for x in (Outcome.DIVERGED, Outcome.COLLISION, Outcome.SATURATION)])
            d = np.asarray(rep.per_rollout["ring_miss_m"], dtype=float).max(axis=1)
            out[f"ring_success_vs_inner_radius_{key}"] = {f"{r:.3f}": float(np.mean((d <= r) & ~other))
                                                          for r in (0.02, 0.025, 0.03, 0.04, 0.05)}
        out["ring_radius_reduction"] = 1.0 - rtip["optimized"] / rtip["unoptimized"]
        out["ring_body_radius_reduction"] = 1.0 - rmax["optimized"] / rmax["unoptimized"]
        out["ring_in_plane_radius_reduction"] = 1.0 - rplane["optimized"] / rplane["unoptimized"]
        out["ring_tip_error_reduction"] = 1.0 - evs["optimized"].radii.max() / evs["unoptimized"].radii.max()
        out["ring_accuracy_cost"] = {"unoptimized": evs["unoptimized"].cost, "optimized": res.fun}
        out["ring_inner_radius_m"] = [r.inner_radius_m for r in rings]
        out["ring_miss_per_rollout_m"] = miss
        print(f"ring seed {seed}: perch-tip radius in the ring planes {rtip['unoptimized']:.4f} -> {rtip['optimized']:.4f} m "
              f"(body origin: x, y, z {rmax['unoptimized']:.4f} -> {rmax['optimized']:.4f}, in the ring planes "
              f"{rplane['unoptimized']:.4f} -> {rplane['optimized']:.4f}), both rings caught "
              f"{out['ring_success_unoptimized']:.2f} -> {out['ring_success_optimized']:.2f} ({rollouts} rollouts, ellipsoid "
              f"draws; box {out['ring_success_unoptimized_box']:.2f} -> {out['ring_success_optimized_box']:.2f})", flush=True)
    return out


#: keys averaged over the ring seeds (the thesis flew 10 plans, one flight each)
RING_MEAN_KEYS = ("ring_success_optimized", "ring_success_unoptimized", "ring_success_optimized_box",
                  "ring_success_unoptimized_box", "success_rate_optimized", "success_rate_unoptimized", "success_rate_optimized_box",
                  "ring_radius_reduction", "ring_body_radius_reduction", "ring_in_plane_radius_reduction",
                  "ring_tip_error_reduction", "ring_optimize_cpu_s", "ring_plan_cpu_s")


def ring(time_limit, rollouts, piece_time_s, seeds=3, patience=1000, uncertainty_set="ellipsoid", gain_range=(0.5, 1.5)):
    """Ring catching (§6.3.2) over ``seeds`` plans (seeds 0 … seeds − 1; a plan that A-Optim cannot make robust with
    the caught rings is planned again with seed + 100, + 200, and a slot with none counts as failed flights): the keys
    of :data:`RING_MEAN_KEYS` are means over the plans (``*_per_seed`` beside them), the other keys those of seed 0.
    ``uncertainty_set``: the set the plans' tubes bound ("ellipsoid" or "box")."""
    runs = [ring_one(time_limit, rollouts, piece_time_s, s, patience, uncertainty_set, gain_range) for s in range(seeds)]
    ok = [r for r in runs if "ring_error" not in r]
    out_fail = [r["ring_error"] for r in runs if "ring_error" in r]
    out = {"ring_planner": "sarrt_star (first solution per piece)", "ring_draws": "ellipsoid (keys), box (*_box)",
           "ring_uncertainty_set": uncertainty_set, "ring_gain_range": list(gain_range),
           "ring_rollouts": rollouts, "ring_seeds": seeds, "ring_solved": len(ok), "ring_failures": out_fail,
           "ring_replanned": sum(len(r.get("ring_replans", [])) for r in runs)}
    if not ok:
        out["ring_error"] = runs[0]["ring_error"]
        return out
    out.update({k: v for k, v in ok[0].items() if k not in RING_MEAN_KEYS})
    for k in RING_MEAN_KEYS:
        vals = [float(r[k]) for r in ok]
        if k.startswith(("ring_success_optimized", "success_rate_optimized")):
            vals += [0.0] * len(out_fail)  # a slot without a deliverable plan counts as a failed flight
        out[k] = float(np.mean(vals))
        out[f"{k}_per_seed"] = vals
    print(f"ring ({uncertainty_set} tubes) over {len(ok)} plans: both rings caught {out['ring_success_unoptimized']:.3f} -> "
          f"{out['ring_success_optimized']:.3f} (box {out['ring_success_unoptimized_box']:.3f} -> "
          f"{out['ring_success_optimized_box']:.3f}), tip radius reduction {out['ring_radius_reduction']:.2f}")
    return out


def plot(report, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = report.get("curves")
    if curves:  # Figs. 6.5-6.7
        worlds = sorted({k.split("_", 1)[1] if not k.startswith("extended") else k.split("_", 2)[2] for k in curves})
        fig, axes = plt.subplots(1, len(worlds), figsize=(5 * len(worlds), 4), squeeze=False)
        colors = {"stomp": "red", "shortcut": "black", "extended_shortcut": "purple", "cobyla": "blue"}
        for ax, w in zip(axes[0], worlds):
            for name, c in colors.items():
                cv = curves.get(f"{name}_{w}")
                if cv is None:
                    continue
                t, mu, sd = (np.array(cv[k]) for k in ("t_s", "mean", "std"))
                ax.plot(t, mu, color=c, label=name)
                ax.fill_between(t, mu - sd, mu + sd, color=c, alpha=0.2)
            ax.set_title(w)
            ax.set_xlabel("time (s)")
            ax.set_ylabel("cost eq. 6.1")
            ax.legend()
        fig.tight_layout()
        fig.savefig(path)
        plt.close(fig)
    stem = Path(path)
    gs = report.get("gains_study")
    if gs:  # Fig. 6.8: goal position radius of the initial plan and of the three optimisations
        fig, ax = plt.subplots(figsize=(5, 3.5))
        labels = ["initial", "trajectory", "gains", "both"]
        vals = [gs[k]["goal_position_radius_m"] * 100 for k in labels]
        ax.bar(labels, vals, color=["red", "gold", "tab:blue", "green"])
        ax.set_ylabel("goal position radius (cm)")
        ax.set_title("SAShortcut: trajectory / gains / both (free space)")
        fig.tight_layout()
        fig.savefig(stem.with_name(stem.stem + "_gains" + stem.suffix))
        plt.close(fig)
    miss = report.get("ring_miss_per_rollout_m")
    if miss:  # Fig. 6.12: where the perch tip crosses ring 2, as distance from its centre
        fig, axes = plt.subplots(1, 2, figsize=(9, 3.5), sharey=True)
        r_in = report["ring_inner_radius_m"]
        for j, ax in enumerate(axes):
            for key, c in (("unoptimized", "red"), ("optimized", "green")):
                d = np.asarray(miss[key], dtype=float)[:, j]
                d = d[np.isfinite(d)] * 100
                ax.hist(d, bins=np.linspace(0, 10, 41), color=c, alpha=0.5,
                        label=f"{key} (caught {report[f'ring_catch_rate_{key}'][f'ring_{j + 1}']:.0%})")
            ax.axvline(r_in[j] * 100, color="black", ls="--", label="inner radius")
            ax.set_xlabel(f"perch tip to ring {j + 1} centre at its plane (cm)")
            ax.legend(fontsize=8)
        axes[0].set_ylabel("rollouts")
        fig.tight_layout()
        fig.savefig(stem.with_name(stem.stem + "_ring" + stem.suffix))
        plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", required=True)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--plot")
    ap.add_argument("--runs", type=int, default=None)
    ap.add_argument("--time-limit", type=float, default=None)
    ap.add_argument("--ring", action="store_true", help="(the default without --quick; kept for old command lines)")
    ap.add_argument("--no-ring", action="store_true", help="skip the ring-catching part")
    ap.add_argument("--ring-time-limit", type=float, default=120.0)
    ap.add_argument("--ring-piece-time", type=float, default=300.0)
    ap.add_argument("--ring-only", action="store_true", help="only the ring-catching part (with --ring implied)")
    ap.add_argument("--ring-patience", type=int, default=1000, help="A-Optim stops after this many iterations without a 1 %% gain")
    ap.add_argument("--rollouts", type=int, default=200)
    ap.add_argument("--ring-seeds", type=int, default=3, help="ring plans (seeds 0 … N−1) the ring keys average over")
    ap.add_argument("--ring-gain-range", default="0.5,1.5", help="A-Optim's gains in [LO, HI] x nominal: LO,HI (thesis 0.5,1.5)")
    ap.add_argument("--ring-sets", default="ellipsoid,box",
                    help="uncertainty sets the ring plans are made for, comma-separated (ellipsoid: the top-level ring keys; box: "
                         "under 'ring_box_set')")
    a = ap.parse_args(argv)
    worlds = ("free_space", "corridor") if a.quick else ("free_space", "window_obstacle", "corridor")
    runs = a.runs or (2 if a.quick else 10)
    tl = a.time_limit or (4.0 if a.quick else 30.0)
    ring_on = a.ring_only or not (a.quick or a.no_ring)
    if ring_on and a.rollouts < 100:
        ap.error("--rollouts must be at least 100")
    import flightsamp.sim.monte_carlo  # noqa: F401

    import flightsamp.optimize.aoptim  # noqa: F401  (every module imported now: one version of the code per run)

    t0 = time.perf_counter()
    report = {"quick": a.quick, "runs": runs, "time_limit_s": tl}
    Path(a.json).parent.mkdir(parents=True, exist_ok=True)

    def save():  # after every part, so a late failure keeps the earlier numbers
        report["wall_s"] = time.perf_counter() - t0
        Path(a.json).write_text(json.dumps(report, indent=2, default=float))

    sets = [x.strip() for x in a.ring_sets.split(",") if x.strip()]
    if not sets or set(sets) - {"ellipsoid", "box"}:
        ap.error(f"--ring-sets: a comma-separated list of ellipsoid and box, got {a.ring_sets!r}")
    try:
        gain_range = tuple(float(v) for v in a.ring_gain_range.split(","))
        assert len(gain_range) == 2 and 0 < gain_range[0] <= gain_range[1]
    except (ValueError, AssertionError):
        ap.error(f"--ring-gain-range: LO,HI with 0 < LO <= HI, got {a.ring_gain_range!r}")
    if ring_on:
        for kind in sets:
            r = ring(a.ring_time_limit, a.rollouts, a.ring_piece_time, seeds=a.ring_seeds, patience=a.ring_patience,
                     uncertainty_set=kind, gain_range=gain_range)
            if kind == "ellipsoid":
                report.update(r)
            else:
                report["ring_box_set"] = r
                for k in ("ring_success_optimized_box", "ring_success_optimized", "ring_success_unoptimized_box"):
                    if k in r:
                        report[f"ring_box_set_{k}"] = r[k]
            save()
    if not a.ring_only:
        report.update(compare(worlds, runs, tl))
        save()
        report["gains_study"] = gains_study(tl)
    save()
    if a.plot:
        plot(report, a.plot)
    print(f"wrote {a.json} in {report['wall_s']:.1f} s")


if __name__ == "__main__":
    main()
