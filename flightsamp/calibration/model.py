"""The calibrated model: a fit's uncertainty model and tubes of a trajectory, and the ranges file of
``flightsamp calibrate --json`` (:func:`load_ranges`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flightsamp.calibration.flights import delay_reference, resample_desired
from flightsamp.calibration.ranges import RangeFit
from flightsamp.calibration.sources import SETTLEABLE, SHAPED_SOURCES, SOURCE_GROUPS, extend_uncertainty, settled_conditions
from flightsamp.dynamics.params import QuadrotorParams, UncertainParameters


def uncertainty_with_ranges(parametric: UncertainParameters, fit: RangeFit, nominal: QuadrotorParams,
                            groups: dict[str, tuple[str, ...]] = SOURCE_GROUPS) -> UncertainParameters:
    """The parametric model extended with the calibrated sources (for planning with honest tubes).

    The tubes of the fit are those of this model's closed loop along the reference delayed by
    ``fit.reference_delay_s`` (:func:`delay_reference`), from ``settled_conditions(cl, trajectory, fit.settled)``
    at a start in hover.
    """
    return extend_uncertainty(parametric, nominal, fit.ranges, groups)


def calibrated_tubes(fit: RangeFit, trajectory, parametric: UncertainParameters, nominal: QuadrotorParams, gains,
                     groups: dict[str, tuple[str, ...]] = SHAPED_SOURCES, integrator: str = "rk3", dt_s: float | None = None):
    """The engine's tubes of ``trajectory`` under the calibrated model: :func:`uncertainty_with_ranges`, the
    reference delayed by the fit's latency, the fit's settled sources from the hover equilibrium.
    ``dt_s``: tube step, s (a multiple of the trajectory's; the delay is applied on the trajectory's own grid
    first, as :func:`flight_sensitivity` does); None: the trajectory's grid.

    A fit with a centre (``fit.centre``: nominal biases of settled sources, e.g. a constant force) moves the tubes'
    position centre ``q_n[:, :3]`` by the first-order shift Σ_c Π_c d̄_c of those sources' settled sensitivities (the
    centre the fit measured its flights from); the radii are unchanged.

    Returns the :class:`~flightsamp.sensitivity.closed_loop.TubeResult` (its ``r_q[:, :3]`` are the radii the fit
    was made with) and the closed loop.
    """
    import dataclasses

    from flightsamp.systems.quadrotor import quadrotor_lee

    unc = uncertainty_with_ranges(parametric, fit, nominal, groups)
    traj = delay_reference(trajectory, fit.reference_delay_s)
    if dt_s is not None:
        traj = resample_desired(traj, dt_s)
    centre = {n: v for n, v in fit.centre.items() if v}
    if bad := [n for n in centre if n not in fit.settled]:
        raise ValueError(f"the fit's centre sources {bad} are not settled sources of its model")
    if missing := [n for n in centre if n not in unc.names]:   # a centre source of range 0: no radius, a centre column
        unc = type(unc)(unc.names + tuple(missing), np.append(unc.nominal, nominal.vector(missing)),
                        np.append(unc.delta, np.zeros(len(missing))))
    cl = quadrotor_lee(uncertainty=unc, nominal=nominal, gains=gains, integrator=integrator)
    settled = tuple(n for n in fit.settled if n in unc.names)
    res = cl.tubes(traj, settled_conditions(cl, traj, settled), store_sensitivity=bool(centre))
    if centre:
        q_n = res.q_n.copy()
        q_n[:, 0:3] += sum(res.Pi[:, 0:3, unc.names.index(n)] * v for n, v in centre.items())
        res = dataclasses.replace(res, q_n=q_n)
    return res, cl


#: ``format`` and ``version`` of the JSON that ``flightsamp calibrate --json`` writes (docs/logs.md).
RANGES_FORMAT = "flightsamp-calibrated-ranges"

RANGES_VERSION = 2

INTEGRATORS = ("euler", "rk2", "rk3", "rk4")


class RangesFileError(ValueError):
    """A file that is not a usable ``flightsamp calibrate`` result (one-line message)."""


@dataclass(frozen=True)
class CalibratedModel:
    """Everything needed to recompute the tubes of a calibrated fit: the fit, its source groups, the parametric
    model (δp, SI units), the nominal parameters and Lee gains of the closed loop, its integrator and tube step.

    :meth:`tubes` gives the engine's tubes of a trajectory under this model (:func:`calibrated_tubes`); on a flight
    the fit was made on, at the fit's step, their radii are the fit's (its coverage reproduces).
    """

    fit: RangeFit
    groups: dict[str, tuple[str, ...]]
    parametric: UncertainParameters
    nominal: QuadrotorParams
    gains: object
    dt_s: float
    integrator: str = "rk3"
    path: str = ""

    def tubes(self, trajectory, dt_s: float | None | str = "fit"):
        """(TubeResult, ClosedLoop) of ``trajectory`` (ENU, starting in hover) under the calibrated model.

        ``dt_s="fit"``: the fit's tube step when it is a multiple of the trajectory's, else the trajectory's own grid;
        a number: that step; None: the trajectory's grid.
        """
        if dt_s == "fit":
            k = self.dt_s / trajectory.dt_s
            dt_s = self.dt_s if abs(k - round(k)) < 1e-9 and round(k) >= 1 else None
        return calibrated_tubes(self.fit, trajectory, self.parametric, self.nominal, self.gains, groups=self.groups,
                                integrator=self.integrator, dt_s=dt_s)

    def plan_tubes(self, plan):
        """:meth:`tubes` of a plan's desired trajectory (a :class:`~flightsamp.planning.plan_file.Plan`): when the fit's
        reference delay is not a multiple of the plan's step, on the plan's exact segments resampled at the step / m
        that divides it (:func:`fine_plan_desired`)."""
        from fractions import Fraction

        traj, tau = plan.desired, self.fit.reference_delay_s
        k = tau / traj.dt_s
        if abs(k - round(k)) > 1e-9:
            m = Fraction(k).limit_denominator(1000).denominator
            if not getattr(plan, "segments", None) or abs(k * m - round(k * m)) > 1e-6:
                raise ValueError(f"reference delay {tau:g} s of the ranges is not a multiple of the plan's {traj.dt_s:g} s "
                                 "step and no resampling of its segments divides it")
            traj = fine_plan_desired(plan, traj.dt_s / m)
        return self.tubes(traj)

    def describe(self) -> dict:
        """The model as a JSON-able dict (for reports)."""
        return {"ranges_file": self.path, "ranges": dict(self.fit.ranges), "settled": list(self.fit.settled),
                "centre": dict(self.fit.centre),
                "reference_delay_s": self.fit.reference_delay_s, "integrator": self.integrator, "dt_s": self.dt_s,
                "nominal_mass_kg": self.nominal.m, "gains": {k: list(getattr(self.gains, k)) for k in self.gains.NAMES}}


def fine_plan_desired(plan, dt_s: float):
    """The plan's desired trajectory resampled from its exact segments at ``dt_s`` (s, the plan's step / an integer m):
    every m-th row is the plan's own sample (checked within the plan format's tolerance)."""
    from flightsamp.planning.plan_file import SAMPLE_TOLERANCE
    from flightsamp.trajectory import hold_last

    m = int(round(plan.dt_s / dt_s))
    rows = []
    for sg in plan.segments:
        sp = sg.spline()
        rows.append(hold_last(sp.sample(dt_s).samples, m * (sg.n_samples - (1 if sg.terminal else 0))))
    fine = np.vstack(rows + [plan.desired.samples[-1:]])
    if fine.shape[0] != m * (len(plan.desired) - 1) + 1 or np.max(np.abs(fine[::m] - plan.desired.samples)) > SAMPLE_TOLERANCE:
        raise ValueError(f"the plan's segments do not rebuild its samples at {dt_s:g} s")
    return type(plan.desired)(fine, dt_s, plan.desired.layout, plan.desired.t0_s)


def ranges_file_fields(groups: dict[str, tuple[str, ...]], parametric: UncertainParameters, nominal: QuadrotorParams,
                       gains, dt_s: float, integrator: str) -> dict:
    """The keys ``calibrate --json`` writes besides the fit's so that :func:`load_ranges` can rebuild the model."""
    return {
        "format": RANGES_FORMAT, "version": RANGES_VERSION,
        "groups": {g: list(m) for g, m in groups.items()},
        "parametric": {"names": list(parametric.names), "nominal": [float(x) for x in parametric.nominal],
                       "delta": [float(x) for x in parametric.delta]},
        "nominal_mass_kg": float(nominal.m),
        "gains": {k: [float(x) for x in getattr(gains, k)] for k in gains.NAMES},
        "dt_s": float(dt_s), "integrator": integrator,
    }


