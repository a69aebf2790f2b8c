"""Attitude mode: the Lee controller's outer loop in the bridge, its inner loop on the vehicle.

The Lee controller (:func:`flightsamp.control.lee.lee_control`, eq. 3.18-3.24) splits into an outer loop — the
desired thrust vector F_d = −k_x e_x − k_v e_v + m_n (g e₃ + a_d) gives b₃,d (eq. 3.19), the heading gives b₂,d and
b₁,d (eq. 3.20), so R_d, and the collective thrust f = F_d · R e₃ (eq. 3.23) — and an inner loop
τ = −k_R e_R − k_ω ω (eq. 3.21-3.22) with the allocation (eq. 3.24); both parts live in :mod:`flightsamp.control.lee`
(:func:`~flightsamp.control.lee.lee_outer`, :func:`~flightsamp.control.lee.lee_inner`). In ``attitude`` mode the bridge runs the outer
loop on the measured state and sends R_d and f as SET_ATTITUDE_TARGET; the vehicle's attitude controller closes the
inner loop (the SIL vehicle with the same Lee inner loop, so bridge + vehicle = the controller the tubes were
computed for; ``tests/control`` checks that composing the two gives :func:`lee_control`).

Thrust normalisation: thrust = f / f_max. Flying PX4 (:meth:`flightsamp.bridge.fly.Bridge.vehicle_gate`) the scale is
PX4's own hover thrust: f_max = m_n g / MPC_THR_HOVER (:func:`hover_scaled_max_thrust_n`), so the nominal weight maps
to the normalised thrust PX4 hovers at, whatever THR_MDL_FAC, the battery and the propellers make of it. Our model's
constant f_max = 4 k_f,n u_max (all rotors at the input limit, nominal k_f; 23.6 N for the defaults, hover ≈ 0.46,
:func:`max_thrust_n`) is only the fallback of a Bridge that has not read the vehicle.

Tilt: the bridge limits F_d's tilt (:func:`~flightsamp.control.lee.limit_tilt`) as PX4's position controller limits its own thrust vector
(MPC_TILTMAX_AIR), so a large error (a late state, a gust) gives a saturated but upright command, never a flip; within
the limit the law is unchanged. Everything here runs on plain floats, once per tick at 250 Hz.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from flightsamp.control.lee import lee_outer
from flightsamp.control.rotations import quaternion_of_axes


def max_thrust_n(params, u_max) -> float:
    """f_max = k_f Σ u_max,i, N."""
    return float(params.k_f * np.sum(np.broadcast_to(np.asarray(u_max, dtype=float), (4,))))


def hover_scaled_max_thrust_n(params, hover_thrust: float) -> float:
    """The thrust (N) that normalised thrust 1 stands for when ``hover_thrust`` (PX4's MPC_THR_HOVER, 0..1) holds the
    nominal weight: m_n g / hover_thrust. ValueError for a hover thrust outside (0, 1] or not finite."""
    h = float(hover_thrust)
    if not (math.isfinite(h) and 0.0 < h <= 1.0):
        raise ValueError(f"hover thrust must be in (0, 1], got {hover_thrust!r}")
    return float(params.m * params.g / h)


class AttitudeCommand(NamedTuple):
    quat_enu: np.ndarray  #: (4,) desired attitude body FLU → world ENU, scalar-first
    thrust: float  #: normalised, f / f_max (not clipped)
    thrust_n: float  #: collective thrust f, N
    tilt_limited: bool  #: the thrust vector was tilt-limited (:func:`~flightsamp.control.lee.limit_tilt`)


def attitude_command(q, qd, pn, gains, f_max: float, max_tilt_rad: float | None = None) -> AttitudeCommand:
    """What the bridge sends in attitude mode: the Lee outer loop at state q, desired state qd."""
    out = lee_outer(q, qd, pn, gains.vector(), max_tilt_rad=max_tilt_rad)
    f = float(out.thrust_n)
    return AttitudeCommand(np.array(quaternion_of_axes(out.b1, out.b2, out.b3)), f / f_max, f, out.tilt_limited)
