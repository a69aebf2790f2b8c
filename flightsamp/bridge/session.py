"""The MAVLink side of a session with a PX4 vehicle, shared by ``fly`` (:class:`~flightsamp.bridge.fly.Bridge`) and
``replay`` (:class:`~flightsamp.bridge.replay.Replayer`).

:class:`FlightSession` owns what both do the same way on the link: the autopilot's identity (the first HEARTBEAT of a
PX4 autopilot component pins ``target``, sysid/compid), the latest HEARTBEAT, COMMAND_ACK results by command, the
TIMESYNC answers (:class:`~flightsamp.bridge.mocap.TimeSync`), COMMAND_LONG with retries and DO_SET_MODE, the
handshake's HEARTBEAT exchange, and the dispatch of received messages. A subclass says how a message goes out
(:meth:`FlightSession._send`), how time passes while a command waits for its answer (:meth:`FlightSession._ack_wait`)
and while the handshake waits for a HEARTBEAT (:meth:`FlightSession._await`), and what it does with the telemetry
(:meth:`FlightSession._telemetry`).

Telemetry that parses but must not reach the controller (non-finite values, a quaternion far from unit norm, an
unexpected frame) raises :class:`~flightsamp.bridge.telemetry.TelemetryError` in the parser
(:mod:`flightsamp.bridge.telemetry`); the dispatch ignores that message (:meth:`FlightSession._rejected`) and goes
on. Bytes pymavlink cannot decode never get here (the transport counts them as bad data). Any other exception is a
fault of the code and propagates.
"""

from __future__ import annotations

import numpy as np

from flightsamp.bridge import px4, telemetry
from flightsamp.bridge.link import mavlink


def state_record(pos, vel, quat, omega) -> dict:
    """A ``/state`` record of the session's log: position, velocity (ENU m, m/s), attitude quaternion and body rates
    (FLU rad/s; None: not received yet, logged as zeros)."""
    return {"pos": pos.tolist(), "vel": vel.tolist(), "quat": quat.tolist(),
            "omega": (omega if omega is not None else np.zeros(3)).tolist()}


def desired_record(qd, type_mask: int | None = None) -> dict:
    """A ``/desired`` record of the session's log from a desired state ``qd`` (11, ENU); with ``type_mask`` the
    ``/setpoint`` record of the setpoint sent for it."""
    rec = {"pos": qd[0:3].tolist(), "vel": qd[3:6].tolist(), "acc": qd[6:9].tolist(), "yaw": float(qd[9]), "yaw_rate": float(qd[10])}
    if type_mask is not None:
        rec["type_mask"] = int(type_mask)
    return rec


def gcs_heartbeat():
    """The HEARTBEAT a session sends (type GCS, autopilot INVALID): PX4's data-link check wants one from every system."""
    return mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, px4.MAV_STATE_ACTIVE)


