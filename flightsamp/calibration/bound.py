"""The smallest tube any model shared by the flights of one experiment can have: a lower bound for the calibration's
mean radius / RMS deviation.

:func:`free_tube_bound` lets the tube's radius vary freely with time, one radius r_g,a(t_k) per experiment group g
(:func:`~flightsamp.calibration.flights.flight_group`), axis a and sample time t_k of the group's common time grid
(flights of a variant share a reference, so their samples fall on one grid from the reference's start), fitted
in-sample: no generalisation is asked of it. It must hold at least ``target`` of every flight's samples inside on all
three axes. The deviations are measured from the flights' centre as given (the nominal closed loop, or each flight's
own centre, e.g. :func:`~flightsamp.calibration.flights.observe_start`).

With the samples left outside fixed, the best radius at t_k is the largest |deviation| of the samples kept there; the
choice of the samples left outside is a mixed-integer linear programme, solved per group by HiGHS
(:func:`scipy.optimize.milp`)::

    min  Σ_a,k n_k r_a,k            n_k: the group's flights with a sample at t_k
    s.t. r_a,k(f,i) + |d_f,i,a| z_f,i ≥ |d_f,i,a|     every sample i of flight f, every axis a
         Σ_i z_f,i ≤ ⌊(1 − target) N_f⌋              z_f,i ∈ {0, 1}: sample i left outside
         r ≥ 0

Any tube shared by the flights of a group — a calibrated sensitivity tube of any sources and ranges, with any margin,
at any reference delay whose samples fall on this grid — has a pooled mean radius (over every flight's samples and
axes) of at least this programme's optimum, so no such model's mean radius / RMS deviation is below
:attr:`TubeBound.ratio_lower` (the solver's proven bound; equal to :attr:`TubeBound.ratio` when solved to optimality).

The same programme over other bins (:func:`bin_bound`) bounds narrower model classes (:func:`tube_bound`): one
constant radius per axis (a box), one per axis and reference-speed phase (hover, transit, fast transit:
:data:`~flightsamp.calibration.crossval.PHASES`), or per axis, phase and bin of the time since the flight's start;
each per experiment, or shared by all the flights (``shared``: one tube for every experiment, the class of a model
that does not know which experiment it flies in). A coarser class's optimum is never below a finer one's: free ≤
phase ≤ box per experiment, and a shared tube ≥ the per-experiment tubes of the same kind.
:func:`best_centre_offset` searches the constant centre offset of a shared tube (a search, not a proof).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import Bounds, LinearConstraint, milp
from scipy.sparse import coo_matrix

from flightsamp.calibration.crossval import PHASES, flight_phases
from flightsamp.calibration.flights import group_indices


@dataclass(frozen=True)
class TubeBound:
    """The in-sample free-radius tube of :func:`free_tube_bound`.

    Attributes
    ----------
    ratio : float  pooled mean radius (every flight's samples and axes) / pooled RMS deviation of the best tube found.
    ratio_lower : float  the proven lower bound of that ratio (HiGHS's dual bound; ``ratio`` when ``optimal``).
    mean_radius_m, mean_radius_lower_m, rms_deviation_m : float  pooled, m.
    optimal : bool  every group's programme solved to optimality.
    target_coverage, grid_dt_s : float
    constant : bool  one radius per group and axis (no time variation; ``radius`` ``box``).
    groups : dict group → {n_flights, n_samples, mean_radius_m, mean_radius_lower_m, rms_deviation_m,
        mean_radius_over_rms_dev, optimal} (and for ``box`` / ``phase`` tubes per experiment ``radius_m``: phase, or
        ``all``, → [x, y, z] m).
    coverage : dict flight → share of its samples inside the best tube found (≥ target by construction).
    radius : str  what the radius follows (:data:`RADIUS_KINDS`).
    shared : bool  one tube for all the flights instead of one per experiment.
    offset_m : (x, y, z) m, the tube's centre moved by this constant, world axes (deviations judged from it).
    time_bin_s : float or None  the time bin of a ``phase_time`` tube, s.
    radius_m : dict or None  of a shared ``box`` / ``phase`` tube: phase (or ``all``) → [x, y, z] m.
    """

    ratio: float
    ratio_lower: float
    mean_radius_m: float
    mean_radius_lower_m: float
    rms_deviation_m: float
    optimal: bool
    target_coverage: float
    grid_dt_s: float
    groups: dict[str, dict]
    coverage: dict[str, float]
    constant: bool = False
    radius: str = "free"
    shared: bool = False
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    time_bin_s: float | None = None
    radius_m: dict | None = None

    def as_dict(self) -> dict:
        return {"ratio": self.ratio, "ratio_lower": self.ratio_lower, "mean_radius_m": self.mean_radius_m,
                "mean_radius_lower_m": self.mean_radius_lower_m, "rms_deviation_m": self.rms_deviation_m,
                "optimal": self.optimal, "target_coverage": self.target_coverage, "grid_dt_s": self.grid_dt_s,
                "constant": self.constant, "radius": self.radius, "shared": self.shared, "offset_m": list(self.offset_m),
                "time_bin_s": self.time_bin_s, "radius_m": self.radius_m, "groups": self.groups, "coverage": self.coverage}


def _grid_dt(flights) -> float:
    steps = np.concatenate([np.diff(f.time_s) for f in flights if len(f.time_s) > 1])
    if not len(steps) or not np.all(steps > 0):
        raise ValueError("flights need increasing sample times to share a time grid")
    return float(np.median(steps))


def bin_bound(ks: list[np.ndarray], devs_m: list[np.ndarray], target: float, time_limit_s: float = 120.0) -> dict:
    """The programme of the module doc over arbitrary bins: ``ks[f]`` (N_f,) the bin (0…K−1) of each sample of flight
    f, one radius per bin and axis shared by every flight given; ``devs_m[f]`` (N_f, 3) deviations, m.

    Before HiGHS runs, each radius is bounded below by what the budget alone forces: at most ⌊(1 − target) N_f⌋ of
    flight f's samples lie outside, so r_b,a is at least the (⌊(1 − target) N_f⌋ + 1)-th largest |d_f,i,a| of flight f
    in bin b, for every f. A sample inside those lower bounds on all three axes never needs to be left outside: its
    z is fixed at 0 and its rows dropped. Both steps keep the programme's optimum.

    Returns {radius (K, 3) m, grid_k (the ``ks``), outside (per flight, (N_f,) bool), total (Σ over the flights'
    samples and axes of the radius, m), total_lower (proven bound of it), optimal}."""
    ks = [np.asarray(k, dtype=np.int64) for k in ks]
    absd = [np.abs(np.asarray(d, dtype=float)) for d in devs_m]
    K = max(int(k.max()) for k in ks) + 1
    count = np.zeros(K)
    for k in ks:
        np.add.at(count, k, 1.0)
    allowed = [int(np.floor((1 - target) * len(k) + 1e-9)) for k in ks]
    r_lb = np.zeros((K, 3))
    for k, a, m in zip(ks, absd, allowed):
        for b in np.unique(k):
            ab = a[k == b]
            if len(ab) > m:
                r_lb[b] = np.maximum(r_lb[b], -np.partition(-ab, m, axis=0)[m])
    live = [np.flatnonzero(np.any(a > r_lb[k], axis=1)) for k, a in zip(ks, absd)]
    n_z = sum(len(v) for v in live)
    n_r = 3 * K
    rows, cols, vals, lb = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)], [np.zeros(0)], [np.zeros(0)]
    z0 = 0
    row = 0
    for k, a, v in zip(ks, absd, live):
        for ax in range(3):
            sel = np.flatnonzero(a[v, ax] > r_lb[k[v], ax])
            idx = row + np.arange(len(sel))
            rows += [idx, idx]
            cols += [3 * k[v[sel]] + ax, n_r + z0 + sel]
            vals += [np.ones(len(sel)), a[v[sel], ax]]
            lb.append(a[v[sel], ax])
            row += len(sel)
        z0 += len(v)
    A = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(row, n_r + n_z)).tocsr()
    # one budget row per flight
    brow = np.repeat(np.arange(len(ks)), [len(v) for v in live])
    Bm = coo_matrix((np.ones(n_z), (brow, n_r + np.arange(n_z))), shape=(len(ks), n_r + n_z)).tocsr()
    c = np.concatenate([np.repeat(count, 3), np.zeros(n_z)])
    integrality = np.concatenate([np.zeros(n_r), np.ones(n_z)])
    res = milp(c, integrality=integrality,
               bounds=Bounds(np.concatenate([r_lb.ravel(), np.zeros(n_z)]), np.concatenate([np.full(n_r, np.inf), np.ones(n_z)])),
               constraints=[LinearConstraint(A, np.concatenate(lb), np.inf), LinearConstraint(Bm, -np.inf, np.array(allowed, float))],
               options={"time_limit": float(time_limit_s), "mip_rel_gap": 1e-6})
    if res.x is None:
        raise ValueError(f"tube bound: the programme found no solution ({res.message})")
    z = np.rint(res.x[n_r:]).astype(bool)
    outside = []
    for k, v, zf in zip(ks, live, np.split(z, np.cumsum([len(v) for v in live])[:-1])):
        o = np.zeros(len(k), dtype=bool)
        o[v[zf]] = True
        outside.append(o)
    # the exact radius of that choice: the largest |deviation| kept in each bin and axis
    radius = np.zeros((K, 3))
    for k, a, o in zip(ks, absd, outside):
        np.maximum.at(radius, k[~o], a[~o])
    total = float(sum(radius[k].sum() for k in ks))
    lower = getattr(res, "mip_dual_bound", None)
    optimal = res.status == 0
    lower = total if optimal or lower is None or not np.isfinite(lower) else min(float(lower), total)
    return {"radius": radius, "grid_k": ks, "outside": outside, "total": total, "total_lower": lower, "optimal": optimal}


def group_bound(times_s: list[np.ndarray], devs_m: list[np.ndarray], target: float, dt_s: float,
                time_limit_s: float = 120.0, constant: bool = False) -> dict:
    """The programme of the module doc for one group: ``times_s[f]`` (N_f,) sample times, s, ``devs_m[f]`` (N_f, 3)
    deviations, m; ``constant``: one radius per axis for the whole group (every sample on one grid point).
    Returns :func:`bin_bound`'s dict, ``radius`` (K, 3) m on the grid, ``grid_k`` per flight its (N_f,) grid index."""
    if constant:
        ks = [np.zeros(len(t), dtype=np.int64) for t in times_s]
    else:
        ks = [np.rint(np.asarray(t) / dt_s).astype(np.int64) for t in times_s]
        k0 = min(int(k.min()) for k in ks)
        ks = [k - k0 for k in ks]
    return bin_bound(ks, devs_m, target, time_limit_s)


#: The tube kinds of :func:`tube_bound`: what the radius may follow.
RADIUS_KINDS = ("free", "box", "phase", "phase_time")


def _phase_index(f) -> np.ndarray:
    """(N,) index into :data:`~flightsamp.calibration.crossval.PHASES` of each sample's reference-speed phase."""
    masks = flight_phases(f)
    if not masks:
        raise ValueError(f"{f.name}: a phase tube needs the reference speed at the samples (ref_speed_m_s)")
    idx = np.full(len(f.time_s), -1, dtype=np.int64)
    for i, p in enumerate(PHASES):
        idx[masks[p]] = i
    if (idx < 0).any():
        raise ValueError(f"{f.name}: reference speed outside every phase (NaN?)")
    return idx


def _bins(fl, kind: str, dt_s: float, time_bin_s: float) -> list[np.ndarray]:
    """Each flight's (N_f,) bin indices for the radius ``kind`` (flights ``fl`` share the radii)."""
    if kind == "free":
        ks = [np.rint(np.asarray(f.time_s) / dt_s).astype(np.int64) for f in fl]
        k0 = min(int(k.min()) for k in ks)
        return [k - k0 for k in ks]
    if kind == "box":
        return [np.zeros(len(f.time_s), dtype=np.int64) for f in fl]
    ph = [_phase_index(f) for f in fl]
    if kind == "phase":
        return ph
    tb = [np.floor((np.asarray(f.time_s) - f.time_s[0]) / time_bin_s + 1e-9).astype(np.int64) for f in fl]
    return [len(PHASES) * t + p for t, p in zip(tb, ph)]


def tube_bound(flights, target: float = 0.95, radius: str = "free", shared: bool = False, offset_m=None,
               time_bin_s: float = 1.0, dt_s: float | None = None, time_limit_s: float = 120.0) -> TubeBound:
    """The smallest in-sample tube (module doc) whose radius per axis follows ``radius``:

    - ``free``: any function of the time on the group's common grid (step ``dt_s``, default the median sample step);
    - ``box``: one constant per axis;
    - ``phase``: one constant per axis and reference-speed phase (:data:`~flightsamp.calibration.crossval.PHASES`,
      from each flight's ``ref_speed_m_s``);
    - ``phase_time``: one constant per axis, phase and ``time_bin_s`` bin of the time since the flight's first sample.

    One tube per experiment group (:func:`~flightsamp.calibration.flights.flight_group`), or with ``shared`` one tube
    for all the flights (a model that does not know the experiment; ``free`` is not defined across experiments, whose
    references differ). ``offset_m`` (3,) m: the tube's centre moved by this constant (world axes) for every flight,
    the deviations d − offset judged and the RMS deviation measured from it. ``flights``: objects with ``name``,
    ``time_s`` (N,) s, ``dev_m`` (N, 3) m and, for the phase kinds, ``ref_speed_m_s`` (N,) m/s (e.g.
    :class:`~flightsamp.calibration.flights.FlightSensitivity`); ``time_limit_s``: HiGHS's time limit per programme.
    With ``shared``, a group's entry in :attr:`TubeBound.groups` is the shared tube on that group's samples (its
    ``mean_radius_lower_m`` None: the proven bound is of the pooled programme only)."""
    if not flights:
        raise ValueError("no flights to bound")
    if not 0 < target < 1:
        raise ValueError(f"target coverage must be in (0, 1), got {target}")
    if radius not in RADIUS_KINDS:
        raise ValueError(f"unknown tube radius kind {radius!r}; choose from {', '.join(RADIUS_KINDS)}")
    if shared and radius == "free":
        raise ValueError("a free-radius tube is not defined across experiments (their references differ): shared "
                         "needs radius box, phase or phase_time")
    if not (np.isfinite(time_bin_s) and time_bin_s > 0):
        raise ValueError(f"time bin must be a finite number of seconds > 0, got {time_bin_s}")
    off = np.zeros(3) if offset_m is None else np.asarray(offset_m, dtype=float).reshape(3)
    if not np.all(np.isfinite(off)):
        raise ValueError(f"centre offset must be finite, got {off}")
    dt = _grid_dt(flights) if dt_s is None else float(dt_s)
    devs = [np.asarray(f.dev_m, dtype=float) - off for f in flights]
    grouped = group_indices(flights)
    parts = {"all": list(range(len(flights)))} if shared else grouped
    groups_out, coverage = {}, {}
    radii: dict[str, list] = {}
    total = lower = 0.0
    optimal = True
    sols = {}
    for g, idx in parts.items():
        fl = [flights[i] for i in idx]
        sol = bin_bound(_bins(fl, radius, dt, time_bin_s), [devs[i] for i in idx], target, time_limit_s)
        sols[g] = (idx, sol)
        total += sol["total"]
        lower += sol["total_lower"]
        optimal &= bool(sol["optimal"])
    where = {}   # flight index → its radius at each sample, (N, 3) m
    for g, (idx, sol) in sols.items():
        for i, k in zip(idx, sol["grid_k"]):
            where[i] = sol["radius"][k]
            coverage[flights[i].name] = float(np.mean(np.all(np.abs(devs[i]) <= where[i], axis=1)))
        if radius in ("box", "phase"):
            names = ("all",) if radius == "box" else tuple(PHASES)
            present = np.zeros(len(names), dtype=bool)
            for k in sol["grid_k"]:
                present[np.unique(k)] = True
            radii[g] = {n: sol["radius"][b].tolist() for b, n in enumerate(names) if present[b]}
    for g, idx in grouped.items():
        n = sum(len(flights[i].time_s) for i in idx)
        rms = float(np.sqrt(np.mean(np.concatenate([devs[i].ravel() for i in idx]) ** 2)))
        mr = float(sum(where[i].sum() for i in idx)) / (3 * n)
        ml = None if shared else sols[g][1]["total_lower"] / (3 * n)
        groups_out[g] = {"n_flights": len(idx), "n_samples": n, "mean_radius_m": mr, "mean_radius_lower_m": ml,
                         "rms_deviation_m": rms, "mean_radius_over_rms_dev": mr / rms if rms > 0 else float("inf"),
                         "optimal": bool(optimal if shared else sols[g][1]["optimal"])}
        if not shared and g in radii:
            groups_out[g]["radius_m"] = radii[g]
    n_all = sum(len(f.time_s) for f in flights)
    rms = float(np.sqrt(np.mean(np.concatenate([d.ravel() for d in devs]) ** 2)))
    mr, ml = total / (3 * n_all), lower / (3 * n_all)
    return TubeBound(ratio=mr / rms, ratio_lower=ml / rms, mean_radius_m=mr, mean_radius_lower_m=ml, rms_deviation_m=rms,
                     optimal=optimal, target_coverage=float(target), grid_dt_s=dt, groups=groups_out, coverage=coverage,
                     constant=radius == "box", radius=radius, shared=shared, offset_m=tuple(float(x) for x in off),
                     time_bin_s=float(time_bin_s) if radius == "phase_time" else None,
                     radius_m=radii.get("all") if shared else None)


def free_tube_bound(flights, target: float = 0.95, dt_s: float | None = None, time_limit_s: float = 120.0,
                    constant: bool = False) -> TubeBound:
    """The smallest in-sample tube whose radius varies freely with time per group and axis (module doc); with
    ``constant``, one constant radius per group and axis instead (a box per experiment): :func:`tube_bound` with
    ``radius`` ``free`` or ``box``, one tube per experiment."""
    return tube_bound(flights, target, "box" if constant else "free", dt_s=dt_s, time_limit_s=time_limit_s)


@dataclass(frozen=True)
class CentreOffsetSearch:
    """The best constant centre offset found by :func:`best_centre_offset` (a search, not a proof).

    Attributes
    ----------
    offset_m : (x, y, z) m, world axes: the best offset found.
    ratio : float  its tube's pooled mean radius / RMS deviation (of d − offset for ``denominator`` ``centre``, of the
        deviations as given for ``given``).
    ratio_lower : float  the proven bound of that ratio at that offset (HiGHS), not over all offsets.
    denominator : str  what the RMS deviation is measured from.
    at_edge : bool  the best offset lies on the searched span's edge on some axis (the best may lie beyond).
    start_m : (x, y, z) m, the pooled median deviation the search started from.
    ratio_at_zero : float  the ratio at offset 0 (the centre as given).
    evaluations : int  programmes solved.
    bound : TubeBound  at ``offset_m``.
    """

    offset_m: tuple[float, float, float]
    ratio: float
    ratio_lower: float
    start_m: tuple[float, float, float]
    ratio_at_zero: float
    evaluations: int
    bound: TubeBound
    denominator: str = "centre"
    at_edge: bool = False

    def as_dict(self) -> dict:
        return {"offset_m": list(self.offset_m), "ratio": self.ratio, "ratio_lower": self.ratio_lower,
                "start_m": list(self.start_m), "ratio_at_zero": self.ratio_at_zero, "evaluations": self.evaluations,
                "denominator": self.denominator, "at_edge": self.at_edge, "search": True, "bound": self.bound.as_dict()}


def best_centre_offset(flights, target: float = 0.95, radius: str = "box", shared: bool = True, span_m: float = 0.03,
                       grid: int = 7, tol_m: float = 1e-3, sweeps: int = 2, time_bin_s: float = 1.0,
                       time_limit_s: float = 60.0, denominator: str = "centre") -> CentreOffsetSearch:
    """The constant centre offset c (3,) m, one for all the flights, that gives the smallest :func:`tube_bound` ratio,
    by coordinate search from the pooled median deviation: per axis in turn, ``grid`` points over median ± ``span_m``,
    then golden-section search to ``tol_m`` in the bracket around the best of them; ``sweeps`` passes over the three
    axes. The ratio need not be unimodal in c: the result is the best found in the span, an upper estimate of the
    best offset's ratio there, not a bound over all offsets.

    ``denominator``: ``centre`` judges mean radius / RMS of (d − c), the deviation from the tube's centre; this ratio
    tends to Σ_a |c_a| / √(3 Σ_a c_a²) ≤ 1 as the centre moves away from every sample (radius and RMS grow alike), so
    it rewards a far centre and only its value inside the span means anything. ``given``: mean radius / RMS of d, the
    deviation from the centre the flights came with, a fixed denominator: the offset then only narrows the tube."""
    if grid < 3 or sweeps < 1 or not (span_m > 0 and tol_m > 0):
        raise ValueError("offset search needs grid >= 3, sweeps >= 1, span_m > 0 and tol_m > 0")
    if denominator not in ("centre", "given"):
        raise ValueError(f"offset search denominator must be 'centre' or 'given', got {denominator!r}")
    rms_given = float(np.sqrt(np.mean(np.concatenate([np.asarray(f.dev_m, dtype=float).ravel() for f in flights]) ** 2)))

    def score(b: TubeBound) -> float:
        return b.ratio if denominator == "centre" else b.mean_radius_m / rms_given
    memo: dict[tuple, TubeBound] = {}

    def at(c) -> TubeBound:
        key = tuple(np.round(np.asarray(c, dtype=float), 9))
        if key not in memo:
            memo[key] = tube_bound(flights, target, radius, shared, np.array(key), time_bin_s=time_bin_s,
                                   time_limit_s=time_limit_s)
        return memo[key]

    start = np.median(np.concatenate([np.asarray(f.dev_m, dtype=float) for f in flights]), axis=0)
    zero = at(np.zeros(3))
    best = start.copy()
    phi = (np.sqrt(5) - 1) / 2
    for _ in range(sweeps):
        for ax in range(3):
            def ratio(x, ax=ax):
                c = best.copy()
                c[ax] = x
                return score(at(c))

            xs = start[ax] + np.linspace(-span_m, span_m, grid)
            vals = [ratio(x) for x in xs]
            i = int(np.argmin(vals))
            lo, hi = xs[max(i - 1, 0)], xs[min(i + 1, grid - 1)]
            a, b = hi - phi * (hi - lo), lo + phi * (hi - lo)
            fa, fb = ratio(a), ratio(b)
            while hi - lo > tol_m:
                if fa <= fb:
                    hi, b, fb = b, a, fa
                    a = hi - phi * (hi - lo)
                    fa = ratio(a)
                else:
                    lo, a, fa = a, b, fb
                    b = lo + phi * (hi - lo)
                    fb = ratio(b)
            cand = {xs[i]: vals[i], a: fa, b: fb, best[ax]: ratio(best[ax])}
            best[ax] = min(cand, key=cand.get)
    b = at(best)
    if score(zero) < score(b):
        best, b = np.zeros(3), zero
    at_edge = bool(np.any(np.abs(np.abs(best - start) - span_m) < tol_m)) and score(b) < score(zero)
    scale = 1.0 if denominator == "centre" else b.rms_deviation_m / rms_given
    return CentreOffsetSearch(offset_m=tuple(float(x) for x in best), ratio=score(b), ratio_lower=b.ratio_lower * scale,
                              start_m=tuple(float(x) for x in start), ratio_at_zero=score(zero), evaluations=len(memo),
                              bound=b, denominator=denominator, at_edge=at_edge)
