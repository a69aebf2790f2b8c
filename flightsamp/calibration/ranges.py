"""Calibration of uncertainty ranges from flown logs: the range fit (issue: tubes that bound real flights).

The sources are :mod:`flightsamp.calibration.sources`, the flights' sensitivities
:mod:`flightsamp.calibration.flights`, the cross-validation by experiment :mod:`flightsamp.calibration.crossval`,
the calibrated model and its file :mod:`flightsamp.calibration.model`.

Fitting
-------
:func:`fit_ranges` minimises the mean tube radius over all samples and axes subject to "at least
``target`` of the samples of *every* flight inside the tube on all three axes": in the variances
v_g = θ_g² the constraints dev² ≤ r²(v) are linear, the mean radius is concave, so each step solves a
linear programme (HiGHS) with the objective linearised at the current radii (majorise-minimise), and the
samples allowed outside (the 1 − target share of each flight) are re-chosen as the worst-fitting ones
between steps (``method="lp"``, default). ``method="greedy"`` is the first bisection-per-group shrink.
``margin`` scales the ranges to generalise to unseen flights: a number ≥ 1, or ``"loo"`` for the smallest
scale with which every flight of the training set, left out of an inner fit, reaches the target
(a cross-validated margin from the spread across flights), ``"group-loo"`` for the same with whole groups
left out, or ``"group-l2o"`` with every pair of groups left out (each inner fit one group short of the fit it scales).

Physical limits
---------------
A source that is a physical parameter with a limit (:data:`PHYSICAL_LIMIT_SOURCES`: mass, inertia and thrust
coefficient are positive; the centre of mass lies inside the rotors, |x_c| < l) gets an upper bound on its range,
:func:`physical_range_limits`: θ ≤ :data:`PHYSICAL_RANGE_SHARE` × the distance from its nominal value to that limit
(the nominal value for m, J, k_f; the arm length l for x_cx, x_cy). The bounds are variable bounds of the linear
programme (v_g ≤ θ_max²) and of the greedy shrink's start, so the fit is the best under them; the samples no ranges
under the bounds bring inside count against each flight's 1 − target share. A margin scales the ranges and is then
capped at the same bounds (``min(s θ, θ_max)`` in the fit and in every inner fold of a cross-validated margin), so a
file never holds a range past its bound; what the cap costs shows in the coverage.

Flights with centre sources (:attr:`~flightsamp.calibration.flights.FlightSensitivity.centre_sources`) are first
measured from their fitted centre (:func:`~flightsamp.calibration.flights.fit_centre`, least squares on the flights of
that fit, refitted in every inner fold of a margin), and the ranges cover the spread around it.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linprog

from flightsamp.calibration.flights import FlightSensitivity, fit_centre, group_indices
from flightsamp.dynamics.params import QuadrotorParams

#: Largest fitted range of a physically limited source, as a share of the distance from its nominal value to the
#: limit. 0.5 keeps every drawn value at least half-way from the limit (m, J, k_f ≥ half their nominal; |x_c| ≤ l/2,
#: the near rotors then carry 3× the far ones' hover thrust) and is 5–7× the thesis's chapter 6 ranges (δm 7 %,
#: δJ 10 %, δx_c 3 cm = 0.13 l): room for what the logs show beyond the thesis's δp, not a basis for shapes the
#: position barely sees (a first-order tube is no model of a parameter off by half its value either).
PHYSICAL_RANGE_SHARE = 0.5

#: Source → how its distance to the physical limit follows from the nominal parameters (SI: kg, kg m², N/(rad/s)², m).
PHYSICAL_LIMIT_SOURCES: dict[str, str] = {
    "m": "positive", "J_x": "positive", "J_y": "positive", "J_z": "positive", "k_f": "positive",
    "x_cx": "inside the arm length l", "x_cy": "inside the arm length l",
}


def physical_range_limits(groups, nominal: QuadrotorParams | None = None,
                          share: float = PHYSICAL_RANGE_SHARE) -> dict[str, float]:
    """Upper bound (SI units of the source) on the fitted range of each of ``groups`` named in
    :data:`PHYSICAL_LIMIT_SOURCES`: ``share`` × nominal value (m, J_x, J_y, J_z, k_f: positive) or ``share`` × arm
    length l (x_cx, x_cy: the centre of mass inside the rotors); ``nominal`` None: :class:`QuadrotorParams` defaults.
    Groups not named there have no bound."""
    nominal = nominal or QuadrotorParams()
    out = {}
    for g in groups:
        kind = PHYSICAL_LIMIT_SOURCES.get(g)
        if kind == "positive":
            out[g] = float(share * getattr(nominal, g))
        elif kind is not None:
            out[g] = float(share * nominal.l)
    return out


def _upper(groups, limits: dict[str, float] | None) -> np.ndarray:
    """(G,) upper bounds on θ (inf: none) of ``limits`` (None: :func:`physical_range_limits` of ``groups``)."""
    limits = physical_range_limits(groups) if limits is None else limits
    if bad := [g for g, x in limits.items() if not (np.isfinite(x) and x >= 0)]:
        raise ValueError(f"range limits must be finite and >= 0, got {({g: limits[g] for g in bad})}")
    return np.array([limits.get(g, np.inf) for g in groups], dtype=float)


def _scaled(theta: np.ndarray, s: float, ub: np.ndarray) -> np.ndarray:
    """Ranges ``theta`` scaled by the margin ``s`` and capped at the bounds ``ub``."""
    return np.minimum(theta * s, ub)


@dataclass(frozen=True)
class RangeFit:
    """Calibrated ranges and how they do on the flights they were fitted on.

    Attributes
    ----------
    ranges : dict group → θ_g (SI units: see :data:`SOURCE_GROUPS` / :data:`SHAPED_SOURCES` names), margin included.
    target_coverage : float
    coverage : dict flight → share inside with the calibrated tubes.
    parametric_coverage : dict flight → share inside with the parametric tubes alone.
    mean_radius_m : float  mean position radius over all samples and axes.
    rms_deviation_m : float  RMS of the measured deviations from the tubes' centre (the nominal closed loop without a
        fitted centre).
    nominal_rms_deviation_m : float  RMS of the same samples' deviations from the nominal closed loop (the flights' own
        spread, whatever the centre; equal to ``rms_deviation_m`` without a fitted centre). ``as_dict`` reports
        ``mean_radius_over_rms_dev`` (over the centre's RMS: a centre moved away from the samples lowers it) and
        ``mean_radius_over_nominal_rms_dev`` (over this one: only the tubes' size moves it).
    method : str  "lp" or "greedy".
    margin : float  the scale applied to the fitted ranges (1: none).
    settled : tuple of the sources whose sensitivity starts at the hover equilibrium.
    reference_delay_s : the reference latency of the closed loop the ranges were fitted with, s.
    centre : dict centre source → its fitted nominal bias (SI, N for a force; :func:`fit_centre`): the tubes' centre
        is the nominal closed loop moved by the settled sensitivity of these biases; the ranges cover the spread
        around it, ``coverage`` and ``rms_deviation_m`` are measured from it. Empty: the centre is the nominal.
    margin_capped_flights : the flights left out of the margin's inner folds (``"loo"``, ``"group-loo"``,
        ``"group-l2o"``) on which no scale up to :data:`MARGIN_CAP` reaches the target: the margin is then the cap, not
        a scale that covers them (``margin_capped``). Empty for a fixed margin.
    range_limits : dict group → the upper bound its range was fitted under (:func:`physical_range_limits`; groups
        without one absent). ``as_dict`` also reports ``at_range_limit``: the groups whose range is at its bound.
    """

    ranges: dict[str, float]
    target_coverage: float
    coverage: dict[str, float]
    parametric_coverage: dict[str, float]
    mean_radius_m: float
    rms_deviation_m: float
    method: str = "greedy"
    margin: float = 1.0
    settled: tuple[str, ...] = ()
    reference_delay_s: float = 0.0
    centre: dict[str, float] = field(default_factory=dict)
    nominal_rms_deviation_m: float = float("nan")
    margin_capped_flights: tuple[str, ...] = ()
    range_limits: dict[str, float] = field(default_factory=dict)

    @property
    def margin_capped(self) -> bool:
        """True when the cross-validated margin is :data:`MARGIN_CAP` because an inner fold never reaches the target."""
        return bool(self.margin_capped_flights)

    @property
    def theta(self) -> np.ndarray:
        return np.array(list(self.ranges.values()))

    @property
    def centre_vector(self) -> np.ndarray:
        """The fitted biases in the order of :attr:`centre` (empty without a fitted centre)."""
        return np.array(list(self.centre.values()), dtype=float)

    def held_out(self, flight: FlightSensitivity) -> FlightSensitivity:
        """``flight`` measured from this fit's centre (:meth:`FlightSensitivity.centred`)."""
        return flight.centred(self.centre_vector) if self.centre else flight

    def as_dict(self) -> dict:
        return {
            "ranges": self.ranges, "target_coverage": self.target_coverage, "coverage": self.coverage,
            "parametric_coverage": self.parametric_coverage, "mean_radius_m": self.mean_radius_m,
            "rms_deviation_m": self.rms_deviation_m, "mean_radius_over_rms_dev": self.mean_radius_m / self.rms_deviation_m,
            "nominal_rms_deviation_m": self.nominal_rms_deviation_m,
            "mean_radius_over_nominal_rms_dev": self.mean_radius_m / self.nominal_rms_deviation_m,
            "method": self.method, "margin": self.margin, "margin_capped": self.margin_capped,
            "margin_capped_flights": list(self.margin_capped_flights), "settled": list(self.settled),
            "reference_delay_s": self.reference_delay_s, "centre": dict(self.centre),
            "range_limits": dict(self.range_limits),
            "at_range_limit": [g for g, x in self.range_limits.items() if self.ranges.get(g, 0.0) >= x * (1 - 1e-6)],
        }


def _min_coverage(flights, theta) -> float:
    return min(f.coverage(theta) for f in flights)


def _shrink(flights, theta, order, target, sweeps, tol):
    theta = theta.copy()
    for _ in range(sweeps):
        before = theta.copy()
        for g in order:
            lo, hi = 0.0, theta[g]
            trial = theta.copy()
            trial[g] = 0.0
            if _min_coverage(flights, trial) >= target:
                theta[g] = 0.0
                continue
            while hi - lo > tol * max(hi, 1e-9):
                mid = 0.5 * (lo + hi)
                trial[g] = mid
                if _min_coverage(flights, trial) >= target:
                    hi = mid
                else:
                    lo = mid
            theta[g] = hi
        if np.allclose(theta, before, rtol=tol, atol=0):
            break
    return theta


def _greedy_theta(flights, target, sweeps, tol, orders, seed, ub):
    groups = flights[0].groups
    s = 0.01
    start = np.minimum(np.full(len(groups), s), ub)
    while _min_coverage(flights, start) < target:
        s *= 2
        if s > 1e4 or np.all(start >= ub):
            raise ValueError(f"no ranges of the sources {list(groups)} reach {target:.0%} coverage on every flight"
                             + ("" if np.all(np.isinf(ub)) else " under their physical limits"))
        start = np.minimum(np.full(len(groups), s), ub)
    rng = np.random.default_rng(seed)
    best, best_r = None, np.inf
    for i in range(orders):
        order = np.arange(len(groups)) if i == 0 else rng.permutation(len(groups))
        theta = _shrink(flights, start, order, target, sweeps, tol)
        r = np.mean([f.radii(theta).mean() for f in flights])
        if r < best_r:
            best, best_r = theta, r
    return best


def _covering_lp(A: np.ndarray, c: np.ndarray, rows: int = 3000, upper: np.ndarray | None = None) -> np.ndarray:
    """argmin c·v subject to A v ≥ 1, 0 ≤ v ≤ ``upper`` (A ≥ 0, every row with a positive entry; ``upper`` None or
    inf: no bound; every row satisfiable within the bounds), by HiGHS on a growing subset of
    the rows (constraint generation): the most demanding rows first, then those the last solution violates, until it
    satisfies every row, so it is the whole programme's optimum. Rows are scaled to a largest entry of 1 (the same
    constraints: a row of tiny entries would read as empty)."""
    rmax = A.max(axis=1)
    An, b = A / rmax[:, None], 1.0 / rmax
    active = np.zeros(len(A), dtype=bool)
    active[np.argsort(-b, kind="stable")[:rows]] = True
    bounds = ((0, None) if upper is None or np.all(np.isinf(upper))
              else [(0.0, None if np.isinf(u) else float(u)) for u in upper])
    while True:
        res = linprog(c, A_ub=-An[active], b_ub=-b[active], bounds=bounds, method="highs")
        if res.status != 0:
            raise ValueError(f"range fit: linear programme failed ({res.message})")
        short = (An @ res.x) < b * (1 - 1e-9)
        short &= ~active
        if not short.any():
            return res.x
        gap = b - An @ res.x
        idx = np.flatnonzero(short)
        active[idx[np.argsort(-gap[idx], kind="stable")[:rows]]] = True


def _lp_theta(flights, target, ub: np.ndarray | None = None, iters: int = 6, mm_steps: int = 2):
    """Ranges θ ≤ ``ub`` (G,) of the smallest mean radius with ≥ target of every flight's samples inside (see the
    module doc; ``ub`` None: :func:`physical_range_limits` of the groups at the default nominal parameters)."""
    ub = _upper(flights[0].groups, None) if ub is None else ub
    G = len(flights[0].groups)
    P = np.concatenate([f.r2_param.ravel() for f in flights])  # (M,) entries = sample × axis
    B = np.concatenate([f.r2_unit.reshape(G, -1) for f in flights], axis=1).T  # (M, G)
    D = np.concatenate([(f.dev_m**2).ravel() for f in flights])
    n_s = [len(f.dev_m) for f in flights]
    flight_of = np.repeat(np.arange(len(flights)), n_s)  # per sample
    allowed = [int(np.floor((1 - target) * n + 1e-9)) for n in n_s]
    excess = D > P
    bounded = np.isfinite(ub)
    coverable = B[:, ~bounded].max(axis=1, initial=0.0) > 0
    if bounded.any():   # within the bounds: an unbounded source moves it, or the bounded ones at their bounds reach
        coverable |= P + B[:, bounded] @ (ub[bounded] ** 2 / (1 + 1e-6)) >= D
    never = np.any((excess & ~coverable).reshape(-1, 3), axis=1)  # samples no range can bring inside
    for i, f in enumerate(flights):
        if never[flight_of == i].sum() > allowed[i]:
            where = "where no source moves the position" if not bounded.any() else "of every range under its physical limit"
            raise ValueError(f"no ranges of the sources {list(f.groups)} reach {target:.0%} coverage on {f.name}: "
                             f"{never[flight_of == i].sum()} samples lie outside {where}")
    gap = np.where(excess, D - P, 1.0)
    drop = never.copy()
    best, best_r, seen = None, np.inf, set()
    v = np.zeros(G)
    w = np.ones(len(D))
    for _ in range(iters):
        need = excess & ~np.repeat(drop, 3)
        A = B[need] / gap[need, None]  # rows: A v ≥ 1
        scale = A.max(axis=0) if len(A) else np.zeros(G)
        live = scale > 0
        for _ in range(mm_steps):
            c = (w[:, None] * B).sum(axis=0)
            v = np.zeros(G)
            if len(A) and live.any():
                As = A[:, live] / scale[live]
                cs = c[live] / scale[live]
                up = ub[live] ** 2 * scale[live] / (1 + 1e-6)
                v[live] = _covering_lp(As, cs / cs.max(), upper=up) / scale[live]
            v *= 1 + 1e-6  # the solver's feasibility tolerance: keep the required samples strictly inside
            r = np.sqrt(P + B @ v)
            w = 1.0 / (2.0 * np.maximum(r, 1e-9))
        theta = np.sqrt(v)
        if _min_coverage(flights, theta) >= target and r.mean() < best_r:
            best, best_r = theta, r.mean()
        # the samples allowed outside: each flight's worst-fitting ones under the present radii
        rho = (D / np.maximum(P + B @ v, 1e-30)).reshape(-1, 3).max(axis=1)
        rho[never] = np.inf
        new = np.zeros_like(drop)
        for i in range(len(flights)):
            idx = np.flatnonzero(flight_of == i)
            if allowed[i]:
                new[idx[np.argsort(-rho[idx], kind="stable")[: allowed[i]]]] = True
        key = new.tobytes()
        if key in seen:
            break
        seen.add(key)
        drop = new
    if best is None:
        raise ValueError(f"no ranges of the sources {list(flights[0].groups)} reach {target:.0%} coverage on every flight")
    return best


#: The largest margin the cross-validated margins search (``"loo"``, ``"group-loo"``, ``"group-l2o"``): a held-out
#: flight that no scale up to it brings to the target (e.g. one that needs a source whose fitted range is zero) gets
#: this scale, and the fit reports it (:attr:`RangeFit.margin_capped_flights`).
MARGIN_CAP = 10.0


def smallest_scale(covers, target: float, s_max: float = MARGIN_CAP) -> tuple[float, bool]:
    """The smallest s in [1, ``s_max``] with ``covers(s)`` ≥ target (``covers`` grows with s; bisection to 1e-3), and
    True when even ``s_max`` does not reach the target (s is then ``s_max``)."""
    if covers(1.0) >= target:
        return 1.0, False
    if covers(s_max) < target:
        return s_max, True
    lo, hi = 1.0, s_max
    while hi - lo > 1e-3:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if covers(mid) >= target else (mid, hi)
    return hi, False


def _needed_scale(flight: FlightSensitivity, theta: np.ndarray, target: float, s_max: float = MARGIN_CAP,
                  ub: np.ndarray | None = None) -> tuple[float, bool]:
    """:func:`smallest_scale` of coverage(min(s θ, ``ub``))."""
    ub = np.full(len(theta), np.inf) if ub is None else ub
    return smallest_scale(lambda s: flight.coverage(_scaled(theta, s, ub)), target, s_max)


def loo_margin(flights: list[FlightSensitivity], target: float = 0.95, method: str = "lp", **kw) -> float:
    """Cross-validated margin: the largest, over the flights, of the scale that the ranges fitted on the
    *other* flights need to reach ``target`` on the one left out (≥ 1, at most :data:`MARGIN_CAP`; at least 3
    flights)."""
    return max(s for _, s, _ in _loo_scales(flights, target, method, **kw))


def _loo_scales(flights, target, method, **kw) -> list[tuple[str, float, bool]]:
    """(held-out flight name, its :func:`_needed_scale`, True when no scale up to :data:`MARGIN_CAP` reaches the target)
    for every inner fold of :func:`loo_margin`."""
    if len(flights) < 3:
        raise ValueError(f"a leave-one-out margin needs at least 3 flights, got {len(flights)}")
    out = []
    for i, f in enumerate(flights):
        others = flights[:i] + flights[i + 1 :]
        theta, centre = _fit_theta(others, target, method, **kw)
        out.append(_scale_entry(f.centred(centre), theta, target, _upper(f.groups, kw.get("limits"))))
    return out


def _scale_entry(flight: FlightSensitivity, theta: np.ndarray, target: float, ub: np.ndarray) -> tuple[str, float, bool]:
    s, capped = _needed_scale(flight, theta, target, ub=ub)
    return flight.name, float(s), capped


#: fits already made in this process, ``(θ, centre)`` keyed on the flights' fingerprints and the fit's settings
#: (leave-one-out and its margins refit the same subsets many times); bounded, cleared when full
_FITS: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}

