"""Calibration of tubes on the thesis's real flights (issue: tubes that bound real flights).

Flights: every Genom3 flight folder (one holding ``man.log(.xz)``) under ``--flights``, by default the shared
``../shared/data/camp-flights`` beside the repository when it is there (46 flight folders, 45 distinct flights),
else the repository's ``data/camp-flights`` (8). The headline is the cross-validation by experiment
(``flightsamp.calibration.crossval.group_cross_validation``: each variant folder, e.g. ``window/SARRTstar``,
``rings1/Opti``, ``Perche/1Ring``, left out of the whole pipeline in turn, with the margin chosen the same way on
the training groups, ``margin="group-loo"``): ``group_cv_coverage_min`` (every flight of every held-out group;
target ≥ 0.95), ``group_cv_flights_at_target``, ``group_cv_mean_radius_over_rms_dev`` (pooled over the held-out
flights, over the RMS deviation from each fold's centre; target ≤ 2.0) and
``group_cv_mean_radius_over_nominal_rms_dev`` (the same mean radius over the RMS deviation from the nominal closed
loop: the flights' own spread, which a moved centre cannot inflate; equal without a fitted centre, and reported beside
the other ratio in every row below), ``parametric_only_coverage`` beside them, ``group_cv`` per group and flight,
``dropped_samples`` (mocap records that are not poses, by flight and reason), ``duplicate_flights`` (flights whose
mocap records repeat an earlier flight's, dropped: name → the flight kept), ``group_cv_by_margin`` (the same
folds with no margin, the flight ``loo`` margin, the ``group-loo`` one and ``group-l2o``: every pair of training
groups left out; ``--cv-margins``),
``group_cv_tradeoff`` (fixed margins 1.0-2.0 on the held-out experiments at the delay most folds chose:
coverage min, flights at target, mean radius / RMS deviation, mean radius), ``group_cv_mean_radius_m`` and
``group_cv_rms_deviation_m`` (pooled, the deviation from each fold's centre; ``group_cv_nominal_rms_deviation_m`` from
the nominal closed loop). The headline model fits the thesis's
parametric sources (mass, CoM, inertia) as the other sources (``--parametric fitted``, the default here as in
``calibrate``); ``--parametric thesis`` keeps their ranges as a floor, ``--centre fitted`` fits a nominal force bias
on the training flights, ``--centre session`` reports only (key ``session``) the grouped cross-validation of the
session-drift centre (``flightsamp.calibration.session``: the bias predicted from the flight's date);
``--start observed`` adds ``start_observed``: the same grouped cross-validation (and trade-off) of the tubes
conditioned on each flight's first 0.2 s, beside the prior model's headline. ``--quick`` stops there; otherwise
the keys below follow (the flight leave-one-out ones on every flight, with the ``loo`` margin).

``group_cv_phases`` (and each held-out flight's ``phases`` in ``group_cv``): coverage and mean radius / RMS deviation
per phase of the reference speed (hover < 0.1 m/s ≤ transit < 0.8 m/s ≤ fast transit). ``--sources`` picks the model
(``shaped``, ``payload``: plus the mass of each ring on the perch, ``thrust``: plus a settled thrust-coefficient error,
constant and per volt of the logged battery); every model but the legacy one measures the ``Perche/<n>Ring`` flights
from the centre their known ring payload moves.

Prints a table and writes JSON. The calibrated model is the shaped one (``flightsamp.calibration``:
one range per source and axis, constant forces settled at the hover before the start, drag, initial offsets;
smallest-mean-radius fit by linear programming; the closed loop's latency behind its reference chosen among
0-40 ms on the training flights; a leave-one-out margin for unseen flights). Keys:
``parametric_only_coverage`` (min over flights, the thesis's model), ``calibrated_coverage_min`` (fitted on all
flights), ``loo_coverage_min`` (fit on all flights but one, coverage on the one left out; target ≥ 0.95),
``mean_radius_over_rms_dev`` (mean position radius over all samples and axes of the fit on all
flights, over the RMS of the deviations from the nominal closed loop), ``mean_radius_m``, ``margin``, ``reference_delay_s``;
``tradeoff``: ratio and leave-one-out coverage for fixed margins; ``no_delay``: the same model on time;
``legacy``: the first model (shared x/y groups, greedy fit) in the same run; ``bounds``: references for the
ratio (each flight fitted alone: no shared model of these sources does better; a constant radius per flight
and axis; the parametric floor that calibration never goes below); the identified gains with their
residuals, and the model fitted with them.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
import numpy as np  # noqa: E402

from flightsamp.calibration.crossval import group_cross_validation  # noqa: E402
from flightsamp.calibration.flights import (  # noqa: E402
    START_WINDOW_S,
    clean_mocap,
    drop_duplicate_flights,
    duplicates_line,
    flight_sensitivity,
    group_indices,
    observe_start,
)
from flightsamp.calibration.gains import identify_gains  # noqa: E402
from flightsamp.calibration.ranges import calibrate_ranges, fit_ranges, leave_one_out_calibration  # noqa: E402
from flightsamp.calibration.sources import SOURCE_GROUPS, SOURCE_SETS, source_model  # noqa: E402
from flightsamp.cli.calibrate import CENTRE_CHOICES, CV_MARGINS, PARAMETRIC_CHOICES, SOURCE_CHOICES  # noqa: E402
from flightsamp.control.lee import LeeGains  # noqa: E402
from flightsamp.dynamics.params import QuadrotorParams  # noqa: E402
from flightsamp.logs.genom import read_genom_flight  # noqa: E402
from tools.bench._report import write_json  # noqa: E402

SHARED_FLIGHTS = ROOT.parent / "shared" / "data" / "camp-flights"
FLIGHTS = SHARED_FLIGHTS if SHARED_FLIGHTS.is_dir() else ROOT / "data" / "camp-flights"
MARGINS = (1.0, 1.1, 1.2, 1.3, 1.4, 1.5)
DELAYS_S = (0.0, 0.01, 0.02, 0.03, 0.04)
#: the calibrated models of ``--sources`` (``flightsamp calibrate --sources``): groups and settled sources
#: fixed margins of the grouped trade-off (``group_cv_tradeoff``)
MARGINS_GROUP_TRADEOFF = (1.0, 1.1, 1.2, 1.3, 1.4, 1.5, 1.6, 1.8, 2.0)
#: margins of the grouped cross-validation's folds reported in ``group_cv_by_margin`` (the headline: "group-loo")
MARGINS_CV = (1.0, *CV_MARGINS)


def evaluate(cands, target, **fit_kw) -> dict:
    """The pipeline (delay chosen among ``cands``, ranges, margin) fitted on all flights and in leave-one-out."""
    fit = calibrate_ranges(cands, target, **fit_kw)
    loo = leave_one_out_calibration(cands, target, **fit_kw)
    cov = [v["coverage"] for v in loo.values()]
    return {
        "parametric_only_coverage": min(fit.parametric_coverage.values()),
        "calibrated_coverage_min": min(fit.coverage.values()),
        "loo_coverage_min": min(cov),
        "loo_flights_at_target": int(sum(c >= target for c in cov)),
        "mean_radius_over_rms_dev": fit.mean_radius_m / fit.rms_deviation_m,
        "mean_radius_over_nominal_rms_dev": fit.mean_radius_m / fit.nominal_rms_deviation_m,
        "mean_radius_m": fit.mean_radius_m,
        "rms_deviation_m": fit.rms_deviation_m,
        "margin": fit.margin,
        "reference_delay_s": fit.reference_delay_s,
        "loo_coverage": {k: v["coverage"] for k, v in loo.items()},
        "loo_margins": {k: v["margin"] for k, v in loo.items()},
        "loo_reference_delays_s": {k: v["reference_delay_s"] for k, v in loo.items()},
        "ranges": fit.ranges,
    }


def flight_folders(root: Path) -> list[Path]:
    """Every Genom3 flight folder under ``root`` (a folder holding ``man.log`` or ``man.log.xz``), sorted."""
    return sorted({p.parent for p in root.rglob("man.log*") if p.name in ("man.log", "man.log.xz")})


def tradeoff(cands, target, margins) -> list[dict]:
    """Fixed margins: the margin-1 pipeline (delay and ranges chosen on the training flights) scaled by m."""
    fit = calibrate_ranges(cands, target)
    sens = cands[fit.reference_delay_s]
    folds = []
    for i in range(len(sens)):
        f = calibrate_ranges({t: fl[:i] + fl[i + 1 :] for t, fl in cands.items()}, target)
        folds.append((cands[f.reference_delay_s][i], f.theta))
    rms = np.sqrt(np.mean(np.concatenate([f.dev_m.ravel() for f in sens]) ** 2))
    rows = []
    for m in margins:
        radius = float(np.concatenate([f.radii(fit.theta * m).ravel() for f in sens]).mean())
        cov = [f.coverage(th * m) for f, th in folds]
        rows.append({"margin": m, "mean_radius_over_rms_dev": radius / rms, "loo_coverage_min": min(cov),
                     "loo_flights_at_target": int(sum(c >= target for c in cov)), "mean_radius_m": radius})
    return rows


def group_tradeoff(sens, target, margins=MARGINS_GROUP_TRADEOFF) -> list[dict]:
    """Fixed margins on held-out experiments: each group left out, the margin-1 fit (ranges and centre) on the other
    groups' flights ``sens`` (one reference delay) scaled by m, judged on the group's flights from that fold's centre."""
    folds = []
    for idx in group_indices(sens).values():
        held = set(idx)
        fit = fit_ranges([f for i, f in enumerate(sens) if i not in held], target)
        folds.append((fit.theta, [fit.held_out(sens[i]) for i in idx]))
    # the deviations do not depend on the margin
    rms = float(np.sqrt(np.concatenate([(f.dev_m**2).ravel() for _, fl in folds for f in fl]).mean()))
    nominal_rms = float(np.sqrt(np.concatenate([(f.dev_nominal_m**2).ravel() for _, fl in folds for f in fl]).mean()))
    rows = []
    for m in margins:
        radius = float(np.concatenate([f.radii(th * m).ravel() for th, fl in folds for f in fl]).mean())
        cov = [f.coverage(th * m) for th, fl in folds for f in fl]
        rows.append({"margin": m, "coverage_min": min(cov), "flights_at_target": int(sum(c >= target for c in cov)),
                     "mean_radius_over_rms_dev": radius / rms, "mean_radius_over_nominal_rms_dev": radius / nominal_rms,
                     "mean_radius_m": radius, "rms_deviation_m": rms})
    return rows


