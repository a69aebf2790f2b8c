"""The bridge watches the vehicle: OFFBOARD left (RC override, PX4 failsafe, a GCS), disarmed, rebooted, the uplink
lost — each seen within 100 ms of vehicle time, on the take-off leg and during the plan; and every monitor fails
closed on NaN.

The flights run in lockstep (:class:`flightsamp.sim.sitl.lockstep.LockstepWorld`): the bridge (:class:`~flightsamp.bridge.fly.Bridge`,
unchanged) and the SIL vehicle share one manual clock, the link runs through a fault proxy pumped on that clock (an
uplink loss is its upward blackhole). Nothing depends on the machine's load: latencies are vehicle time, from the fault
to the monitor's verdict.
"""

import numpy as np
import pytest
from flightsamp.sim.sitl.faults import Faults
from flightsamp.sim.sitl.lockstep import LockstepWorld
from flightsamp.sim.sitl.vehicle_config import VehicleConfig

from flightsamp.bridge import px4
from flightsamp.bridge.flight_config import FlightStatus, FlyConfig
from flightsamp.bridge.link import mavlink
from flightsamp.bridge.monitors import LinkMonitor, MocapMonitor, MonitorConfig, TrackingMonitor, VehicleMonitor

DETECT_WITHIN_S = 0.1
TAKEOFF_S = 0.8          # into the streaming loop: the vehicle is climbing on the take-off leg


class Flight:
    """One lockstep flight of ``plan``; ``inject(flight)`` runs once, ``after_s`` into the streaming loop (or, with
    ``at_plan_s``, at that plan time)."""

    def __init__(self, plan, *, cfg: FlyConfig | None = None, inject=None, after_s: float = TAKEOFF_S,
                 at_plan_s: float | None = None):
        d0 = plan.desired.samples[0]
        self.world = LockstepWorld(config=VehicleConfig(start_pos_enu=(float(d0[0]), float(d0[1]), 0.0)), link_faults=True,
                                   partners=2)   # the bridge (through the proxy) and the test's ground station
        self.vehicle = self.world.vehicle
        self.cfg = cfg or FlyConfig(end_action="hold", hold_after_s=0.2)
        self.t_inject = None
        self._t_stream = None

        def hook(t: float) -> None:
            b = self.world.bridge
            if b is None:
                return
            if self._t_stream is None and b.result.setpoints_sent > 0:
                self._t_stream = t
            if at_plan_s is not None:
                due = b._plan_t0 is not None and t >= b._plan_t0 + at_plan_s
            else:
                due = self._t_stream is not None and t >= self._t_stream + after_s
            if inject is not None and self.t_inject is None and due:
                self.t_inject = self.vehicle.plant.t       # the vehicle's time of the fault
                inject(self)

        self.world.hooks.append(hook)
        self.plan = plan

    @property
    def bridge(self):
        return self.world.bridge

    @property
    def uplink_dropped(self) -> int:
        return self.world.link_proxy.stats("up").dropped

    def run(self):
        try:
            return self.world.fly(self.plan, self.cfg)
        finally:
            self.world.close()

    # ---------------------------------------------------------------- what happens to the vehicle
    def vehicle_sets_mode(self, cm: int, why: str) -> None:
        """The vehicle changes mode by itself (PX4's commander on an RC override or a failsafe)."""
        with self.vehicle._lock:
            self.vehicle._set_mode(cm, why)

    def gcs_command(self, cmd: int, *params: float) -> None:
        """A ground station (sysid 250) sends a COMMAND_LONG to the vehicle, handled at the next physics period."""
        p = list(params) + [0.0] * (7 - len(params))
        self.world.send_to_vehicle(mavlink.MAVLink_command_long_message(self.vehicle.cfg.sysid, 1, cmd, 0, *p))

    def cut_uplink(self) -> None:
        self.world.link_proxy.set(up=Faults(blackhole=True))

    def cut_link(self) -> None:
        self.world.link_proxy.set(up=Faults(blackhole=True), down=Faults(blackhole=True))


def _fly(plan, monkeypatch, inject=None, after_s=TAKEOFF_S, at_plan_s=None, **cfg_kw):
    kw = dict(end_action="hold", hold_after_s=0.2)
    kw.update(cfg_kw)
    f = Flight(plan, cfg=FlyConfig(**kw), inject=inject, after_s=after_s, at_plan_s=at_plan_s)
    return f, f.run()


