"""Rings → desired states: where the quadrotor must be for its perch to thread a ring (thesis §6.3.2).

At a ring the desired state has zero acceleration, so the quadrotor is level and its attitude is the
pure yaw rotation R_z(ψ). The perch lies in the body x-y plane at angle α from body +x; it is
perpendicular to the ring plane when its world heading ψ + α equals the heading of the ring axis ψ_r.
The body origin then sits at x = c − R_z(ψ) t_B, with c the ring centre and t_B the tip in the body
frame, and moves with the approach velocity v n (n the ring axis). The same construction is used by
the thesis's code (swasiela/CAMP_code, ``getPlatformFromEEF``), which we read only to settle the sign
of α and the tip offset.

>>> import numpy as np
>>> from flightsamp.worlds.schema import Perch, Ring
>>> ring = Ring("r", np.array([1.0, 0.0, 1.2]), np.array([1.0, 0.0, 0.0]), 0.02, 0.034, 0.01, (0.01, 0.05), 0.5)
>>> w = ring_waypoint(ring, Perch())
>>> tip = perch_tip_from_desired(w.q_d, Perch())
>>> bool(np.allclose(tip, ring.center_m, atol=1e-12))
True
"""

from __future__ import annotations

import math

import numpy as np

from flightsamp.control.lee import desired_rotation
from flightsamp.dynamics.params import GRAVITY_M_S2
from flightsamp.layout import QUADROTOR_DESIRED, QUADROTOR_STATE
from flightsamp.worlds.geometry import quat_to_matrix, yaw_matrix


def wrap_angle(a: float) -> float:
    """Angle wrapped to (−π, π]."""
    w = math.remainder(float(a), 2 * math.pi)
    return math.pi if w == -math.pi else w


def ring_desired_state(ring, perch, approach_speed_m_s: float | None = None) -> np.ndarray:
    """Desired state q_d (QUADROTOR_DESIRED, 11) that threads ``ring`` with the perch tip at its centre.

    Parameters
    ----------
    ring : Ring
        Centre and horizontal unit axis ``normal``.
    perch : Perch
        Length, angle from body +x, tip height.
    approach_speed_m_s : float, optional
        Speed along the ring axis, m/s (default: the ring's own).

    Returns
    -------
    ndarray, shape (11,)
        Position, velocity v n, zero acceleration, yaw ψ = ψ_r − α (wrapped), zero yaw rate.
    """
    n = np.asarray(ring.normal, dtype=float)
    if abs(n[2]) > 1e-6 or np.linalg.norm(n[:2]) < 1e-9:
        raise ValueError(f"ring {ring.name}: the perch can only be perpendicular to a ring with a horizontal axis")
    n = n / np.linalg.norm(n)
    speed = ring.approach_speed_m_s if approach_speed_m_s is None else float(approach_speed_m_s)
    ring_yaw = math.atan2(n[1], n[0])
    yaw = wrap_angle(ring_yaw - perch.angle_rad)
    pos = np.asarray(ring.center_m, dtype=float) - yaw_matrix(yaw) @ perch.tip_body_m
    s = QUADROTOR_DESIRED
    q = np.zeros(s.size)
    q[s["pos"]] = pos
    q[s["vel"]] = speed * n
    q[s["yaw"]] = yaw
    return q


def ring_waypoint(ring, perch, *, g: float = GRAVITY_M_S2):
    """The :class:`~flightsamp.worlds.schema.Waypoint` of ``list_d`` for a ring."""
    from flightsamp.worlds.schema import Waypoint

    q = ring_desired_state(ring, perch)
    return Waypoint(ring.name, q, float(q[QUADROTOR_DESIRED["yaw"]][0]), ring=ring.name)


def perch_tip_from_state(q, perch) -> np.ndarray:
    """Perch tip in the world, m, for quadrotor states q (…, 13): x + R(ρ) t_B."""
    q = np.asarray(q, dtype=float)
    R = quat_to_matrix(q[..., QUADROTOR_STATE["quat"]])
    return q[..., QUADROTOR_STATE["pos"]] + R @ perch.tip_body_m


def perch_tip_from_desired(q_d, perch, g: float = GRAVITY_M_S2) -> np.ndarray:
    """Perch tip, m, when the quadrotor tracks the desired state q_d (11) exactly."""
    q_d = np.asarray(q_d, dtype=float)
    s = QUADROTOR_DESIRED
    R = desired_rotation(q_d[s["acc"]], float(q_d[s["yaw"]][0]), g)
    return q_d[s["pos"]] + R @ perch.tip_body_m
