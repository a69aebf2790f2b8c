import math

import numpy as np
import pytest

from flightsamp.bridge import frames
from flightsamp.dynamics.quadrotor import rotation_matrix


def _rand_quat(rng):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def test_enu_ned_round_trip_and_axes():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(50, 3))
    assert np.allclose(frames.ned_to_enu(frames.enu_to_ned(v)), v)
    assert frames.enu_to_ned([1.0, 0.0, 0.0]).tolist() == [0.0, 1.0, 0.0]   # east is NED y
    assert frames.enu_to_ned([0.0, 0.0, 1.0]).tolist() == [0.0, 0.0, -1.0]  # up is −down
    assert np.allclose(frames.frd_to_flu(frames.flu_to_frd(v)), v)


def test_quaternion_conversion_matches_matrices():
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = _rand_quat(rng)
        R = np.array(rotation_matrix(tuple(q)))
        qn = frames.quat_enu_flu_to_ned_frd(q)
        Rn = np.array(rotation_matrix(tuple(qn)))
        assert np.allclose(Rn, frames.T_ENU_NED @ R @ frames.T_FLU_FRD, atol=1e-12)
        back = frames.quat_ned_frd_to_enu_flu(qn)
        assert np.allclose(np.array(rotation_matrix(tuple(back))), R, atol=1e-12)
        # a body vector mapped to the world agrees in both conventions
        b = rng.normal(size=3)
        assert np.allclose(Rn @ frames.flu_to_frd(b), frames.enu_to_ned(R @ b), atol=1e-12)


@pytest.mark.parametrize("yaw", [0.0, 0.3, math.pi / 2, -2.5, 3.1])
def test_yaw_conversion_agrees_with_quaternion(yaw):
    q = np.array([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)])
    qn = frames.quat_enu_flu_to_ned_frd(q)
    yaw_ned = math.atan2(2 * (qn[0] * qn[3] + qn[1] * qn[2]), 1 - 2 * (qn[2] ** 2 + qn[3] ** 2))
    assert float(frames.wrap_angle(yaw_ned - frames.yaw_enu_to_ned(yaw))) == pytest.approx(0.0, abs=1e-12)
    assert float(frames.wrap_angle(frames.yaw_ned_to_enu(frames.yaw_enu_to_ned(yaw)) - yaw)) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("mode, names", [("position", ("LOCAL_POSITION_NED", "ATTITUDE_QUATERNION")), ("attitude", ("ODOMETRY",))])
def test_vehicle_telemetry_read_back_by_the_bridge_is_the_true_state(short_plan, mode, names):
    """ODOMETRY (velocity in body FRD, child_frame_id 12), LOCAL_POSITION_NED and ATTITUDE_QUATERNION as the SIL vehicle
    sends them, parsed by the bridge: the vehicle's ENU/FLU state comes back, for a tilted, turned, moving vehicle."""
    from flightsamp.sim.sitl.vehicle import SitlVehicle

    from flightsamp.bridge.clock import ManualClock
    from flightsamp.bridge.flight_config import FlyConfig
    from flightsamp.bridge.fly import Bridge
    from flightsamp.bridge.link import Link

    rng = np.random.default_rng(5)
    v = SitlVehicle(clock=ManualClock())
    b = Bridge(short_plan, Link.open("udpin://127.0.0.1:0"), FlyConfig(mode=mode))
    try:
        def vehicle_state():
            q = _rand_quat(rng)
            v.plant.x[0:3], v.plant.x[3:6], v.plant.x[6:10], v.plant.x[10:13] = rng.normal(size=3), rng.normal(size=3), q, rng.normal(size=3)
            return v.plant.x.copy()

        def send(names_):
            for name in names_:
                b._handle(b.link.mav.decode(bytearray(v._message(name).pack(v.link.mav))), 0.0)

        others = [n for n in ("ODOMETRY", "LOCAL_POSITION_NED", "ATTITUDE_QUATERNION") if n not in names]
        for _ in range(10):
            x = vehicle_state()
            send(names)
            vehicle_state()
            send(others)        # parsed (and checked) but not the mode's state source: the state stays the first one
            assert np.allclose(b.pos_enu, x[0:3], atol=1e-5) and np.allclose(b.vel_enu, x[3:6], atol=1e-5), mode
            assert np.allclose(np.array(rotation_matrix(tuple(b.quat_enu))), np.array(rotation_matrix(tuple(x[6:10]))), atol=1e-5), mode
            assert np.allclose(b.omega_flu, x[10:13], atol=1e-5), mode
        assert b.result.telemetry_rejected == 0
    finally:
        b.link.close()
        v.stop()


def test_scalar_quaternion_swap_is_the_array_map():
    rng = np.random.default_rng(5)
    for _ in range(200):
        q = rng.normal(size=4) * rng.uniform(0.5, 2.0)
        ref = frames.quat_enu_flu_to_ned_frd(q)
        assert np.allclose(frames.quat_frame_swap(*q.tolist()), ref, atol=1e-12)
        assert np.allclose(frames.quat_frame_swap(*ref.tolist()), q / np.linalg.norm(q) * np.sign(q[0]), atol=1e-12)
    with pytest.raises(ValueError):
        frames.quat_frame_swap(float("nan"), 0.0, 0.0, 1.0)