def _detected(f, res, expect: str, monitor: str) -> float:
    assert f.t_inject is not None, f"the flight ended before the fault: {res.status} {res.events}"
    assert res.status is FlightStatus.FAULT and expect in res.fault, (res.fault, res.events)
    assert res.fault_monitor == monitor, (res.fault_monitor, res.fault)
    latency = res.fault_t - f.t_inject
    print(f"\n{expect}: detected after {1000 * latency:.0f} ms (vehicle time): {res.fault}")
    assert 0.0 <= latency <= DETECT_WITHIN_S, (latency, res.fault)
    return latency


def _plan_t_of(f, res) -> float:
    return f.t_inject - res.plan_start_s


# ------------------------------------------------------------------ the control
@pytest.mark.parametrize("mode", ["position", "attitude"])
def test_a_lockstep_flight_without_faults_completes_and_the_vehicle_answers(short_plan, monkeypatch, mode):
    f, res = _fly(short_plan, monkeypatch, mode=mode)
    assert res.status is FlightStatus.COMPLETED and res.fault is None, (res.fault, res.events)
    vm = f.bridge.vehicle_mon
    # a HEARTBEAT asked for every 10 ms (position: each 10 ms tick; attitude: every third 4 ms tick) while flying,
    # each answered (COMMAND_ACK) by the next tick
    tick = f.bridge.cfg.period_s
    assert vm.requests > 400 and vm.answers >= vm.requests - 1, (vm.requests, vm.answers)
    assert 0.0 < res.vehicle_answer_max_s <= tick + 1e-6
    assert 0.0 < res.takeoff_worst_m < 0.05 and 0.0 < res.worst_tube_ratio < 1.0          # both measured, within bounds
    assert f.vehicle.mode == px4.HOLD and f.vehicle.armed


# ------------------------------------------------------------------ the vehicle leaves OFFBOARD
@pytest.mark.parametrize("at_plan_s", [None, 1.0], ids=["take-off", "plan"])
def test_a_gcs_mode_switch_is_detected_within_100ms_and_the_vehicle_holds(short_plan, monkeypatch, at_plan_s):
    """A GCS switches the vehicle to AUTO.LAND (on the take-off leg, and 1 s into the plan); the bridge sees it from the
    vehicle's HEARTBEAT and sends its safe action (hold), as for every other fault."""
    f, res = _fly(short_plan, monkeypatch, lambda f: f.gcs_command(px4.MAV_CMD_DO_SET_MODE, px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                                                   px4.MainMode.AUTO, px4.AutoSubMode.LAND), at_plan_s=at_plan_s)
    _detected(f, res, "vehicle left OFFBOARD: it reports AUTO.LAND", "vehicle")
    assert (_plan_t_of(f, res) < 0) == (at_plan_s is None)
    assert res.safe_action_ack == px4.MAV_RESULT_ACCEPTED and f.vehicle.mode == px4.HOLD


def test_a_px4_failsafe_is_detected_within_100ms_and_the_safe_action_lands(short_plan, monkeypatch):
    f, res = _fly(short_plan, monkeypatch, lambda f: f.vehicle_sets_mode(px4.HOLD, "failsafe: geofence"),
                  monitors=MonitorConfig(safe_action="land"))
    _detected(f, res, "vehicle left OFFBOARD: it reports AUTO.LOITER (a failsafe or a GCS)", "vehicle")
    assert res.safe_action_ack == px4.MAV_RESULT_ACCEPTED and f.vehicle.mode == px4.LAND


def test_a_failsafe_into_the_safe_mode_is_left_alone(short_plan, monkeypatch):
    f, res = _fly(short_plan, monkeypatch, lambda f: f.vehicle_sets_mode(px4.HOLD, "failsafe"))
    _detected(f, res, "vehicle left OFFBOARD", "vehicle")
    assert res.safe_action_ack is None and "not sent (the vehicle is already there)" in res.message
    assert f.vehicle.mode == px4.HOLD and f.vehicle.armed


def test_an_rc_override_is_detected_within_100ms_and_the_pilot_keeps_control(short_plan, monkeypatch):
    """The pilot takes over (PX4 switches to POSCTL on stick movement): the bridge stops streaming and does not take
    the vehicle back with a mode command."""
    f, res = _fly(short_plan, monkeypatch, lambda f: f.vehicle_sets_mode(px4.POSCTL, "RC override"))
    _detected(f, res, "vehicle left OFFBOARD: it reports POSCTL (the pilot's mode: an RC override)", "vehicle")
    assert res.safe_action_ack is None and "not sent (the pilot has control)" in res.message
    assert f.vehicle.mode == px4.POSCTL and f.vehicle.armed
    assert not any(cmd == px4.MAV_CMD_DO_SET_MODE and t_ms > 1000 * f.t_inject for cmd, t_ms in f.vehicle.command_log)


