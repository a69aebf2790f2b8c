"""Fixtures shared by the planning tests: the window mission's problem and a robust SARRT plan on it."""

import numpy as np
import pytest

from flightsamp.planning.base import Problem, StopCondition
from flightsamp.planning.registry import planner_class
from flightsamp.worlds import load_mission

WINDOW = "missions/window.toml"


@pytest.fixture(scope="module")
def window():
    # Euler: the expected shortcuts and seeds of the tests on this problem were found with Euler tubes
    with Problem.from_mission(load_mission(WINDOW), integrator="euler", mission_path=WINDOW) as p:
        yield p


@pytest.fixture(scope="module")
def window_sarrt_plan(window):
    """SARRT, seed 0, 400 iterations: solved and robust."""
    r = planner_class("sarrt")(window).solve(np.random.default_rng(0), StopCondition(400, None))
    assert r.solved and r.robust
    return r
