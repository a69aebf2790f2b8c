"""PX4 telemetry → flightsamp's frames: the MAVLink messages the bridge reads, validated and converted to ENU/FLU.

One parser for every bridge loop (``fly``, ``replay``): each function takes a pymavlink message and returns the
converted values, or raises :class:`TelemetryError` (a ``ValueError``) with a one-line reason for a message that must not reach the controller
(non-finite values, a quaternion far from unit norm, an unexpected frame). The caller decides what a rejected message
costs (``fly`` counts it as ``telemetry_rejected``). Each result carries the vehicle's own stamp (``time_s``, seconds
since its boot: ``time_boot_ms`` or ``time_usec``) so the bridge can judge a sample at the time it was measured.

Frames: PX4 sends LOCAL_NED positions/velocities and FRD body rates with a quaternion body FRD → NED; flightsamp keeps
world ENU and body FLU (:mod:`flightsamp.bridge.frames`). With ``align`` (an
:class:`~flightsamp.bridge.arena.ArenaAlignment`) the world frame returned is the arena's (positions, velocities and
attitudes mapped local → arena, body rates unchanged); without it, the vehicle's local frame with ENU axes.
The conversions run on plain floats: in attitude mode the bridge reads ODOMETRY at the outer loop's rate (250 Hz),
and numpy's fixed per-call overhead on 3- and 4-vectors would dominate each message (``tools/bench/bridge.py``
prints the CPU time per ODOMETRY message).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from flightsamp.bridge import frames, px4
from flightsamp.dynamics.quadrotor import rotation_matrix


class TelemetryError(ValueError):
    """A parsed message whose values must not reach the controller (one-line reason)."""


class LocalPosition(NamedTuple):
    pos_enu: np.ndarray  #: (3,) m, world ENU
    vel_enu: np.ndarray  #: (3,) m/s, world ENU
    time_s: float  #: vehicle time since boot, s


class Attitude(NamedTuple):
    quat_enu: np.ndarray  #: (4,) scalar-first, body FLU → world ENU, unit norm
    omega_flu: np.ndarray  #: (3,) rad/s, body FLU
    time_s: float


class Odometry(NamedTuple):
    pos_enu: np.ndarray
    vel_enu: np.ndarray
    quat_enu: np.ndarray
    omega_flu: np.ndarray
    time_s: float


def is_autopilot_heartbeat(m) -> bool:
    """A HEARTBEAT from a PX4 autopilot component (component 1, autopilot PX4)."""
    return m.get_srcComponent() == 1 and m.autopilot == px4.MAV_AUTOPILOT_PX4


def _finite(*vals) -> bool:
    return all(math.isfinite(v) for v in vals)


def _attitude_enu(w, x, y, z, what: str) -> tuple:
    """A PX4 quaternion body FRD → NED as body FLU → ENU (unit, scalar ≥ 0); near-unit norm required."""
    n2 = w * w + x * x + y * y + z * z
    if not (_finite(w, x, y, z) and 0.25 < n2 < 2.25):
        raise TelemetryError(f"non-finite {what} or not a unit quaternion")
    return frames.quat_frame_swap(w, x, y, z)


def local_position(m, align=None) -> LocalPosition:
    """LOCAL_POSITION_NED (32) → position and velocity in world ENU (the arena's with ``align``)."""
    x, y, z, vx, vy, vz = float(m.x), float(m.y), float(m.z), float(m.vx), float(m.vy), float(m.vz)
    if not _finite(x, y, z, vx, vy, vz):
        raise TelemetryError("non-finite position or velocity")
    p, v = (y, x, -z), (vy, vx, -vz)
    if align is not None and not align.is_identity:
        p, v = align.to_arena(p), align.vec_to_arena(v)
    return LocalPosition(np.array(p), np.array(v), m.time_boot_ms * 1e-3)


def attitude_quaternion(m, align=None) -> Attitude:
    """ATTITUDE_QUATERNION (31) → attitude body FLU → ENU (the arena's with ``align``) and body rates FLU."""
    p, q, r = float(m.rollspeed), float(m.pitchspeed), float(m.yawspeed)
    if not _finite(p, q, r):
        raise TelemetryError("non-finite attitude or not a unit quaternion")
    quat = _attitude_enu(float(m.q1), float(m.q2), float(m.q3), float(m.q4), "attitude")
    if align is not None and align.yaw_rad != 0.0:
        quat = align.quat_to_arena(quat)
    return Attitude(np.array(quat), np.array((p, -q, -r)), m.time_boot_ms * 1e-3)


def odometry(m, align=None) -> Odometry:
    """ODOMETRY (331), frame LOCAL_NED → the full state in ENU/FLU (world: the arena's with ``align``); the velocity in
    the child frame (body FRD, PX4's default, or LOCAL_NED)."""
    x, y, z, vx, vy, vz = float(m.x), float(m.y), float(m.z), float(m.vx), float(m.vy), float(m.vz)
    p, q, r = float(m.rollspeed), float(m.pitchspeed), float(m.yawspeed)
    if not _finite(x, y, z, vx, vy, vz, p, q, r):
        raise TelemetryError("non-finite odometry or not a unit quaternion")
    qw, qx, qy, qz = (float(c) for c in m.q)
    quat = _attitude_enu(qw, qx, qy, qz, "odometry")
    if m.frame_id != px4.MAV_FRAME_LOCAL_NED:
        raise TelemetryError(f"odometry frame {m.frame_id} (expected LOCAL_NED)")
    if m.child_frame_id != px4.MAV_FRAME_LOCAL_NED:  # body FRD → NED (else already in the world frame)
        R = rotation_matrix((qw, qx, qy, qz))
        vx, vy, vz = (R[i][0] * vx + R[i][1] * vy + R[i][2] * vz for i in range(3))
    pos, vel = (y, x, -z), (vy, vx, -vz)
    if align is not None and not align.is_identity:
        pos, vel = align.to_arena(pos), align.vec_to_arena(vel)
        if align.yaw_rad != 0.0:
            quat = align.quat_to_arena(quat)
    return Odometry(np.array(pos), np.array(vel), np.array(quat), np.array((p, -q, -r)), m.time_usec * 1e-6)
