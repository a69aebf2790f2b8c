"""Cross-validation by experiment of the calibration pipeline, and its report by flight phase.

Flights of one experiment (variant: one reference, one payload, one session) are alike, so leaving one flight out
judges the tubes on a flight whose siblings were fitted. :func:`~flightsamp.calibration.flights.flight_group` names a flight's experiment (its variant
folder, e.g. ``window/SARRTstar``, ``rings1/Opti``, ``Perche/1Ring``) and :func:`group_cross_validation` leaves one
whole group out of the pipeline at a time: the honest estimate of how the tubes do on a new day's experiment.
:func:`phase_report` splits coverage and radius / RMS by the phase of the reference speed (:data:`PHASES`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flightsamp.calibration.flights import FlightSensitivity, group_indices
from flightsamp.calibration.ranges import calibrate_ranges

#: Phases of a flight by its reference speed, m/s: [lower, upper) bounds. The catch of a ring is not a phase of its own:
#: the ring poses of the shared flights are not logged (their README, section 6.2).
PHASES: dict[str, tuple[float, float]] = {"hover": (0.0, 0.1), "transit": (0.1, 0.8), "fast_transit": (0.8, np.inf)}


def flight_phases(f: FlightSensitivity) -> dict[str, np.ndarray]:
    """phase of :data:`PHASES` → (N,) mask of the flight's samples in it (empty when the reference speed is unknown)."""
    if f.ref_speed_m_s is None:
        return {}
    return {p: (f.ref_speed_m_s >= lo) & (f.ref_speed_m_s < hi) for p, (lo, hi) in PHASES.items()}


def phase_report(pairs) -> dict[str, dict]:
    """phase → {n_samples, coverage, mean_radius_m, rms_deviation_m, mean_radius_over_rms_dev,
    nominal_rms_deviation_m, mean_radius_over_nominal_rms_dev} pooled over ``pairs`` of (FlightSensitivity, θ); the
    first RMS is of the deviations from the tubes' centre, the nominal one from the nominal closed loop
    (:attr:`~flightsamp.calibration.flights.FlightSensitivity.dev_nominal_m`); phases without samples are left out."""
    acc: dict[str, list] = {}
    for f, theta in pairs:
        r = f.radii(theta)
        for p, mask in flight_phases(f).items():
            if mask.any():
                acc.setdefault(p, []).append((r[mask], f.dev_m[mask], f.dev_nominal_m[mask]))
    out = {}
    for p, parts in acc.items():
        r = np.concatenate([a for a, _, _ in parts])
        d = np.concatenate([b for _, b, _ in parts])
        dn = np.concatenate([c for _, _, c in parts])
        rms = float(np.sqrt(np.mean(d**2)))
        rms_n = float(np.sqrt(np.mean(dn**2)))
        out[p] = {"n_samples": len(r), "coverage": float(np.mean(np.all(np.abs(d) <= r, axis=1))),
                  "mean_radius_m": float(r.mean()), "rms_deviation_m": rms,
                  "mean_radius_over_rms_dev": float(r.mean() / rms) if rms > 0 else float("inf"),
                  "nominal_rms_deviation_m": rms_n,
                  "mean_radius_over_nominal_rms_dev": float(r.mean() / rms_n) if rms_n > 0 else float("inf")}
    return out


@dataclass(frozen=True)
class GroupCV:
    """Leave-one-group-out cross-validation of the whole calibration pipeline (:func:`group_cross_validation`).

    Every number is measured on flights the fit of their fold did not see: each group of :func:`flight_group` is left
    out in turn, the delay, ranges and margin are chosen on the other groups' flights, and the tubes of that fit are
    judged on the held-out group's flights.

    Attributes
    ----------
    target_coverage : float
    flights : dict flight → {group, coverage, parametric_coverage, mean_radius_over_rms_dev,
        mean_radius_over_nominal_rms_dev, phases}.
    groups : dict group → {flights, train_flights, coverage_min, flights_at_target, n_flights,
        mean_radius_over_rms_dev (mean radius over the group's samples and axes / RMS of their deviations from the
        fold's centre), mean_radius_over_nominal_rms_dev (the same mean radius / RMS of their deviations from the
        nominal closed loop), mean_radius_m, rms_deviation_m, nominal_rms_deviation_m, margin, margin_capped (True when
        the fold's cross-validated margin is the search's cap, :data:`~flightsamp.calibration.ranges.MARGIN_CAP`: no
        scale up to it reaches the target on its inner held-out flights ``margin_capped_flights``), reference_delay_s,
        ranges}.
    coverage_min : float  smallest coverage over all held-out flights.
    flights_at_target : int  held-out flights with coverage ≥ target.
    mean_radius_over_rms_dev : float  pooled over all held-out flights (mean radius / RMS deviation, m / m).
    parametric_only_coverage : float  smallest coverage of the parametric tubes alone at the folds' delays.
    phases : dict phase → :func:`phase_report` pooled over all held-out flights (each flight also has its own
        ``phases``).
    mean_radius_m, rms_deviation_m : float  pooled over all held-out flights (samples and axes), m; the deviation from
        each fold's centre.
    nominal_rms_deviation_m : float  pooled RMS of the same samples' deviations from the nominal closed loop, m.
    mean_radius_over_nominal_rms_dev : float  ``mean_radius_m / nominal_rms_deviation_m``. The denominator is the
        flights' own spread, whatever the centre: a centre moved away from the samples makes the radius and the
        centre's RMS grow alike (``mean_radius_over_rms_dev`` falls toward 1) but not this one; equal to
        ``mean_radius_over_rms_dev`` when every fold's centre is the nominal.
    """

    target_coverage: float
    flights: dict[str, dict]
    groups: dict[str, dict]
    coverage_min: float
    flights_at_target: int
    mean_radius_over_rms_dev: float
    parametric_only_coverage: float
    phases: dict[str, dict] | None = None
    mean_radius_m: float = float("nan")
    rms_deviation_m: float = float("nan")
    nominal_rms_deviation_m: float = float("nan")
    mean_radius_over_nominal_rms_dev: float = float("nan")

    def as_dict(self) -> dict:
        return {"target_coverage": self.target_coverage, "coverage_min": self.coverage_min,
                "flights_at_target": self.flights_at_target, "n_flights": len(self.flights),
                "mean_radius_over_rms_dev": self.mean_radius_over_rms_dev, "mean_radius_m": self.mean_radius_m,
                "rms_deviation_m": self.rms_deviation_m,
                "mean_radius_over_nominal_rms_dev": self.mean_radius_over_nominal_rms_dev,
                "nominal_rms_deviation_m": self.nominal_rms_deviation_m,
                "parametric_only_coverage": self.parametric_only_coverage, "phases": self.phases or {},
                "groups": self.groups, "flights": self.flights}


