"""The preflight gate (flightsamp/bridge/preflight.py) refuses, on the ground and in one line naming the fix, what PX4
users keep getting wrong: a setpoint stream that did not run > 2 Hz for 1 s before the OFFBOARD request, a vision
stream EKF2 does not fuse or does not follow, stream rates not granted, no TIMESYNC, failing pre-arm checks, a low
battery; and attitude mode scales its thrust by PX4's hover thrust. Flights in lockstep against the SIL vehicle."""

import dataclasses

import numpy as np
import pytest
from flightsamp.sim.sitl.lockstep import LockstepWorld, plan_vehicle
from flightsamp.sim.sitl.plant import VehicleModel
from flightsamp.sim.sitl.vehicle import SitlVehicle

from flightsamp.bridge import px4
from flightsamp.bridge.flight_config import FlightStatus, FlyConfig
from flightsamp.bridge.monitors import MonitorConfig
from flightsamp.bridge.preflight import GateConfig, PreflightGate

BASE = dict(hold_after_s=0.2, monitors=MonitorConfig(tracking_margin_m=0.5))


def _fly(plan, cfg=None, *, mocap=True, model=None, setup=None, **vehicle):
    m, vcfg = plan_vehicle(plan)
    vcfg = dataclasses.replace(vcfg, **vehicle)
    # parameters given: the vehicle keeps them (not the lab's EKF2 setup LockstepWorld applies by default)
    with LockstepWorld(model or m, vcfg, mocap=mocap, fuse_mocap="params" not in vehicle) as world:
        if setup is not None:
            setup(world)
        res = world.fly(plan, cfg or FlyConfig(**BASE))
        return res, world.vehicle


def _refused(res, vehicle, text):
    assert res.status is FlightStatus.PREFLIGHT_FAILED, res.events
    assert res.message.startswith("preflight: ") and "\n" not in res.message
    assert text in res.message or any(text in e for _, e in res.events), (res.message, res.events)
    assert not vehicle.armed and vehicle.mode != px4.OFFBOARD


# ------------------------------------------------------------------ our own setpoint stream
def test_setpoint_stream_must_run_above_2hz_for_a_second():
    g = PreflightGate(GateConfig())
    assert "not running" in g.setpoint_stream_refusal(0.0)
    for t in np.arange(0.0, 0.5, 0.02):
        g.setpoint_sent(float(t))
    assert "ran 0.50 s" in g.setpoint_stream_refusal(0.5)
    for t in np.arange(0.5, 1.2, 0.02):
        g.setpoint_sent(float(t))
    assert g.setpoint_stream_refusal(1.19) is None
    g.setpoint_sent(1.9)                                                   # a 0.7 s gap (< 2 Hz): the run starts anew
    assert "ran 0.00 s" in g.setpoint_stream_refusal(1.9)
    assert "not running" in g.setpoint_stream_refusal(2.5)                # stopped


def test_offboard_is_not_requested_after_a_short_stream(short_plan):
    res, v = _fly(short_plan, FlyConfig(stream_before_offboard_s=0.5, **BASE))
    _refused(res, v, "our setpoint stream ran 0.5")
    assert px4.MAV_CMD_DO_SET_MODE not in [c for c, _ in v.command_log]    # never asked


def test_a_slow_first_setpoint_send_does_not_cut_the_stream_short(short_plan, monkeypatch):
    """The gate measures the stream from its first setpoint, stamped once it is sent; on a loaded machine that first
    send takes a while (here 30 ms of clock time, lockstep): the bridge still streams its full second before it asks
    for OFFBOARD, instead of refusing its own stream 30 ms short and failing the flight."""
    from flightsamp.bridge.fly import Bridge

    tick = Bridge._stream_tick
    slow = {"first": True}

    def slow_first_send(self):
        if slow["first"] and self._pre_sp is not None:
            slow["first"] = False
            self.clock.sleep_until(self.clock.now() + 0.03)
        tick(self)

    monkeypatch.setattr(Bridge, "_stream_tick", slow_first_send)
    res, v = _fly(short_plan, FlyConfig(**BASE))
    assert not slow["first"]
    assert res.status is FlightStatus.COMPLETED, (res.message, res.events)


# ------------------------------------------------------------------ vision
def test_a_vision_stream_ekf2_ignores_is_refused(short_plan, monkeypatch):
    """EKF2_EV_CTRL says fuse, the mocap is forwarded at 100 Hz, but EKF2 drops every sample (as with timestamps it
    cannot map): ESTIMATOR_STATUS shows no horizontal aiding, and the gate says so."""
    monkeypatch.setattr(SitlVehicle, "_vision", lambda self, m: None)
    res, v = _fly(short_plan)
    _refused(res, v, "EKF2 does not fuse the vision (ESTIMATOR_STATUS flags")
    assert "EKF2_EV_CTRL" in res.message