def _finite(d: dict, key: str, lo: float = 0.0, lo_open: bool = False) -> float:
    v = d.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v < lo or (lo_open and v == lo):
        raise RangesFileError(f"{key!r} must be a finite number {'>' if lo_open else '>='} {lo:g}, got {v!r}")
    return float(v)


def ranges_from_dict(d, path: str = "") -> CalibratedModel:
    """A :class:`CalibratedModel` from a ``calibrate --json`` result (format and version checked)."""
    from flightsamp.control.lee import LeeGains

    if isinstance(d, dict) and "format" not in d and {"ranges", "coverage", "target_coverage"} <= set(d):
        raise RangesFileError("a calibrate result of an older flightsamp (no format or version, no gains or step): rerun "
                              "flightsamp calibrate LOG... --json RANGES.json to write one --ranges can read")
    if not isinstance(d, dict) or d.get("format") != RANGES_FORMAT:
        found = d.get("format") if isinstance(d, dict) else type(d).__name__
        raise RangesFileError(f"not a flightsamp calibrate result (format {found!r}, expected {RANGES_FORMAT!r}; "
                              "write one with flightsamp calibrate LOG... --json RANGES.json)")
    v = d.get("version")
    if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= RANGES_VERSION:
        raise RangesFileError(f"calibrate result version {v!r} is not supported (this flightsamp reads 1..{RANGES_VERSION})")
    missing = [k for k in ("ranges", "groups", "parametric", "gains", "settled", "reference_delay_s", "nominal_mass_kg",
                           "dt_s", "integrator") if k not in d]
    if missing:
        raise RangesFileError(f"calibrate result lacks {', '.join(missing)}")
    ranges, groups = d["ranges"], d["groups"]
    if not isinstance(ranges, dict) or not isinstance(groups, dict) or not ranges:
        raise RangesFileError("'ranges' and 'groups' must be non-empty objects")
    if set(ranges) != set(groups):
        raise RangesFileError(f"'ranges' names {sorted(ranges)} differ from 'groups' {sorted(groups)}")
    theta = {g: _finite(ranges, g) for g in groups}
    if not all(isinstance(m, list) and m and all(isinstance(n, str) for n in m) for m in groups.values()):
        raise RangesFileError("every group must be a non-empty list of source names")
    groups = {g: tuple(m) for g, m in groups.items()}
    par = d["parametric"]
    try:
        parametric = UncertainParameters(tuple(par["names"]), np.asarray(par["nominal"], dtype=float),
                                         np.asarray(par["delta"], dtype=float))
        if not np.all(np.isfinite(parametric.nominal)):
            raise ValueError("non-finite parametric nominal values")
        nominal = QuadrotorParams(m=_finite(d, "nominal_mass_kg", lo_open=True))
        g = d["gains"]
        if not isinstance(g, dict) or set(g) - set(LeeGains.NAMES):
            raise ValueError(f"'gains' must be an object of {', '.join(LeeGains.NAMES)}")
        gains = LeeGains(**{k: tuple(v) for k, v in g.items()})
        settled = d["settled"]
        if not isinstance(settled, list) or not all(isinstance(n, str) for n in settled):
            raise ValueError("'settled' must be a list of source names")
        members = {n for m in groups.values() for n in m}
        if bad := [n for n in settled if n not in members or n not in SETTLEABLE]:
            raise ValueError(f"settled sources {bad} are not settleable members of the groups")
        centre = d.get("centre", {}) if v >= 2 else {}
        if not isinstance(centre, dict) or any(isinstance(x, bool) or not isinstance(x, (int, float)) or not np.isfinite(x)
                                               for x in centre.values()):
            raise ValueError("'centre' must be an object of source → finite number")
        if bad := [n for n in centre if n not in settled]:
            raise ValueError(f"centre sources {bad} are not settled sources")
        limits = d.get("range_limits", {})
        if not isinstance(limits, dict) or any(isinstance(x, bool) or not isinstance(x, (int, float)) or not np.isfinite(x)
                                               or x < 0 for x in limits.values()):
            raise ValueError("'range_limits' must be an object of group → finite number >= 0")
        if bad := [g for g in limits if g not in groups]:
            raise ValueError(f"range limits of {bad} name no group")
        dt_s = _finite(d, "dt_s", lo_open=True)
        integrator = d["integrator"]
        if integrator not in INTEGRATORS:
            raise ValueError(f"'integrator' must be one of {', '.join(INTEGRATORS)}, got {integrator!r}")
        fit = RangeFit(ranges=theta, target_coverage=float(d.get("target_coverage", float("nan"))),
                       coverage=dict(d.get("coverage", {})), parametric_coverage=dict(d.get("parametric_coverage", {})),
                       mean_radius_m=float(d.get("mean_radius_m", float("nan"))),
                       rms_deviation_m=float(d.get("rms_deviation_m", float("nan"))), method=str(d.get("method", "")),
                       margin=float(d.get("margin", 1.0)), settled=tuple(settled),
                       reference_delay_s=_finite(d, "reference_delay_s"), centre={k: float(x) for k, x in centre.items()},
                       range_limits={g: float(x) for g, x in limits.items()})
        extend_uncertainty(parametric, nominal, {k: 1.0 for k in groups}, groups)   # every source is one the model knows
    except RangesFileError:
        raise
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        key = str(e.args[0]) if e.args else ""
        msg = ((key if " " in key else f"missing {key!r}") if isinstance(e, KeyError) else " ".join(str(e).split()))
        raise RangesFileError(f"calibrate result: {msg}") from None
    return CalibratedModel(fit=fit, groups=groups, parametric=parametric, nominal=nominal, gains=gains, dt_s=dt_s,
                           integrator=integrator, path=str(path))


def load_ranges(path) -> CalibratedModel:
    """Read ``flightsamp calibrate --json`` output; :class:`RangesFileError` (one line, with the path) otherwise."""
    import json

    try:
        d = json.loads(open(path, encoding="utf-8").read())
    except UnicodeDecodeError:
        raise RangesFileError(f"{path}: not a JSON text file") from None
    except json.JSONDecodeError as e:
        raise RangesFileError(f"{path}: not JSON ({e.msg} at line {e.lineno})") from None
    except OSError as e:
        raise RangesFileError(f"{path}: {e.strerror or e}") from None
    try:
        return ranges_from_dict(d, path)
    except RangesFileError as e:
        raise RangesFileError(f"{path}: {e}") from None