# ------------------------------------------------------------------ disarmed, rebooted
def test_a_disarm_is_detected_within_100ms(short_plan, monkeypatch):
    f, res = _fly(short_plan, monkeypatch, lambda f: f.gcs_command(px4.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0))
    _detected(f, res, "vehicle disarmed", "vehicle")
    assert not f.vehicle.armed


def test_a_reboot_is_detected_within_100ms(short_plan, monkeypatch):
    f, res = _fly(short_plan, monkeypatch, lambda f: f.vehicle.reboot())
    assert f.t_inject is not None and res.status is FlightStatus.FAULT, res.events
    assert ("vehicle restarted" in res.fault) or ("vehicle disarmed (it reports POSCTL" in res.fault), res.fault
    print(f"\nreboot: detected after {1000 * (res.fault_t - f.t_inject):.0f} ms (vehicle time): {res.fault}")
    assert 0.0 <= res.fault_t - f.t_inject <= DETECT_WITHIN_S, res.fault
    assert not f.vehicle.armed


# ------------------------------------------------------------------ the uplink
@pytest.mark.parametrize("mode, after_s", [("position", TAKEOFF_S)] + [("attitude", TAKEOFF_S + k * 0.004) for k in range(3)])
def test_uplink_loss_is_detected_from_the_vehicles_reports_within_100ms(short_plan, monkeypatch, mode, after_s):
    """The vehicle stops hearing us while its telemetry keeps arriving: its COMMAND_ACKs stop. Detected within 100 ms,
    long before its own offboard-loss failsafe (COM_OF_LOSS_T, 1 s) and before any tracking error. Attitude mode: cut
    at each of the three 4 ms ticks of one 12 ms request period (position mode asks every 10 ms tick)."""

    f, res = _fly(short_plan, monkeypatch, Flight.cut_uplink, after_s=after_s, mode=mode)
    _detected(f, res, "uplink lost", "vehicle")
    # the safe action cannot reach it (retried, unanswered); once the setpoints stop its own failsafe holds it
    assert res.safe_action_ack is None and f.uplink_dropped > 0
    lost = [t for t, e in f.vehicle.events if e.startswith("offboard lost")]
    assert lost and lost[0] > res.fault_t and f.vehicle.mode == px4.HOLD and f.vehicle.armed, f.vehicle.events


def test_a_dead_link_is_link_stale_not_uplink(short_plan, monkeypatch):
    """Both directions dead: the link monitor's verdict (nothing from the vehicle), not the uplink's."""

    f, res = _fly(short_plan, monkeypatch, Flight.cut_link)
    _detected(f, res, "link stale", "link")


# ------------------------------------------------------------------ fail closed on NaN
def _nan_plan(plan, field: str):
    import dataclasses

    a = getattr(plan, field).copy()
    a[:] = np.nan
    return dataclasses.replace(plan, **{field: a})


@pytest.mark.parametrize("field", ["r_q", "q_n"])
def test_a_plan_with_nan_tubes_is_refused_before_take_off(short_plan, monkeypatch, field):
    f, res = _fly(_nan_plan(short_plan, field), monkeypatch)
    assert res.status is FlightStatus.PREFLIGHT_FAILED and "not all finite" in res.message, res.message
    assert f.vehicle.sp_count == 0 and not f.vehicle.armed


@pytest.mark.parametrize("field", ["r_q", "q_n"])
def test_tracking_monitor_fails_closed_on_a_nan_tube(short_plan, field):
    mon = TrackingMonitor(MonitorConfig(), _nan_plan(short_plan, field))
    mon.update(1.0, 0.5, short_plan.tube_at(0.5)[0])       # exactly on the nominal path
    assert mon.check(1.0) is not None and "not finite" in mon.fault and mon.worst_ratio == np.inf


def test_tracking_monitor_fails_closed_on_a_nan_position(short_plan):
    mon = TrackingMonitor(MonitorConfig(), short_plan)
    mon.update(1.0, 0.5, np.array([np.nan, 0.0, 1.0]))
    assert mon.check(1.0) is not None and "tracking error" in mon.fault
    take = TrackingMonitor(MonitorConfig(), short_plan)
    take.update_takeoff(1.0, 0.3, np.array([0.0, np.nan, 0.5]), np.zeros(3), 0.0)
    assert take.check(1.0) is not None and "take-off" in take.fault


