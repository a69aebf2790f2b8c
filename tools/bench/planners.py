"""Planner benchmarks at reduced scale (thesis Tables 4.1–4.4, 6.1, 6.2): planning time and SIL Monte Carlo success.

    python tools/bench/planners.py --json OUT.json [--quick] [--plans N] [--rollouts N] [--max-iterations N]
                                   [--integrator rk4|euler] [--only all|decoupled]

Window mission (Fig. 6.9a). Each planner plans ``--plans`` seeds with an iteration budget, a wall-clock cap and the
5 % cost convergence (§4.1.5); tubes use ``--integrator`` (default RK4, the planners' default). Every solved plan is
flown ``--rollouts`` (≥ 30) times in the SIL simulator (``sim/``: RK4 at 500 Hz, controller at 500 Hz on p_n, inputs
clipped, 1 s hold at the goal) with true parameters drawn uniformly inside the δp ellipsoid; a rollout succeeds when
it does not collide, saturate or diverge and ends within 0.10 m of the goal. Times are **process CPU time** medians
over the solved plans (wall time depends on what else the machine runs, so it is reported beside it but not used
for the ratios); the ratios are SARRT/RRT and SARRT*/RRT* medians of the same run and seeds.

Goal connection: by default the tree planners also try one exact edge to the goal from every promising new node
(docs/plans.md); the ``*_no_goal_connection`` rows run RRT and SARRT without it (the thesis's OMPL trees, the goal only
through 5 % goal samples) on the same seeds.

Decoupled sub-optimality (§4.2, Table 4.4): the sensitivity cost (eq. 4.2) of the decoupled approach (LazySARRT*
with 5 % convergence, then SAShortcut with 1 %) on the window, mean over the seeds, against the best-known robust cost:
the minimum over SASST* run with 2x the iteration budget of the optimal planners (two seeds), the decoupled results
themselves, and SAShortcut continued longer (6000 iterations, 0.1 %, patience 1500) on each decoupled result, once
classic (``resteer=0``) and once re-steering as the decoupled approach (``resteer=0.5``). ``decoupled_per_seed`` lists
each seed's LazySARRT* and final costs and its continued shortcuts. ``--only decoupled`` runs this part alone (the
other keys are then absent). The thesis divides by SASST*'s cost, which took it 2–7 hours to converge; at
this reduced scale SASST* does not converge (its cost is reported as ``decoupled_suboptimality_vs_sasst_star``, negative
when the decoupled result is better).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path[0] = str(ROOT)  # not tools/bench itself: its modules would shadow the standard library
from flightsamp.planning.base import Problem, StopCondition  # noqa: E402
from flightsamp.planning.registry import planner_class  # noqa: E402
from flightsamp.worlds import load_mission  # noqa: E402
from tools.bench._report import write_json  # noqa: E402


def sil_validation(problem, result, rollouts: int, seed: int) -> dict:
    """SIL Monte Carlo of a plan (success, tube coverage) with the validator of ``flightsamp validate``."""
    from flightsamp.sim.monte_carlo import ValidationProblem, run_monte_carlo

    cl = problem.closed_loop
    vp = ValidationProblem(problem.mission, result.desired, cl.gains, cl.uncertainty, nominal=cl.nominal,
                           q_n=result.tubes.q_n, r_q=result.tubes.r_q)
    rep = run_monte_carlo(vp, rollouts=rollouts, seed=seed, executor="serial").to_dict()
    return {k: rep.get(k) for k in ("success_rate", "collision_rate", "saturation_rate", "tube_coverage", "worst_tube_ratio")}


def run(problem, name, seeds, max_iterations, time_limit, rollouts, conv=0.05, **options):
    """Plan every seed; ``time_s`` is the median CPU time over **all** seeds, an unsolved run counting with the time it
    used (a lower bound of its time to solve: the median stays exact while fewer than half are unsolved)."""
    cpu, wall, sil, costs, solved, iters, results, solved_seeds = [], [], [], [], 0, [], [], []
    for s in seeds:
        pl = planner_class(name)(problem, **options)
        t0 = time.process_time()
        r = pl.solve(np.random.default_rng(s), StopCondition(max_iterations, time_limit, conv))
        t_cpu = time.process_time() - t0
        cpu.append(t_cpu)
        wall.append(r.stats.wall_time_s)
        iters.append(r.stats.iterations)
        if not r.solved:
            continue
        solved += 1
        costs.append(r.cost)
        results.append(r)
        solved_seeds.append(s)
        if rollouts:
            sil.append(sil_validation(problem, r, rollouts, 1000 + s))
    med = lambda x: float(np.median(x)) if x else None
    return {
        "plans": len(seeds), "solved": solved, "results": results, "solved_seeds": solved_seeds,
        "time_s": med(cpu) if 2 * solved > len(seeds) else None, "cpu_times_s": cpu, "wall_time_s": med(wall),
        "iterations": iters,
        "success": float(np.mean([v["success_rate"] for v in sil])) if sil else None,
        "tube_coverage": float(np.mean([v["tube_coverage"] for v in sil])) if sil and all(v["tube_coverage"] is not None for v in sil) else None,
        "sil": sil,
        "duration_s": [c["duration_s"] for c in costs],
        "sensitivity_m2s": [c["sensitivity_m2s"] for c in costs],
    }


def _partial(path, out, window) -> None:
    """Write what is measured so far (a long run cut short still leaves its numbers)."""
    d = {**out, "partial": True, "window": {k: {kk: vv for kk, vv in v.items() if kk != "results"} for k, v in window.items()}}
    write_json(path, d)


def _long_shortcuts(p, dec: dict, tl: float) -> tuple[list, list, list]:
    """SAShortcut continued on each decoupled result of ``dec`` (6000 iterations or ``tl`` s, its own convergence at
    0.1 %, patience 1500), classic (resteer 0) and re-steering (0.5), seeds 5000 + plan seed: (classic costs, re-steering
    costs, one row per seed), costs eq. 4.2 of the whole path, m²·s."""
    from flightsamp.optimize.base import OptimizeStop
    from flightsamp.optimize.shortcut import SAShortcut, SensitivityProblem

    long_costs, long_resteer, per_seed = [], [], []
    for s, r in zip(dec["solved_seeds"], dec["results"]):
        row = {"seed": s, "lazy_duration_s": r.stats.extra.get("lazy_duration_s"),
               "lazy_sensitivity_m2s": r.stats.extra.get("lazy_sensitivity_m2s"), "duration_s": r.cost["duration_s"],
               "sensitivity_m2s": r.cost["sensitivity_m2s"], "shortcut_iterations": r.stats.extra.get("shortcut_iterations")}
        for key, rs, dest in (("long_classic_m2s", 0.0, long_costs), ("long_resteer_m2s", 0.5, long_resteer)):
            sp = SensitivityProblem(p)
            c = SAShortcut(resteer=rs).minimize(sp, sp.candidate(r.segments), np.random.default_rng(5000 + s),
                                                OptimizeStop(6000, tl, 0.001, 1500)).fun
            dest.append(float(c))  # eq. 4.2 of the whole path, as path_costs
            row[key] = float(c)
        per_seed.append(row)
    return long_costs, long_resteer, per_seed


def _time_ratio(w: dict, x: str, y: str) -> float | None:
    """Mean time to a solution of planner ``x`` over that of ``y`` on the window (None: either has none)."""
    return (w[x]["time_s"] / w[y]["time_s"]) if w[x]["time_s"] and w[y]["time_s"] else None


def _window_keys(w: dict) -> dict:
    """The window mission's keys of the basic and RRT* planners (times s, success shares, tube coverage)."""
    return {
        "window_rrt_time_s": w["rrt"]["time_s"], "window_sarrt_time_s": w["sarrt"]["time_s"],
        "window_robust_over_vanilla": _time_ratio(w, "sarrt", "rrt"),
        "window_rrt_success": w["rrt"]["success"], "window_sarrt_success": w["sarrt"]["success"],
        "window_lazy_sarrt_time_s": w["lazy_sarrt"]["time_s"], "window_lazy_sarrt_success": w["lazy_sarrt"]["success"],
        "window_randup_rrt_time_s": w["randup_rrt"]["time_s"], "window_randup_rrt_success": w["randup_rrt"]["success"],
        "window_rrt_star_time_s": w["rrt_star"]["time_s"], "window_sarrt_star_time_s": w["sarrt_star"]["time_s"],
        "window_robust_star_over_vanilla": _time_ratio(w, "sarrt_star", "rrt_star"),
        "window_rrt_star_success": w["rrt_star"]["success"], "window_sarrt_star_success": w["sarrt_star"]["success"],
        "window_lazy_sarrt_star_time_s": w["lazy_sarrt_star"]["time_s"],
        "window_lazy_sarrt_star_success": w["lazy_sarrt_star"]["success"],
        "window_sarrt_tube_coverage": w["sarrt"]["tube_coverage"], "window_sarrt_star_tube_coverage": w["sarrt_star"]["tube_coverage"],
    }


