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
