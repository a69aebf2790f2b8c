"""The bridge's telemetry parser: PX4 messages (NED/FRD) back to the ENU/FLU state they encode, bad ones refused."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from flightsamp.bridge import frames, px4, telemetry
from flightsamp.bridge.link import mavlink

RNG = np.random.default_rng(5)


def _state():
    pos, vel, omega = RNG.normal(size=3), RNG.normal(size=3), RNG.normal(size=3)
    quat = Rotation.random(random_state=RNG.integers(1 << 30)).as_quat(scalar_first=True)
    return pos, vel, quat if quat[0] >= 0 else -quat, omega


def _same_rotation(a, b):
    return min(np.abs(a - b).max(), np.abs(a + b).max())


def test_local_position_and_attitude_round_trip():
    pos, vel, quat, omega = _state()
    p, v = frames.enu_to_ned(pos), frames.enu_to_ned(vel)
    lp = telemetry.local_position(mavlink.MAVLink_local_position_ned_message(0, *p, *v))
    np.testing.assert_allclose(lp.pos_enu, pos, atol=1e-6)
    np.testing.assert_allclose(lp.vel_enu, vel, atol=1e-6)
    q_ned, w_frd = frames.quat_enu_flu_to_ned_frd(quat), frames.flu_to_frd(omega)
    att = telemetry.attitude_quaternion(mavlink.MAVLink_attitude_quaternion_message(0, *q_ned, *w_frd))
    assert _same_rotation(att.quat_enu, quat) < 1e-6
    np.testing.assert_allclose(att.omega_flu, omega, atol=1e-6)


@pytest.mark.parametrize("child", [px4.MAV_FRAME_LOCAL_NED, 12])  # 12: MAV_FRAME_BODY_FRD, PX4's default
def test_odometry_round_trip_in_either_velocity_frame(child):
    pos, vel, quat, omega = _state()
    q_ned = frames.quat_enu_flu_to_ned_frd(quat)
    v_ned = frames.enu_to_ned(vel)
    if child != px4.MAV_FRAME_LOCAL_NED:  # the body FRD velocity PX4 sends: R_ned_frdᵀ v_ned
        v_ned = Rotation.from_quat(q_ned, scalar_first=True).inv().apply(v_ned)
    m = mavlink.MAVLink_odometry_message(0, px4.MAV_FRAME_LOCAL_NED, child, *frames.enu_to_ned(pos), list(q_ned), *v_ned,
                                         *frames.flu_to_frd(omega), [float("nan")] * 21, [float("nan")] * 21, 0, 0, 0)
    od = telemetry.odometry(m)
    np.testing.assert_allclose(od.pos_enu, pos, atol=1e-6)
    np.testing.assert_allclose(od.vel_enu, vel, atol=1e-5)
    assert _same_rotation(od.quat_enu, quat) < 1e-6
    np.testing.assert_allclose(od.omega_flu, omega, atol=1e-6)


def test_bad_telemetry_is_refused_in_one_line():
    with pytest.raises(ValueError, match="non-finite position"):
        telemetry.local_position(mavlink.MAVLink_local_position_ned_message(0, float("nan"), 0, 0, 0, 0, 0))
    with pytest.raises(ValueError, match="unit quaternion"):
        telemetry.attitude_quaternion(mavlink.MAVLink_attitude_quaternion_message(0, 3.0, 0, 0, 0, 0, 0, 0))
    m = mavlink.MAVLink_odometry_message(0, 8, px4.MAV_FRAME_LOCAL_NED, 0, 0, 0, [1.0, 0, 0, 0], 0, 0, 0, 0, 0, 0,
                                         [float("nan")] * 21, [float("nan")] * 21, 0, 0, 0)
    with pytest.raises(ValueError, match="expected LOCAL_NED"):
        telemetry.odometry(m)


def test_vehicle_stamps_mapped_onto_the_bridge_clock_and_delays_measured():
    """A vehicle clock 123.4 s behind the bridge's, a 2 ms transport delay and a random queueing delay on top: the
    fastest sample fixes the offset, each sample's measurement time comes back within the fastest one's delay, and
    the delays beyond it are what the queue added; a reboot (the stamps going back) starts over."""
    from flightsamp.bridge.clock import StampMap

    rng = np.random.default_rng(6)
    sm = StampMap()
    stamps = np.arange(0.0, 2.0, 0.01) + 5.0
    queue = rng.exponential(0.003, stamps.size)
    queue[17] = 0.0                                   # one sample travels with no queueing at all
    arrive = stamps + 123.4 + 0.002 + queue
    got = [sm.measured_at(s, a) for s, a in zip(stamps, arrive)]
    assert sm.offset_s == pytest.approx(123.402, abs=1e-9)
    np.testing.assert_allclose(np.array(got)[17:], stamps[17:] + 123.402, atol=1e-9)
    assert sm.last_delay_s == pytest.approx(queue[-1], abs=1e-9)
    sm.measured_at(0.01, arrive[-1] + 0.01)            # rebooted: boot time back to 0
    assert sm.offset_s == pytest.approx(arrive[-1], abs=1e-9) and sm.last_delay_s == 0.0


def test_link_monitor_faults_on_a_late_state_only_beyond_the_limit():
    from flightsamp.bridge.monitors import LinkMonitor, MonitorConfig

    mon = LinkMonitor(MonitorConfig(state_delay_s=0.1))
    mon.delay(1.0, 0.099)
    assert mon.check(1.0) is None
    mon.delay(1.01, 0.15)
    assert mon.check(1.01).startswith("telemetry delayed: a state sample arrived 150 ms late") and mon.fault_t == 1.01


def test_telemetry_carries_the_vehicle_stamp():
    lp = telemetry.local_position(mavlink.MAVLink_local_position_ned_message(12345, 0, 0, 0, 0, 0, 0))
    att = telemetry.attitude_quaternion(mavlink.MAVLink_attitude_quaternion_message(678, 1.0, 0, 0, 0, 0, 0, 0))
    od = telemetry.odometry(mavlink.MAVLink_odometry_message(9_876_543, px4.MAV_FRAME_LOCAL_NED, 12, 0, 0, 0, [1.0, 0, 0, 0],
                                                             0, 0, 0, 0, 0, 0, [float("nan")] * 21, [float("nan")] * 21, 0, 1, 100))
    assert (lp.time_s, att.time_s, od.time_s) == (12.345, 0.678, 9.876543)


def test_a_vehicle_restart_is_seen_in_the_odometry_stream_alone():
    """Attitude mode's state stream is ODOMETRY (the other two come at 10 Hz): its time_usec going back is a restart."""
    from flightsamp.bridge.monitors import LinkMonitor, MonitorConfig

    tx, rx = mavlink.MAVLink(None, 1, 1), mavlink.MAVLink(None, 255, 190)
    mon = LinkMonitor(MonitorConfig())
    nan21 = [float("nan")] * 21
    for k, t_us in enumerate((40_000_000, 40_004_000, 40_008_000, 4_000)):
        m = mavlink.MAVLink_odometry_message(t_us, px4.MAV_FRAME_LOCAL_NED, 12, 0, 0, 0, [1.0, 0, 0, 0], 0, 0, 0, 0, 0, 0,
                                             nan21, nan21, 0, 1, 100)
        mon.update(0.004 * k, rx.parse_buffer(m.pack(tx))[0])
        assert (mon.check(0.004 * k) is None) == (k < 3)
    assert mon.fault == "vehicle restarted (boot time 40008 -> 4 ms)"


