"""The arena ↔ local map (:mod:`flightsamp.bridge.arena`): hand cases, round trips, setpoints and telemetry through it,
and ``fly --vehicle-at`` parsing (no flights here: tests/bridge/test_arena_flights.py)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightsamp.bridge import frames, telemetry
from flightsamp.bridge.arena import ArenaAlignment
from flightsamp.bridge.link import mavlink
from flightsamp.bridge.setpoints import SetpointError, SetpointLimits, position_target
from flightsamp.dynamics.quadrotor import rotation_matrix

finite = st.floats(-50.0, 50.0, allow_nan=False)
vec3 = st.tuples(finite, finite, finite)
yaws = st.floats(-math.pi, math.pi, allow_nan=False)


def _quat_yaw(psi):
    return (math.cos(psi / 2), 0.0, 0.0, math.sin(psi / 2))


def test_hand_cases_quarter_turn():
    """Arena rotated a quarter turn (its x along local north = ENU y) and its origin at (1, 2, 3) of local ENU."""
    a = ArenaAlignment(math.pi / 2, (1.0, 2.0, 3.0), "vehicle-at")
    np.testing.assert_allclose(a.to_local((1.0, 0.0, 0.0)), (1.0, 3.0, 3.0), atol=1e-12)
    np.testing.assert_allclose(a.to_local((0.0, 1.0, -1.0)), (0.0, 2.0, 2.0), atol=1e-12)
    np.testing.assert_allclose(a.vec_to_local((2.0, 0.0, 1.0)), (0.0, 2.0, 1.0), atol=1e-12)   # no translation
    np.testing.assert_allclose(a.to_arena((1.0, 2.0, 3.0)), (0.0, 0.0, 0.0), atol=1e-12)
    assert a.yaw_to_local(0.0) == pytest.approx(math.pi / 2)
    assert a.yaw_to_local(3.0) == pytest.approx(3.0 + math.pi / 2 - 2 * math.pi)   # wrapped
    np.testing.assert_allclose(a.quat_to_local((1.0, 0.0, 0.0, 0.0)), _quat_yaw(math.pi / 2), atol=1e-12)
    assert not a.is_identity and ArenaAlignment.identity("mocap").is_identity


def test_from_vehicle_at_maps_the_estimate_onto_the_point():
    """PX4 on the ground read z = +2.12 m NED (ENU −2.12) at local (−0.12, 0.21); the vehicle stands at (−2, −1, 0)."""
    est = frames.ned_to_enu([-0.12, 0.21, 2.12])
    a = ArenaAlignment.from_vehicle_at((-2.0, -1.0, 0.0), 0.0, est)
    np.testing.assert_allclose(a.to_arena(est), (-2.0, -1.0, 0.0), atol=1e-12)
    np.testing.assert_allclose(a.translation_m, (0.21 + 2.0, -0.12 + 1.0, -2.12), atol=1e-12)
    b = ArenaAlignment.from_vehicle_at((-2.0, -1.0, 0.0), 0.7, est)
    np.testing.assert_allclose(b.to_arena(est), (-2.0, -1.0, 0.0), atol=1e-12)
    # one metre along the arena's x is one metre along (cos 0.7, sin 0.7) of local ENU
    np.testing.assert_allclose(np.subtract(b.to_local((-1.0, -1.0, 0.0)), est), (math.cos(0.7), math.sin(0.7), 0.0), atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(yaw=yaws, t=vec3, p=vec3, v=vec3, psi=yaws, axis=vec3, angle=st.floats(0.0, 3.0))
def test_round_trips(yaw, t, p, v, psi, axis, angle):
    a = ArenaAlignment(yaw, t, "vehicle-at")
    np.testing.assert_allclose(a.to_arena(a.to_local(p)), p, atol=1e-9)
    np.testing.assert_allclose(a.to_local(a.to_arena(p)), p, atol=1e-9)
    np.testing.assert_allclose(a.vec_to_arena(a.vec_to_local(v)), v, atol=1e-9)
    assert np.linalg.norm(a.vec_to_local(v)) == pytest.approx(np.linalg.norm(v), abs=1e-9)   # a rotation
    assert math.cos(a.yaw_to_arena(a.yaw_to_local(psi)) - psi) == pytest.approx(1.0)
    n = np.linalg.norm(axis)
    q = (1.0, 0.0, 0.0, 0.0) if n < 1e-6 else (math.cos(angle / 2), *(math.sin(angle / 2) * np.asarray(axis) / n))
    back = a.quat_to_arena(a.quat_to_local(q))
    assert abs(float(np.dot(back, q))) == pytest.approx(1.0, abs=1e-9)
    # the attitude map agrees with the vector map: R_local = Rz(yaw) R_arena
    R_l = np.array(rotation_matrix(a.quat_to_local(q)))
    R_a = np.array(rotation_matrix(q))
    np.testing.assert_allclose(R_l @ [1.0, 0.0, 0.0], a.vec_to_local(R_a @ [1.0, 0.0, 0.0]), atol=1e-9)
    np.testing.assert_allclose(R_l @ [0.0, 1.0, 0.0], a.vec_to_local(R_a @ [0.0, 1.0, 0.0]), atol=1e-9)


def test_non_finite_is_refused():
    for bad in (dict(yaw_rad=math.nan), dict(translation_m=(0.0, math.inf, 0.0)), dict(translation_m=(1.0, 2.0))):
        with pytest.raises(ValueError):
            ArenaAlignment(**bad)
    with pytest.raises(ValueError):
        ArenaAlignment.from_vehicle_at((0.0, 0.0, 0.0), 0.0, (math.nan, 0.0, 0.0))
    with pytest.raises(ValueError):
        ArenaAlignment(source="gps")


def test_setpoint_validated_in_the_arena_and_sent_in_the_local_frame():
    """The geofence is the arena's: a desired state inside it is sent at its local NED coordinates (here below the
    fence's floor in local terms), one outside it is refused whatever the local frame."""
    limits = SetpointLimits(np.array([-2.5, -2.0, 0.0]), np.array([2.5, 2.0, 2.5]))
    a = ArenaAlignment(math.pi / 2, (0.3, -0.2, -2.12), "vehicle-at")
    qd = np.array([-2.0, -1.0, 1.5, 0.5, 0.0, 0.1, 0.0, 1.0, 0.0, 0.0, 0.2])
    sp = a.position_target(position_target(qd, limits))
    loc = a.desired_to_local(qd)
    np.testing.assert_allclose(sp.pos_ned, frames.enu_to_ned(loc[0:3]), atol=1e-12)
    np.testing.assert_allclose(sp.pos_ned, (-2.0 - 0.2, 1.0 + 0.3, -(1.5 - 2.12)), atol=1e-12)   # rotated: arena x = north
    np.testing.assert_allclose(sp.vel_ned, (0.5, 0.0, -0.1), atol=1e-12)
    np.testing.assert_allclose(sp.acc_ned, (0.0, -1.0, 0.0), atol=1e-12)
    assert sp.yaw_ned == pytest.approx(frames.yaw_enu_to_ned(math.pi / 2)) == pytest.approx(0.0)   # arena east = local north
    assert sp.yaw_rate_ned == pytest.approx(-0.2) and sp.type_mask == position_target(qd, limits).type_mask
    np.testing.assert_array_equal(sp.desired_enu, qd)   # the arena desired state it came from
    out = qd.copy()
    out[2] = -0.3
    with pytest.raises(SetpointError, match="geofence"):
        a.position_target(position_target(out, limits))
    ident = ArenaAlignment.identity()
    s0 = position_target(qd, limits)
    assert ident.position_target(s0) is s0


