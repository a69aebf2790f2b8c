"""Plans for the simulator tests, built from the mission files with the kinospline steering (quadrotor) or
Dubins paths (differential drive) and tubes from the core engine (no planner, no plan file)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from flightsamp.sim.monte_carlo import ValidationProblem

from flightsamp.layout import DIFF_DRIVE_DESIRED, QUADROTOR_DESIRED
from flightsamp.steering.kinospline import steer
from flightsamp.systems.diff_drive import diff_drive_dfl
from flightsamp.systems.quadrotor import quadrotor_lee
from flightsamp.trajectory import DesiredTrajectory
from flightsamp.worlds import load_mission

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


def _axes_state(q_d) -> np.ndarray:
    """(4, 3) kinospline state [x, v, a] per axis (x, y, z, yaw) of a desired state (11)."""
    q = np.asarray(q_d, dtype=float)
    L = QUADROTOR_DESIRED
    pos, vel, acc = q[L["pos"]], q[L["vel"]], q[L["acc"]]
    return np.array([[pos[i], vel[i], acc[i]] for i in range(3)] + [[q[L["yaw"]][0], q[L["yaw_rate"]][0], 0.0]])


def through(states, limits, dt: float) -> DesiredTrajectory:
    """Desired trajectory through desired states (11 each), kinosplines between them, sampled every dt."""
    lim = np.array([limits[a] for a in ("x", "y", "z", "yaw")], dtype=float)
    segs = [steer(_axes_state(a), _axes_state(b), lim) for a, b in zip(states[:-1], states[1:])]
    ends = np.cumsum([0.0] + [s.duration for s in segs])
    t = np.arange(0.0, ends[-1] + 1e-9, dt)
    rows = []
    for ti in t:
        j = min(int(np.searchsorted(ends, ti, side="right")) - 1, len(segs) - 1)
        e = segs[j].evaluate(np.array([ti - ends[j]]))[0]
        rows.append([*e[:3, 0], *e[:3, 1], *e[:3, 2], e[3, 0], e[3, 1]])
    return DesiredTrajectory(np.array(rows), dt)


def desired_state(pos, vel=(0.0, 0.0, 0.0), yaw=0.0) -> np.ndarray:
    q = np.zeros(QUADROTOR_DESIRED.size)
    q[0:3], q[3:6], q[9] = pos, vel, yaw
    return q


def problem_for(mission, desired, uncertainty=None, *, with_tubes=True) -> ValidationProblem:
    unc = uncertainty or mission.uncertainty
    gains = mission.controller_gains()
    q_n = r_q = None
    if with_tubes:
        cl = quadrotor_lee(unc, mission.params, gains, integrator="rk4", substeps=2)
        res = cl.tubes(desired)
        q_n, r_q = res.q_n, res.r_q
    return ValidationProblem(mission, desired, gains, unc, q_n=q_n, r_q=r_q)


def window_problem(window_z: float = 1.0, window_y: float = 0.60, uncertainty=None, with_tubes=True) -> ValidationProblem:
    """Start → the window opening at (0.05, window_y, window_z), crossing at 0.8 m/s → goal (window.toml)."""
    m = load_mission(MISSIONS / "window.toml", check_collisions=False)
    states = [m.start.q_d, desired_state((0.05, window_y, window_z), (0.8, 0.0, 0.0)), m.goal.q_d]
    return problem_for(m, through(states, m.steering.limits, m.dt_s), uncertainty, with_tubes=with_tubes)


def ring_problem(with_tubes=True) -> ValidationProblem:
    """Start → ring 1 → ring 2 → goal of ring_catching.toml, threading each ring at its desired state."""
    m = load_mission(MISSIONS / "ring_catching.toml", check_collisions=False)
    states = [w.q_d for w in m.list_d]
    return problem_for(m, through(states, m.steering.limits, m.dt_s), with_tubes=with_tubes)


# ---------------------------------------------------------------------------------------------- diff drive
#: A robust way through diff_drive_corridor.toml (Dubins, ρ 0.5 m, 1 m/s; 21.8 s): north round the west divider,
#: south between the shelves and the east divider, under it, north past slab_c and slab_f to the goal. Nominally
#: collision-free with its RK4 tubes (checked in test_diff_drive_sim). Poses (x m, y m, θ rad), world ENU.
CORRIDOR_ROBUST_POSES = (
    (-4.0, -2.0, np.pi / 2), (-3.4, 2.35, 0.0), (-1.6, 2.3, 0.0), (-0.5, 1.4, 0.0), (1.35, 0.4, -np.pi / 2), (1.35, -1.8, -np.pi / 2),
    (2.6, -2.5, 0.0), (3.6, -2.45, 0.0), (4.3, -1.2, np.pi / 2), (4.3, -0.3, np.pi / 2), (3.3, 0.7, np.pi / 2), (3.0, 1.5, np.pi / 2),
    (4.0, 2.0, -np.pi / 2),
)

def dubins_through(poses, turning_radius: float, speed: float, dt: float) -> DesiredTrajectory:
    """Desired trajectory (DIFF_DRIVE_DESIRED) along the shortest Dubins paths between consecutive poses, each
    sampled every dt (the thesis's finite-difference velocities), joined without repeating the joints."""
    from flightsamp.steering.dubins import shortest_path

    parts = [shortest_path(a, b, turning_radius, speed).sample(dt).samples for a, b in zip(poses[:-1], poses[1:])]
    rows = np.vstack([p[:-1] for p in parts] + [parts[-1][-1:]])
    return DesiredTrajectory(rows, dt, layout=DIFF_DRIVE_DESIRED)


def diff_drive_problem(poses=CORRIDOR_ROBUST_POSES, uncertainty=None, *, with_tubes=True, mission=None) -> ValidationProblem:
    """A diff-drive plan of diff_drive_corridor.toml through ``poses`` with RK4 tubes (2 sub-steps) from the core engine."""
    m = mission or load_mission(MISSIONS / "diff_drive_corridor.toml", check_collisions=False)
    desired = dubins_through(poses, m.steering.turning_radius_m, m.steering.speed_m_s, m.dt_s)
    unc = uncertainty or m.uncertainty
    gains = m.controller_gains()
    q_n = r_q = None
    if with_tubes:
        res = diff_drive_dfl(unc, m.params, gains, integrator="rk4", substeps=2).tubes(desired)
        q_n, r_q = res.q_n, res.r_q
    return ValidationProblem(m, desired, gains, unc, q_n=q_n, r_q=r_q)
