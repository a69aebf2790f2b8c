"""PX4 parameters over MAVLink (flightsamp/bridge/params.py): the bytewise encoding PX4 uses, the PARAM_* client
(reads, sets checked against the echoed PARAM_VALUE, retries and timeouts on the bridge clock) against the SIL vehicle
in lockstep, the table of rules a flight is checked against, and ``fly --px4-param``."""

import math
import struct

import pytest
from flightsamp.sim.sitl.lockstep import LockstepWorld, plan_vehicle
from hypothesis import given
from hypothesis import strategies as st
from sitl_harness import Lockstep

from flightsamp.bridge import params as P
from flightsamp.bridge.flight_config import FlightStatus, FlyConfig
from flightsamp.bridge.monitors import MonitorConfig


# ------------------------------------------------------------------ encoding
@given(st.integers(-(2 ** 31), 2 ** 31 - 1))
def test_int32_bytewise_round_trip_through_the_float_field(v):
    raw = P.encode(v, P.MAV_PARAM_TYPE_INT32)
    wire = struct.pack("<f", raw)                                         # what pymavlink puts on the wire
    if not math.isnan(raw):
        assert struct.unpack("<i", wire)[0] == v                          # PX4's memcpy of the int32
        assert P.decode(raw, P.MAV_PARAM_TYPE_INT32) == v


@given(st.floats(width=32, allow_nan=False, allow_infinity=False))
def test_real32_round_trip(v):
    assert P.decode(P.encode(v, P.MAV_PARAM_TYPE_REAL32), P.MAV_PARAM_TYPE_REAL32) == v


def test_small_integers_are_denormals_not_their_float_value():
    assert struct.unpack("<I", struct.pack("<f", P.encode(4, P.MAV_PARAM_TYPE_INT32)))[0] == 4
    assert P.encode(4, P.MAV_PARAM_TYPE_INT32) != 4.0                       # the C-cast encoding would send 4.0
    assert P.decode(4.0, P.MAV_PARAM_TYPE_INT32) == 1082130432              # and PX4 would read 4.0 as this
    for bad in (2.5, math.nan, 2 ** 31):
        with pytest.raises(P.ParamError):
            P.encode(bad, P.MAV_PARAM_TYPE_INT32)


# ------------------------------------------------------------------ the client against the SIL vehicle
def _client(ls, drop_first: int = 0, **kw):
    """A ParamClient on the lockstep harness; the first ``drop_first`` requests are lost on the way."""
    sent = {"n": 0}

    def send(msg):
        sent["n"] += 1
        if sent["n"] > drop_first:
            ls.deliver(msg)

    pc = None

    def wait(dt):
        n0 = len(ls.received)
        ls.run(dt)
        for m in ls.received[n0:]:
            pc.handle(m)

    pc = P.ParamClient(send, wait, lambda: ls.t, (1, 1), **kw)
    ls.deliver(ls.setpoint_message(ls_hover()))                            # latch the client as the partner
    return pc


def ls_hover():
    import numpy as np

    qd = np.zeros(11)
    qd[2] = 1.0
    return qd


def test_read_and_set_typed_parameters():
    with Lockstep() as ls:
        pc = _client(ls)
        a = pc.read("COM_OBL_RC_ACT")
        assert (a.value, a.type) == (0, P.MAV_PARAM_TYPE_INT32) and isinstance(a.value, int)
        t = pc.read("COM_OF_LOSS_T")
        assert t.value == pytest.approx(1.0) and t.type == P.MAV_PARAM_TYPE_REAL32
        assert pc.set("COM_OBL_RC_ACT", 4).value == 4 and ls.vehicle.params["COM_OBL_RC_ACT"][0] == 4
        assert pc.set("COM_OF_LOSS_T", 0.7).value == pytest.approx(0.7) and ls.vehicle.params["COM_OF_LOSS_T"][0] == pytest.approx(0.7)


def test_a_set_the_vehicle_does_not_keep_is_an_error_naming_the_value_kept():
    with Lockstep() as ls:
        pc = _client(ls)
        with pytest.raises(P.ParamError, match=r"COM_OF_LOSS_T: the vehicle kept 1 after PARAM_SET 1e\+30"):
            pc.set("COM_OF_LOSS_T", 1e30)
        with pytest.raises(P.ParamError, match="not an integer"):
            pc.set("COM_OBL_RC_ACT", 2.5)                                  # refused before anything is sent
        assert ls.vehicle.params["COM_OBL_RC_ACT"][0] == 0


