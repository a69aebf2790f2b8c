"""Every Steering implementation honours the interface of flightsamp.steering.base."""

from __future__ import annotations

import numpy as np
import pytest

from flightsamp.steering.base import LocalTrajectory, Steering
from flightsamp.steering.dubins import DubinsSteering
from flightsamp.steering.kinospline import KinosplineSteering
from flightsamp.trajectory import DesiredTrajectory


def kino_case():
    start = np.array([[0, 0.5, 0], [0, 0, 0.2], [1, 0, 0], [0, 0, 0]], float)
    goal = np.array([[2, 0, 0], [1, 0.5, 0], [1.5, 0, 0], [1, 0, 0]], float)
    return KinosplineSteering(), start, goal


def dubins_case():
    return DubinsSteering(0.5), np.array([0, 0, 0.0]), np.array([1.5, 1.0, 2.0])


@pytest.mark.parametrize("make", [kino_case, dubins_case], ids=["kinospline", "dubins"])
def test_steering_contract(make):
    steering, start, goal = make()
    assert isinstance(steering, Steering)
    traj = steering.steer(start, goal)
    assert isinstance(traj, LocalTrajectory)
    assert 0 < traj.duration <= 1.0 + 1e-12  # truncated to the 1 s / 1 m local bound
    assert steering.distance(start, start) == pytest.approx(0.0, abs=1e-12)
    assert steering.distance(start, goal) > 0
    d = traj.sample(0.05)
    assert isinstance(d, DesiredTrajectory)
    assert d.duration_s <= traj.duration + 1e-12
    half = traj.truncated(traj.duration / 2)
    assert half.duration == pytest.approx(traj.duration / 2)
    assert np.allclose(np.asarray(half.evaluate(half.duration)), np.asarray(traj.evaluate(traj.duration / 2)))
    assert np.shape(half.end_state) == np.shape(start)
    # the end state of the truncated trajectory is a valid start of the next one
    nxt = steering.steer(traj.end_state, goal)
    assert nxt.duration > 0


@pytest.mark.parametrize("make", [kino_case, dubins_case], ids=["kinospline", "dubins"])
def test_fast_construction_matches_the_public_constructors(make):
    """The steering methods build their objects without re-validation; the results must be the same."""
    import copy
    import dataclasses
    import pickle

    steering, start, goal = make()
    traj = steering.steer(start, goal)
    tr = traj.sample(0.05)
    ref = DesiredTrajectory(tr.samples.copy(), tr.dt_s, tr.layout, tr.t0_s, {k: v.copy() for k, v in tr.extras.items()})
    assert tr.samples.flags.c_contiguous and not tr.samples.flags.writeable
    assert np.array_equal(tr.samples, ref.samples) and tr.extras.keys() == ref.extras.keys()
    assert all(v.flags.c_contiguous and len(v) == len(tr) for v in tr.extras.values())
    assert np.array_equal(tr.extras["time"], 0.05 * np.arange(len(tr)))
    # the same trajectory through the dataclass constructor, a copy and a pickle round trip
    rebuilt = dataclasses.replace(traj)
    for other in (rebuilt, copy.deepcopy(traj), pickle.loads(pickle.dumps(traj))):
        assert other.duration == traj.duration
        ts = np.linspace(0.0, traj.duration, 7)
        assert np.array_equal(other.evaluate(ts), traj.evaluate(ts))
        assert np.array_equal(other.sample(0.05).samples, tr.samples)
        assert np.array_equal(other.end_state, traj.end_state)


