"""The SIL vehicle's PX4 commander: arming and its checks, modes, failsafes, the flight controller's input and the
COMMAND_LONG / COMMAND_INT commands (a mixin of :class:`~flightsamp.sim.sitl.vehicle.SitlVehicle`; behaviour and PX4 sources
in the :mod:`flightsamp.sim.sitl.vehicle` docstring)."""

from __future__ import annotations

import numpy as np
from flightsamp.sim.sitl import params as px4_params
from flightsamp.sim.sitl.mavlink_io import msg_name
from flightsamp.sim.sitl.vehicle_config import DEFAULT_STREAMS, ON_REQUEST_STREAMS

from flightsamp.bridge import px4

#: Modes flown on sticks: PX4 refuses to arm in them without manual control input (``checks/modeCheck.cpp``).
STICK_MODES = frozenset(px4.custom_mode(m) for m in (px4.MainMode.MANUAL, px4.MainMode.ALTCTL, px4.MainMode.POSCTL,
                                                     px4.MainMode.STABILIZED, px4.MainMode.ACRO))


class Px4Commander:
    """Modes, arming, failsafes and commands of the SIL vehicle."""

    def _hold_here(self) -> np.ndarray:
        qd = np.zeros(11)
        qd[0:3] = self.plant.x[0:3]
        qd[9] = self.plant.yaw_rad
        return qd

    def _set_mode(self, cm: int, why: str) -> None:
        if cm != self.mode:
            self.events.append((self.plant.t, f"mode {px4.mode_name(self.mode)} -> {px4.mode_name(cm)} ({why})"))
        if cm in (px4.HOLD, px4.POSCTL) and cm != self.mode:
            self.hold_qd = self._hold_here()
        if cm == px4.LAND:
            self.hold_qd = self._hold_here()
        self.mode = cm

    def _physics(self) -> None:
        p = self.plant
        if not self.armed:
            p.rest()
            return
        if self.mode == px4.OFFBOARD and self.sp_kind == "attitude" and self.sp_att is not None:
            q, thr, rates = self.sp_att
            u = p.attitude_command(q, thr, rates)
        elif self.mode == px4.OFFBOARD and self.sp_kind == "position" and self.sp_qd is not None:
            u = p.position_command(self.sp_qd)
        elif self.mode == px4.LAND:
            qd = self.hold_qd.copy()
            qd[2] = max(p.x[2] - 0.3, -0.2)
            qd[5] = -self.cfg.land_speed_m_s
            u = p.position_command(qd)
            if p.on_ground:
                self._disarm("landed")
                return
        else:
            u = p.position_command(self.hold_qd)
        p.step(u)

    def _failsafes(self) -> None:
        if self.mode != px4.OFFBOARD or not self.armed:
            return
        loss_t = self.params["COM_OF_LOSS_T"][0]
        if self.sp_last_t is None or self.plant.t - self.sp_last_t > loss_t:
            act = int(self.params["COM_OBL_RC_ACT"][0])
            name = px4.OFFBOARD_LOSS_ACTIONS.get(act, "hold")
            self.events.append((self.plant.t, f"offboard lost: {name}"))
            if act == 4:
                self._set_mode(px4.LAND, "offboard lost")
            elif act == 7:
                self._disarm("offboard lost")
            else:
                self._set_mode(px4.HOLD, "offboard lost")

    def _disarm(self, why: str) -> None:
        if self.armed:
            self.events.append((self.plant.t, f"disarmed ({why})"))
        self.armed = False
        if self.mode in (px4.OFFBOARD, px4.LAND):
            self.mode = px4.POSCTL

    def hover_thrust(self) -> float:
        """The normalised thrust that holds the true body in a hover (f_max = k_f,n Σ u_max; the inner loop allocates
        with the nominal k_f), clipped to MPC_THR_HOVER's 0.1–0.8."""
        m = self.model
        h = m.body.m * m.body.g * (m.nominal.k_f / m.body.k_f) / m.f_max_n
        return px4_params.check("MPC_THR_HOVER", float(np.float32(min(max(h, 0.1), 0.8))))

    def _offboard_signal(self) -> bool:
        """PX4's offboard-signal check: a setpoint arrived less than COM_OF_LOSS_T ago."""
        return self.sp_last_t is not None and self.plant.t - self.sp_last_t < self.params["COM_OF_LOSS_T"][0]

    def offboard_refusal(self) -> str | None:
        """Why OFFBOARD is unavailable now (PX4's ``offboardCheck.cpp``), None if it is available: no setpoint within
        COM_OF_LOSS_T, or position setpoints while the local position is not (yet) valid."""
        if not self._offboard_signal():
            return "no setpoint within COM_OF_LOSS_T"
        if self.sp_kind == "position" and self.plant.t < self.local_position_valid_t:
            return "position setpoints and no valid local position"
        return None

    def arming_refusal(self, mode: int | None = None) -> str | None:
        """Why arming in ``mode`` (default: the present one) is refused (PX4's STATUSTEXT), None if it is allowed."""
        mode = self.mode if mode is None else mode
        if int(self.params["COM_RC_IN_MODE"][0]) != 4:       # no RC on this vehicle (checks/rcAndDataLinkCheck.cpp)
            return "Preflight Fail: No manual control input"
        if mode in STICK_MODES:                               # checks/modeCheck.cpp: the mode needs sticks
            return "Preflight Fail: No manual control input"
        if mode == px4.OFFBOARD and self.offboard_refusal() is not None:
            return "Preflight Fail: offboard control signal lost"
        return None

    def _command(self, m) -> None:
        cmd = m.command
        self.command_log.append((cmd, int(self.plant.t * 1000)))
        p1, p2, p3 = m.param1, m.param2, m.param3
        if cmd == px4.MAV_CMD_COMPONENT_ARM_DISARM:
            if p1 >= 0.5:
                if not self.armed:
                    why = self.arming_refusal()
                    if why is not None:
                        self._statustext(why, 3)
                        self.events.append((self.plant.t, f"arming refused: {why}"))
                        return self._ack(cmd, px4.MAV_RESULT_DENIED, m)
                    self.armed = True
                    self.hold_qd = self._hold_here()
                    self.events.append((self.plant.t, "armed"))
            else:
                self._disarm("commanded")
            return self._ack(cmd, px4.MAV_RESULT_ACCEPTED, m)
        if cmd == px4.MAV_CMD_DO_SET_MODE:
            if not (int(p1) & px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
                return self._ack(cmd, px4.MAV_RESULT_DENIED, m)
            main, sub = int(p2), int(p3)
            if main == px4.MainMode.AUTO and sub == 0:
                sub = px4.AutoSubMode.LOITER
            cm = px4.custom_mode(main, sub if main == px4.MainMode.AUTO else 0)
            if cm == px4.OFFBOARD:
                why = self.offboard_refusal()
                if why is not None:
                    self.events.append((self.plant.t, f"OFFBOARD denied: {why}"))
                    return self._ack(cmd, px4.MAV_RESULT_DENIED, m)
            elif cm not in (px4.POSCTL, px4.HOLD, px4.LAND, px4.custom_mode(px4.MainMode.ALTCTL)):
                return self._ack(cmd, px4.MAV_RESULT_UNSUPPORTED, m)
            self._set_mode(cm, "commanded")
            return self._ack(cmd, px4.MAV_RESULT_ACCEPTED, m)
        if cmd == px4.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            if int(p1) != 1:
                return self._ack(cmd, px4.MAV_RESULT_UNSUPPORTED, m)
            self._ack(cmd, px4.MAV_RESULT_ACCEPTED, m)
            self.reboot()
            return None
        if cmd == px4.MAV_CMD_NAV_LAND:
            self._set_mode(px4.LAND, "commanded")
            return self._ack(cmd, px4.MAV_RESULT_ACCEPTED, m)
        if cmd == px4.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = msg_name(int(p1))
            if name == "HEARTBEAT":   # PX4 keeps it at 1 Hz (MavlinkReceiver::set_message_interval refuses message 0)
                return self._ack(cmd, px4.MAV_RESULT_FAILED, m)
            if name is None or name not in DEFAULT_STREAMS and name not in ON_REQUEST_STREAMS:
                return self._ack(cmd, px4.MAV_RESULT_UNSUPPORTED if name is None else px4.MAV_RESULT_ACCEPTED, m)
            if p2 < 0:
                self.intervals.pop(name, None)
            elif p2 == 0:
                if name in DEFAULT_STREAMS:
                    self.intervals[name] = 1.0 / DEFAULT_STREAMS[name]
                else:
                    self.intervals.pop(name, None)
            else:
                self.intervals[name] = max(p2 * 1e-6, 1.0 / self.cfg.max_stream_rate_hz)
            self._next[name] = self.plant.t
            return self._ack(cmd, px4.MAV_RESULT_ACCEPTED, m)
        if cmd in (px4.MAV_CMD_REQUEST_MESSAGE, 520):
            name = "AUTOPILOT_VERSION" if cmd == 520 else msg_name(int(p1))
            msg = self._message(name) if name else None
            if msg is None:
                return self._ack(cmd, px4.MAV_RESULT_UNSUPPORTED, m)
            self._ack(cmd, px4.MAV_RESULT_ACCEPTED, m)
            self._send(msg)
            return None
        return self._ack(cmd, px4.MAV_RESULT_UNSUPPORTED, m)
