"""The mocap source contract (:mod:`flightsamp.bridge.mocap`: ``next_frame(timeout_s) -> MocapFrame | None``,
``close()``), one test per clause over every source that runs without hardware: libmotioncapture's ``mock`` system
(:class:`MotionCaptureSource`, in its worker process), the SIL vehicle's datagrams (:class:`SilMocapSource`) and a
recorded flight (:class:`ReplaySource`). Each source is handed the same body pose (world ENU, 60° of yaw, 3 m up):
frames are finite poses, their capture times and sequence numbers increase, the pose comes out in ENU as it went in
(the NED conversion is the forwarder's), and a drop-out (position (0, 0, 0) with quaternion (0, 0, 0, 0), or NaN) is
never handed out as a pose."""

from __future__ import annotations

import math
import socket
import time

import numpy as np
import pytest

from flightsamp.bridge.mocap import SIL_MOCAP, SIL_MOCAP_MAGIC, MocapError, MotionCaptureSource, ReplaySource, SilMocapSource

POS_ENU_M = (1.0, 2.0, 3.0)
QUAT_WXYZ = (math.cos(math.pi / 6), 0.0, 0.0, math.sin(math.pi / 6))    # 60° yaw about ENU up
DROPOUTS = [((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0)), ((float("nan"), 2.0, 3.0), QUAT_WXYZ)]
N = 5


class _Mock:
    """libmotioncapture's mock system streaming the pose at 100 Hz; its drop-out: a body that the system reports as
    lost (the zero pose OptiTrack sends for an occluded body)."""

    def __init__(self):
        pytest.importorskip("motioncapture")
        body = "vehicle({},{},{},{},{},{},{})".format(*POS_ENU_M, *QUAT_WXYZ)
        self.source = MotionCaptureSource("mock", {"rigid_bodies": body, "frequency": "100"}, connect_timeout_s=30.0)

    def poses(self, n):
        return [self.source.next_frame(2.0) for _ in range(n)]

    def after_dropouts(self):
        lost = "lost(0,0,0,0,0,0,0)"
        try:
            src = MotionCaptureSource("mock", {"rigid_bodies": lost, "frequency": "100"}, body="lost", connect_timeout_s=1.0)
        except MocapError as e:   # no pose of the body within the timeout: what the bridge must see
            assert "'lost' streamed but lost" in str(e) and "\n" not in str(e)
            return []
        try:
            return [src.next_frame(0.5) for _ in range(3)]
        finally:
            src.close()


class _Sil:
    """SIL vehicle datagrams sent from a socket of the test; capture stamps 10 ms apart in the last second of
    CLOCK_MONOTONIC (the window the source trusts), so the times are the test's, not the scheduler's."""

    def __init__(self):
        self.source = SilMocapSource()
        self.tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.seq, self.t0 = 0, time.monotonic() - 0.5

    def _send(self, pos, quat):
        self.seq += 1
        self.tx.sendto(SIL_MOCAP.pack(SIL_MOCAP_MAGIC, self.seq, 0.01 * self.seq, self.t0 + 0.001 * self.seq, *pos, *quat),
                       ("127.0.0.1", self.source.port))

    def poses(self, n):
        out = []
        for _ in range(n):
            self._send(POS_ENU_M, QUAT_WXYZ)
            out.append(self.source.next_frame(2.0))
        return out

    def after_dropouts(self):
        out = []
        for pos, quat in DROPOUTS:
            self._send(pos, quat)
            out.append(self.source.next_frame(2.0))
        return out

    def close(self):
        self.tx.close()


class _Replay:
    """A recorded flight: N poses 10 ms apart, then the drop-outs, replayed at 10× speed."""

    def __init__(self):
        from flightsamp.logs.flight import Flight, Series

        pos = [POS_ENU_M] * N + [p for p, _ in DROPOUTS]
        quat = [QUAT_WXYZ] * N + [q for _, q in DROPOUTS]
        t = 0.01 * np.arange(len(pos))
        flight = Flight(name="contract", epoch_ns=1_700_000_000_000_000_000,
                        mocap=Series(t, {"pos": np.array(pos), "quat": np.array(quat)}))
        self.source = ReplaySource(flight, speed=10.0)

    def poses(self, n):
        return [self.source.next_frame(2.0) for _ in range(n)]

    def after_dropouts(self):
        return [self.source.next_frame(0.2) for _ in DROPOUTS]


@pytest.fixture(params=[_Mock, _Sil, _Replay], ids=["mock", "sil", "replay"])
def harness(request):
    h = request.param()
    yield h
    h.source.close()
    if hasattr(h, "close"):
        h.close()


def test_frames_are_finite_unit_poses(harness):
    for f in harness.poses(N):
        assert f is not None
        assert np.shape(f.pos) == (3,) and np.shape(f.quat) == (4,)
        assert np.all(np.isfinite(f.pos)) and np.all(np.isfinite(f.quat))
        assert abs(np.linalg.norm(f.quat) - 1.0) < 1e-6


def test_capture_times_and_sequence_numbers_increase(harness):
    frames = harness.poses(N)
    t_us, seq = [f.t_us for f in frames], [f.seq for f in frames]
    assert all(isinstance(t, int) for t in t_us)
    assert all(b > a for a, b in zip(t_us, t_us[1:])), t_us
    assert all(b > a for a, b in zip(seq, seq[1:])), seq
    assert 0 <= time.monotonic_ns() // 1000 - t_us[-1] < 60_000_000   # the companion's CLOCK_MONOTONIC µs


def test_the_pose_comes_out_in_world_enu_as_it_went_in(harness):
    for f in harness.poses(N):
        np.testing.assert_allclose(f.pos, POS_ENU_M, atol=1e-6)   # 3 m up is +z (ENU), not −z (NED)
        np.testing.assert_allclose(f.quat, QUAT_WXYZ, atol=1e-6)  # body FLU → ENU, scalar first, yaw +60°


def test_a_dropout_is_not_a_pose(harness):
    assert all(f is not None for f in harness.poses(N))   # the stream runs: what follows is the drop-outs alone
    got = harness.after_dropouts()
    assert all(f is None for f in got), [(f.pos.tolist(), f.quat.tolist()) for f in got if f is not None]