def _no_goal_connection_keys(w: dict) -> dict:
    """The window mission's keys of the trees without goal connection (the thesis's OMPL-like ones)."""
    return {
        "window_rrt_no_goal_connection_time_s": w["rrt_no_goal_connection"]["time_s"],
        "window_sarrt_no_goal_connection_time_s": w["sarrt_no_goal_connection"]["time_s"],
        "window_robust_over_vanilla_no_goal_connection": _time_ratio(w, "sarrt_no_goal_connection", "rrt_no_goal_connection"),
        "window_rrt_no_goal_connection_success": w["rrt_no_goal_connection"]["success"],
        "window_sarrt_no_goal_connection_success": w["sarrt_no_goal_connection"]["success"],
    }


def _decoupled_keys(dec: dict, ref: dict, long_costs: list, long_resteer: list, per_seed: list) -> dict:
    """The decoupled planner's sub-optimality against the best-known robust sensitivity cost (m²·s): the least of
    SASST*'s, the continued shortcuts' and the decoupled results' own."""
    keys = {}
    known = ref["sensitivity_m2s"] + long_costs + long_resteer + dec["sensitivity_m2s"]  # the best any method found
    best_known = min(known) if known else None
    if dec["sensitivity_m2s"] and best_known:
        m_dec = float(np.mean(dec["sensitivity_m2s"]))
        keys["decoupled_suboptimality"] = m_dec / best_known - 1.0
        keys["decoupled_suboptimality_vs_sasst_star"] = (m_dec / float(np.mean(ref["sensitivity_m2s"])) - 1.0
                                                        if ref["sensitivity_m2s"] else None)
        keys["decoupled_cost_m2s"], keys["best_known_cost_m2s"] = m_dec, best_known
        keys["sasst_star_cost_m2s"] = float(np.mean(ref["sensitivity_m2s"])) if ref["sensitivity_m2s"] else None
        keys["long_shortcut_cost_m2s"] = long_costs  # classic shortcut continued (resteer 0)
        keys["long_shortcut_resteer_cost_m2s"] = long_resteer
        keys["decoupled_per_seed"] = per_seed
        keys["decoupled_time_s"], keys["decoupled_sasst_star_time_s"] = dec["time_s"], ref["time_s"]
    else:
        keys["decoupled_suboptimality"] = None
    return keys


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", required=True)
    ap.add_argument("--quick", action="store_true", help="a few minutes: 3 plans per planner, small budgets")
    ap.add_argument("--plans", type=int, default=None)
    ap.add_argument("--rollouts", type=int, default=30)
    ap.add_argument("--max-iterations", type=int, default=None)
    ap.add_argument("--integrator", choices=("euler", "rk2", "rk3", "rk4"), default="rk4")
    ap.add_argument("--only", choices=("all", "decoupled"), default="all",
                    help="decoupled: only the decoupled sub-optimality (its keys alone)")
    return ap