def print_group_tradeoff(rows, tau) -> None:
    print(f"  held-out trade-off at {tau * 1e3:.0f} ms (fixed margin: coverage min, flights >= target, radius/RMS, "
          "radius/nominal RMS, mean radius cm): " + "; ".join(
              f"{r['margin']:.1f}: {r['coverage_min']:.3f} {r['flights_at_target']} {r['mean_radius_over_rms_dev']:.2f} "
              f"{r['mean_radius_over_nominal_rms_dev']:.2f} {r['mean_radius_m'] * 100:.2f}" for r in rows))


def bounds(sens, target) -> dict:
    """Ratios that no shared model of these sources can beat on these flights."""
    alone = [f.radii(fit_ranges([f], target).theta).ravel() for f in sens]
    const = []
    for f in sens:  # each flight its own constant radius per axis (joint coverage ≥ target)
        a = np.abs(f.dev_m)
        for q in np.linspace(target, 1.0, 201):
            c = np.quantile(a, q, axis=0)
            if np.mean(np.all(a <= c, axis=1)) >= target:
                break
        const.append(np.broadcast_to(c, a.shape).ravel())
    rms = np.sqrt(np.mean(np.concatenate([f.dev_m.ravel() for f in sens]) ** 2))
    floor = np.concatenate([np.sqrt(f.r2_param).ravel() for f in sens])
    return {
        "ratio_each_flight_fitted_alone": float(np.concatenate(alone).mean() / rms),
        "ratio_constant_radius_per_flight": float(np.concatenate(const).mean() / rms),
        "ratio_parametric_floor": float(floor.mean() / rms),
    }