def test_vision_fused_but_not_followed_by_the_local_position_is_refused(short_plan):
    """The mocap frame 0.5 m off the vehicle's (a calibration error): LOCAL_POSITION_NED does not follow the fed pose."""
    def offset(world):
        inner = world.mocap.next_frame

        def shifted(timeout_s=0.0):
            f = inner(timeout_s)
            return None if f is None else dataclasses.replace(f, pos=np.asarray(f.pos) + [0.5, 0.0, 0.0])

        world.mocap.next_frame = shifted

    res, v = _fly(short_plan, setup=offset)
    _refused(res, v, "LOCAL_POSITION_NED is 0.50 m from the pose we feed")


def test_vision_parameters_that_ignore_the_mocap_are_refused_before_the_gate(short_plan):
    res, v = _fly(short_plan, params={**plan_vehicle(short_plan)[1].params, "EKF2_EV_CTRL": (0.0, 6)})
    _refused(res, v, "EKF2_EV_CTRL = 0 does not fuse the vision")
    assert "EKF2 does not fuse the vision" in " ".join(e for _, e in res.events)   # and the gate sees it too


# ------------------------------------------------------------------ vehicle state
def test_stream_rate_not_granted_is_refused(short_plan):
    """Attitude mode asks ODOMETRY at 250 Hz; a link that caps streams at 100 Hz acknowledges and sends less."""
    res, v = _fly(short_plan, FlyConfig(mode="attitude", **BASE), max_stream_rate_hz=100.0)
    _refused(res, v, "ODOMETRY arrives at 100 Hz, asked 250 Hz")


def test_low_battery_is_refused(short_plan):
    res, v = _fly(short_plan, battery_pct=20)
    _refused(res, v, "battery at 20 % (below 30 %); charge or replace it")


def test_failing_prearm_checks_are_refused_with_px4s_reasons(short_plan):
    res, v = _fly(short_plan, params={**plan_vehicle(short_plan)[1].params, "COM_RC_IN_MODE": (3.0, 6)})
    _refused(res, v, "COM_RC_IN_MODE = 3 but the vehicle reports no RC receiver")
    assert any("PX4 reports its pre-arm checks failing; PX4 says: Preflight Fail: No manual control input" in e
               for _, e in res.events), res.events


def test_no_timesync_answer_is_refused(short_plan):
    def mute(world):
        world.vehicle.timesync.handle = lambda m: None

    res, v = _fly(short_plan, setup=mute)
    _refused(res, v, "no answer to our TIMESYNC requests")


# ------------------------------------------------------------------ a good flight, and attitude thrust
def test_lab_flight_passes_the_gate(short_plan):
    res, v = _fly(short_plan)
    assert res.status is FlightStatus.COMPLETED, res.events
    assert any(e == "vehicle gate ok: parameters, stream rates, TIMESYNC, pre-arm, battery, vision fused" for _, e in res.events)


def test_attitude_thrust_is_scaled_by_px4s_hover_thrust_not_our_model(short_plan):
    """A vehicle whose rotors give 30 % more than the plan's model (u_max): normalised thrust means another force. Its
    MPC_THR_HOVER (the hover thrust PX4 learns) is 0.36, not our model's 0.46; scaled by it the flight tracks the plan
    as on the nominal vehicle; scaled by our model's constant it would fly 30 % too much thrust and hold its height
off the plan by that excess over the height gain (0.3 m_n g / k_z)."""
    m, _ = plan_vehicle(short_plan)
    strong = VehicleModel(nominal=dataclasses.replace(m.nominal), gains=m.gains, u_max=1.3 * m.u_max)
    nominal, _ = _fly(short_plan, FlyConfig(mode="attitude", **BASE))
    res, v = _fly(short_plan, FlyConfig(mode="attitude", **BASE), model=strong)
    assert res.status is FlightStatus.COMPLETED, res.events
    h = v.params["MPC_THR_HOVER"][0]
    assert h == pytest.approx(0.4627 / 1.3, rel=1e-3)
    assert any(e.startswith(f"attitude thrust scaled by PX4's hover thrust MPC_THR_HOVER = {h:.3f}") for _, e in res.events)
    err = lambda r: float(np.max(np.abs(np.array(r.flown_pos)[:, 2] - 1.0)))   # noqa: E731 (the plan flies at 1 m)
    assert err(res) < 0.05 and abs(err(res) - err(nominal)) < 0.01, (err(res), err(nominal))


def test_a_prearm_bit_cleared_only_by_the_present_stick_mode_warns_and_the_flight_arms_in_offboard(short_plan):
    """PX4's pre-arm bit speaks of the present mode: in Position mode without RC it is clear, yet arming in OFFBOARD
    (what the bridge does) passes. The gate warns with PX4's reason and flies."""
    res, v = _fly(short_plan, setup=lambda w: w.vehicle._set_mode(px4.POSCTL, "a pilot's switch"))
    assert res.status is FlightStatus.COMPLETED, res.events
    assert any("pre-arm checks failing; PX4 says: Preflight Fail: No manual control input" in e and "present mode" in e
               for _, e in res.events), res.events
