"""Contract of every TubeBackend (exact engine, learned GRU) on the same edge of the free-space mission."""

import numpy as np
import pytest

from flightsamp.planning.base import Problem
from flightsamp.sensitivity.closed_loop import SensitivityConditions
from flightsamp.sensitivity.tube_backends import BACKENDS, DeepConditions, ExactTubes, LearnedTubes, make_backend
from flightsamp.worlds import load_mission


@pytest.fixture(scope="module")
def free_space():
    with Problem.from_mission(load_mission("missions/free_space.toml"), integrator="euler") as p:
        yield p


@pytest.fixture(scope="module")
def edge(free_space):
    return free_space.steer(free_space.start, free_space.goal, truncate=True)  # 1 s from rest: like the training edges


@pytest.mark.parametrize("name", sorted(BACKENDS))
def test_backend_contract(free_space, edge, name):
    p = free_space
    be = make_backend(name, p.closed_loop, p.dt_s, inflate=False)
    assert be.name == name and be.exact == (name == "exact")
    root = be.root(p.root_conditions)
    t = be.predict(edge.desired, root)
    n, n_u = len(edge.desired), 4  # quadrotor: four rotors
    assert t.r_pos.shape == (n, 3) and t.r_u.shape == (n, n_u) and t.u.shape == (n, n_u)
    for a in (t.r_pos, t.r_u, t.u):
        assert np.all(np.isfinite(a))
    assert np.all(t.r_pos >= 0) and np.all(t.r_u >= 0)
    q_n, final = be.nominal(edge.desired, root, t)
    assert q_n.shape == (n, p.closed_loop.n_q) and np.all(np.isfinite(q_n))
    # the nominal starts at the root state and follows the desired positions (m)
    np.testing.assert_allclose(q_n[0, :3], p.root_conditions.state[:3], atol=1e-9)
    assert np.max(np.abs(q_n[:, :3] - edge.desired.samples[:, :3])) < 0.1
    # the final conditions chain: a second edge from them has the same contract
    assert isinstance(final, SensitivityConditions if name == "exact" else DeepConditions)
    t2 = be.predict(edge.desired, final)
    assert t2.r_pos.shape == (n, 3) and np.all(t2.r_pos >= 0)


def test_learned_tubes_within_tolerance_of_exact(free_space, edge):
    """On a training-like edge the GRU (no inflation) is within 10 % of the exact position tube's peak (+1 mm) and
    15 % of the exact inputs' and input radii's peaks."""
    p = free_space
    ex, le = ExactTubes(p.closed_loop), LearnedTubes(p.closed_loop, p.dt_s, inflate=False)
    a = ex.predict(edge.desired, ex.root(p.root_conditions))
    b = le.predict(edge.desired, le.root(p.root_conditions))
    assert a.r_pos.max() > 0.01  # the tube is not trivially thin
    assert np.max(np.abs(a.r_pos - b.r_pos)) <= 0.1 * a.r_pos.max() + 1e-3
    assert np.max(np.abs(a.r_u - b.r_u)) <= 0.15 * a.r_u.max()
    assert np.max(np.abs(a.u - b.u)) <= 0.15 * np.abs(a.u).max()


def test_unknown_backend_is_refused(free_space):
    with pytest.raises(ValueError, match="'learned' or 'exact'"):
        make_backend("gp", free_space.closed_loop, free_space.dt_s)
