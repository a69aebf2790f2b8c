"""``flightsamp tubes``: uncertainty tubes of a built-in example trajectory, optionally checked by Monte Carlo."""

from __future__ import annotations

import json
from pathlib import Path

import flightsamp
from flightsamp import progress
from flightsamp.cli import args as A
from flightsamp.cli.exit_codes import EXIT_OK

UNCERTAINTY_PRESETS = ("chapter6", "chapter4-low", "chapter4-high")


def _quadrotor_example(args):
    from flightsamp.dynamics.params import chapter4_uncertainty, chapter6_uncertainty
    from flightsamp.examples import quadrotor_figure_eight
    from flightsamp.systems.quadrotor import quadrotor_lee

    unc = {
        "chapter6": chapter6_uncertainty,
        "chapter4-low": lambda: chapter4_uncertainty("low"),
        "chapter4-high": lambda: chapter4_uncertainty("high"),
    }[args.uncertainty]()
    return quadrotor_lee(uncertainty=unc, integrator=args.integrator, substeps=args.substeps), quadrotor_figure_eight(args.samples, args.dt)


def _diff_drive_example(args):
    from flightsamp.examples import diff_drive_slalom
    from flightsamp.systems.diff_drive import diff_drive_dfl

    return diff_drive_dfl(integrator=args.integrator, substeps=args.substeps), diff_drive_slalom(args.samples, args.dt)


#: the built-in example of each system (``--system``): its closed loop and reference trajectory
EXAMPLES = {"quadrotor": _quadrotor_example, "diff_drive": _diff_drive_example}


def _closed_loop(args):
    return EXAMPLES[args.system](args)


#: rollouts per :meth:`ClosedLoop.simulate` call of the Monte Carlo check: the bar advances once per chunk
MC_CHUNK = 8


def _monte_carlo_positions(cl, traj, P, pos):
    """Positions (rollouts, samples, position components) [m] of the closed loop with true parameters ``P`` (rollouts, n_p), simulated
    in chunks of :data:`MC_CHUNK` rows with a progress bar. Every rollout is integrated on its own (one row of the batch
    kernel), so the chunks give the same numbers as one call over all of ``P``."""
    import numpy as np

    parts = []
    with progress.bar(len(P), "tubes: Monte Carlo", unit="rollout") as b:
        for i in range(0, len(P), MC_CHUNK):
            parts.append(cl.simulate(traj, P[i:i + MC_CHUNK]).q[..., pos])
            b.update(len(parts[-1]))
    return np.concatenate(parts)


def _tubes_summary(cl, traj, res, rollouts: int, seed: int) -> dict:
    import numpy as np

    from flightsamp.sensitivity import tubes as T

    pos = res.state_layout["pos"]
    r_pos = res.r_q[:, pos]
    u_min, u_max = cl.system.default_input_limits   # (lo, hi) per input, the System's input unit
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
        P = cl.uncertainty.sample_ellipsoid(rng, rollouts)   # every draw first: the chunks do not change the draw order
        dev = np.abs(_monte_carlo_positions(cl, traj, P, pos) - res.q_n[:, pos])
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
    p.add_argument("--system", choices=tuple(EXAMPLES), default="quadrotor")
    p.add_argument("--uncertainty", choices=UNCERTAINTY_PRESETS, default="chapter6", help="δp preset (quadrotor)")
    p.add_argument("--integrator", choices=("euler", "rk2", "rk3", "rk4"), default="rk4",
                   help="euler: the thesis's one explicit Euler step per sample; rk2/rk3/rk4: the continuous-time closed loop")
    p.add_argument("--substeps", type=A.int_range(1, 1000), default=1, help="Runge-Kutta sub-steps per sample, 1-1000")
    p.add_argument("--samples", type=A.int_range(2, 100_000), default=100, help="desired samples of the example trajectory, 2-100000")
    p.add_argument("--dt", type=A.float_range(1e-4, 1.0), default=0.05, help="sample period, s, 1e-4-1")
    p.add_argument("--rollouts", type=A.int_range(0, 100_000), default=rollouts_default,
                   help="Monte Carlo rollouts checking the tubes, 0-100000 (0: none)")
    p.add_argument("--seed", type=A.seed, default=0, help="seed of the Monte Carlo parameter draws")
    p.add_argument("--json", metavar="OUT", type=A.output_file, help="also write the summary as JSON to OUT")
    p.add_argument("--json-stdout", action="store_true", help="print the summary as JSON instead of the table")


def add_tubes_parser(subparsers) -> None:
    t = subparsers.add_parser("tubes", help="uncertainty tubes of a built-in example trajectory, optionally checked by Monte Carlo")
    _add_tubes_args(t, rollouts_default=0)
    t.set_defaults(func=_cmd_tubes)
