"""Quadrotor rigid-body dynamics with a centre-of-mass offset (thesis §3.2.2.1, eq. 3.15-3.17).

Conventions
-----------
- World frame ENU (z up, gravity −g z), body frame FLU, origin O_B at the geometric centre.
- State q = [x, v, ρ, ω] (:data:`~flightsamp.layout.QUADROTOR_STATE`): position and velocity of O_B in
  world ENU, scalar-first quaternion ρ = [qw, qx, qy, qz] rotating body vectors into the world
  (R(ρ) maps body → world), angular velocity ω in body FLU.
- Input u = squared rotor speeds, (rad/s)².
- Rotor layout (plus configuration, the thesis's code ``quadrotor_model_CoM.py``): rotor 1 on +x_B,
  rotor 2 on +y_B, rotor 3 on −x_B, rotor 4 on −y_B, each at distance l from O_B; thrust k_f u_i along
  +z_B; yaw reaction torque +k_f k_τ u_i for rotors 1 and 3, −k_f k_τ u_i for rotors 2 and 4.

Newton–Euler about O_B
----------------------
With c = x_c the CoM offset (body), J the inertia tensor about O_B, α = Rᵀ v̇ and η = ω̇, the body-frame
balance of linear and angular momentum about O_B is (eq. 3.16 and the spatial inertia S)::

    m α − m [c]× η = f e₃ − m g Rᵀ e₃ − m ω×(ω×c)          (f_tot)
    m [c]× α + J η = τ − m g c×(Rᵀ e₃) − ω×(J ω)           (τ_tot)

We solve it by block elimination instead of inverting S: η = J_c⁻¹ (τ_tot − c × f_tot) with
J_c = J + m [c]×² the inertia about the CoM (parallel-axis theorem), then α = f_tot / m + c × η,
and v̇ = R α (eq. 3.17). The thesis's code writes the weight moment and the fictitious terms with
mixed frames and signs; this module follows the equations above, and ``tests/dynamics`` checks it
against the same rigid body written about its CoM.

J is the full symmetric tensor [[J_x, J_xy, J_xz], [J_xy, J_y, J_yz], [J_xz, J_yz, J_z]], products as tensor
entries (J_xy = −∫ x y dm, :data:`~flightsamp.dynamics.params.INERTIA_PRODUCT_NAMES`). The planning parameters
(:class:`~flightsamp.dynamics.params.QuadrotorParams`, the thesis's model) have no products: J is diagonal. The
simulated body (:mod:`flightsamp.sim.rigid_body`, a ring caught at the perch tip) has them. Products that are plain
numeric zeros (or absent) are left out of the arithmetic, so a diagonal body costs nothing for them and
gives bit-identical results to the diagonal formulas; traced products (symbols) are always kept.

Every kernel here is written over plain scalars and a math namespace ``M`` (``math`` for floats, the
tracer of :mod:`flightsamp.sensitivity.autodiff` for code generation), so the same readable model is
simulated, differentiated and compiled.
"""

from __future__ import annotations

import math

import numpy as np

from flightsamp.dynamics.params import INERTIA_PRODUCT_NAMES, QuadrotorParams
from flightsamp.layout import QUADROTOR_STATE

# ----------------------------------------------------------------------------- small vector algebra


def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def matvec(A, x):
    return tuple(A[i][0] * x[0] + A[i][1] * x[1] + A[i][2] * x[2] for i in range(3))


def matTvec(A, x):
    return tuple(A[0][i] * x[0] + A[1][i] * x[1] + A[2][i] * x[2] for i in range(3))


def rotation_matrix(quat):
    """R(ρ) (body → world) of a scalar-first quaternion; scale-invariant (divides by ‖ρ‖²), so a
    drifting norm under explicit integration never distorts the rotation."""
    w, x, y, z = quat
    s = 1.0 / (w * w + x * x + y * y + z * z)
    return (
        ((w * w + x * x - y * y - z * z) * s, 2.0 * (x * y - w * z) * s, 2.0 * (x * z + w * y) * s),
        (2.0 * (x * y + w * z) * s, (w * w - x * x + y * y - z * z) * s, 2.0 * (y * z - w * x) * s),
        (2.0 * (x * z - w * y) * s, 2.0 * (y * z + w * x) * s, (w * w - x * x - y * y + z * z) * s),
    )


def quaternion_from_matrix(R: np.ndarray) -> np.ndarray:
    """Scalar-first unit quaternion [qw, qx, qy, qz] of a rotation matrix (body → world), qw ≥ 0 (scipy)."""
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(np.asarray(R, dtype=float)).as_quat(scalar_first=True)
    return q if q[0] >= 0 else -q


def quat_derivative(quat, omega):
    """ρ̇ = ½ ρ ⊗ [0, ω] (eq. 3.17), ω in body FLU."""
    w, x, y, z = quat
    p, q, r = omega
    return (
        -0.5 * (x * p + y * q + z * r),
        0.5 * (w * p + y * r - z * q),
        0.5 * (w * q + z * p - x * r),
        0.5 * (w * r + x * q - y * p),
    )


