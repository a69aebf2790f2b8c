"""Replays into the embedded SIL vehicle in lockstep (``flightsamp replay LOG.mcap`` without ``--connect``).

The vehicle (:class:`~flightsamp.sim.sitl.vehicle.SitlVehicle`) runs in this process on a
:class:`~flightsamp.bridge.clock.ManualClock`; :class:`LockstepSteps` advances it one physics period at a time and has it
handle every message the replayer sends at the clock time it was sent (loopback UDP puts the datagram in the vehicle's
queue during ``sendto``, as in ``tests/sitl_harness.py``). Nothing depends on the wall clock or the scheduler, so a
log replays to the same session every time, telemetry included.
"""

from __future__ import annotations

import logging

from flightsamp.sim.sitl.plant import VehicleModel
from flightsamp.sim.sitl.vehicle import SitlVehicle
from flightsamp.sim.sitl.vehicle_config import VehicleConfig

from flightsamp.bridge.clock import ManualClock, WallClock
from flightsamp.bridge.link import Link
from flightsamp.bridge.replay import ReplayConfig, Replayer, ReplayResult, ReplayStreams


class LockstepSteps:
    """Time for the embedded vehicle: physics one period at a time on a ManualClock, optionally paced by the wall clock."""

    exact = True          # messages are sent at exactly their scheduled clock time

    def __init__(self, vehicle, clock, speed: float | None):
        self.vehicle, self.clock = vehicle, clock
        self.pace = WallClock(speed) if speed else None
        self._t_pace0 = clock.now()
        self._pending = False

    def sent(self) -> None:
        self._pending = True
        self._deliver()

    def _deliver(self) -> None:
        # loopback UDP has the datagram in the vehicle's queue when sendto returns: handle it now, at this clock time
        if self._pending:
            self._pending = False
            self.vehicle.poll(0.5)

    def run_to(self, tau: float, pump) -> None:
        v, h = self.vehicle, self.vehicle.plant.h
        while v.plant.t + h <= tau + 1e-12:
            if self.pace is not None:
                self.pace.sleep_until(v.plant.t + h - self._t_pace0)
            self.clock.sleep_until(v.plant.t + h)
            v.advance_to(self.clock.now())
            pump()
            self._deliver()
        self.clock.sleep_until(tau)
        pump()
        self._deliver()


def replay_embedded(streams: ReplayStreams, cfg: ReplayConfig | None = None, *, log=None, model=None) -> ReplayResult:
    """Replay into the SIL vehicle of this process, in lockstep (deterministic; see the module docstring).

    ``model``: the vehicle (:class:`flightsamp.sim.sitl.plant.VehicleModel`; default: the log's Lee gains when it has them).
    """
    cfg = cfg or ReplayConfig()
    if model is None:
        model = VehicleModel()
        gains = (streams.flight.plan or {}).get("gains")
        if gains:
            from flightsamp.control.lee import LeeGains

            try:
                model = VehicleModel(gains=LeeGains(**{k: tuple(v) for k, v in gains.items() if k in LeeGains.NAMES}))
            except (TypeError, ValueError):
                logging.getLogger(__name__).warning("replay: the log's gains are unusable; default gains")
    clock = ManualClock()
    pos, yaw = streams.start_pose()
    vehicle = SitlVehicle(model, VehicleConfig(start_pos_enu=pos, start_yaw_rad=yaw), clock=clock)
    link = Link.open(f"udpout://127.0.0.1:{vehicle.port}")
    try:
        step = LockstepSteps(vehicle, clock, cfg.speed)
        r = Replayer(streams, link, cfg, clock, step, log=log, t_us=lambda: int(round(clock.now() * 1e6)),
                      vehicle="embedded SIL vehicle (lockstep)")
        return r.run()
    finally:
        link.close()
        vehicle.stop()


