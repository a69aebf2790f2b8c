"""Planner benchmarks at reduced scale (thesis Tables 4.1–4.4, 6.1, 6.2): planning time and Monte Carlo success.

    python tools/bench/planners.py --json OUT.json [--quick] [--plans N] [--rollouts N] [--max-iterations N]

For each planner and seed the window mission is planned with an iteration budget (and a wall-clock cap); every
plan is then flown by ``--rollouts`` closed-loop rollouts with parameters drawn uniformly inside the δp
ellipsoid (the exact closed loop, controller on p_n) and a rollout succeeds when its states stay collision-free
and inside the bounds. Times are medians over the solved plans; success is over all rollouts of solved plans.
The decoupled sub-optimality compares SAShortcut's sensitivity cost with SASST*'s on free space.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path[0] = str(ROOT)  # not tools/bench itself: its modules would shadow the standard library

from flightsamp.planning.base import Problem, StopCondition  # noqa: E402
from flightsamp.planning.registry import planner_class  # noqa: E402
from flightsamp.worlds import load_mission  # noqa: E402


def success_rate(problem, result, rollouts: int, rng) -> float:
    cl = problem.closed_loop
    P = cl.uncertainty.sample_ellipsoid(rng, rollouts)
    sim = cl.simulate(result.desired, P, problem.root_conditions)
    ok = [problem.checker.check_states(sim.q[b]).feasible for b in range(rollouts)]
    return float(np.mean(ok))


def run(problem, name, seeds, max_iterations, time_limit, rollouts, conv=0.05, **options):
    times, succ, costs, solved = [], [], [], 0
    for s in seeds:
        pl = planner_class(name)(problem, **options)
        r = pl.solve(np.random.default_rng(s), StopCondition(max_iterations, time_limit, conv))
        if not r.solved:
            continue
        solved += 1
        times.append(r.stats.wall_time_s)
        costs.append(r.cost)
        if rollouts:
            succ.append(success_rate(problem, r, rollouts, np.random.default_rng(1000 + s)))
    return {
        "plans": len(seeds), "solved": solved,
        "time_s": float(np.median(times)) if times else None,
        "times_s": times,
        "success": float(np.mean(succ)) if succ else None,
        "duration_s": [c["duration_s"] for c in costs],
        "sensitivity_m2s": [c["sensitivity_m2s"] for c in costs],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", required=True)
    ap.add_argument("--quick", action="store_true", help="< 60 s: 3 plans per planner, small budgets")
    ap.add_argument("--plans", type=int, default=None)
    ap.add_argument("--rollouts", type=int, default=30)
    ap.add_argument("--max-iterations", type=int, default=None)
    a = ap.parse_args(argv)
    quick = a.quick
    plans = a.plans or (3 if quick else 10)
    it_basic = a.max_iterations or (12000 if quick else 40000)
    it_star = 1500 if quick else 6000
    tl = 8.0 if quick else 120.0
    seeds = list(range(plans))
    t0 = time.perf_counter()
    out = {"quick": quick, "plans": plans, "rollouts": a.rollouts, "max_iterations": it_basic, "max_iterations_star": it_star,
           "time_limit_s": tl}
    window = load_mission(ROOT / "missions/window.toml")
    with Problem.from_mission(window) as p:
        # warm the kernels (compile/cache load is not planning time)
        planner_class("sarrt")(p).solve(np.random.default_rng(0), StopCondition(5, None))
        names = ("rrt", "sarrt", "randup_rrt") if quick else ("rrt", "sarrt", "lazy_sarrt", "randup_rrt")
        basic = {n: run(p, n, seeds, it_basic, tl, a.rollouts) for n in names}
        n_star = 1 if quick else max(2, plans // 2)
        star = {n: run(p, n, seeds[:n_star], it_star, 5.0 if quick else tl, a.rollouts) for n in ("rrt_star", "sarrt_star")}
        if quick:
            basic["lazy_sarrt"] = {"time_s": None, "success": None, "skipped": "not in --quick"}
    out["window"] = {**basic, **star}
    w = out["window"]
    ratio = lambda x, y: (w[x]["time_s"] / w[y]["time_s"]) if w[x]["time_s"] and w[y]["time_s"] else None
    out.update({
        "window_rrt_time_s": w["rrt"]["time_s"], "window_sarrt_time_s": w["sarrt"]["time_s"],
        "window_robust_over_vanilla": ratio("sarrt", "rrt"),
        "window_rrt_success": w["rrt"]["success"], "window_sarrt_success": w["sarrt"]["success"],
        "window_lazy_sarrt_time_s": w["lazy_sarrt"]["time_s"], "window_lazy_sarrt_success": w["lazy_sarrt"]["success"],
        "window_randup_rrt_time_s": w["randup_rrt"]["time_s"], "window_randup_rrt_success": w["randup_rrt"]["success"],
        "window_rrt_star_time_s": w["rrt_star"]["time_s"], "window_sarrt_star_time_s": w["sarrt_star"]["time_s"],
        "window_robust_star_over_vanilla": ratio("sarrt_star", "rrt_star"),
        "window_rrt_star_success": w["rrt_star"]["success"], "window_sarrt_star_success": w["sarrt_star"]["success"],
    })
    free = load_mission(ROOT / "missions/free_space.toml")
    with Problem.from_mission(free) as p:
        n_ref = 1 if quick else 2
        dec = run(p, "decoupled", seeds[:n_ref], 250 if quick else 1500, tl, 0, shortcut_iterations=200 if quick else 600)
        ref = run(p, "sasst_star", seeds[:n_ref], 4000 if quick else 40000, tl, 0, conv=None)
    out["free_space"] = {"decoupled": dec, "sasst_star": ref}
    if dec["sensitivity_m2s"] and ref["sensitivity_m2s"]:
        out["decoupled_suboptimality"] = float(np.mean(dec["sensitivity_m2s"]) / np.min(ref["sensitivity_m2s"]) - 1.0)
    else:
        out["decoupled_suboptimality"] = None
    out["bench_wall_time_s"] = time.perf_counter() - t0
    Path(a.json).parent.mkdir(parents=True, exist_ok=True)
    Path(a.json).write_text(json.dumps(out, indent=2))
    for k, v in out.items():
        if not isinstance(v, dict):
            print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
