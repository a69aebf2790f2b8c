"""The SIL vehicle's PX4 behaviours in lockstep (vehicle time moves only in the test): OFFBOARD and arming need a
recent setpoint (PX4's offboard check), arming without RC as PX4 v1.15 (COM_RC_IN_MODE, stick modes, STATUSTEXT,
the pre-arm bit), the default stream rates and SET_MESSAGE_INTERVAL, ESTIMATOR_STATUS's vision-fusion flags, INT32
parameters bytewise, the COM_OF_LOSS_T failsafe and its COM_OBL_RC_ACT actions."""

import numpy as np
import pytest
from flightsamp.sim.sitl.vehicle_config import VehicleConfig
from sitl_harness import Lockstep, hover_setpoint

from flightsamp.bridge import px4
from flightsamp.bridge.clock import ManualClock
from flightsamp.bridge.link import mavlink

SP = hover_setpoint(1.0)


def test_offboard_needs_a_recent_setpoint_as_px4s_offboard_check():
    """PX4 (HealthAndArmingChecks/checks/offboardCheck.cpp) takes the offboard signal as present while the last setpoint
    is younger than COM_OF_LOSS_T: one setpoint is enough (MAVSDK's documented flow relies on it, and PX4 v1.15.4 SITL
    accepted it), a stream that stopped COM_OF_LOSS_T ago is not. This replaces the SIL vehicle's former rule (0.5 s of
    stream before the switch), which was stricter than PX4 and refused MAVSDK's flow."""
    with Lockstep() as ls:
        ls.run(0.2)
        assert ls.set_mode(px4.OFFBOARD) == px4.MAV_RESULT_DENIED            # nothing streamed yet
        ls.deliver(ls.setpoint_message(SP))                                 # one setpoint, now
        ls.run(0.1)
        assert ls.set_mode(px4.OFFBOARD) == px4.MAV_RESULT_ACCEPTED         # 0.1 s old < COM_OF_LOSS_T (1 s)
        assert ls.next_heartbeat().custom_mode == px4.OFFBOARD
        assert ls.set_mode(px4.HOLD) == px4.MAV_RESULT_ACCEPTED
        ls.run(0.6, SP)
        ls.run(1.05)                                                        # the stream stopped 1.05 s ago: lost
        assert ls.set_mode(px4.OFFBOARD) == px4.MAV_RESULT_DENIED
        assert ls.set_param("COM_OF_LOSS_T", 2.0) == pytest.approx(2.0)     # the same age within a longer COM_OF_LOSS_T
        assert ls.set_mode(px4.OFFBOARD) == px4.MAV_RESULT_ACCEPTED
        assert ls.vehicle.mode == px4.OFFBOARD and not ls.vehicle.armed


