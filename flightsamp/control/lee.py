"""Lee geometric controller on SE(3) (thesis §3.2.2.1, eq. 3.18-3.24; Lee, Leok, McClamroch 2010).

The controller only knows the nominal parameters p_n (eq. 3.2): the feed-forward term m_n (g e₃ + a_d)
of eq. 3.19/3.23 and the allocation T_n of eq. 3.24 use them. (The thesis's code puts the *true* mass in
that term, which hands the controller knowledge it cannot have; we follow the equations.)
As in the thesis, the angular-velocity error is e_ω = ω (eq. 3.22): the desired yaw rate ψ̇_d is
carried in q_d but not fed back.

The law splits into an outer loop (:func:`lee_outer`: position error → collective thrust and desired attitude R_d)
and an inner loop (:func:`lee_torque`: attitude error → torques; :func:`lee_inner` adds the allocation).
:func:`lee_control` composes the two; the core engine traces it, the bridge runs the outer loop in attitude mode
(:mod:`flightsamp.bridge.attitude`) and the SIL vehicle the inner loop (:mod:`flightsamp.sim.sitl.plant`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from flightsamp.dynamics.params import GRAVITY_M_S2
from flightsamp.dynamics.quadrotor import allocation_inverse, cross, rotation_matrix


@dataclass(frozen=True)
class LeeGains:
    """Gains k_c = [k_x, k_v, k_R, k_ω] (diagonal), thesis §4.1.5.2 / §6.2.1.

    Attributes
    ----------
    k_x : 3 floats, N/m.  k_v : 3 floats, N s/m.  k_R : 3 floats, N m/rad.  k_omega : 3 floats, N m s/rad.
    """

    k_x: tuple[float, float, float] = (20.0, 20.0, 25.0)
    k_v: tuple[float, float, float] = (9.0, 9.0, 12.0)
    k_R: tuple[float, float, float] = (4.6, 4.6, 0.8)
    k_omega: tuple[float, float, float] = (0.5, 0.5, 0.08)

    NAMES = ("k_x", "k_v", "k_R", "k_omega")

    def __post_init__(self) -> None:
        for name in self.NAMES:
            v = tuple(float(x) for x in getattr(self, name))
            if len(v) != 3 or not all(math.isfinite(x) and x > 0 for x in v):
                raise ValueError(f"Lee gain {name} must be 3 positive finite numbers, got {getattr(self, name)}")
            object.__setattr__(self, name, v)

    def vector(self) -> np.ndarray:
        """The 12 gains [k_x, k_v, k_R, k_ω]."""
        return np.array([*self.k_x, *self.k_v, *self.k_R, *self.k_omega])

    @classmethod
    def from_vector(cls, k) -> LeeGains:
        k = np.asarray(k, dtype=float).ravel()
        if k.shape != (12,):
            raise ValueError(f"Lee gains vector must have 12 entries, got {k.shape}")
        return cls(tuple(k[0:3]), tuple(k[3:6]), tuple(k[6:9]), tuple(k[9:12]))


class LeeOuter(NamedTuple):
    """The Lee outer loop's output (eq. 3.19-3.20, 3.23): what a vehicle's attitude controller is asked to track."""

    thrust_n: object  #: collective thrust f = F_d · R e₃, N
    b1: tuple  #: desired body x axis in the world (ENU), R_d's first column
    b2: tuple  #: desired body y axis in the world, R_d's second column
    b3: tuple  #: desired body z axis (thrust direction) in the world, R_d's third column
    tilt_limited: bool  #: F_d was tilt-limited (:func:`limit_tilt`); always False without a limit

    @property
    def R_d(self) -> tuple:
        """R_d (body FLU → world ENU) as a 3 × 3 tuple of rows, columns b1, b2, b3."""
        b1, b2, b3 = self.b1, self.b2, self.b3
        return ((b1[0], b2[0], b3[0]), (b1[1], b2[1], b3[1]), (b1[2], b2[2], b3[2]))


#: The smallest vertical thrust a tilt-limited command keeps, × m g (PX4's MPC_THR_MIN role: a command asking to fall
#: faster than gravity keeps the rotors spinning upright instead of flipping the thrust vector down).
MIN_LIFT_G = 0.1


def limit_tilt(F, max_tilt_rad: float, min_lift_n: float) -> tuple[tuple, bool]:
    """The thrust vector F (world ENU, N) with its tilt from up limited to ``max_tilt_rad``, vertical component first
    (as PX4's position controller, MPC_TILTMAX_AIR): F_z ≥ ``min_lift_n``, then the horizontal part shortened to
    F_z tan(max_tilt). Returns (F, whether it was limited). A vector within the limit comes back unchanged.
    Plain floats only (it branches on the values)."""
    fx, fy, fz = F
    limited = fz < min_lift_n
    fz = max(fz, min_lift_n)
    h = math.hypot(fx, fy)
    h_max = fz * math.tan(max_tilt_rad)
    if h > h_max:
        fx, fy, limited = fx * h_max / h, fy * h_max / h, True
    return (fx, fy, fz), limited


def _outer(q, qd, pn, k, R, M, max_tilt_rad) -> LeeOuter:
    """The outer loop at state q (13), desired qd (11), with R = R(ρ) of q already computed."""
    e_x = (q[0] - qd[0], q[1] - qd[1], q[2] - qd[2])  # eq. 3.18
    e_v = (q[3] - qd[3], q[4] - qd[4], q[5] - qd[5])
    thrust_dir = (
        -k[0] * e_x[0] - k[3] * e_v[0] + pn.m * qd[6],
        -k[1] * e_x[1] - k[4] * e_v[1] + pn.m * qd[7],
        -k[2] * e_x[2] - k[5] * e_v[2] + pn.m * (pn.g + qd[8]),
    )
    limited = False
    if max_tilt_rad is not None:
        thrust_dir, limited = limit_tilt(thrust_dir, max_tilt_rad, MIN_LIFT_G * pn.m * pn.g)
    n3 = M.sqrt(thrust_dir[0] * thrust_dir[0] + thrust_dir[1] * thrust_dir[1] + thrust_dir[2] * thrust_dir[2])
    b3 = (thrust_dir[0] / n3, thrust_dir[1] / n3, thrust_dir[2] / n3)  # eq. 3.19
    heading = (M.cos(qd[9]), M.sin(qd[9]), 0.0)
    b2_raw = cross(b3, heading)
    n2 = M.sqrt(b2_raw[0] * b2_raw[0] + b2_raw[1] * b2_raw[1] + b2_raw[2] * b2_raw[2])
    b2 = (b2_raw[0] / n2, b2_raw[1] / n2, b2_raw[2] / n2)  # eq. 3.20
    b1 = cross(b2, b3)
    f_d = thrust_dir[0] * R[0][2] + thrust_dir[1] * R[1][2] + thrust_dir[2] * R[2][2]  # eq. 3.23
    return LeeOuter(f_d, b1, b2, b3, limited)


def desired_rotation(acc_m_s2, yaw_rad: float, g: float = GRAVITY_M_S2) -> np.ndarray:
    """Attitude that produces ``acc_m_s2`` with heading ``yaw_rad`` (the Lee controller's R_d at zero error).

    b₃ = (a + g e₃)/‖a + g e₃‖, b₂ = b₃ × (cos ψ, sin ψ, 0) normalised, b₁ = b₂ × b₃ (eq. 3.19-3.20).
    For a = 0 this is R_z(ψ). Returns the body → world matrix [b₁ b₂ b₃], shape (3, 3).
    """
    a = np.asarray(acc_m_s2, dtype=float)
    f = a + np.array([0.0, 0.0, g])
    b3 = f / np.linalg.norm(f)
    heading = np.array([math.cos(yaw_rad), math.sin(yaw_rad), 0.0])
    b2 = np.cross(b3, heading)
    b2 /= np.linalg.norm(b2)
    b1 = np.cross(b2, b3)
    return np.column_stack([b1, b2, b3])


def lee_outer(q, qd, pn, k, M=math, max_tilt_rad: float | None = None) -> LeeOuter:
    """Outer loop, position → (thrust, desired attitude) (eq. 3.18-3.20, 3.23).

    Parameters
    ----------
    q : 13 scalars, QUADROTOR_STATE (ENU / FLU).  qd : 11 scalars, QUADROTOR_DESIRED.
    pn : nominal QuadrotorParams-like (m, g used).  k : 12 scalars [k_x, k_v, k_R, k_ω] (k_x, k_v used).
    M : math namespace (``math`` or the tracer).
    max_tilt_rad : limit the desired thrust vector's tilt (:func:`limit_tilt`, plain floats only) as a vehicle's own
        position controller would; None: the plain law of the thesis (identical while within the limit).
    """
    return _outer(q, qd, pn, k, rotation_matrix((q[6], q[7], q[8], q[9])), M, max_tilt_rad)


def lee_torque(R, omega, R_d, k_R, k_omega) -> tuple:
    """Inner loop, attitude → torques: τ = −k_R e_R − k_ω e_ω (eq. 3.21-3.22), body FLU, N m.

    R, R_d : measured and desired attitude (body → world), 3 × 3 indexable as ``R[row][col]``.
    omega : e_ω = ω − ω_d, body rad/s (the thesis's e_ω = ω: ω_d = 0).  k_R, k_omega : 3 gains each.
    """
    # E = R_dᵀ R − Rᵀ R_d is skew-symmetric; e_R = ½ E^∨ (eq. 3.21)
    RdT_R = tuple(tuple(R_d[0][i] * R[0][j] + R_d[1][i] * R[1][j] + R_d[2][i] * R[2][j] for j in range(3)) for i in range(3))
    e_R = (
        0.5 * (RdT_R[2][1] - RdT_R[1][2]),
        0.5 * (RdT_R[0][2] - RdT_R[2][0]),
        0.5 * (RdT_R[1][0] - RdT_R[0][1]),
    )
    return (-k_R[0] * e_R[0] - k_omega[0] * omega[0], -k_R[1] * e_R[1] - k_omega[1] * omega[1],
            -k_R[2] * e_R[2] - k_omega[2] * omega[2])


def lee_inner(quat, omega, R_d, f, pn, k_R, k_omega) -> tuple:
    """Rotor inputs u (4, (rad/s)², unclipped) of the inner loop tracking R_d with collective thrust f (N): the
    torques of :func:`lee_torque` at R(quat) through the allocation of eq. 3.24 (nominal l, k_f, k_τ)."""
    tau = lee_torque(rotation_matrix(tuple(quat)), omega, R_d, k_R, k_omega)
    return allocation_inverse(f, tau, pn.l, pn.k_f, pn.k_tau)


def lee_control(q, qd, pn, k, M=math):
    """u = μ(q, q_d, p_n, k_c) (eq. 3.18-3.24): :func:`lee_outer` then :func:`lee_torque` and the allocation.

    Parameters
    ----------
    q : 13 scalars, QUADROTOR_STATE.  qd : 11 scalars, QUADROTOR_DESIRED.
    pn : nominal QuadrotorParams-like (m, l, k_f, k_tau, g used).
    k : 12 scalars [k_x, k_v, k_R, k_ω].
    M : math namespace (``math`` or the tracer).

    Returns
    -------
    tuple of 4 scalars: squared rotor speeds (rad/s)², unclipped (may be negative: saturation).
    """
    R = rotation_matrix((q[6], q[7], q[8], q[9]))
    out = _outer(q, qd, pn, k, R, M, None)
    tau_d = lee_torque(R, (q[10], q[11], q[12]), out.R_d, (k[6], k[7], k[8]), (k[9], k[10], k[11]))  # e_ω = ω, eq. 3.22
    return allocation_inverse(out.thrust_n, tau_d, pn.l, pn.k_f, pn.k_tau)  # eq. 3.24
