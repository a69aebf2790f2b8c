"""``flightsamp import-ulog``: PX4 ULog files (read with pyulog) into the MCAP layout, NED/FRD converted to ENU/FLU.

On an excerpt of a real PX4 v1.15.4 SITL (SIH) offboard flight, and on ULog files built here from the documented format
(``ulog_files.write_ulog``) where every value is known: frames, the plan's start found in the setpoints, conformance on
the imported log with its plan."""

from __future__ import annotations

import json
import lzma
import math
from pathlib import Path

import numpy as np
import pytest

from flightsamp.bridge import frames
from flightsamp.logs.flight import read_flight
from flightsamp.logs.ulog import UlogError, align_plan, import_ulog

from .logs_testdata import ROOT
from .ulog_files import ANGULAR_VELOCITY, ATTITUDE, LOCAL_POSITION, ODOMETRY, STATUS, TRAJECTORY_SETPOINT, write_ulog

EXCERPT = Path(__file__).parent / "data" / "px4_sih_offboard_hover_excerpt.ulg.xz"


def run(*argv) -> int:
    from flightsamp.cli import main

    return main([str(a) for a in argv])


@pytest.fixture(scope="module")
def real_ulog(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("ulog") / "sih_offboard_hover.ulg"
    p.write_bytes(lzma.decompress(EXCERPT.read_bytes()))
    return p


# ------------------------------------------------------------------------------------------- the real PX4 flight
def test_a_real_px4_sitl_flight_imports_in_enu_with_its_modes_and_truth(real_ulog, tmp_path):
    out = tmp_path / "f.mcap"
    res = import_ulog(real_ulog, out)
    f = read_flight(out)
    assert not f.integrity.partial and f.metadata["source"] == "import-ulog" and f.metadata["clock"] == "px4_boot"
    assert f.metadata["px4_version"] == "v1.15.4" and f.metadata["px4_ver_hw"] == "PX4_SITL"
    assert res.messages["/setpoint"] == 119 and res.messages["/state"] > 1000 and res.messages["/mocap/pose"] == 1218
    assert res.measured_source == "vehicle_local_position_groundtruth" and "vehicle_visual_odometry" in res.missing
    # the modes in the order of the flight (README of the data: arm, OFFBOARD, AUTO.LAND, disarmed by landing)
    modes = [m for _, _, m in f.events if m.startswith("PX4 ")]
    assert modes[:2] == ["PX4 mode AUTO_LOITER (nav_state 4)", "PX4 DISARMED"]   # the state when logging started
    order = [modes.index(k) for k in ("PX4 ARMED", "PX4 mode OFFBOARD (nav_state 14)", "PX4 mode AUTO_LAND (nav_state 18)")]
    assert order == sorted(order) and modes[-1] == "PX4 DISARMED" and order[-1] < len(modes) - 1
    assert any("Disarmed by landing" in m for _, _, m in f.events)
    t_off = next(t for t, _, m in f.events if m == "PX4 mode OFFBOARD (nav_state 14)")
    t_land = next(t for t, _, m in f.events if m == "PX4 mode AUTO_LAND (nav_state 18)")
    # ENU: up is +z. The offboard script climbed 2 m above where it stood: the setpoint is ~2 m above the ground estimate
    sp = f.setpoints.between(t_off + 1.0, t_land - 0.5)
    st = f.state
    ground_z = float(np.median(st.between(t_off - 3.0, t_off - 1.0)["pos"][:, 2]))
    assert 1.8 < float(np.nanmedian(sp["pos"][:, 2])) - ground_z < 2.2
    hold = st.between(t_land - 4.0, t_land - 0.5)
    assert 1.6 < float(np.median(hold["pos"][:, 2])) - ground_z < 2.2
    # the truth, moved into the local frame at arming, agrees with the estimate in the hold (EKF2 drift: decimetres)
    mo = f.mocap.between(t_land - 4.0, t_land - 0.5)
    est_z = np.interp(mo.time_s, hold.time_s, hold["pos"][:, 2])
    assert np.all(np.abs(mo["pos"][:, 2] - est_z) < 0.5) and abs(res.truth_offset_m[2]) > 0.5   # EKF origin ~1 m off
    # a level hover: body z (FLU up) along world +z, unit quaternions
    q = hold["quat"]
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-5)
    R_zz = 1 - 2 * (q[:, 1] ** 2 + q[:, 2] ** 2)
    assert np.all(R_zz > 0.98)
    # motors: PX4's normalised commands around its hover thrust (MPC_THR_HOVER 0.5 in SIH), u unknown
    m = f.motors.between(t_land - 4.0, t_land - 0.5)
    assert np.all(np.isnan(m["u"])) and 0.2 < float(np.median(m["cmd_norm"])) < 0.8
    assert json.loads(f.metadata["parameters"])["COM_OF_LOSS_T"] == pytest.approx(1.0)