_FITS_MAX = 4096


def _fit_theta(flights, target, method, sweeps=4, tol=1e-3, orders=8, seed=0, limits=None):
    """``(θ, centre)``: the ranges of ``flights`` measured from their fitted centre (:func:`fit_centre`: empty, the
    nominal, without centre sources), under the bounds ``limits`` (:func:`_upper`), zero when the parametric tubes
    already reach ``target``."""
    if method not in ("lp", "greedy"):
        raise ValueError(f"unknown range-fit method {method!r} (lp, greedy)")
    ub = _upper(flights[0].groups, limits)
    key = (tuple(f.fingerprint for f in flights), float(target), method, sweeps, tol, orders, seed, ub.tobytes())
    if key not in _FITS:
        if len(_FITS) >= _FITS_MAX:
            _FITS.clear()
        centre = fit_centre(flights)
        flights = [f.centred(centre) for f in flights]
        if _min_coverage(flights, np.zeros(len(flights[0].groups))) >= target:
            theta = np.zeros(len(flights[0].groups))
        else:
            theta = (_lp_theta(flights, target, ub) if method == "lp"
                     else _greedy_theta(flights, target, sweeps, tol, orders, seed, ub))
        _FITS[key] = theta, centre
    theta, centre = _FITS[key]
    return theta.copy(), centre.copy()


