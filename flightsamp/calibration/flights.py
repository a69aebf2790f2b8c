"""Sensitivities of flown logs: what a range fit needs of one flight (issue: tubes that bound real flights).

For each flight, the engine recomputes the tubes of its logged desired trajectory with the thesis's
parametric ranges δp *and* unit ranges for the extra sources (initial-state offsets, external forces and
torques, linear drag). Because W is diagonal, the squared radius of every position component is

    r²(t; θ) = r²_param(t) + Σ_g θ_g² b_g(t),     b_g = Σ_{j ∈ g} Π_j(t)²

so the tubes of any ranges θ (one scalar per group, shared by the group's members) follow from one
sensitivity run per flight, and r ≥ r_param for every θ: calibration never shrinks a tube below the
parametric one.

:func:`flight_group` names a flight's experiment; :func:`clean_mocap` drops (and counts, by reason) the mocap
records that are not poses before a fit.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from flightsamp.calibration.sources import (
    BATTERY_REF_V,
    KF_VOLTAGE_SOURCE,
    PAYLOAD_PARAMETERS,
    PSEUDO_SOURCES,
    RING_MASS_KG,
    RING_MASS_SOURCE,
    SOURCE_GROUPS,
    extend_uncertainty,
    flight_battery_v,
    flight_payload_rings,
    payload_direction,
    payload_step,
    settled_conditions,
)
from flightsamp.dynamics.params import QuadrotorParams, UncertainParameters, chapter6_uncertainty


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
    centre_sources : the settled sources whose nominal value a fit may move (a fitted centre, :func:`fit_centre`).
    centre_unit : (C, N, 3) signed settled position sensitivities ∂q/∂d (m per SI unit of each centre source) at the
        samples (None when ``centre_sources`` is empty): a nominal bias d̄ moves the tube's centre by Σ_c d̄_c col_c.
    nominal_dev_m : (N, 3) the samples' deviation from the nominal closed loop (the default model's centre), m, world,
        kept when ``dev_m`` is measured from a moved centre (:meth:`centred`, :func:`observe_start`); None: ``dev_m``
        is that deviation. Read it as :attr:`dev_nominal_m`; no fit reads it.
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
    centre_sources: tuple[str, ...] = ()
    centre_unit: np.ndarray | None = None
    nominal_dev_m: np.ndarray | None = None

    @property
    def dev_nominal_m(self) -> np.ndarray:
        """(N, 3) deviation of the samples from the nominal closed loop, m, world (``dev_m`` when the centre has not
        moved): the flights' own spread, the denominator of ``mean_radius_over_nominal_rms_dev``."""
        return self.dev_m if self.nominal_dev_m is None else self.nominal_dev_m

    @cached_property
    def fingerprint(self) -> str:
        """A digest of everything a fit reads (memoises fits on the same flights)."""
        h = hashlib.blake2b(digest_size=16)
        for a in (self.dev_m, self.r2_param, self.r2_unit):
            h.update(np.ascontiguousarray(a, dtype=float).tobytes())
        h.update(repr((self.groups, self.settled, self.reference_delay_s, self.payload_rings, self.centre_sources)).encode())
        if self.centre_unit is not None:
            h.update(np.ascontiguousarray(self.centre_unit, dtype=float).tobytes())
        return h.hexdigest()

    def centre_shift(self, centre) -> np.ndarray:
        """(N, 3) first-order move of the tube's centre, m, for nominal biases ``centre`` (C,) of the centre sources."""
        centre = np.asarray(centre, dtype=float)
        if self.centre_unit is None or not len(centre):
            return np.zeros_like(self.dev_m)
        return np.einsum("c,cnk->nk", centre, self.centre_unit)

    def centred(self, centre) -> FlightSensitivity:
        """The flight measured from the centre moved by ``centre`` (C,): ``dev_m`` minus :meth:`centre_shift`."""
        import dataclasses

        centre = np.asarray(centre, dtype=float)
        if not len(centre) or not np.any(centre):
            return self
        return dataclasses.replace(self, dev_m=self.dev_m - self.centre_shift(centre), nominal_dev_m=self.dev_nominal_m)

    def radii(self, theta: np.ndarray) -> np.ndarray:
        """(N, 3) position radii for group ranges ``theta`` (G,)."""
        return np.sqrt(self.r2_param + np.einsum("g,gnk->nk", np.asarray(theta, dtype=float) ** 2, self.r2_unit))

    def coverage(self, theta: np.ndarray) -> float:
        """Share of samples whose deviation is inside the tube on all three axes."""
        return float(np.mean(np.all(np.abs(self.dev_m) <= self.radii(theta), axis=1)))


def fit_centre(flights: list[FlightSensitivity]) -> np.ndarray:
    """Nominal biases d̄ (C,) of the flights' centre sources (SI: N for forces) by least squares over all their samples
    and axes: argmin Σ ‖dev − Σ_c d̄_c col_c‖² (:attr:`FlightSensitivity.centre_unit`); empty without centre sources."""
    if not flights or not flights[0].centre_sources:
        return np.zeros(0)
    if any(f.centre_sources != flights[0].centre_sources for f in flights):
        raise ValueError("flights computed with different centre sources")
    A = sum(np.einsum("cnk,dnk->cd", f.centre_unit, f.centre_unit) for f in flights)
    b = sum(np.einsum("cnk,nk->c", f.centre_unit, f.dev_m) for f in flights)
    return np.linalg.lstsq(A, b, rcond=None)[0]


#: Default observation window of :func:`observe_start`, s from the first tube sample: the first hover phase, before the
#: reference of the shared flights moves.
START_WINDOW_S = 0.2