def group_cross_validation(candidates: dict[float, list[FlightSensitivity]], target: float = 0.95, progress=None,
                           **kw) -> GroupCV:
    """Leave one group (experiment, :func:`flight_group`) out of the whole pipeline (:func:`calibrate_ranges` with
    ``kw``: the delay, the ranges and the margin chosen on the other groups' flights only), judged on every flight of
    the group left out at the delay its fold chose. At least 2 groups. ``progress``: optional callable
    ``progress(folds_done, folds_total)`` called after every fold (one fold per group)."""
    taus = list(candidates)
    if not taus:
        raise ValueError("no reference delays to choose from")
    base = candidates[taus[0]]
    groups = group_indices(base)
    if len(groups) < 2:
        raise ValueError(f"a leave-one-group-out cross-validation needs flights of at least 2 groups, got "
                         f"{len(groups)} ({', '.join(groups)})")
    flights_out: dict[str, dict] = {}
    groups_out: dict[str, dict] = {}
    radii_all, dev2_all, nom2_all, par_cov, held_pairs = [], [], [], [], []
    for g, idx in groups.items():
        held = set(idx)
        train = {t: [f for i, f in enumerate(fl) if i not in held] for t, fl in candidates.items()}
        fit = calibrate_ranges(train, target, **kw)
        zero = np.zeros_like(fit.theta)
        radii, dev2, nom2, cov = [], [], [], []
        for i in idx:
            f_nominal = candidates[fit.reference_delay_s][i]
            f = fit.held_out(f_nominal)   # measured from the fold's centre (the nominal without a fitted centre)
            r = f.radii(fit.theta)
            c = f.coverage(fit.theta)
            pc = f_nominal.coverage(zero)
            flights_out[f.name] = {"group": g, "coverage": c, "parametric_coverage": pc,
                                   "mean_radius_over_rms_dev": float(r.mean() / np.sqrt(np.mean(f.dev_m**2))),
                                   "mean_radius_over_nominal_rms_dev": float(r.mean() / np.sqrt(np.mean(f.dev_nominal_m**2))),
                                   "phases": phase_report([(f, fit.theta)])}
            held_pairs.append((f, fit.theta))
            radii.append(r.ravel())
            dev2.append((f.dev_m**2).ravel())
            nom2.append((f.dev_nominal_m**2).ravel())
            cov.append(c)
            par_cov.append(pc)
        radii, dev2, nom2 = np.concatenate(radii), np.concatenate(dev2), np.concatenate(nom2)
        radii_all.append(radii)
        dev2_all.append(dev2)
        nom2_all.append(nom2)
        groups_out[g] = {
            "flights": [base[i].name for i in idx], "train_flights": [f.name for f in train[taus[0]]],
            "n_flights": len(idx), "coverage_min": float(min(cov)), "flights_at_target": int(sum(c >= target for c in cov)),
            "mean_radius_over_rms_dev": float(radii.mean() / np.sqrt(dev2.mean())), "mean_radius_m": float(radii.mean()),
            "rms_deviation_m": float(np.sqrt(dev2.mean())),
            "mean_radius_over_nominal_rms_dev": float(radii.mean() / np.sqrt(nom2.mean())),
            "nominal_rms_deviation_m": float(np.sqrt(nom2.mean())), "margin": fit.margin,
            "margin_capped": fit.margin_capped, "margin_capped_flights": list(fit.margin_capped_flights),
            "reference_delay_s": fit.reference_delay_s, "ranges": fit.ranges, "centre": fit.centre,
        }
        if progress is not None:
            progress(len(groups_out), len(groups))
    cov_all = [v["coverage"] for v in flights_out.values()]
    radii_all, dev2_all, nom2_all = np.concatenate(radii_all), np.concatenate(dev2_all), np.concatenate(nom2_all)
    return GroupCV(
        target_coverage=target, flights=flights_out, groups=groups_out, coverage_min=float(min(cov_all)),
        flights_at_target=int(sum(c >= target for c in cov_all)),
        mean_radius_over_rms_dev=float(radii_all.mean() / np.sqrt(dev2_all.mean())),
        parametric_only_coverage=float(min(par_cov)), phases=phase_report(held_pairs),
        mean_radius_m=float(radii_all.mean()), rms_deviation_m=float(np.sqrt(dev2_all.mean())),
        nominal_rms_deviation_m=float(np.sqrt(nom2_all.mean())),
        mean_radius_over_nominal_rms_dev=float(radii_all.mean() / np.sqrt(nom2_all.mean())),
    )
