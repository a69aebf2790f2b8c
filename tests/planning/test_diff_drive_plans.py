"""Differential-drive planning (Dubins edges, planar checks) and its plan files, validated by the SIL simulator.

The corridor mission (thesis Fig. 4.6) is planned by RRT and SARRT with a small budget; the edges are Dubins paths cut at
the mission's 1 m local length, chained pose to pose; the robust plan's tubes are the DFL closed loop's from the root;
the plan file (version 2, ``system = "diff_drive"``) is byte-identical for a seed, rebuilds its samples from its
segments, and ``flightsamp validate`` flies it (a few rollouts inside the δp ellipsoid)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from flightsamp.cli import main
from flightsamp.layout import DIFF_DRIVE_DESIRED
from flightsamp.planning.base import Problem, StopCondition
from flightsamp.planning.plan_file import load_plan
from flightsamp.planning.registry import planner_class
from flightsamp.planning.spaces import PoseSpace, desired_poses
from flightsamp.steering.dubins import DubinsSteering
from flightsamp.worlds import load_mission

CORRIDOR = "missions/diff_drive_corridor.toml"
SARRT_SEED, BUDGET = 1, 3000  # solves in ~2000 iterations (~1 s)


@pytest.fixture(scope="module")
def problem():
    with Problem.from_mission(load_mission(CORRIDOR), integrator="rk4", mission_path=CORRIDOR) as p:
        yield p


def _check_chain(p, r):
    segs = r.segments
    for a, b in zip(segs[:-1], segs[1:]):
        np.testing.assert_array_equal(b.start, a.end_state)  # the child starts at the node's pose
    for s in segs[:-1]:
        assert not s.terminal and s.spline.length <= 1.0 + 1e-12  # max_local_length, m
        if s.cuts:
            assert s.cuts == ((1.0, False),) and math.isclose(s.duration, 1.0 / p.steering.speed)
    assert segs[-1].terminal
    d = r.desired
    assert d.layout is DIFF_DRIVE_DESIRED
    np.testing.assert_allclose(d["pos"][0], p.start[:2], atol=1e-12)
    np.testing.assert_allclose(d["pos"][-1], p.goal[:2], atol=1e-12)
    # forward at v_magn along the heading (exact velocities), steps of ≤ v dt
    speed = np.linalg.norm(d["vel"], axis=1)
    np.testing.assert_allclose(speed, p.steering.speed, rtol=1e-12)
    assert np.all(np.linalg.norm(np.diff(d["pos"], axis=0), axis=1) <= p.steering.speed * p.dt_s + 1e-9)


def test_rrt_and_sarrt_plan_the_corridor(problem):
    assert isinstance(problem.space, PoseSpace) and isinstance(problem.steering, DubinsSteering)
    rrt = planner_class("rrt")(problem).solve(np.random.default_rng(0), StopCondition(BUDGET, None))
    sarrt = planner_class("sarrt")(problem).solve(np.random.default_rng(SARRT_SEED), StopCondition(BUDGET, None))
    assert rrt.solved and sarrt.solved
    for r in (rrt, sarrt):
        _check_chain(problem, r)
        assert problem.checker.check_states(desired_poses(r.desired.samples)).feasible  # plainly collision-free
    assert sarrt.robust
    # the stored tubes are the DFL closed loop's on the whole trajectory from the root
    res = problem.closed_loop.tubes(sarrt.desired, problem.root_conditions)
    np.testing.assert_allclose(res.r_q, sarrt.tubes.r_q, rtol=1e-10, atol=1e-14)
    assert sarrt.tubes.q_n.shape == (len(sarrt.desired), 3) and sarrt.tubes.u_n.shape == (len(sarrt.desired), 2)


def test_diff_drive_plan_file_round_trip_and_validation(tmp_path):
    args = ["plan", CORRIDOR, "--planner", "sarrt", "--seed", str(SARRT_SEED), "--max-iterations", str(BUDGET), "-q"]
    assert main(args + ["-o", str(tmp_path / "a.json")]) == 0
    assert main(args + ["-o", str(tmp_path / "b.json")]) == 0
    assert (tmp_path / "a.json").read_bytes() == (tmp_path / "b.json").read_bytes()
    obj = json.loads((tmp_path / "a.json").read_text())
    assert obj["version"] == 3 and obj["system"] == "diff_drive" and set(obj["model"]["gains"]) == {"k_p", "k_v", "k_i"}
    plan = load_plan(tmp_path / "a.json")
    n = len(plan.desired)
    assert plan.system == "diff_drive" and plan.robust and plan.desired.layout is DIFF_DRIVE_DESIRED
    assert plan.q_n.shape == (n, 3) and plan.r_q.shape == (n, 3) and plan.u_n.shape == (n, 2) and plan.r_u.shape == (n, 2)
    assert (plan.params.r, plan.params.d) == (0.1, 0.4)
    # segments (Dubins paths) reproduce the samples; the tubes recomputed from the file equal the stored ones
    np.testing.assert_allclose(plan.samples_from_segments(), plan.desired.samples, atol=1e-12)
    cl = plan.closed_loop()
    res = cl.tubes(plan.desired)
    np.testing.assert_allclose(res.r_q, plan.r_q, rtol=1e-10, atol=1e-14)
    # the SIL simulator flies it: a few rollouts inside the δp ellipsoid
    rep = tmp_path / "r.json"
    assert main(["validate", str(tmp_path / "a.json"), "--rollouts", "8", "--seed", "0", "--executor", "serial", "-q",
                 "--json", str(rep)]) == 0
    report = json.loads(rep.read_text())
    assert report["rollouts"] == 8 and report["success_rate"] == 1.0 and report["collision_rate"] == 0.0
    assert report["saturation_rate"] == 0.0
