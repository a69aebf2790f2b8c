"""``flightsamp validate PLAN.json``: Monte Carlo validation of a plan in the SIL simulator (edge module).

Wire into the ``flightsamp`` parser with ``add_validate_parser(subparsers)``; the handler is
``run_validate(args) -> exit code`` (0 ok, 1 success rate below ``--min-success``, 2 bad input).
The plan file is read by :func:`flightsamp.planning.plan_file.load_plan`, imported only when used.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path

from flightsamp.cli import args as A
from flightsamp.cli._logs_common import load_ranges_arg
from flightsamp.cli.exit_codes import EXIT_BAD_INPUT, EXIT_NO_RESULT, EXIT_OK

#: simulation and controller rates: above 100 kHz a rollout of a few seconds is millions of steps
RATE_HZ = A.float_range(0.0, 100_000.0, lo_open=True, unit="Hz")
#: a two-sided confidence level
CI_LEVEL = A.float_range(0.5, 1.0, lo_open=True, hi_open=True)
#: a lower bound of a success probability to reach
LOWER_BOUND = A.float_range(0.0, 1.0, lo_open=True, hi_open=True)
#: ``--draw-from``: the uncertainty the rollouts draw from with ``--ranges``
DRAW_FROM = ("calibrated", "plan")


def add_validate_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("validate", help="Monte Carlo validation of a plan in the SIL simulator",
                              description="Simulate a plan under drawn parameters (mass, CoM, inertia, rotor "
                              "coefficients; with --ranges, the calibrated model's sources) with the controller in the loop; "
                              "report success, collisions, saturation, rings and tube coverage (docs/validate.md).")
    p.add_argument("plan", type=A.input_file, help="plan file (JSON)")
    p.add_argument("--rollouts", type=A.positive_int, default=100,
                   help="rollouts (default 100); with --until-ci-lower, the size of each batch")
    p.add_argument("--seed", type=A.seed, default=0)
    p.add_argument("--json", metavar="REPORT.json", type=A.output_file, help="write the report")
    p.add_argument("--plot", metavar="REPORT.png", type=A.plot_file, help="plot the rollouts on the world and the deviations against the tubes")
    p.add_argument("--executor", choices=("serial", "process", "dask"), default="process",
                   help="a local process pool (default), dask (a LocalCluster, or --scheduler), or in-process")
    p.add_argument("--workers", type=A.positive_int, default=None, help="processes (default: CPU count)")
    p.add_argument("--scheduler", metavar="ADDRESS", type=A.dask_address,
                   help="an existing Dask scheduler, e.g. tcp://host:8786 (refused, exit 2, when it does not answer within 3 s)")
    p.add_argument("--draws", choices=("ellipsoid", "box"), default=None,
                   help="where the true parameters are drawn (default: the plan's uncertainty set, model.uncertainty.set)")
    p.add_argument("--rate-hz", type=RATE_HZ, default=500.0, help="simulation rate, Hz, (0, 100000]")
    p.add_argument("--integrator", choices=("rk4", "euler"), default="rk4")
    p.add_argument("--controller-rate-hz", type=RATE_HZ, default=500.0, help="controller rate, Hz, (0, 100000]")
    p.add_argument("--motor-tau-s", type=A.nonnegative_float, default=0.0, help="motor time constant, s (0: instantaneous)")
    p.add_argument("--mocap-latency-s", type=A.float_range(0.0, 10.0), default=0.0, help="mocap latency, s, 0-10")
    p.add_argument("--mocap-pos-sigma-m", type=A.nonnegative_float, default=0.0, help="mocap position noise (standard deviation), m")
    p.add_argument("--mocap-att-sigma-rad", type=A.nonnegative_float, default=0.0, help="attitude noise (the diff drive: heading θ), rad")
    p.add_argument("--hold-s", type=A.float_range(0.0, 3600.0), default=None,
                   help="time simulated at the goal after the plan, s, 0-3600 (default 1 for a quadrotor, 0 for a diff drive: DFL cannot stop)")
    p.add_argument("--goal-tolerance-m", type=A.positive_float, default=None,
                   help="success radius at the goal, m (default 0.10 quadrotor, 0.25 diff drive)")
    p.add_argument("--chunk-size", type=A.positive_int, default=50, help="rollouts per task")
    p.add_argument("--no-collisions", action="store_true", help="skip the collision check")
    p.add_argument("--min-success", type=A.fraction, default=None, help="exit 1 when the success rate is below (0-1)")
    p.add_argument("--ci-level", type=CI_LEVEL, default=0.95,
                   help="confidence level of the two-sided Clopper-Pearson intervals, (0.5, 1) (default 0.95)")
    p.add_argument("--until-ci-lower", type=LOWER_BOUND, default=None, metavar="LEVEL",
                   help="draw batches of --rollouts until the success rate's lower confidence bound reaches LEVEL, (0, 1), "
                        "or --max-rollouts are spent (docs/validate.md)")
    p.add_argument("--max-rollouts", type=A.positive_int, default=2000, help="budget of --until-ci-lower (default 2000)")
    p.add_argument("--ranges", metavar="RANGES.json", type=A.input_file,
                   help="validate the calibrated model that flightsamp calibrate --json wrote: draw its sources and judge "
                        "tube coverage against its tubes, recomputed on the plan (docs/validate.md)")
    p.add_argument("--draw-from", choices=DRAW_FROM, default=None,
                   help="what the rollouts draw with --ranges: the calibrated model's sources (default) or the plan's "
                        "parametric uncertainty (judged against the calibrated tubes all the same)")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=run_validate)
    return p


def _load_plan(path):
    from flightsamp.planning.plan_file import load_plan

    return load_plan(path)


def _gains(g, system: str = "quadrotor"):
    """The gains dataclass of ``system`` from a plan's gains (the dataclass itself, a dict of per-axis values, or a vector)."""
    from flightsamp.systems.registry import get_system

    sys_ = get_system(system)
    if isinstance(g, sys_.gains_type):
        return g
    if isinstance(g, dict):
        return sys_.gains_type(**{k: tuple(float(x) for x in v) if isinstance(sys_.default_gains[k], tuple) else float(v)
                                  for k, v in g.items()})
    return sys_.gains_type.from_vector(g)