def test_conformance_and_review_take_the_imported_px4_flight(real_ulog, tmp_path, capsys):
    out = tmp_path / "f.mcap"
    assert run("import-ulog", real_ulog, "-o", out, "--json", tmp_path / "s.json") == 0
    assert json.loads((tmp_path / "s.json").read_text())["measured_source"] == "vehicle_local_position_groundtruth"
    capsys.readouterr()
    assert run("conformance", out) == 1   # no plan given: no desired trajectory, said in one line
    assert "no desired trajectory" in capsys.readouterr().err
    assert run("review", out, "-o", tmp_path / "f.rrd", "--no-tubes") == 0 and (tmp_path / "f.rrd").stat().st_size > 0


# ------------------------------------------------------------------------------------------- frames, exactly
def _yaw_q_ned(psi):
    return [math.cos(psi / 2), 0.0, 0.0, math.sin(psi / 2)]


def test_frames_of_every_stream(tmp_path):
    """vehicle_odometry (no local position), a body-frame velocity, visual odometry and a trajectory setpoint, with values
    whose ENU/FLU form is known by hand."""
    heading_east = _yaw_q_ned(math.pi / 2)      # NED heading 90°: facing east = ENU yaw 0
    rows_odo = [(1_000_000 + 10_000 * k, {"pose_frame": 1, "position": [1.0, 2.0, -3.0], "q": heading_east, "velocity_frame": 3,
                                         "velocity": [1.0, 0.0, 0.0], "angular_velocity": [0.1, 0.2, 0.3]}) for k in range(50)]
    rows_vis = [(1_005_000 + 20_000 * k, {"pose_frame": 1, "position": [0.5, -1.0, -2.0], "q": [1.0, 0.0, 0.0, 0.0]}) for k in range(20)]
    rows_sp = [(1_000_000 + 40_000 * k, {"position": [4.0, 5.0, -6.0], "velocity": [float("nan")] * 3, "yaw": 0.0, "yawspeed": 0.5})
               for k in range(10)]
    p = tmp_path / "f.ulg"
    write_ulog(p, {"vehicle_odometry": (ODOMETRY, rows_odo), "vehicle_visual_odometry": (ODOMETRY, rows_vis),
                   "trajectory_setpoint": (TRAJECTORY_SETPOINT, rows_sp),
                   "vehicle_status": (STATUS, [(900_000, {"arming_state": 1, "nav_state": 2}), (1_200_000, {"arming_state": 2, "nav_state": 14})])},
               messages=[(1_100_000, "4", "Preflight Fail: test message")])
    res = import_ulog(p, tmp_path / "f.mcap")
    f = read_flight(tmp_path / "f.mcap")
    assert res.measured_source == "vehicle_visual_odometry"   # no truth: the external pose is the measured one
    np.testing.assert_allclose(f.state["pos"], [[2.0, 1.0, 3.0]] * 50, atol=1e-6)
    np.testing.assert_allclose(f.state["quat"], [[1.0, 0.0, 0.0, 0.0]] * 50, atol=1e-6)
    # 1 m/s forward in body FRD while facing east = east in ENU; FRD rates (p, q, r) = FLU (p, −q, −r)
    np.testing.assert_allclose(f.state["vel"], [[1.0, 0.0, 0.0]] * 50, atol=1e-6)
    np.testing.assert_allclose(f.state["omega"], [[0.1, -0.2, -0.3]] * 50, atol=1e-6)
    np.testing.assert_allclose(f.mocap["pos"], [[-1.0, 0.5, 2.0]] * 20, atol=1e-6)
    # identity in NED/FRD (facing north, level) = ENU yaw +90°: q = (cos 45°, 0, 0, sin 45°)
    np.testing.assert_allclose(f.mocap["quat"], [[math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)]] * 20, atol=1e-6)
    np.testing.assert_allclose(f.setpoints["pos"], [[5.0, 4.0, 6.0]] * 10, atol=1e-6)
    assert np.all(np.isnan(f.setpoints["vel"]))               # uncontrolled (NaN) stays unknown, never a number
    np.testing.assert_allclose(f.setpoints["yaw"], math.pi / 2, atol=1e-6)
    np.testing.assert_allclose(f.setpoints["yaw_rate"], -0.5, atol=1e-6)
    texts = [(lvl, m) for _, lvl, m in f.events]
    assert ("WARNING", "Preflight Fail: test message") in texts and ("INFO", "PX4 mode OFFBOARD (nav_state 14)") in texts
    # times: boot µs from the ULog's start (no GPS time: clock px4_boot)
    assert f.metadata["clock"] == "px4_boot" and f.state.time_s[0] == pytest.approx(1.0) and f.state.time_s[1] == pytest.approx(1.01)


