"""Kinospline.sample: bit-for-bit the per-axis evaluation, on many random edges, cuts, steps and axis choices."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightsamp.layout import QUADROTOR_DESIRED
from flightsamp.steering import _kinospline as kk
from flightsamp.steering import kinospline as ks
from flightsamp.steering._kinospline.common import NPIECE, _prop

_LAY = QUADROTOR_DESIRED


def _axis_reference(tk, st, snap, t_end, dt, n):
    """(x, v, a, j, s) of one axis on t = m·dt clamped to [0, min(t_end, tk[-1])], shape (n, 5): the piece that holds
    each time found by a forward scan, the state propagated from its knot by the compiled :func:`_prop`; plain
    Python (IEEE double operations, as the kernel's)."""
    out = np.zeros((n, 5))
    kk_ = 0
    t_end = min(t_end, tk[NPIECE])
    for m in range(n):
        t = min(max(dt * m, 0.0), t_end)
        while kk_ < NPIECE and not (tk[kk_ + 1] > tk[kk_] and t <= tk[kk_ + 1]):
            kk_ += 1
        if kk_ < NPIECE:
            s = snap[kk_]
            x, v, a, j = _prop(st[kk_, 0], st[kk_, 1], st[kk_, 2], st[kk_, 3], s, t - tk[kk_])
        else:
            s = 0.0
            x, v, a, j = _prop(st[NPIECE, 0], st[NPIECE, 1], st[NPIECE, 2], st[NPIECE, 3], 0.0, t - tk[NPIECE])
        out[m] = x, v, a, j, s
    return out


def _sample_reference(k: ks.Kinospline, dt: float, yaw_axis: int | None):
    """(q, extras) of ``k.sample(dt, yaw_axis)`` built axis by axis from :func:`_axis_reference`."""
    na = k.n_axes
    if yaw_axis is None:
        yaw_axis = 3 if na >= 4 else -1
    pos_axes = [i for i in range(na) if i != yaw_axis][:3]
    n = math.floor(k.duration / dt + 1e-9) + 1
    q = np.zeros((n, _LAY.size))
    jerk = np.zeros((n, 3))
    snap = np.zeros((n, 3))
    yaw_acc = np.zeros(n)
    for c, i in enumerate(pos_axes):
        ev = _axis_reference(k._tks[i], k._sts[i], k._snaps[i], float(k.duration), dt, n)
        q[:, _LAY["pos"].start + c] = ev[:, 0]
        q[:, _LAY["vel"].start + c] = ev[:, 1]
        q[:, _LAY["acc"].start + c] = ev[:, 2]
        jerk[:, c] = ev[:, 3]
        snap[:, c] = ev[:, 4]
    extras = {"jerk": jerk, "snap": snap, "time": dt * np.arange(n, dtype=np.int64)}
    if yaw_axis >= 0:
        ev = _axis_reference(k._tks[yaw_axis], k._sts[yaw_axis], k._snaps[yaw_axis], float(k.duration), dt, n)
        q[:, _LAY["yaw"].start] = ev[:, 0]
        q[:, _LAY["yaw_rate"].start] = ev[:, 1]
        yaw_acc[:] = ev[:, 2]
        extras["yaw_acc"] = yaw_acc
    return q, extras


def _random_edge(rng, n_axes: int):
    """A feasible random (start, goal, limits) of ``n_axes`` axes: positions within 2 m (rad), velocities and
    accelerations anywhere within their bounds, some axes at rest at both ends."""
    lims = np.vstack([ks.DEFAULT_LIMITS] * 2)[:n_axes].copy()
    while True:
        s = np.zeros((n_axes, 3))
        g = np.zeros((n_axes, 3))
        for i in range(n_axes):
            v, a = lims[i, 0], lims[i, 1]
            s[i] = [rng.uniform(-2, 2), rng.uniform(-v, v), rng.uniform(-a, a)]
            g[i] = [rng.uniform(-2, 2), rng.uniform(-v, v), rng.uniform(-a, a)]
            if rng.integers(4) == 0:
                s[i, 1:] = 0.0
                g[i, 1:] = 0.0
        if all(kk.check_boundary(s[i, 1], s[i, 2], g[i, 1], g[i, 2], lims[i]) == kk.OK for i in range(n_axes)):
            return s, g, lims


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and np.ascontiguousarray(a).tobytes() == np.ascontiguousarray(b).tobytes()


def _check(k: ks.Kinospline, dt: float, yaw_axis: int | None) -> None:
    tr = k.sample(dt, yaw_axis)
    q, extras = _sample_reference(k, dt, yaw_axis)
    assert _same_bits(tr.samples, q)
    assert set(tr.extras) == set(extras)
    for name, ref in extras.items():
        assert _same_bits(tr.extras[name], ref), name
        assert tr.extras[name].flags.c_contiguous
    assert np.isfinite(tr.samples).all()


def test_sampling_matches_the_per_axis_evaluation_bit_for_bit():
    rng = np.random.default_rng(20261221)
    cut = [0, 0, 0]  # per truncated variant: cases where it is shorter than the kinospline (not the same one)
    ramps = 0  # zero-jerk variants where some axis took the ramp (truncation mode 1)
    for case in range(120):
        n_axes = (4, 4, 4, 3, 2, 1, 5)[case % 7]
        s, g, lims = _random_edge(rng, n_axes)
        k = ks.steer(s, g, lims)
        variants = [k, k.truncated(1.0), k.truncated(1.0, zero_jerk=True), k.truncated(float(rng.uniform(0.05, 1.5)), zero_jerk=True)]
        for kv in variants:
            dt = (0.05, 0.01, float(rng.uniform(0.005, 0.2)), 0.7 * kv.duration + 1.0)[case % 4]
            yaw_axis = (None, -1, int(rng.integers(n_axes)))[case % 3]
            _check(kv, dt, yaw_axis)
        for i, kv in enumerate(variants[1:]):
            cut[i] += kv.duration < k.duration
        ramps += sum(bool((np.asarray(getattr(kv, "_truncation_modes", ())) == 1).any()) for kv in variants[2:])
    # the cuts are exercised: most truncations shorten the edge, and the zero-jerk ramp is sampled on some
    assert min(cut) >= 60, cut
    assert ramps >= 20, ramps


def test_sampling_ends_on_the_goal_with_a_step_that_divides_the_duration():
    """A step that divides the duration exactly: the last sample is the end state, at time duration."""
    start = np.zeros((4, 3))
    goal = np.array([[4.0, 0, 0], [1.0, 0, 0], [0.0, 0, 0], [0.5, 0, 0]])
    k = ks.steer(start, goal).truncated(1.0, zero_jerk=True)
    _check(k, 0.05, None)
    tr = k.sample(0.05)
    assert len(tr) == 21 and tr.extras["time"][-1] == pytest.approx(1.0, abs=1e-15)
    end = k.end_state
    assert np.allclose(tr["pos"][-1], end[:3, 0], rtol=0, atol=1e-12)
    assert np.allclose(tr["yaw"][-1, 0], end[3, 0], rtol=0, atol=1e-12)


def test_a_yaw_axis_beyond_the_axes_is_refused():
    start = np.zeros((4, 3))
    goal = np.array([[1.0, 0, 0], [0.5, 0, 0], [0.0, 0, 0], [0.2, 0, 0]])
    k = ks.steer(start, goal)
    with pytest.raises(ValueError, match="yaw_axis must be below the number of axes"):
        k.sample(0.05, yaw_axis=4)
