"""``--mocap replay:LOG.mcap``: the bridge replays poses of a flight it is handed; reading the log is the caller's."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from flightsamp.bridge.mocap import ReplaySource, open_source
from flightsamp.logs.flight import Flight, Series, read_flight, write_flight

ROOT = Path(__file__).resolve().parents[2]


def _flight() -> Flight:
    t = np.array([0.0, 0.01, 0.02])
    pos = np.array([[0.0, 0.0, 1.0], [0.1, 0.0, 1.0], [0.2, 0.05, 1.1]])
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (3, 1))
    return Flight(name="replayed", epoch_ns=1_700_000_000_000_000_000, mocap=Series(t, {"pos": pos, "quat": quat}))


def test_bridge_mocap_imports_nothing_from_logs():
    tree = ast.parse((ROOT / "flightsamp/bridge/mocap.py").read_text())
    names = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    names += [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    assert not [m for m in names if m.startswith("flightsamp.logs")], names


def test_replay_spec_reads_the_log_with_the_given_reader_and_replays_its_poses(tmp_path):
    path = tmp_path / "flight.mcap"
    write_flight(_flight(), path, source="test")
    read: list[str] = []

    def reader(p):
        read.append(p)
        return read_flight(p)

    src = open_source(f"replay:{path}", read_log=reader)
    assert isinstance(src, ReplaySource) and read == [str(path)]
    frames = [src.frame_at(i, t_us=1000 * i) for i in range(3)]
    np.testing.assert_allclose([f.pos for f in frames], _flight().mocap["pos"])
    np.testing.assert_allclose([f.quat for f in frames], _flight().mocap["quat"])


def test_replay_spec_without_a_reader_is_a_one_line_error():
    with pytest.raises(ValueError, match="no log reader") as e:
        open_source("replay:flight.mcap")
    assert "\n" not in str(e.value)