def test_arming_in_offboard_needs_a_recent_setpoint():
    with Lockstep() as ls:
        ls.run(0.6, SP)
        assert ls.set_mode(px4.OFFBOARD) == px4.MAV_RESULT_ACCEPTED
        ls.run(1.2)                                                         # stream gone; disarmed, so no failsafe
        assert ls.vehicle.mode == px4.OFFBOARD
        assert ls.command(px4.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == px4.MAV_RESULT_DENIED
        assert ls.vehicle.statustexts[-1][1] == "Preflight Fail: offboard control signal lost"
        ls.deliver(ls.setpoint_message(SP))
        assert ls.command(px4.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == px4.MAV_RESULT_ACCEPTED


def _hello(ls) -> None:
    """A ground station's HEARTBEAT: the vehicle latches the client and streams to it."""
    ls.deliver(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 4))


def _statustexts(ls) -> list[str]:
    return [m.text for m in ls.received if m.get_type() == "STATUSTEXT"]


def test_arming_without_rc_as_px4_v1_15():
    """PX4 v1.15.4 SITL, measured: without RC arming needs COM_RC_IN_MODE 4, and then is refused in a mode flown on
    sticks ("No manual control input") and accepted in Hold (the boot mode); SYS_STATUS's pre-arm bit follows."""
    with Lockstep() as ls:
        _hello(ls)
        ls.run(0.5)
        assert ls.vehicle.mode == px4.HOLD                                  # boot mode
        sys_status = [m for m in ls.received if m.get_type() == "SYS_STATUS"][-1]
        assert sys_status.onboard_control_sensors_health & 0x10000000      # MAV_SYS_STATUS_PREARM_CHECK
        assert not sys_status.onboard_control_sensors_present & 0x10000    # no RC receiver
        assert "Ready for takeoff!" in _statustexts(ls)
        assert ls.set_param("COM_RC_IN_MODE", 3) == 3                       # PX4's default: RC expected
        assert ls.command(px4.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == px4.MAV_RESULT_DENIED
        assert ls.vehicle.statustexts[-1][1] == "Preflight Fail: No manual control input"   # sent as STATUSTEXT
        ls.run(0.3)
        sys_status = [m for m in ls.received if m.get_type() == "SYS_STATUS"][-1]
        assert not sys_status.onboard_control_sensors_health & 0x10000000
        assert ls.set_param("COM_RC_IN_MODE", 4) == 4
        assert ls.set_mode(px4.POSCTL) == px4.MAV_RESULT_ACCEPTED
        assert ls.command(px4.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == px4.MAV_RESULT_DENIED   # Position needs sticks
        assert not ls.vehicle.armed
        assert ls.set_mode(px4.HOLD) == px4.MAV_RESULT_ACCEPTED
        assert ls.command(px4.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == px4.MAV_RESULT_ACCEPTED
        assert ls.vehicle.armed


def test_default_stream_rates_are_px4s_onboard_link_and_set_message_interval_changes_them():
    from flightsamp.sim.sitl.vehicle_config import DEFAULT_STREAMS

    with Lockstep() as ls:
        _hello(ls)
        ls.run(0.1)
        ls.received.clear()
        ls.run(2.0)
        counts = {}
        for m in ls.received:
            counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
        for name, hz in {"HEARTBEAT": 1, "ATTITUDE": 100, "ATTITUDE_QUATERNION": 50, "HIGHRES_IMU": 50,
                         "LOCAL_POSITION_NED": 30, "ODOMETRY": 30, "TIMESYNC": 10, "POSITION_TARGET_LOCAL_NED": 10,
                         "ATTITUDE_TARGET": 10, "EXTENDED_SYS_STATE": 5, "SYS_STATUS": 5}.items():
            assert DEFAULT_STREAMS[name] == hz
            assert abs(counts.get(name, 0) - 2 * hz) <= 1, (name, counts.get(name))
        assert "ESTIMATOR_STATUS" not in counts                             # on request only
        assert ls.command(px4.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ODOMETRY, 4000) == px4.MAV_RESULT_ACCEPTED
        assert ls.command(px4.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS, 200_000) == px4.MAV_RESULT_ACCEPTED
        ls.received.clear()
        ls.run(1.0)
        n = lambda t: sum(m.get_type() == t for m in ls.received)  # noqa: E731
        assert abs(n("ODOMETRY") - 250) <= 1 and abs(n("ESTIMATOR_STATUS") - 5) <= 1


def test_estimator_status_reports_vision_fusion_only_when_ekf2_ev_ctrl_fuses_it_and_vision_arrives():
    from flightsamp.sim.sitl.estimator import EST_CONST_POS_MODE, EST_POS_HORIZ_REL

    def vision(ls):
        x = ls.vehicle.plant.x
        return mavlink.MAVLink_vision_position_estimate_message(int(ls.t * 1e6), float(x[1]), float(x[0]), float(-x[2]), 0, 0, 0)

    def flags(ls, with_vision: bool) -> int:
        for _ in range(30):                                                 # 0.6 s at 50 Hz
            if with_vision:
                ls.deliver(vision(ls))
            ls.run(0.02)
        return ls.request(mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS).flags

    with Lockstep() as ls:
        f = flags(ls, False)
        assert f & EST_CONST_POS_MODE and not f & EST_POS_HORIZ_REL         # no vision: no horizontal aiding
        f = flags(ls, True)
        assert f & EST_POS_HORIZ_REL and not f & EST_CONST_POS_MODE         # EKF2_EV_CTRL 15 and vision: fused
        assert ls.set_param("EKF2_EV_CTRL", 0) == 0                         # PX4's default: nothing fused
        f = flags(ls, True)
        assert f & EST_CONST_POS_MODE and not f & EST_POS_HORIZ_REL


def test_int32_parameters_travel_bytewise_as_px4_sends_them():
    """PX4 puts an INT32's bytes in PARAM_VALUE's float field (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)."""
    import struct

    with Lockstep() as ls:
        ls.run(0.05)
        ls.deliver(mavlink.MAVLink_param_request_read_message(1, 1, b"COM_OBL_RC_ACT", -1))
        ans = None
        for _ in range(40):
            ans = next((m for m in ls.client.recv(0.05) if m.get_type() == "PARAM_VALUE"), None)
            if ans is not None:
                break
        assert ans is not None and ans.param_type == 6
        assert struct.unpack("<i", struct.pack("<f", ans.param_value))[0] == 0 and ans.param_id == "COM_OBL_RC_ACT"
        assert ls.set_param("COM_OBL_RC_ACT", 4) == 4 and ls.vehicle.params["COM_OBL_RC_ACT"][0] == 4
        ls.deliver(mavlink.MAVLink_param_set_message(1, 1, b"COM_OBL_RC_ACT", 4.0, 9))   # the float 4.0: 1082130432
        assert ls.vehicle.params["COM_OBL_RC_ACT"][0] == 4 and "PARAM_SET refused" in ls.vehicle.events[-1][1]
        caps = ls.request(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION).capabilities
        assert caps & 16 and caps & 2                                       # PARAM_ENCODE_BYTEWISE, PARAM_FLOAT


@pytest.mark.parametrize("action, loss_t, expect", [
    (4, 0.5, "land"), (5, 0.3, "hold"), (0, 0.3, "hold"), (7, 0.4, "disarm"),
])
def test_offboard_loss_failsafe_after_com_of_loss_t(action, loss_t, expect):
    with Lockstep(VehicleConfig(start_pos_enu=(0.0, 0.0, 0.0))) as ls:
        assert ls.set_param("COM_OF_LOSS_T", loss_t) == pytest.approx(loss_t)
        assert ls.set_param("COM_OBL_RC_ACT", action) == action
        ls.run(0.6, SP)
        assert ls.set_mode(px4.OFFBOARD) == px4.MAV_RESULT_ACCEPTED
        assert ls.command(px4.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == px4.MAV_RESULT_ACCEPTED
        ls.run(2.0, SP)                                                     # take off towards 1 m
        assert ls.vehicle.plant.x[2] > 0.5 and ls.vehicle.mode == px4.OFFBOARD
        t_last = ls.vehicle.sp_last_t
        lost = ls.run_until(lambda: ls.vehicle.mode != px4.OFFBOARD or not ls.vehicle.armed, max_s=loss_t + 0.5)
        h = ls.vehicle.plant.h
        assert lost is not None, ls.vehicle.events
        # PX4: the failsafe fires once the stream is older than COM_OF_LOSS_T — not earlier, and within one step after
        assert loss_t < lost - t_last <= loss_t + 2 * h + 1e-9
        assert any(text == f"offboard lost: {px4.OFFBOARD_LOSS_ACTIONS[action]}" for _, text in ls.vehicle.events)
        hb = ls.request(0)                                                  # HEARTBEAT now (REQUEST_MESSAGE)
        if expect == "land":
            assert ls.vehicle.mode == px4.LAND and hb.custom_mode == px4.LAND and hb.base_mode & px4.MAV_MODE_FLAG_SAFETY_ARMED
            assert ls.run_until(lambda: not ls.vehicle.armed, 3.0) is not None
            assert ls.vehicle.plant.on_ground and ls.vehicle.events[-1][1] == "disarmed (landed)"   # landed, disarmed itself
        elif expect == "hold":
            assert ls.vehicle.mode == px4.HOLD and hb.custom_mode == px4.HOLD
            z = ls.vehicle.plant.x[2]
            ls.run(1.0)
            assert abs(ls.vehicle.plant.x[2] - z) < 0.05 and ls.vehicle.armed              # holds where it was
        else:
            assert not ls.vehicle.armed and not hb.base_mode & px4.MAV_MODE_FLAG_SAFETY_ARMED


def test_sil_plant_compiled_dynamics_equal_the_rigid_body_model():
    """The vehicle's physics calls the compiled trace of flightsamp.sim.rigid_body.dynamics: the same numbers, bit for bit."""
    from flightsamp.sim.rigid_body import dynamics
    from flightsamp.sim.sitl.plant import Plant, VehicleModel

    p = Plant(VehicleModel(), (0.0, 0.0, 1.0), 0.3)
    rng = np.random.default_rng(4)
    for _ in range(50):
        x = p.x + rng.normal(0.0, 0.5, 13)
        x[6:10] /= np.linalg.norm(x[6:10])
        w = rng.uniform(0.0, 9000.0, 4)
        assert np.array_equal(p._f(x, w), np.array(dynamics(tuple(x), tuple(w), p.b)))


class _StallClock(ManualClock):
    """A ManualClock for the vehicle's real-time loop (``SitlVehicle._run``) run in the test's own thread: once
    :meth:`stop_when_caught_up` is called, the loop is told to stop when its physics has reached the clock."""

    vehicle = None

    def stop_when_caught_up(self, vehicle) -> None:
        self.vehicle = vehicle

    def now(self) -> float:
        v = self.vehicle
        if v is not None and v.plant.t + v.plant.h > self._t + 1e-12:
            v._stop.set()
        return self._t


def _fly_offboard_then_stall(stall_s: float, stream: bool):
    """Take off in OFFBOARD (lockstep), then stall the vehicle's real-time loop for ``stall_s`` of clock time while the
    companion streams setpoints at 20 Hz (``stream``) or sends nothing; the loop then resumes and catches up."""
    clock = _StallClock()
    ls = Lockstep(VehicleConfig(start_pos_enu=(0.0, 0.0, 0.0)), clock=clock)
    ls.run(0.6, SP)
    assert ls.set_mode(px4.OFFBOARD) == px4.MAV_RESULT_ACCEPTED
    assert ls.command(px4.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == px4.MAV_RESULT_ACCEPTED
    ls.run(2.0, SP)
    assert ls.vehicle.mode == px4.OFFBOARD and ls.vehicle.plant.x[2] > 0.5
    t_stall, count = ls.t, ls.vehicle.sp_count
    for _ in range(int(round(stall_s / 0.05))):          # the vehicle does not run: whatever is sent waits in its socket
        clock.advance(0.05)
        if stream:
            ls.client.send(ls.setpoint_message(SP))
    clock.stop_when_caught_up(ls.vehicle)
    ls.vehicle._run()                                     # the loop resumes; returns once physics reached the clock
    assert clock.now() - ls.vehicle.plant.h < ls.t <= clock.now() + 1e-9 and "vehicle crashed" not in str(ls.vehicle.events)
    return ls, t_stall, count


def test_setpoints_queued_during_a_host_stall_count_as_received():
    """PX4's MAVLink receiver stamps a setpoint when it takes it, independently of the rest of the autopilot: setpoints
    that waited in the socket during a 1.5 s stall of the vehicle's loop (> COM_OF_LOSS_T, 1 s) are read before the
    physics steps across the gap and count as received at the end of the stall: no offboard-loss failsafe."""
    ls, t_stall, count = _fly_offboard_then_stall(1.5, stream=True)
    with ls:
        v = ls.vehicle
        assert not any(text.startswith("offboard lost") for _, text in v.events), v.events
        assert v.mode == px4.OFFBOARD and v.armed and abs(v.plant.x[2] - 1.0) < 0.2
        assert v.sp_count == count + 30 and v.sp_last_t >= t_stall + 1.5 - v.plant.h


def test_offboard_loss_across_a_host_stall_still_fails_safe():
    """A stream that stopped before a stall of the vehicle's loop is lost COM_OF_LOSS_T after its last setpoint, as in
    lockstep: the catch-up steps the failsafe at every physics period (COM_OBL_RC_ACT 0 by default: position, held where it is)."""
    ls, t_stall, count = _fly_offboard_then_stall(1.5, stream=False)
    with ls:
        v = ls.vehicle
        lost = [t for t, text in v.events if text == "offboard lost: position"]
        assert v.sp_count == count and v.mode == px4.HOLD and v.armed
        assert len(lost) == 1 and 1.0 < lost[0] - v.sp_last_t <= 1.0 + 2 * v.plant.h + 1e-9, v.events