def inverse_sym3(a11, a22, a33, a12, a13, a23):
    """Inverse of a symmetric 3×3 matrix, returned as a nested tuple."""
    c11 = a22 * a33 - a23 * a23
    c12 = a13 * a23 - a12 * a33
    c13 = a12 * a23 - a13 * a22
    c22 = a11 * a33 - a13 * a13
    c23 = a12 * a13 - a11 * a23
    c33 = a11 * a22 - a12 * a12
    inv_det = 1.0 / (a11 * c11 + a12 * c12 + a13 * c13)
    return (
        (c11 * inv_det, c12 * inv_det, c13 * inv_det),
        (c12 * inv_det, c22 * inv_det, c23 * inv_det),
        (c13 * inv_det, c23 * inv_det, c33 * inv_det),
    )


# ----------------------------------------------------------------------------- model (eq. 3.15-3.17)

#: Rotor positions in body FLU relative to O_B, in units of the arm length l (plus configuration).
ROTOR_DIRECTIONS = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))
#: Sign of each rotor's yaw reaction torque (+z_B).
ROTOR_YAW_SIGNS = (1.0, -1.0, 1.0, -1.0)


def allocation(u, l, k_f, k_tau):
    """[f, τ_x, τ_y, τ_z] = T(l, k_f, k_τ) u (eq. 3.15): total thrust (N, +z_B) and torques about O_B (N m, body FLU)."""
    f = k_f * (u[0] + u[1] + u[2] + u[3])
    tau_x = k_f * l * (u[1] - u[3])
    tau_y = k_f * l * (u[2] - u[0])
    tau_z = k_f * k_tau * (u[0] - u[1] + u[2] - u[3])
    return f, (tau_x, tau_y, tau_z)


def allocation_inverse(f, tau, l, k_f, k_tau):
    """u = T⁻¹ [f, τ] (eq. 3.24), the closed-form inverse of :func:`allocation`."""
    s = f / k_f
    a = tau[0] / (k_f * l)
    b = tau[1] / (k_f * l)
    c = tau[2] / (k_f * k_tau)
    return (0.25 * (s + c) - 0.5 * b, 0.25 * (s - c) + 0.5 * a, 0.25 * (s + c) + 0.5 * b, 0.25 * (s - c) - 0.5 * a)


def allocation_matrix(l: float, k_f: float, k_tau: float) -> np.ndarray:
    """T(l, k_f, k_τ) as a 4×4 array (rows f, τ_x, τ_y, τ_z)."""
    cols = [allocation(tuple(np.eye(4)[i]), l, k_f, k_tau) for i in range(4)]
    return np.array([[c[0], *c[1]] for c in cols]).T


def _plain_zero(v) -> bool:
    return isinstance(v, (int, float)) and v == 0.0


_J_XY, _J_XZ, _J_YZ = INERTIA_PRODUCT_NAMES
#: "not computed yet" for the ``prods`` argument of the inertia helpers.
_UNKNOWN = object()


def inertia_products(p):
    """(J_xy, J_xz, J_yz) of ``p`` (kg m², tensor entries about O_B, body FLU), or None when J is diagonal:
    ``p`` has no products (:class:`QuadrotorParams`) or they are plain numeric zeros."""
    xy, xz, yz = getattr(p, _J_XY, 0.0), getattr(p, _J_XZ, 0.0), getattr(p, _J_YZ, 0.0)
    if _plain_zero(xy) and _plain_zero(xz) and _plain_zero(yz):
        return None
    return (xy, xz, yz)


def inertia_times(p, w, prods=_UNKNOWN):
    """J w, J the inertia tensor of ``p`` about O_B; ``prods``: :func:`inertia_products` of ``p`` if already known."""
    if prods is _UNKNOWN:
        prods = inertia_products(p)
    if prods is None:
        return (p.J_x * w[0], p.J_y * w[1], p.J_z * w[2])
    J_xy, J_xz, J_yz = prods
    return (
        p.J_x * w[0] + J_xy * w[1] + J_xz * w[2],
        J_xy * w[0] + p.J_y * w[1] + J_yz * w[2],
        J_xz * w[0] + J_yz * w[1] + p.J_z * w[2],
    )


def com_inertia_inverse(p, prods=_UNKNOWN):
    """J_c⁻¹ with J_c = J + m [c]×² the inertia about the CoM (parallel-axis theorem), J the tensor of ``p``
    about O_B; ``prods``: :func:`inertia_products` of ``p`` if already known."""
    if prods is _UNKNOWN:
        prods = inertia_products(p)
    cx, cy, cz = p.x_cx, p.x_cy, p.x_cz
    m = p.m
    # [c]×² = c cᵀ − ‖c‖² I
    a11 = p.J_x - m * (cy * cy + cz * cz)
    a22 = p.J_y - m * (cx * cx + cz * cz)
    a33 = p.J_z - m * (cx * cx + cy * cy)
    if prods is None:
        a12, a13, a23 = m * cx * cy, m * cx * cz, m * cy * cz
    else:
        a12 = prods[0] + m * cx * cy
        a13 = prods[1] + m * cx * cz
        a23 = prods[2] + m * cy * cz
    return inverse_sym3(a11, a22, a33, a12, a13, a23)


