"""The Problem takes its steering and state space from the mission's System, and its edges are the steering's.

One test per shipped robot (parametrised over the registry): the problem's steering is the System's factory's, its
state space the System's, ``Problem.steer`` returns the segment of ``Steering.connect`` (truncated extension, exact
connection into the goal), and the per-robot parts (goal sample, root sample, embedding, sampling, plain check) are
the space's. A planar quadrotor problem steers to its planar altitude, not to the start's."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flightsamp.planning.base import Problem
from flightsamp.planning.spaces import StateSpace
from flightsamp.steering.base import Steering
from flightsamp.systems import SYSTEM_NAMES, get_system
from flightsamp.worlds import load_mission

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
MISSION_OF = {"quadrotor": "window.toml", "diff_drive": "diff_drive_corridor.toml"}


@pytest.mark.parametrize("name", SYSTEM_NAMES)
def test_the_problem_plans_with_the_systems_steering_and_space(name):
    system = get_system(name)
    mission = load_mission(MISSIONS / MISSION_OF[name])
    with Problem.from_mission(mission) as p:
        assert isinstance(p.steering, Steering) and type(p.steering) is type(system.steering_factory(mission))
        assert isinstance(p.space, StateSpace) and type(p.space) is type(system.state_space_factory())
        assert p.max_local_duration_s == pytest.approx(p.steering.max_local_duration_s)
        np.testing.assert_array_equal(p.limits, p.steering.segment_limits)
        # a truncated extension: the steering's cut edge, sampled on N = ceil(T/dt) grid points from the start
        seg = p.steer(p.start, p.goal)
        res = p.steering.connect(p.start, p.steer_goal(p.start, p.goal), max_duration=p.max_local_duration_s)
        assert res.truncated and seg.cuts == res.cuts and seg.duration == res.duration and not seg.terminal
        assert seg.desired.layout is system.desired_layout and seg.n_samples == int(np.ceil(seg.duration / p.dt_s - 1e-9))
        np.testing.assert_allclose(seg.desired.samples[0], p.space.desired_of_state(p, p.start), atol=1e-12)
        assert p.plain_check(seg.desired).feasible
        # an exact connection ends on the goal and carries the goal sample; a too short one is refused
        end = seg.end_state
        into = p.steer(end, p.goal, truncate=False, exact=True, max_duration=1e3, terminal=True)
        assert into is not None and into.terminal and into.cuts == ()
        np.testing.assert_array_equal(into.desired.samples[-1], p.goal_sample)
        assert p.is_goal(np.asarray(into.end_state)) and not p.is_goal(p.start)
        lb = p.duration_lower_bound(end, p.goal)
        assert 0 < lb <= into.duration + 1e-9
        assert p.steer(end, p.goal, truncate=False, exact=True, max_duration=0.5 * lb) is None
        # sampling stays in the bounds; the embedding has the space's dimension
        rng = np.random.default_rng(3)
        for _ in range(20):
            s = p.sample_state(rng)
            pos = s[:, 0][: len(p.bounds_min)] if np.ndim(s) == 2 else s[: len(p.bounds_min)]
            assert np.all(pos >= p.bounds_min) and np.all(pos <= p.bounds_max)
            assert p.embed(s).shape == (p.n_embedding,)


def test_a_planar_quadrotor_problem_steers_to_its_altitude_not_the_starts():
    mission = load_mission(MISSIONS / "two_ways.toml")
    with Problem.from_mission(mission) as p:
        alt = p.planar_altitude_m
        assert alt is not None and p.state_dimension == 4
        start = p.start.copy()
        start[2] = (alt + 0.5, 0.0, 0.0)
        g = p.steer_goal(start, p.goal)
        np.testing.assert_array_equal(g[2], [alt, 0.0, 0.0])
        # the stand-alone steering of the same mission keeps the start's altitude instead
        np.testing.assert_array_equal(p.steering.steering_goal(start, p.goal)[2], [alt + 0.5, 0.0, 0.0])


def test_rest_state_of_each_space():
    """The learned tubes' warm-up edge starts at the space's rest state: a kinospline state with zero rates and
    accelerations (none when the state is at rest already); a pose has none (the robot always drives)."""
    from flightsamp.planning.spaces import KinosplineSpace, PoseSpace

    s = np.array([[1.0, 0.5, 0.1], [2.0, 0.0, 0.0], [1.5, -0.2, 0.0], [0.3, 0.1, 0.0]])
    rest = KinosplineSpace().rest_state(s)
    np.testing.assert_array_equal(rest[:, 0], s[:, 0])
    assert not rest[:, 1:].any() and s[0, 1] == 0.5  # a new array
    assert KinosplineSpace().rest_state(rest) is None
    assert PoseSpace().rest_state(np.array([1.0, 2.0, 0.5])) is None


def test_flat_states_are_the_systems_states_with_its_quaternion_sign():
    """flat_states (batched, collision checks) equals quadrotor_state_from_desired (one sample, the closed loop's
    initial state) on random desired samples, quaternion sign included (qw ≥ 0): both give the same state, not merely
    the same attitude."""
    from flightsamp.dynamics.params import QuadrotorParams
    from flightsamp.layout import QUADROTOR_DESIRED as L
    from flightsamp.layout import QUADROTOR_STATE as S
    from flightsamp.planning.spaces import flat_states
    from flightsamp.systems.quadrotor import quadrotor_state_from_desired

    rng = np.random.default_rng(11)
    qd = rng.normal(size=(400, L.size))
    qd[:, L["acc"]] *= 3.0                             # m/s², tilts up to well past 45°
    qd[:, L["yaw"]] = rng.uniform(-np.pi, np.pi, size=(400, 1))
    flat = flat_states(qd, QuadrotorParams().g)
    one = np.stack([quadrotor_state_from_desired(x, QuadrotorParams()) for x in qd])
    assert np.all(flat[:, S["quat"]][:, 0] >= 0)
    np.testing.assert_allclose(flat, one, rtol=0, atol=1e-12)