def test_lost_requests_are_retried_and_a_missing_parameter_times_out_on_the_bridge_clock():
    with Lockstep() as ls:
        pc = _client(ls, drop_first=2, timeout_s=0.2, retries=3)
        t0 = ls.t
        assert pc.read("EKF2_EV_CTRL").value == 15 and pc.requests == 3     # two lost, the third answered
        assert 0.4 <= ls.t - t0 <= 0.45                                     # two timeouts of 0.2 s, bridge clock
        t0 = ls.t
        with pytest.raises(P.ParamError, match="NO_SUCH_PARAM: no PARAM_VALUE in 3 requests of 0.2 s"):
            pc.read("NO_SUCH_PARAM")
        assert 0.6 <= ls.t - t0 <= 0.65


# ------------------------------------------------------------------ rules
LAB = {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 4, "COM_RC_IN_MODE": 4, "COM_RCL_EXCEPT": 0, "NAV_DLL_ACT": 0,
       "EKF2_EV_CTRL": 15, "EKF2_HGT_REF": 3, "EKF2_GPS_CTRL": 0, "MPC_XY_VEL_MAX": 12.0, "MPC_THR_HOVER": 0.46}
VISION = P.FlightContext("position", vision=True, plan_speed_xy_m_s=0.8, rc_present=False)


def test_every_rule_reads_a_parameter_px4_documents_and_the_lab_setup_passes():
    assert set(P.CHECKED) == set(LAB) and all(r.source and r.summary for r in P.RULES)
    assert P.check(LAB, VISION).ok
    assert P.check(LAB, P.FlightContext("attitude", vision=True, plan_speed_xy_m_s=0.8, rc_present=False)).ok


@pytest.mark.parametrize("name, value, ctx, fix", [
    ("COM_OF_LOSS_T", 0.0, VISION, "COM_OF_LOSS_T=1"),
    ("COM_OF_LOSS_T", 30.0, VISION, "COM_OF_LOSS_T=1"),
    ("COM_OBL_RC_ACT", 7, VISION, "COM_OBL_RC_ACT=4"),
    ("COM_OBL_RC_ACT", 6, VISION, "COM_OBL_RC_ACT=4"),
    ("COM_OBL_RC_ACT", 3, VISION, "COM_OBL_RC_ACT=4"),                      # return: indoors
    ("COM_OBL_RC_ACT", 2, VISION, "COM_OBL_RC_ACT=4"),                      # a stick mode, no RC
    ("COM_RC_IN_MODE", 3, VISION, "COM_RC_IN_MODE=4"),                      # RC expected, none present
    ("NAV_DLL_ACT", 5, VISION, "NAV_DLL_ACT=0"),
    ("NAV_DLL_ACT", 2, VISION, "NAV_DLL_ACT=0"),
    ("EKF2_EV_CTRL", 0, VISION, "EKF2_EV_CTRL=15"),
    ("EKF2_EV_CTRL", 3, VISION, "EKF2_EV_CTRL=15"),                         # no yaw: not the mocap frame
    ("EKF2_HGT_REF", 1, VISION, "EKF2_HGT_REF=3"),
    ("EKF2_GPS_CTRL", 7, VISION, "EKF2_GPS_CTRL=0"),
    ("MPC_XY_VEL_MAX", 0.5, VISION, "MPC_XY_VEL_MAX=1"),
    ("MPC_THR_HOVER", 0.95, P.FlightContext("attitude"), "MPC_THR_HOVER"),
])
def test_an_unsafe_or_inconsistent_value_is_refused_in_one_line_naming_the_fix(name, value, ctx, fix):
    values = dict(LAB, **{name: value})
    if name == "COM_RC_IN_MODE" or (name, value) == ("COM_OBL_RC_ACT", 2):
        values["COM_RCL_EXCEPT"] = 0
    chk = P.check(values, ctx)
    assert len(chk.refusals) == 1, chk.refusals
    why = chk.refusals[0]
    assert "\n" not in why and name in why and fix in why, why


@pytest.mark.parametrize("name, value, ctx", [
    ("EKF2_EV_CTRL", 0, P.FlightContext("position", vision=False)),          # no mocap of ours: not judged
    ("COM_OBL_RC_ACT", 3, P.FlightContext("position", vision=False)),        # return outdoors
    ("MPC_XY_VEL_MAX", 0.5, P.FlightContext("attitude", vision=True, plan_speed_xy_m_s=0.8)),   # PX4's position controller is out of the loop
    ("COM_RC_IN_MODE", 3, P.FlightContext("position", vision=True, rc_present=True)),           # an RC is there
])
def test_values_that_fit_the_flight_are_not_refused(name, value, ctx):
    assert P.check(dict(LAB, **{name: value}), ctx).ok