def dynamics(q, u, p, M=math, disturbances: bool = True):
    """q̇ = f(q, u, p) (eq. 3.16-3.17), plus optional constant external disturbances.

    Parameters
    ----------
    q : sequence of 13 scalars, layout QUADROTOR_STATE.
    u : sequence of 4 scalars, squared rotor speeds (rad/s)².
    p : QuadrotorParams-like (attributes m, x_cx, …, g, f_ext_*, tau_ext_*, c_drag), true parameters;
        optionally J_xy, J_xz, J_yz (products of inertia about O_B, tensor entries; absent: diagonal J).
    M : math namespace (unused here; kept for a uniform kernel signature).
    disturbances : include the external force f_ext − c_drag v (world, applied at the CoM) and torque
        tau_ext (body). False drops the terms (the thesis's model; the compiled kernels use it when
        every disturbance is zero and certain).

    Returns
    -------
    tuple of 13 scalars, q̇.
    """
    pos_v = (q[3], q[4], q[5])
    quat = (q[6], q[7], q[8], q[9])
    omega = (q[10], q[11], q[12])
    R = rotation_matrix(quat)
    f, tau = allocation(u, p.l, p.k_f, p.k_tau)
    c = (p.x_cx, p.x_cy, p.x_cz)
    m = p.m
    g = p.g
    prods = inertia_products(p)
    g_body = (R[2][0], R[2][1], R[2][2])  # Rᵀ e₃: world up in body axes
    wwc = cross(omega, cross(omega, c))
    f_tot = (-m * g * g_body[0] - m * wwc[0], -m * g * g_body[1] - m * wwc[1], f - m * g * g_body[2] - m * wwc[2])
    wm = cross(c, g_body)  # moment arm of the weight
    gyro = cross(omega, inertia_times(p, omega, prods))
    tau_tot = (tau[0] - m * g * wm[0] - gyro[0], tau[1] - m * g * wm[1] - gyro[1], tau[2] - m * g * wm[2] - gyro[2])
    if disturbances:
        c_drag = p.c_drag
        f_ext_world = (p.f_ext_x - c_drag * pos_v[0], p.f_ext_y - c_drag * pos_v[1], p.f_ext_z - c_drag * pos_v[2])
        f_ext = matTvec(R, f_ext_world)  # in body axes, applied at the CoM
        fm = cross(c, f_ext)  # its moment about O_B
        f_tot = (f_tot[0] + f_ext[0], f_tot[1] + f_ext[1], f_tot[2] + f_ext[2])
        tau_tot = (tau_tot[0] + p.tau_ext_x + fm[0], tau_tot[1] + p.tau_ext_y + fm[1], tau_tot[2] + p.tau_ext_z + fm[2])
    Jc_inv = com_inertia_inverse(p, prods)
    cf = cross(c, f_tot)
    eta = matvec(Jc_inv, (tau_tot[0] - cf[0], tau_tot[1] - cf[1], tau_tot[2] - cf[2]))
    ce = cross(c, eta)
    alpha = (f_tot[0] / m + ce[0], f_tot[1] / m + ce[1], f_tot[2] / m + ce[2])
    acc_world = matvec(R, alpha)
    qdot = quat_derivative(quat, omega)
    return (*pos_v, *acc_world, *qdot, *eta)


def dynamics_np(q: np.ndarray, u: np.ndarray, p: QuadrotorParams) -> np.ndarray:
    """NumPy convenience wrapper of :func:`dynamics` for one state, shape (13,)."""
    q = np.asarray(q, dtype=float)
    if q.shape != (QUADROTOR_STATE.size,):
        raise ValueError(f"quadrotor state must have shape (13,), got {q.shape}")
    return np.array(dynamics(tuple(q), tuple(np.asarray(u, dtype=float)), p))


def hover_input(p: QuadrotorParams) -> np.ndarray:
    """Squared rotor speeds that hover the vehicle with CoM at O_B, (rad/s)² (about 4 716 for the defaults)."""
    return np.full(4, p.m * p.g / (4.0 * p.k_f))


def hover_state(position_m=(0.0, 0.0, 0.0), yaw_rad: float = 0.0) -> np.ndarray:
    """Quadrotor state at rest at ``position_m`` (world ENU) with the given yaw."""
    q = np.zeros(QUADROTOR_STATE.size)
    q[QUADROTOR_STATE["pos"]] = position_m
    q[QUADROTOR_STATE["quat"]] = (math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2))
    return q