def mission_path(plan, plan_path) -> Path:
    """The mission file of a plan: its ``mission_path``, resolved against the plan's folder when relative and not
    found from the working folder."""
    mpath = Path(plan.mission_path)
    if not mpath.is_absolute() and not mpath.exists():
        mpath = Path(plan_path).resolve().parent / mpath
    return mpath


def problem_from_plan(plan, plan_path, goal_tolerance_m: float | None = None):
    """A :class:`~flightsamp.sim.monte_carlo.ValidationProblem` from a loaded plan (its mission, desired trajectory,
    gains, uncertainty, nominal parameters and tubes); a relative ``mission_path`` resolves against the plan's folder."""
    from flightsamp.sim.monte_carlo import ValidationProblem
    from flightsamp.worlds import load_mission

    mpath = mission_path(plan, plan_path)
    mission = load_mission(mpath, check_collisions=False)
    system = getattr(plan, "system", mission.system)
    if system != mission.system:
        raise ValueError(f"the plan is for a {system}, its mission {mission.name} for a {mission.system}")
    gains = _gains(plan.gains, system) if getattr(plan, "gains", None) is not None else mission.controller_gains()
    unc = getattr(plan, "uncertainty", None) or mission.uncertainty
    return ValidationProblem(mission, plan.desired, gains, unc, nominal=getattr(plan, "params", None),
                             q_n=getattr(plan, "q_n", None), r_q=getattr(plan, "r_q", None), goal_tolerance_m=goal_tolerance_m)


def calibrated_problem(problem, model, plan=None, draws: str = "calibrated", scale: float = 1.0):
    """``problem`` with its q_n and r_q replaced by the tubes of the calibrated ``model``
    (:class:`~flightsamp.calibration.model.CalibratedModel`) on the plan's desired trajectory, at the desired samples,
    and (``draws="calibrated"``) its uncertainty, nominal and settled start by the model's (:func:`calibrated_draws`,
    ranges × ``scale``); ``draws="plan"`` keeps the plan's parametric uncertainty.

    The fit's reference delay is applied on a grid it divides: the plan's own, or the plan's segments resampled
    finer (:meth:`~flightsamp.calibration.model.CalibratedModel.plan_tubes`); the tubes are computed at the fit's
    step when the grid divides it, then linearly interpolated onto the desired samples."""
    import dataclasses

    import numpy as np

    from flightsamp.systems.registry import get_system

    if draws not in DRAW_FROM:
        raise ValueError(f"draws must be one of {DRAW_FROM}, got {draws!r}")
    if not isinstance(model.nominal, get_system(problem.system).params_type):
        raise ValueError(f"calibrated ranges are a quadrotor model; this plan is for a {problem.system}")
    res, _ = model.plan_tubes(plan) if plan is not None else model.tubes(problem.desired)
    t = problem.desired.time_s
    interp = lambda a: np.column_stack([np.interp(t, res.time_s, a[:, i]) for i in range(a.shape[1])])  # noqa: E731
    problem = dataclasses.replace(problem, q_n=interp(res.q_n), r_q=interp(res.r_q))
    return problem if draws == "plan" else with_draws(problem, calibrated_draws(model, problem.nominal, scale))