def fit_ranges(flights: list[FlightSensitivity], target: float = 0.95, sweeps: int = 4, tol: float = 1e-3,
               orders: int = 8, seed: int = 0, method: str = "lp", margin: float | str = 1.0,
               limits: dict[str, float] | None = None) -> RangeFit:
    """Small group ranges θ whose tubes hold ≥ ``target`` of the deviations of every flight.

    ``method``: "lp" (default, smallest mean radius by linear programming, see the module doc) or "greedy"
    (bisection per group; it depends on the order of the groups: ``orders`` orders, the given one then
    random ones from ``seed``, are tried and the one with the smallest mean radius is kept).
    ``margin``: a scale ≥ 1 applied to the fitted ranges, "loo" (:func:`loo_margin`), "group-loo"
    (:func:`group_loo_margin`: the groups of :func:`flight_group` left out in turn) or "group-l2o" (every pair of
    groups left out).
    ``limits``: group → upper bound on its range (SI), enforced in the fit and after the margin (see the module doc);
    None: :func:`physical_range_limits` of the groups at the default nominal parameters; ``{}``: no bounds.
    Zero ranges when the parametric tubes already reach the target on every flight.
    Raises ValueError when no ranges reach the target (deviations the sources cannot explain, e.g. a flight
    that leaves its reference on purpose).
    """
    if not flights:
        raise ValueError("no flights to calibrate on")
    if not 0 < target < 1:
        raise ValueError(f"target coverage must be in (0, 1), got {target}")
    groups = flights[0].groups
    if any(f.groups != groups or f.settled != flights[0].settled or f.reference_delay_s != flights[0].reference_delay_s
           or f.centre_sources != flights[0].centre_sources for f in flights):
        raise ValueError("flights computed with different source groups, settled sources, centre sources or reference "
                         "delays")
    zero = np.zeros(len(groups))
    nominal_centred = flights
    ub = _upper(groups, limits)
    theta, centre = _fit_theta(flights, target, method, sweeps, tol, orders, seed, limits)
    flights = [f.centred(centre) for f in flights]
    scales = None
    if margin == "loo":
        scales = _loo_scales(nominal_centred, target, method, sweeps=sweeps, tol=tol, orders=orders, seed=seed,
                             limits=limits)
    elif margin in GROUP_MARGINS:
        scales = _group_scales(nominal_centred, target, method, leave=GROUP_MARGINS[margin], sweeps=sweeps, tol=tol,
                               orders=orders, seed=seed, limits=limits)
    capped = ()
    if scales is not None:
        margin = max(s for _, s, _ in scales)
        capped = tuple(dict.fromkeys(name for name, _, c in scales if c))
    margin = float(margin)
    if not (np.isfinite(margin) and margin >= 1.0):
        raise ValueError(f"margin must be a number >= 1, 'loo', 'group-loo' or 'group-l2o', got {margin}")
    theta = _scaled(theta, margin, ub)
    radii = np.concatenate([f.radii(theta).ravel() for f in flights])
    devs = np.concatenate([f.dev_m.ravel() for f in flights])
    devs_nominal = np.concatenate([f.dev_nominal_m.ravel() for f in flights])
    return RangeFit(
        ranges=dict(zip(groups, map(float, theta))),
        target_coverage=target,
        coverage={f.name: f.coverage(theta) for f in flights},
        parametric_coverage={f.name: f.coverage(zero) for f in nominal_centred},
        mean_radius_m=float(radii.mean()),
        rms_deviation_m=float(np.sqrt(np.mean(devs**2))),
        method=method, margin=margin, settled=flights[0].settled, reference_delay_s=flights[0].reference_delay_s,
        centre=dict(zip(flights[0].centre_sources, map(float, centre))),
        nominal_rms_deviation_m=float(np.sqrt(np.mean(devs_nominal**2))), margin_capped_flights=capped,
        range_limits={g: float(x) for g, x in zip(groups, ub) if np.isfinite(x)},
    )


