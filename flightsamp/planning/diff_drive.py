"""The planning problem of a differential-drive mission: Dubins steering, planar checks (thesis §3.2.1, §4.1.5.1).

:class:`DiffDriveProblem` is a :class:`~flightsamp.planning.base.Problem` whose tree states are poses ``(x, y, θ)``
(shape (3,), world ENU plane, m and rad) instead of kinospline states. Every tree planner runs on it unchanged: the
planners only use the problem's interface (sampling, steering, embedding, duration bounds, tubes and checks).

* Steering: the shortest Dubins path (turning radius ρ, forward only, :func:`~flightsamp.steering.dubins.shortest_path`)
  followed at v_magn, sampled at dt in DIFF_DRIVE_DESIRED with zero desired acceleration (§3.2.1.2) and the exact
  velocity v_magn (cos θ, sin θ) — not the thesis's finite differences, whose one-sided first sample depends on the
  edge: with exact velocities every edge's first sample is its start pose driven at v_magn, so the root conditions
  S₀ (the robot on the start pose at v_magn) are those of the plan's first sample, ``plan.closed_loop().tubes(
  plan.desired)`` reproduces the stored tubes and the simulator starts where the planner did. Extensions are cut at
  the mission's ``max_local_length`` (1 m, §4.1.5.1), a length; exact connections at ``max_connection_duration_s`` · v_magn.
* Nearest neighbours: the embedding [x, y, ρ cos θ, ρ sin θ] (headings one turning radius apart weigh like 1 m·rad·ρ).
* Duration lower bound: the Euclidean distance / v_magn (a Dubins path is never shorter than the straight line).
* Checks: the DFL closed loop's tubes (``diff_drive_dfl``) against the planar feasibility checker (robust), or the
  desired poses (x, y, atan2(v_y, v_x)) against the same checker (plain).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightsamp.layout import DIFF_DRIVE_DESIRED
from flightsamp.planning.base import Problem, Segment, n_steps
from flightsamp.sensitivity.closed_loop import LIBRARY_INTEGRATOR
from flightsamp.steering import dubins
from flightsamp.trajectory import DesiredTrajectory, hold_last

_DD = DIFF_DRIVE_DESIRED


def pose_to_desired(pose: np.ndarray, speed_m_s: float) -> np.ndarray:
    """Desired sample (DIFF_DRIVE_DESIRED) of a pose driven forward at ``speed_m_s``: velocity along the heading."""
    q = np.zeros(_DD.size)
    q[_DD["pos"]] = pose[:2]
    q[_DD["vel"]] = speed_m_s * math.cos(pose[2]), speed_m_s * math.sin(pose[2])
    return q


def desired_poses(samples: np.ndarray) -> np.ndarray:
    """Poses (N, 3) [x, y, θ] of desired samples, θ = atan2(v_y, v_x) (the robot drives forward)."""
    x = np.asarray(samples)
    v = x[:, _DD["vel"]]
    return np.column_stack([x[:, _DD["pos"]], np.arctan2(v[:, 1], v[:, 0])])


def build_dubins_segment(start, goal, turning_radius_m: float, speed_m_s: float, dt: float, max_length_m: float | None = None,
                         terminal_sample: np.ndarray | None = None, path: dubins.DubinsPath | None = None) -> Segment:
    """The segment of ``shortest_path(start, goal, ρ, v).truncated(max_length_m)`` sampled at ``dt``: N = ⌈T/dt⌉ samples
    (plus the goal sample for an edge into the goal), as :func:`~flightsamp.planning.base.build_segment` does for
    kinosplines. ``cuts`` records the truncation as ((length m, False),)."""
    if path is None:
        path = dubins.shortest_path(start, goal, turning_radius_m, speed_m_s)
        if max_length_m is not None:
            path = path.truncated(max_length_m)
    cut = path.length < path.full_length
    duration = path.duration
    n = n_steps(duration, dt)
    smp = hold_last(path.sample(dt, velocity="exact").samples, n)
    terminal = terminal_sample is not None
    if terminal:
        smp = np.vstack([smp, np.asarray(terminal_sample, dtype=float)[None, :]])
    return Segment(np.array(start, dtype=float), np.array(goal, dtype=float), np.array([turning_radius_m, speed_m_s]),
                   float(duration), path, DesiredTrajectory(np.ascontiguousarray(smp), dt, _DD), terminal,
                   ((float(path.length), False),) if cut else ())


@dataclass(eq=False)
class DiffDriveProblem(Problem):
    """A differential-drive planning problem (see the module docstring).

    ``limits`` is [ρ m, v_magn m/s]; ``start``, ``goal`` are poses (3,); ``max_local_duration_s`` is
    ``max_local_length`` / v_magn. Build with :meth:`from_mission`.
    """

    turning_radius_m: float = 0.5
    speed_m_s: float = 1.0
    goal_tolerance_m: float = 1e-6

    @classmethod
    def from_mission(cls, mission, *, integrator: str = LIBRARY_INTEGRATOR, substeps: int = 1, mission_path: str = "", **overrides):
        from flightsamp.worlds.feasibility import FeasibilityChecker

        if mission.system_info.steering_kind != "dubins" or mission.steering.kind != "dubins":
            raise ValueError(f"mission {mission.name}: a DiffDriveProblem needs a diff_drive mission with dubins steering")
        if len(mission.list_d) != 2:
            raise ValueError(f"mission {mission.name}: the planners connect a start and a goal, got {len(mission.list_d)} states")
        rho = float(mission.steering.turning_radius_m)
        v = float(mission.steering.speed_m_s)
        cl = mission.system_info.closed_loop(uncertainty=mission.uncertainty, nominal=mission.params,
                                             gains=mission.controller_gains(), integrator=integrator, substeps=substeps)
        pose = lambda w: np.array([w.q_d[_DD["pos"]][0], w.q_d[_DD["pos"]][1], w.heading_rad], dtype=float)  # noqa: E731
        kw = dict(max_local_duration_s=float(mission.planner.max_local_length) / v, goal_bias=mission.planner.goal_bias)
        kw.update(overrides)
        checker = FeasibilityChecker.from_mission(mission)
        return cls(mission, cl, checker, np.array([rho, v]), float(mission.dt_s), pose(mission.start), pose(mission.goal),
                   np.asarray(mission.world.bounds_min_m, dtype=float)[:2], np.asarray(mission.world.bounds_max_m, dtype=float)[:2],
                   mission_path=mission_path, turning_radius_m=rho, speed_m_s=v, **kw)

    # ------------------------------------------------------------------ states
    @property
    def goal_sample(self) -> np.ndarray:
        return pose_to_desired(self.goal, self.speed_m_s)

    @property
    def root_conditions(self):
        """S₀ of the root: the robot on the start pose driving at v_magn (the DFL controller is singular at rest)."""
        return self.closed_loop.initial_conditions(DesiredTrajectory(pose_to_desired(self.start, self.speed_m_s)[None, :],
                                                                     self.dt_s, _DD))

    @property
    def n_embedding(self) -> int:
        return 4

    def embed(self, s: np.ndarray) -> np.ndarray:
        """Nearest-neighbour coordinates [x, y, ρ cos θ, ρ sin θ], m."""
        r = self.turning_radius_m
        return np.array([s[0], s[1], r * math.cos(s[2]), r * math.sin(s[2])])

    @property
    def state_dimension(self) -> int:
        return 3

    def is_goal(self, s: np.ndarray, tol: float = 1e-6) -> bool:
        dth = (s[2] - self.goal[2] + math.pi) % (2 * math.pi) - math.pi
        return bool(max(abs(s[0] - self.goal[0]), abs(s[1] - self.goal[1]), abs(dth)) < tol)

    def sample_state(self, rng: np.random.Generator) -> np.ndarray:
        """A random pose: position uniform in the bounds, heading uniform in [−π, π)."""
        return np.array([*rng.uniform(self.bounds_min, self.bounds_max), rng.uniform(-math.pi, math.pi)])

    def sample_near(self, rng: np.random.Generator, center: np.ndarray, radius_m: float) -> np.ndarray:
        """A random pose whose position is uniform in the disc of ``radius_m`` around ``center``'s (clipped to the bounds),
        heading uniform."""
        a = rng.uniform(0.0, 2 * math.pi)
        r = radius_m * math.sqrt(rng.random())
        xy = np.clip(center[:2] + r * np.array([math.cos(a), math.sin(a)]), self.bounds_min, self.bounds_max)
        return np.array([xy[0], xy[1], rng.uniform(-math.pi, math.pi)])

    def project(self, s: np.ndarray) -> np.ndarray:
        return s

    def steer_goal(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        return np.array(goal, dtype=float)

    # ------------------------------------------------------------------ steering
    def steer(self, start: np.ndarray, goal: np.ndarray, *, truncate: bool = True, exact: bool = False,
              max_duration: float | None = None, terminal: bool = False) -> Segment | None:
        """The Dubins path from ``start`` towards ``goal``, sampled (the same options as :meth:`Problem.steer`; durations
        are lengths / v_magn)."""
        lim = self.max_local_duration_s if max_duration is None else max_duration
        if exact:
            lim = self.max_connection_duration_s if max_duration is None else max_duration
            if self.duration_lower_bound(start, goal) > lim + 1e-9:
                return None
        try:
            path = dubins.shortest_path(start, goal, self.turning_radius_m, self.speed_m_s)
        except ValueError:
            return None
        dur = path.duration
        if exact and dur > lim + 1e-12:
            return None
        if truncate and dur > lim:
            path = path.truncated(lim * self.speed_m_s)
            terminal = False
        if not path.duration > 1e-9:
            return None
        return build_dubins_segment(start, goal, self.turning_radius_m, self.speed_m_s, self.dt_s,
                                    terminal_sample=self.goal_sample if terminal else None, path=path)

    def duration_lower_bounds(self, starts: np.ndarray, goal: np.ndarray) -> np.ndarray:
        st = np.asarray(starts, dtype=float)
        return np.hypot(goal[0] - st[:, 0], goal[1] - st[:, 1]) / self.speed_m_s

    def duration_lower_bounds_from(self, start: np.ndarray, goals: np.ndarray) -> np.ndarray:
        gs = np.asarray(goals, dtype=float)
        return np.hypot(gs[:, 0] - start[0], gs[:, 1] - start[1]) / self.speed_m_s

    def duration_lower_bound(self, start: np.ndarray, goal: np.ndarray) -> float:
        """Euclidean distance / v_magn, s: a Dubins path is never shorter than the straight line."""
        return float(math.hypot(goal[0] - start[0], goal[1] - start[1]) / self.speed_m_s)

    # ------------------------------------------------------------------ checks
    def plain_check(self, desired: DesiredTrajectory):
        """Vanilla check of the desired poses (no tubes, no inputs) against obstacles and bounds."""
        return self.checker.check_states(desired_poses(desired.samples))