@pytest.mark.parametrize("make", [kino_case, dubins_case], ids=["kinospline", "dubins"])
def test_connect_truncates_or_connects_exactly(make):
    """connect() cuts an edge at max_duration (marked truncated, cuts recorded), connects exactly only within
    max_duration, and its duration lower bounds bound the untruncated duration (scalar and batched forms agree)."""
    steering, start, goal = make()
    g = steering.steering_goal(start, goal)
    full = steering.connect(start, g, max_duration=np.inf)
    assert full is not None and not full.truncated and full.cuts == ()
    T = full.duration
    assert T > 0.2 and np.allclose(np.asarray(full.trajectory.end_state), np.asarray(g), atol=1e-6)
    lb = steering.duration_lower_bound(start, g)
    assert 0 < lb <= T + 1e-9
    np.testing.assert_array_equal(steering.duration_lower_bounds(np.stack([start, start]), g), [lb, lb])
    np.testing.assert_array_equal(steering.duration_lower_bounds_from(start, np.stack([g, g])), [lb, lb])
    # extension: cut at half the duration, the cut recorded in the method's terms
    half = steering.connect(start, g, max_duration=T / 2)
    assert half.truncated and len(half.cuts) == 1 and half.duration == pytest.approx(T / 2)
    assert np.allclose(np.asarray(half.trajectory.evaluate(T / 4)), np.asarray(full.trajectory.evaluate(T / 4)))
    # an untruncated request returns the whole edge; an exact one only when it fits
    assert steering.connect(start, g, max_duration=T / 2, truncate=False).duration == pytest.approx(T)
    assert steering.connect(start, g, max_duration=T / 2, truncate=False, exact=True) is None
    exact = steering.connect(start, g, max_duration=T * 1.01, exact=True)
    assert exact is not None and not exact.truncated and exact.duration == pytest.approx(T)
    # the edge's samples are a DesiredTrajectory of the method's layout, starting at the start
    d = steering.sample_edge(half.trajectory, 0.05)
    whole = steering.sample_edge(full.trajectory, 0.05)
    assert isinstance(d, DesiredTrajectory) and d.layout is whole.layout
    dim = d["pos"].shape[1]
    np.testing.assert_allclose(d["pos"][0], start[:dim, 0] if start.ndim == 2 else start[:dim], atol=1e-9)
    n = int(T / 4 / 0.05)  # before the cut, the cut edge's samples are the whole edge's
    assert n >= 2 and np.allclose(d.samples[:n], whole.samples[:n])
    assert np.shape(steering.segment_limits)[0] >= 2 and steering.max_local_duration_s == pytest.approx(1.0)


@pytest.mark.parametrize("make", [kino_case, dubins_case], ids=["kinospline", "dubins"])
def test_cut_and_state_at_split_an_edge(make):
    """cut() shortens an edge at a local time (the cut recorded in the method's terms, none when it does not shorten),
    and state_at() gives the state on an edge in the steering's own layout: the start at 0, the goal at the end, the
    cut's end state at its end, and a valid start of the next edge."""
    steering, start, goal = make()
    g = steering.steering_goal(start, goal)
    full = steering.connect(start, g, max_duration=np.inf).trajectory
    T = full.duration
    assert np.allclose(steering.state_at(full, 0.0), np.asarray(start, float), atol=1e-9)
    assert np.allclose(steering.state_at(full, T), np.asarray(g), atol=1e-6)
    mid = steering.state_at(full, T / 3)
    assert np.shape(mid) == np.shape(start) and np.all(np.isfinite(mid))
    for zero_jerk in (True, False):
        cut, dur, cuts = steering.cut(full, T / 2, zero_jerk=zero_jerk)
        assert dur == pytest.approx(T / 2) and cut.duration == pytest.approx(T / 2) and len(cuts) == 1
        assert np.allclose(steering.state_at(cut, T / 4), steering.state_at(full, T / 4), atol=1e-6)
        assert np.allclose(steering.state_at(cut, dur), np.asarray(cut.end_state), atol=1e-9)
    # a second cut of a cut trajectory adds one more cut
    again, dur2, cuts2 = steering.cut(steering.cut(full, T / 2)[0], T / 4)
    assert dur2 == pytest.approx(T / 4) and len(cuts2) == 1
    # the default extension cut of connect() is cut() with zero jerk
    ext = steering.connect(start, g, max_duration=T / 2)
    assert ext.cuts == steering.cut(full, T / 2, zero_jerk=True)[2]


@pytest.mark.parametrize("make", [kino_case, dubins_case], ids=["kinospline", "dubins"])
def test_rebuild_replays_an_edge_from_its_record(make):
    """rebuild(start, goal, cuts, duration) — what a plan file records of an edge — gives back the edge connect() and
    cut() made, sample for sample, and each recorded cut replays through apply_cut()."""
    steering, start, goal = make()
    g = steering.steering_goal(start, goal)
    full = steering.connect(start, g, max_duration=np.inf)
    ext = steering.connect(start, g, max_duration=full.duration / 2)
    twice, dur2, cuts2 = steering.cut(ext.trajectory, ext.duration / 2, zero_jerk=False)
    for traj, cuts, dur in ((full.trajectory, full.cuts, full.duration), (ext.trajectory, ext.cuts, ext.duration),
                            (twice, ext.cuts + cuts2, dur2)):
        back = steering.rebuild(start, g, cuts, dur)
        assert back.duration == pytest.approx(traj.duration, abs=1e-12)
        assert np.array_equal(steering.sample_edge(back, 0.05).samples, steering.sample_edge(traj, 0.05).samples)
        assert np.allclose(np.asarray(back.end_state), np.asarray(traj.end_state), atol=1e-12)
    assert steering.apply_cut(full.trajectory, ext.cuts[0]).duration == pytest.approx(ext.duration)
    assert steering.rebuild(start, g).duration == pytest.approx(full.duration)