def with_draws(problem, cd: CalibratedDraws):
    """``problem`` drawing the calibrated sources ``cd`` (:func:`calibrated_draws`): its uncertainty, nominal, settled
    start and mirrored sources."""
    import dataclasses

    return dataclasses.replace(problem, uncertainty=cd.uncertainty, nominal=cd.nominal, settled=cd.settled,
                               mirrored=cd.mirrored)


@dataclass(frozen=True)
class CalibratedDraws:
    """What the rollouts of ``validate --ranges`` draw: the calibrated model's sources the SIL quadrotor represents.

    Attributes
    ----------
    uncertainty : UncertainParameters   the drawn sources: names, centres (the plan's nominal values, moved by the fit's
        ``centre``; initial-state offsets 0) and ranges (the file's parametric δp and θ_g of every member of a group
        with a positive range, SI units; one ellipsoid Δpᵀ W⁻¹ Δp ≤ 1, W = diag(θ²), as the calibrated tubes').
    settled : tuple of str   the drawn sources the fit settles: each rollout starts at the hover equilibrium they hold.
    mirrored : tuple of str   drawn sources of nominal 0 that are non-negative (the drag c_drag): drawn as |Δ|.
    nominal : QuadrotorParams   the plan's nominal parameters with the fit's centre (the nominal rollout's body).
    undrawn : dict   source → why the rollouts do not draw it (``calibrated.undrawn`` of the report).
    """

    uncertainty: object
    settled: tuple[str, ...]
    mirrored: tuple[str, ...]
    nominal: object
    undrawn: dict

    def describe(self) -> dict:
        u = self.uncertainty
        return {"draws": "calibrated", "drawn": dict(zip(u.names, (float(x) for x in u.delta))),
                "settled_start": list(self.settled), "mirrored": list(self.mirrored), "undrawn": dict(self.undrawn)}


def calibrated_draws(model, nominal, scale: float = 1.0) -> CalibratedDraws:
    """The sources of the calibrated ``model`` (:class:`~flightsamp.calibration.model.CalibratedModel`) the SIL quadrotor
    draws, around the plan's ``nominal`` (QuadrotorParams) and ranges × ``scale`` (1: the model's uncertainty set).

    Drawn: the parametric δp of the file and every member of a group with a positive range that is a body parameter of
    the simulator (mass, CoM, inertia, rotor coefficients, external force f_ext (N, world ENU) and torque (N m, body FLU),
    linear drag c_drag (N s/m)) or an initial-state offset. Not drawn (``undrawn``): the per-flight pseudo-sources
    (``ring_mass_kg``, ``k_f_per_volt``: chain rules that a trajectory's tubes leave out), a positive quantity (mass,
    inertia, k_f) whose range reaches 0 (no rigid body: the rollouts keep its nominal value, a section of the tubes'
    ellipsoid, inside it), and the reference delay (a fixed shift of the reference, not a range)."""
    import numpy as np

    from flightsamp.calibration.sources import PSEUDO_SOURCES
    from flightsamp.dynamics.params import QUADROTOR_INITIAL_OFFSET_NAMES, QUADROTOR_NONNEGATIVE_NAMES, QUADROTOR_POSITIVE_NAMES, UncertainParameters
    from flightsamp.sim.rigid_body import BODY_FIELDS

    if not (math.isfinite(scale) and scale > 0):
        raise ValueError(f"the scale of the calibrated ranges must be positive, got {scale!r}")
    centre = {n: float(v) for n, v in model.fit.centre.items() if v}
    nominal = nominal.with_values(list(centre), [getattr(nominal, n) + v for n, v in centre.items()]) if centre else nominal
    names, nom, delta, mirrored, undrawn = [], [], [], [], {}

    def add(n: str, theta: float) -> None:
        if n in PSEUDO_SOURCES:
            undrawn[n] = ("a per-flight pseudo-source (the chain rule of parameter columns for a known payload or the "
                          "battery voltage): a trajectory's tubes leave it out")
            return
        offset = n in QUADROTOR_INITIAL_OFFSET_NAMES
        if not offset and n not in BODY_FIELDS:
            undrawn[n] = "not a parameter of the SIL quadrotor"
            return
        base = 0.0 if offset else float(getattr(nominal, n))
        # a positive quantity (QUADROTOR_POSITIVE_NAMES) whose range reaches 0 is not drawn; a non-negative one of
        # nominal 0 is drawn as |Δ| (the physical half of the set), of 0 < nominal < range not drawn
        nonneg, r = n in QUADROTOR_NONNEGATIVE_NAMES, scale * theta
        if (n in QUADROTOR_POSITIVE_NAMES or (nonneg and base > 0)) and r >= base:
            undrawn[n] = (f"its range ±{r:.4g} reaches {n} {'<' if nonneg else '≤'} 0 "
                          f"(nominal {base:.4g}), which no rigid body has: the rollouts keep the nominal value")
            return
        if nonneg and base == 0:
            mirrored.append(n)
        names.append(n)
        nom.append(base)
        delta.append(r)

    for n, d in zip(model.parametric.names, model.parametric.delta):
        if d > 0:
            add(n, float(d))
    for g, members in model.groups.items():
        theta = float(model.fit.ranges.get(g, 0.0))
        if theta > 0:
            for n in members:
                add(n, theta)
    if model.fit.reference_delay_s > 0:
        undrawn["reference_delay_s"] = ("a fixed delay of the reference, not a range: the rollouts and the nominal "
                                        "rollout fly the plan's reference undelayed (the tubes' radii are those along "
                                        "the delayed reference)")
    unc = UncertainParameters(tuple(names), np.array(nom), np.array(delta))
    settled = tuple(n for n in model.fit.settled if n in unc.names)
    return CalibratedDraws(unc, settled, tuple(mirrored), nominal, undrawn)