def leave_one_out(flights: list[FlightSensitivity], target: float = 0.95, **fit_kw) -> dict[str, dict]:
    """Fit on every flight but one (``fit_kw`` as :func:`fit_ranges`) and report coverage on the one left out."""
    out = {}
    for i, f in enumerate(flights):
        fit = fit_ranges(flights[:i] + flights[i + 1 :], target, **fit_kw)
        out[f.name] = _held_out_report(fit, f)
    return out


def _held_out_report(fit: RangeFit, flight: FlightSensitivity, with_delay: bool = False) -> dict:
    """One leave-one-out fold's report on the flight it left out: ``coverage`` of the fold's tubes (measured from the
    fold's centre), ``parametric_coverage`` (the parametric tubes alone, from the nominal), ``mean_radius_over_rms_dev``
    (m / m, over the RMS deviation from the fold's centre), ``mean_radius_over_nominal_rms_dev`` (over the RMS deviation
    from the nominal closed loop), ``margin``, ``margin_capped`` and ``margin_capped_flights``
    (:attr:`RangeFit.margin_capped_flights`), ``reference_delay_s`` (s; only ``with_delay``) and ``ranges`` of the fold's fit."""
    pc = flight.coverage(np.zeros_like(fit.theta))
    f = fit.held_out(flight)
    r = f.radii(fit.theta).mean()
    out = {"coverage": f.coverage(fit.theta), "parametric_coverage": pc,
           "mean_radius_over_rms_dev": float(r / np.sqrt(np.mean(f.dev_m**2))),
           "mean_radius_over_nominal_rms_dev": float(r / np.sqrt(np.mean(f.dev_nominal_m**2))),
           "margin": fit.margin, "margin_capped": fit.margin_capped,
           "margin_capped_flights": list(fit.margin_capped_flights)}
    if with_delay:
        out["reference_delay_s"] = fit.reference_delay_s
    out["ranges"] = fit.ranges
    return out


