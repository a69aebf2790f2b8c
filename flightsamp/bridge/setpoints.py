"""Setpoints for PX4 offboard, built in ENU/FLU and converted to NED/FRD, validated before they are sent.

A setpoint that is NaN, infinite or outside the configured limits is never sent: :func:`position_target` and
:func:`attitude_target` raise :class:`SetpointError`, and the bridge then sends its last valid setpoint or a hold
(``tests/bridge`` checks that no NaN leaves the bridge).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightsamp.bridge import frames, px4


class SetpointError(ValueError):
    """A setpoint that must not be sent (non-finite or out of limits)."""


@dataclass(frozen=True)
class SetpointLimits:
    """What a setpoint may ask for.

    Attributes
    ----------
    bounds_min_m, bounds_max_m : (3,) geofence, world ENU, m (None: unbounded).
    margin_m : slack around the geofence, m.
    max_speed_m_s, max_accel_m_s2 : norms, m/s and m/s².
    max_yaw_rate_rad_s : rad/s.
    max_tilt_rad : attitude targets, rad from upright.
    thrust_min, thrust_max : normalised thrust range of attitude targets.
    """

    bounds_min_m: np.ndarray | None = None
    bounds_max_m: np.ndarray | None = None
    margin_m: float = 0.05
    max_speed_m_s: float = 5.0
    max_accel_m_s2: float = 12.0
    max_yaw_rate_rad_s: float = 3.0
    max_tilt_rad: float = math.radians(50.0)
    thrust_min: float = 0.0
    thrust_max: float = 1.0


@dataclass(frozen=True)
class PositionTarget:
    """SET_POSITION_TARGET_LOCAL_NED fields (NED), the ENU desired state it came from, and its type mask."""

    pos_ned: np.ndarray
    vel_ned: np.ndarray
    acc_ned: np.ndarray
    yaw_ned: float
    yaw_rate_ned: float
    type_mask: int
    desired_enu: np.ndarray

    def message(self, mav, time_boot_ms: int, target_system: int = 1, target_component: int = 1):
        from flightsamp.bridge.link import mavlink

        p, v, a = self.pos_ned, self.vel_ned, self.acc_ned
        return mavlink.MAVLink_set_position_target_local_ned_message(
            int(time_boot_ms) & 0xFFFFFFFF, target_system, target_component, px4.MAV_FRAME_LOCAL_NED, self.type_mask,
            float(p[0]), float(p[1]), float(p[2]), float(v[0]), float(v[1]), float(v[2]), float(a[0]), float(a[1]), float(a[2]),
            float(self.yaw_ned), float(self.yaw_rate_ned))


@dataclass(frozen=True)
class AttitudeTarget:
    """SET_ATTITUDE_TARGET fields: quaternion body FRD → NED, body rates FRD, normalised thrust, type mask."""

    quat_ned_frd: np.ndarray
    rates_frd: np.ndarray
    thrust: float
    type_mask: int

    def message(self, mav, time_boot_ms: int, target_system: int = 1, target_component: int = 1):
        from flightsamp.bridge.link import mavlink

        q, w = self.quat_ned_frd, self.rates_frd
        return mavlink.MAVLink_set_attitude_target_message(
            int(time_boot_ms) & 0xFFFFFFFF, target_system, target_component, self.type_mask, [float(x) for x in q],
            float(w[0]), float(w[1]), float(w[2]), float(self.thrust))


def _finite(name: str, v) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if not np.all(np.isfinite(a)):
        raise SetpointError(f"{name} is not finite: {a.tolist()}")
    return a


def position_target(desired_enu, limits: SetpointLimits, *, use_yaw_rate: bool = True) -> PositionTarget:
    """Validated position target of a desired state (11, QUADROTOR_DESIRED, world ENU).

    Position, velocity, acceleration and yaw always; yaw rate when ``use_yaw_rate`` (mask 0x0000, else 0x0800).
    """
    q = np.array(desired_enu, dtype=float)
    if q.shape != (11,):
        raise SetpointError(f"a desired state has 11 entries, got {q.shape}")
    v = q.tolist()   # plain floats from here: this runs at the streaming rate
    if not all(math.isfinite(c) for c in v):
        raise SetpointError(f"desired state is not finite: {v}")
    pos, (vx, vy, vz), (ax, ay, az), yaw, yaw_rate = v[0:3], v[3:6], v[6:9], v[9], v[10]
    lo, hi = limits.bounds_min_m, limits.bounds_max_m
    if lo is not None and any(p < float(b) - limits.margin_m for p, b in zip(pos, lo)):
        raise SetpointError(f"position {pos} below the geofence {np.asarray(lo).tolist()}")
    if hi is not None and any(p > float(b) + limits.margin_m for p, b in zip(pos, hi)):
        raise SetpointError(f"position {pos} above the geofence {np.asarray(hi).tolist()}")
    speed, accel = math.sqrt(vx * vx + vy * vy + vz * vz), math.sqrt(ax * ax + ay * ay + az * az)
    if speed > limits.max_speed_m_s:
        raise SetpointError(f"speed {speed:.3f} m/s above {limits.max_speed_m_s}")
    if accel > limits.max_accel_m_s2:
        raise SetpointError(f"acceleration {accel:.3f} m/s² above {limits.max_accel_m_s2}")
    if abs(yaw_rate) > limits.max_yaw_rate_rad_s:
        raise SetpointError(f"yaw rate {yaw_rate:.3f} rad/s above {limits.max_yaw_rate_rad_s}")
    mask = px4.MASK_ALL if use_yaw_rate else px4.MASK_POS_VEL_ACC_YAW
    return PositionTarget(np.array((pos[1], pos[0], -pos[2])), np.array((vy, vx, -vz)), np.array((ay, ax, -az)),
                          frames.yaw_enu_to_ned(yaw), -yaw_rate, mask, q)


#: type_mask ignore bits of the NED fields of SET_POSITION_TARGET_LOCAL_NED in the order of a desired state's velocity,
#: acceleration, yaw and yaw rate entries (ENU x, y, z are NED y, x, −z).
_ENU_IGNORE_BITS = ((3, px4.IGNORE_VY), (4, px4.IGNORE_VX), (5, px4.IGNORE_VZ), (6, px4.IGNORE_AY), (7, px4.IGNORE_AX),
                    (8, px4.IGNORE_AZ), (9, px4.IGNORE_YAW), (10, px4.IGNORE_YAW_RATE))


def masked_position_target(desired_enu, limits: SetpointLimits) -> PositionTarget:
    """Validated position target of a desired state (11, QUADROTOR_DESIRED, world ENU) whose velocity, acceleration,
    yaw or yaw-rate entries may be NaN: absent, as in PX4's own position-only setpoints (``trajectory_setpoint``).

    Each NaN entry sets its type_mask ignore bit (PX4 reads ``SET_POSITION_TARGET_LOCAL_NED`` fields whose bit is set
    as absent) and is sent as 0.0: no NaN is ever on the wire. The position must be finite (the geofence is checked on
    it); an infinite entry is refused. The limits apply to the entries sent.
    """
    q = np.array(desired_enu, dtype=float)
    if q.shape != (11,):
        raise SetpointError(f"a desired state has 11 entries, got {q.shape}")
    if not np.all(np.isfinite(q[0:3])):
        raise SetpointError(f"position is not finite: {q[0:3].tolist()}")
    mask = 0
    sent = q.copy()
    for i, bit in _ENU_IGNORE_BITS:
        if math.isnan(sent[i]):
            mask |= bit
            sent[i] = 0.0
    t = position_target(sent, limits)   # the one validator: an infinite entry is still there and refused
    return PositionTarget(t.pos_ned, t.vel_ned, t.acc_ned, t.yaw_ned, t.yaw_rate_ned, mask, q)


def hold_target(pos_enu, yaw_enu: float, limits: SetpointLimits) -> PositionTarget:
    """Hold at a position (velocity and acceleration zero), clamped into the geofence."""
    pos = _finite("hold position", pos_enu).copy()
    if limits.bounds_min_m is not None:
        pos = np.maximum(pos, np.asarray(limits.bounds_min_m, float))
    if limits.bounds_max_m is not None:
        pos = np.minimum(pos, np.asarray(limits.bounds_max_m, float))
    q = np.zeros(11)
    q[0:3] = pos
    q[9] = float(yaw_enu) if math.isfinite(yaw_enu) else 0.0
    t = position_target(q, limits, use_yaw_rate=False)
    return PositionTarget(t.pos_ned, t.vel_ned, t.acc_ned, t.yaw_ned, 0.0, px4.MASK_POS_YAW, q)


def attitude_target(quat_enu_flu, thrust: float, limits: SetpointLimits, rates_flu=None) -> AttitudeTarget:
    """Validated attitude target: attitude body FLU → ENU (scalar-first), normalised thrust in [0, 1], optional body
    rates (FLU, rad/s; None: ignored)."""
    # on plain floats: this runs at the outer loop's rate (250 Hz)
    q = np.asarray(quat_enu_flu, dtype=float)
    if q.shape != (4,):
        raise SetpointError(f"attitude must be a (near) unit quaternion, got {q.tolist()}")
    w, x, y, z = q.tolist()
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(n):
        raise SetpointError(f"attitude is not finite: {q.tolist()}")
    if not 0.5 < n < 1.5:
        raise SetpointError(f"attitude must be a (near) unit quaternion, got {q.tolist()}")
    thrust = float(thrust)
    if not math.isfinite(thrust):
        raise SetpointError(f"thrust is not finite: {thrust}")
    if not limits.thrust_min <= thrust <= limits.thrust_max:
        raise SetpointError(f"thrust {thrust:.4f} outside [{limits.thrust_min}, {limits.thrust_max}]")
    # tilt: angle between body z and world z = acos(R[2, 2]), R[2, 2] = 1 − 2 (qx² + qy²) for a unit quaternion
    cos_tilt = 1.0 - 2.0 * (x * x + y * y) / (n * n)
    if cos_tilt < math.cos(limits.max_tilt_rad):
        raise SetpointError(f"tilt {math.degrees(math.acos(max(-1.0, min(1.0, cos_tilt)))):.1f}° above {math.degrees(limits.max_tilt_rad):.1f}°")
    mask = px4.ATT_IGNORE_RATES
    rates = np.zeros(3)
    if rates_flu is not None:
        rates = frames.flu_to_frd(_finite("body rates", rates_flu))
        mask = 0
    return AttitudeTarget(np.array(frames.quat_frame_swap(w, x, y, z)), rates, thrust, mask)
