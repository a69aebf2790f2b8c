"""Calibration of uncertainty ranges from flown logs (issue: tubes that bound real flights).

For each flight, the engine recomputes the tubes of its logged desired trajectory with the thesis's
parametric ranges δp *and* unit ranges for the extra sources (initial-state offsets, constant external
forces: :data:`SOURCE_GROUPS`). Because W is diagonal, the squared radius of every position component is

    r²(t; θ) = r²_param(t) + Σ_g θ_g² b_g(t),     b_g = Σ_{j ∈ g} Π_j(t)²

so the tubes of any ranges θ (one scalar per group, shared by the group's components) follow from one
sensitivity run per flight. :func:`fit_ranges` finds small θ whose tubes hold the measured (mocap)
deviations from the nominal closed loop on at least ``target`` of the samples of *every* flight: start
from ranges large enough, then shrink one group at a time by bisection while the constraint holds, over
a few sweeps (the tubes only shrink, and never below the parametric ones).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flightsamp.dynamics.params import INITIAL_OFFSET_NAMES, QuadrotorParams, UncertainParameters, chapter6_uncertainty

#: Extra uncertainty sources, grouped; every group has one range θ_g (SI units of its members).
SOURCE_GROUPS: dict[str, tuple[str, ...]] = {
    "pos0_m": ("x0", "y0", "z0"),
    "vel0_m_s": ("vx0", "vy0", "vz0"),
    "att0_rad": ("roll0", "pitch0"),
    "force_xy_N": ("f_ext_x", "f_ext_y"),
    "force_z_N": ("f_ext_z",),
}


@dataclass(frozen=True)
class FlightSensitivity:
    """What the fit needs of one flight: deviations and radius terms at the tube samples.

    Attributes
    ----------
    name : str
    time_s : (N,) sample times.
    dev_m : (N, 3) measured (mocap) minus nominal position, world.
    r2_param : (N, 3) squared parametric radii.
    r2_unit : (G, N, 3) squared radius of each source group at unit range.
    groups : tuple of group names.
    """

    name: str
    time_s: np.ndarray
    dev_m: np.ndarray
    r2_param: np.ndarray
    r2_unit: np.ndarray
    groups: tuple[str, ...]

    def radii(self, theta: np.ndarray) -> np.ndarray:
        """(N, 3) position radii for group ranges ``theta`` (G,)."""
        return np.sqrt(self.r2_param + np.einsum("g,gnk->nk", np.asarray(theta, dtype=float) ** 2, self.r2_unit))

    def coverage(self, theta: np.ndarray) -> float:
        """Share of samples whose deviation is inside the tube on all three axes."""
        return float(np.mean(np.all(np.abs(self.dev_m) <= self.radii(theta), axis=1)))


def resample_desired(desired, dt_s: float):
    """Every k-th sample of a finely sampled desired trajectory (k = dt_s / its dt, an integer)."""
    k = int(round(dt_s / desired.dt_s))
    if k < 1 or abs(k * desired.dt_s - dt_s) > 1e-9:
        raise ValueError(f"tube step {dt_s} s is not a multiple of the log's {desired.dt_s} s")
    return type(desired)(desired.samples[::k], desired.dt_s * k, desired.layout, desired.t0_s)


def flight_sensitivity(
    flight,
    gains,
    nominal: QuadrotorParams,
    parametric: UncertainParameters | None = None,
    groups: dict[str, tuple[str, ...]] = SOURCE_GROUPS,
    dt_s: float = 0.05,
    integrator: str = "rk3",
) -> FlightSensitivity:
    """Sensitivities of one flight's desired trajectory (nominal closed loop from its first desired sample)."""
    from flightsamp.sensitivity.closed_loop import quadrotor_lee

    parametric = parametric or chapter6_uncertainty(nominal)
    unc = extend_uncertainty(parametric, nominal, {g: 1.0 for g in groups}, groups)
    cl = quadrotor_lee(uncertainty=unc, nominal=nominal, gains=gains, integrator=integrator)
    traj = resample_desired(flight.desired, dt_s)
    res = cl.tubes(traj, store_sensitivity=True)
    col = {n: j for j, n in enumerate(cl.uncertainty.names)}
    Pi = res.Pi[:, 0:3, :]
    r2_param = np.sum((Pi[:, :, [col[n] for n in parametric.names]] * parametric.delta) ** 2, axis=2)
    r2_unit = np.stack([np.sum(Pi[:, :, [col[n] for n in members]] ** 2, axis=2) for members in groups.values()])
    t = res.time_s
    mo = flight.mocap
    inside = (t >= mo.time_s[0]) & (t <= mo.time_s[-1])
    meas = np.column_stack([np.interp(t[inside], mo.time_s, mo["pos"][:, i]) for i in range(3)])
    return FlightSensitivity(
        name=flight.name, time_s=t[inside], dev_m=meas - res.q_n[inside, 0:3], r2_param=r2_param[inside],
        r2_unit=r2_unit[:, inside], groups=tuple(groups),
    )


