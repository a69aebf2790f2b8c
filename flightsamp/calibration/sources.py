"""Uncertainty sources of the calibration and their settled start (issue: tubes that bound real flights).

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
A trajectory's tubes (:func:`~flightsamp.calibration.model.calibrated_tubes`) leave them out.
"""

from __future__ import annotations

import numpy as np

from flightsamp.dynamics.params import INITIAL_OFFSET_NAMES, QuadrotorParams, UncertainParameters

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


#: The thesis's parametric sources (:func:`~flightsamp.dynamics.params.chapter6_uncertainty`: m, x_cx, x_cy, J) as fitted
#: sources, one range each (kg, m, kg m²), for ``calibrate --parametric fitted``: the calibration then fits their
#: ranges on the flights instead of keeping the thesis's δp as a floor. Mass and CoM are settled (the flights start
#: hovering with them: a mass error already holds Δz = Δm g / k_z at t = 0); the inertia does not move the hover
#: equilibrium and starts from zero.
FITTED_PARAMETRIC_SOURCES: dict[str, tuple[str, ...]] = {n: (n,) for n in ("m", "x_cx", "x_cy", "J_x", "J_y", "J_z")}

#: The settled members of :data:`FITTED_PARAMETRIC_SOURCES`.
FITTED_PARAMETRIC_SETTLED: tuple[str, ...] = ("m", "x_cx", "x_cy")

#: The settled forces whose nominal value a fit may move (``calibrate --centre fitted``: a nominal force bias, world
#: ENU, N; :func:`~flightsamp.calibration.flights.fit_centre`).
CENTRE_SOURCES: tuple[str, ...] = ("f_ext_x", "f_ext_y", "f_ext_z")


def no_parametric() -> UncertainParameters:
    """The empty parametric model: every source of the calibrated model is fitted (``--parametric fitted``)."""
    return UncertainParameters((), np.zeros(0), np.zeros(0))


def with_fitted_parametric(groups: dict[str, tuple[str, ...]], settled: tuple[str, ...]):
    """``(groups, settled)`` of a source model plus :data:`FITTED_PARAMETRIC_SOURCES` (its settled ones settled)."""
    return {**groups, **FITTED_PARAMETRIC_SOURCES}, tuple(dict.fromkeys((*settled, *FITTED_PARAMETRIC_SETTLED)))


#: ``calibrate --sources`` → the :func:`~flightsamp.calibration.flights.flight_sensitivity` keywords of that source set.
SOURCE_SETS: dict[str, dict] = {
    "shaped": dict(groups=SHAPED_SOURCES, settled=SETTLED_SOURCES),
    "payload": dict(groups=PAYLOAD_SOURCES, settled=SETTLED_SOURCES),
    "thrust": dict(groups=THRUST_SOURCES, settled=(*SETTLED_SOURCES, "k_f")),
    "legacy": dict(groups=SOURCE_GROUPS, payload_rings=0),
}


def default_parametric(sources: str = "shaped") -> str:
    """The parametric model of ``sources`` when none is named (``calibrate --parametric``'s default): "fitted", but
    "thesis" for the "legacy" source set, which has no fitted parametric sources."""
    return "thesis" if sources == "legacy" else "fitted"


def source_model(sources: str = "shaped", parametric: str | None = None, centre: str = "nominal") -> dict:
    """The :func:`~flightsamp.calibration.flights.flight_sensitivity` keywords of a source model: ``sources`` a key of
    :data:`SOURCE_SETS`; ``parametric`` "fitted" (:func:`with_fitted_parametric`: the thesis's parametric sources fitted
    like the others, no parametric floor) or "thesis" (the thesis's ranges kept as a floor: every tube contains the
    thesis's parametric tube); None: :func:`default_parametric`; ``centre`` "nominal" or "fitted" (the
    :data:`CENTRE_SOURCES` columns a fit moves the centre with). ``calibrate --sources/--parametric/--centre``."""
    if parametric is None:
        parametric = default_parametric(sources)
    for what, value, choices in (("source model", sources, tuple(SOURCE_SETS)), ("parametric model", parametric,
                                 ("thesis", "fitted")), ("centre", centre, ("nominal", "fitted"))):
        if value not in choices:
            raise ValueError(f"unknown {what} {value!r} (one of {', '.join(choices)})")
    model = dict(SOURCE_SETS[sources])
    if (parametric != "thesis" or centre != "nominal") and sources == "legacy":
        raise ValueError("--parametric fitted and --centre fitted need a shaped source model (--sources shaped, payload "
                         "or thrust), not legacy")
    if parametric == "fitted":
        model["groups"], model["settled"] = with_fitted_parametric(model["groups"], model["settled"])
        model["parametric"] = no_parametric()
    if centre == "fitted":
        model["centre"] = CENTRE_SOURCES
    return model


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
