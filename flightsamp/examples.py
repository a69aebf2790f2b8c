"""Built-in example desired trajectories (for the quick start, tests and benchmarks)."""

from __future__ import annotations

import numpy as np

from flightsamp.layout import DIFF_DRIVE_DESIRED, QUADROTOR_DESIRED
from flightsamp.trajectory import DesiredTrajectory


def quadrotor_figure_eight(n_samples: int = 100, dt_s: float = 0.05, t0_s: float = 0.0) -> DesiredTrajectory:
    """A 3-D figure of eight at 1.5 m height with a yaw oscillation (world ENU).

    x = 1.2 sin(ωt), y = 0.6 sin(2ωt), z = 1.5 + 0.25 sin(ωt), ψ = 0.4 sin(ωt) with ω = 2π/6 rad/s:
    positions, velocities and accelerations are exact derivatives of each other; |a| ≤ 1.5 m/s² and
    |v| ≤ 1.5 m/s, inside the thesis's kinospline limits (v 5 m/s, a 1.5 m/s²).
    """
    w = 2 * np.pi / 6.0
    t = t0_s + dt_s * np.arange(n_samples)
    s1, c1, s2, c2 = np.sin(w * t), np.cos(w * t), np.sin(2 * w * t), np.cos(2 * w * t)
    pos = np.c_[1.2 * s1, 0.6 * s2, 1.5 + 0.25 * s1]
    vel = np.c_[1.2 * w * c1, 1.2 * w * c2, 0.25 * w * c1]
    acc = np.c_[-1.2 * w**2 * s1, -2.4 * w**2 * s2, -0.25 * w**2 * s1]
    return DesiredTrajectory.from_fields(
        dt_s, QUADROTOR_DESIRED, t0_s, pos=pos, vel=vel, acc=acc, yaw=0.4 * s1, yaw_rate=0.4 * w * c1
    )


def diff_drive_slalom(n_samples: int = 100, dt_s: float = 0.05, t0_s: float = 0.0) -> DesiredTrajectory:
    """A planar slalom at about 1 m/s: x = t, y = 0.5 sin(πt/2) (world ENU plane)."""
    t = t0_s + dt_s * np.arange(n_samples)
    w = np.pi / 2
    pos = np.c_[t, 0.5 * np.sin(w * t)]
    vel = np.c_[np.ones_like(t), 0.5 * w * np.cos(w * t)]
    acc = np.c_[np.zeros_like(t), -0.5 * w**2 * np.sin(w * t)]
    return DesiredTrajectory.from_fields(dt_s, DIFF_DRIVE_DESIRED, t0_s, pos=pos, vel=vel, acc=acc)