class FlightSession:
    """State and MAVLink exchanges common to a flight and a replay over ``link`` on ``clock`` (``now()`` in s).

    Subclasses set ``link``, ``clock``, ``cfg`` (with ``command_timeout_s``, ``command_retries``) and ``timesync``
    before use, and call :meth:`_init_session`.
    """

    def _init_session(self) -> None:
        self.target = (1, 1)
        self.heartbeat = None
        self.acks: dict[int, int] = {}

    # ------------------------------------------------------------------ hooks
    def _send(self, msg) -> None:
        """Send one message to the vehicle."""
        self.link.send(msg)

    def _ack_wait(self, deadline: float) -> None:
        """Let about 10 ms of clock time pass (not beyond ``deadline``) while a command waits for its COMMAND_ACK."""
        raise NotImplementedError

    def _await(self, dt_s: float) -> None:
        """Let ``dt_s`` of clock time pass while the handshake waits for the autopilot's HEARTBEAT."""
        raise NotImplementedError

    def _telemetry(self, t: str, m, now: float) -> None:
        """A received message other than HEARTBEAT, COMMAND_ACK and TIMESYNC (``t``: its type) arrived at ``now``."""

    def _timesync_seen(self, m) -> None:
        """A TIMESYNC arrived (before it is answered)."""

    def _rejected(self, m, err: telemetry.TelemetryError) -> None:
        """A message the telemetry parser refused (the dispatch goes on)."""

    # ------------------------------------------------------------------ receiving
    def _dispatch(self, m, now: float) -> None:
        """Handle one received message; telemetry the parser refuses goes to :meth:`_rejected`, nothing else is caught."""
        try:
            self._handle(m, now)
        except telemetry.TelemetryError as e:
            self._rejected(m, e)

    def _handle(self, m, now: float) -> None:
        t = m.get_type()
        if t == "HEARTBEAT":
            if telemetry.is_autopilot_heartbeat(m):
                if self.heartbeat is None:
                    self.target = (m.get_srcSystem(), m.get_srcComponent())
                self.heartbeat = m
        elif t == "COMMAND_ACK":
            self.acks[m.command] = m.result
        elif t == "TIMESYNC":
            self._timesync_seen(m)
            ans = self.timesync.handle(m)
            if ans is not None:
                self._send(ans)
        else:
            self._telemetry(t, m, now)

    # ------------------------------------------------------------------ commands
    def _boot_ms(self) -> int:
        return int(self.clock.now() * 1000)

    def command(self, cmd: int, *params, wait: bool = True) -> int | None:
        """COMMAND_LONG with retries (``cfg.command_retries``, each waiting ``cfg.command_timeout_s``); the COMMAND_ACK
        result (None: no answer, or ``wait`` False: sent once, not waited for)."""
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(self.cfg.command_retries):
            self.acks.pop(cmd, None)
            self._send(mavlink.MAVLink_command_long_message(self.target[0], self.target[1], cmd, attempt, *p))
            if not wait:
                return None
            deadline = self.clock.now() + self.cfg.command_timeout_s
            while self.clock.now() < deadline:
                self._ack_wait(deadline)
                if cmd in self.acks:
                    return self.acks[cmd]
        return None

    def set_mode(self, cm: int, wait: bool = True) -> int | None:
        """MAV_CMD_DO_SET_MODE to PX4 custom mode ``cm`` (:mod:`flightsamp.bridge.px4`)."""
        main, sub = px4.decode_custom_mode(cm)
        return self.command(px4.MAV_CMD_DO_SET_MODE, px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub, wait=wait)

    def offboard_and_arm(self, ask_offboard, stream_for, before_arm=None) -> str | None:
        """OFFBOARD as PX4 wants it (:func:`~flightsamp.bridge.px4.request_offboard` with ``cfg.offboard_attempts``
        requests of ``ask_offboard(cm)``, each after ``stream_for(cfg.stream_before_offboard_s)``), then arming
        (``before_arm()`` first, when given); why it failed (one line), or None once armed."""
        c = self.cfg
        res, attempt = px4.request_offboard(ask_offboard, stream_for, c.offboard_attempts, c.stream_before_offboard_s, self._event)
        if res != px4.MAV_RESULT_ACCEPTED:
            return f"OFFBOARD refused (COMMAND_ACK {res}, {attempt} of {c.offboard_attempts} attempts)"
        if before_arm is not None:
            before_arm()
        res = self.command(px4.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        if res != px4.MAV_RESULT_ACCEPTED:
            return f"arming refused (COMMAND_ACK {res})"
        return None

    # ------------------------------------------------------------------ handshake
    def _await_autopilot(self, deadline: float) -> bool:
        """Send our HEARTBEAT every 0.1 s of clock time until a PX4 autopilot's arrives or ``deadline`` passes; on an
        answer pin the link to it (:meth:`~flightsamp.bridge.link.Link.pin_to`). True when one answered."""
        while self.heartbeat is None and self.clock.now() < deadline:
            self._send(gcs_heartbeat())
            self._await(0.1)
        if self.heartbeat is None:
            return False
        self.link.pin_to(*self.target)
        return True
