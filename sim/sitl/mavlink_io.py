"""The SIL vehicle's MAVLink side (a mixin of :class:`~flightsamp.sim.sitl.vehicle.SitlVehicle`): the telemetry messages and
their streams, the simulated mocap datagrams, and the dispatch of incoming messages — parameters, setpoints
(SET_POSITION_TARGET_LOCAL_NED with PX4's type masks, SET_ATTITUDE_TARGET), TIMESYNC, log requests; commands go to
:class:`~flightsamp.sim.sitl.px4_modes.Px4Commander`, vision to :class:`~flightsamp.sim.sitl.estimator.Ekf2Estimator`."""

from __future__ import annotations

import math
import time

import numpy as np
from flightsamp.sim.sitl import params as px4_params
from flightsamp.sim.sitl.estimator import (
    EST_ATTITUDE,
    EST_CONST_POS_MODE,
    EST_POS_HORIZ_REL,
    EST_POS_VERT_ABS,
    EST_PRED_POS_HORIZ_REL,
    EST_VELOCITY_HORIZ,
    EST_VELOCITY_VERT,
)

from flightsamp.bridge import frames, px4
from flightsamp.bridge import params as mav_params
from flightsamp.bridge.link import mavlink
from flightsamp.bridge.mocap import SIL_MOCAP, SIL_MOCAP_MAGIC

#: SYS_STATUS sensor bit MAV_SYS_STATUS_PREARM_CHECK: set in health when arming in the present mode would pass (PX4 SYS_STATUS.hpp).
MAV_SYS_STATUS_PREARM_CHECK = 0x10000000