def test_a_parameter_not_read_is_refused():
    values = dict(LAB)
    del values["COM_OF_LOSS_T"]
    (why,) = P.check(values, VISION).refusals
    assert why.startswith("COM_OF_LOSS_T: not read from the vehicle")


# ------------------------------------------------------------------ fly --px4-param
def test_fly_sets_px4_params_before_arming_and_refuses_an_unsafe_one(short_plan):
    model, vcfg = plan_vehicle(short_plan)
    base = dict(hold_after_s=0.2, monitors=MonitorConfig(tracking_margin_m=0.5))
    with LockstepWorld(model, vcfg, mocap=True) as world:
        res = world.fly(short_plan, FlyConfig(px4_params=(("COM_OBL_RC_ACT", 7),), **base))
        assert res.status is FlightStatus.PREFLIGHT_FAILED and not world.vehicle.armed
        assert res.message.startswith("preflight: COM_OBL_RC_ACT = 7 (disarm) stops the motors"), res.message
        assert world.vehicle.params["COM_OBL_RC_ACT"][0] == 7                 # it was set (and then refused)
        res = world.fly(short_plan, FlyConfig(px4_params=(("COM_OF_LOSS_T", 1e30),), **base))   # out of PX4's range
        assert res.status is FlightStatus.PREFLIGHT_FAILED
        assert res.message.startswith("preflight: --px4-param: COM_OF_LOSS_T: the vehicle kept 1 after"), res.message
        res = world.fly(short_plan, FlyConfig(px4_params=(("COM_OBL_RC_ACT", 4), ("COM_OF_LOSS_T", 0.5)), **base))
        assert res.status is FlightStatus.COMPLETED, res.events
        assert world.vehicle.params["COM_OBL_RC_ACT"][0] == 4 and world.vehicle.params["COM_OF_LOSS_T"][0] == pytest.approx(0.5)
        set_at = next(t for t, e in res.events if e == "PX4 parameter COM_OBL_RC_ACT set to 4")
        armed_at = next(t for t, e in res.events if e.startswith("offboard and armed"))
        assert set_at < armed_at


def test_plan_faster_than_mpc_xy_vel_max_is_refused_in_position_mode(short_plan):
    model, vcfg = plan_vehicle(short_plan)
    with LockstepWorld(model, vcfg) as world:
        res = world.fly(short_plan, FlyConfig(px4_params=(("MPC_XY_VEL_MAX", 0.5),), hold_after_s=0.2))
    assert res.status is FlightStatus.PREFLIGHT_FAILED
    assert "above MPC_XY_VEL_MAX = 0.5 m/s" in res.message and "--px4-param MPC_XY_VEL_MAX=" in res.message


@pytest.mark.parametrize("arg", ["NOVALUE", "=3", "COM_OF_LOSS_T=abc", "COM_OF_LOSS_T=nan", "A_VERY_LONG_PARAM_NAME=1"])
def test_fly_px4_param_bad_input_exits_2_with_one_line(arg, capsys):
    from flightsamp.cli import main

    assert main(["fly", "README.md", "--px4-param", arg]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--px4-param" in err, err


# ------------------------------------------------------------------ one table of PX4 names
def test_every_px4_name_the_rules_and_the_sil_vehicle_use_is_in_the_one_table():
    from flightsamp.sim.sitl import params as sil

    from flightsamp.bridge.px4_parameters import PX4_PARAMETERS, SIL_PARAMETERS

    assert set(P.CHECKED) <= set(PX4_PARAMETERS)
    assert list(sil.PX4_PARAMS) == [p.name for p in SIL_PARAMETERS]
    for p in SIL_PARAMETERS:                                   # the SIL metadata is the table's
        s = sil.PX4_PARAMS[p.name]
        assert (s.type, s.default, s.min, s.max, s.values, s.unit) == (p.type, p.default, p.min, p.max, p.values, p.unit)
    assert all(p.source.startswith("src/") and p.meaning for p in PX4_PARAMETERS.values())
    with pytest.raises(KeyError, match="PX4_PARAMETERS"):
        P.ParamRule(("EKF2_EV_CTRLL",), lambda v, ctx: None, "a typo")
