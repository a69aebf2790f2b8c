"""Planner objectives compose: a weighted sum of duration and sensitivity is one additive cost (edge and path)."""

import numpy as np
import pytest

from flightsamp.planning.base import Problem, StopCondition
from flightsamp.planning.costs import DurationCost, SensitivityCost, WeightedSum
from flightsamp.planning.rrt_star import RRTStar
from flightsamp.planning.sarrt import SARRTStar
from flightsamp.worlds import load_mission


@pytest.fixture(scope="module")
def free_space():
    with Problem.from_mission(load_mission("missions/free_space.toml")) as p:
        yield p


def test_weighted_sum_of_edge_costs(free_space):
    p = free_space
    seg = p.steer(p.start, p.goal, truncate=True)
    res = p.tubes(seg.desired, p.root_conditions, store_sensitivity=True)
    d, s = DurationCost(), SensitivityCost()
    ws = WeightedSum(((2.0, d), (1e3, s)))
    assert ws.needs_tubes and ws.duration_weight == 2.0
    assert ws.edge(seg, res) == pytest.approx(2.0 * seg.duration + 1e3 * s.edge(seg, res), rel=1e-12)
    assert not WeightedSum(((0.5, d),)).needs_tubes and WeightedSum(((0.5, d),)).duration_weight == 0.5


@pytest.mark.parametrize("bad", [(), ((-1.0, DurationCost()),), ((float("nan"), DurationCost()),), ((1.0, "duration"),)])
def test_weighted_sum_refuses_bad_terms(bad):
    with pytest.raises(ValueError):
        WeightedSum(bad)


def test_planners_optimise_a_weighted_sum(free_space):
    # tube-free composite on a vanilla planner; the plan's objective is the weighted sum of its path costs
    r = RRTStar(free_space, cost=WeightedSum(((0.5, DurationCost()),))).solve(np.random.default_rng(0), StopCondition(60, None))
    assert r.solved and r.cost["objective_name"] == "weighted_sum"
    assert r.cost["objective"] == pytest.approx(0.5 * r.cost["duration_s"], rel=1e-12)
    with pytest.raises(ValueError, match="weighted_sum"):  # a tube cost on a tree built without tubes
        RRTStar(free_space, cost=WeightedSum(((1.0, DurationCost()), (1.0, SensitivityCost()))))
    ws = WeightedSum(((1.0, DurationCost()), (100.0, SensitivityCost())))
    r = SARRTStar(free_space, cost=ws).solve(np.random.default_rng(0), StopCondition(40, None))
    assert r.solved
    assert r.cost["objective"] == pytest.approx(r.cost["duration_s"] + 100.0 * r.cost["sensitivity_m2s"], rel=1e-12)