# ------------------------------------------------------------------------------------------- a plan in a PX4 log
@pytest.fixture(scope="module")
def plan_path(tmp_path_factory):
    out = tmp_path_factory.mktemp("plan") / "plan.json"
    assert run("plan", ROOT / "missions" / "free_space.toml", "--planner", "rrt", "--max-iterations", "50", "-o", out, "-q") == 0
    return out


PLAN_START_S = 7.3   # boot time of the plan's first sample in the synthetic logs


def _flown_ulog(path, plan, *, deviation_of_r=0.5, setpoint_shift_m=0.0):
    """A ULog of a PX4 that flew ``plan`` from PLAN_START_S: setpoints at 50 Hz (the plan's first point from 5 s, its last
    2 s after), truth and estimate (equal) at 100 Hz on the plan's nominal states plus ``deviation_of_r`` times the tube
    radius on every axis (from 0.5 s into the plan on), armed at 5 s."""
    d = plan.desired
    t_plan = d.time_s - d.time_s[0]
    dur = float(t_plan[-1])
    t_sp = np.arange(5.0, PLAN_START_S + dur + 2.0, 0.02)
    pos_d = np.stack([np.interp(t_sp - PLAN_START_S, t_plan, d.samples[:, a]) for a in range(3)], axis=1) + setpoint_shift_m
    sp_rows = [(int(round(t * 1e6)), {"position": frames.enu_to_ned(p), "velocity": [float("nan")] * 3, "yaw": 0.0})
               for t, p in zip(t_sp, pos_d)]
    t_tr = np.arange(PLAN_START_S + 0.5, PLAN_START_S + dur, 0.01)
    tau = t_tr - PLAN_START_S
    pos = np.stack([np.interp(tau, t_plan, plan.q_n[:, a] + deviation_of_r * plan.r_q[:, a]) for a in range(3)], axis=1)
    quat = np.stack([np.interp(tau, t_plan, plan.q_n[:, 6 + a]) for a in range(4)], axis=1)
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    q_ned = frames.quat_enu_flu_to_ned_frd(quat)
    lp = [(int(round(t * 1e6)), {"x": n[0], "y": n[1], "z": n[2]}) for t, n in zip(t_tr, frames.enu_to_ned(pos))]
    att = [(int(round(t * 1e6)), {"q": q}) for t, q in zip(t_tr, q_ned)]
    write_ulog(path, {"trajectory_setpoint": (TRAJECTORY_SETPOINT, sp_rows), "vehicle_local_position": (LOCAL_POSITION, lp),
                      "vehicle_attitude": (ATTITUDE, att), "vehicle_angular_velocity": (ANGULAR_VELOCITY, []),
                      "vehicle_local_position_groundtruth": (LOCAL_POSITION, lp), "vehicle_attitude_groundtruth": (ATTITUDE, att),
                      "vehicle_status": (STATUS, [(4_000_000, {"arming_state": 1, "nav_state": 4}),
                                                  (5_000_000, {"arming_state": 2, "nav_state": 14})])})
    return path


