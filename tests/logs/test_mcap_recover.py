"""Recovery of an unfinished MCAP log (:mod:`flightsamp.logs.mcap_recover`): a writer killed with SIGKILL loses at most
its last quarter second, the recovered file is complete with a summary any MCAP reader uses; recovery never overwrites
its input."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from flightsamp.logs.mcap_reader import LogError, iter_messages, log_info
from flightsamp.logs.mcap_recover import recover_log
from flightsamp.logs.mcap_writer import LogWriter

from .logs_testdata import ROOT, T0

_CHILD = textwrap.dedent("""
    import sys, time
    from flightsamp.logs.mcap_writer import LogWriter
    w = LogWriter(sys.argv[1], source="kill-test")
    k = 0
    t_start = time.time()
    while True:
        for _ in range(50):
            w.write("/state", {"pos": [k, 0.0, 1.0], "vel": [0.0, 0.0, 0.0], "quat": [1.0, 0.0, 0.0, 0.0], "omega": [0.0, 0.0, 0.0]})
            k += 1
        if k == 5000:
            print("ready", flush=True)
        time.sleep(0.005)
""")


def test_kill_9_loses_at_most_the_last_quarter_second(tmp_path):
    path = tmp_path / "killed.mcap"
    child = subprocess.Popen([sys.executable, "-c", _CHILD, str(path)], stdout=subprocess.PIPE, text=True,
                             env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        assert child.stdout.readline().strip() == "ready"
        time.sleep(0.6)
        t_kill = time.time_ns()
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.wait(timeout=10)
    info = log_info(path)
    assert not info["complete"]
    msgs = list(iter_messages(path, ["/state"]))
    seq = [int(m["pos"][0]) for _, _, m in msgs]
    assert seq == list(range(len(seq))), "a contiguous prefix of what was written"
    lag_s = (t_kill - msgs[-1][1]) * 1e-9
    assert 0 <= lag_s <= 0.25, f"lost the last {lag_s:.3f} s"
    fixed = tmp_path / "fixed.mcap"
    res = recover_log(path, fixed)
    n_all = len(list(iter_messages(path)))              # each /state with its /state/pose and /tf views
    assert n_all == 3 * len(msgs) and res["messages"] == n_all and not res["input_complete"]
    info2 = log_info(fixed)
    assert info2["complete"] and info2["messages"] == n_all
    assert info2["metadata"]["flightsamp"]["source"] == "kill-test"
    from mcap.reader import make_reader  # the finished file has a summary any MCAP reader uses

    with open(fixed, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary.statistics.message_count == n_all


def test_recover_refuses_to_overwrite_its_input(tmp_path):
    p = tmp_path / "a.mcap"
    with LogWriter(p) as w:
        w.write("/imu", {"gyro": [0, 0, 0], "accel": [0, 0, 0]}, T0)
    with pytest.raises(LogError):
        recover_log(p, p)
