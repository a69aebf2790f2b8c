"""The MCAP reader (:mod:`flightsamp.logs.mcap_reader`): a log's info (counts per channel, time span), and files that
are not MCAP or not there as one :class:`LogError`."""

from __future__ import annotations

import math

import pytest

from flightsamp.logs.mcap_reader import LogError, log_info
from flightsamp.logs.mcap_writer import LogWriter, pose_message

from .logs_testdata import T0


def test_info_counts_and_span(tmp_path):
    path = tmp_path / "info.mcap"
    with LogWriter(path, t0_ns=T0) as w:
        for k in range(200):
            w.write("/imu", {"gyro": [0, 0, 0], "accel": [0, 0, 9.81]}, T0 + k * 5_000_000)
        for k in range(50):
            w.write("/mocap/pose", pose_message(T0, [0, 0, k], [1, 0, 0, 0]), T0 + k * 20_000_000)
    info = log_info(path)
    ch = {c["topic"]: c for c in info["channels"]}
    assert info["complete"] and info["messages"] == 250
    assert ch["/imu"]["messages"] == 200 and ch["/mocap/pose"]["messages"] == 50
    assert info["start_ns"] == T0 and info["end_ns"] == T0 + 995_000_000
    assert math.isclose(info["duration_s"], 0.995)


def test_not_mcap_is_a_log_error(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_text("hello")
    with pytest.raises(LogError, match="not an MCAP file"):
        log_info(p)
    with pytest.raises(LogError, match="no such file"):
        log_info(tmp_path / "missing.mcap")