def test_the_plan_is_found_in_the_setpoints_and_conformance_judges_the_px4_flight(plan_path, tmp_path, capsys):
    from flightsamp.planning.plan_file import load_plan

    plan = load_plan(plan_path)
    ulg = _flown_ulog(tmp_path / "flown.ulg", plan, deviation_of_r=0.5)
    out = tmp_path / "flown.mcap"
    assert run("import-ulog", ulg, "-o", out, "--plan", plan_path, "--json", tmp_path / "s.json") == 0
    s = json.loads((tmp_path / "s.json").read_text())
    assert abs(s["plan_start_s"] - PLAN_START_S) < 0.011 and s["plan_alignment_rms_m"] < 0.02
    f = read_flight(out)
    assert f.desired is not None and f.metadata["plan_hash"] == plan.content_hash and f.metadata["plan_start"] == "aligned"
    assert f.mocap.time_s[0] == pytest.approx(0.5, abs=0.012)       # time origin: the plan's start
    for extra in ([], ["--plan", plan_path]):                        # the log's own plan, or the plan file
        assert run("conformance", out, *extra, "--json", tmp_path / "c.json") == 0
        c = json.loads((tmp_path / "c.json").read_text())
        assert c["share_inside_all"] == 1.0 and 0.4 < c["worst_ratio"] < 0.6, c
    # the same flight 1.5 tube radii off: out of the tubes
    ulg2 = _flown_ulog(tmp_path / "off.ulg", plan, deviation_of_r=1.5)
    assert run("import-ulog", ulg2, "-o", tmp_path / "off.mcap", "--plan", plan_path) == 0
    assert run("conformance", tmp_path / "off.mcap", "--json", tmp_path / "c2.json") == 0
    c2 = json.loads((tmp_path / "c2.json").read_text())
    assert c2["share_inside_all"] < 0.5 and c2["worst_ratio"] > 1.3


def test_a_log_that_did_not_fly_the_plan_is_refused_unless_placed_by_hand(plan_path, tmp_path, capsys):
    from flightsamp.planning.plan_file import load_plan

    plan = load_plan(plan_path)
    ulg = _flown_ulog(tmp_path / "other.ulg", plan, setpoint_shift_m=1.0)   # another frame: 1 m off on every axis
    capsys.readouterr()
    assert run("import-ulog", ulg, "-o", tmp_path / "o.mcap", "--plan", plan_path) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "do not follow the plan" in err and "--plan-start" in err
    assert not (tmp_path / "o.mcap").exists()
    assert run("import-ulog", ulg, "-o", tmp_path / "o.mcap", "--plan", plan_path, "--plan-start", str(PLAN_START_S)) == 0
    f = read_flight(tmp_path / "o.mcap")
    assert float(f.metadata["plan_alignment_rms_m"]) == pytest.approx(math.sqrt(3.0), abs=0.01)


