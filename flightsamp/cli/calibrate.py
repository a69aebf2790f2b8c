"""``flightsamp calibrate LOG… --json RANGES.json [--target-coverage 0.95]`` (edge module).

Inputs are MCAP logs of our layout or Genom3 flight folders (the thesis's real flights). Exit codes: 0 ok,
1 no ranges reach the target or a log is partial (damaged, unfinished; ``--allow-partial`` fits on what is left),
2 bad input (one line, no traceback).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from flightsamp.cli import args as A

#: ``--sources``: the keys of :data:`flightsamp.calibration.sources.SOURCE_SETS` (spelt out: this edge module does not
#: import the calibration's numerics to build its parser), ``--parametric``, ``--centre`` and the margins chosen by
#: cross-validation (``--margin``); the calibration bench takes the same choices.
SOURCE_CHOICES = ("shaped", "payload", "thrust", "legacy")
PARAMETRIC_CHOICES = ("thesis", "fitted")
CENTRE_CHOICES = ("nominal", "fitted")
CV_MARGINS = ("loo", "group-loo", "group-l2o")

#: The fewest logs (``loo``) or experiments (``group-loo``, ``group-l2o``: variant folders) a fit with each
#: cross-validated ``--margin`` needs: its inner folds leave one log, one experiment or two out and fit on at least two
#: (:func:`flightsamp.calibration.ranges.loo_margin`, :func:`~flightsamp.calibration.ranges.group_loo_margin`). Each
#: fold of the cross-validation reported fits on one experiment (``--cv group``) or one log (``--cv flight``) fewer and
#: must still hold these counts (:func:`_fold_shortfall`).
MARGIN_MINIMUM: dict[str, tuple[int, str]] = {"loo": (3, "logs"), "group-loo": (3, "experiments"),
                                              "group-l2o": (4, "experiments")}


def add_calibrate_parser(subparsers):
    p = subparsers.add_parser(
        "calibrate",
        help="fit uncertainty ranges (initial state, disturbances) so tubes bound flown logs",
        description="Recompute each flight's tubes with the parametric ranges plus initial-state and disturbance "
        "sources, fit the smallest ranges reaching the target coverage on every flight, report before/after "
        "and leave-one-out coverage.",
    )
    p.add_argument("logs", nargs="+", metavar="LOG", type=A.input_path, help="MCAP flight logs or Genom3 flight folders")
    p.add_argument("--json", metavar="RANGES.json", type=A.output_file, help="write the ranges and the report here")
    p.add_argument("--target-coverage", type=A.float_range(0.0, 1.0, lo_open=True, hi_open=True), default=0.95,
                   help="share of samples inside the tubes (0-1)")
    p.add_argument("--gains", choices=("thesis", "identified"), default="thesis",
                   help="controller gains of the closed loop: the thesis's (default), or least squares on the logs' "
                   "controller data (reported either way when the logs have it)")
    p.add_argument("--dt", type=A.positive_float, default=0.05, help="tube sample period, s (a multiple of the log's)")
    p.add_argument("--sources", choices=SOURCE_CHOICES, default="shaped",
                   help="uncertainty sources: one range per source and axis with settled constant forces, drag and "
                   "initial offsets (shaped, default); the same plus the mass of each ring on the perch (payload); "
                   "plus a settled thrust-coefficient error, constant and per volt of the logged battery (thrust); or "
                   "the first model's shared groups (legacy). Rings on the perch (Perche/<n>Ring flights) are a known "
                   "payload with every choice but legacy")
    p.add_argument("--parametric", choices=PARAMETRIC_CHOICES, default=None,
                   help="parametric sources (mass, CoM, inertia): fitted (default; thesis with --sources legacy) on the "
                   "logs like the other sources, mass and CoM settled at the hover, no floor (the file's parametric δp "
                   "is empty), or thesis: the thesis's ranges kept as a floor the calibration never shrinks (every tube "
                   "contains the thesis's parametric tube)")
    p.add_argument("--centre", choices=CENTRE_CHOICES, default="nominal",
                   help="tubes' centre: the nominal closed loop (default), or moved by a constant force bias (N, world "
                   "ENU, settled) fitted by least squares on the logs; the ranges then cover the spread around it")
    p.add_argument("--method", choices=("lp", "greedy"), default="lp",
                   help="range fit: smallest mean radius by linear programming (default) or per-group bisection")
    p.add_argument("--margin", type=_margin_arg, default="1", metavar="SCALE|loo|group-loo|group-l2o",
                   help="scale >= 1 on the fitted ranges for unseen flights, or 'loo': the smallest scale with which "
                   "every log, left out of a fit on the others, reaches the target (needs "
                   f"{MARGIN_MINIMUM['loo'][0]} logs), or 'group-loo': the same with each experiment (the log's variant "
                   f"folder) left out whole (needs {MARGIN_MINIMUM['group-loo'][0]} experiments), or 'group-l2o': with "
                   f"every pair of experiments left out (needs {MARGIN_MINIMUM['group-l2o'][0]})")
    p.add_argument("--cv", choices=("group", "flight", "none"), default="group",
                   help="cross-validation reported: leave one experiment (variant folder, e.g. window/SARRTstar) out "
                   "(group, default: the headline figure), leave one log out (flight), or none")
    p.add_argument("--reference-delays", type=A.float_list(0.0, "s"), default="0", metavar="S,S,…",
                   help="candidate latencies of the closed loop behind its reference, s (multiples of the log's step, e.g. "
                   "0,0.01,0.02,0.03,0.04): the one whose fit has the smallest tubes is kept (default 0: on time)")
    p.add_argument("--no-loo", action="store_true", help="skip the cross-validation report (same as --cv none)")
    from flightsamp.cli._logs_common import PARTIAL_HELP

    p.add_argument("--allow-partial", action="store_true", help=PARTIAL_HELP)
    p.set_defaults(func=run_calibrate)
    return p


def _load(path: str):
    from flightsamp.logs.flight import read_flight
    from flightsamp.logs.genom import read_genom_flight

    p = Path(path)
    if p.is_dir():
        return read_genom_flight(p)
    if p.is_file():
        return read_flight(p)
    raise ValueError(f"{path}: no such log file or flight folder")


def _margin_arg(text: str) -> float | str:
    """--margin: ``loo``, ``group-loo``, ``group-l2o`` or a finite scale >= 1."""
    if str(text).strip() in CV_MARGINS:
        return str(text).strip()
    try:
        return A.float_range(1.0)(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"--margin must be a finite number >= 1, 'loo', 'group-loo' or 'group-l2o', got {text!r}") from None


def _margin(margin: float | str, n_logs: int, n_groups: int | None = None) -> float | str:
    """``margin``, or ValueError when the logs (``n_logs``) or their experiments (``n_groups``; None: not known yet)
    are fewer than :data:`MARGIN_MINIMUM` asks."""
    if margin not in MARGIN_MINIMUM:
        return margin
    need, unit = MARGIN_MINIMUM[margin]
    if unit == "logs" and n_logs < need:
        raise ValueError(f"--margin {margin} needs at least {need} logs, got {n_logs}")
    if unit == "experiments" and n_groups is not None and n_groups < need:
        raise ValueError(f"--margin {margin} needs logs of at least {need} experiments (variant folders), got {n_groups}")
    return margin


def _fold_shortfall(margin: float | str, sizes: dict[str, int]) -> str:
    """What the leave-one-experiment-out folds lack for ``margin`` ("" when nothing): each fold fits on the logs of
    every experiment but one (``sizes``: experiment → its number of logs), which must hold :data:`MARGIN_MINIMUM`."""
    if margin not in MARGIN_MINIMUM:
        return ""
    need, unit = MARGIN_MINIMUM[margin]
    if unit == "logs":
        return f"{need} training logs in every fold for --margin {margin}" if sum(sizes.values()) - max(sizes.values()) < need else ""
    return f"{need + 1} experiments or more for --margin {margin}" if len(sizes) - 1 < need else ""


def _flights(args):
    """The logs read, partial ones refused (unless ``--allow-partial``), mocap records that are not poses dropped and
    counted by reason, flights whose mocap records repeat an earlier flight's dropped (the first kept,
    :func:`~flightsamp.calibration.flights.drop_duplicate_flights`, one line printed): ``(flights, dropped by flight
    name, margin, {duplicate flight name: the flight kept})``, or an int exit code for a refused partial log.
    ValueError on bad input."""
    from flightsamp.calibration.flights import clean_mocap, drop_duplicate_flights, duplicates_line, flight_group
    from flightsamp.cli._logs_common import partial_refusal

    _margin(args.margin, len(args.logs))
    flights = [_load(p) for p in args.logs]
    margin = _margin(args.margin, len(flights), len({flight_group(f.name) for f in flights}))
    for path, f in zip(args.logs, flights):
        if (refused := partial_refusal("calibrate", path, f, getattr(args, "allow_partial", False))) is not None:
            return refused
    for f in flights:
        if f.desired is None or f.mocap is None:
            raise ValueError(f"{f.name}: the log needs a desired trajectory and mocap poses")
    cleaned = [clean_mocap(f) for f in flights]
    flights, dropped = [c[0] for c in cleaned], {c[0].name: c[1] for c in cleaned}
    flights, duplicates = drop_duplicate_flights(flights)
    if duplicates:
        dropped = {f.name: dropped[f.name] for f in flights}
        print(duplicates_line(duplicates))
        margin = _margin(args.margin, len(flights), len({flight_group(f.name) for f in flights}))
    for f in flights:
        if len(f.mocap) < 2:
            raise ValueError(f"{f.name}: fewer than 2 valid mocap poses")
    return flights, dropped, margin, duplicates


def _closed_loop(args, flights):
    """``(gains, nominal, identified)``: the thesis's or the identified Lee gains and nominal parameters, and the
    identification when every flight has controller logs (else None). ValueError for ``--gains identified`` without."""
    from flightsamp.calibration.gains import identify_gains
    from flightsamp.control.lee import LeeGains
    from flightsamp.dynamics.params import QuadrotorParams

    ident = identify_gains(flights) if all(f.controller is not None for f in flights) else None
    if args.gains == "identified":
        if ident is None:
            raise ValueError("--gains identified needs controller logs in every flight")
        return ident.gains, QuadrotorParams(m=ident.mass_feedforward_kg), ident
    return LeeGains(), QuadrotorParams(), ident


def _sensitivities(args, flights, gains, nominal, model):
    """``(candidates, on_time)``: reference delay → every flight's sensitivities (the delays of
    ``--reference-delays``), and those on time (delay 0: the parametric model's own coverage, reported either way)."""
    from flightsamp.calibration.flights import flight_sensitivity
    from flightsamp.progress import bar

    delays = args.reference_delays   # sorted, finite, >= 0 (A.float_list)
    taus = sorted({0.0, *delays})
    cands = {tau: [] for tau in taus}
    with bar(len(taus) * len(flights), "calibrate: flight sensitivities", unit="flight") as pb:
        for tau in taus:
            for f in flights:
                cands[tau].append(flight_sensitivity(f, gains, nominal, dt_s=args.dt, reference_delay_s=tau, **model))
                pb.update(1)
    on_time = cands[0.0] if 0.0 in delays else cands.pop(0.0)
    return cands, on_time


def _thesis_on_time(args, flights, gains, nominal, on_time):
    """Every flight's sensitivities of the thesis's model on time (the parametric tubes alone that the report's
    ``parametric_coverage_on_time`` judges): ``on_time`` when the parametric model is the thesis's, else computed with
    the thesis's parametric δp (``--parametric fitted`` has no parametric floor)."""
    from flightsamp.calibration.flights import flight_sensitivity
    from flightsamp.calibration.sources import SOURCE_SETS
    from flightsamp.progress import bar

    if args.parametric == "thesis":
        return on_time
    out = []
    with bar(len(flights), "calibrate: the thesis's parametric tubes", unit="flight") as pb:
        for f in flights:
            out.append(flight_sensitivity(f, gains, nominal, dt_s=args.dt, **SOURCE_SETS[args.sources]))
            pb.update(1)
    return out


def _fit_report(args, fit, model, nominal, gains, on_time, dropped, ident) -> dict:
    """The ranges file's content: format, version, the model's groups, parametric δp, nominal, gains, step and
    integrator (what ``load_ranges`` needs to rebuild the tubes: conformance/review/validate --ranges), the fit, the
    parametric tubes alone on time (the thesis's model, ``on_time``: :func:`_thesis_on_time`) and the mocap samples
    dropped."""
    import numpy as np

    from flightsamp.calibration.model import ranges_file_fields
    from flightsamp.dynamics.params import chapter6_uncertainty

    parametric = model["parametric"] if "parametric" in model else chapter6_uncertainty(nominal)
    report = {**ranges_file_fields(model["groups"], parametric, nominal, gains, args.dt, "rk3"),
              "gains_source": args.gains, "sources": args.sources, "parametric_sources": args.parametric,
              **fit.as_dict()}
    report["parametric_coverage_on_time"] = {f.name: f.coverage(np.zeros(len(f.groups))) for f in on_time}
    report["parametric_only_coverage"] = min(report["parametric_coverage_on_time"].values())
    report["dropped_samples"] = {"total": sum(d["total"] for d in dropped.values()), "flights": dropped}
    if ident is not None:
        report["identified_gains"] = ident.as_dict()
    return report


def _print_fit(args, fit, report, dropped) -> None:
    delays = args.reference_delays
    print(f"{'flight':32s} {'parametric':>10s} {'calibrated':>10s}")
    for name in fit.coverage:
        print(f"{name:32s} {report['parametric_coverage_on_time'][name]:10.3f} {fit.coverage[name]:10.3f}")
    print("ranges: " + ", ".join(f"{k} {v:.4g}" for k, v in fit.ranges.items())
          + (f" (margin {fit.margin:.3g} included)" if fit.margin != 1 else ""))
    if fit.centre:
        print("centre (fitted nominal bias): " + ", ".join(f"{k} {v:+.4g}" for k, v in fit.centre.items()))
    print(f"mean radius / RMS deviation: {fit.mean_radius_m / fit.rms_deviation_m:.2f}"
          + (f" (from the nominal closed loop: {fit.mean_radius_m / fit.nominal_rms_deviation_m:.2f})" if fit.centre else "")
          + (f" (reference delay {fit.reference_delay_s * 1e3:.0f} ms)" if len(delays) > 1 or delays[0] else ""))
    if fit.margin_capped:
        print(_capped_line("the fit on every log", fit.margin, fit.margin_capped_flights))
    n_drop = report["dropped_samples"]["total"]
    print(f"mocap samples dropped (not poses): {n_drop} in total" + ("" if not n_drop else ": " + "; ".join(
        f"{k} {d['total']} (" + ", ".join(f"{r} {n}" for part in ("at_import", "here") for r, n in d[part].items()) + ")"
        for k, d in dropped.items() if d["total"])))


def _capped_line(fold: str, margin: float, flights) -> str:
    """The line saying a cross-validated margin is the search's cap (:data:`~flightsamp.calibration.ranges.MARGIN_CAP`)."""
    return (f"margin capped at {margin:g} in {fold}: no margin up to it reaches the target on the inner held-out "
            f"log(s) {', '.join(flights)}")


def _folds(cross_validation, args, cands, margin, n_folds, what, error_label):
    """``cross_validation(cands, target, method=, margin=, progress=)`` under a progress bar of ``n_folds`` folds
    (``what``); its result, or None with its ValueError printed (``error_label``)."""
    from flightsamp.progress import bar

    try:
        with bar(n_folds, f"calibrate: {what}", unit="fold") as pb:
            return cross_validation(cands, args.target_coverage, method=args.method, margin=margin,
                                    limits=getattr(args, "range_limits", None),
                                    progress=lambda done, total: pb.update_to(done))
    except ValueError as e:
        print(f"flightsamp calibrate: {error_label}: {e}", file=sys.stderr)
        return None


def _group_cv(args, cands, flights, margin, report):
    """The leave-one-experiment-out report merged into ``report`` (its headline keys first), printed; ``(report, exit
    code or None)``. Skipped, with a line saying why, when the logs have too few experiments for it."""
    from flightsamp.calibration.crossval import group_cross_validation
    from flightsamp.calibration.flights import group_indices

    sizes = {g: len(idx) for g, idx in group_indices(flights).items()}
    if too_few := _fold_shortfall(margin, sizes):
        print(f"leave-one-experiment-out: skipped (it needs {too_few})")
        return report, None
    if len(sizes) < 2:
        print("leave-one-experiment-out: skipped (the logs are of one experiment; --cv flight leaves one log out)")
        return report, None
    gcv = _folds(group_cross_validation, args, cands, margin, len(sizes), "leave-one-experiment-out", "leave-one-group-out")
    if gcv is None:
        return report, 1
    report = {"group_cv_coverage_min": gcv.coverage_min,
              "group_cv_mean_radius_over_rms_dev": gcv.mean_radius_over_rms_dev,
              "group_cv_flights_at_target": gcv.flights_at_target,
              "parametric_only_coverage": report["parametric_only_coverage"],
              "group_cv_mean_radius_over_nominal_rms_dev": gcv.mean_radius_over_nominal_rms_dev,
              **report, "group_cv": gcv.as_dict()}
    print(f"{'held-out experiment':24s} {'flights':>7s} {'cov. min':>8s} {'>= target':>9s} {'radius/RMS':>10s} "
          f"{'/nom. RMS':>9s}")
    for g, v in gcv.groups.items():
        print(f"{g:24s} {v['n_flights']:7d} {v['coverage_min']:8.3f} {v['flights_at_target']:9d} "
              f"{v['mean_radius_over_rms_dev']:10.2f} {v['mean_radius_over_nominal_rms_dev']:9.2f}")
    for g, v in gcv.groups.items():
        if v["margin_capped"]:
            print(_capped_line(f"the fold holding out {g}", v["margin"], v["margin_capped_flights"]))
    print(f"leave-one-experiment-out: coverage min {gcv.coverage_min:.3f}, {gcv.flights_at_target}/{len(gcv.flights)} "
          f"flights >= {args.target_coverage:g}, mean radius / RMS deviation {gcv.mean_radius_over_rms_dev:.2f} "
          f"(over the RMS deviation from the nominal closed loop {gcv.mean_radius_over_nominal_rms_dev:.2f}; "
          f"parametric only: coverage min {report['parametric_only_coverage']:.3f})")
    return report, None


def _flight_cv(args, cands, flights, margin, report) -> int | None:
    """The leave-one-log-out report added to ``report`` and printed; an exit code when it fails, else None."""
    from flightsamp.calibration.ranges import leave_one_out_calibration

    loo = _folds(leave_one_out_calibration, args, cands, margin, len(flights), "leave-one-out", "leave-one-out")
    if loo is None:
        return 1
    report["leave_one_out"] = loo
    for k, v in loo.items():
        if v["margin_capped"]:
            print(_capped_line(f"the fold holding out {k}", v["margin"], v["margin_capped_flights"]))
    print("leave-one-out coverage: " + ", ".join(f"{k} {v['coverage']:.3f}" for k, v in loo.items()))
    return None


def run_calibrate(args) -> int:
    """Read the logs, compute their sensitivities, fit the ranges, report the cross-validation, write the JSON."""
    from flightsamp.calibration.ranges import calibrate_ranges, physical_range_limits
    from flightsamp.calibration.sources import default_parametric, source_model

    if args.parametric is None:
        args.parametric = default_parametric(args.sources)
    try:
        read = _flights(args)
        if isinstance(read, int):
            return read
        flights, dropped, margin, duplicates = read
        gains, nominal, ident = _closed_loop(args, flights)
        model = source_model(args.sources, args.parametric, args.centre)
        args.range_limits = physical_range_limits(model["groups"], nominal)   # the closed loop's nominal parameters
        cands, on_time = _sensitivities(args, flights, gains, nominal, model)
        thesis = _thesis_on_time(args, flights, gains, nominal, on_time)
    except (ValueError, KeyError, OSError) as e:
        print(f"flightsamp calibrate: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    try:
        fit = calibrate_ranges(cands, args.target_coverage, method=args.method, margin=margin, limits=args.range_limits)
    except ValueError as e:
        print(f"flightsamp calibrate: {e}", file=sys.stderr)
        return 1
    report = _fit_report(args, fit, model, nominal, gains, thesis, dropped, ident)
    report["duplicate_flights"] = duplicates
    _print_fit(args, fit, report, dropped)
    cv = "none" if args.no_loo else args.cv
    if cv == "group":
        report, rc = _group_cv(args, cands, flights, margin, report)
        if rc is not None:
            return rc
    # a leave-one-log-out fold fits on one log fewer: with --margin loo it needs MARGIN_MINIMUM's logs
    if cv == "flight" and len(flights) - 1 >= (MARGIN_MINIMUM["loo"][0] if margin == "loo" else 1):
        if (rc := _flight_cv(args, cands, flights, margin, report)) is not None:
            return rc
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(report, indent=2))
        print(f"ranges written to {args.json}")
    return 0
