"""Attitude mode: the Lee controller's outer loop in the bridge, its inner loop on the vehicle.

The Lee controller (:func:`flightsamp.control.lee.lee_control`, eq. 3.18-3.24) splits into an outer loop — the
desired thrust vector F_d = −k_x e_x − k_v e_v + m_n (g e₃ + a_d) gives b₃,d (eq. 3.19), the heading gives b₂,d and
b₁,d (eq. 3.20), so R_d, and the collective thrust f = F_d · R e₃ (eq. 3.23) — and an inner loop
τ = −k_R e_R − k_ω ω (eq. 3.21-3.22) with the allocation (eq. 3.24). In ``attitude`` mode the bridge runs the outer
loop on the measured state and sends R_d and f as SET_ATTITUDE_TARGET; the vehicle's attitude controller closes the
inner loop (the SIL vehicle with the same Lee inner loop, so bridge + vehicle = the controller the tubes were
computed for; ``tests/bridge`` checks that composing the two gives :func:`lee_control` exactly).

Thrust normalisation: thrust = f / f_max with f_max = 4 k_f,n u_max (all rotors at the input limit, nominal k_f),
23.6 N for the defaults (hover ≈ 0.46). On a real PX4 the normalised thrust maps to motor commands through
THR_MDL_FAC and the battery: calibrate f_max (hover thrust MPC_THR_HOVER × f_max = m g) before flying it.
"""

from __future__ import annotations

import math

import numpy as np

from flightsamp.dynamics.quadrotor import allocation_inverse, cross, quaternion_from_matrix, rotation_matrix


def max_thrust_n(params, u_max) -> float:
    """f_max = k_f Σ u_max,i, N."""
    return float(params.k_f * np.sum(np.broadcast_to(np.asarray(u_max, dtype=float), (4,))))


def lee_outer(q, qd, pn, k) -> tuple[np.ndarray, float]:
    """(R_d (3, 3), f (N)) of the Lee outer loop (eq. 3.18-3.20, 3.23) at state q (13) and desired state qd (11)."""
    e_x = (q[0] - qd[0], q[1] - qd[1], q[2] - qd[2])
    e_v = (q[3] - qd[3], q[4] - qd[4], q[5] - qd[5])
    F = (-k[0] * e_x[0] - k[3] * e_v[0] + pn.m * qd[6],
         -k[1] * e_x[1] - k[4] * e_v[1] + pn.m * qd[7],
         -k[2] * e_x[2] - k[5] * e_v[2] + pn.m * (pn.g + qd[8]))
    n3 = math.sqrt(F[0] ** 2 + F[1] ** 2 + F[2] ** 2)
    b3 = (F[0] / n3, F[1] / n3, F[2] / n3)
    b2r = cross(b3, (math.cos(qd[9]), math.sin(qd[9]), 0.0))
    n2 = math.sqrt(b2r[0] ** 2 + b2r[1] ** 2 + b2r[2] ** 2)
    b2 = (b2r[0] / n2, b2r[1] / n2, b2r[2] / n2)
    b1 = cross(b2, b3)
    Rd = np.array([[b1[0], b2[0], b3[0]], [b1[1], b2[1], b3[1]], [b1[2], b2[2], b3[2]]])
    R = rotation_matrix((q[6], q[7], q[8], q[9]))
    f = F[0] * R[0][2] + F[1] * R[1][2] + F[2] * R[2][2]
    return Rd, float(f)


def lee_inner(quat, omega, Rd, f, pn, k_R, k_omega) -> tuple:
    """Rotor inputs u (4, (rad/s)²) of the Lee inner loop (eq. 3.21-3.22, 3.24) tracking R_d with thrust f."""
    R = rotation_matrix(tuple(quat))
    M = [[sum(Rd[r][i] * R[r][j] for r in range(3)) for j in range(3)] for i in range(3)]
    e_R = (0.5 * (M[2][1] - M[1][2]), 0.5 * (M[0][2] - M[2][0]), 0.5 * (M[1][0] - M[0][1]))
    tau = tuple(-k_R[i] * e_R[i] - k_omega[i] * omega[i] for i in range(3))
    return allocation_inverse(f, tau, pn.l, pn.k_f, pn.k_tau)


def attitude_command(q, qd, pn, gains, f_max: float) -> tuple[np.ndarray, float, float]:
    """(attitude quaternion body FLU → ENU (4), normalised thrust, thrust N) the bridge sends in attitude mode."""
    Rd, f = lee_outer(q, qd, pn, gains.vector())
    return quaternion_from_matrix(Rd), f / f_max, f
