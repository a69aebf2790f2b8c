"""VisionForwarder's forwarding-latency record: bounded over a flight of any length, exact on a short one."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightsamp.bridge.mocap import LATENCY_WINDOW, MocapFrame, VisionForwarder

QUAT_WXYZ = (math.cos(math.pi / 6), 0.0, 0.0, math.sin(math.pi / 6))   # 60° yaw about ENU up


class _Link:
    def __init__(self):
        self.sent = []

    def send(self, msg):
        self.sent.append(msg)


def _fly(n_frames: int, window: int, seed: int = 0):
    """``n_frames`` 100 Hz frames, each sent with a latency drawn in [100, 5000) µs; the forwarder and the latencies."""
    rng = np.random.default_rng(seed)
    lat = rng.integers(100, 5000, size=n_frames)
    now = {"t": 0}
    link = _Link()
    fwd = VisionForwarder(link, "odometry", monotonic_us=lambda: now["t"], time_ns=lambda: 0, latency_window=window)
    for k in range(n_frames):
        t_us = 1_000_000 + 10_000 * k
        now["t"] = t_us + int(lat[k])
        fwd.send(MocapFrame(t_us, np.array([1.0, 2.0, 3.0 + 1e-3 * k]), np.array(QUAT_WXYZ), seq=k))
    assert len(link.sent) == fwd.sent == n_frames
    return fwd, lat


def test_latency_record_stays_bounded_over_many_frames():
    fwd, lat = _fly(2000, window=50)
    assert len(fwd.latencies_us) == 50 and list(fwd.latencies_us) == lat[-50:].tolist()   # the newest frames
    st = fwd.latency_stats()
    assert (st.count, st.window) == (2000, 50)
    assert st.max_us == lat.max() and st.mean_us == pytest.approx(lat.mean(), rel=1e-12)   # over every frame
    assert st.p99_us == np.percentile(lat[-50:], 99)


def test_latency_statistics_of_a_short_run_are_those_of_every_frame():
    fwd, lat = _fly(300, window=LATENCY_WINDOW)
    assert list(fwd.latencies_us) == lat.tolist()
    st = fwd.latency_stats()
    assert (st.count, st.window) == (300, 300)
    assert (st.p50_us, st.p99_us, st.max_us) == (np.percentile(lat, 50), np.percentile(lat, 99), lat.max())
    assert st.mean_us == pytest.approx(lat.mean(), rel=1e-12)


def test_latency_statistics_before_the_first_frame_are_nan_and_a_window_below_one_is_refused():
    st = VisionForwarder(_Link()).latency_stats()
    assert st.count == 0 and all(math.isnan(v) for v in (st.mean_us, st.max_us, st.p50_us, st.p99_us))
    with pytest.raises(ValueError, match="latency_window"):
        VisionForwarder(_Link(), latency_window=0)
