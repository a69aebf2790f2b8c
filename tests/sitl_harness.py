"""A SIL vehicle in lockstep with a client on loopback: time moves only when the test says so.

The vehicle runs on a :class:`~flightsamp.bridge.clock.ManualClock`; :meth:`Lockstep.run` advances physics, failsafes
and streams one physics period at a time and delivers the client's setpoints between periods. UDP on loopback
delivers a datagram into the receiver's queue during ``sendto``, so every exchange is deterministic; each wait is
bounded (``TIMEOUT_S``) so a broken vehicle fails the test instead of hanging it.
"""

from __future__ import annotations

import numpy as np
from flightsamp.sim.sitl.vehicle import SitlVehicle
from flightsamp.sim.sitl.vehicle_config import VehicleConfig

from flightsamp.bridge import params, px4
from flightsamp.bridge.clock import ManualClock
from flightsamp.bridge.link import Link, mavlink
from flightsamp.bridge.setpoints import SetpointLimits, position_target

TIMEOUT_S = 2.0
LIMITS = SetpointLimits(np.array([-3.0, -3.0, 0.0]), np.array([3.0, 3.0, 3.0]))


def hover_setpoint(z_m: float = 1.0) -> np.ndarray:
    qd = np.zeros(11)
    qd[2] = z_m
    return qd


class Lockstep:
    """``vehicle`` (SitlVehicle, on ``clock``: a ManualClock) and ``client`` (a Link sending to it); ``heartbeat``: the client's last one."""

    def __init__(self, config: VehicleConfig | None = None, clock: ManualClock | None = None, **client_kw):
        self.clock = clock if clock is not None else ManualClock()
        self.vehicle = SitlVehicle(config=config or VehicleConfig(), clock=self.clock)
        self.client = Link.open(f"udpout://127.0.0.1:{self.vehicle.port}", **client_kw)
        self.heartbeat = None
        self.received: list = []

    def close(self) -> None:
        self.client.close()
        self.vehicle.stop()

    def __enter__(self) -> Lockstep:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def t(self) -> float:
        return self.vehicle.plant.t

    # ---------------------------------------------------------------- exchange
    def deliver(self, msg) -> int:
        """Send ``msg`` from the client and let the vehicle handle it now; how many messages the vehicle took."""
        self.client.send(msg)
        return self.vehicle.poll(TIMEOUT_S)

    def drain(self) -> list:
        """Everything the vehicle sent that the client accepted since the last drain."""
        msgs = self.client.recv(0.0)
        for m in msgs:
            if m.get_type() == "HEARTBEAT":
                self.heartbeat = m
        self.received += msgs
        return msgs

    def command(self, cmd: int, *params: float) -> int | None:
        """COMMAND_LONG to the vehicle; its COMMAND_ACK result (None: no answer within TIMEOUT_S)."""
        p = list(params) + [0.0] * (7 - len(params))
        self.deliver(mavlink.MAVLink_command_long_message(self.vehicle.cfg.sysid, 1, cmd, 0, *p))
        for _ in range(int(TIMEOUT_S / 0.05)):
            for m in self.client.recv(0.05):
                if m.get_type() == "HEARTBEAT":
                    self.heartbeat = m
                if m.get_type() == "COMMAND_ACK" and m.command == cmd:
                    return m.result
        return None

    def set_mode(self, cm: int) -> int | None:
        main, sub = px4.decode_custom_mode(cm)
        return self.command(px4.MAV_CMD_DO_SET_MODE, px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def set_param(self, name: str, value: float) -> float | None:
        """PARAM_SET in the parameter's own type (INT32 bytewise, as PX4 reads it; a value an INT32 cannot hold goes as
        a REAL32's float, as a confused client would send it); the decoded value of the PARAM_VALUE answer."""
        ptype = self.vehicle.params[name][1] if name in self.vehicle.params else params.MAV_PARAM_TYPE_REAL32
        try:
            raw = params.encode(value, ptype)
        except params.ParamError:
            raw, ptype = float(value), params.MAV_PARAM_TYPE_REAL32
        self.deliver(mavlink.MAVLink_param_set_message(self.vehicle.cfg.sysid, 1, name.encode(), raw, ptype))
        for _ in range(int(TIMEOUT_S / 0.05)):
            for m in self.client.recv(0.05):
                if m.get_type() == "PARAM_VALUE" and params.param_name(m.param_id) == name:
                    return params.decode(m.param_value, m.param_type)
        return None

    def setpoint_message(self, qd):
        return position_target(qd, LIMITS).message(self.client.mav, int(self.t * 1000), self.vehicle.cfg.sysid, 1)

    def run(self, duration_s: float, setpoint=None, rate_hz: float = 50.0) -> None:
        """Advance ``duration_s`` of vehicle time, streaming ``setpoint`` (11 desired-state values, ENU) at ``rate_hz``."""
        h = self.vehicle.plant.h
        n = int(round(duration_s / h))
        every = max(1, int(round(1.0 / (rate_hz * h))))
        for k in range(n):
            if setpoint is not None and k % every == 0:
                self.deliver(self.setpoint_message(setpoint))
            self.clock.advance(h)
            self.vehicle.advance_to(self.clock.now())
            if k % 50 == 0:
                self.drain()
        self.drain()

    def run_until(self, predicate, max_s: float, setpoint=None, rate_hz: float = 50.0) -> float | None:
        """Advance one physics period at a time until ``predicate()``; the vehicle time then (None: not within max_s)."""
        h = self.vehicle.plant.h
        every = max(1, int(round(1.0 / (rate_hz * h))))
        for k in range(int(round(max_s / h))):
            if setpoint is not None and k % every == 0:
                self.deliver(self.setpoint_message(setpoint))
            self.clock.advance(h)
            self.vehicle.advance_to(self.clock.now())
            self.drain()
            if predicate():
                return self.t
        return None

    def request(self, msg_id: int):
        """REQUEST_MESSAGE (512): the message the vehicle sends back at once (None: refused or not within TIMEOUT_S)."""
        self.client.send(mavlink.MAVLink_command_long_message(self.vehicle.cfg.sysid, 1, px4.MAV_CMD_REQUEST_MESSAGE, 0, msg_id, 0, 0, 0, 0, 0, 0))
        self.vehicle.poll(TIMEOUT_S)
        for _ in range(int(TIMEOUT_S / 0.05)):
            for m in self.client.recv(0.05):
                if m.get_msgId() == msg_id:
                    return m
        return None

    def next_heartbeat(self, max_s: float = 1.2):
        """Advance until the vehicle's next HEARTBEAT (1 Hz) reaches the client; that HEARTBEAT."""
        self.heartbeat = None
        self.run_until(lambda: self.heartbeat is not None, max_s)
        return self.heartbeat

    def pump(self, drop=None):
        """(recv, clock) for a waiting client such as the log fetcher: each wait moves the vehicle's clock by up to
        10 ms in physics periods (the vehicle handles what the client sent, then steps and sends); ``drop(msg)``
        True loses a message on the way."""
        h = self.vehicle.plant.h

        def recv(timeout_s: float) -> list:
            self.vehicle.poll(0.0)
            for _ in range(max(1, int(round(min(timeout_s, 0.01) / h)))):
                self.clock.advance(h)
                self.vehicle.advance_to(self.clock.now())
            return [m for m in self.client.recv(0.0) if drop is None or not drop(m)]

        return recv, self.clock.now