def flight_arguments(description: str) -> argparse.ArgumentParser:
    """A parser with the options every calibration bench takes: ``--json``, ``--flights``, ``--target``, ``--delays``."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--flights", type=Path, default=FLIGHTS)
    ap.add_argument("--target", type=float, default=0.95)
    ap.add_argument("--delays", type=lambda t: tuple(float(x) for x in t.split(",")), default=DELAYS_S,
                    help="candidate reference delays, s, comma-separated (default 0,0.01,0.02,0.03,0.04)")
    return ap


def parse_args(argv=None) -> argparse.Namespace:
    ap = flight_arguments(__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="the headline (grouped cross-validation) only")
    ap.add_argument("--sources", choices=tuple(k for k in SOURCE_CHOICES if k != "legacy"), default="shaped",
                    help="the calibrated model's sources (as flightsamp calibrate --sources; default shaped)")
    ap.add_argument("--cv-margins", type=lambda t: tuple(x if x in CV_MARGINS else float(x) for x in t.split(",")),
                    default=MARGINS_CV, metavar="M,M,…",
                    help="margins of the grouped cross-validation's folds reported in group_cv_by_margin (default "
                    "1,loo,group-loo,group-l2o; the headline is group-loo either way)")
    ap.add_argument("--parametric", choices=PARAMETRIC_CHOICES, default="fitted",
                    help="the parametric sources (m, CoM, J): fitted on the flights as the other sources (mass and CoM "
                    "settled; default: the best model measured on held-out experiments), or the thesis's ranges kept "
                    "as a floor; as flightsamp calibrate --parametric")
    ap.add_argument("--centre", choices=(*CENTRE_CHOICES, "session"), default="nominal",
                    help="the tubes' centre: the nominal closed loop (default), or moved by a nominal force bias fitted "
                    "on the training flights (as flightsamp calibrate --centre); session: the force bias predicted "
                    "from the flight's date by the session-drift model (flightsamp.calibration.session; grouped "
                    "cross-validation only, JSON key session)")
    ap.add_argument("--start", choices=("prior", "observed"), default="prior",
                    help="observed: also report (key start_observed, beside the prior model's headline) the tubes "
                    "conditioned on each flight's measured start: the settled force that holds its deviation over the "
                    f"first {START_WINDOW_S} s centres its tube, those samples are not judged")
    return ap.parse_args(argv)


@dataclass(frozen=True)
class FlightsRead:
    """The flights a bench reads (:func:`read_flights`).

    Attributes
    ----------
    flights : the flights kept, mocap cleaned (:func:`~flightsamp.calibration.flights.clean_mocap`), sorted by folder.
    dropped : flight name → its mocap records that are not poses (``clean_mocap``'s counts), for the flights kept.
    duplicates : dropped flight name → the flight kept whose mocap records it repeats
        (:func:`~flightsamp.calibration.flights.drop_duplicate_flights`).
    """

    flights: list
    dropped: dict[str, dict]
    duplicates: dict[str, str]


def read_flights(root: Path) -> FlightsRead | None:
    """Every Genom3 flight folder under ``root`` read, mocap cleaned, flights whose mocap records repeat an earlier
    one's dropped (printed on one line); None, with a line on stderr, when there is none."""
    dirs = flight_folders(root)
    if not dirs:
        print(f"no flight folders under {root}", file=sys.stderr)
        return None
    cleaned = [clean_mocap(read_genom_flight(d)) for d in dirs]
    flights, duplicates = drop_duplicate_flights([c[0] for c in cleaned])
    if duplicates:
        print(duplicates_line(duplicates))
    names = {f.name for f in flights}
    return FlightsRead(flights, {c[0].name: c[1] for c in cleaned if c[0].name in names}, duplicates)


def candidates(flights, gains, nominal, delays, **model) -> dict:
    """reference delay → every flight's sensitivities (``model``: the flight_sensitivity keywords)."""
    return {tau: [flight_sensitivity(f, gains, nominal, reference_delay_s=tau, **model) for f in flights] for tau in delays}


def bench_source_model(args) -> dict:
    """The flight_sensitivity keywords of ``--sources``, ``--parametric`` and ``--centre`` (and the centre columns that
    ``--start observed`` needs)."""
    centre = "fitted" if args.centre in ("fitted", "session") or args.start == "observed" else "nominal"
    return source_model(args.sources, args.parametric, centre)


def without_centre(cands) -> dict:
    """The candidates with their centre columns dropped (a fit keeps the nominal centre)."""
    import dataclasses

    return {t: [dataclasses.replace(f, centre_sources=(), centre_unit=None) for f in fl] for t, fl in cands.items()}


def tradeoff_delay(gcv, cands) -> float:
    """The reference delay most folds of ``gcv`` chose (the first candidate on a tie)."""
    chosen = [v["reference_delay_s"] for v in gcv.groups.values()]
    return max(cands, key=chosen.count)


def start_observed(args, cands) -> dict:
    """The grouped cross-validation of the start-conditioned tubes (:func:`observe_start` on every flight, training and
    held out), printed; JSON ``start_observed``."""
    obs = {t: [observe_start(f) for f in fl] for t, fl in cands.items()}
    gcv = group_cross_validation({t: [o.flight for o in ob] for t, ob in obs.items()}, args.target, margin="group-loo")
    first = next(iter(obs.values()))
    out = {"coverage_min": gcv.coverage_min, "flights_at_target": gcv.flights_at_target,
           "mean_radius_over_rms_dev": gcv.mean_radius_over_rms_dev,
           "mean_radius_over_nominal_rms_dev": gcv.mean_radius_over_nominal_rms_dev, "mean_radius_m": gcv.mean_radius_m,
           "rms_deviation_m": gcv.rms_deviation_m, "nominal_rms_deviation_m": gcv.nominal_rms_deviation_m,
           "window_s": START_WINDOW_S,
           "excluded_samples": int(sum(o.n_excluded for o in first)),
           "judged_samples": int(sum(len(o.flight.time_s) for o in first)),
           "start_centre_N": {o.flight.name: [float(x) for x in o.centre] for o in first}, "group_cv": gcv.as_dict()}
    tau = tradeoff_delay(gcv, obs)
    out["tradeoff_reference_delay_s"] = tau
    out["tradeoff"] = group_tradeoff([o.flight for o in obs[tau]], args.target)
    print(f"start observed (first {START_WINDOW_S} s, {out['excluded_samples']} samples not judged): coverage min "
          f"{gcv.coverage_min:.3f}, {gcv.flights_at_target}/{len(gcv.flights)} flights >= target, mean radius / RMS "
          f"deviation {gcv.mean_radius_over_rms_dev:.3f} (over the RMS from the nominal "
          f"{gcv.mean_radius_over_nominal_rms_dev:.3f})")
    print_group_tradeoff(out["tradeoff"], tau)
    return out


def headline(args, flights, dropped, cands, shaped):
    """The grouped cross-validation (margin group-loo) and the parametric tubes alone: ``(head dict, GroupCV, the
    sensitivities on time)``."""
    gcv = group_cross_validation(cands, args.target, margin="group-loo")
    on_time = cands[0.0] if 0.0 in cands else candidates(flights, LeeGains(), QuadrotorParams(), (0.0,), **shaped)[0.0]
    thesis = on_time if args.parametric == "thesis" else candidates(flights, LeeGains(), QuadrotorParams(), (0.0,),
                                                                    **SOURCE_SETS[args.sources])[0.0]
    head = {
        "group_cv_coverage_min": gcv.coverage_min, "group_cv_flights_at_target": gcv.flights_at_target,
        "group_cv_mean_radius_over_rms_dev": gcv.mean_radius_over_rms_dev,
        "group_cv_mean_radius_over_nominal_rms_dev": gcv.mean_radius_over_nominal_rms_dev,
        # the thesis's model: parametric tubes from zero sensitivity, reference on time
        "parametric_only_coverage": min(f.coverage(np.zeros(len(f.groups))) for f in thesis),
        "group_cv_mean_radius_m": gcv.mean_radius_m, "group_cv_rms_deviation_m": gcv.rms_deviation_m,
        "group_cv_nominal_rms_deviation_m": gcv.nominal_rms_deviation_m,
        "sources": args.sources, "parametric": args.parametric, "centre": args.centre, "group_cv_phases": gcv.phases,
        "n_flights": len(flights), "n_groups": len(gcv.groups),
        "dropped_samples": {"total": sum(d["total"] for d in dropped.values()), "flights": dropped},
    }
    return head, gcv, on_time


def print_headline(args, flights, head, gcv) -> None:
    print(f"{len(flights)} flights in {len(gcv.groups)} experiments under {args.flights}; mocap samples dropped: "
          f"{head['dropped_samples']['total']}")
    print(f"{'held-out experiment':24s} {'flights':>7s} {'cov. min':>8s} {'>= target':>9s} {'radius/RMS':>10s} "
          f"{'/nom. RMS':>9s} {'margin':>6s}")
    for g, v in gcv.groups.items():
        print(f"{g:24s} {v['n_flights']:7d} {v['coverage_min']:8.3f} {v['flights_at_target']:9d} "
              f"{v['mean_radius_over_rms_dev']:10.2f} {v['mean_radius_over_nominal_rms_dev']:9.2f} {v['margin']:6.2f}")
    for g, v in gcv.groups.items():
        if v["margin_capped"]:
            print(f"margin capped at {v['margin']:g} in the fold holding out {g}: no margin up to it reaches the target "
                  f"on {', '.join(v['margin_capped_flights'])}")
    print(f"{'group_cv_coverage_min':34s} {gcv.coverage_min:9.3f}  >= 0.95")
    print(f"{'group_cv_flights_at_target':34s} {gcv.flights_at_target:9d}  {len(flights)}")
    print(f"{'group_cv_mean_radius_over_rms_dev':34s} {gcv.mean_radius_over_rms_dev:9.3f}  <= 2.0")
    print(f"{'  ..._over_nominal_rms_dev':34s} {gcv.mean_radius_over_nominal_rms_dev:9.3f}  <= 2.0")
    print(f"{'parametric_only_coverage (thesis)':34s} {head['parametric_only_coverage']:9.3f}")
    for p, v in gcv.phases.items():
        print(f"  phase {p:13s} {v['n_samples']:6d} samples: coverage {v['coverage']:.3f}, mean radius / RMS deviation "
              f"{v['mean_radius_over_rms_dev']:.2f} (from the nominal {v['mean_radius_over_nominal_rms_dev']:.2f})")


def by_margin(args, cands, gcv, n_flights) -> dict:
    """The same folds with the margin chosen otherwise: none, leave one training flight out, leave one training group
    out (printed)."""
    out = {}
    for m in args.cv_margins:
        c = gcv if m == "group-loo" else group_cross_validation(cands, args.target, margin=m)
        out[str(m)] = {"coverage_min": c.coverage_min, "flights_at_target": c.flights_at_target,
                       "mean_radius_over_rms_dev": c.mean_radius_over_rms_dev,
                       "mean_radius_over_nominal_rms_dev": c.mean_radius_over_nominal_rms_dev,
                       "margins": {g: v["margin"] for g, v in c.groups.items()}}
        print(f"  margin {str(m):>9s}: coverage min {c.coverage_min:.3f}, {c.flights_at_target}/{n_flights} flights "
              f">= target, mean radius / RMS deviation {c.mean_radius_over_rms_dev:.3f} (from the nominal "
              f"{c.mean_radius_over_nominal_rms_dev:.3f})")
    return out


def full_report(args, flights, cands, on_time, shaped, head, out):
    """Beyond ``--quick``: the flight leave-one-out of the model, the trade-off of fixed margins, the model on time, the
    legacy model, the bounds and the identified gains. ``(out, main model's evaluation, trade-off rows, ident)``."""
    ident = identify_gains(flights)
    main_ = evaluate(cands, args.target, margin="loo")
    out.update({k: main_[k] for k in ("calibrated_coverage_min", "loo_coverage_min", "loo_flights_at_target",
                                      "mean_radius_over_rms_dev", "mean_radius_over_nominal_rms_dev", "mean_radius_m",
                                      "margin", "reference_delay_s")})
    out["model"] = {"sources": list(shaped["groups"]), "settled": list(shaped["settled"]), "method": "lp", "margin": "loo",
                    "reference_delays_s": list(args.delays), "gains": "thesis", **main_}
    rows = tradeoff(cands, args.target, MARGINS)
    rows.append({"margin": "loo", **{k: main_[k] for k in ("mean_radius_over_rms_dev", "loo_coverage_min",
                                                          "loo_flights_at_target", "mean_radius_m")}})
    out["tradeoff"] = rows
    out["no_delay"] = evaluate({0.0: on_time}, args.target, margin="loo")
    out["parametric_only_coverage"] = head["parametric_only_coverage"]
    legacy = candidates(flights, LeeGains(), QuadrotorParams(), (0.0,), groups=SOURCE_GROUPS, payload_rings=0)
    out["legacy"] = evaluate(legacy, args.target, method="greedy")
    out["bounds"] = bounds(cands[main_["reference_delay_s"]], args.target)
    id_cands = candidates(flights, ident.gains, QuadrotorParams(m=ident.mass_feedforward_kg), args.delays, **shaped)
    out["identified_gains"] = {**ident.as_dict(), "model": evaluate(id_cands, args.target, margin="loo")}
    return out, main_, rows, ident


def print_full(out, main_, rows, ident, n_flights) -> None:
    nd, lg, idm = out["no_delay"], out["legacy"], out["identified_gains"]["model"]
    print("\nleave one flight out (optimistic: a held-out flight's siblings are fitted)")
    print(f"{'metric':34s} {'shaped':>9s} {'no delay':>9s} {'legacy':>9s} {'ident.':>9s}  target")
    for key, tgt in (("calibrated_coverage_min", ""), ("loo_coverage_min", ">= 0.95"),
                     ("loo_flights_at_target", f"{n_flights}"), ("mean_radius_over_rms_dev", ""),
                     ("mean_radius_over_nominal_rms_dev", ""),
                     ("mean_radius_m", ""), ("margin", ""), ("reference_delay_s", "")):
        print(f"{key:34s} {main_[key]:9.3f} {nd[key]:9.3f} {lg[key]:9.3f} {idm[key]:9.3f}  {tgt}")
    print("\ntrade-off (shaped, thesis gains, delay chosen on the training flights): margin, ratio, LOO min coverage, "
          "flights >= target, mean radius m")
    for r in rows:
        m = r["margin"] if isinstance(r["margin"], str) else f"{r['margin']:.1f}"
        print(f"  {m:>5s}  {r['mean_radius_over_rms_dev']:.3f}  {r['loo_coverage_min']:.3f}  {r['loo_flights_at_target']}"
              f"  {r['mean_radius_m']:.4f}")
    print("bounds (no shared model beats these):", {k: round(v, 3) for k, v in out["bounds"].items()})
    print("ranges:", {k: round(v, 4) for k, v in main_["ranges"].items() if v > 0})
    print("identified k_x", [round(x, 2) for x in ident.gains.k_x], "k_v", [round(x, 2) for x in ident.gains.k_v],
          "k_R", [round(x, 3) for x in ident.gains.k_R], "k_w", [round(x, 3) for x in ident.gains.k_omega],
          f"m_c {ident.mass_feedforward_kg:.3f} kg, thrust R² {ident.force_r2:.3f}, torque R² {[round(float(x), 3) for x in ident.torque_r2]}")



def session_report(args, flights, cands) -> dict:
    """``--centre session``: the grouped cross-validation of the session-drift centre (margin group-loo), printed;
    JSON ``session``. None, with a line on stderr, when a flight has no date."""
    from flightsamp.calibration.session import flight_day, session_group_cross_validation

    try:
        days = {f.name: flight_day(f) for f in flights}
    except ValueError as e:
        print(e, file=sys.stderr)
        return None
    res = session_group_cross_validation(cands, days, args.target, margin="group-loo")
    print(f"{'held-out experiment':24s} {'flights':>7s} {'cov. min':>8s} {'>= target':>9s} {'radius cm':>9s} "
          f"{'r/RMS nom.':>10s} {'margin':>6s} {'tau d':>6s}")
    for g, v in res["groups"].items():
        print(f"{g:24s} {v['n_flights']:7d} {v['coverage_min']:8.3f} {v['flights_at_target']:9d} "
              f"{v['mean_radius_m'] * 100:9.2f} {v['mean_radius_over_nominal_rms_dev']:10.2f} {v['margin']:6.2f} "
              f"{v['drift']['tau_days']:6.1f}")
    print(f"session centre: coverage min {res['coverage_min']:.3f}, {res['flights_at_target']}/{res['n_flights']} "
          f"flights >= target, mean radius {res['mean_radius_m'] * 100:.2f} cm, over the RMS deviation from the tube's "
          f"centre {res['mean_radius_over_rms_dev']:.2f}, from the nominal closed loop "
          f"{res['mean_radius_over_nominal_rms_dev']:.2f} (<= 2.0)")
    return res


def main(argv=None) -> int:
    args = parse_args(argv)
    t0 = time.perf_counter()
    c0 = time.process_time()
    if (read := read_flights(args.flights)) is None:
        return 2
    flights, dropped = read.flights, read.dropped
    out: dict = {"flights_dir": str(args.flights), "flights": [f.name for f in flights], "duplicate_flights": read.duplicates}
    shaped = bench_source_model(args)
    cands = candidates(flights, LeeGains(), QuadrotorParams(), args.delays, **shaped)
    if args.centre == "session":
        if (res := session_report(args, flights, cands)) is None:
            return 2
        out = {**out, "centre": "session", "parametric": args.parametric, "sources": args.sources,
               "reference_delays_s": list(args.delays), "session": res,
               "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}
        print(f"wall {out['wall_s']:.1f} s, cpu {out['cpu_s']:.1f} s")
        write_json(args.json, out)
        return 0
    observed_cands = cands if args.start == "observed" else None
    if args.centre == "nominal" and args.start == "observed":
        cands = without_centre(cands)
    head, gcv, on_time = headline(args, flights, dropped, cands, shaped)
    print_headline(args, flights, head, gcv)
    head["group_cv_by_margin"] = by_margin(args, cands, gcv, len(flights))
    tau = tradeoff_delay(gcv, cands)
    head["group_cv_tradeoff_reference_delay_s"] = tau
    head["group_cv_tradeoff"] = group_tradeoff(cands[tau], args.target)
    print_group_tradeoff(head["group_cv_tradeoff"], tau)
    if observed_cands is not None:
        head["start_observed"] = start_observed(args, observed_cands)
    if args.quick:
        out = {**head, **out, "group_cv": gcv.as_dict(), "reference_delays_s": list(args.delays),
               "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}
        print(f"wall {out['wall_s']:.1f} s, cpu {out['cpu_s']:.1f} s")
        write_json(args.json, out)
        return 0
    out["group_cv"] = gcv.as_dict()
    out, main_, rows, ident = full_report(args, flights, cands, on_time, shaped, head, out)
    out["wall_s"] = time.perf_counter() - t0
    out["cpu_s"] = time.process_time() - c0
    out = {**head, **out}
    first = (*head, "flights", "calibrated_coverage_min", "loo_coverage_min", "loo_flights_at_target",
             "mean_radius_over_rms_dev", "mean_radius_over_nominal_rms_dev", "mean_radius_m", "margin", "reference_delay_s")
    out = {**{k: out[k] for k in first}, **{k: v for k, v in out.items() if k not in first}}
    print_full(out, main_, rows, ident, len(flights))
    print(f"wall {out['wall_s']:.1f} s, cpu {out['cpu_s']:.1f} s")
    write_json(args.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