def test_the_bridge_judges_late_states_only_while_its_own_loop_runs_on_them(short_plan):
    """Before the streaming loop the bridge reads between other work (preflight over every plan sample, the take-off
    leg, the plan written to the log): samples queue, on the ground, disarmed. Late then is no fault; late while the
    loop runs on the state is."""
    from flightsamp.bridge.flight_config import FlyConfig
    from flightsamp.bridge.fly import Bridge

    class Quiet:
        mav = None

        def send(self, msg):
            pass

    pos_mode = Bridge(short_plan, Quiet())          # position mode: PX4 closes the loop; a late state is only reported
    pos_mode.pos_enu, pos_mode.vel_enu = np.zeros(3), np.zeros(3)
    pos_mode._plan_t0 = 0.0                         # the streaming loop runs (plan time 0 long before these samples)
    pos_mode._state(10.0, 0.0)
    pos_mode._state(10.6, 0.1)
    assert pos_mode.link_mon.check(10.6) is None and pos_mode.stamps.last_delay_s == pytest.approx(0.5)
    b = Bridge(short_plan, Quiet(), FlyConfig(mode="attitude"))
    b.pos_enu, b.vel_enu = np.zeros(3), np.zeros(3)
    b._state(10.0, 0.0)                 # the offset: 10 s
    b._state(10.6, 0.1)                 # 0.5 s late, before the loop
    assert b.link_mon.check(10.6) is None
    b._plan_t0 = 0.0                    # the streaming loop starts
    b._state(10.75, 0.7)                # 50 ms late: within the 100 ms limit
    assert b.link_mon.check(10.75) is None
    b._state(11.0, 0.8)                 # 200 ms late, in the loop
    assert b.link_mon.check(11.0).startswith("telemetry delayed: a state sample arrived 200 ms late")
