"""Flies a plan against the SIL vehicle of this process in lockstep (``flightsamp fly`` without ``--connect``).

The bridge's own flight code (:class:`~flightsamp.bridge.fly.Bridge`: handshake, stream requests, preflight, OFFBOARD,
arming, take-off, the streaming loop, monitors, safe actions, landing) flies a :class:`~flightsamp.sim.sitl.vehicle.SitlVehicle`
over UDP on loopback, both on one :class:`~flightsamp.bridge.clock.ManualClock`. Whenever the bridge lets time pass
(waiting for an acknowledgement, for the next setpoint deadline) :class:`FlightSteps` advances the vehicle one physics
period at a time (``plant.h``, 2 ms): the vehicle handles what the bridge sent, steps its failsafes, physics and
streams, and the bridge then reads the telemetry (and the mocap frames) at that clock time. Loopback UDP puts a
datagram in the receiver's queue during ``sendto``, so every message is handled at the clock time it was sent, one
physics period at most after it. Nothing depends on the wall clock or the scheduler: a flight is the same whatever
the load of the machine, and runs as fast as the CPU allows (``speed`` paces it against the wall clock instead).

Optional, as in the real-time fault tests: a :class:`~flightsamp.sim.sitl.faults.UdpFaultProxy` on the link (``link_faults``)
and one in the vehicle's mocap stream (``mocap_faults``), run without a thread and pumped at clock time, and hooks
(``LockstepWorld.hooks``: ``hook(t_s)`` after every physics period) that inject faults at a clock time.

Clocks: the companion's clock (mocap capture times, TIMESYNC answers) is the lockstep clock; the mocap frames carry
the vehicle's capture time (its physics time, the same clock). Log times are the clock's from the Unix epoch origin
``t0_ns`` (the log's own ``t0_ns`` when a :class:`~flightsamp.logs.mcap_writer.LogWriter` is given), so a lockstep log
reads as a real-time one of the same flight.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from flightsamp.sim.sitl.faults import UdpFaultProxy
from flightsamp.sim.sitl.plant import VehicleModel
from flightsamp.sim.sitl.vehicle import SitlVehicle
from flightsamp.sim.sitl.vehicle_config import PX4_EKF_HEIGHT_ERROR_M, PX4_LOCAL_ORIGIN_NED_M, VehicleConfig

from flightsamp.bridge.clock import ManualClock, WallClock
from flightsamp.bridge.flight_config import FlightResult, FlyConfig
from flightsamp.bridge.fly import Bridge
from flightsamp.bridge.link import Link
from flightsamp.bridge.mocap import MocapFrame, SilMocapSource


class ClockedMocap:
    """The vehicle's SIL mocap stream read without waiting; each frame's capture time ``t_us`` is the vehicle's stamp
    (its physics time, µs: the lockstep clock)."""

    def __init__(self, source: SilMocapSource):
        self.source = source
        self.port = source.port

    def next_frame(self, timeout_s: float = 0.0) -> MocapFrame | None:
        f = self.source.next_frame(0.0)     # lockstep: never wait (time passes only in the steps)
        if f is None:
            return None
        return dataclasses.replace(f, t_us=int(round(f.source_time_s * 1e6)))

    def close(self) -> None:
        self.source.close()


class FlightSteps:
    """How time passes for a :class:`~flightsamp.bridge.fly.Bridge` flying the vehicle of ``world`` (the step interface
    of :class:`~flightsamp.bridge.fly.WallSteps`). ``speed``: pace the clock against the wall clock (None: as fast as
    the CPU allows)."""

    lockstep = True

    def __init__(self, world: LockstepWorld, speed: float | None = None):
        self.world, self.clock = world, world.clock
        self.pace = WallClock(speed) if speed else None
        self._pace_t0 = self.clock.now()

    def monotonic_ns(self) -> int:
        return int(round(self.clock.now() * 1e9))

    def time_ns(self) -> int:
        return self.world.t0_ns + self.monotonic_ns()

    def _relay(self) -> None:
        for r in self.world.relays:
            r.pump()

    def deliver(self) -> None:
        """The vehicle handles everything sent to it (through the proxies) until now."""
        self._relay()
        self.world.vehicle.poll(0.0)

    def run_to(self, t: float, pump) -> None:
        """Advance to clock time ``t`` one physics period at a time; ``pump()`` reads what reached the bridge after each."""
        v = self.world.vehicle
        h = v.plant.h
        self.deliver()
        while v.plant.t + h <= t + 1e-12:
            tn = v.plant.t + h
            if self.pace is not None:
                self.pace.sleep_until(tn - self._pace_t0)
            self.clock.sleep_until(tn)
            v.advance_to(tn)
            for hook in self.world.hooks:
                hook(tn)
            self._relay()
            pump()
            self.deliver()
        self.clock.sleep_until(t)
        self._relay()
        pump()

    def wait(self, dt_s: float, pump) -> None:
        self.run_to(self.clock.now() + dt_s, pump)


class LockstepWorld:
    """The SIL vehicle of this process on a ManualClock, optionally its mocap stream and fault proxies; fly with :meth:`fly`.

    ``model``/``config``: the vehicle (:class:`~flightsamp.sim.sitl.plant.VehicleModel`, :class:`~flightsamp.sim.sitl.vehicle_config.VehicleConfig`;
    its ``mocap_target`` is set here when ``mocap``). ``mocap``: the simulated mocap stream, read by the bridge
    (``self.mocap``). ``link_faults``/``mocap_faults``: a fault proxy on the link (``self.link_proxy``) / the mocap
    stream (``self.mocap_proxy``), their randomness from ``rng`` (a seeded Generator). ``t0_ns``: Unix epoch ns of clock
    time 0 (log times; default now). ``speed``: see :class:`FlightSteps`. ``partners``: senders the vehicle latches
    (PX4: 1; 2 when a test commands the vehicle from its own ground station, :meth:`send_to_vehicle`, beside the bridge).
    With ``mocap`` and ``fuse_mocap`` the vehicle is set up as a lab's PX4 that fuses it (EKF2_EV_CTRL 15, EKF2_HGT_REF 3
    vision); ``fuse_mocap`` False keeps ``config``'s parameters (EKF2 may then ignore the vision stream).
    """

    def __init__(self, model: VehicleModel | None = None, config: VehicleConfig | None = None, *, mocap: bool = False,
                 link_faults: bool = False, mocap_faults: bool = False, rng: np.random.Generator | None = None,
                 t0_ns: int | None = None, speed: float | None = None, partners: int = 1, fuse_mocap: bool = True):
        self.clock = ManualClock()
        self.t0_ns = time.time_ns() if t0_ns is None else int(t0_ns)
        rng = rng if rng is not None else np.random.default_rng(0)
        link_rng, mocap_rng = rng.spawn(2)
        cfg = dataclasses.replace(config or VehicleConfig(), max_partners=int(partners))
        self.relays: list[UdpFaultProxy] = []
        self.hooks: list = []
        self.mocap = self.mocap_proxy = self.link_proxy = None
        self._ctrl = None
        self._bridge_port = 0
        self.bridge: Bridge | None = None
        if mocap:
            src = SilMocapSource()
            port = src.port
            if mocap_faults:
                self.mocap_proxy = UdpFaultProxy(("127.0.0.1", src.port), rng=mocap_rng, now=self.clock.now)
                self.relays.append(self.mocap_proxy)
                port = self.mocap_proxy.port
            cfg = dataclasses.replace(cfg, mocap_target=("127.0.0.1", port))
            if fuse_mocap:
                cfg.params = {**cfg.params, "EKF2_EV_CTRL": (15, cfg.params["EKF2_EV_CTRL"][1]),
                              "EKF2_HGT_REF": (3, cfg.params["EKF2_HGT_REF"][1])}
            self.mocap = ClockedMocap(src)
        self.vehicle = SitlVehicle(model, cfg, clock=self.clock)
        port = self.vehicle.port
        if link_faults:
            self.link_proxy = UdpFaultProxy(("127.0.0.1", self.vehicle.port), rng=link_rng, now=self.clock.now)
            self.relays.append(self.link_proxy)
            port = self.link_proxy.port
        self.url = f"udpout://127.0.0.1:{port}"
        self.steps = FlightSteps(self, speed)

    @property
    def t(self) -> float:
        """Clock time, s."""
        return self.clock.now()

    def fly(self, plan, config: FlyConfig | None = None, *, log=None, sysid: int = 255, signing_key: bytes | None = None,
            vision_message: str = "odometry", vehicle_at: str | None = "start") -> FlightResult:
        """One flight of ``plan`` by the bridge over a new link to the vehicle (through the link proxy if any).
        ``self.bridge`` is the flying :class:`~flightsamp.bridge.fly.Bridge` (hooks may read its result).
        ``vehicle_at`` "start": without mocap and without ``config.vehicle_at``, the bridge is told where the vehicle
        stands (its start position in the arena, as ``fly --vehicle-at``); None: ``config`` as given."""
        config = config or FlyConfig()
        if vehicle_at == "start" and self.mocap is None and config.vehicle_at is None:
            vc = self.vehicle.cfg
            config = dataclasses.replace(config, vehicle_at=(*vc.start_pos_enu, vc.local_yaw_rad if vc.local_origin_ned_m else 0.0))
        # one companion port for every flight of this world: the vehicle latches its first sender, as PX4 does
        link = Link.open(self.url, sysid=sysid, compid=191, signing_key=signing_key, local_port=self._bridge_port)
        self._bridge_port = link.transport.local_address[1]
        try:
            self.bridge = Bridge(plan, link, config, clock=self.clock, log=log, mocap=self.mocap,
                                 vision_message=vision_message, step=self.steps)
            return self.bridge.run()
        finally:
            link.close()

    def run(self, duration_s: float) -> None:
        """Advance the vehicle alone (no bridge) for ``duration_s`` of clock time."""
        self.steps.run_to(self.clock.now() + duration_s, lambda: None)

    def send_to_vehicle(self, msg) -> None:
        """Send ``msg`` from a ground station of its own (sysid 250, compid 190) straight to the vehicle; handled at the
        next physics period."""
        if self._ctrl is None:
            self._ctrl = Link.open(f"udpout://127.0.0.1:{self.vehicle.port}", sysid=250, compid=190)
        self._ctrl.send(msg)

    def close(self) -> None:
        if self._ctrl is not None:
            self._ctrl.close()
        for r in self.relays:
            r.stop()
        self.vehicle.stop()
        if self.mocap is not None:
            self.mocap.close()

    def __enter__(self) -> LockstepWorld:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def plan_vehicle(plan, vehicle_at=None, seed: int = 0) -> tuple[VehicleModel, VehicleConfig]:
    """The SIL vehicle a plan is flown on (as ``flightsamp sitl --plan``): the plan's nominal parameters, gains and input
    limit, on the ground below the plan's start (or at ``vehicle_at``, arena ENU m), its local frame PX4-like
    (:data:`~flightsamp.sim.sitl.vehicle_config.PX4_LOCAL_ORIGIN_NED_M`, an EKF height error drawn from ``seed``)."""
    d0 = plan.desired.samples[0]
    start = (float(d0[0]), float(d0[1]), 0.0) if vehicle_at is None else tuple(float(c) for c in vehicle_at[:3])
    model = VehicleModel(nominal=plan.params, gains=plan.gains, u_max=float(max(plan.u_max)))
    return model, VehicleConfig(start_pos_enu=start, local_origin_ned_m=PX4_LOCAL_ORIGIN_NED_M,
                                ekf_height_error_m=PX4_EKF_HEIGHT_ERROR_M, seed=seed)


def fly_embedded(plan, config: FlyConfig | None = None, *, mocap: bool = False, log=None, speed: float | None = None,
                 signing_key: bytes | None = None, sysid: int = 255, vision_message: str = "odometry",
                 model: VehicleModel | None = None) -> FlightResult:
    """Fly ``plan`` in lockstep against a fresh embedded SIL vehicle (:func:`plan_vehicle`; ``model`` replaces its
    model); deterministic (see the module docstring). ``log``: a LogWriter (log times on the clock from its ``t0_ns``).
    The vehicle stands at ``config.vehicle_at`` when given (the bridge is told so), else below the plan's start."""
    m, cfg = plan_vehicle(plan, config.vehicle_at if config is not None else None)
    cfg = dataclasses.replace(cfg, signing_key=signing_key)
    t0 = getattr(log, "metadata", {}).get("t0_ns") if log is not None else None
    with LockstepWorld(model or m, cfg, mocap=mocap, speed=speed, t0_ns=int(t0) if t0 is not None else None) as w:
        return w.fly(plan, config, log=log, sysid=sysid, signing_key=signing_key, vision_message=vision_message)
