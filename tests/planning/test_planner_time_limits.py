"""Every planner honours its wall-clock limit (the contract of ``--time-limit``), even inside long inner loops
(rewiring a subtree, RobustReconnect, lazy verification, the decoupled shortcut). The slack is generous: this checks
the contract, not performance."""

from __future__ import annotations

import time

import numpy as np
import pytest

from flightsamp.planning.base import Problem, StopCondition
from flightsamp.planning.registry import planner_class
from flightsamp.worlds import load_mission

LIMIT_S = 0.6
SLACK_S = 2.5  # one iteration, the final whole-path tubes and result assembly, with room for a machine shared with other jobs


@pytest.fixture(scope="module")
def window():
    with Problem.from_mission(load_mission("missions/window.toml"), integrator="rk4") as p:
        planner_class("sarrt")(p).solve(np.random.default_rng(0), StopCondition(3, None))  # kernels loaded
        yield p


@pytest.mark.parametrize("name", ["lazy_sarrt", "lazy_sarrt_star", "sarrt_star", "decoupled", "sasst_star"])
def test_planner_returns_within_its_time_limit(window, name):
    t0 = time.perf_counter()
    r = planner_class(name)(window).solve(np.random.default_rng(4), StopCondition(None, LIMIT_S, None))
    wall = time.perf_counter() - t0
    assert wall <= LIMIT_S + SLACK_S, f"{name} ran {wall:.2f} s with a {LIMIT_S} s limit"
    assert r.stats.wall_time_s <= LIMIT_S + SLACK_S
    if r.solved:  # what a timed-out run returns is still a robust plan
        assert r.robust
