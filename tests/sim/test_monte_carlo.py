"""Monte Carlo validation: success definition, failing plans, saturation, determinism across executors."""

import json
from dataclasses import replace

import numpy as np
import pytest
from flightsamp.sim.monte_carlo import MonteCarloConfig, run_monte_carlo
from flightsamp.sim.simulator import MocapModel, SimConfig
from flightsamp.sim.success import OUTCOME_CODES, Outcome
from sim_plans import window_problem

from flightsamp.dynamics.params import chapter4_uncertainty
from flightsamp.worlds.schema import InputLimits

REPORT_KEYS = ("rollouts", "seed", "success_rate", "collision_rate", "saturation_rate", "tube_coverage", "worst_tube_ratio", "wall_s")


@pytest.fixture(scope="module")
def good():
    return window_problem()


def test_a_robust_plan_through_the_window_succeeds_inside_its_tubes(good):
    rep = run_monte_carlo(good, 40, seed=1)
    for k in REPORT_KEYS:
        assert k in rep.summary
    assert rep["success_rate"] == 1.0 and rep["collision_rate"] == 0.0 and rep["saturation_rate"] == 0.0
    assert rep["tube_coverage"] >= 0.95  # first-order tubes: a few draws may poke out by a little
    assert 0.3 < rep["worst_tube_ratio"] < 1.2
    assert "ring_success_rate" not in rep.summary
    json.loads(rep.to_json())


def test_a_plan_grazing_the_window_at_high_uncertainty_is_reported_failing():
    # the frame's bottom 1 cm above the window's lower edge, chapter-4 δp_high (25 % k_f, 10 cm CoM)
    bad = window_problem(window_z=0.65 + 0.15 + 0.01, uncertainty=chapter4_uncertainty("high"))
    rep = run_monte_carlo(bad, 40, seed=1)
    assert rep["success_rate"] < 0.6
    assert rep["collision_rate"] > 0.3
    assert rep["obstacles_hit"].get("window/bottom", 0) > 0
    assert rep["tube_coverage"] < 1.0


def test_saturation_counts_as_failure(good):
    tight = replace(good, mission=replace(good.mission, input_limits=InputLimits(np.zeros(4), np.full(4, 5600.0), ("u1", "u2", "u3", "u4"))))
    rep = run_monte_carlo(tight, 40, seed=2, config=MonteCarloConfig(check_collisions=False))
    assert 0 < rep["saturation_rate"] < 1
    sat = OUTCOME_CODES.index(Outcome.SATURATION)
    assert rep["outcomes"][Outcome.SATURATION.value] == int(round(rep["saturation_rate"] * 40))
    assert rep["success_rate"] <= 1 - rep["saturation_rate"] + 1e-12
    assert np.all(~rep.per_rollout["success"][rep.per_rollout["outcome"] == sat])


def test_same_seed_same_report_whatever_the_executor(good):
    cfg = MonteCarloConfig(sim=SimConfig(hold_s=0.5, mocap=MocapModel(pos_sigma_m=0.001)), chunk_size=4)
    ref = run_monte_carlo(good, 12, seed=7, config=cfg, executor="serial")
    runs = [
        run_monte_carlo(good, 12, seed=7, config=cfg, executor="process", workers=1),
        run_monte_carlo(good, 12, seed=7, config=cfg, executor="process", workers=2),
        run_monte_carlo(good, 12, seed=7, config=cfg, executor="dask", workers=2),
    ]
    for r in runs:
        assert r.deterministic_dict() == ref.deterministic_dict()
        np.testing.assert_array_equal(r.paths, ref.paths)
    other = run_monte_carlo(good, 12, seed=8, config=cfg, executor="serial")
    assert other.deterministic_dict() != ref.deterministic_dict()
    assert runs[2]["executor"] == "dask" and runs[1]["workers"] == 2
