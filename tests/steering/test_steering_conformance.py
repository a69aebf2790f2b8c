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