def closed_loop_mismatch(model, problem) -> str | None:
    """A warning when the calibrated ``model``'s closed loop (nominal mass, Lee gains), which its tubes are computed
    with, is not the plan's, which the rollouts fly (``problem``: a quadrotor ValidationProblem); None when they agree."""
    import numpy as np

    diffs = []
    if not np.isclose(model.nominal.m, problem.nominal.m, rtol=1e-9, atol=0.0):
        diffs.append(f"nominal mass {model.nominal.m:g} kg vs the plan's {problem.nominal.m:g} kg")
    if not np.allclose(np.asarray(model.gains.vector(), dtype=float), np.asarray(problem.gains.vector(), dtype=float),
                       rtol=1e-9, atol=0.0):
        diffs.append("Lee gains differ from the plan's")
    if not diffs:
        return None
    return ("the calibrated tubes are those of the ranges' closed loop, the rollouts fly the plan's: "
            + "; ".join(diffs))


def _ci(d: dict) -> str:
    return f"{100 * d['level']:g} % CI {100 * d['lower']:.1f}–{100 * d['upper']:.1f} %"


def _print(s: dict) -> None:
    pct = lambda x: "n/a" if x is None else f"{100 * x:.1f} %"  # noqa: E731
    print(f"{s['mission']}: {s['rollouts']} rollouts of {s['duration_s']:.2f} s (seed {s['seed']}, {s['executor']}, "
          f"{s['workers']} workers) in {s['wall_s']:.1f} s" + (f"; plan hash {s['plan_hash']}" if s.get("plan_hash") else ""))
    ci = s["success_ci"]
    print(f"  success {pct(s['success_rate'])} ({ci['successes']}/{ci['n']}, {_ci(ci)})   collision {pct(s['collision_rate'])}"
          f"   saturation {pct(s['saturation_rate'])}   goal {pct(s['goal_rate'])}")
    if (q := s.get("sequential")) is not None:
        how = "reached" if q["stopped"] == "reached" else "not reached: budget spent"
        print(f"  sequential: lower bound ≥ {q['until_ci_lower']:g} {how} after {q['looks']} batches of {q['batch']}; "
              f"the interval is nominal (approximate under the stopping rule); a bound valid under it: {q['valid_lower']:.3f}")
    if "ring_success_rate" in s:
        rings = ", ".join(f"{k} {pct(v)}" for k, v in s["ring_catch_rate"].items())
        print(f"  rings caught {pct(s['ring_success_rate'])} ({rings})")
    if s["tube_coverage"] is not None:
        window = "" if s.get("tube_window", "whole plan") == "whole plan" else f" ({s['tube_window']})"
        if s.get("tube_source") == "calibrated":
            window += f" [calibrated tubes of {s['calibrated']['ranges_file']}]"
        worst = "inf" if s["worst_tube_ratio"] is None else f"{s['worst_tube_ratio']:.3f}"
        print(f"  inside the tubes {pct(s['tube_coverage'])}{window} ({_ci(s['tube_coverage_ci'])})   worst |dq|/r = {worst}")
    fails = {k: v for k, v in s["outcomes"].items() if k != "success" and v}
    if fails:
        print("  failures: " + ", ".join(f"{k} {v}" for k, v in fails.items()))