def select_reference_delay(candidates: dict[float, list[FlightSensitivity]], target: float = 0.95, method: str = "lp",
                           limits: dict[str, float] | None = None) -> float:
    """The reference delay (s) among ``candidates`` (delay → the flights' sensitivities computed with it) whose
    fit without margin has the smallest mean radius: the latency that lets the sources explain the flights best."""
    if not candidates:
        raise ValueError("no reference delays to choose from")
    if len(candidates) == 1:
        return next(iter(candidates))
    size = {}
    for tau, flights in candidates.items():
        try:
            size[tau] = fit_ranges(flights, target, method=method, limits=limits).mean_radius_m
        except ValueError:
            continue
    if not size:
        raise ValueError(f"no reference delay of {sorted(candidates)} s reaches {target:.0%} coverage on every flight")
    return min(size, key=size.get)


def calibrate_ranges(candidates: dict[float, list[FlightSensitivity]], target: float = 0.95, method: str = "lp",
                     margin: float | str = 1.0, limits: dict[str, float] | None = None) -> RangeFit:
    """:func:`select_reference_delay`, then :func:`fit_ranges` with ``margin`` at the chosen delay (``limits`` as
    :func:`fit_ranges`)."""
    tau = select_reference_delay(candidates, target, method, limits)
    return fit_ranges(candidates[tau], target, method=method, margin=margin, limits=limits)


