"""Dynamic feedback linearisation controller of the differential drive (thesis eq. 3.12-3.14; Oriolo,
De Luca, Vendittelli 2002).

Internal state ξ = [ξ_v, ξ_x, ξ_y]: ξ_v the dynamic extension of the linear speed, (ξ_x, ξ_y) the
integral of the position error. Gains k_c = [k_p, k_v, k_i] in the thesis's order (§3.2.1.1); the
thesis's code stores them as [k_p, k_i, k_v]. The law is singular at ξ_v = 0: start with ξ_v equal to the
desired speed (Dubins paths never stop, §3.2.1.2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightsamp.dynamics.diff_drive import allocation_inverse


@dataclass(frozen=True)
class DFLGains:
    """DFL gains (thesis §4.1.5.1): k_p (1/s²), k_v (1/s), k_i (1/s³)."""

    k_p: float = 1.5
    k_v: float = 8.0
    k_i: float = 0.2

    def __post_init__(self) -> None:
        for name in ("k_p", "k_v", "k_i"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"DFL gain {name} must be non-negative and finite, got {v}")

    def vector(self) -> np.ndarray:
        return np.array([self.k_p, self.k_v, self.k_i])

    @classmethod
    def from_vector(cls, k) -> DFLGains:
        k = np.asarray(k, dtype=float).ravel()
        if k.shape != (3,):
            raise ValueError(f"DFL gains vector must have 3 entries, got {k.shape}")
        return cls(*map(float, k))


def dfl_control(q, xi, qd, pn, k, M=math):
    """(ξ̇, u) = (g, μ)(ξ, q, q_d, p_n, k_c) (eq. 3.12-3.14).

    Parameters
    ----------
    q : [x, y, θ].  xi : [ξ_v, ξ_x, ξ_y].  qd : [x_d, y_d, ẋ_d, ẏ_d, ẍ_d, ÿ_d].
    pn : nominal DiffDriveParams-like (r, d).  k : [k_p, k_v, k_i].

    Returns
    -------
    (xi_dot, u): 3 scalars and 2 wheel speeds (rad/s).
    """
    c, s = M.cos(q[2]), M.sin(q[2])
    xi_v = xi[0]
    # ϱ = ẍ_d + k_v (ẋ_d − ẋ_ξ) + k_p (x_d − x) + k_i ξ_xy, with ẋ_ξ = ξ_v [cos θ, sin θ] (eq. 3.12)
    rho_x = qd[4] + k[1] * (qd[2] - c * xi_v) + k[0] * (qd[0] - q[0]) + k[2] * xi[1]
    rho_y = qd[5] + k[1] * (qd[3] - s * xi_v) + k[0] * (qd[1] - q[1]) + k[2] * xi[2]
    # A⁻¹ ϱ with A = [[cos θ, −ξ_v sin θ], [sin θ, ξ_v cos θ]]
    v_dot = c * rho_x + s * rho_y
    omega = (c * rho_y - s * rho_x) / xi_v
    xi_dot = (v_dot, qd[0] - q[0], qd[1] - q[1])  # eq. 3.13
    return xi_dot, allocation_inverse(xi_v, omega, pn.r, pn.d)  # eq. 3.14
