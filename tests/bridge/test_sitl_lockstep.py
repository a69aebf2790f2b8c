"""The SIL vehicle's offboard rules in lockstep (vehicle time moves only in the test): OFFBOARD refused without a
setpoint stream, the COM_OF_LOSS_T failsafe and its COM_OBL_RC_ACT actions, as PX4 does them."""

import numpy as np
import pytest
from sitl_harness import Lockstep, hover_setpoint

from flightsamp.bridge import px4
from sim.sitl.vehicle import VehicleConfig

SP = hover_setpoint(1.0)


def test_offboard_refused_without_a_running_stream():
    with Lockstep() as ls:
        ls.run(0.2)
        assert ls.set_mode(px4.OFFBOARD) == px4.MAV_RESULT_DENIED            # nothing streamed yet
        ls.run(0.3, SP)                                                     # 0.3 s < offboard_min_stream_s (0.5 s)
        assert ls.set_mode(px4.OFFBOARD) == px4.MAV_RESULT_DENIED
        ls.run(0.3, SP)                                                     # 0.6 s of stream, fresh
        assert ls.set_mode(px4.OFFBOARD) == px4.MAV_RESULT_ACCEPTED
        assert ls.next_heartbeat().custom_mode == px4.OFFBOARD
        assert ls.set_mode(px4.POSCTL) == px4.MAV_RESULT_ACCEPTED
        ls.run(0.6, SP)
        ls.run(0.6)                                                         # the stream stopped 0.6 s ago: stale
        assert ls.set_mode(px4.OFFBOARD) == px4.MAV_RESULT_DENIED
        ls.run(0.3, SP)                                                     # a new stream starts its 0.5 s anew
        assert ls.set_mode(px4.OFFBOARD) == px4.MAV_RESULT_DENIED
        assert ls.vehicle.mode == px4.POSCTL and not ls.vehicle.armed


def test_arming_in_offboard_needs_the_stream():
    with Lockstep() as ls:
        ls.run(0.6, SP)
        assert ls.set_mode(px4.OFFBOARD) == px4.MAV_RESULT_ACCEPTED
        ls.run(1.2)                                                         # stream gone; disarmed, so no failsafe
        assert ls.vehicle.mode == px4.OFFBOARD
        assert ls.command(px4.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == px4.MAV_RESULT_DENIED
        ls.run(0.6, SP)
        assert ls.command(px4.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == px4.MAV_RESULT_ACCEPTED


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
    """The vehicle's physics calls the compiled trace of sim.rigid_body.dynamics: the same numbers, bit for bit."""
    from sim.rigid_body import dynamics
    from sim.sitl.plant import Plant, VehicleModel

    p = Plant(VehicleModel(), (0.0, 0.0, 1.0), 0.3)
    rng = np.random.default_rng(4)
    for _ in range(50):
        x = p.x + rng.normal(0.0, 0.5, 13)
        x[6:10] /= np.linalg.norm(x[6:10])
        w = rng.uniform(0.0, 9000.0, 4)
        assert np.array_equal(p._f(x, w), np.array(dynamics(tuple(x), tuple(w), p.b)))
