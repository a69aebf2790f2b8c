"""``flightsamp demo``: the window mission end to end on embedded defaults (the README's first command).

Each step is one of the public commands, run in-process in order, writing under ``--out`` (default
``out/demo``): plan a robust trajectory with accurate (RK4) tubes and optimise its accuracy and the
controller gains (A-Optim, robust shortcut) → validate it by Monte Carlo in the SIL
simulator (success table and plot) → fly it in the SIL vehicle through the MAVLink bridge with the mocap
feed into an MCAP log (when the bridge is installed) → build the rerun recording. It prints where every
output is. Deterministic for ``--seed`` (the planner runs on an iteration budget).
"""

from __future__ import annotations

import importlib.util
import time
from pathlib import Path

from flightsamp.bundled import missions_dir
from flightsamp.cli import args as A

DEFAULT_MISSION = missions_dir() / "window.toml"  # the bundled missions (package data of a wheel, or the checkout's)


def add_demo_parser(subparsers, run_command):
    """The ``demo`` command; ``run_command(argv) -> exit code`` runs each step (the ``flightsamp`` command in-process)."""
    p = subparsers.add_parser("demo", help="the quick-start job: plan + A-Optim, validate, fly (SIL) and review the window mission",
                              description=__doc__.split("\n\n")[1])
    p.add_argument("--mission", type=A.input_file, default=str(DEFAULT_MISSION), help="mission file (default: the thesis's window experiment)")
    from flightsamp.planning.registry import PLANNERS

    p.add_argument("--planner", choices=sorted(PLANNERS), default="sarrt", help="robust planner (default sarrt)")
    p.add_argument("--seed", type=A.seed, default=0, help="seed of the planner and of the Monte Carlo draws")
    p.add_argument("--max-iterations", type=A.positive_int, default=20000, help="planner iteration budget")
    p.add_argument("--rollouts", type=A.positive_int, default=100, help="Monte Carlo rollouts (≥ 100 for the thesis's tables)")
    p.add_argument("--out", type=A.output_dir, default="out/demo", help="output folder")
    p.add_argument("--no-fly", action="store_true", help="skip the SIL flight")
    p.set_defaults(func=lambda args: run_demo(args, run_command))
    return p


_VERBOSITY: list[str] = []   # the demo's own -q/-v, passed on to every step (logging level only)


def _step(run_command, name: str, argv: list[str]) -> tuple[int, float]:
    t0 = time.perf_counter()
    print(f"\n== {name}: flightsamp {' '.join(argv)}", flush=True)
    rc = run_command(_VERBOSITY + argv)
    return rc, time.perf_counter() - t0


def run_demo(args, run_command) -> int:
    """Runs the demo's steps through ``run_command(argv) -> exit code``; the largest exit code of the steps."""
    quiet = getattr(args, "quiet", False) or getattr(args, "top_quiet", False)
    _VERBOSITY[:] = ["-q"] if quiet else ["-v"] * (getattr(args, "verbose", 0) + getattr(args, "top_verbose", 0))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    plan = out / "window_plan.json"
    report, plot, log, rrd = out / "validation.json", out / "validation.png", out / "flight.mcap", out / "window.rrd"
    t_start = time.perf_counter()
    steps = []
    rc, dt = _step(run_command, "plan", ["plan", args.mission, "--planner", args.planner, "--seed", str(args.seed),
                            "--max-iterations", str(args.max_iterations), "--time-limit", "60", "--integrator", "rk4",
                            "--optimize", "shortcut", "--optimize-gains", "--optimize-time-limit", "20", "-o", str(plan)])
    steps.append(("plan", rc, dt, plan))
    if rc != 0:
        print(f"demo: planning failed (exit {rc})")
        return rc
    rc, dt = _step(run_command, "validate", ["validate", str(plan), "--rollouts", str(args.rollouts), "--seed", str(args.seed),
                                "--executor", "process", "--json", str(report), "--plot", str(plot)])
    steps.append(("validate", rc, dt, report))
    review_input = plan
    if not args.no_fly and importlib.util.find_spec("flightsamp.bridge.fly") is not None:
        # the embedded SIL vehicle in lockstep (the default without --connect): the same flight on any machine, so the
        # default monitor thresholds hold however busy the machine is
        rc, dt = _step(run_command, "fly", ["fly", str(plan), "--mocap", "sil", "--log", str(log)])
        steps.append(("fly (SIL over MAVLink)", rc, dt, log))
        if rc == 0:
            review_input = log
    rc_r, dt = _step(run_command, "review", ["review", str(review_input), "-o", str(rrd)])
    steps.append(("review", rc_r, dt, rrd))
    print(f"\nflightsamp demo finished in {time.perf_counter() - t_start:.1f} s")
    for name, rc, dt, path in steps:
        print(f"  {name:24s} exit {rc}  {dt:6.1f} s  {path}")
    if plot.exists():
        print(f"  validation plot          {plot}")
    print(f"open the recording with: rerun {rrd}")
    return max(rc for _, rc, _, _ in steps)
