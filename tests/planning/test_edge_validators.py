"""Contract of every EdgeValidator (plain, robust, particles, learned tubes on both tube backends) on the same edges."""

import dataclasses
import math

import numpy as np
import pytest

from flightsamp.planning.base import PhaseTimer, PlanStats, Problem
from flightsamp.planning.edges import REJECTED, EdgeCheck, LearnedTubeEdges, ParticleEdges, PlainEdges, RobustEdges
from flightsamp.planning.rrt import RRT
from flightsamp.sensitivity.tube_backends import ExactTubes, LearnedTubes
from flightsamp.worlds import load_mission
from flightsamp.worlds.feasibility import FeasibilityChecker

VALIDATORS = ["plain", "robust", "particles", "learned", "learned_exact"]
TUBE_VALIDATORS = ["robust", "learned", "learned_exact"]


@pytest.fixture(scope="module")
def free_space():
    with Problem.from_mission(load_mission("missions/free_space.toml"), integrator="euler") as p:
        yield p


def make(name, problem):
    if name == "plain":
        return PlainEdges()
    if name == "robust":
        return RobustEdges()
    if name == "particles":
        v = ParticleEdges()
        v.draw(problem.closed_loop, np.random.default_rng(0), 8)
        return v
    if name == "learned":
        return LearnedTubeEdges(LearnedTubes(problem.closed_loop, problem.dt_s))
    return LearnedTubeEdges(ExactTubes(problem.closed_loop))


def host(problem, validator):
    """A tree planner holding ``validator``, its tree started (the validator's root conditions and payload)."""
    pl = RRT(problem, validator=validator)
    pl.stats, pl.timer = PlanStats(), PhaseTimer()
    return pl, pl.init_tree()


@pytest.mark.parametrize("name", VALIDATORS)
def test_open_edge_is_accepted_with_consistent_fields(free_space, name):
    v = make(name, free_space)
    pl, root = host(free_space, v)
    seg = free_space.steer(free_space.start, free_space.goal, truncate=True)
    chk = pl.check_edge(root, seg)
    assert isinstance(chk, EdgeCheck) and chk.feasible
    assert math.isfinite(chk.cost) and chk.cost == pytest.approx(seg.duration)  # the default objective: duration, s
    assert pl.stats.checks == 1
    assert (chk.final is not None) == v.chains_conditions
    if name == "robust":
        assert chk.tubes is not None and np.all(chk.tubes.r_pos >= 0) and len(chk.tubes.q_n) == len(seg.desired)
    else:
        assert chk.tubes is None
    if name == "particles":
        assert chk.payload.shape == (8, free_space.closed_loop.n_q) and np.all(np.isfinite(chk.payload))
    else:
        assert chk.payload is None
    # the node it makes chains: an edge from it passes the same check
    child = pl.add_edge(root, seg.end_state, seg, chk, False)
    seg2 = free_space.steer(child.state, free_space.goal, truncate=True)
    assert pl.check_edge(child, seg2).feasible


@pytest.mark.parametrize("name", TUBE_VALIDATORS)
def test_tube_touching_the_bounds_is_refused_where_plain_accepts(free_space, name):
    """Bounds 1 mm beyond the desired positions of the edge: the flat states pass, the tubes (cm) do not."""
    seg = free_space.steer(free_space.start, free_space.goal, truncate=True)
    pos = seg.desired.samples[:, :3]
    tight = FeasibilityChecker(free_space.checker.world, free_space.checker.input_limits,
                               (pos.min(axis=0) - 1e-3, pos.max(axis=0) + 1e-3))
    p = dataclasses.replace(free_space, checker=tight)
    plain, _ = host(p, PlainEdges())
    assert plain.check_edge(plain.nodes[0], seg).feasible
    exact = p.closed_loop.tubes(seg.desired, p.root_conditions)
    assert exact.r_pos.max() > 1e-2  # the tube reaches beyond the bounds
    pl, root = host(p, make(name, p))
    chk = pl.check_edge(root, seg)
    assert chk is REJECTED and not chk.feasible and chk.cost == math.inf and chk.final is None and chk.tubes is None


def test_particles_need_a_draw(free_space):
    with pytest.raises(RuntimeError, match="draw"):
        host(free_space, ParticleEdges())
