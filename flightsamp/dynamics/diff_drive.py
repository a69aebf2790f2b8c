"""Differential-drive kinematics (thesis §3.2.1.1, eq. 3.10-3.11).

State q = [x, y, θ] (:data:`~flightsamp.layout.DIFF_DRIVE_STATE`, world ENU plane, θ from x east),
input u = [ω_r, ω_l] wheel speeds (rad/s), parameters p = [r, d] (wheel radius, wheel distance, m).
Kernels take plain scalars and a math namespace ``M`` like :mod:`flightsamp.dynamics.quadrotor`.
"""

from __future__ import annotations

import math


def allocation(u, r, d):
    """[v, ω] = T u (eq. 3.10): linear speed (m/s) and yaw rate (rad/s)."""
    return 0.5 * r * (u[0] + u[1]), 0.5 * r / d * (u[0] - u[1])


def allocation_inverse(v, w, r, d):
    """u = T⁻¹ [v, ω]."""
    return (v + d * w) / r, (v - d * w) / r


def dynamics(q, u, p, M=math):
    """q̇ = f(q, u, p) (eq. 3.11)."""
    v, w = allocation(u, p.r, p.d)
    return v * M.cos(q[2]), v * M.sin(q[2]), w