@dataclass(frozen=True)
class ObservedStart:
    """A flight measured from the centre that its own start reveals (:func:`observe_start`).

    Attributes
    ----------
    flight : the FlightSensitivity after the window, measured from the observed centre (the window's samples removed;
        no centre sources left, so a fit does not move its centre again).
    centre : (C,) biases of the centre sources inferred from the window (SI: N for forces).
    window_s : observation window, s from the first tube sample.
    n_excluded : tube samples in the window (not judged: they were used to infer the centre).
    """

    flight: FlightSensitivity
    centre: np.ndarray
    window_s: float
    n_excluded: int


def observe_start(f: FlightSensitivity, window_s: float = START_WINDOW_S) -> ObservedStart:
    """The start-conditioned flight: the settled biases of its centre sources that hold its measured deviation over the
    first ``window_s`` s (least squares over those samples and axes, the signed settled columns
    :attr:`FlightSensitivity.centre_unit`), its tube centred on them for the whole flight, the window's samples removed.

    A tube of such flights is conditioned on a measurement taken at the start of the flight (for conformance and
    monitoring of a flight, not for planning one offline): its ranges cover what the start does not reveal. The
    window must lie in the first hover (the shared flights' logs begin at the first reference sample, hovering).
    """
    if not f.centre_sources or f.centre_unit is None:
        raise ValueError(f"{f.name}: an observed start needs centre sources (flight_sensitivity(..., centre=...))")
    if not (np.isfinite(window_s) and window_s >= 0):
        raise ValueError(f"start observation window must be a finite number of seconds >= 0, got {window_s}")
    m = f.time_s - f.time_s[0] <= window_s + 1e-9
    if m.all():
        raise ValueError(f"{f.name}: the start window of {window_s} s covers the whole flight")
    C = f.centre_unit[:, m]
    centre = np.linalg.lstsq(np.einsum("cnk,dnk->cd", C, C), np.einsum("cnk,nk->c", C, f.dev_m[m]), rcond=None)[0]
    g = f.centred(centre)
    keep = ~m
    import dataclasses

    g = dataclasses.replace(g, time_s=g.time_s[keep], dev_m=g.dev_m[keep], r2_param=g.r2_param[keep],
                            nominal_dev_m=f.dev_nominal_m[keep],
                            r2_unit=g.r2_unit[:, keep], centre_sources=(), centre_unit=None,   # centred: no refit
                            ref_speed_m_s=None if g.ref_speed_m_s is None else g.ref_speed_m_s[keep])
    return ObservedStart(flight=g, centre=centre, window_s=float(window_s), n_excluded=int(m.sum()))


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
    centre: tuple[str, ...] = (),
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

    ``centre`` names settled sources (a subset of ``settled``) whose signed settled columns are kept
    (:attr:`FlightSensitivity.centre_unit`): a fit may then move their nominal value (:func:`fit_centre`).
    """
    from flightsamp.systems.quadrotor import quadrotor_lee

    parametric = parametric or chapter6_uncertainty(nominal)
    members_all = {n for m in groups.values() for n in m}
    if set(settled) - members_all:
        raise ValueError(f"settled sources {sorted(set(settled) - members_all)} are not in the source groups")
    if set(centre) - set(settled):
        raise ValueError(f"centre sources {sorted(set(centre) - set(settled))} are not settled sources")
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
    centre_unit = np.stack([Pi[inside, :, col[n]] for n in centre]).copy() if centre else None
    return FlightSensitivity(
        name=flight.name, time_s=res.time_s[inside], dev_m=dev - shift[inside], r2_param=r2_param[inside],
        r2_unit=r2_unit[:, inside], groups=tuple(groups), settled=tuple(settled), reference_delay_s=float(reference_delay_s),
        payload_rings=n_rings, ref_speed_m_s=np.linalg.norm(traj.samples[:, traj.layout["vel"]], axis=1)[inside],
        centre_sources=tuple(centre), centre_unit=centre_unit,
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


def mocap_digest(flight) -> str:
    """A digest of a flight's mocap records (times and every field's values, by field name): equal for two flights
    whose motion-capture data are the same records, whatever their names."""
    h = hashlib.blake2b(digest_size=16)
    mo = flight.mocap
    if mo is None:
        return h.hexdigest()
    h.update(np.ascontiguousarray(mo.time_s, dtype=float).tobytes())
    for k in sorted(mo.fields):
        a = np.ascontiguousarray(mo.fields[k])
        h.update(repr((k, str(a.dtype), a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def drop_duplicate_flights(flights) -> tuple[list, dict[str, str]]:
    """``(flights kept, {dropped flight name: name of the flight it duplicates})``: a flight whose mocap records are
    those of an earlier one (:func:`mocap_digest`) is the same flight logged twice and is dropped, the first kept
    (order kept); counted twice it would weigh double in its experiment's fit and cross-validation."""
    seen: dict[str, str] = {}
    kept, dropped = [], {}
    for f in flights:
        d = mocap_digest(f)
        if d in seen:
            dropped[f.name] = seen[d]
        else:
            seen[d] = f.name
            kept.append(f)
    return kept, dropped


def duplicates_line(duplicates: dict[str, str]) -> str:
    """The line that ``calibrate`` and the calibration benches print for :func:`drop_duplicate_flights`'s dropped
    flights (dropped name → the flight kept)."""
    return ("duplicate flights dropped (mocap records identical to an earlier flight's): "
            + ", ".join(f"{k} (= {v})" for k, v in duplicates.items()))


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
