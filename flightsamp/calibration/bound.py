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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import Bounds, LinearConstraint, milp
from scipy.sparse import coo_matrix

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
    constant : bool  one radius per group and axis (no time variation).
    groups : dict group → {n_flights, n_samples, mean_radius_m, mean_radius_lower_m, rms_deviation_m,
        mean_radius_over_rms_dev, optimal}.
    coverage : dict flight → share of its samples inside the best tube found (≥ target by construction).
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

    def as_dict(self) -> dict:
        return {"ratio": self.ratio, "ratio_lower": self.ratio_lower, "mean_radius_m": self.mean_radius_m,
                "mean_radius_lower_m": self.mean_radius_lower_m, "rms_deviation_m": self.rms_deviation_m,
                "optimal": self.optimal, "target_coverage": self.target_coverage, "grid_dt_s": self.grid_dt_s,
                "constant": self.constant, "groups": self.groups, "coverage": self.coverage}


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


def free_tube_bound(flights, target: float = 0.95, dt_s: float | None = None, time_limit_s: float = 120.0,
                    constant: bool = False) -> TubeBound:
    """The smallest in-sample tube whose radius varies freely with time per group and axis (module doc); with
    ``constant``, one constant radius per group and axis instead (a box per experiment).
    ``flights``: objects with ``name``, ``time_s`` (N,) s and ``dev_m`` (N, 3) m (e.g.
    :class:`~flightsamp.calibration.flights.FlightSensitivity`); ``dt_s``: the grid step (default: the median sample
    step); ``time_limit_s``: HiGHS's time limit per group."""
    if not flights:
        raise ValueError("no flights to bound")
    if not 0 < target < 1:
        raise ValueError(f"target coverage must be in (0, 1), got {target}")
    dt = _grid_dt(flights) if dt_s is None else float(dt_s)
    groups_out, coverage = {}, {}
    total = lower = 0.0
    n_all = 0
    optimal = True
    for g, idx in group_indices(flights).items():
        fl = [flights[i] for i in idx]
        sol = group_bound([f.time_s for f in fl], [f.dev_m for f in fl], target, dt, time_limit_s, constant)
        n = sum(len(f.time_s) for f in fl)
        rms = float(np.sqrt(np.mean(np.concatenate([f.dev_m.ravel() for f in fl]) ** 2)))
        for f, k in zip(fl, sol["grid_k"]):
            coverage[f.name] = float(np.mean(np.all(np.abs(f.dev_m) <= sol["radius"][k], axis=1)))
        groups_out[g] = {"n_flights": len(fl), "n_samples": n, "mean_radius_m": sol["total"] / (3 * n),
                         "mean_radius_lower_m": sol["total_lower"] / (3 * n), "rms_deviation_m": rms,
                         "mean_radius_over_rms_dev": sol["total"] / (3 * n) / rms if rms > 0 else float("inf"),
                         "optimal": bool(sol["optimal"])}
        total += sol["total"]
        lower += sol["total_lower"]
        n_all += n
        optimal &= bool(sol["optimal"])
    rms = float(np.sqrt(np.mean(np.concatenate([f.dev_m.ravel() for f in flights]) ** 2)))
    mr, ml = total / (3 * n_all), lower / (3 * n_all)
    return TubeBound(ratio=mr / rms, ratio_lower=ml / rms, mean_radius_m=mr, mean_radius_lower_m=ml, rms_deviation_m=rms,
                     optimal=optimal, target_coverage=float(target), grid_dt_s=dt, groups=groups_out, coverage=coverage,
                     constant=constant)