def test_tracking_monitor_takeoff_bounds():
    cfg = MonitorConfig(takeoff_tracking_m=0.3)
    start_z, ref = 0.0, np.array([0.0, 0.0, 0.8])
    lagging = TrackingMonitor(cfg, None)
    lagging.update_takeoff(0.0, 0.5, np.array([0.1, -0.1, 0.05]), ref, start_z)   # still near the ground: a lag, allowed
    assert lagging.check(0.0) is None and lagging.takeoff_worst_m == pytest.approx(0.1)
    for pos in ([0.35, 0.0, 0.5], [0.0, 0.0, 1.15], [0.0, 0.0, -0.35]):         # sideways, above the reference, below the start
        m = TrackingMonitor(cfg, None)
        m.update_takeoff(0.0, 0.5, np.array(pos), ref, start_z)
        assert m.check(0.0) is not None, pos


def test_link_and_mocap_monitors_fail_closed_on_nan():
    link = LinkMonitor(MonitorConfig())
    link.delay(1.0, float("nan"))
    assert link.check(1.0) is not None and "telemetry delayed" in link.fault
    mocap = MocapMonitor(MonitorConfig())
    mocap.update(1.0, np.array([0.0, np.nan, 1.0]), np.array([1.0, 0.0, 0.0, 0.0]))
    assert mocap.check(1.0) is not None and "not finite" in mocap.fault


@pytest.mark.parametrize("kw", [dict(tracking_k=float("nan")), dict(tracking_k=-1.0), dict(tracking_margin_m=float("inf")),
                                dict(link_stale_s=float("nan")), dict(state_delay_s=0.0), dict(vehicle_answer_s=float("nan")),
                                dict(takeoff_tracking_m=-0.1), dict(loss_count=0), dict(mocap_frozen_frames=2.5),
                                dict(safe_action="pray")])
