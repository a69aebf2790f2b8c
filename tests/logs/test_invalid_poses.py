"""Mocap records that are not poses (drop-outs: position (0, 0, 0), quaternion (0, 0, 0, 0); non-finite values) are
dropped by ``import-genom`` and counted, never judged as deviations, and never sent by ``replay``."""

from __future__ import annotations

import argparse

import numpy as np
import pytest
from genom_edit import copy_with_pom_meas

from flightsamp.bridge.replay import ReplayConfig, load_replay
from flightsamp.cli import conformance, import_genom, import_ulog, log, replay, review
from flightsamp.control.rotations import pose_is_valid
from flightsamp.logs.conformance import flight_tubes, tube_conformance
from flightsamp.logs.flight import Flight, Series, read_flight, valid_pose_mask, write_flight
from flightsamp.logs.genom import read_genom_flight, read_genom_table

from .logs_testdata import CAMP

FLIGHT = CAMP / "window/SARRTstar/Traj_1"
T0 = 1_700_000_000_000_000_000


def run(*argv):
    p = argparse.ArgumentParser(prog="flightsamp")
    sub = p.add_subparsers(dest="command")
    for command in (log, import_genom, import_ulog, review, conformance, replay):
        command.add_parser(sub)
    args = p.parse_args([str(a) for a in argv])
    return args.func(args)


def test_valid_pose_mask():
    pos = [[1.0, 2.0, 1.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [np.nan, 0, 1], [1.0, 2.0, 1.0], [1.0, 2.0, 1.0]]
    quat = [[1.0, 0, 0, 0], [0.0, 0, 0, 0], [0.0, 0.6, 0.8, 0.0], [1.0, 0, 0, 0], [0.5, 0, 0, 0], [np.inf, 0, 0, 0]]
    assert valid_pose_mask(pos, quat).tolist() == [True, False, True, False, False, False]
    assert [pose_is_valid(p, q) for p, q in zip(pos, quat)] == [True, False, True, False, False, False]


@pytest.fixture(scope="module")
def with_dropouts(tmp_path_factory):
    """The flight's folder with 12 mocap drop-outs (all zero, as OptiTrack logs them) and 1 row with a '-' field
    inserted among its pom_meas rows."""
    def dropouts(lines, cols, mocap_rows):
        pose_cols = [cols.index(c) for c in ("x", "y", "z", "qw", "qx", "qy", "qz")]
        out = list(lines)
        for n, i in enumerate(mocap_rows[40:40 + 13 * 20:20]):           # after every 20th mocap row from the 40th
            f = lines[i].split()
            f[cols.index("ts")] = f"{float(f[cols.index('ts')]) + 0.001:.9f}"
            for c in pose_cols:
                f[c] = "0"
            if n == 12:
                f[pose_cols[4]] = "-"                                     # qx missing: NaN
                f[pose_cols[3]] = "1"
            out[i] = lines[i] + "\n" + " ".join(f)
        return out

    folder = copy_with_pom_meas(FLIGHT, tmp_path_factory.mktemp("genom") / "window" / "SARRTstar" / "Traj_1", dropouts)
    assert len(read_genom_table(folder / "pom_meas.log")) == len(read_genom_table(FLIGHT / "pom_meas.log.xz")) + 13
    return folder


def test_import_drops_and_counts_dropouts(with_dropouts, tmp_path, capsys):
    clean = read_genom_flight(FLIGHT)
    out = tmp_path / "flight.mcap"
    capsys.readouterr()
    assert run("import-genom", with_dropouts, "-o", out) == 0
    f = read_flight(out)
    assert len(f.mocap) == len(clean.mocap) == 515
    assert "invalid samples dropped (drop-outs, non-finite): mocap 13" in capsys.readouterr().out
    np.testing.assert_array_equal(f.mocap["pos"], clean.mocap["pos"])
    assert valid_pose_mask(f.mocap["pos"], f.mocap["quat"]).all()
    assert f.metadata["invalid_samples"] == '{"mocap": 13, "state": 0}'
    # judged as the clean flight: no 2 m "deviation" at a drop-out
    tubes = flight_tubes(clean)
    a = tube_conformance(clean, tubes.q_n, tubes.r_q, tubes.time_s)
    b = tube_conformance(f, tubes.q_n, tubes.r_q, tubes.time_s)
    assert b.n_samples == a.n_samples and b.worst_ratio == pytest.approx(a.worst_ratio)
    assert np.abs(b.deviation_m).max() < 0.3


def _flight_with_dropouts():
    t = np.arange(60) * 0.01
    pos = np.column_stack([0.5 + 0.1 * t, np.full(60, -0.3), np.full(60, 1.0)])
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (60, 1))
    bad = [0, 10, 11, 30]
    pos[bad], quat[bad] = 0.0, 0.0                                  # drop-outs, the first pose among them
    pos[45, 1] = np.nan
    zeros = np.zeros((60, 3))
    return Flight(name="f", epoch_ns=T0, mocap=Series(t + 0.005, {"pos": pos, "quat": quat}),
                  reference=Series(t, {"pos": pos * 0 + [0.5, -0.3, 1.0], "vel": zeros, "acc": zeros, "yaw": np.zeros(60),
                                       "yaw_rate": np.zeros(60)})), 5


def test_replay_never_sends_an_invalid_pose(tmp_path):
    from flightsamp.sim.sitl.replay import replay_embedded

    from flightsamp.logs.mcap_reader import iter_messages
    from flightsamp.logs.mcap_writer import LogWriter

    flight, n_bad = _flight_with_dropouts()
    write_flight(flight, tmp_path / "f.mcap")
    s = load_replay(tmp_path / "f.mcap", setpoints="none")
    assert len(s.mocap_t_ns) == 60 - n_bad and s.mocap_invalid == n_bad
    assert s.start_pose()[0] == pytest.approx((0.5 + 0.01 * 0.1, -0.3, 0.0))   # under the first real pose, not (0, 0)
    with LogWriter(tmp_path / "out.mcap", source="replay") as log:
        res = replay_embedded(s, ReplayConfig(speed=None), log=log)
    assert res.ok and res.mocap_sent == 60 - n_bad
    sent = [m for _, _, m in iter_messages(tmp_path / "out.mcap", topics=["/vision"])]
    assert len(sent) == 60 - n_bad and all(pose_is_valid(v["pos"], v["quat"]) for v in sent)
    # the replay loop itself refuses a pose that is not one (a source that did not go through load_replay)
    s.mocap.quat[3] = 0.0
    res = replay_embedded(s, ReplayConfig(speed=None))
    assert res.mocap_invalid == 1 and res.mocap_sent == 60 - n_bad - 1


def test_conformance_leaves_out_samples_that_are_not_poses():
    """A log written before the importer dropped them (or by another tool) still holds drop-outs: not judged."""
    flight, n_bad = _flight_with_dropouts()
    t = np.arange(60) * 0.01
    q_n = np.zeros((60, 13))
    q_n[:, 0:3] = flight.mocap["pos"][1]
    q_n[:, 0] = 0.5 + 0.1 * (t + 0.005)
    r_q = np.full((60, 13), 0.02)
    c = tube_conformance(flight, q_n, r_q, t)
    assert c.n_invalid == n_bad and c.n_samples == 60 - n_bad - 1       # the last pose is 5 ms after the tubes end
    assert c.share_inside_all == 1.0 and c.worst_ratio < 0.1 and c.to_dict()["n_invalid_samples"] == n_bad