def leave_one_out_calibration(candidates: dict[float, list[FlightSensitivity]], target: float = 0.95, progress=None,
                              **kw) -> dict[str, dict]:
    """Leave-one-out of the whole pipeline (:func:`calibrate_ranges`: the delay, the ranges and the margin chosen on
    the other flights), coverage on the flight left out at the chosen delay. ``progress``: optional callable
    ``progress(folds_done, folds_total)`` called after every fold."""
    taus = list(candidates)
    n = len(candidates[taus[0]])
    out = {}
    for i in range(n):
        fit = calibrate_ranges({t: fl[:i] + fl[i + 1 :] for t, fl in candidates.items()}, target, **kw)
        f = candidates[fit.reference_delay_s][i]
        out[f.name] = _held_out_report(fit, f, with_delay=True)
        if progress is not None:
            progress(i + 1, n)
    return out


def group_loo_margin(flights: list[FlightSensitivity], target: float = 0.95, method: str = "lp", leave: int = 1,
                     **kw) -> float:
    """Cross-validated margin by experiment: the largest, over every choice of ``leave`` groups of
    :func:`flight_group`, of the scale that the ranges fitted on the *other groups* need to reach ``target`` on every
    flight of the groups left out (≥ 1, at most :data:`MARGIN_CAP`; at least ``leave`` + 2 groups). ``leave=1`` is ``margin="group-loo"``,
    ``leave=2`` ``margin="group-l2o"``: each inner fit then sees one group fewer than the fit it is the margin of, so
    its held-out groups lie farther from its training spread than a new experiment from the full training set's."""
    return max(s for _, s, _ in _group_scales(flights, target, method, leave, **kw))


def _group_scales(flights, target, method, leave, **kw) -> list[tuple[str, float, bool]]:
    """(held-out flight name, scale, capped) for every flight of every inner fold of :func:`group_loo_margin` (as
    :func:`_loo_scales`)."""
    groups = group_indices(flights)
    if leave < 1:
        raise ValueError(f"a leave-groups-out margin leaves at least 1 group out, got {leave}")
    if len(groups) < leave + 2:
        raise ValueError(f"a leave-{leave}-groups-out margin needs flights of at least {leave + 2} groups, got "
                         f"{len(groups)} ({', '.join(groups)})")
    out = []
    for combo in itertools.combinations(groups.values(), leave):
        held = set().union(*map(set, combo))
        train = [f for i, f in enumerate(flights) if i not in held]
        theta, centre = _fit_theta(train, target, method, **kw)
        ub = _upper(flights[0].groups, kw.get("limits"))
        out += [_scale_entry(flights[i].centred(centre), theta, target, ub) for i in sorted(held)]
    return out


#: ``margin`` names of fit_ranges: the cross-validated margins (the number of groups each inner fold leaves out)
GROUP_MARGINS: dict[str, int] = {"group-loo": 1, "group-l2o": 2}
