"""The simulated quadrotor body: the model of :mod:`flightsamp.dynamics.quadrotor` with a full inertia.

The planning model (eq. 3.15-3.17) has a diagonal inertia J about O_B. A ring caught on the perch is a
point mass at the perch tip, off every body axis, so from then on the inertia about O_B has products of
inertia. This module writes the same Newton–Euler equations about O_B with a full symmetric J
(``J12, J13, J23`` ≠ 0); with zero products it is the planning model term by term (``tests/sim`` checks it).

Body vector ``b`` (:data:`BODY_FIELDS`, SI units): m (kg), c = x_c (m, body FLU), J about O_B
(kg m², tensor entries: J11, J22, J33, J12, J13, J23, so J12 = −∫xy dm), k_f (N/(rad/s)²), k_τ (m), l (m), g (m/s²),
and the planning model's constant external disturbances: force f_ext (N, world ENU, on the CoM), torque τ_ext
(N m, body FLU) and linear drag c_drag (N s/m, −c_drag v on the CoM), zero unless the uncertainty model names them.

Like the planning model, :func:`dynamics` is written over plain scalars, so :mod:`sim.kernels` traces it
into numba code.
"""

from __future__ import annotations

import math

import numpy as np

from flightsamp.dynamics.params import QUADROTOR_DISTURBANCE_NAMES, QuadrotorParams
from flightsamp.dynamics.quadrotor import allocation, cross, inverse_sym3, matTvec, matvec, quat_derivative, rotation_matrix

#: Layout of the body vector b (the disturbances last, as QUADROTOR_DISTURBANCE_NAMES).
BODY_FIELDS = ("m", "x_cx", "x_cy", "x_cz", "J11", "J22", "J33", "J12", "J13", "J23", "k_f", "k_tau", "l", "g",
               *QUADROTOR_DISTURBANCE_NAMES)
BODY_SIZE = len(BODY_FIELDS)


def body_vector(p: QuadrotorParams) -> np.ndarray:
    """b of the planning parameters ``p`` (diagonal inertia), shape (BODY_SIZE,)."""
    return np.array([p.m, p.x_cx, p.x_cy, p.x_cz, p.J_x, p.J_y, p.J_z, 0.0, 0.0, 0.0, p.k_f, p.k_tau, p.l, p.g,
                     *(getattr(p, n) for n in QUADROTOR_DISTURBANCE_NAMES)])


def dynamics(q, u, b, M=math, disturbances=None):
    """q̇ = f(q, u, b) for the rigid body b (eq. 3.16-3.17 with a full inertia about O_B, and the planning
    model's external disturbances, :func:`flightsamp.dynamics.quadrotor.dynamics`).

    Parameters
    ----------
    q : 13 scalars, QUADROTOR_STATE.  u : 4 scalars, squared rotor speeds (rad/s)².
    b : BODY_SIZE scalars, :data:`BODY_FIELDS`.  M : math namespace (unused; uniform kernel signature).
    disturbances : include the external force, torque and drag terms; None (default): unless they are all plain
        zeros (so the SIL vehicle's per-step Python evaluation costs nothing for them; traced kernels keep them).

    Returns
    -------
    tuple of 13 scalars.
    """
    m = b[0]
    c = (b[1], b[2], b[3])
    J11, J22, J33, J12, J13, J23 = b[4], b[5], b[6], b[7], b[8], b[9]
    k_f, k_tau, l, g = b[10], b[11], b[12], b[13]
    if disturbances is None:
        disturbances = not all(isinstance(v, (int, float)) and v == 0.0 for v in b[14:21])
    pos_v = (q[3], q[4], q[5])
    quat = (q[6], q[7], q[8], q[9])
    omega = (q[10], q[11], q[12])
    R = rotation_matrix(quat)
    f, tau = allocation(u, l, k_f, k_tau)
    g_body = (R[2][0], R[2][1], R[2][2])  # Rᵀ e₃
    wwc = cross(omega, cross(omega, c))
    f_tot = (-m * g * g_body[0] - m * wwc[0], -m * g * g_body[1] - m * wwc[1], f - m * g * g_body[2] - m * wwc[2])
    weight_moment = cross(c, g_body)
    Jw = (
        J11 * omega[0] + J12 * omega[1] + J13 * omega[2],
        J12 * omega[0] + J22 * omega[1] + J23 * omega[2],
        J13 * omega[0] + J23 * omega[1] + J33 * omega[2],
    )
    gyro = cross(omega, Jw)
    tau_tot = (
        tau[0] - m * g * weight_moment[0] - gyro[0],
        tau[1] - m * g * weight_moment[1] - gyro[1],
        tau[2] - m * g * weight_moment[2] - gyro[2],
    )
    if disturbances:
        # external force (world, on the CoM, drag on the velocity of O_B) in body axes, and its moment about O_B
        f_ext_w, tau_ext, c_drag = (b[14], b[15], b[16]), (b[17], b[18], b[19]), b[20]
        f_ext = matTvec(R, (f_ext_w[0] - c_drag * pos_v[0], f_ext_w[1] - c_drag * pos_v[1], f_ext_w[2] - c_drag * pos_v[2]))
        f_ext_moment = cross(c, f_ext)
        f_tot = (f_tot[0] + f_ext[0], f_tot[1] + f_ext[1], f_tot[2] + f_ext[2])
        tau_tot = tuple(tau_tot[i] + tau_ext[i] + f_ext_moment[i] for i in range(3))
    # J_c = J + m [c]×², [c]×² = c cᵀ − ‖c‖² I (parallel-axis theorem)
    Jc_inv = inverse_sym3(
        J11 - m * (c[1] * c[1] + c[2] * c[2]),
        J22 - m * (c[0] * c[0] + c[2] * c[2]),
        J33 - m * (c[0] * c[0] + c[1] * c[1]),
        J12 + m * c[0] * c[1],
        J13 + m * c[0] * c[2],
        J23 + m * c[1] * c[2],
    )
    cf = cross(c, f_tot)
    eta = matvec(Jc_inv, (tau_tot[0] - cf[0], tau_tot[1] - cf[1], tau_tot[2] - cf[2]))
    ce = cross(c, eta)
    alpha = (f_tot[0] / m + ce[0], f_tot[1] / m + ce[1], f_tot[2] / m + ce[2])
    acc_world = matvec(R, alpha)
    qdot = quat_derivative(quat, omega)
    return (*pos_v, *acc_world, *qdot, *eta)


def attach_point_mass(b: np.ndarray, mass_kg: float, r_body_m) -> np.ndarray:
    """Body after rigidly attaching a point mass ``mass_kg`` at ``r_body_m`` (body FLU, from O_B).

    m' = m + m_r;  c' = (m c + m_r r) / m';  J'_O = J_O + m_r (‖r‖² I − r rᵀ) (inertia about O_B).
    The numba driver (:mod:`sim.kernels`) does the same in place when a ring is caught.
    """
    b = np.array(b, dtype=float)
    r = np.asarray(r_body_m, dtype=float)
    m0 = b[0]
    m1 = m0 + mass_kg
    b[1:4] = (m0 * b[1:4] + mass_kg * r) / m1
    b[0] = m1
    b[4] += mass_kg * (r[1] ** 2 + r[2] ** 2)
    b[5] += mass_kg * (r[0] ** 2 + r[2] ** 2)
    b[6] += mass_kg * (r[0] ** 2 + r[1] ** 2)
    b[7] -= mass_kg * r[0] * r[1]
    b[8] -= mass_kg * r[0] * r[2]
    b[9] -= mass_kg * r[1] * r[2]
    return b