def test_align_plan_picks_the_earliest_of_equal_starts_and_needs_enough_setpoints(plan_path):
    from flightsamp.planning.plan_file import load_plan

    d = load_plan(plan_path).desired
    t = np.arange(0.0, 3 * d.duration_s, 0.02)
    hover = np.tile(d.samples[0, 0:3], (len(t), 1))
    with pytest.raises(UlogError, match="less than the plan"):
        align_plan(t[: len(t) // 4], hover[: len(t) // 4], d)
    a = align_plan(t, hover, d)     # a plan matched nowhere: the best start is still reported, with its distance
    assert a.start_s == pytest.approx(0.0) and a.rms_m > 0.1


@pytest.mark.parametrize("content, needle", [(b"", "not a ULog file"), (b"ULog\x01\x12\x35\x01" + bytes(8), "nothing to import"),
                                             (b"PK\x03\x04 zip", "not a ULog file")])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, content, needle):
    p = tmp_path / "bad.ulg"
    p.write_bytes(content)
    capsys.readouterr()
    assert run("import-ulog", p, "-o", tmp_path / "o.mcap") == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err and err.startswith("flightsamp import-ulog: "), err
    assert run("import-ulog", p, "-o", tmp_path / "o.mcap", "--plan-start", "3") == 2
    assert "--plan" in capsys.readouterr().err


def _nan_fields(msg) -> list[str]:
    """The fields of a MAVLink message holding a NaN."""
    out = []
    for name in msg.get_fieldnames():
        v = getattr(msg, name)
        for x in (v if isinstance(v, (list, tuple)) else [v]):
            if isinstance(x, float) and math.isnan(x):
                out.append(name)
    return out


def test_a_replayed_px4_flight_sends_its_position_only_setpoints_masked_never_a_nan(real_ulog, tmp_path, monkeypatch):
    """PX4's own position-only setpoints (NaN velocity, acceleration, yaw, yaw rate in ``trajectory_setpoint``) replay
    as SET_POSITION_TARGET_LOCAL_NED with those fields' ignore bits set: every setpoint of the window is sent, on the
    log's schedule, and no setpoint, command or pose the replayer sends holds a NaN."""
    from flightsamp.sim.sitl.replay import replay_embedded

    from flightsamp.bridge import px4
    from flightsamp.bridge.link import Link
    from flightsamp.bridge.replay import ReplayConfig, load_replay

    out = tmp_path / "f.mcap"
    import_ulog(real_ulog, out)
    # 2–8 s of the log: the last setpoints of the climb (finite) and the first 3 s of the hold (position only)
    streams = load_replay(out, start_s=2.0, end_s=8.0)
    n = len(streams.setpoint_t_ns)
    position_only = np.isnan(streams.setpoints[:, 3:6]).all(axis=1)
    assert n > 20 and position_only.sum() > 20 and (~position_only).sum() > 3

    sent = []
    real_send = Link.send

    def recording_send(self, msg):
        real_send(self, msg)
        if msg.get_srcSystem() != 1:          # the replayer's link (the SIL vehicle is system 1)
            sent.append(msg)

    monkeypatch.setattr(Link, "send", recording_send)
    res = replay_embedded(streams, ReplayConfig(speed=None, end_action="hold"))
    assert res.ok and res.setpoints_invalid == 0, res.events
    assert res.setpoints_sent == n
    # no NaN on the wire; the one exception is MAVLink's own "unknown" in the vision ODOMETRY (velocity, rates and
    # covariances not measured by mocap: NaN by the message's definition), whose pose is always finite
    unknown = {"vx", "vy", "vz", "rollspeed", "pitchspeed", "yawspeed", "pose_covariance", "velocity_covariance"}
    bad = [(m.get_type(), f) for m in sent for f in _nan_fields(m) if not (m.get_type() == "ODOMETRY" and f in unknown)]
    assert not bad, bad[:5]
    assert res.mocap_sent > 100 and any(m.get_type() == "ODOMETRY" for m in sent)
    sps = [m for m in sent if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    timeline = sps[-n:]                       # the stream before OFFBOARD repeats the first one before these
    t_sent = np.array([m.time_boot_ms for m in timeline], float) * 1e-3
    t_log = (streams.setpoint_t_ns - streams.setpoint_t_ns[0]) * 1e-9
    assert np.abs((t_sent - t_sent[0]) - t_log).max() < 0.005
    ignore = px4.IGNORE_VELOCITY | px4.IGNORE_ACCELERATION | px4.IGNORE_YAW | px4.IGNORE_YAW_RATE
    masks = np.array([m.type_mask for m in timeline])
    assert (masks[position_only] == ignore).all() and (masks[~position_only] == px4.MASK_ALL).all()
    # the position sent is the logged one (ENU → NED)
    k = int(np.flatnonzero(position_only)[0])
    m, q = timeline[k], streams.setpoints[k]
    assert (m.x, m.y, m.z) == pytest.approx((q[1], q[0], -q[2]), abs=1e-6)
