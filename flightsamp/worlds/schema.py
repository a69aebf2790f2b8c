"""Mission schema: the frozen dataclasses of a loaded mission (format ``flightsamp-mission``, version 1).

:class:`Mission` and its parts (:class:`World`, :class:`Robot`, :class:`Perch`, :class:`Ring`, :class:`Waypoint`,
:class:`InputLimits`, :class:`SteeringSpec`, :class:`PlannerDefaults`) are what
:func:`flightsamp.worlds.mission.load_mission` returns; the file format is documented in ``README_mission.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flightsamp.dynamics.params import DiffDriveParams, QuadrotorParams, UncertainParameters
from flightsamp.layout import Layout
from flightsamp.systems import System, get_system
from flightsamp.worlds.geometry import Box, Shape


@dataclass(frozen=True)
class World:
    """Planning bounds and obstacles (primitives, world ENU).

    Attributes
    ----------
    bounds_min_m, bounds_max_m : ndarray, shape (d,)
        Bounds of the robot reference point O_B, m (d = 3 for the quadrotor, 2 for the differential drive).
    obstacles : tuple of Shape
        Every obstacle as a primitive; names are unique (composites are named ``window/left`` …).
    """

    bounds_min_m: np.ndarray
    bounds_max_m: np.ndarray
    obstacles: tuple[Shape, ...] = ()

    @property
    def obstacle_names(self) -> tuple[str, ...]:
        return tuple(o.name for o in self.obstacles)

    def inside(self, pos) -> np.ndarray:
        """Whether positions (…, d) lie within the bounds."""
        p = np.asarray(pos, dtype=float)[..., : len(self.bounds_min_m)]
        return np.all((p >= self.bounds_min_m) & (p <= self.bounds_max_m), axis=-1)


@dataclass(frozen=True)
class Perch:
    """A rigid rod fixed to the quadrotor body (thesis §6.3.2; camp-flights README §6.3).

    Attributes
    ----------
    length_m : float
        Length in the body x-y plane from O_B, m.
    angle_rad : float
        Angle from body +x towards body +y, rad.
    tip_z_m : float
        Height of the tip in the body frame, m (negative: below O_B).
    collides : bool
        Whether the rod is part of the robot's collision shape.
    rod_width_m : float
        Square cross-section of the rod's collision box, m.
    """

    length_m: float = 0.5
    angle_rad: float = math.pi / 4
    tip_z_m: float = -0.0875
    collides: bool = True
    rod_width_m: float = 0.01

    @property
    def tip_body_m(self) -> np.ndarray:
        """The tip in the body frame (FLU), m, shape (3,)."""
        return np.array([self.length_m * math.cos(self.angle_rad), self.length_m * math.sin(self.angle_rad), self.tip_z_m])

    def rod_box(self) -> Box:
        """Collision box of the rod, from O_B (at the tip's height) to the tip, body frame."""
        tip = self.tip_body_m
        mid = 0.5 * np.array([tip[0], tip[1], 0.0])
        mid[2] = tip[2]
        return Box("perch", tuple(mid.tolist()), (self.length_m, self.rod_width_m, self.rod_width_m), (0.0, 0.0, self.angle_rad))


@dataclass(frozen=True)
class Robot:
    """The robot's geometry.

    Attributes
    ----------
    collision : tuple of Shape
        Convex parts in the body frame (a mesh part is used through its convex hull).
    perch : Perch or None
    """

    collision: tuple[Shape, ...]
    perch: Perch | None = None

    def parts(self) -> tuple[Shape, ...]:
        """Every collision part, the perch rod included when it collides."""
        if self.perch is not None and self.perch.collides:
            return self.collision + (self.perch.rod_box(),)
        return self.collision


@dataclass(frozen=True)
class Ring:
    """A ring to thread with the perch (thesis §6.3.2).

    Attributes
    ----------
    name : str
    center_m : ndarray, shape (3,)
        Ring centre, world ENU, m.
    normal : ndarray, shape (3,)
        Unit axis of the ring (perpendicular to its plane), the direction the perch travels through it.
    inner_radius_m, outer_radius_m, thickness_m : float
        Torus geometry, m (``ring_2cm.obj``: 0.020, 0.034, 0.010).
    mass_kg : tuple of 2 floats
        Range of the ring's mass, kg.
    approach_speed_m_s : float
        Speed of the perch tip along ``normal`` at the ring, m/s.
    collides : bool
        Whether the torus itself is an obstacle (off by default: the perch goes through it).
    support : tuple of Box
        The ring's stand (obstacles), world ENU.
    """

    name: str
    center_m: np.ndarray
    normal: np.ndarray
    inner_radius_m: float
    outer_radius_m: float
    thickness_m: float
    mass_kg: tuple[float, float]
    approach_speed_m_s: float
    collides: bool = False
    support: tuple[Box, ...] = ()

    @property
    def yaw_rad(self) -> float:
        """Heading of the ring axis, rad."""
        return math.atan2(float(self.normal[1]), float(self.normal[0]))

    def torus_box(self) -> Box:
        """The ring as a box obstacle (used only when ``collides``)."""
        d = 2 * self.outer_radius_m
        return Box(f"{self.name}/torus", tuple(self.center_m.tolist()), (self.thickness_m, d, d), (0.0, 0.0, self.yaw_rad))


@dataclass(frozen=True)
class InputLimits:
    """Box input limits u_min ≤ u ≤ u_max (per input; (rad/s)² for rotors, rad/s for wheels)."""

    u_min: np.ndarray
    u_max: np.ndarray
    names: tuple[str, ...]


@dataclass(frozen=True)
class SteeringSpec:
    """Steering method and its limits.

    ``kind`` is ``"kinospline"`` (quadrotor; ``limits[axis] = (v, a, j, s)`` for axes x, y, z, yaw) or
    ``"dubins"`` (differential drive; ``speed_m_s``, ``turning_radius_m``).
    """

    kind: str
    limits: dict[str, tuple[float, float, float, float]] = field(default_factory=dict)
    speed_m_s: float | None = None
    turning_radius_m: float | None = None


@dataclass(frozen=True)
class PlannerDefaults:
    """Defaults a planner front-end may take from the mission (all optional in the file)."""

    algorithm: str = "deep_sarrt_star"
    time_limit_s: float = 120.0
    max_local_length: float = 1.0
    goal_bias: float = 0.05
    cost_convergence: float = 0.05
    fixed_altitude_m: float | None = None
    seed: int = 0
    options: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Waypoint:
    """One desired state of ``list_d``.

    Attributes
    ----------
    label : str
        ``"start"``, ``"goal"``, ``"list_d[2]"`` or the ring's name.
    q_d : ndarray
        Desired state in ``Mission.desired_layout`` (QUADROTOR_DESIRED or DIFF_DRIVE_DESIRED).
    heading_rad : float
        Yaw (quadrotor, equal to q_d's yaw) or heading θ (differential drive), rad.
    ring : str or None
        Name of the ring this state threads.
    """

    label: str
    q_d: np.ndarray
    heading_rad: float
    ring: str | None = None


@dataclass(frozen=True)
class Mission:
    """A loaded, validated mission. See ``README_mission.md`` for the file format."""

    name: str
    description: str
    version: int
    system: str
    source: str
    dt_s: float
    world: World
    robot: Robot
    rings: tuple[Ring, ...]
    params: QuadrotorParams | DiffDriveParams
    uncertainty: UncertainParameters
    gains: dict[str, np.ndarray]
    input_limits: InputLimits
    steering: SteeringSpec
    planner: PlannerDefaults
    list_d: tuple[Waypoint, ...]

    @property
    def start(self) -> Waypoint:
        return self.list_d[0]

    @property
    def goal(self) -> Waypoint:
        return self.list_d[-1]

    @property
    def system_info(self) -> System:
        """The registered :class:`~flightsamp.systems.base.System` of ``system``."""
        return get_system(self.system)

    @property
    def state_layout(self) -> Layout:
        return self.system_info.state_layout

    @property
    def desired_layout(self) -> Layout:
        return self.system_info.desired_layout

    def ring(self, name: str) -> Ring:
        for r in self.rings:
            if r.name == name:
                return r
        raise KeyError(f"mission {self.name} has no ring {name!r}; rings: {[r.name for r in self.rings]}")

    def controller_gains(self):
        """The gains as the controller's dataclass (``LeeGains`` or ``DFLGains``)."""
        return self.system_info.gains_from_arrays(self.gains)

    def obstacles_with_rings(self) -> tuple[Shape, ...]:
        """World obstacles, ring stands, and ring tori that collide."""
        out = list(self.world.obstacles)
        for r in self.rings:
            out.extend(r.support)
            if r.collides:
                out.append(r.torus_box())
        return tuple(out)


def waypoint_pose(m: Mission, w: Waypoint) -> tuple[np.ndarray, np.ndarray]:
    """Position (3,) and attitude quaternion (qw, qx, qy, qz) of the robot at a desired state.

    The quadrotor's attitude is the one that produces the desired acceleration with the desired yaw
    (:func:`flightsamp.control.lee.desired_rotation`); the differential drive stands on z = 0.
    """
    return m.system_info.pose_of_desired(w.q_d, w.heading_rad, m.params)