def run_validate(args) -> int:
    from flightsamp.sim.monte_carlo import MonteCarloConfig, SequentialRule, default_sim_config, run_monte_carlo
    from flightsamp.sim.simulator import MocapModel, SimConfig
    from flightsamp.worlds import MissionError

    if args.scheduler and (why := A.check_reachable(args.scheduler)):
        print(f"flightsamp validate: {why}", file=sys.stderr)
        return EXIT_BAD_INPUT
    calibrated = None
    draw_from = getattr(args, "draw_from", None)
    if draw_from is not None and not getattr(args, "ranges", None):
        print("flightsamp validate: --draw-from needs --ranges RANGES.json (without it the rollouts draw the plan's "
              "uncertainty)", file=sys.stderr)
        return EXIT_BAD_INPUT
    if getattr(args, "ranges", None) and (calibrated := load_ranges_arg("validate", args.ranges)) is None:
        return EXIT_BAD_INPUT
    draw_from = draw_from or "calibrated"
    try:
        plan = _load_plan(args.plan)
        problem = problem_from_plan(plan, args.plan, args.goal_tolerance_m)
        draws = None
        if calibrated is not None:
            problem = calibrated_problem(problem, calibrated, plan, draws="plan")
            if draw_from == "calibrated":
                draws = calibrated_draws(calibrated, problem.nominal)
                problem = with_draws(problem, draws)
        hold_s = default_sim_config(problem.system).hold_s if args.hold_s is None else args.hold_s
        sim = SimConfig(rate_hz=args.rate_hz, integrator=args.integrator, controller_rate_hz=args.controller_rate_hz,
                        motor_tau_s=args.motor_tau_s, hold_s=hold_s,
                        mocap=MocapModel(latency_s=args.mocap_latency_s, pos_sigma_m=args.mocap_pos_sigma_m,
                                         att_sigma_rad=args.mocap_att_sigma_rad))
        config = MonteCarloConfig(sim=sim, draws=args.draws or problem.uncertainty.set, chunk_size=args.chunk_size,
                                  check_collisions=not args.no_collisions)
        problem.simulator(sim).grid(problem.desired)
    except (OSError, ValueError, KeyError, TypeError, MissionError) as e:
        print(f"flightsamp validate: {args.plan}: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    executor = "dask" if args.scheduler else args.executor
    sequential = None
    if args.until_ci_lower is not None:
        sequential = SequentialRule(args.until_ci_lower, args.max_rollouts, args.ci_level)

    def on_batch(n, k, ci):
        if sequential is not None and not args.quiet:
            print(f"  {n} rollouts: {k} succeeded, {100 * ci.level:g} % lower bound {ci.lower:.3f} "
                  f"(target {sequential.until_lower:g})", file=sys.stderr)

    report = run_monte_carlo(problem, args.rollouts, args.seed, config=config, executor=executor, workers=args.workers,
                             scheduler=args.scheduler, sequential=sequential, level=args.ci_level, on_batch=on_batch)
    if getattr(plan, "content_hash", ""):
        report.summary["plan_hash"] = plan.content_hash  # the hash fly logs and review prints (docs/plans.md)
    report.summary["mission_path"] = str(mission_path(plan, args.plan).resolve())   # review's world (docs/validate.md)
    report.summary["tube_source"] = "plan" if calibrated is None else "calibrated"
    if calibrated is not None:
        report.summary["calibrated"] = calibrated.describe()
        if (why := closed_loop_mismatch(calibrated, problem)) is not None:
            report.summary.setdefault("warnings", []).append(why)
        report.summary["calibrated"].update(draws.describe() if draws is not None else {"draws": "plan"})
    if args.json:
        report.to_json(args.json)
    if args.plot:
        from flightsamp.sim.plot import plot_report

        plot_report(report, problem.mission, args.plot)
    if not args.quiet:
        _print(report.summary)
    for w in report.warnings:   # shown with -q too
        print(f"flightsamp validate: WARNING: {w}", file=sys.stderr)
    if args.min_success is not None and report.success_rate < args.min_success:
        return EXIT_NO_RESULT
    return EXIT_OK
