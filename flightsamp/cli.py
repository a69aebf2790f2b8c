"""The ``flightsamp`` command line (edge module: argument parsing and printing only).

Exit codes: 0 ok, 1 no result, 2 bad input (one line on stderr, no traceback). Every option is typed by a validator
of :mod:`flightsamp.cli_args` and checked when the command line is parsed, before any work. An interrupt (Ctrl-C)
is exit 1 with one line; so is an exception no command handles (a bug), unless ``FLIGHTSAMP_TRACEBACK`` is set.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path

import flightsamp
from flightsamp import cli_args as A

EXIT_OK, EXIT_NO_RESULT, EXIT_BAD_INPUT = 0, 1, 2

UNCERTAINTY_PRESETS = ("chapter6", "chapter4-low", "chapter4-high")
#: Input limits of the built-in examples: squared rotor speeds in [0, 10 000] (rad/s)² (thesis §6.2.1),
#: wheel speeds in ±60 rad/s (§4.1.5.1).
INPUT_LIMITS = {"quadrotor_lee": (0.0, 10000.0), "diff_drive_dfl": (-60.0, 60.0)}


def _closed_loop(args):
    from flightsamp.dynamics.params import chapter4_uncertainty, chapter6_uncertainty
    from flightsamp.examples import diff_drive_slalom, quadrotor_figure_eight
    from flightsamp.sensitivity.closed_loop import diff_drive_dfl, quadrotor_lee

    if args.system == "diff_drive":
        return diff_drive_dfl(integrator=args.integrator, substeps=args.substeps), diff_drive_slalom(args.samples, args.dt)
    unc = {
        "chapter6": chapter6_uncertainty,
        "chapter4-low": lambda: chapter4_uncertainty("low"),
        "chapter4-high": lambda: chapter4_uncertainty("high"),
    }[args.uncertainty]()
    return quadrotor_lee(uncertainty=unc, integrator=args.integrator, substeps=args.substeps), quadrotor_figure_eight(args.samples, args.dt)


def _tubes_summary(cl, traj, res, rollouts: int, seed: int) -> dict:
    import numpy as np

    from flightsamp.sensitivity import tubes as T

    pos = res.state_layout["pos"]
    r_pos = res.r_q[:, pos]
    u_min, u_max = INPUT_LIMITS[cl.system.spec.name]
    summary = {
        "system": cl.system.spec.name,
        "uncertain_parameters": dict(zip(cl.uncertainty.names, cl.uncertainty.delta.tolist())),
        "integrator": cl.integrator,
        "substeps": cl.substeps,
        "samples": len(traj),
        "dt_s": traj.dt_s,
        "max_position_radius_m": dict(zip(res.state_layout.components[pos], r_pos.max(0).tolist())),
        "final_position_radius_m": r_pos[-1].tolist(),
        "max_tracking_error_m": float(np.linalg.norm(res.q_n[:, pos] - traj["pos"], axis=1).max()),
        "nominal_input_range": [float(res.u_n.min()), float(res.u_n.max())],
        "max_input_radius": float(res.r_u.max()),
        "input_limits": [u_min, u_max],
        "robust_input_margin": float(min(u_max - (res.u_n + res.r_u).max(), (res.u_n - res.r_u).min() - u_min)),
        "sensitivity_integral_cost_m2s": T.integral_cost(
            T.sensitivity_norm(res.Pi, cl.uncertainty.delta, p=8.0, indices=range(pos.start, pos.stop)), traj.dt_s
        ),
    }
    if rollouts > 0:
        rng = np.random.default_rng(seed)
        P = cl.uncertainty.sample_ellipsoid(rng, rollouts)
        sim = cl.simulate(traj, P)
        dev = np.abs(sim.q[..., pos] - res.q_n[:, pos])
        inside = dev <= 1.05 * r_pos + 1e-12
        ratio = np.where(r_pos > 1e-9, dev / np.maximum(r_pos, 1e-300), 0.0)
        summary["monte_carlo"] = {
            "seed": seed,
            "rollouts": rollouts,
            "position_samples_inside_1.05r": float(inside.mean()),
            "rollouts_always_inside": float(inside.all(axis=(1, 2)).mean()),
            "worst_deviation_over_radius": float(ratio.max()),
        }
    return summary


def _print_summary(s: dict, res) -> None:
    scheme = s["integrator"] if s["integrator"] == "euler" else f"{s['integrator']} x{s['substeps']}"
    print(f"flightsamp {flightsamp.__version__}: tubes of the built-in example ({s['system']}, {s['samples']} samples at {s['dt_s']} s, {scheme})")
    print("uncertain parameters (delta p): " + ", ".join(f"{k} ±{v:.4g}" for k, v in s["uncertain_parameters"].items()))
    print(f"{'t [s]':>7} " + " ".join(f"{'r_' + c + ' [m]':>10}" for c in s["max_position_radius_m"]) + f" {'max r_u':>10}")
    n = len(res.time_s)
    pos = res.state_layout["pos"]
    for k in sorted({0, n // 4, n // 2, 3 * n // 4, n - 1}):
        print(f"{res.time_s[k]:7.2f} " + " ".join(f"{v:10.4f}" for v in res.r_q[k, pos]) + f" {res.r_u[k].max():10.1f}")
    print("max position radius [m]: " + ", ".join(f"{k} {v:.4f}" for k, v in s["max_position_radius_m"].items()))
    print(f"max tracking error of the nominal closed loop [m]: {s['max_tracking_error_m']:.4f}")
    print(f"nominal inputs in [{s['nominal_input_range'][0]:.1f}, {s['nominal_input_range'][1]:.1f}], limits {s['input_limits']}, "
          f"robust margin {s['robust_input_margin']:.1f}")
    print(f"sensitivity integral cost (eq. 4.1-4.2, position block of K_Π, p = 8) [m² s]: {s['sensitivity_integral_cost_m2s']:.3e}")
    mc = s.get("monte_carlo")
    if mc:
        print(f"Monte Carlo (seed {mc['seed']}, {mc['rollouts']} rollouts inside the δp ellipsoid): "
              f"{100 * mc['position_samples_inside_1.05r']:.2f} % of position samples inside 1.05 r, "
              f"{100 * mc['rollouts_always_inside']:.1f} % of rollouts always inside, worst |Δx|/r {mc['worst_deviation_over_radius']:.3f}")


def _cmd_tubes(args) -> int:
    cl, traj = _closed_loop(args)
    res = cl.tubes(traj, store_sensitivity=True)
    summary = _tubes_summary(cl, traj, res, args.rollouts, args.seed)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(summary, indent=2))
    if args.json_stdout:
        print(json.dumps(summary, indent=2))
    else:
        _print_summary(summary, res)
        if args.json:
            print(f"summary written to {args.json}")
    return EXIT_OK


def _add_tubes_args(p, rollouts_default: int) -> None:
    p.add_argument("--system", choices=("quadrotor", "diff_drive"), default="quadrotor")
    p.add_argument("--uncertainty", choices=UNCERTAINTY_PRESETS, default="chapter6", help="δp preset (quadrotor)")
    p.add_argument("--integrator", choices=("euler", "rk2", "rk3", "rk4"), default="euler",
                   help="euler: the thesis's one explicit Euler step per sample; rk2/rk3/rk4: the continuous-time closed loop")
    p.add_argument("--substeps", type=A.int_range(1, 1000), default=1, help="Runge-Kutta sub-steps per sample, 1-1000")
    p.add_argument("--samples", type=A.int_range(2, 100_000), default=100, help="desired samples of the example trajectory, 2-100000")
    p.add_argument("--dt", type=A.float_range(1e-4, 1.0), default=0.05, help="sample period, s, 1e-4-1")
    p.add_argument("--rollouts", type=A.int_range(0, 100_000), default=rollouts_default,
                   help="Monte Carlo rollouts checking the tubes, 0-100000 (0: none)")
    p.add_argument("--seed", type=A.seed, default=0, help="seed of the Monte Carlo parameter draws")
    p.add_argument("--json", metavar="OUT", type=A.output_file, help="also write the summary as JSON to OUT")
    p.add_argument("--json-stdout", action="store_true", help="print the summary as JSON instead of the table")


def _add_verbosity(p, dest_prefix: str = "") -> None:
    """``-q/--quiet`` (warnings and errors only) and ``-v/--verbose`` (debug) logging levels; commands that have their
    own ``-q`` (print nothing but errors) keep it, and it also lowers the logging level."""
    if "-q" not in p._option_string_actions:
        p.add_argument("-q", "--quiet", dest=dest_prefix + "quiet", action="store_true",
                       help="log warnings and errors only (no progress or compile messages)")
    p.add_argument("-v", "--verbose", dest=dest_prefix + "verbose", action="count", default=0, help="log debug messages too")


def _leaf_parsers(p):
    subs = [a for a in p._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield p
    for a in subs:
        for child in dict.fromkeys(a.choices.values()):   # aliases map to the same parser
            yield from _leaf_parsers(child)


class _StderrHandler(logging.StreamHandler):
    """Writes to the current ``sys.stderr`` (replaced by test capture), one ``flightsamp: …`` line per record."""

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value):
        pass

    def format(self, record) -> str:
        level = "" if record.levelno == logging.INFO else record.levelname.lower() + ": "
        return f"flightsamp: {level}{record.getMessage()}"

    def emit(self, record) -> None:
        from flightsamp import progress

        try:
            progress.write(self.format(record))   # above a progress bar while one is drawn
        except Exception:
            self.handleError(record)


_HANDLER = _StderrHandler()


def configure_logging(args: argparse.Namespace) -> int:
    """Sets the level of the ``flightsamp`` and ``sim`` loggers from ``-q``/``-v`` (before or after the command):
    INFO (compile messages, a flight's phases, progress) when stderr is a terminal, else WARNING, so that scripts and
    pipes read only warnings and errors; WARNING with -q, DEBUG with -v. Returns the level."""
    quiet = bool(getattr(args, "quiet", False) or getattr(args, "top_quiet", False))
    verbose = int(getattr(args, "verbose", 0) or 0) + int(getattr(args, "top_verbose", 0) or 0)
    interactive = hasattr(sys.stderr, "isatty") and sys.stderr.isatty()
    level = logging.WARNING if quiet else logging.DEBUG if verbose else logging.INFO if interactive else logging.WARNING
    from flightsamp import progress

    progress.configure(quiet)   # progress bars on stderr: off with -q, else when stderr is a terminal (flightsamp.progress)
    for name in ("flightsamp", "sim"):
        logger = logging.getLogger(name)
        logger.setLevel(level)
        if _HANDLER not in logger.handlers:
            logger.addHandler(_HANDLER)
    return level


def build_parser() -> argparse.ArgumentParser:
    parser = A.OneLineParser(prog="flightsamp", description="Robust motion planning from closed-loop sensitivity.")
    parser.add_argument("--version", action="version", version=f"flightsamp {flightsamp.__version__}")
    _add_verbosity(parser, "top_")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    from flightsamp.demo import add_demo_parser

    add_demo_parser(sub)
    t = sub.add_parser("tubes", help="uncertainty tubes of a built-in example trajectory, optionally checked by Monte Carlo")
    _add_tubes_args(t, rollouts_default=0)
    from flightsamp.worlds.cli import add_mission_parser

    add_mission_parser(sub)
    from flightsamp.planning.cli import add_plan_parser

    add_plan_parser(sub)
    from flightsamp.logs.cli import add_log_parsers

    add_log_parsers(sub)
    from sim.cli import add_validate_parser

    add_validate_parser(sub)
    from flightsamp.calibration.cli import add_calibrate_parser

    add_calibrate_parser(sub)
    from flightsamp.bridge.cli import add_bridge_parsers

    add_bridge_parsers(sub)
    from flightsamp.learning.cli import add_learning_parsers

    add_learning_parsers(sub)
    from flightsamp.bench import add_bench_parser

    add_bench_parser(sub)
    for leaf in _leaf_parsers(parser):
        if leaf is not parser:
            _add_verbosity(leaf)
    return parser


def main(argv=None) -> int:
    from flightsamp.learning import TorchMissingError

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:   # a usage error (one line, exit 2), --help or --version: the code, also in-process
        return e.code if isinstance(e.code, int) else EXIT_BAD_INPUT
    configure_logging(args)
    clash = A.overwritten_input(args)
    if clash:
        print(f"flightsamp {args.command}: {clash}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        A.make_output_folders(args)
    except OSError as e:
        print(f"flightsamp {args.command}: {e.filename}: cannot create the folder ({e.strerror or e})", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        return _dispatch(parser, args)
    except TorchMissingError as e:  # a command (or a .pt model) that needs the flightsamp[learn] extra
        print(f"flightsamp {args.command}: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"flightsamp {args.command}: interrupted", file=sys.stderr)
        return EXIT_NO_RESULT
    except Exception as e:   # a bug of ours: one line and exit 1 too (FLIGHTSAMP_TRACEBACK=1: the traceback)
        if os.environ.get("FLIGHTSAMP_TRACEBACK"):
            raise
        text = " ".join(str(e).split())
        print(f"flightsamp {args.command}: internal error: {type(e).__name__}{': ' + text[:300] if text else ''} "
              "(a bug; FLIGHTSAMP_TRACEBACK=1 shows where)", file=sys.stderr)
        return EXIT_NO_RESULT


def _dispatch(parser, args) -> int:
    if args.command == "demo":
        from flightsamp.demo import run_demo

        return run_demo(args)
    if args.command == "tubes":
        return _cmd_tubes(args)
    if args.command == "mission":
        from flightsamp.worlds.cli import run_mission

        return run_mission(args)
    if args.command == "plan":
        from flightsamp.planning.cli import run_plan

        return run_plan(args)
    if args.command == "validate":
        from sim.cli import run_validate

        return run_validate(args)
    if args.command == "calibrate":
        from flightsamp.calibration.cli import run_calibrate

        return run_calibrate(args)
    if args.command == "bench":
        from flightsamp.bench import run_bench

        return run_bench(args)
    if args.command in ("fly", "sitl"):
        from flightsamp.bridge.cli import run_bridge_command

        return run_bridge_command(args)
    if args.command in ("dataset", "train", "eval-model"):
        from flightsamp.learning.cli import run_learning_command

        return run_learning_command(args)
    from flightsamp.logs.cli import run_log_command

    rc = run_log_command(args)
    if rc is not None:
        return rc
    print("flightsamp: choose a command (see flightsamp --help)", file=sys.stderr)
    return EXIT_BAD_INPUT


if __name__ == "__main__":
    raise SystemExit(main())
