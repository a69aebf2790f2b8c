"""``flightsamp plan MISSION.toml --planner NAME --seed N --time-limit S -o PLAN.json`` (edge module).

``-o`` is required (``--dry-run`` plans and prints the summary without writing a file). Exit codes: 0 plan written
(or, with ``--dry-run``, found), 1 no solution within the budget (one line on stderr; ``--stats`` still written),
2 bad input (unreadable mission, unknown planner or option).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from flightsamp.cli import args as A
from flightsamp.cli.exit_codes import EXIT_BAD_INPUT, EXIT_NO_RESULT, EXIT_OK


def add_plan_parser(subparsers) -> None:
    p = subparsers.add_parser("plan", help="plan a robust trajectory for a mission and write a plan file")
    p.add_argument("mission", type=A.input_file, help="mission file (.toml)")
    from flightsamp.planning.registry import PLANNERS

    p.add_argument("--planner", choices=sorted(PLANNERS), help="planner name (default: the mission's [planner] algorithm)")
    p.add_argument("--seed", type=A.seed, default=None, help="random seed (default: the mission's, else 0)")
    p.add_argument("--time-limit", type=A.positive_float, default=None, help="wall-clock budget, s (default: the mission's)")
    p.add_argument("--max-iterations", type=A.positive_int, default=None, help="iteration budget (runs stopped by it are reproducible)")
    p.add_argument("--cost", choices=("duration", "sensitivity"), default=None,
                   help="objective (default: duration; sensitivity for sasst_star and decoupled)")
    p.add_argument("--cost-convergence", type=A.positive_float, default=None, help="relative improvement that stops optimal planners")
    p.add_argument("--integrator", choices=("euler", "rk2", "rk3", "rk4"), default=None,
                   help="tube integrator, one step per sample (default: rk4, the accurate tubes; the DeepSARRT planners: "
                        "the integrator their learned model was trained on)")
    p.add_argument("--option", type=A.key_value, action="append", default=[], metavar="KEY=VALUE", help="planner option (repeatable)")
    from flightsamp.optimize.registry import optimizer_names

    p.add_argument("--optimize", choices=("none", *optimizer_names("accuracy")), default="none",
                   help="A-Optim (Algorithm 6.1): plan list_d piece by piece, then optimise the accuracy at the list_d states")
    p.add_argument("--optimize-gains", action="store_true", help="A-Optim also optimises the controller gains (50-150 %%)")
    p.add_argument("--optimize-time-limit", type=A.positive_float, default=60.0, help="A-Optim wall-clock budget, s")
    p.add_argument("--optimize-patience", type=A.positive_int, default=50, metavar="N",
                   help="A-Optim stops after N iterations without a 1 %% cost improvement (default 50)")
    p.add_argument("-o", "--output", type=A.output_file, help="plan file to write (JSON); required unless --dry-run")
    p.add_argument("--dry-run", action="store_true", help="plan and print the summary without writing a plan file")
    p.add_argument("--stats", metavar="FILE", type=A.output_file, help="write the run's stats (times included) as JSON")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=run_plan)


def run_plan(args) -> int:
    import numpy as np

    from flightsamp.planning.base import Problem, StopCondition
    from flightsamp.planning.costs import make_cost
    from flightsamp.planning.plan_file import write_plan
    from flightsamp.planning.registry import default_integrator, planner_class
    from flightsamp.worlds import MissionError, load_mission

    if args.output is None and not args.dry_run:   # refused before any work: a plan computed for minutes would be lost
        print("flightsamp plan: no plan file: give -o PLAN.json (or --dry-run to plan without writing one)", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.output is not None and args.dry_run:
        print("flightsamp plan: --dry-run writes no plan file: drop -o or --dry-run", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        mission = load_mission(args.mission)
    except MissionError as e:
        print(f"flightsamp plan: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    name = args.planner or mission.planner.algorithm
    try:
        cls = planner_class(name)
        integrator = args.integrator or default_integrator(name)
        options = dict(args.option)   # (KEY, value) pairs (A.key_value)
        cost_name = args.cost or ("sensitivity" if name in ("sasst_star", "decoupled") else "duration")
        cost = make_cost(cost_name)
        staged = args.optimize != "none" or args.optimize_gains or len(mission.list_d) > 2
        if not staged:
            problem = Problem.from_mission(mission, integrator=integrator, mission_path=str(args.mission))
    except ValueError as e:
        print(f"flightsamp plan: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    seed = mission.planner.seed if args.seed is None else args.seed
    time_limit = mission.planner.time_limit_s if args.time_limit is None else args.time_limit
    conv = mission.planner.cost_convergence if args.cost_convergence is None else args.cost_convergence
    stop = StopCondition(max_iterations=args.max_iterations, time_limit_s=time_limit, cost_convergence=conv)
    if staged:  # Algorithm 6.1 (flightsamp.optimize.aoptim); the stop applies to each list_d piece
        from flightsamp.optimize.aoptim import plan_and_optimize
        from flightsamp.optimize.base import OptimizeStop

        try:
            result, problem, _ = plan_and_optimize(
                mission, cls, np.random.default_rng(seed), stop, cost=cost, options=options,
                optimize="shortcut" if args.optimize == "none" and args.optimize_gains else args.optimize,
                optimize_gains=args.optimize_gains, optimize_stop=OptimizeStop(max_iterations=None, time_limit_s=args.optimize_time_limit,
                                                                                    patience=args.optimize_patience),
                integrator=integrator, mission_path=str(args.mission))
        except (ValueError, TypeError) as e:
            print(f"flightsamp plan: {e}", file=sys.stderr)
            return EXIT_BAD_INPUT
    with problem:
        if not staged:
            try:
                planner = cls(problem, cost=cost, **options)
            except (ValueError, TypeError) as e:
                print(f"flightsamp plan: {e}", file=sys.stderr)
                return EXIT_BAD_INPUT
            result = planner.solve(np.random.default_rng(seed), stop)
        if args.stats:
            Path(args.stats).parent.mkdir(parents=True, exist_ok=True)
            Path(args.stats).write_text(json.dumps({"planner": name, "seed": seed, "status": result.status.name,
                                                    "message": result.message, **result.stats.as_dict()}, indent=2))
        if not result.solved:
            print(f"flightsamp plan: no solution: {result.message}", file=sys.stderr)
            return EXIT_NO_RESULT
        if args.output:
            write_plan(args.output, result, problem, seed=seed, mission_path=str(args.mission))
    if not args.quiet:
        c = result.cost
        print(f"{name} (seed {seed}): {result.message}; duration {c['duration_s']:.3f} s, sensitivity {c['sensitivity_m2s']:.4g} m² s, "
              f"robust {result.robust}, {result.stats.wall_time_s:.2f} s" + (f" -> {args.output}" if args.output else ""))
    return EXIT_OK
