"""PX4 telemetry → flightsamp's frames: the MAVLink messages the bridge reads, validated and converted to ENU/FLU.

One parser for every bridge loop (``fly``, ``replay``): each function takes a pymavlink message and returns the
converted values, or raises ``ValueError`` with a one-line reason for a message that must not reach the controller
(non-finite values, a quaternion far from unit norm, an unexpected frame). The caller decides what a rejected message
costs (``fly`` counts it as ``telemetry_rejected``).

Frames: PX4 sends LOCAL_NED positions/velocities and FRD body rates with a quaternion body FRD → NED; flightsamp keeps
world ENU and body FLU (:mod:`flightsamp.bridge.frames`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from flightsamp.bridge import frames, px4


class LocalPosition(NamedTuple):
    pos_enu: np.ndarray  #: (3,) m, world ENU
    vel_enu: np.ndarray  #: (3,) m/s, world ENU


class Attitude(NamedTuple):
    quat_enu: np.ndarray  #: (4,) scalar-first, body FLU → world ENU, unit norm
    omega_flu: np.ndarray  #: (3,) rad/s, body FLU


class Odometry(NamedTuple):
    pos_enu: np.ndarray
    vel_enu: np.ndarray
    quat_enu: np.ndarray
    omega_flu: np.ndarray


def is_autopilot_heartbeat(m) -> bool:
    """A HEARTBEAT from a PX4 autopilot component (component 1, autopilot PX4)."""
    return m.get_srcComponent() == 1 and m.autopilot == px4.MAV_AUTOPILOT_PX4


def _unit_quaternion(q_ned: np.ndarray, what: str) -> np.ndarray:
    n = float(np.linalg.norm(q_ned))
    if not (np.all(np.isfinite(q_ned)) and 0.5 < n < 1.5):
        raise ValueError(f"non-finite {what} or not a unit quaternion")
    return q_ned / n


def local_position(m) -> LocalPosition:
    """LOCAL_POSITION_NED (32) → position and velocity in world ENU."""
    pos, vel = np.array([m.x, m.y, m.z], dtype=float), np.array([m.vx, m.vy, m.vz], dtype=float)
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(vel))):
        raise ValueError("non-finite position or velocity")
    return LocalPosition(frames.ned_to_enu(pos), frames.ned_to_enu(vel))


def attitude_quaternion(m) -> Attitude:
    """ATTITUDE_QUATERNION (31) → attitude body FLU → ENU and body rates FLU."""
    w = np.array([m.rollspeed, m.pitchspeed, m.yawspeed], dtype=float)
    if not np.all(np.isfinite(w)):
        raise ValueError("non-finite attitude or not a unit quaternion")
    q_ned = _unit_quaternion(np.array([m.q1, m.q2, m.q3, m.q4], dtype=float), "attitude")
    return Attitude(frames.quat_ned_frd_to_enu_flu(q_ned), frames.frd_to_flu(w))


def odometry(m) -> Odometry:
    """ODOMETRY (331), frame LOCAL_NED → the full state in ENU/FLU; the velocity in the child frame (body FRD, PX4's
    default, or LOCAL_NED)."""
    from flightsamp.dynamics.quadrotor import rotation_matrix

    vals = np.array([m.x, m.y, m.z, m.vx, m.vy, m.vz, m.rollspeed, m.pitchspeed, m.yawspeed], dtype=float)
    if not np.all(np.isfinite(vals)):
        raise ValueError("non-finite odometry or not a unit quaternion")
    q_ned = _unit_quaternion(np.array(m.q, dtype=float), "odometry")
    if m.frame_id != px4.MAV_FRAME_LOCAL_NED:
        raise ValueError(f"odometry frame {m.frame_id} (expected LOCAL_NED)")
    if m.child_frame_id == px4.MAV_FRAME_LOCAL_NED:  # velocity already in the world frame
        vel_enu = frames.ned_to_enu(vals[3:6])
    else:  # body FRD → NED → ENU
        vel_enu = frames.ned_to_enu(np.array(rotation_matrix(tuple(q_ned))) @ vals[3:6])
    return Odometry(frames.ned_to_enu(vals[0:3]), vel_enu, frames.quat_ned_frd_to_enu_flu(q_ned),
                    frames.frd_to_flu(vals[6:9]))
