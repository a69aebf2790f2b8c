"""DeepSARRT / DeepSARRT* (Alg. 6.2): the hidden state lives in the nodes, plans are checked exactly, mismatches fail."""

import dataclasses

import numpy as np
import pytest

from flightsamp.control.lee import LeeGains
from flightsamp.learning.backend import ModelMismatchError
from flightsamp.planning.base import Problem, StopCondition, concatenate
from flightsamp.planning.deep import DeepSARRT, DeepSARRTStar
from flightsamp.planning.edges import LearnedTubeEdges
from flightsamp.planning.registry import planner_class
from flightsamp.planning.tree import path_to
from flightsamp.sensitivity.tube_backends import DeepConditions, EdgeTubes, LearnedTubes
from flightsamp.systems.quadrotor import quadrotor_lee
from flightsamp.worlds import load_mission


@pytest.fixture(scope="module")
def free_space():
    with Problem.from_mission(load_mission("missions/free_space.toml"), integrator="euler") as p:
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
    be = pl.validator.backend.model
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
    other = dataclasses.replace(free_space, closed_loop=quadrotor_lee(gains=LeeGains(k_v=(5.0, 5.0, 12.0)),
                                                                       integrator="euler"))
    with pytest.raises(ModelMismatchError, match="k_v"):
        DeepSARRT(other).solve(np.random.default_rng(0), StopCondition(5, None))


class _ZeroRadii(LearnedTubes):
    """A learned backend that always under-predicts (zero radii): every learned check passes on the nominal alone."""

    def predict(self, desired, cond):
        t = super().predict(desired, cond)
        return EdgeTubes(np.zeros_like(t.r_pos), np.zeros_like(t.r_u), t.u, t.final)


def test_exact_verification_prunes_the_first_failing_edge():
    # a chain of edges straight from the start to the goal of the window mission: it hits the window frame on its
    # second edge (sample 35 of 86); the exact check of the path must fail there and prune that edge's subtree only
    from flightsamp.planning.base import PhaseTimer, PlanStats

    with Problem.from_mission(load_mission("missions/window.toml"), integrator="euler") as p:
        pl = DeepSARRT(p)
        pl.stats, pl.timer = PlanStats(), PhaseTimer()
        node = pl.init_tree()
        while not node.is_goal:
            seg = p.steer(node.state, p.goal, truncate=True, terminal=True)
            node = pl.add_node(node, p.goal.copy() if seg.terminal else seg.end_state, seg, 1.0, None, None, None, seg.terminal)
        nodes = path_to(node)
        assert pl.exact_verify(nodes[1])  # the first edge alone is robust
        assert not pl.exact_verify(node)
        ex = pl.stats.extra
        assert ex["exact_path_checks"] == 2 and ex["exact_path_rejections"] == 1
        assert [n.alive for n in nodes] == [True, True] + [False] * (len(nodes) - 2) and ex["pruned_nodes"] == len(nodes) - 2
        assert nodes[2] not in nodes[1].children and nodes[1].id in nodes[2].collide
        assert pl.best_goal() is None and pl.on_goal(nodes[1]) is not None  # the dead goal is gone; on_goal verifies


def test_underpredicting_model_never_yields_a_non_robust_plan():
    # zero predicted radii: the learned checks see the nominal alone; whatever the tree finds, the returned plan's
    # exact tubes pass (the exact check refuses the others)
    with Problem.from_mission(load_mission("missions/window.toml"), integrator="euler") as p:
        pl = DeepSARRT(p, validator=LearnedTubeEdges(_ZeroRadii(p.closed_loop, p.dt_s, inflate=False)))
        r = pl.solve(np.random.default_rng(7), StopCondition(2000, 60.0))
        assert not r.solved or r.robust
        assert r.stats.extra["pruned_nodes"] >= r.stats.extra["exact_path_rejections"]


def test_learned_tubes_are_inflated_by_the_stored_margins(free_space):
    from flightsamp.learning.backend import SHIPPED_CARD
    from flightsamp.learning.card import load_card

    cl, dt = free_space.closed_loop, free_space.dt_s
    inflated, plain = LearnedTubes(cl, dt), LearnedTubes(cl, dt, inflate=False)
    m = inflated.model.margins
    assert m == load_card(SHIPPED_CARD)["margins"] and m["quantile"] == 0.999
    assert np.all(np.asarray(m["r_q"]) > 0) and np.all(np.asarray(m["u_r_u"]) > 0)
    assert np.all(np.asarray(m["max"]["r_q"]) >= np.asarray(m["r_q"]))
    seg = free_space.steer(free_space.start, free_space.goal, truncate=True)
    root = inflated.root(free_space.root_conditions)
    a, b = inflated.predict(seg.desired, root), plain.predict(seg.desired, root)
    np.testing.assert_allclose(a.r_pos - b.r_pos, np.broadcast_to(m["r_q"], b.r_pos.shape))
    np.testing.assert_allclose(a.r_u - b.r_u, np.broadcast_to(m["u_r_u"], b.r_u.shape))
    np.testing.assert_array_equal(a.u, b.u)
