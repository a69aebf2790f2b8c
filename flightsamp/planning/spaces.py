"""State spaces of the planners' trees (OMPL's split: a state space, its steering, a validity checker, the problem).

A :class:`StateSpace` says what a tree state of a robot is and how the planners handle one: the state of a mission's
start/goal, the desired sample of a state, sampling, projection, the nearest-neighbour embedding, the goal test and the
states the plain check looks at. Its :class:`~flightsamp.steering.base.Steering` connects two states; the
:class:`~flightsamp.planning.base.Problem` binds both to a mission. Every System names its space
(:attr:`~flightsamp.systems.base.System.state_space_factory`).

The methods take the problem they serve, whose attributes (bounds, sampled speed, planar altitude, …) they read at each
call, so that a problem's attributes stay the one place these settings live.

* :class:`KinosplineSpace` (quadrotor): states (4, 3), rows x, y, z, ψ and columns (value, rate, acceleration), world ENU,
  SI units; planar problems keep every state at ``planar_altitude_m`` with zero vertical rates.
* :class:`PoseSpace` (differential drive, Dubins steering): poses (x, y, θ), shape (3,), world ENU plane, m and rad.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np

from flightsamp.dynamics.params import GRAVITY_M_S2
from flightsamp.layout import DIFF_DRIVE_DESIRED, QUADROTOR_DESIRED, QUADROTOR_STATE, Layout
from flightsamp.steering import kinospline

_DL = QUADROTOR_DESIRED
_SL = QUADROTOR_STATE
_DD = DIFF_DRIVE_DESIRED


# ---------------------------------------------------------------------------------------- quadrotor states
def desired_to_state(q_d: np.ndarray) -> np.ndarray:
    """Kinospline state (4, 3) of a desired sample in QUADROTOR_DESIRED (yaw acceleration 0)."""
    q = np.asarray(q_d, dtype=float)
    s = np.zeros((4, 3))
    s[:3, 0] = q[_DL["pos"]]
    s[:3, 1] = q[_DL["vel"]]
    s[:3, 2] = q[_DL["acc"]]
    s[3, 0] = q[_DL["yaw"]][0]
    s[3, 1] = q[_DL["yaw_rate"]][0]
    return s


def state_to_desired(s: np.ndarray) -> np.ndarray:
    """Desired sample (QUADROTOR_DESIRED) of a kinospline state (4, 3)."""
    q = np.zeros(_DL.size)
    q[_DL["pos"]] = s[:3, 0]
    q[_DL["vel"]] = s[:3, 1]
    q[_DL["acc"]] = s[:3, 2]
    q[_DL["yaw"]] = s[3, 0]
    q[_DL["yaw_rate"]] = s[3, 1]
    return q


def flat_states(samples: np.ndarray, g: float = GRAVITY_M_S2) -> np.ndarray:
    """Quadrotor states (N, 13) on desired samples by differential flatness (thrust along a_d + g e₃, yaw ψ_d,
    zero angular velocity): what a vanilla planner collision-checks, as the thesis's planners check the
    desired trajectory. Vectorised version of ``flightsamp.systems.quadrotor.quadrotor_state_from_desired``, with its
    sign of the quaternion (qw ≥ 0)."""
    x = np.asarray(samples)
    n = len(x)
    thrust = x[:, _DL["acc"]].copy()
    thrust[:, 2] += g
    b3 = thrust / np.linalg.norm(thrust, axis=1, keepdims=True)
    yaw = x[:, _DL["yaw"]][:, 0]
    c = np.stack([np.cos(yaw), np.sin(yaw), np.zeros(n)], axis=1)
    b2 = np.cross(b3, c)
    b2 /= np.linalg.norm(b2, axis=1, keepdims=True)
    b1 = np.cross(b2, b3)
    # quaternion (scalar first) from R = [b1 b2 b3], Shepperd's method on the trace branch with fallbacks
    R = np.stack([b1, b2, b3], axis=2)
    q = _quat_from_matrices(R)
    out = np.zeros((n, _SL.size))
    out[:, _SL["pos"]] = x[:, _DL["pos"]]
    out[:, _SL["vel"]] = x[:, _DL["vel"]]
    out[:, _SL["quat"]] = q
    return out


def _quat_from_matrices(R: np.ndarray) -> np.ndarray:
    """Scalar-first unit quaternions (N, 4), qw ≥ 0, of rotation matrices (N, 3, 3) (body → world; scipy): the batch
    of :func:`flightsamp.dynamics.quadrotor.quaternion_from_matrix`."""
    from scipy.spatial.transform import Rotation

    xyzw = Rotation.from_matrix(R).as_quat()
    q = np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)
    q[q[:, 0] < 0] *= -1.0
    return q


# ------------------------------------------------------------------------------------------ poses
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


# ------------------------------------------------------------------------------------------ spaces
class StateSpace(ABC):
    """The tree states of one robot (see the module docstring). ``problem`` is the
    :class:`~flightsamp.planning.base.Problem` the space serves."""

    #: Dimension of the nearest-neighbour embedding (:meth:`embed`).
    n_embedding: int
    #: Layout of :meth:`desired_of_state`'s samples.
    desired_layout: Layout
    #: Number of position coordinates of a state, m (what :meth:`moved` offsets).
    n_position: int

    @abstractmethod
    def state_of_waypoint(self, waypoint) -> np.ndarray:
        """The tree state of a mission's start/goal (a ``Waypoint``: q_d in the system's desired layout, heading)."""

    @abstractmethod
    def bounds(self, mission) -> tuple[np.ndarray, np.ndarray]:
        """(min, max) of the sampled positions, m: the world bounds in the robot's dimensions."""

    def planar_altitude(self, mission) -> float | None:
        """The altitude every state keeps, m (None: states move in every dimension of the space)."""
        return None

    @abstractmethod
    def desired_of_state(self, problem, s: np.ndarray) -> np.ndarray:
        """The desired sample (``desired_layout``) of a tree state: the goal sample, the root's first sample."""

    @abstractmethod
    def state_dimension(self, problem) -> int:
        """Dimension d of the sampled space (the planners' radius laws)."""

    @abstractmethod
    def embed(self, problem, s: np.ndarray) -> np.ndarray:
        """Nearest-neighbour coordinates (n_embedding,) of a state."""

    @abstractmethod
    def is_goal(self, problem, s: np.ndarray, tol: float) -> bool:
        """Whether ``s`` is the problem's goal (within ``tol`` per coordinate)."""

    @abstractmethod
    def sample_state(self, problem, rng: np.random.Generator) -> np.ndarray:
        """A random state of the problem's sampling space."""

    @abstractmethod
    def sample_near(self, problem, rng: np.random.Generator, center: np.ndarray, radius_m: float) -> np.ndarray:
        """A random state whose position is uniform in the ball of ``radius_m`` around ``center``'s, clipped to the
        bounds (SST's Sample(q, d_max))."""

    def project(self, problem, s: np.ndarray) -> np.ndarray:
        """``s`` moved onto the space's constraints (in place), returned."""
        return s

    @abstractmethod
    def moved(self, problem, s: np.ndarray, d_m: np.ndarray) -> np.ndarray:
        """A new state: ``s`` with its position moved by ``d_m`` (n_position,) m, the rest of it kept, then
        :meth:`project`-ed."""

    def steer_goal(self, problem, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """The goal handed to the steering from ``start`` (a new array)."""
        return problem.steering.steering_goal(start, goal)

    def rest_state(self, s: np.ndarray) -> np.ndarray | None:
        """The state at rest where ``s`` is (a new array), from which a learned tube's hidden state is warmed up to
        ``s``; None when ``s`` is at rest or the space has no rest state (a pose: the robot always drives)."""
        return None

    @abstractmethod
    def checked_states(self, problem, samples: np.ndarray) -> np.ndarray:
        """The states the plain check tests for desired samples (N, desired_layout.size)."""


class KinosplineSpace(StateSpace):
    """Quadrotor kinospline states (4, 3): positions uniform in the bounds, velocities uniform in
    ±``problem.sample_speed_m_s`` per axis, zero accelerations, the start's yaw; the embedding [x, τ v] with
    τ = ``problem.nn_velocity_weight_s``; planar problems keep ``problem.planar_altitude_m``."""

    n_embedding = 6
    desired_layout = _DL
    n_position = 3

    def state_of_waypoint(self, waypoint) -> np.ndarray:
        return desired_to_state(waypoint.q_d)

    def bounds(self, mission) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(mission.world.bounds_min_m, dtype=float), np.asarray(mission.world.bounds_max_m, dtype=float)

    def planar_altitude(self, mission) -> float | None:
        return mission.planner.fixed_altitude_m

    def desired_of_state(self, problem, s: np.ndarray) -> np.ndarray:
        return state_to_desired(s)

    def state_dimension(self, problem) -> int:
        """Positions and velocities; 4 when planar."""
        return 4 if problem.planar_altitude_m is not None else 6

    def embed(self, problem, s: np.ndarray) -> np.ndarray:
        """[x, y, z, τ v_x, τ v_y, τ v_z]."""
        return np.concatenate([s[:3, 0], problem.nn_velocity_weight_s * s[:3, 1]])

    def is_goal(self, problem, s: np.ndarray, tol: float) -> bool:
        return bool(np.max(np.abs(s[:3] - problem.goal[:3])) < tol)

    def sample_state(self, problem, rng: np.random.Generator) -> np.ndarray:
        s = np.zeros((4, 3))
        s[:3, 0] = rng.uniform(problem.bounds_min, problem.bounds_max)
        s[:3, 1] = rng.uniform(-problem.sample_speed_m_s, problem.sample_speed_m_s, 3)
        s[3, 0] = problem.start[3, 0]
        return self.project(problem, s)

    def sample_near(self, problem, rng: np.random.Generator, center: np.ndarray, radius_m: float) -> np.ndarray:
        s = self.sample_state(problem, rng)
        d = rng.standard_normal(3)
        d *= radius_m * rng.random() ** (1 / 3) / max(np.linalg.norm(d), 1e-12)
        s[:3, 0] = np.clip(center[:3, 0] + d, problem.bounds_min, problem.bounds_max)
        return self.project(problem, s)

    def project(self, problem, s: np.ndarray) -> np.ndarray:
        """The planar altitude with zero vertical rates (planar problems)."""
        if problem.planar_altitude_m is not None:
            s[2] = (problem.planar_altitude_m, 0.0, 0.0)
        return s

    def moved(self, problem, s: np.ndarray, d_m: np.ndarray) -> np.ndarray:
        """x, y, z moved by ``d_m`` (3,) m; rates, accelerations and yaw kept; the planar altitude restored."""
        out = s.copy()
        out[:3, 0] += d_m
        return self.project(problem, out)

    def steer_goal(self, problem, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Yaw moved by 2π k next to the start's, the problem's planar altitude (not the start's) kept."""
        g = np.array(goal, dtype=float)
        g[3, 0] = start[3, 0] + float(kinospline.wrap_angle(g[3, 0] - start[3, 0]))
        return self.project(problem, g)

    def rest_state(self, s: np.ndarray) -> np.ndarray | None:
        """``s`` with zero rates and accelerations; None when they are all zero (|·| ≤ 1e-12)."""
        if not np.any(np.abs(s[:, 1:]) > 1e-12):
            return None
        rest = np.array(s, dtype=float)
        rest[:, 1:] = 0.0
        return rest

    def checked_states(self, problem, samples: np.ndarray) -> np.ndarray:
        """Flat quadrotor states (:func:`flat_states` with the mission's g)."""
        return flat_states(samples, problem.mission.params.g)


class PoseSpace(StateSpace):
    """Differential-drive poses (x, y, θ) for Dubins steering (thesis §3.2.1, §4.1.5.1): positions uniform in the
    bounds, headings uniform in [−π, π); the embedding [x, y, ρ cos θ, ρ sin θ] (headings one turning radius apart
    weigh like 1 m·rad·ρ); a pose's desired sample drives forward at v_magn (the DFL controller is singular at rest).
    ρ and v_magn are the problem's steering's."""

    n_embedding = 4
    desired_layout = _DD
    n_position = 2

    def state_of_waypoint(self, waypoint) -> np.ndarray:
        return np.array([waypoint.q_d[_DD["pos"]][0], waypoint.q_d[_DD["pos"]][1], waypoint.heading_rad], dtype=float)

    def bounds(self, mission) -> tuple[np.ndarray, np.ndarray]:
        return (np.asarray(mission.world.bounds_min_m, dtype=float)[:2],
                np.asarray(mission.world.bounds_max_m, dtype=float)[:2])

    def desired_of_state(self, problem, s: np.ndarray) -> np.ndarray:
        return pose_to_desired(s, problem.steering.speed)

    def state_dimension(self, problem) -> int:
        return 3

    def embed(self, problem, s: np.ndarray) -> np.ndarray:
        """[x, y, ρ cos θ, ρ sin θ], m."""
        r = problem.steering.turning_radius
        return np.array([s[0], s[1], r * math.cos(s[2]), r * math.sin(s[2])])

    def is_goal(self, problem, s: np.ndarray, tol: float) -> bool:
        goal = problem.goal
        dth = (s[2] - goal[2] + math.pi) % (2 * math.pi) - math.pi
        return bool(max(abs(s[0] - goal[0]), abs(s[1] - goal[1]), abs(dth)) < tol)

    def sample_state(self, problem, rng: np.random.Generator) -> np.ndarray:
        return np.array([*rng.uniform(problem.bounds_min, problem.bounds_max), rng.uniform(-math.pi, math.pi)])

    def sample_near(self, problem, rng: np.random.Generator, center: np.ndarray, radius_m: float) -> np.ndarray:
        """Position uniform in the disc of ``radius_m`` around ``center``'s (clipped to the bounds), heading uniform."""
        a = rng.uniform(0.0, 2 * math.pi)
        r = radius_m * math.sqrt(rng.random())
        xy = np.clip(center[:2] + r * np.array([math.cos(a), math.sin(a)]), problem.bounds_min, problem.bounds_max)
        return np.array([xy[0], xy[1], rng.uniform(-math.pi, math.pi)])

    def moved(self, problem, s: np.ndarray, d_m: np.ndarray) -> np.ndarray:
        """x, y moved by ``d_m`` (2,) m, heading kept."""
        out = np.array(s, dtype=float)
        out[:2] += d_m
        return self.project(problem, out)

    def checked_states(self, problem, samples: np.ndarray) -> np.ndarray:
        """The desired poses (x, y, atan2(v_y, v_x))."""
        return desired_poses(samples)


__all__ = ["KinosplineSpace", "PoseSpace", "StateSpace", "desired_poses", "desired_to_state", "flat_states",
           "pose_to_desired", "state_to_desired"]