class MavlinkIO:
    """Telemetry out, messages in: the MAVLink part of the SIL vehicle."""

    def _statustext(self, text: str, severity: int = 6) -> None:
        self.statustexts.append((self.plant.t, text))
        self._send(mavlink.MAVLink_statustext_message(severity, text.encode()[:50]))

    def _time_boot_ms(self) -> int:
        return int((self.plant.t - self.t_boot) * 1000) & 0xFFFFFFFF

    def _send(self, msg) -> None:
        self.link.send(msg)

    def _message(self, name: str):
        p = self.plant
        x = p.x
        t_ms = self._time_boot_ms()
        lf = self._frame
        pos, vel = frames.enu_to_ned(lf.to_local(x[0:3])), frames.enu_to_ned(lf.vec_to_local(x[3:6]))
        q = frames.quat_enu_flu_to_ned_frd(x[6:10] if lf.yaw_rad == 0.0 else lf.quat_to_local(x[6:10]))
        w = frames.flu_to_frd(x[10:13])
        if name == "HEARTBEAT":
            base = px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (px4.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
            return mavlink.MAVLink_heartbeat_message(px4.MAV_TYPE_QUADROTOR, px4.MAV_AUTOPILOT_PX4, base, self.mode,
                                                     px4.MAV_STATE_ACTIVE if self.armed else px4.MAV_STATE_STANDBY, 3)
        if name == "LOCAL_POSITION_NED":
            return mavlink.MAVLink_local_position_ned_message(t_ms, *map(float, pos), *map(float, vel))
        if name == "ATTITUDE_QUATERNION":
            return mavlink.MAVLink_attitude_quaternion_message(t_ms, *map(float, q), *map(float, w))
        if name == "ODOMETRY":
            nan21 = [float("nan")] * 21
            v_body = _rotate_inv(q, vel)
            return mavlink.MAVLink_odometry_message(int((p.t - self.t_boot) * 1e6), px4.MAV_FRAME_LOCAL_NED, 12,   # child: body FRD velocity
                                                    *map(float, pos), [float(v) for v in q],
                                                    *map(float, v_body), *map(float, w), nan21, nan21, 0, 1, 100)
        if name == "EXTENDED_SYS_STATE":
            landed = px4.MAV_LANDED_STATE_ON_GROUND if p.on_ground else (px4.MAV_LANDED_STATE_LANDING if self.mode == px4.LAND
                                                                          else px4.MAV_LANDED_STATE_IN_AIR)
            return mavlink.MAVLink_extended_sys_state_message(0, landed)
        if name == "SYS_STATUS":
            why = self.arming_refusal()
            can_arm = why is None
            if can_arm and not self.prearm_announced and not self.armed:
                self.prearm_announced = True
                self._statustext("Ready for takeoff!")
            if why != self._prearm_reason and not self.armed and why is not None:   # PX4 reports a failing check when it changes
                self._statustext(why, 4)
            self._prearm_reason = why
            sensors = 0x1 | 0x2 | 0x8 | 0x20 | 0x8000 | 0x200000   # gyro, accel, baro, vision position, motors, AHRS
            health = sensors | (MAV_SYS_STATUS_PREARM_CHECK if can_arm else 0)
            return mavlink.MAVLink_sys_status_message(sensors, sensors, health, 500, 16000, -1, int(self.cfg.battery_pct),
                                                      0, 0, 0, 0, 0, 0)
        if name == "ATTITUDE":
            roll, pitch, yaw = _euler_ned_frd(q)
            return mavlink.MAVLink_attitude_message(t_ms, roll, pitch, yaw, *map(float, w))
        if name == "HIGHRES_IMU":
            t_s, v_prev = self._imu_prev if self._imu_prev is not None else (p.t, vel)
            a_ned = (vel - v_prev) / (p.t - t_s) if p.t > t_s else np.zeros(3)
            self._imu_prev = (p.t, vel)
            f_frd = _rotate_inv(q, a_ned - np.array([0.0, 0.0, self.model.body.g]))   # specific force, body FRD
            alt = float(x[2])
            return mavlink.MAVLink_highres_imu_message(int((p.t - self.t_boot) * 1e6), *map(float, f_frd), *map(float, w),
                                                       0.2, 0.0, 0.4, 1013.25 - alt / 8.3, 0.0, alt, 25.0, 0x1FFF, 0)
        if name == "POSITION_TARGET_LOCAL_NED":
            qd = self.sp_qd if self.sp_kind == "position" and self.sp_qd is not None else self.hold_qd
            sp_pos, sp_vel, sp_acc = frames.enu_to_ned(qd[0:3]), frames.enu_to_ned(qd[3:6]), frames.enu_to_ned(qd[6:9])
            return mavlink.MAVLink_position_target_local_ned_message(t_ms, px4.MAV_FRAME_LOCAL_NED, px4.MASK_POS_VEL_ACC_YAW,
                                                                     *map(float, sp_pos), *map(float, sp_vel), *map(float, sp_acc),
                                                                     float(frames.yaw_enu_to_ned(qd[9])), 0.0)
        if name == "ATTITUDE_TARGET":
            if self.sp_kind == "attitude" and self.sp_att is not None:
                q_sp, thr = frames.quat_enu_flu_to_ned_frd(self.sp_att[0]), self.sp_att[1]
            else:
                q_sp, thr = q, float(self.params["MPC_THR_HOVER"][0]) if self.armed else 0.0
            return mavlink.MAVLink_attitude_target_message(t_ms, px4.ATT_IGNORE_RATES, [float(v) for v in q_sp], 0.0, 0.0, 0.0,
                                                           float(thr))
        if name == "ESTIMATOR_STATUS":
            flags = EST_ATTITUDE | EST_VELOCITY_VERT | EST_POS_VERT_ABS
            flags |= (EST_VELOCITY_HORIZ | EST_POS_HORIZ_REL | EST_PRED_POS_HORIZ_REL) if self.ekf_fuses_vision() else EST_CONST_POS_MODE
            return mavlink.MAVLink_estimator_status_message(int((p.t - self.t_boot) * 1e6), flags, 0.1, 0.1, 0.1, 0.0, 0.0,
                                                            0.0, 0.02, 0.02)
        if name == "TIMESYNC":
            return self.timesync.request()
        if name == "HOME_POSITION":
            h = frames.enu_to_ned(self._frame.to_local(self.home_enu))
            return mavlink.MAVLink_home_position_message(0, 0, 0, float(h[0]), float(h[1]), float(h[2]), [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)
        if name == "AUTOPILOT_VERSION":
            # MAV_PROTOCOL_CAPABILITY_*: mission float/int, param float, command int, param encode bytewise, set attitude
            # target, set position target local NED / global int, flight termination, MAVLink 2 (PX4's mavlink_main.cpp)
            caps = 0x1 | 0x2 | 0x4 | 0x8 | 0x10 | 0x40 | 0x80 | 0x100 | 0x800 | 0x2000
            return mavlink.MAVLink_autopilot_version_message(caps, 0x010F0000, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0x1234, [0] * 18)
        return None

    def _streams(self) -> None:
        t = self.plant.t
        for name, iv in self.intervals.items():
            if t + 1e-9 >= self._next[name]:
                self._next[name] = max(self._next[name] + iv, t)
                m = self._message(name)
                if m is not None:
                    self._send(m)

    def _mocap(self) -> None:
        if self._mocap_sock is None or self.mocap_frozen:
            return
        t = self.plant.t
        if t + 1e-9 < self._next_mocap:
            return
        self._next_mocap = max(self._next_mocap + 1.0 / self.cfg.mocap_rate_hz, t)
        self._mocap_seq += 1
        wall = time.monotonic()
        x = self.plant.x
        data = SIL_MOCAP.pack(SIL_MOCAP_MAGIC, self._mocap_seq & 0xFFFFFFFF, t, wall, *map(float, x[0:3]), *map(float, x[6:10]))
        self._mocap_sent[self._mocap_seq] = wall
        if len(self._mocap_sent) > 4096:
            for k in sorted(self._mocap_sent)[:2048]:
                del self._mocap_sent[k]
        try:
            self._mocap_sock.sendto(data, self.cfg.mocap_target)
        except OSError:
            pass

    # ------------------------------------------------------------------ incoming
    def _ack(self, cmd: int, result: int, msg) -> None:
        self._send(mavlink.MAVLink_command_ack_message(cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))

    def _handle(self, m) -> None:
        kind = m.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            if getattr(m, "target_system", self.cfg.sysid) not in (0, self.cfg.sysid):
                return
            self._command(m)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._position_target(m)
        elif kind == "SET_ATTITUDE_TARGET":
            self._attitude_target(m)
        elif kind == "TIMESYNC":
            ans = self.timesync.handle(m)
            if ans is not None:
                self._send(ans)
        elif kind in ("VISION_POSITION_ESTIMATE", "ODOMETRY"):
            self._vision(m)
        elif kind == "PARAM_REQUEST_READ":
            name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
            name = name.rstrip("\x00")
            if m.param_index >= 0 and not name:
                names = list(self.params)
                if m.param_index < len(names):
                    self._param_value(names[m.param_index])
            elif name in self.params:
                self._param_value(name)
        elif kind == "PARAM_REQUEST_LIST":
            for n in self.params:
                self._param_value(n)
        elif kind == "PARAM_SET":
            self._param_set(m)
        elif kind in ("LOG_REQUEST_LIST", "LOG_REQUEST_DATA", "LOG_REQUEST_END") and self.log_server is not None:
            if getattr(m, "target_system", self.cfg.sysid) in (0, self.cfg.sysid):
                for msg in self.log_server.handle(m, self.plant.t):
                    self._send(msg)

    def _param_set(self, m) -> None:
        """PARAM_SET (MAVLink parameter protocol): the new value in PARAM_VALUE, or the unchanged one if refused. The
        float field is read in the parameter's own type (bytewise for INT32), whatever ``param_type`` says, as PX4 does."""
        name = mav_params.param_name(m.param_id)
        if m.target_system != self.cfg.sysid or m.target_component not in (0, 1) or name not in self.params:
            self.params_refused += 1
            self.events.append((self.plant.t, f"PARAM_SET {name!r} from sysid {m.get_srcSystem()} to "
                                              f"{m.target_system}/{m.target_component} refused: not ours"))
            return
        try:
            v = px4_params.check(name, mav_params.decode(m.param_value, self.params[name][1]))
        except (px4_params.ParamError, mav_params.ParamError) as e:
            self.params_refused += 1
            self.events.append((self.plant.t, f"PARAM_SET refused: {e}"))
        else:
            self.params[name][0] = v
            self._update_frame()
        self._param_value(name)

    def _param_value(self, name: str) -> None:
        names = list(self.params)
        v, t = self.params[name]
        self._send(mavlink.MAVLink_param_value_message(name.encode(), mav_params.encode(v, t), t, len(names), names.index(name)))

    def _setpoint_received(self) -> None:
        """Count a valid setpoint as received now: at its receipt stamp when :meth:`poll` gives one, else at ``plant.t``."""
        t = self.plant.t if self._rx_t is None else max(self.plant.t, self._rx_t)
        if self.sp_last_t is None or t - self.sp_last_t > 0.5:
            self.sp_first_t = t
        self.sp_last_t = t
        self.sp_count += 1

    def _position_target(self, m) -> None:
        mask = int(m.type_mask)
        vals = np.array([m.x, m.y, m.z, m.vx, m.vy, m.vz, m.afx, m.afy, m.afz, m.yaw, m.yaw_rate], dtype=float)
        if m.coordinate_frame not in (px4.MAV_FRAME_LOCAL_NED, px4.MAV_FRAME_BODY_NED) or mask & px4.FORCE_SET:
            self.sp_rejected += 1
            return
        use = lambda bits: (mask & bits) == 0  # noqa: E731
        x = self.plant.x
        lf = self._frame   # LOCAL_NED setpoints are in the local frame; the controller flies the world's
        pos_ned, vel_ned, acc_ned = vals[0:3], vals[3:6], vals[6:9]
        body = m.coordinate_frame == px4.MAV_FRAME_BODY_NED
        if body:   # offsets from the vehicle along its heading: straight into the world frame
            c, s = math.cos(-self.plant.yaw_rad + math.pi / 2), math.sin(-self.plant.yaw_rad + math.pi / 2)
            rot = lambda v: np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])  # noqa: E731
            pos_ned = frames.enu_to_ned(x[0:3]) + rot(pos_ned)
            vel_ned, acc_ned = rot(vel_ned), rot(acc_ned)
        world = (lambda v: np.asarray(v)) if body else lf.to_arena   # noqa: E731
        vec = (lambda v: np.asarray(v)) if body else lf.vec_to_arena   # noqa: E731
        qd = np.zeros(11)
        if use(px4.IGNORE_POSITION):
            qd[0:3] = world(frames.ned_to_enu(pos_ned))
        else:
            qd[0:3] = x[0:3]
        if use(px4.IGNORE_VELOCITY):
            qd[3:6] = vec(frames.ned_to_enu(vel_ned))
        if use(px4.IGNORE_ACCELERATION):
            qd[6:9] = vec(frames.ned_to_enu(acc_ned))
        prev_yaw = self.sp_qd[9] if self.sp_qd is not None else self.plant.yaw_rad
        yaw_in = float(frames.yaw_ned_to_enu(float(vals[9])))
        qd[9] = (yaw_in if body else lf.yaw_to_arena(yaw_in)) if use(px4.IGNORE_YAW) else prev_yaw
        if use(px4.IGNORE_YAW_RATE):
            qd[10] = float(frames.yaw_rate_ned_to_enu(vals[10]))
        if not np.all(np.isfinite(qd)):
            self.sp_rejected += 1
            return
        self.sp_kind, self.sp_qd = "position", qd
        self._setpoint_received()

    def _attitude_target(self, m) -> None:
        mask = int(m.type_mask)
        q = np.array(m.q, dtype=float)
        rates = np.array([m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate], dtype=float)
        thrust = float(m.thrust)
        if not (np.all(np.isfinite(q)) and 0.5 < np.linalg.norm(q) < 1.5 and math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
            self.sp_rejected += 1
            return
        if mask & px4.ATT_IGNORE_ATTITUDE:
            q_enu = self.plant.x[6:10].copy()
        else:
            q_enu = frames.quat_ned_frd_to_enu_flu(q)
            if self._frame.yaw_rad != 0.0:
                q_enu = np.array(self._frame.quat_to_arena(q_enu))
        r = None
        if (mask & px4.ATT_IGNORE_RATES) != px4.ATT_IGNORE_RATES and np.all(np.isfinite(rates)):
            r = frames.frd_to_flu(np.where([(mask & b) == 0 for b in (1, 2, 4)], rates, 0.0))
        self.sp_kind, self.sp_att = "attitude", (q_enu, thrust, r)
        self._setpoint_received()


def msg_name(msg_id: int) -> str | None:
    cls = mavlink.mavlink_map.get(msg_id)
    return cls.msgname if cls is not None else None


def _euler_ned_frd(q) -> tuple[float, float, float]:
    """(roll, pitch, yaw) rad of a scalar-first quaternion body FRD → NED (ZYX Euler angles, as ATTITUDE)."""
    w, x, y, z = (float(v) for v in q)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def _rotate_inv(q, v):
    """Rᵀ(q) v for a scalar-first quaternion."""
    from flightsamp.dynamics.quadrotor import matTvec, rotation_matrix

    return np.array(matTvec(rotation_matrix(tuple(q)), tuple(v)))
