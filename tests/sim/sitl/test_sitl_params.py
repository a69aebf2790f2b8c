"""The SIL vehicle's parameters are bounded by PX4's metadata (sim/sitl/params.py): a PARAM_SET that is out of range,
not finite, not an integer for an INT32, from a foreign system or unsigned on a signed link changes nothing — so the
offboard-loss failsafe cannot be switched off — and ``flightsamp sitl --com-of-loss-t`` refuses such values with
exit 2 and one line."""

import math

import pytest
from flightsamp.sim.sitl import params as px4_params
from flightsamp.sim.sitl.vehicle import SitlVehicle
from flightsamp.sim.sitl.vehicle_config import VehicleConfig
from sitl_harness import Lockstep, hover_setpoint

from flightsamp.bridge import px4
from flightsamp.bridge.link import Link, mavlink
from flightsamp.cli import main

KEY = bytes(range(32))


@pytest.mark.parametrize("name, value", [
    ("COM_OF_LOSS_T", -5.0), ("COM_OF_LOSS_T", 1e30), ("COM_OF_LOSS_T", 60.5), ("COM_OF_LOSS_T", math.inf),
    ("COM_OF_LOSS_T", math.nan), ("COM_OBL_RC_ACT", 8.0), ("COM_OBL_RC_ACT", -1.0), ("COM_OBL_RC_ACT", 2.5),
    ("EKF2_EV_CTRL", 16.0), ("EKF2_HGT_REF", 4.0), ("EKF2_EV_DELAY", 301.0), ("COM_RC_IN_MODE", 5.0),
])
def test_param_set_outside_px4_metadata_is_refused_and_answered_with_the_unchanged_value(name, value):
    with Lockstep() as ls:
        before = ls.vehicle.params[name][0]
        answer = ls.set_param(name, value)
        assert answer == before and ls.vehicle.params[name][0] == before
        assert ls.vehicle.params_refused == 1 and "PARAM_SET refused" in ls.vehicle.events[-1][1]


@pytest.mark.parametrize("name, value", [("COM_OF_LOSS_T", 0.0), ("COM_OF_LOSS_T", 60.0), ("COM_OF_LOSS_T", 0.25),
                                         ("COM_OBL_RC_ACT", 7.0), ("EKF2_EV_CTRL", 15.0), ("EKF2_HGT_REF", 3.0)])
def test_param_set_inside_px4_metadata_is_applied(name, value):
    with Lockstep() as ls:
        assert ls.set_param(name, value) == pytest.approx(value) and ls.vehicle.params[name][0] == pytest.approx(value)


def test_a_refused_com_of_loss_t_leaves_the_failsafe_firing_at_the_old_timeout():
    """1e30 would keep the vehicle armed in OFFBOARD with no setpoints for ever; refused, the 1 s failsafe fires."""
    with Lockstep(VehicleConfig(start_pos_enu=(0.0, 0.0, 0.0))) as ls:
        assert ls.set_param("COM_OF_LOSS_T", 1e30) == pytest.approx(1.0)
        assert ls.set_param("COM_OF_LOSS_T", -5.0) == pytest.approx(1.0)
        ls.run(0.6, hover_setpoint())
        assert ls.set_mode(px4.OFFBOARD) == px4.MAV_RESULT_ACCEPTED
        assert ls.command(px4.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == px4.MAV_RESULT_ACCEPTED
        ls.run(1.5, hover_setpoint())
        assert ls.vehicle.mode == px4.OFFBOARD                           # −5 would have fired while setpoints streamed
        t_last = ls.vehicle.sp_last_t
        lost = ls.run_until(lambda: ls.vehicle.mode != px4.OFFBOARD, max_s=2.0)
        assert lost is not None and 1.0 < lost - t_last <= 1.0 + 2 * ls.vehicle.plant.h + 1e-9


def _param_set(target_system=1, value=30.0):
    return mavlink.MAVLink_param_set_message(target_system, 1, b"COM_OF_LOSS_T", value, 9)


def test_param_set_from_a_foreign_system_or_for_another_target_is_refused():
    with Lockstep() as ls:
        ls.run(0.1, hover_setpoint())                                    # the client is the partner
        foreign = Link.open(f"udpout://127.0.0.1:{ls.vehicle.port}", sysid=42, compid=1)
        foreign.send(_param_set())
        ls.client.transport.send(bytes(_param_set().pack(mavlink.MAVLink(None, 42, 1))))   # partner's socket, sysid 42
        ls.vehicle.poll(1.0)
        assert ls.vehicle.params["COM_OF_LOSS_T"][0] == 1.0 and ls.vehicle.link.stats.foreign == 2
        ls.deliver(_param_set(target_system=9))                          # the partner, addressed to system 9
        assert ls.vehicle.params["COM_OF_LOSS_T"][0] == 1.0 and ls.vehicle.params_refused == 1
        assert ls.set_param("COM_OF_LOSS_T", 30.0) == pytest.approx(30.0)   # the partner, to us: applied
        foreign.close()


def test_unsigned_param_set_is_refused_by_a_signed_vehicle():
    with Lockstep(VehicleConfig(signing_key=KEY), signing_key=KEY) as ls:
        ls.run(0.1, hover_setpoint())
        ls.client.transport.send(bytes(_param_set().pack(mavlink.MAVLink(None, 255, 190))))   # the partner, unsigned
        ls.vehicle.poll(1.0)
        assert ls.vehicle.params["COM_OF_LOSS_T"][0] == 1.0 and ls.vehicle.link.stats.unsigned_rejected == 1
        assert ls.set_param("COM_OF_LOSS_T", 30.0) == pytest.approx(30.0)


@pytest.mark.parametrize("params", [{"COM_OF_LOSS_T": (math.nan, 9)}, {"COM_OF_LOSS_T": (-1.0, 9)},
                                    {"COM_OBL_RC_ACT": (9, 6)}, {"NOT_A_PARAM": (0, 6)}])
def test_a_vehicle_configured_outside_the_metadata_is_not_built(params):
    cfg = VehicleConfig()
    cfg.params.update(params)
    with pytest.raises(px4_params.ParamError):
        SitlVehicle(config=cfg)


@pytest.mark.parametrize("value", ["nan", "-1", "1e30", "inf", "60.01"])
def test_sitl_com_of_loss_t_out_of_range_exits_2_with_one_line(value, capsys):
    assert main(["sitl", "--port", "0", "--remote", "", "--duration", "0.01", f"--com-of-loss-t={value}"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("flightsamp sitl: COM_OF_LOSS_T")

