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
from flightsamp.planning.base import Problem, StopCondition, concatenate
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


@pytest.fixture(scope="module")
def sarrt_plan(problem):
    r = planner_class("sarrt")(problem).solve(np.random.default_rng(SARRT_SEED), StopCondition(BUDGET, None))
    assert r.solved and r.robust
    return r


def test_segments_cut_and_states_through_the_dubins_steering(problem, sarrt_plan):
    """Problem.cut_segment / state_at / without_goal_sample on Dubins edges: a cut keeps the samples before the cut,
    is recorded as (arc length m, False) and ends on the pose at the cut."""
    seg = max(sarrt_plan.segments, key=lambda s: s.duration)
    t = 0.5 * seg.duration
    head = problem.cut_segment(seg, t)
    assert head.duration == pytest.approx(t) and not head.terminal
    assert head.cuts == (*seg.cuts, (pytest.approx(t * problem.steering.speed), False))
    n = head.n_samples
    np.testing.assert_array_equal(head.desired.samples, seg.desired.samples[:n])
    np.testing.assert_allclose(problem.state_at(seg, t), head.end_state, atol=1e-12)
    np.testing.assert_allclose(problem.state_at(seg, 0.0), seg.start, atol=1e-12)
    last = sarrt_plan.segments[-1]
    plain = problem.without_goal_sample(last)
    assert not plain.terminal and plain.n_samples == last.n_samples - 1
    np.testing.assert_array_equal(plain.desired.samples, last.desired.samples[:-1])


def _check_pose_chain(p, segs):
    """A chain of Dubins edges from the start to the goal (each edge starting where the last ends, the last one
    terminal); its concatenated desired trajectory."""
    for a, b in zip(segs[:-1], segs[1:]):
        np.testing.assert_allclose(b.start, a.end_state, atol=1e-9)
    np.testing.assert_allclose(segs[0].start, p.start, atol=1e-12)
    assert segs[-1].terminal and not any(s.terminal for s in segs[:-1])
    d = concatenate(segs)
    assert d.layout is DIFF_DRIVE_DESIRED
    np.testing.assert_allclose(d["pos"][-1], p.goal[:2], atol=1e-12)
    return d


def test_sashortcut_on_the_corridor_keeps_a_robust_pose_chain(problem, sarrt_plan):
    """SAShortcut (Algorithm 4.6) cuts and re-steers Dubins edges: the result is a robust chain of Dubins edges from the
    start to the goal whose sensitivity cost is not above the input's."""
    from flightsamp.optimize.base import OptimizeStop
    from flightsamp.optimize.shortcut import SAShortcut, SensitivityProblem
    from flightsamp.planning.costs import SensitivityCost

    sp = SensitivityProblem(problem, SensitivityCost())
    start = sp.candidate(sarrt_plan.segments)
    res = SAShortcut(resteer=0.5).minimize(sp, start, np.random.default_rng(3), OptimizeStop(40, None, 0.05, 10_000))
    assert res.stats.solutions >= 1, "no candidate accepted: the test would not test the cut path"
    d = _check_pose_chain(problem, res.candidate.segments)
    tubes = problem.tubes(d, problem.root_conditions, store_sensitivity=True)
    assert problem.robust_check(tubes).feasible
    assert res.fun <= sp.evaluate([start])[0].cost


def test_extended_shortcut_on_the_corridor_samples_poses_around_the_path(problem, sarrt_plan):
    """SAExtendedShortcut (Algorithm 6.4) samples its K states around the path in the problem's state space (poses
    (x, y, θ) whose position is moved, heading kept) and joins them with Dubins edges: the result is a chain of Dubins
    edges from the start to the goal, robust, whose cost is not above the input's."""
    from flightsamp.optimize.base import OptimizeStop
    from flightsamp.optimize.extended_shortcut import SAExtendedShortcut
    from flightsamp.optimize.shortcut import SensitivityProblem
    from flightsamp.planning.costs import SensitivityCost

    sp = SensitivityProblem(problem, SensitivityCost())
    opt = SAExtendedShortcut(k=2, delta=0.05)
    opt.problem, opt.rng = sp, np.random.default_rng(0)
    seg = max(sarrt_plan.segments, key=lambda s: s.duration)
    on = problem.state_at(seg, 0.5 * seg.duration)
    around = opt._around(on)
    assert len(around) == 2
    for q in around:
        assert q.shape == (3,) and q[2] == on[2] and 0 < np.linalg.norm(q[:2] - on[:2]) < 0.5
    start = sp.candidate(sarrt_plan.segments)

    class Recording(SAExtendedShortcut):
        """Keeps every candidate it evaluates (the joined shortcuts of each iteration)."""

        def evaluate(self, cands):
            self.seen = [*getattr(self, "seen", []), *cands]
            return super().evaluate(cands)

    rec = Recording(k=1, delta=0.05)
    res = rec.minimize(sp, start, np.random.default_rng(3), OptimizeStop(30, None, 0.05, 10_000))
    assert len(rec.seen) > 1, "no shortcut was joined: the test would not test the join path"
    for cand in rec.seen:  # every candidate (accepted or not) is a chain of Dubins edges from the start to the goal
        d = _check_pose_chain(problem, cand.segments)
        assert problem.checker.check_states(desired_poses(d.samples)).feasible  # plainly collision-free
    d = concatenate(res.candidate.segments)
    assert problem.robust_check(problem.tubes(d, problem.root_conditions, store_sensitivity=True)).feasible
    assert res.fun <= sp.evaluate([start])[0].cost