@dataclass(frozen=True)
class RangeFit:
    """Calibrated ranges and how they do on the flights they were fitted on.

    Attributes
    ----------
    ranges : dict group → θ_g (SI units: see :data:`SOURCE_GROUPS` names).
    target_coverage : float
    coverage : dict flight → share inside with the calibrated tubes.
    parametric_coverage : dict flight → share inside with the parametric tubes alone.
    mean_radius_m : float  mean position radius over all samples and axes.
    rms_deviation_m : float  RMS of the measured deviations.
    """

    ranges: dict[str, float]
    target_coverage: float
    coverage: dict[str, float]
    parametric_coverage: dict[str, float]
    mean_radius_m: float
    rms_deviation_m: float

    @property
    def theta(self) -> np.ndarray:
        return np.array(list(self.ranges.values()))

    def as_dict(self) -> dict:
        return {
            "ranges": self.ranges, "target_coverage": self.target_coverage, "coverage": self.coverage,
            "parametric_coverage": self.parametric_coverage, "mean_radius_m": self.mean_radius_m,
            "rms_deviation_m": self.rms_deviation_m, "mean_radius_over_rms_dev": self.mean_radius_m / self.rms_deviation_m,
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


def fit_ranges(flights: list[FlightSensitivity], target: float = 0.95, sweeps: int = 4, tol: float = 1e-3,
               orders: int = 8, seed: int = 0) -> RangeFit:
    """Small group ranges θ whose tubes hold ≥ ``target`` of the deviations of every flight.

    The greedy shrinking depends on the order of the groups: ``orders`` orders (the given one, then random
    ones from ``seed``) are tried and the one with the smallest mean radius is kept (deterministic).
    Raises ValueError when even very large ranges cannot reach the target (deviations the sources cannot
    explain, e.g. a flight that leaves its reference on purpose).
    """
    if not flights:
        raise ValueError("no flights to calibrate on")
    if not 0 < target < 1:
        raise ValueError(f"target coverage must be in (0, 1), got {target}")
    groups = flights[0].groups
    start = np.full(len(groups), 0.01)
    while _min_coverage(flights, start) < target:
        start *= 2
        if start[0] > 1e4:
            raise ValueError(f"no ranges of the sources {list(groups)} reach {target:.0%} coverage on every flight")
    rng = np.random.default_rng(seed)
    best, best_r = None, np.inf
    for i in range(orders):
        order = np.arange(len(groups)) if i == 0 else rng.permutation(len(groups))
        theta = _shrink(flights, start, order, target, sweeps, tol)
        r = np.mean([f.radii(theta).mean() for f in flights])
        if r < best_r:
            best, best_r = theta, r
    theta = best
    radii = np.concatenate([f.radii(theta).ravel() for f in flights])
    devs = np.concatenate([f.dev_m.ravel() for f in flights])
    zero = np.zeros_like(theta)
    return RangeFit(
        ranges=dict(zip(groups, map(float, theta))),
        target_coverage=target,
        coverage={f.name: f.coverage(theta) for f in flights},
        parametric_coverage={f.name: f.coverage(zero) for f in flights},
        mean_radius_m=float(radii.mean()),
        rms_deviation_m=float(np.sqrt(np.mean(devs**2))),
    )


def leave_one_out(flights: list[FlightSensitivity], target: float = 0.95) -> dict[str, dict]:
    """Fit on every flight but one and report coverage on the one left out."""
    out = {}
    for i, f in enumerate(flights):
        fit = fit_ranges(flights[:i] + flights[i + 1 :], target)
        out[f.name] = {
            "coverage": f.coverage(fit.theta),
            "parametric_coverage": f.coverage(np.zeros_like(fit.theta)),
            "mean_radius_over_rms_dev": float(f.radii(fit.theta).mean() / np.sqrt(np.mean(f.dev_m**2))),
            "ranges": fit.ranges,
        }
    return out


def extend_uncertainty(parametric: UncertainParameters, nominal: QuadrotorParams, ranges: dict[str, float],
                       groups: dict[str, tuple[str, ...]] = SOURCE_GROUPS) -> UncertainParameters:
    """The parametric model plus every member of each group with a positive range (initial-state offsets
    have nominal 0, disturbances the nominal parameter's value)."""
    names, nom, delta = list(parametric.names), list(parametric.nominal), list(parametric.delta)
    for g, members in groups.items():
        if ranges.get(g, 0.0) > 0:
            for n in members:
                names.append(n)
                nom.append(0.0 if n in INITIAL_OFFSET_NAMES else nominal.vector([n])[0])
                delta.append(ranges[g])
    return UncertainParameters(tuple(names), np.array(nom), np.array(delta))


def uncertainty_with_ranges(parametric: UncertainParameters, fit: RangeFit, nominal: QuadrotorParams,
                            groups: dict[str, tuple[str, ...]] = SOURCE_GROUPS) -> UncertainParameters:
    """The parametric model extended with the calibrated sources (for planning with honest tubes)."""
    return extend_uncertainty(parametric, nominal, fit.ranges, groups)
