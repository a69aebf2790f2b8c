"""libmotioncapture sources (``--mocap vicon:HOST`` / ``optitrack:HOST`` …): connect timeout, Ctrl-C, frame times.

An unreachable server is a loopback address where nothing listens: libmotioncapture's OptiTrack and Vicon clients
then block in ``connect`` forever (holding the GIL), which the worker process of :class:`MotionCaptureSource` keeps
away from the bridge.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("motioncapture")

from flightsamp.bridge.mocap import MocapError, MotionCaptureSource, _frame_times, open_source  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def _workers_of(pid: int) -> list[int]:
    """Child processes of ``pid`` running the mocap worker (Linux /proc)."""
    out = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            kids = (task / "children").read_text().split()
        except OSError:
            continue
        for k in kids:
            try:
                if b"flightsamp.bridge.mocap" in Path(f"/proc/{k}/cmdline").read_bytes():
                    out.append(int(k))
            except OSError:
                pass
    return out


def _ignores_sigint(pid: int) -> bool:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigIgn:"):
            return bool(int(line.split()[1], 16) & (1 << (signal.SIGINT - 1)))
    return False


@pytest.mark.parametrize("kind", ["optitrack", "vicon"])
def test_unreachable_server_is_a_one_line_error_within_the_timeout(kind):
    with pytest.raises(MocapError) as e:
        open_source(f"{kind}:127.0.0.1", connect_timeout_s=0.3)
    msg = str(e.value)
    assert "\n" not in msg and f"{kind} 127.0.0.1" in msg and "no answer" in msg and "0.3 s" in msg
    assert _workers_of(os.getpid()) == []   # the blocked worker was stopped, not left behind


def test_mock_source_delivers_the_newest_pose_with_capture_times():
    src = MotionCaptureSource("mock", {"rigid_bodies": "vehicle(1,2,3,1,0,0,0)", "frequency": "100"}, connect_timeout_s=10.0)
    try:
        f1 = src.next_frame(1.0)
        assert f1 is not None and np.allclose(f1.pos, [1, 2, 3]) and np.allclose(f1.quat, [1, 0, 0, 0])
        now_us = time.monotonic_ns() // 1000
        assert 0 <= now_us - f1.t_us < 60_000_000   # CLOCK_MONOTONIC µs, the bridge's clock, not a future stamp
        f2 = src.next_frame(1.0)
        assert f2 is not None and f2.seq > f1.seq and f2.t_us >= f1.t_us
    finally:
        src.close()
    assert _workers_of(os.getpid()) == []


def test_unknown_body_names_the_bodies_seen():
    with pytest.raises(MocapError, match=r"no rigid body 'drone'.*seen: vehicle"):
        MotionCaptureSource("mock", {"rigid_bodies": "vehicle(0,0,0,1,0,0,0)", "frequency": "100"}, body="drone",
                            connect_timeout_s=0.5)


class _Latency:
    def __init__(self, value):
        self.value = value


class _SystemWithStamps:
    """A binding that exposes libmotioncapture's C++ ``timeStamp()`` (µs) and ``latency()`` (s)."""

    def timeStamp(self):
        return 123_456_789

    def latency(self):
        return [_Latency(0.004), _Latency(0.0015)]


class _SystemWithoutStamps:
    rigidBodies: dict = {}


def test_frame_times_use_the_systems_stamp_and_latency_where_given():
    t_us, stamp = _frame_times(_SystemWithStamps(), 10_000_000)
    assert t_us == 10_000_000 - 5_500 and stamp == pytest.approx(123.456789)
    t_us, stamp = _frame_times(_SystemWithoutStamps(), 10_000_000)   # the 1.1 binding: receipt time, no stamp
    assert t_us == 10_000_000 and np.isnan(stamp)


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory):
    from flightsamp.cli import main

    plan = tmp_path_factory.mktemp("mocap") / "plan.json"
    assert main(["plan", str(ROOT / "missions/free_space.toml"), "--planner", "sarrt", "--seed", "0", "--max-iterations", "400",
                 "-q", "-o", str(plan)]) == 0
    return plan


def _fly(plan, *extra) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "flightsamp.cli", "fly", str(plan), "--connect", "udpout://127.0.0.1:9",
                             "--mocap", "optitrack:127.0.0.1", *extra], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)


def test_fly_with_an_unreachable_mocap_exits_1_with_one_line(plan_file):
    p = _fly(plan_file, "--mocap-timeout", "0.3")
    out, err = p.communicate(timeout=120)
    assert p.returncode == 1, (out, err)
    assert err.strip().splitlines() == [err.strip()] and "flightsamp fly: mocap optitrack 127.0.0.1: no answer" in err


def test_ctrl_c_while_the_mocap_connects_is_a_clean_interrupt(plan_file):
    p = _fly(plan_file, "--mocap-timeout", "600")
    try:
        deadline = time.monotonic() + 120
        workers = []
        while time.monotonic() < deadline and not (workers and all(_ignores_sigint(w) for w in workers)):
            workers = _workers_of(p.pid)
            time.sleep(0.05)
        assert workers, "the mocap worker never started"
        os.killpg(p.pid, signal.SIGINT)   # a terminal's Ctrl-C: the whole process group
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 1 and err.strip() == "flightsamp fly: interrupted", (out, err)
    for w in workers:
        assert not Path(f"/proc/{w}").exists() or "zombie" in Path(f"/proc/{w}/status").read_text()