def main(argv=None) -> int:
    a = _parser().parse_args(argv)
    quick = a.quick
    plans = a.plans or (3 if quick else 6)
    it_basic = a.max_iterations or (12000 if quick else 40000)
    it_star = 3000 if quick else 10000
    tl = 20.0 if quick else 120.0
    seeds = list(range(plans))
    t0 = time.perf_counter()
    out = {"quick": quick, "plans": plans, "rollouts": a.rollouts, "max_iterations": it_basic, "max_iterations_star": it_star,
           "time_limit_s": tl, "integrator": a.integrator, "clock": "process CPU time", "only": a.only}
    window = load_mission(ROOT / "missions/window.toml")
    with Problem.from_mission(window, integrator=a.integrator) as p:
        # warm the kernels (compile/cache load is not planning time)
        planner_class("sarrt")(p).solve(np.random.default_rng(0), StopCondition(5, None))
        basic, star, plain = {}, {}, {}
        if a.only == "all":
            names = ("rrt", "sarrt", "lazy_sarrt", "randup_rrt")
            basic = {n: run(p, n, seeds, it_basic, tl, a.rollouts) for n in names}
            star = {n: run(p, n, seeds, it_star, tl, a.rollouts) for n in ("rrt_star", "sarrt_star", "lazy_sarrt_star")}
            # the thesis's OMPL-like trees (no goal connection: the goal only through 5 % goal samples)
            plain = {f"{n}_no_goal_connection": run(p, n, seeds, it_basic, tl / 2, a.rollouts, goal_connection=False)
                     for n in ("rrt", "sarrt")}
            _partial(a.json, out, {**basic, **star, **plain})
        # decoupled (§4.2) on the window: LazySARRT* 5 % then SAShortcut 1 %, sensitivity cost of the result
        dec = run(p, "decoupled", seeds, it_star, tl, 0)
        # best-known robust sensitivity cost: SASST* with a larger budget, and SAShortcut continued on each decoupled
        # result (6000 iterations, its own convergence at 0.1 %, patience 1500), classic and re-steering
        ref = run(p, "sasst_star", seeds[:2], 2 * it_star, tl, 0, conv=None)
        long_costs, long_resteer, per_seed = _long_shortcuts(p, dec, tl)
    out["window"] = {**basic, **star, **plain, "decoupled": dec, "sasst_star": ref}
    w = out["window"]
    if a.only == "all":
        out.update(_window_keys(w))
    out.update(_decoupled_keys(dec, ref, long_costs, long_resteer, per_seed))
    if a.only == "all":
        out.update(_no_goal_connection_keys(w))
    for v in out["window"].values():
        v.pop("results", None)
    out["bench_wall_time_s"] = time.perf_counter() - t0
    write_json(a.json, out)
    print(f"{'key':40s} value")
    for k, v in out.items():
        if not isinstance(v, dict):
            print(f"{k:40s} {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