def test_monitor_config_refuses_thresholds_that_switch_a_monitor_off(kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        MonitorConfig(**kw)


# ------------------------------------------------------------------ the vehicle monitor on its own
def _heartbeat(mode: int, armed: bool):
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    m = mavlink.MAVLink_heartbeat_message(px4.MAV_TYPE_QUADROTOR, px4.MAV_AUTOPILOT_PX4,
                                          px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (px4.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0),
                                          mode, px4.MAV_STATE_ACTIVE, 3)
    return mav.decode(bytearray(m.pack(mav)))


def _ack(cmd: int, target=(255, 190)):
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    return mav.decode(bytearray(mavlink.MAVLink_command_ack_message(cmd, 0, 0, 0, *target).pack(mav)))


def test_vehicle_monitor_waits_for_the_vehicle_to_confirm_offboard():
    """A HEARTBEAT that left before the switch (still POSCTL) is not a fault; no confirmation within 100 ms is."""
    vm = VehicleMonitor(MonitorConfig(vehicle_confirm_s=0.1), 255, 190)
    vm.expect(0.0)
    for t in np.arange(0.01, 0.42, 0.01):                          # heard all along, still POSCTL and disarmed
        vm.update(float(t), _heartbeat(px4.POSCTL, False))
        if t > 0.3:
            vm.update(float(t), _ack(px4.MAV_CMD_REQUEST_MESSAGE))
        if abs(t - 0.3) < 1e-9:
            assert vm.check(0.3) is None and not vm.confirmed  # nothing asked yet (the bridge was busy): no verdict
            vm.polled(0.3)
        if abs(t - 0.35) < 1e-9:
            assert vm.check(0.35) is None
    assert vm.check(0.41) is not None and "did not report OFFBOARD and armed" in vm.fault and "POSCTL, disarmed" in vm.fault
    ok = VehicleMonitor(MonitorConfig(), 255, 190)
    ok.expect(0.0)
    ok.update(0.01, _heartbeat(px4.OFFBOARD, True))
    assert ok.check(0.5) is None and ok.confirmed
    ok.update(0.6, _heartbeat(px4.OFFBOARD, False))
    assert ok.check(0.6) == "vehicle disarmed (it reports OFFBOARD, disarmed)" and ok.fault_t == 0.6


def test_vehicle_monitor_windows_follow_the_link_staleness_unless_set():
    assert (MonitorConfig().answer_s, MonitorConfig().confirm_s) == (0.06, 0.12)
    assert (MonitorConfig(link_stale_s=0.25).answer_s, MonitorConfig(link_stale_s=0.25).confirm_s) == (0.25, 0.5)
    assert (MonitorConfig(vehicle_answer_s=0.03).answer_s, MonitorConfig(vehicle_confirm_s=0.2).confirm_s) == (0.03, 0.2)


def test_vehicle_monitor_uplink_needs_our_acks_and_a_live_downlink():
    cfg = MonitorConfig(vehicle_answer_s=0.05)
    hb = _heartbeat(px4.OFFBOARD, True)

    def heard(vm, t0, t1, step=0.01):
        for t in np.arange(t0, t1 + 1e-9, step):
            vm.update(float(t), hb)

    vm = VehicleMonitor(cfg, 255, 190)
    vm.expect(0.0)
    heard(vm, 0.0, 0.02)
    vm.polled(0.02)
    heard(vm, 0.03, 0.05)
    vm.update(0.05, _ack(px4.MAV_CMD_REQUEST_MESSAGE, target=(250, 190)))   # another GCS's answer: not ours
    vm.polled(0.06)
    heard(vm, 0.06, 0.07)
    assert vm.check(0.07) is None                                          # 50 ms unanswered: not yet
    heard(vm, 0.08, 0.08)
    assert vm.check(0.08) is not None and vm.fault.startswith("uplink lost") and vm.answers == 0

    stalled = VehicleMonitor(cfg, 255, 190)                                 # the vehicle stalls 60 ms, then catches up
    stalled.expect(0.0)
    heard(stalled, 0.0, 0.02)
    stalled.polled(0.02)
    heard(stalled, 0.08, 0.09, 0.002)                                       # its streams resume first ...
    assert stalled.check(0.09) is None
    stalled.update(0.092, _ack(px4.MAV_CMD_REQUEST_MESSAGE))                # ... then it answers what queued
    assert stalled.answers == 1 and stalled.pending_since is None and stalled.answer_wait_max_s == pytest.approx(0.072)
    stalled.polled(0.1)                                                     # a later stall hides a real uplink loss:
    heard(stalled, 0.1, 0.1)
    heard(stalled, 0.2, 0.25)                                               # back at 0.2, never answering
    assert stalled.check(0.25) is None
    heard(stalled, 0.26, 0.27)
    assert stalled.check(0.27) is not None and "for 70 ms" in stalled.fault   # judged from its return

    quiet = VehicleMonitor(cfg, 255, 190)
    quiet.expect(0.0)
    quiet.update(0.0, hb)
    quiet.polled(0.0)
    assert quiet.check(0.2) is None                                          # nothing heard for 200 ms: the link monitor's
    unconfirmed = VehicleMonitor(MonitorConfig(vehicle_confirm_s=0.1), 255, 190)
    unconfirmed.expect(0.0)
    unconfirmed.polled(0.0)
    posctl = _heartbeat(px4.POSCTL, True)
    for t in np.arange(0.15, 0.265, 0.01):                                   # silent 150 ms, then heard (answering)
        unconfirmed.update(float(t), posctl)
        unconfirmed.update(float(t), _ack(px4.MAV_CMD_REQUEST_MESSAGE))
        if abs(t - 0.24) < 1e-9:
            assert unconfirmed.check(0.24) is None                           # 90 ms heard: not yet
    assert unconfirmed.check(0.26) is not None and "did not report OFFBOARD" in unconfirmed.fault

    slow = VehicleMonitor(cfg, 255, 190, tick_s=0.05)                        # a 20 Hz bridge reads every 50 ms
    slow.expect(0.0)
    heard(slow, 0.0, 0.05, 0.05)
    slow.polled(0.05)
    heard(slow, 0.1, 0.15, 0.05)
    assert slow.check(0.15) is not None and slow.fault.startswith("uplink lost")


def test_sil_vehicle_refuses_a_heartbeat_interval_as_px4_does():
    from sitl_harness import Lockstep

    with Lockstep() as ls:
        assert ls.command(px4.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 20_000) == px4.MAV_RESULT_FAILED
        assert ls.command(px4.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 20_000) == px4.MAV_RESULT_ACCEPTED
        n = sum(m.get_type() == "HEARTBEAT" for m in ls.received)
        ls.run(2.0)
        assert sum(m.get_type() == "HEARTBEAT" for m in ls.received) - n in (2, 3)                       # still 1 Hz
        assert ls.request(0).custom_mode == px4.HOLD                             # but on request at once (boot mode Hold, as PX4)
