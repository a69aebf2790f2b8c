"""Calibration of uncertainty ranges from flown logs (issue: tubes that bound real flights).

For each flight, the engine recomputes the tubes of its logged desired trajectory with the thesis's
parametric ranges δp *and* unit ranges for the extra sources (initial-state offsets, external forces and
torques, linear drag). Because W is diagonal, the squared radius of every position component is

    r²(t; θ) = r²_param(t) + Σ_g θ_g² b_g(t),     b_g = Σ_{j ∈ g} Π_j(t)²

so the tubes of any ranges θ (one scalar per group, shared by the group's members) follow from one
sensitivity run per flight, and r ≥ r_param for every θ: calibration never shrinks a tube below the
parametric one.

Sources
-------
:data:`SOURCE_GROUPS` is the first, coarse model (shared ranges for x/y/z). :data:`SHAPED_SOURCES` gives
every axis its own range, so each axis picks the sources whose *time profile* follows its deviation:
offsets decay, drag follows the velocity, and a constant disturbance named in :data:`SETTLED_SOURCES`
is *settled*: it already acts while the vehicle hovers at the start before the trajectory begins, so its
sensitivity starts at the hover equilibrium ∂q*/∂d (for a force, Δx = f/k_x from t = 0, e.g. 5 cm/N with
the thesis's k_x = 20 N/m) instead of 0 (:func:`settled_conditions`). The real flights of
``data/camp-flights`` start that way: their deviation at t = 0 is already the per-flight bias.

Known payloads and pseudo-sources
---------------------------------
A flight that carries rings on its perch (:func:`flight_payload_rings`) is measured from the centre the payload moves,
Σ_k Π_k Δp_k over the parameters a point mass at the perch tip changes (:func:`payload_step`, settled columns).
:data:`PSEUDO_SOURCES` are no model parameters but per-flight chain rules of parameter columns: the mass of each ring
(:func:`payload_direction`) and a thrust-coefficient error per volt of the flight's battery (:data:`KF_VOLTAGE_SOURCE`).
A trajectory's tubes (:func:`calibrated_tubes`) leave them out. :func:`phase_report` splits coverage and radius / RMS
by the phase of the reference speed (:data:`PHASES`).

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
(a cross-validated margin from the spread across flights), or ``"group-loo"`` for the same with whole groups
left out.

Cross-validation by experiment
------------------------------
Flights of one experiment (variant: one reference, one payload, one session) are alike, so leaving one flight out
judges the tubes on a flight whose siblings were fitted. :func:`flight_group` names a flight's experiment (its variant
folder, e.g. ``window/SARRTstar``, ``rings1/Opti``, ``Perche/1Ring``) and :func:`group_cross_validation` leaves one
whole group out of the pipeline at a time: the honest estimate of how the tubes do on a new day's experiment.
:func:`clean_mocap` drops (and counts, by reason) the mocap records that are not poses before a fit.
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.optimize import linprog

from flightsamp.dynamics.params import INITIAL_OFFSET_NAMES, QuadrotorParams, UncertainParameters, chapter6_uncertainty

log = logging.getLogger(__name__)

#: Extra uncertainty sources, grouped; every group has one range θ_g (SI units of its members).
SOURCE_GROUPS: dict[str, tuple[str, ...]] = {
    "pos0_m": ("x0", "y0", "z0"),
    "vel0_m_s": ("vx0", "vy0", "vz0"),
    "att0_rad": ("roll0", "pitch0"),
    "force_xy_N": ("f_ext_x", "f_ext_y"),
    "force_z_N": ("f_ext_z",),
}

#: One range per source and axis (group name = source name): settled constant forces (N, world ENU), linear
#: drag (N s/m), position (m), velocity (m/s) and roll/pitch (rad) offsets. Yaw and the body torques are
#: left out: to first order they barely move the position, so a coverage fit would give them huge ranges.
SHAPED_SOURCES: dict[str, tuple[str, ...]] = {
    n: (n,) for n in ("f_ext_x", "f_ext_y", "f_ext_z", "c_drag", "x0", "y0", "z0", "vx0", "vy0", "vz0", "roll0", "pitch0")
}

#: Constant disturbances whose sensitivity starts at the hover equilibrium in the shaped model.
SETTLED_SOURCES: tuple[str, ...] = ("f_ext_x", "f_ext_y", "f_ext_z")

#: The constant disturbances that can be settled (an equilibrium exists for them at hover).
SETTLEABLE = ("f_ext_x", "f_ext_y", "f_ext_z", "tau_ext_x", "tau_ext_y", "tau_ext_z", "m", "x_cx", "x_cy", "x_cz", "k_f", "k_tau")

#: Pseudo-source of a known payload's uncertainty: the mass of each ring on the perch, kg. It is no parameter of the
#: model: its sensitivity is the chain rule Σ_k Π_k ∂p_k/∂μ over the parameters a point mass at the perch tip changes
#: (:data:`PAYLOAD_PARAMETERS`, :func:`payload_direction`), settled at the hover (the rings are on the perch before the
#: start). Flights without a payload have a zero column.
RING_MASS_SOURCE = "ring_mass_kg"
#: The shaped sources plus the ring mass (``flightsamp calibrate --sources shaped+payload``).
PAYLOAD_SOURCES: dict[str, tuple[str, ...]] = {**SHAPED_SOURCES, RING_MASS_SOURCE: (RING_MASS_SOURCE,)}
#: The parameters a point mass rigidly attached to the body changes (:func:`flightsamp.optimize.base.attach_payload`).
PAYLOAD_PARAMETERS = ("m", "x_cx", "x_cy", "x_cz", "J_x", "J_y", "J_z")
#: Nominal mass of one ring, kg: the middle of the 10-50 g of the shared flights' README (section 10).
RING_MASS_KG = 0.03

#: Pseudo-source of a thrust-coefficient error that follows the battery: δk_f = β (V̄ − :data:`BATTERY_REF_V`), V̄ the
#: flight's median battery voltage (V, the Genom3 ``rc.log`` ``bat`` column, ``motors["battery_v"]``); its range β is
#: in N/Hz² per volt. Its column is the settled ∂q/∂k_f times (V̄ − V_ref): exact for a constant k_f per flight.
KF_VOLTAGE_SOURCE = "k_f_per_volt"
#: Reference battery voltage of :data:`KF_VOLTAGE_SOURCE`, V: the middle of the shared flights' 15.3-15.9 V medians.
BATTERY_REF_V = 15.6
#: The sources that are no parameter of the model (their columns are chain rules of parameter columns).
PSEUDO_SOURCES = (RING_MASS_SOURCE, KF_VOLTAGE_SOURCE)
#: The shaped sources plus a settled thrust-coefficient error, constant (``k_f``) and per volt of the battery.
THRUST_SOURCES: dict[str, tuple[str, ...]] = {**PAYLOAD_SOURCES, "k_f": ("k_f",), KF_VOLTAGE_SOURCE: (KF_VOLTAGE_SOURCE,)}


def flight_battery_v(flight) -> float:
    """Median logged battery voltage of a flight, V (``motors["battery_v"]``); NaN when none is logged."""
    mo = getattr(flight, "motors", None)
    if mo is None or "battery_v" not in mo:
        return float("nan")
    v = np.asarray(mo["battery_v"], dtype=float)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if len(v) else float("nan")


def flight_payload_rings(name: str) -> int:
    """Rings on the perch from the start of a flight, from its experiment name: ``Perche/<n>Ring/...`` → n (the arena
    perch flights of ``data/camp-flights``, README section 10); 0 otherwise."""
    import re

    m = re.search(r"(?:^|/)Perche/(\d+)Ring(?:/|$)", str(name).replace("\\", "/"))
    return int(m.group(1)) if m else 0


def payload_step(nominal: QuadrotorParams, n_rings: int, ring_kg: float = RING_MASS_KG, tip_body_m=None) -> dict[str, float]:
    """Δp of :data:`PAYLOAD_PARAMETERS` (SI) when ``n_rings`` rings of ``ring_kg`` each sit at the perch tip
    ``tip_body_m`` (body FLU, m; default the shared flights' perch, :class:`~flightsamp.worlds.schema.Perch`)."""
    from flightsamp.optimize.base import attach_payload

    loaded = attach_payload(nominal, n_rings * ring_kg, _perch_tip(tip_body_m))
    return {n: float(getattr(loaded, n) - getattr(nominal, n)) for n in PAYLOAD_PARAMETERS}


def payload_direction(nominal: QuadrotorParams, n_rings: int, ring_kg: float = RING_MASS_KG, tip_body_m=None) -> dict[str, float]:
    """∂p/∂μ of :data:`PAYLOAD_PARAMETERS` (SI per kg) for the mass μ of each of ``n_rings`` rings at the perch tip,
    at μ = ``ring_kg``: m' = m + nμ, c' = (m c + nμ r)/m', J'_ii = J_ii + nμ (‖r‖² − r_i²) (the payload of
    :func:`flightsamp.optimize.base.attach_payload`)."""
    r = _perch_tip(tip_body_m)
    m0 = nominal.m
    m1 = m0 + n_rings * ring_kg
    c0 = np.array([nominal.x_cx, nominal.x_cy, nominal.x_cz])
    dc = n_rings * (r - c0) * m0 / m1**2
    rr = float(r @ r)
    return {"m": float(n_rings), "x_cx": float(dc[0]), "x_cy": float(dc[1]), "x_cz": float(dc[2]),
            "J_x": n_rings * (rr - r[0] ** 2), "J_y": n_rings * (rr - r[1] ** 2), "J_z": n_rings * (rr - r[2] ** 2)}


def _perch_tip(tip_body_m) -> np.ndarray:
    if tip_body_m is None:
        from flightsamp.worlds.schema import Perch

        return np.asarray(Perch().tip_body_m, dtype=float)
    return np.asarray(tip_body_m, dtype=float)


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
    settled : tuple of the sources whose sensitivity starts at the hover equilibrium.
    reference_delay_s : the latency of the reference in the closed loop (0: none).
    payload_rings : rings on the perch (a known payload; ``dev_m`` is measured from the centre it moves).
    ref_speed_m_s : (N,) speed of the (delayed) reference at the samples, m/s (None: unknown); its phases:
        :func:`flight_phases`.
    """

    name: str
    time_s: np.ndarray
    dev_m: np.ndarray
    r2_param: np.ndarray
    r2_unit: np.ndarray
    groups: tuple[str, ...]
    settled: tuple[str, ...] = ()
    reference_delay_s: float = 0.0
    payload_rings: int = 0
    ref_speed_m_s: np.ndarray | None = None

    @cached_property
    def fingerprint(self) -> str:
        """A digest of everything a fit reads (memoises fits on the same flights)."""
        h = hashlib.blake2b(digest_size=16)
        for a in (self.dev_m, self.r2_param, self.r2_unit):
            h.update(np.ascontiguousarray(a, dtype=float).tobytes())
        h.update(repr((self.groups, self.settled, self.reference_delay_s, self.payload_rings)).encode())
        return h.hexdigest()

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


def delay_reference(desired, delay_s: float):
    """The desired trajectory as a controller that receives it ``delay_s`` (s) late sees it: q_d(t − τ) on the same
    time grid, the first sample held for the first τ (τ a multiple of the trajectory's dt, ≥ 0)."""
    k = int(round(delay_s / desired.dt_s))
    if delay_s < 0 or abs(k * desired.dt_s - delay_s) > 1e-9:
        raise ValueError(f"reference delay {delay_s} s is not a non-negative multiple of the log's {desired.dt_s} s")
    if k == 0:
        return desired
    if k >= len(desired):
        raise ValueError(f"reference delay {delay_s} s is longer than the trajectory")
    samples = np.vstack([np.repeat(desired.samples[:1], k, axis=0), desired.samples[:-k]])
    return type(desired)(samples, desired.dt_s, desired.layout, desired.t0_s)


def settled_conditions(cl, trajectory, names, duration_s: float = 10.0, tol: float = 1e-6):
    """S₀ on the first desired sample with the columns of ``names`` at the hover equilibrium.

    The vehicle hovers at the start before the trajectory begins, so a constant disturbance d has already
    moved it to the closed loop's equilibrium: ∂q(t₀)/∂d = ∂q*/∂d instead of 0. It is obtained with the
    exact sensitivity machinery itself: the desired first sample held for ``duration_s`` (s) from the root
    conditions, whose final Π converges to ∂q*/∂d because the closed loop is exponentially stable at
    hover; the other columns (parameters not named, initial-state offsets) keep the root conditions.

    Parameters
    ----------
    cl : ClosedLoop (quadrotor) whose uncertainty model contains ``names``.
    trajectory : DesiredTrajectory starting at rest (|v| ≤ 0.05 m/s, |a| ≤ 0.5 m/s², |ψ̇| ≤ 0.1 rad/s; the hover
        holds its first position and yaw with these set to 0).
    names : sources to settle (a subset of :data:`SETTLEABLE`).
    duration_s : hover time, s (10 s: the thesis's gains settle in ≈ 3 s).
    tol : largest change of the settled columns over the last second, relative to their size.

    Returns
    -------
    SensitivityConditions
    """
    from flightsamp.sensitivity.closed_loop import SensitivityConditions

    base = cl.initial_conditions(trajectory)
    names = tuple(names)
    if not names:
        return base
    bad = [n for n in names if n not in SETTLEABLE or n not in cl.uncertainty.names]
    if bad:
        raise ValueError(f"cannot settle {bad}: settleable constant sources of the model are "
                         f"{[n for n in SETTLEABLE if n in cl.uncertainty.names]}")
    lay = trajectory.layout
    q0 = trajectory.samples[0].copy()
    v, a, w = (float(np.max(np.abs(q0[lay[k]]))) for k in ("vel", "acc", "yaw_rate"))
    if v > 0.05 or a > 0.5 or w > 0.1:
        raise ValueError("settled sources need a trajectory that starts at rest (hover): the first desired sample has "
                         f"|v| {v:.3g} m/s, |a| {a:.3g} m/s², |yaw rate| {w:.3g} rad/s (limits 0.05, 0.5, 0.1)")
    for k in ("vel", "acc", "yaw_rate"):
        q0[lay[k]] = 0.0
    dt = float(trajectory.dt_s)
    n = max(2, int(round(duration_s / dt)))
    hover = type(trajectory)(np.repeat(q0[None], n, axis=0), dt, lay, trajectory.t0_s - n * dt)
    pre = cl.tubes(hover, cl.initial_conditions(hover), store_sensitivity=True)
    cols = [cl.uncertainty.names.index(n) for n in names]
    last = pre.Pi[-1][:, cols]
    before = pre.Pi[max(0, n - 1 - int(round(1.0 / dt)))][:, cols]
    change = np.max(np.abs(last - before)) / max(np.max(np.abs(last)), 1e-12)
    if not np.isfinite(change) or change > tol:
        raise ValueError(f"the hover before the start does not settle in {duration_s} s (relative change {change:.2g} "
                         "over the last second): the closed loop is not stable at hover")
    Pi0 = base.Pi.copy()
    Pi0[:, cols] = pre.final.Pi[:, cols]
    Pi_xi0 = base.Pi_xi.copy()
    Pi_xi0[:, cols] = pre.final.Pi_xi[:, cols]
    return SensitivityConditions(base.state, base.controller_state, Pi0, Pi_xi0, base.t_s)


def flight_sensitivity(
    flight,
    gains,
    nominal: QuadrotorParams,
    parametric: UncertainParameters | None = None,
    groups: dict[str, tuple[str, ...]] = SOURCE_GROUPS,
    dt_s: float = 0.05,
    integrator: str = "rk3",
    settled: tuple[str, ...] = (),
    reference_delay_s: float = 0.0,
    payload_rings: int | None = None,
    ring_mass_kg: float = RING_MASS_KG,
) -> FlightSensitivity:
    """Sensitivities of one flight's desired trajectory (nominal closed loop from its first desired sample).

    ``settled`` names the members of ``groups`` whose sensitivity starts at the hover equilibrium
    (:func:`settled_conditions`); the parametric tube is always the thesis's, from zero sensitivity.
    ``reference_delay_s``: the closed loop follows the reference that late (:func:`delay_reference`; an
    unmodelled actuator and estimation latency of the real vehicle), on the log's fine grid before resampling.

    A known payload (``payload_rings`` rings of ``ring_mass_kg`` each at the perch tip, from the start; None: from the
    flight's name, :func:`flight_payload_rings`) moves the tubes' centre by the first-order shift Σ_k Π_k Δp_k of the
    settled closed loop (:func:`payload_step`): the deviations are measured from that centre. When ``groups`` has the
    :data:`RING_MASS_SOURCE`, its unit column is the settled Σ_k Π_k ∂p_k/∂μ (:func:`payload_direction`: zero without
    a payload). The :data:`KF_VOLTAGE_SOURCE`'s unit column is the settled ∂q/∂k_f times the flight's battery voltage
    minus :data:`BATTERY_REF_V` (:func:`flight_battery_v`).
    """
    from flightsamp.systems.quadrotor import quadrotor_lee

    parametric = parametric or chapter6_uncertainty(nominal)
    members_all = {n for m in groups.values() for n in m}
    if set(settled) - members_all:
        raise ValueError(f"settled sources {sorted(set(settled) - members_all)} are not in the source groups")
    n_rings = flight_payload_rings(flight.name) if payload_rings is None else int(payload_rings)
    if n_rings < 0 or not (np.isfinite(ring_mass_kg) and ring_mass_kg >= 0):
        raise ValueError(f"payload: {n_rings} rings of {ring_mass_kg} kg (need ≥ 0 rings of a finite mass ≥ 0)")
    with_payload = n_rings > 0 or RING_MASS_SOURCE in members_all
    with_voltage = KF_VOLTAGE_SOURCE in members_all
    if with_voltage and not np.isfinite(volts := flight_battery_v(flight)):
        raise ValueError(f"{flight.name}: the source {KF_VOLTAGE_SOURCE} needs the battery voltage, and the log has none")
    unc = extend_uncertainty(parametric, nominal, {g: 1.0 for g in groups}, groups)
    needed = (PAYLOAD_PARAMETERS if with_payload else ()) + (("k_f",) if with_voltage else ())
    if needed:  # the parameters the pseudo-sources move, at unit range where the model lacks them
        extra = [n for n in dict.fromkeys(needed) if n not in unc.names]
        unc = type(unc)(unc.names + tuple(extra), np.append(unc.nominal, nominal.vector(extra)), np.append(unc.delta, np.ones(len(extra))))
    cl = quadrotor_lee(uncertainty=unc, nominal=nominal, gains=gains, integrator=integrator)
    traj = resample_desired(delay_reference(flight.desired, reference_delay_s), dt_s)
    res = cl.tubes(traj, store_sensitivity=True)
    col = {n: j for j, n in enumerate(cl.uncertainty.names)}
    Pi = res.Pi[:, 0:3, :]
    r2_param = np.sum((Pi[:, :, [col[n] for n in parametric.names]] * parametric.delta) ** 2, axis=2)
    shift = np.zeros_like(Pi[:, :, 0])
    ring_col = np.zeros_like(Pi[:, :, 0])
    volt_col = np.zeros_like(Pi[:, :, 0])
    if settled or with_payload or with_voltage:
        Pi = Pi.copy()
        # the inertia does not move the hover equilibrium: its columns keep the root conditions
        moved = (("m", "x_cx", "x_cy", "x_cz") if with_payload else ()) + (("k_f",) if with_voltage else ())
        Pi_s = cl.tubes(traj, settled_conditions(cl, traj, tuple(dict.fromkeys((*settled, *moved)))),
                        store_sensitivity=True).Pi[:, 0:3, :]
        cs = [col[n] for n in settled]
        Pi[:, :, cs] = Pi_s[:, :, cs]
        if with_payload:
            step = payload_step(nominal, n_rings, ring_mass_kg)
            direction = payload_direction(nominal, n_rings, ring_mass_kg)
            shift = sum(Pi_s[:, :, col[n]] * step[n] for n in PAYLOAD_PARAMETERS)
            ring_col = sum(Pi_s[:, :, col[n]] * direction[n] for n in PAYLOAD_PARAMETERS)
        if with_voltage:
            volt_col = Pi_s[:, :, col["k_f"]] * (volts - BATTERY_REF_V)
    pseudo = {(RING_MASS_SOURCE,): ring_col, (KF_VOLTAGE_SOURCE,): volt_col}
    if bad := [m for m in groups.values() if set(m) & set(PSEUDO_SOURCES) and tuple(m) not in pseudo]:
        raise ValueError(f"the sources {', '.join(PSEUDO_SOURCES)} must each be a group of their own, got {bad}")
    r2_unit = np.stack([pseudo[tuple(members)] ** 2 if tuple(members) in pseudo else np.sum(Pi[:, :, [col[n] for n in members]] ** 2, axis=2)
                        for members in groups.values()])
    inside, dev = tube_sample_deviation(flight, res)
    return FlightSensitivity(
        name=flight.name, time_s=res.time_s[inside], dev_m=dev - shift[inside], r2_param=r2_param[inside],
        r2_unit=r2_unit[:, inside], groups=tuple(groups), settled=tuple(settled), reference_delay_s=float(reference_delay_s),
        payload_rings=n_rings, ref_speed_m_s=np.linalg.norm(traj.samples[:, traj.layout["vel"]], axis=1)[inside],
    )


def tube_sample_deviation(flight, res) -> tuple[np.ndarray, np.ndarray]:
    """The samples the fit measures: (mask (N,) of the tube samples inside the mocap span, (M, 3) mocap position
    (linearly interpolated, world ENU, m) minus the tubes' nominal ``res.q_n`` at them)."""
    t = res.time_s
    mo = flight.mocap
    inside = (t >= mo.time_s[0]) & (t <= mo.time_s[-1])
    meas = np.column_stack([np.interp(t[inside], mo.time_s, mo["pos"][:, i]) for i in range(3)])
    return inside, meas - res.q_n[inside, 0:3]


def tube_sample_coverage(flight, res) -> float:
    """Share of the tube samples (inside the mocap span) whose mocap deviation is inside ``res.r_q`` on all three
    axes: the coverage :func:`fit_ranges` reports (:meth:`FlightSensitivity.coverage`)."""
    inside, dev = tube_sample_deviation(flight, res)
    if not inside.any():
        raise ValueError(f"no tube sample of {flight.name} lies inside its mocap span")
    return float(np.mean(np.all(np.abs(dev) <= res.r_q[inside, 0:3], axis=1)))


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
    rms_deviation_m : float  RMS of the measured deviations (from the nominal closed loop, the tubes' centre).
    method : str  "lp" or "greedy".
    margin : float  the scale applied to the fitted ranges (1: none).
    settled : tuple of the sources whose sensitivity starts at the hover equilibrium.
    reference_delay_s : the reference latency of the closed loop the ranges were fitted with, s.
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

    @property
    def theta(self) -> np.ndarray:
        return np.array(list(self.ranges.values()))

    def as_dict(self) -> dict:
        return {
            "ranges": self.ranges, "target_coverage": self.target_coverage, "coverage": self.coverage,
            "parametric_coverage": self.parametric_coverage, "mean_radius_m": self.mean_radius_m,
            "rms_deviation_m": self.rms_deviation_m, "mean_radius_over_rms_dev": self.mean_radius_m / self.rms_deviation_m,
            "method": self.method, "margin": self.margin, "settled": list(self.settled),
            "reference_delay_s": self.reference_delay_s,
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


def _greedy_theta(flights, target, sweeps, tol, orders, seed):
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
    return best


def _lp_theta(flights, target, iters: int = 6, mm_steps: int = 2):
    """Ranges of the smallest mean radius with ≥ target of every flight's samples inside (see the module doc)."""
    G = len(flights[0].groups)
    P = np.concatenate([f.r2_param.ravel() for f in flights])  # (M,) entries = sample × axis
    B = np.concatenate([f.r2_unit.reshape(G, -1) for f in flights], axis=1).T  # (M, G)
    D = np.concatenate([(f.dev_m**2).ravel() for f in flights])
    n_s = [len(f.dev_m) for f in flights]
    flight_of = np.repeat(np.arange(len(flights)), n_s)  # per sample
    allowed = [int(np.floor((1 - target) * n + 1e-9)) for n in n_s]
    excess = D > P
    coverable = B.max(axis=1) > 0
    never = np.any((excess & ~coverable).reshape(-1, 3), axis=1)  # samples no range can bring inside
    for i, f in enumerate(flights):
        if never[flight_of == i].sum() > allowed[i]:
            raise ValueError(f"no ranges of the sources {list(f.groups)} reach {target:.0%} coverage on {f.name}: "
                             f"{never[flight_of == i].sum()} samples lie outside where no source moves the position")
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
                res = linprog(cs / cs.max(), A_ub=-As, b_ub=-np.ones(len(As)), bounds=(0, None), method="highs")
                if res.status != 0:
                    raise ValueError(f"range fit: linear programme failed ({res.message})")
                v[live] = res.x / scale[live]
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


def _needed_scale(flight: FlightSensitivity, theta: np.ndarray, target: float, s_max: float = 10.0) -> float:
    """The smallest s ≥ 1 with coverage(s θ) ≥ target (coverage grows with s), at most ``s_max``."""
    if flight.coverage(theta) >= target:
        return 1.0
    if flight.coverage(theta * s_max) < target:
        return s_max
    lo, hi = 1.0, s_max
    while hi - lo > 1e-3:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if flight.coverage(theta * mid) >= target else (mid, hi)
    return hi


def loo_margin(flights: list[FlightSensitivity], target: float = 0.95, method: str = "lp", **kw) -> float:
    """Cross-validated margin: the largest, over the flights, of the scale that the ranges fitted on the
    *other* flights need to reach ``target`` on the one left out (≥ 1; at least 3 flights)."""
    if len(flights) < 3:
        raise ValueError(f"a leave-one-out margin needs at least 3 flights, got {len(flights)}")
    scales = []
    for i, f in enumerate(flights):
        theta = _fit_theta(flights[:i] + flights[i + 1 :], target, method, **kw)
        scales.append(_needed_scale(f, theta, target))
    return float(max(scales))


#: fits already made in this process, keyed on the flights' fingerprints and the fit's settings (leave-one-out and
#: its margins refit the same subsets many times); bounded, cleared when full
_FITS: dict[tuple, np.ndarray] = {}
_FITS_MAX = 4096


def _fit_theta(flights, target, method, sweeps=4, tol=1e-3, orders=8, seed=0):
    if method not in ("lp", "greedy"):
        raise ValueError(f"unknown range-fit method {method!r} (lp, greedy)")
    key = (tuple(f.fingerprint for f in flights), float(target), method, sweeps, tol, orders, seed)
    if key not in _FITS:
        if len(_FITS) >= _FITS_MAX:
            _FITS.clear()
        _FITS[key] = _lp_theta(flights, target) if method == "lp" else _greedy_theta(flights, target, sweeps, tol, orders, seed)
    return _FITS[key].copy()


def fit_ranges(flights: list[FlightSensitivity], target: float = 0.95, sweeps: int = 4, tol: float = 1e-3,
               orders: int = 8, seed: int = 0, method: str = "lp", margin: float | str = 1.0) -> RangeFit:
    """Small group ranges θ whose tubes hold ≥ ``target`` of the deviations of every flight.

    ``method``: "lp" (default, smallest mean radius by linear programming, see the module doc) or "greedy"
    (bisection per group; it depends on the order of the groups: ``orders`` orders, the given one then
    random ones from ``seed``, are tried and the one with the smallest mean radius is kept).
    ``margin``: a scale ≥ 1 applied to the fitted ranges, "loo" (:func:`loo_margin`) or "group-loo"
    (:func:`group_loo_margin`: the groups of :func:`flight_group` left out in turn).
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
           for f in flights):
        raise ValueError("flights computed with different source groups, settled sources or reference delays")
    zero = np.zeros(len(groups))
    if _min_coverage(flights, zero) >= target:
        theta = zero
    else:
        theta = _fit_theta(flights, target, method, sweeps, tol, orders, seed)
    if margin == "loo":
        margin = loo_margin(flights, target, method, sweeps=sweeps, tol=tol, orders=orders, seed=seed)
    elif margin == "group-loo":
        margin = group_loo_margin(flights, target, method, sweeps=sweeps, tol=tol, orders=orders, seed=seed)
    margin = float(margin)
    if not (np.isfinite(margin) and margin >= 1.0):
        raise ValueError(f"margin must be a number >= 1, 'loo' or 'group-loo', got {margin}")
    theta = theta * margin
    radii = np.concatenate([f.radii(theta).ravel() for f in flights])
    devs = np.concatenate([f.dev_m.ravel() for f in flights])
    return RangeFit(
        ranges=dict(zip(groups, map(float, theta))),
        target_coverage=target,
        coverage={f.name: f.coverage(theta) for f in flights},
        parametric_coverage={f.name: f.coverage(zero) for f in flights},
        mean_radius_m=float(radii.mean()),
        rms_deviation_m=float(np.sqrt(np.mean(devs**2))),
        method=method, margin=margin, settled=flights[0].settled, reference_delay_s=flights[0].reference_delay_s,
    )


def leave_one_out(flights: list[FlightSensitivity], target: float = 0.95, **fit_kw) -> dict[str, dict]:
    """Fit on every flight but one (``fit_kw`` as :func:`fit_ranges`) and report coverage on the one left out."""
    out = {}
    for i, f in enumerate(flights):
        fit = fit_ranges(flights[:i] + flights[i + 1 :], target, **fit_kw)
        out[f.name] = {
            "coverage": f.coverage(fit.theta),
            "parametric_coverage": f.coverage(np.zeros_like(fit.theta)),
            "mean_radius_over_rms_dev": float(f.radii(fit.theta).mean() / np.sqrt(np.mean(f.dev_m**2))),
            "margin": fit.margin,
            "ranges": fit.ranges,
        }
    return out


def select_reference_delay(candidates: dict[float, list[FlightSensitivity]], target: float = 0.95, method: str = "lp") -> float:
    """The reference delay (s) among ``candidates`` (delay → the flights' sensitivities computed with it) whose
    fit without margin has the smallest mean radius: the latency that lets the sources explain the flights best."""
    if not candidates:
        raise ValueError("no reference delays to choose from")
    if len(candidates) == 1:
        return next(iter(candidates))
    size = {}
    for tau, flights in candidates.items():
        try:
            size[tau] = fit_ranges(flights, target, method=method).mean_radius_m
        except ValueError:
            continue
    if not size:
        raise ValueError(f"no reference delay of {sorted(candidates)} s reaches {target:.0%} coverage on every flight")
    return min(size, key=size.get)


def calibrate_ranges(candidates: dict[float, list[FlightSensitivity]], target: float = 0.95, method: str = "lp",
                     margin: float | str = 1.0) -> RangeFit:
    """:func:`select_reference_delay`, then :func:`fit_ranges` with ``margin`` at the chosen delay."""
    tau = select_reference_delay(candidates, target, method)
    return fit_ranges(candidates[tau], target, method=method, margin=margin)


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
        out[f.name] = {
            "coverage": f.coverage(fit.theta),
            "parametric_coverage": f.coverage(np.zeros_like(fit.theta)),
            "mean_radius_over_rms_dev": float(f.radii(fit.theta).mean() / np.sqrt(np.mean(f.dev_m**2))),
            "margin": fit.margin, "reference_delay_s": fit.reference_delay_s, "ranges": fit.ranges,
        }
        if progress is not None:
            progress(i + 1, n)
    return out


# ------------------------------------------------------------------------------- grouped cross-validation
def flight_group(name: str) -> str:
    """The experiment a flight belongs to: its name without the last part (the repeated run).

    Genom3 flights are named by their folder's last three parts (:func:`~flightsamp.logs.genom.flight_name`), so the
    group is the variant folder: ``window/RRTstar/Traj_0`` → ``window/RRTstar``, ``rings1/Opti/Traj_3`` →
    ``rings1/Opti``, ``arena/Perche/0Ring/0Ring_2`` (named ``Perche/0Ring/0Ring_2``) → ``Perche/0Ring``. Flights of one
    variant share one reference and one payload and were flown in one session; a group left out stands for a new
    experiment. A name without ``/`` (e.g. an MCAP log's) is its own group.
    """
    parts = [p for p in str(name).replace("\\", "/").split("/") if p]
    return "/".join(parts[:-1]) if len(parts) > 1 else str(name)


def group_indices(flights) -> dict[str, list[int]]:
    """group → indices of its flights (``flights``: objects with a ``name``), groups in order of first appearance."""
    out: dict[str, list[int]] = {}
    for i, f in enumerate(flights):
        out.setdefault(flight_group(f.name), []).append(i)
    return out


def group_loo_margin(flights: list[FlightSensitivity], target: float = 0.95, method: str = "lp", **kw) -> float:
    """Cross-validated margin by experiment: the largest, over the groups of :func:`flight_group`, of the scale that
    the ranges fitted on the *other groups* need to reach ``target`` on every flight of the group left out (≥ 1; at
    least 3 groups)."""
    groups = group_indices(flights)
    if len(groups) < 3:
        raise ValueError(f"a leave-one-group-out margin needs flights of at least 3 groups, got {len(groups)} "
                         f"({', '.join(groups)})")
    scales = []
    for idx in groups.values():
        held = set(idx)
        theta = _fit_theta([f for i, f in enumerate(flights) if i not in held], target, method, **kw)
        scales += [_needed_scale(flights[i], theta, target) for i in idx]
    return float(max(scales))


#: Phases of a flight by its reference speed, m/s: [lower, upper) bounds. The catch of a ring is not a phase of its own:
#: the ring poses of the shared flights are not logged (their README, section 6.2).
PHASES: dict[str, tuple[float, float]] = {"hover": (0.0, 0.1), "transit": (0.1, 0.8), "fast_transit": (0.8, np.inf)}


def flight_phases(f: FlightSensitivity) -> dict[str, np.ndarray]:
    """phase of :data:`PHASES` → (N,) mask of the flight's samples in it (empty when the reference speed is unknown)."""
    if f.ref_speed_m_s is None:
        return {}
    return {p: (f.ref_speed_m_s >= lo) & (f.ref_speed_m_s < hi) for p, (lo, hi) in PHASES.items()}


def phase_report(pairs) -> dict[str, dict]:
    """phase → {n_samples, coverage, mean_radius_m, rms_deviation_m, mean_radius_over_rms_dev} pooled over
    ``pairs`` of (FlightSensitivity, θ); phases without samples are left out."""
    acc: dict[str, list] = {}
    for f, theta in pairs:
        r = f.radii(theta)
        for p, mask in flight_phases(f).items():
            if mask.any():
                acc.setdefault(p, []).append((r[mask], f.dev_m[mask]))
    out = {}
    for p, parts in acc.items():
        r = np.concatenate([a for a, _ in parts])
        d = np.concatenate([b for _, b in parts])
        rms = float(np.sqrt(np.mean(d**2)))
        out[p] = {"n_samples": len(r), "coverage": float(np.mean(np.all(np.abs(d) <= r, axis=1))),
                  "mean_radius_m": float(r.mean()), "rms_deviation_m": rms,
                  "mean_radius_over_rms_dev": float(r.mean() / rms) if rms > 0 else float("inf")}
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
    flights : dict flight → {group, coverage, parametric_coverage, mean_radius_over_rms_dev}.
    groups : dict group → {flights, train_flights, coverage_min, flights_at_target, n_flights,
        mean_radius_over_rms_dev (mean radius over the group's samples and axes / RMS of their deviations),
        mean_radius_m, rms_deviation_m, margin, reference_delay_s, ranges}.
    coverage_min : float  smallest coverage over all held-out flights.
    flights_at_target : int  held-out flights with coverage ≥ target.
    mean_radius_over_rms_dev : float  pooled over all held-out flights (mean radius / RMS deviation, m / m).
    parametric_only_coverage : float  smallest coverage of the parametric tubes alone at the folds' delays.
    phases : dict phase → :func:`phase_report` pooled over all held-out flights (each flight also has its own
        ``phases``).
    """

    target_coverage: float
    flights: dict[str, dict]
    groups: dict[str, dict]
    coverage_min: float
    flights_at_target: int
    mean_radius_over_rms_dev: float
    parametric_only_coverage: float
    phases: dict[str, dict] | None = None

    def as_dict(self) -> dict:
        return {"target_coverage": self.target_coverage, "coverage_min": self.coverage_min,
                "flights_at_target": self.flights_at_target, "n_flights": len(self.flights),
                "mean_radius_over_rms_dev": self.mean_radius_over_rms_dev,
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
    radii_all, dev2_all, par_cov, held_pairs = [], [], [], []
    for g, idx in groups.items():
        held = set(idx)
        train = {t: [f for i, f in enumerate(fl) if i not in held] for t, fl in candidates.items()}
        fit = calibrate_ranges(train, target, **kw)
        zero = np.zeros_like(fit.theta)
        radii, dev2, cov = [], [], []
        for i in idx:
            f = candidates[fit.reference_delay_s][i]
            r = f.radii(fit.theta)
            c = f.coverage(fit.theta)
            pc = f.coverage(zero)
            flights_out[f.name] = {"group": g, "coverage": c, "parametric_coverage": pc,
                                   "mean_radius_over_rms_dev": float(r.mean() / np.sqrt(np.mean(f.dev_m**2))),
                                   "phases": phase_report([(f, fit.theta)])}
            held_pairs.append((f, fit.theta))
            radii.append(r.ravel())
            dev2.append((f.dev_m**2).ravel())
            cov.append(c)
            par_cov.append(pc)
        radii, dev2 = np.concatenate(radii), np.concatenate(dev2)
        radii_all.append(radii)
        dev2_all.append(dev2)
        groups_out[g] = {
            "flights": [base[i].name for i in idx], "train_flights": [f.name for f in train[taus[0]]],
            "n_flights": len(idx), "coverage_min": float(min(cov)), "flights_at_target": int(sum(c >= target for c in cov)),
            "mean_radius_over_rms_dev": float(radii.mean() / np.sqrt(dev2.mean())), "mean_radius_m": float(radii.mean()),
            "rms_deviation_m": float(np.sqrt(dev2.mean())), "margin": fit.margin,
            "reference_delay_s": fit.reference_delay_s, "ranges": fit.ranges,
        }
        if progress is not None:
            progress(len(groups_out), len(groups))
    cov_all = [v["coverage"] for v in flights_out.values()]
    radii_all, dev2_all = np.concatenate(radii_all), np.concatenate(dev2_all)
    return GroupCV(
        target_coverage=target, flights=flights_out, groups=groups_out, coverage_min=float(min(cov_all)),
        flights_at_target=int(sum(c >= target for c in cov_all)),
        mean_radius_over_rms_dev=float(radii_all.mean() / np.sqrt(dev2_all.mean())),
        parametric_only_coverage=float(min(par_cov)), phases=phase_report(held_pairs),
    )


# ------------------------------------------------------------------------------------------- data hygiene
def clean_mocap(flight):
    """The flight with only the mocap records that are poses (:func:`~flightsamp.logs.flight.valid_pose_mask`, time
    finite), and what was dropped: ``(flight, {"at_import": {...}, "here": {...}, "total": n})``.

    ``at_import``: what the Genom3 importer dropped before (its ``invalid_mocap_reasons`` by reason, else its
    ``invalid_samples["mocap"]`` count as ``unknown_reason``: an MCAP log's metadata is JSON text); ``here``: the
    records of the flight's mocap series refused now, by :func:`~flightsamp.logs.flight.invalid_pose_reasons` plus
    ``non_finite_time``. A drop-out interpolated as a pose would read as a metres-large deviation.
    """
    import dataclasses
    import json

    from flightsamp.logs.flight import Series, invalid_pose_reasons, valid_pose_mask

    def meta(key):
        v = (flight.metadata or {}).get(key)
        if isinstance(v, str):
            try:
                v = json.loads(v)
            except json.JSONDecodeError:
                return None
        return v if isinstance(v, dict) else None

    at_import: dict[str, int] = {}
    reasons = meta("invalid_mocap_reasons")
    if reasons:
        at_import = {k: int(v) for k, v in reasons.items() if int(v)}
    elif (inv := meta("invalid_samples")) and int(inv.get("mocap", 0)):
        at_import = {"unknown_reason": int(inv["mocap"])}
    mo = flight.mocap
    here: dict[str, int] = {}
    if mo is not None and len(mo):
        t = mo.time_s
        if "quat" in mo:
            ok = valid_pose_mask(mo["pos"], mo["quat"])
            here = invalid_pose_reasons(mo["pos"], mo["quat"])
        else:
            ok = np.isfinite(np.asarray(mo["pos"], dtype=float)).all(axis=1)
            here = {"non_finite": int((~ok).sum())}
        here["non_finite_time"] = int((ok & ~np.isfinite(t)).sum())
        ok &= np.isfinite(t)
        here = {k: v for k, v in here.items() if v}
        if not ok.all():
            mo = Series(t[ok], {k: np.asarray(v)[ok] for k, v in mo.fields.items()})
            flight = dataclasses.replace(flight, mocap=mo)
    total = sum(at_import.values()) + sum(here.values())
    return flight, {"at_import": at_import, "here": here, "total": int(total)}


def extend_uncertainty(parametric: UncertainParameters, nominal: QuadrotorParams, ranges: dict[str, float],
                       groups: dict[str, tuple[str, ...]] = SOURCE_GROUPS) -> UncertainParameters:
    """The parametric model plus every member of each group with a positive range (initial-state offsets
    have nominal 0, disturbances the nominal parameter's value). The :data:`PSEUDO_SOURCES` are left out: a
    trajectory's tubes carry no payload and no battery (:func:`flight_sensitivity` adds them per flight)."""
    names, nom, delta = list(parametric.names), list(parametric.nominal), list(parametric.delta)
    for g, members in groups.items():
        if ranges.get(g, 0.0) > 0:
            for n in members:
                if n in PSEUDO_SOURCES:   # no parameter of the model: a chain rule of parameter columns per flight
                    continue
                names.append(n)
                nom.append(0.0 if n in INITIAL_OFFSET_NAMES else nominal.vector([n])[0])
                delta.append(ranges[g])
    return UncertainParameters(tuple(names), np.array(nom), np.array(delta))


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

    Returns the :class:`~flightsamp.sensitivity.closed_loop.TubeResult` (its ``r_q[:, :3]`` are the radii the fit
    was made with) and the closed loop.
    """
    from flightsamp.systems.quadrotor import quadrotor_lee

    unc = uncertainty_with_ranges(parametric, fit, nominal, groups)
    cl = quadrotor_lee(uncertainty=unc, nominal=nominal, gains=gains, integrator=integrator)
    traj = delay_reference(trajectory, fit.reference_delay_s)
    if dt_s is not None:
        traj = resample_desired(traj, dt_s)
    settled = tuple(n for n in fit.settled if n in unc.names)
    return cl.tubes(traj, settled_conditions(cl, traj, settled)), cl


# ------------------------------------------------------------------------------------------- ranges file
#: ``format`` and ``version`` of the JSON that ``flightsamp calibrate --json`` writes (docs/logs.md).
RANGES_FORMAT = "flightsamp-calibrated-ranges"
RANGES_VERSION = 1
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
        dt_s = _finite(d, "dt_s", lo_open=True)
        integrator = d["integrator"]
        if integrator not in INTEGRATORS:
            raise ValueError(f"'integrator' must be one of {', '.join(INTEGRATORS)}, got {integrator!r}")
        fit = RangeFit(ranges=theta, target_coverage=float(d.get("target_coverage", float("nan"))),
                       coverage=dict(d.get("coverage", {})), parametric_coverage=dict(d.get("parametric_coverage", {})),
                       mean_radius_m=float(d.get("mean_radius_m", float("nan"))),
                       rms_deviation_m=float(d.get("rms_deviation_m", float("nan"))), method=str(d.get("method", "")),
                       margin=float(d.get("margin", 1.0)), settled=tuple(settled),
                       reference_delay_s=_finite(d, "reference_delay_s"))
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
