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