def test_telemetry_mapped_into_the_arena():
    """LOCAL_POSITION_NED, ATTITUDE_QUATERNION and ODOMETRY (velocity in body FRD) of a vehicle whose local frame is
    the arena rotated and shifted read back as the arena pose and velocity."""
    a = ArenaAlignment(0.9, (0.4, -1.1, -1.6), "vehicle-at")
    p_ar, v_ar = np.array([1.0, -0.5, 1.2]), np.array([0.3, 0.7, -0.2])
    q_ar = np.array([math.cos(0.2), 0.1, 0.0, math.sin(0.2)])
    q_ar /= np.linalg.norm(q_ar)
    p_l, v_l, q_l = a.to_local(p_ar), a.vec_to_local(v_ar), a.quat_to_local(q_ar)
    pn, vn = frames.enu_to_ned(p_l), frames.enu_to_ned(v_l)
    qn = frames.quat_enu_flu_to_ned_frd(q_l)
    lp = telemetry.local_position(mavlink.MAVLink_local_position_ned_message(1000, *pn, *vn), a)
    np.testing.assert_allclose(lp.pos_enu, p_ar, atol=1e-9)
    np.testing.assert_allclose(lp.vel_enu, v_ar, atol=1e-9)
    raw = telemetry.local_position(mavlink.MAVLink_local_position_ned_message(1000, *pn, *vn))
    np.testing.assert_allclose(raw.pos_enu, p_l, atol=1e-6)   # without the map: the local frame
    att = telemetry.attitude_quaternion(mavlink.MAVLink_attitude_quaternion_message(1000, *qn, 0.1, 0.2, 0.3), a)
    assert abs(float(np.dot(att.quat_enu, q_ar))) == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(att.omega_flu, (0.1, -0.2, -0.3), atol=1e-6)   # body rates: no world frame
    R_ned = np.array(rotation_matrix(tuple(qn)))
    v_body = R_ned.T @ vn
    nan21 = [math.nan] * 21
    od = telemetry.odometry(mavlink.MAVLink_odometry_message(10**6, 1, 12, *pn, list(qn), *v_body, 0.0, 0.0, 0.0,
                                                             nan21, nan21, 0, 1, 100), a)
    np.testing.assert_allclose(od.pos_enu, p_ar, atol=1e-5)
    np.testing.assert_allclose(od.vel_enu, v_ar, atol=1e-5)
    assert abs(float(np.dot(od.quat_enu, q_ar))) == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("argv, expected", [
    (["--vehicle-at=-2,-1,0"], (-2.0, -1.0, 0.0, 0.0)),
    (["--vehicle-at", "-2,-1,0"], (-2.0, -1.0, 0.0, 0.0)),
    (["--vehicle-at", "-2, -1, 0"], (-2.0, -1.0, 0.0, 0.0)),
    (["--vehicle-at", "-2,-1,0,-1.5e-1"], (-2.0, -1.0, 0.0, -0.15)),
    (["--vehicle-at", "1.5,2,0.1,0.3"], (1.5, 2.0, 0.1, 0.3)),
    ([], None),
])
def test_vehicle_at_parses(argv, expected):
    from flightsamp.cli import build_parser

    args = build_parser().parse_args(["fly", "missions/window.toml", *argv, "--mode", "position"])
    assert args.vehicle_at == expected and args.mode == "position"


@pytest.mark.parametrize("value", ["-2,-1", "1,2,3,4,5", "nan,0,0", "0,0,1e5", "0,0,0,7", "a,b,c", "-2,,0"])
def test_vehicle_at_bad_input_is_one_line_exit_2(value, capsys):
    from flightsamp.cli import main

    assert main(["fly", "missions/window.toml", f"--vehicle-at={value}"]) == 2
    err = capsys.readouterr().err
    assert "--vehicle-at" in err and "X,Y,Z[,YAW]" in err, err


def test_vehicle_at_and_mocap_exclude_each_other(tmp_path, capsys):
    from flightsamp.cli import main

    plan = tmp_path / "plan.json"
    plan.write_text("{}")
    assert main(["fly", str(plan), "--vehicle-at", "-2,-1,0", "--mocap", "sil"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--vehicle-at and --mocap" in err, err
