"""Attitude mode: the Lee controller's outer loop in the bridge, its inner loop on the vehicle.

The Lee controller (:func:`flightsamp.control.lee.lee_control`, eq. 3.18-3.24) splits into an outer loop — the
desired thrust vector F_d = −k_x e_x − k_v e_v + m_n (g e₃ + a_d) gives b₃,d (eq. 3.19), the heading gives b₂,d and
b₁,d (eq. 3.20), so R_d, and the collective thrust f = F_d · R e₃ (eq. 3.23) — and an inner loop
τ = −k_R e_R − k_ω ω (eq. 3.21-3.22) with the allocation (eq. 3.24). In ``attitude`` mode the bridge runs the outer
loop on the measured state and sends R_d and f as SET_ATTITUDE_TARGET; the vehicle's attitude controller closes the
inner loop (the SIL vehicle with the same Lee inner loop, so bridge + vehicle = the controller the tubes were
computed for; ``tests/bridge`` checks that composing the two gives :func:`lee_control` exactly).

Thrust normalisation: thrust = f / f_max. Flying PX4 (:meth:`flightsamp.bridge.fly.Bridge.vehicle_gate`) the scale is
PX4's own hover thrust: f_max = m_n g / MPC_THR_HOVER (:func:`hover_scaled_max_thrust_n`), so the nominal weight maps
to the normalised thrust PX4 hovers at, whatever THR_MDL_FAC, the battery and the propellers make of it. Our model's
constant f_max = 4 k_f,n u_max (all rotors at the input limit, nominal k_f; 23.6 N for the defaults, hover ≈ 0.46,
:func:`max_thrust_n`) is only the fallback of a Bridge that has not read the vehicle.

Tilt: the bridge limits F_d's tilt (:func:`limit_tilt`) as PX4's position controller limits its own thrust vector
(MPC_TILTMAX_AIR), so a large error (a late state, a gust) gives a saturated but upright command, never a flip; within
the limit the law is unchanged. Everything here runs on plain floats, once per tick at 250 Hz.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from flightsamp.dynamics.quadrotor import allocation_inverse, cross, rotation_matrix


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


#: The smallest vertical thrust a tilt-limited command keeps, × m g (PX4's MPC_THR_MIN role: a command asking to fall
#: faster than gravity keeps the rotors spinning upright instead of flipping the thrust vector down).
MIN_LIFT_G = 0.1


def limit_tilt(F, max_tilt_rad: float, min_lift_n: float) -> tuple[tuple, bool]:
    """The thrust vector F (world ENU, N) with its tilt from up limited to ``max_tilt_rad``, vertical component first
    (as PX4's position controller, MPC_TILTMAX_AIR): F_z ≥ ``min_lift_n``, then the horizontal part shortened to
    F_z tan(max_tilt). Returns (F, whether it was limited). A vector within the limit comes back unchanged."""
    fx, fy, fz = F
    limited = fz < min_lift_n
    fz = max(fz, min_lift_n)
    h = math.hypot(fx, fy)
    h_max = fz * math.tan(max_tilt_rad)
    if h > h_max:
        fx, fy, limited = fx * h_max / h, fy * h_max / h, True
    return (fx, fy, fz), limited


def lee_outer(q, qd, pn, k, max_tilt_rad: float | None = None) -> tuple[np.ndarray, float]:
    """(R_d (3, 3), f (N)) of the Lee outer loop (eq. 3.18-3.20, 3.23) at state q (13) and desired state qd (11).

    ``max_tilt_rad``: limit the desired thrust vector's tilt (:func:`limit_tilt`) as the vehicle's own position
    controller would; None: the plain law (what the tubes were computed for; identical while within the limit)."""
    f, (b1, b2, b3), _ = _outer(q, qd, pn, k, max_tilt_rad)
    return np.array([[b1[0], b2[0], b3[0]], [b1[1], b2[1], b3[1]], [b1[2], b2[2], b3[2]]]), f


def _outer(q, qd, pn, k, max_tilt_rad):
    """(f N, the desired body axes (b1, b2, b3) in the world — R_d's columns —, whether the tilt was limited)."""
    e_x = (q[0] - qd[0], q[1] - qd[1], q[2] - qd[2])
    e_v = (q[3] - qd[3], q[4] - qd[4], q[5] - qd[5])
    F = (-k[0] * e_x[0] - k[3] * e_v[0] + pn.m * qd[6],
         -k[1] * e_x[1] - k[4] * e_v[1] + pn.m * qd[7],
         -k[2] * e_x[2] - k[5] * e_v[2] + pn.m * (pn.g + qd[8]))
    limited = False
    if max_tilt_rad is not None:
        F, limited = limit_tilt(F, max_tilt_rad, MIN_LIFT_G * pn.m * pn.g)
    n3 = math.sqrt(F[0] ** 2 + F[1] ** 2 + F[2] ** 2)
    b3 = (F[0] / n3, F[1] / n3, F[2] / n3)
    b2r = cross(b3, (math.cos(qd[9]), math.sin(qd[9]), 0.0))
    n2 = math.sqrt(b2r[0] ** 2 + b2r[1] ** 2 + b2r[2] ** 2)
    b2 = (b2r[0] / n2, b2r[1] / n2, b2r[2] / n2)
    b1 = cross(b2, b3)
    R = rotation_matrix((q[6], q[7], q[8], q[9]))
    f = F[0] * R[0][2] + F[1] * R[1][2] + F[2] * R[2][2]
    return float(f), (b1, b2, b3), limited


def lee_inner(quat, omega, Rd, f, pn, k_R, k_omega) -> tuple:
    """Rotor inputs u (4, (rad/s)²) of the Lee inner loop (eq. 3.21-3.22, 3.24) tracking R_d with thrust f."""
    R = rotation_matrix(tuple(quat))
    M = [[sum(Rd[r][i] * R[r][j] for r in range(3)) for j in range(3)] for i in range(3)]
    e_R = (0.5 * (M[2][1] - M[1][2]), 0.5 * (M[0][2] - M[2][0]), 0.5 * (M[1][0] - M[0][1]))
    tau = tuple(-k_R[i] * e_R[i] - k_omega[i] * omega[i] for i in range(3))
    return allocation_inverse(f, tau, pn.l, pn.k_f, pn.k_tau)


def quaternion_of_axes(b1, b2, b3) -> tuple:
    """Scalar-first unit quaternion (qw ≥ 0) of the rotation with columns b1, b2, b3 (body axes in the world), on plain
    floats: Shepperd's method (the largest of 1 + tr R, 1 + 2 R_ii − tr R taken under the root, so no division by a
    small number). The same numbers as :func:`~flightsamp.dynamics.quadrotor.quaternion_from_matrix` (scipy; tested)
    at 2.1 µs instead of 377 µs (measured on the 2-core development machine), a tenth of the 4 ms tick at 250 Hz."""
    r00, r10, r20 = b1
    r01, r11, r21 = b2
    r02, r12, r22 = b3
    tr = r00 + r11 + r22
    if tr >= r00 and tr >= r11 and tr >= r22:
        s4 = 2.0 * math.sqrt(max(1.0 + tr, 0.0))
        w, x, y, z = 0.25 * s4, (r21 - r12) / s4, (r02 - r20) / s4, (r10 - r01) / s4
    elif r00 >= r11 and r00 >= r22:
        s4 = 2.0 * math.sqrt(max(1.0 + 2.0 * r00 - tr, 0.0))
        w, x, y, z = (r21 - r12) / s4, 0.25 * s4, (r01 + r10) / s4, (r02 + r20) / s4
    elif r11 >= r22:
        s4 = 2.0 * math.sqrt(max(1.0 + 2.0 * r11 - tr, 0.0))
        w, x, y, z = (r02 - r20) / s4, (r01 + r10) / s4, 0.25 * s4, (r12 + r21) / s4
    else:
        s4 = 2.0 * math.sqrt(max(1.0 + 2.0 * r22 - tr, 0.0))
        w, x, y, z = (r10 - r01) / s4, (r02 + r20) / s4, (r12 + r21) / s4, 0.25 * s4
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0.0:
        n = -n
    return w / n, x / n, y / n, z / n


class AttitudeCommand(NamedTuple):
    quat_enu: np.ndarray  #: (4,) desired attitude body FLU → world ENU, scalar-first
    thrust: float  #: normalised, f / f_max (not clipped)
    thrust_n: float  #: collective thrust f, N
    tilt_limited: bool  #: the thrust vector was tilt-limited (:func:`limit_tilt`)


def attitude_command(q, qd, pn, gains, f_max: float, max_tilt_rad: float | None = None) -> AttitudeCommand:
    """What the bridge sends in attitude mode: the Lee outer loop at state q, desired state qd."""
    f, axes, limited = _outer(q, qd, pn, gains.vector(), max_tilt_rad)
    return AttitudeCommand(np.array(quaternion_of_axes(*axes)), f / f_max, f, limited)
