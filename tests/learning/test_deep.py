"""DeepSARRT / DeepSARRT* (Alg. 6.2): the hidden state lives in the nodes, plans are checked exactly, mismatches fail."""

import dataclasses

import numpy as np
import pytest

from flightsamp.control.lee import LeeGains
from flightsamp.learning.backend import ModelMismatchError
from flightsamp.planning.base import Problem, StopCondition, concatenate
from flightsamp.planning.deep import DeepConditions, DeepSARRT, DeepSARRTStar
from flightsamp.planning.registry import planner_class
from flightsamp.planning.tree import path_to
from flightsamp.sensitivity.closed_loop import quadrotor_lee
from flightsamp.worlds import load_mission


@pytest.fixture(scope="module")
def free_space():
    with Problem.from_mission(load_mission("missions/free_space.toml")) as p:
        yield p


@pytest.mark.parametrize("cls", [DeepSARRT, DeepSARRTStar])
def test_deep_planners_solve_free_space_and_carry_hidden_states(free_space, cls):
    pl = cls(free_space)
    r = pl.solve(np.random.default_rng(0), StopCondition(300, 60.0))
    assert r.solved and r.robust  # the plan passes the exact robust check of the whole path
    ex = r.stats.extra
    assert ex["predictions"] == ex["input_rejections"] + ex["nominal_sims"] and ex["nominal_sims"] >= len(r.segments)
    # every node's hidden state is the GRU's state after one pass over its root-to-node desired trajectory
    goal = pl.best_goal()
    nodes = path_to(goal)
    assert all(isinstance(n.cond, DeepConditions) for n in nodes)
    be = pl.tube_backend.model
    one = be.predict(concatenate([n.segment for n in nodes[1:]]), nodes[0].cond.hidden)
    np.testing.assert_allclose(goal.cond.hidden, one.final, atol=1e-5)
    # and its nominal state is the nominal closed loop's at the end of that trajectory
    sim = free_space.closed_loop.tubes(r.desired, free_space.root_conditions)
    np.testing.assert_allclose(goal.cond.state[:3], sim.final.state[:3], atol=1e-6)


def test_registered_and_exact_backend_option(free_space):
    assert planner_class("deep_sarrt") is DeepSARRT and planner_class("deep_sarrt_star") is DeepSARRTStar
    r = DeepSARRT(free_space, backend="exact").solve(np.random.default_rng(1), StopCondition(300, 60.0))
    assert r.solved and r.robust
    with pytest.raises(ValueError, match="sensitivity"):
        from flightsamp.planning.costs import make_cost

        DeepSARRTStar(free_space, cost=make_cost("sensitivity"))


def test_mission_with_other_gains_refuses_the_model(free_space):
    other = dataclasses.replace(free_space, closed_loop=quadrotor_lee(gains=LeeGains(k_v=(5.0, 5.0, 12.0))))
    with pytest.raises(ModelMismatchError, match="k_v"):
        DeepSARRT(other).solve(np.random.default_rng(0), StopCondition(5, None))
