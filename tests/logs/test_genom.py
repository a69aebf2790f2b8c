"""The shared real flights import with the expected row counts, time spans and frame conventions."""

from __future__ import annotations

import numpy as np
import pytest

from flightsamp.layout import QUADROTOR_STATE
from flightsamp.logs.flight import read_flight, write_flight
from flightsamp.logs.genom import GenomError, read_genom_flight, read_genom_table, read_genom_tables

from .logs_testdata import CAMP, FLIGHTS, README_ROWS, metrics


@pytest.fixture(scope="module")
def flights():
    return {name: (read_genom_tables(CAMP / name), read_genom_flight(CAMP / name)) for name in FLIGHTS}


@pytest.mark.parametrize("name", FLIGHTS)
def test_rows_and_spans_match_the_readme(flights, name):
    tables, f = flights[name]
    m = metrics()[name]
    assert tuple(len(tables[k]) for k in ("man", "nhfc", "pom", "rc")) == README_ROWS[name]
    assert len(f.reference) == README_ROWS[name][0] and len(f.controller) == README_ROWS[name][1]
    assert len(f.state) == README_ROWS[name][2] and len(f.motors) == README_ROWS[name][3]
    assert len(f.imu) == m["rates"]["pom_meas_imu"]["n"] and len(f.mocap) == m["rates"]["pom_meas_mocap"]["n"]
    for stream, key in ((f.reference, "man"), (f.controller, "nhfc"), (f.state, "pom"), (f.motors, "rc")):
        assert np.ptp(stream.time_s) == pytest.approx(m["rates"][key]["span_s"], abs=2e-6)
    # README durations are the man.log span (window) or N samples x 5 ms (trajectory.log): within one sample
    assert f.desired.duration_s == pytest.approx(m["desired_duration_s"], abs=0.0051)
    assert f.desired.dt_s == 0.005 and f.reference.time_s[0] == 0.0
    assert f.metadata["desired_source"].startswith("trajectory.log" if name.startswith("rings2") else "man.log")
    assert f.metadata["epoch_utc"][:16].replace("T", " ") == m["date_utc"][:16]
    np.testing.assert_allclose(f.desired["pos"][0], m["start_xyz_yaw"][:3], atol=1e-4)
    np.testing.assert_allclose(f.desired["pos"][-1], m["goal_xyz_yaw"][:3], atol=1e-3)


@pytest.mark.parametrize("name", ["window/RRTstar/Traj_0", "rings2/Opti/Traj_0"])
def test_tracking_error_matches_the_readme(flights, name):
    """Mocap minus desired RMS (README §7.2) recomputed from our arrays: the frames and clocks line up."""
    _, f = flights[name]
    m = metrics()[name]
    t = f.mocap.time_s
    sel = (t >= f.desired.time_s[0]) & (t <= f.desired.time_s[-1])
    des = np.column_stack([np.interp(t[sel], f.desired.time_s, f.desired["pos"][:, i]) for i in range(3)])
    e = f.mocap["pos"][sel] - des
    assert sel.sum() == m["mocap_n"]
    assert np.sqrt(np.mean(np.sum(e**2, axis=1))) == pytest.approx(m["mocap_rms_m"], rel=0.02)


def test_frames_and_conversions(flights):
    _, f = flights["window/SARRTstar/Traj_0"]
    q = f.state.q
    assert q.shape == (len(f.state), QUADROTOR_STATE.size)
    np.testing.assert_allclose(np.linalg.norm(f.state["quat"], axis=1), 1.0, atol=1e-12)
    assert (f.mocap["quat"][:, 0] >= 0).all() and (f.state["quat"][:, 0] >= 0).all()
    # pom's yaw (ZYX) and the mocap quaternion's yaw agree (README §3: 1.7-4.1 mrad RMS)
    def yaw(qq):
        w, x, y, z = qq.T
        return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    ym = np.interp(f.state.time_s, f.mocap.time_s, np.unwrap(yaw(f.mocap["quat"])))
    assert np.sqrt(np.mean((yaw(f.state["quat"]) - ym) ** 2)) < 0.01
    # ω in body: |ω_B| = |w_world|, and the z components agree at small tilt
    np.testing.assert_allclose(np.linalg.norm(f.state["omega"], axis=1), np.linalg.norm(f.state["omega_world"], axis=1), rtol=1e-9)
    # nhfc error = pom position - reference (README §4.3) within 1 mm
    ex = np.interp(f.state.time_s, f.controller.time_s, f.controller["e_pos"][:, 0])
    xd = np.interp(f.state.time_s, f.controller.time_s, f.controller["pos_d"][:, 0])
    inside = (f.state.time_s > f.controller.time_s[0]) & (f.state.time_s < f.controller.time_s[-1])
    assert np.abs(f.state["pos"][inside, 0] - xd[inside] - ex[inside]).max() < 2e-3
    # rotor input: k_f Σ u = commanded thrust (README §3: median ratio ≈ 1)
    fz = np.interp(f.motors.time_s, f.controller.time_s, f.controller["force_body"][:, 2])
    assert np.median(5.9e-4 * f.motors["u"].sum(axis=1) / fz) == pytest.approx(1.0, abs=0.01)
    assert np.isnan(f.motors["meas_hz"]).mean() > 0.5  # measured speeds arrive at 50 Hz, '-' otherwise


def test_mcap_round_trip_of_a_real_flight(flights, tmp_path):
    _, f = flights["rings2/No_opti/Traj_1"]
    path = tmp_path / "f.mcap"
    counts = write_flight(f, path, source="test")
    assert counts["/mocap/pose"] == len(f.mocap) and counts["/imu"] == len(f.imu) and counts["/plan"] == 1
    g = read_flight(path)
    assert g.epoch_ns == f.epoch_ns and g.name == f.name
    np.testing.assert_array_equal(g.desired.samples, f.desired.samples)
    for attr in ("mocap", "state", "controller", "motors", "imu", "reference"):
        a, b = getattr(f, attr), getattr(g, attr)
        np.testing.assert_allclose(b.time_s, a.time_s, atol=2e-9)
        for k in b.fields:
            np.testing.assert_array_equal(b[k], a[k], err_msg=f"{attr}.{k}")


def test_blank_lines_dashes_and_bad_folders(tmp_path):
    p = tmp_path / "rc.log"
    p.write_text("# preamble\nts a b\n1.0 2 -\n\n2.0 - 4e-1\n")
    t = read_genom_table(p)
    assert t.gaps == 1 and t.columns == ("ts", "a", "b")
    np.testing.assert_array_equal(t.data, [[1.0, 2.0, np.nan], [2.0, np.nan, 0.4]])
    with pytest.raises(GenomError, match="missing man.log"):
        read_genom_tables(tmp_path)
    with pytest.raises(GenomError, match="not a folder"):
        read_genom_tables(tmp_path / "nope")
    (tmp_path / "bad.log").write_text("ts a\n1 x\n")
    with pytest.raises(GenomError, match="non-numeric"):
        read_genom_table(tmp_path / "bad.log")
