"""The arena frame (mission files, plans, logs) against the vehicle's local frame (PX4's LOCAL_NED), and the map between.

Both frames are world frames with z up once the ENU/NED swap of :mod:`flightsamp.bridge.frames` is made at the PX4
boundary; here "local" means PX4's local frame with ENU axes (``frames.ned_to_enu`` of LOCAL_POSITION_NED). They
differ by a rotation about z and a translation::

    p_local = R_z(yaw_rad) p_arena + translation_m          (positions, m)
    v_local = R_z(yaw_rad) v_arena                          (velocities, accelerations)
    ψ_local = ψ_arena + yaw_rad                              (yaw about up, rad; yaw rates unchanged)
    q_local = q_z(yaw_rad) ⊗ q_arena                         (attitudes body FLU → world, scalar-first)

``yaw_rad`` is the arena's rotation about z against the local frame's ENU axes (the arena's x axis points along
(cos yaw, sin yaw, 0) of local ENU); ``translation_m`` is the arena origin in local ENU coordinates.

Where the map comes from (:attr:`ArenaAlignment.source`):

- ``"mocap"``: the mocap pose is forwarded to the vehicle as vision and fused by EKF2 (no GPS): the local frame is
  the mocap frame, which is the arena (the identity here, the ENU/NED swap aside);
- ``"vehicle-at"``: the user says where the vehicle stands in the arena (``fly --vehicle-at X,Y,Z[,YAW]``) and the
  map is chosen so that the vehicle's position estimate at that moment lands on that point
  (:meth:`ArenaAlignment.from_vehicle_at`). PX4's local origin is where EKF2 initialised, not where the vehicle
  stands (PX4 v1.15.4 SITL reported z = +0.98 m and +2.12 m NED on the ground: ``shared/FIELD_NOTES.md``); the map
  absorbs that;
- ``"identity"``: neither (the local frame is taken to be the arena).

Plain floats throughout: the bridge maps every state sample (250 Hz in attitude mode) and every setpoint.

>>> a = ArenaAlignment.from_vehicle_at((-2.0, -1.0, 0.0), 0.0, (0.1, -0.2, -2.12))
>>> [round(c, 6) for c in a.to_local((-2.0, -1.0, 0.0))]
[0.1, -0.2, -2.12]
>>> [round(c, 6) for c in a.to_arena(a.to_local((1.0, 2.0, 3.0)))]
[1.0, 2.0, 3.0]
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

SOURCES = ("identity", "mocap", "vehicle-at")


def _vec3(v, what: str) -> tuple:
    t = tuple(float(c) for c in v)
    if len(t) != 3 or not all(math.isfinite(c) for c in t):
        raise ValueError(f"{what} must be 3 finite numbers, got {list(v)}")
    return t


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class ArenaAlignment:
    """The rigid map arena ENU → vehicle local ENU (see the module docstring): ``yaw_rad`` (rad, about z) and
    ``translation_m`` (m, the arena origin in local ENU). ``source``: where it came from (:data:`SOURCES`).
    Non-finite values are refused (``ValueError``): a NaN here would reach every setpoint."""

    yaw_rad: float = 0.0
    translation_m: tuple = (0.0, 0.0, 0.0)
    source: str = "identity"
    _cs: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        yaw = float(self.yaw_rad)
        if not math.isfinite(yaw):
            raise ValueError(f"arena yaw must be finite, got {self.yaw_rad}")
        if self.source not in SOURCES:
            raise ValueError(f"alignment source must be one of {SOURCES}, got {self.source!r}")
        object.__setattr__(self, "yaw_rad", yaw)
        object.__setattr__(self, "translation_m", _vec3(self.translation_m, "arena translation"))
        object.__setattr__(self, "_cs", (math.cos(yaw), math.sin(yaw)))

    # ------------------------------------------------------------------ construction
    @classmethod
    def identity(cls, source: str = "identity") -> ArenaAlignment:
        """The local frame is the arena (``source`` "mocap": EKF2 fuses the mocap pose as vision)."""
        return cls(0.0, (0.0, 0.0, 0.0), source)

    @classmethod
    def from_vehicle_at(cls, vehicle_at_arena_m, yaw_rad: float, estimate_local_enu_m) -> ArenaAlignment:
        """The map under which the vehicle's position estimate ``estimate_local_enu_m`` (local ENU, m) is the arena
        point ``vehicle_at_arena_m`` (ENU, m), the arena rotated by ``yaw_rad`` about z against the local axes:
        translation = p_local − R_z(yaw) p_arena."""
        at = _vec3(vehicle_at_arena_m, "--vehicle-at position")
        est = _vec3(estimate_local_enu_m, "the vehicle's position estimate")
        if not math.isfinite(float(yaw_rad)):
            raise ValueError(f"--vehicle-at yaw must be finite, got {yaw_rad}")
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        t = (est[0] - (c * at[0] - s * at[1]), est[1] - (s * at[0] + c * at[1]), est[2] - at[2])
        return cls(float(yaw_rad), t, "vehicle-at")

    @property
    def is_identity(self) -> bool:
        return self.yaw_rad == 0.0 and self.translation_m == (0.0, 0.0, 0.0)

    # ------------------------------------------------------------------ vectors
    def vec_to_local(self, v) -> tuple:
        """A free vector (velocity m/s, acceleration m/s²) arena ENU → local ENU (rotation only)."""
        c, s = self._cs
        x, y, z = float(v[0]), float(v[1]), float(v[2])
        return (c * x - s * y, s * x + c * y, z)

    def vec_to_arena(self, v) -> tuple:
        """A free vector local ENU → arena ENU."""
        c, s = self._cs
        x, y, z = float(v[0]), float(v[1]), float(v[2])
        return (c * x + s * y, -s * x + c * y, z)

    def to_local(self, p) -> tuple:
        """A position (m) arena ENU → local ENU."""
        x, y, z = self.vec_to_local(p)
        t = self.translation_m
        return (x + t[0], y + t[1], z + t[2])

    def to_arena(self, p) -> tuple:
        """A position (m) local ENU → arena ENU."""
        t = self.translation_m
        return self.vec_to_arena((float(p[0]) - t[0], float(p[1]) - t[1], float(p[2]) - t[2]))

    # ------------------------------------------------------------------ attitudes
    def yaw_to_local(self, yaw_rad: float) -> float:
        """Yaw about up (rad, from the x axis) arena → local, wrapped to [−π, π)."""
        return _wrap(float(yaw_rad) + self.yaw_rad)

    def yaw_to_arena(self, yaw_rad: float) -> float:
        return _wrap(float(yaw_rad) - self.yaw_rad)

    def _rotate_quat(self, q, sign: float) -> tuple:
        """q_z(sign · yaw) ⊗ q, scalar-first, normalised, scalar ≥ 0."""
        h = 0.5 * sign * self.yaw_rad
        cw, sz = math.cos(h), math.sin(h)
        w, x, y, z = float(q[0]), float(q[1]), float(q[2]), float(q[3])
        r = (cw * w - sz * z, cw * x - sz * y, cw * y + sz * x, cw * z + sz * w)
        n = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2] + r[3] * r[3])
        if not (n > 0.0 and math.isfinite(n)):
            raise ValueError("zero or non-finite quaternion")
        n = -n if r[0] < 0.0 else n
        return (r[0] / n, r[1] / n, r[2] / n, r[3] / n)

    def quat_to_local(self, q) -> tuple:
        """An attitude body FLU → arena ENU as body FLU → local ENU (scalar-first)."""
        return self._rotate_quat(q, 1.0)

    def quat_to_arena(self, q) -> tuple:
        """An attitude body FLU → local ENU as body FLU → arena ENU."""
        return self._rotate_quat(q, -1.0)

    # ------------------------------------------------------------------ setpoints
    def desired_to_local(self, qd) -> tuple:
        """A desired state (11: position m, velocity m/s, acceleration m/s², yaw rad, yaw rate rad/s; arena ENU) in
        local ENU."""
        return (*self.to_local(qd[0:3]), *self.vec_to_local(qd[3:6]), *self.vec_to_local(qd[6:9]),
                self.yaw_to_local(qd[9]), float(qd[10]))

    def position_target(self, sp):
        """A validated :class:`~flightsamp.bridge.setpoints.PositionTarget` (checked against the geofence and the
        limits in the arena frame) with its NED fields in the vehicle's local frame; ``desired_enu`` stays the arena
        desired state it came from. The identity returns ``sp`` itself."""
        if self.is_identity:
            return sp
        import numpy as np

        from flightsamp.bridge import frames

        d = self.desired_to_local(sp.desired_enu)
        return replace(sp, pos_ned=np.array((d[1], d[0], -d[2])), vel_ned=np.array((d[4], d[3], -d[5])),
                       acc_ned=np.array((d[7], d[6], -d[8])), yaw_ned=frames.yaw_enu_to_ned(d[9]))

    # ------------------------------------------------------------------ records
    def to_dict(self) -> dict:
        """What the log records (metadata ``arena_alignment``): the map arena ENU → local ENU."""
        return {"source": self.source, "yaw_rad": self.yaw_rad, "translation_m": list(self.translation_m),
                "frames": "p_local_enu = Rz(yaw_rad) p_arena_enu + translation_m; local NED = (y, x, -z) of local ENU"}

    def transform_message(self, t_ns: int):
        """A ``foxglove.FrameTransform`` parent ``local_enu`` → child ``arena``: the arena's pose in the vehicle's local
        frame (ENU axes), i.e. the map arena → local (p_local = R p_arena + t)."""
        from flightsamp.logs.mcap_writer import transform_message

        h = 0.5 * self.yaw_rad
        return transform_message(t_ns, self.translation_m, (math.cos(h), 0.0, 0.0, math.sin(h)), parent="local_enu", child="arena")
