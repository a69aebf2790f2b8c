"""Lee geometric controller on SE(3) (thesis §3.2.2.1, eq. 3.18-3.24; Lee, Leok, McClamroch 2010).

The controller only knows the nominal parameters p_n (eq. 3.2): the feed-forward term m_n (g e₃ + a_d)
of eq. 3.19/3.23 and the allocation T_n of eq. 3.24 use them. (The thesis's code puts the *true* mass in
that term, which hands the controller knowledge it cannot have; we follow the equations.)
As in the thesis, the angular-velocity error is e_ω = ω (eq. 3.22): the desired yaw rate ψ̇_d is
carried in q_d but not fed back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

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


def lee_control(q, qd, pn, k, M=math):
    """u = μ(q, q_d, p_n, k_c) (eq. 3.18-3.24).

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
    e_x = (q[0] - qd[0], q[1] - qd[1], q[2] - qd[2])  # eq. 3.18
    e_v = (q[3] - qd[3], q[4] - qd[4], q[5] - qd[5])
    thrust_dir = (
        -k[0] * e_x[0] - k[3] * e_v[0] + pn.m * qd[6],
        -k[1] * e_x[1] - k[4] * e_v[1] + pn.m * qd[7],
        -k[2] * e_x[2] - k[5] * e_v[2] + pn.m * (pn.g + qd[8]),
    )
    n3 = M.sqrt(thrust_dir[0] * thrust_dir[0] + thrust_dir[1] * thrust_dir[1] + thrust_dir[2] * thrust_dir[2])
    b3 = (thrust_dir[0] / n3, thrust_dir[1] / n3, thrust_dir[2] / n3)  # eq. 3.19
    heading = (M.cos(qd[9]), M.sin(qd[9]), 0.0)
    b2_raw = cross(b3, heading)
    n2 = M.sqrt(b2_raw[0] * b2_raw[0] + b2_raw[1] * b2_raw[1] + b2_raw[2] * b2_raw[2])
    b2 = (b2_raw[0] / n2, b2_raw[1] / n2, b2_raw[2] / n2)  # eq. 3.20
    b1 = cross(b2, b3)
    Rd = ((b1[0], b2[0], b3[0]), (b1[1], b2[1], b3[1]), (b1[2], b2[2], b3[2]))
    R = rotation_matrix((q[6], q[7], q[8], q[9]))
    # E = R_dᵀ R − Rᵀ R_d is skew-symmetric; e_R = ½ E^∨ (eq. 3.21)
    RdT_R = tuple(tuple(Rd[0][i] * R[0][j] + Rd[1][i] * R[1][j] + Rd[2][i] * R[2][j] for j in range(3)) for i in range(3))
    e_R = (
        0.5 * (RdT_R[2][1] - RdT_R[1][2]),
        0.5 * (RdT_R[0][2] - RdT_R[2][0]),
        0.5 * (RdT_R[1][0] - RdT_R[0][1]),
    )
    e_w = (q[10], q[11], q[12])  # eq. 3.22
    f_d = thrust_dir[0] * R[0][2] + thrust_dir[1] * R[1][2] + thrust_dir[2] * R[2][2]  # eq. 3.23
    tau_d = (-k[6] * e_R[0] - k[9] * e_w[0], -k[7] * e_R[1] - k[10] * e_w[1], -k[8] * e_R[2] - k[11] * e_w[2])
    return allocation_inverse(f_d, tau_d, pn.l, pn.k_f, pn.k_tau)  # eq. 3.24
