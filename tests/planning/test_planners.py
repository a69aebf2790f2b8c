"""Planner contracts and physics: goal reached, continuous segments, stored tubes = recomputed tubes, robust
plans pass the checker, determinism, plan file round trip and CLI exit codes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flightsamp.cli import main
from flightsamp.planning.base import PlanStatus, Problem, StopCondition, concatenate
from flightsamp.planning.plan_file import load_plan
from flightsamp.planning.registry import PLANNERS, planner_class
from flightsamp.planning.tree import NearestNeighbors, path_to
from flightsamp.worlds import load_mission

FREE = "missions/free_space.toml"
ITER = {"rrt": 400, "sarrt": 400, "lazy_sarrt": 400, "randup_rrt": 400, "rrt_star": 250, "sarrt_star": 250,
        "lazy_sarrt_star": 250, "decoupled": 250, "sst_star": 4000, "sasst_star": 4000, "deep_sarrt": 400,
        "deep_sarrt_star": 250}
SEED = {"randup_rrt": 1}
SOLVES = {"rrt", "sarrt", "lazy_sarrt", "randup_rrt", "rrt_star", "sarrt_star", "lazy_sarrt_star", "decoupled", "sst_star"}


@pytest.fixture(scope="module")
def problem():
    # Euler: the scheme the DeepSARRT planners' shipped model was trained on (every planner runs on this problem)
    with Problem.from_mission(load_mission(FREE), integrator="euler", mission_path=FREE) as p:
        yield p


@pytest.fixture(scope="module")
def results(problem):
    out = {}
    for name in PLANNERS:
        stop = StopCondition(max_iterations=ITER[name], time_limit_s=None)
        opts = {"shortcut_iterations": 300, "patience": 100} if name == "decoupled" else {}  # test time
        out[name] = planner_class(name)(problem, **opts).solve(np.random.default_rng(SEED.get(name, 0)), stop)
    return out


@pytest.mark.parametrize("name", sorted(PLANNERS))
def test_conformance(name, problem, results):
    r = results[name]
    assert r.planner == name and isinstance(r.status, PlanStatus) and r.message
    assert r.stats.iterations <= ITER[name] and r.stats.wall_time_s > 0
    assert set(r.stats.phase_times_s) == {"sampling", "steer", "nn", "tubes", "collision", "cost", "tree"}
    if name in SOLVES:
        assert r.solved, r.message
    if not r.solved:
        assert r.segments == () and r.desired is None
        return
    segs = r.segments
    np.testing.assert_allclose(segs[0].start, problem.start, atol=1e-12)
    assert segs[-1].terminal and not any(s.terminal for s in segs[:-1])
    np.testing.assert_allclose(r.desired.samples[-1], problem.goal_sample, atol=1e-12)
    np.testing.assert_allclose(segs[-1].end_state[:3], problem.goal[:3], atol=1e-6)
    for a, b in zip(segs[:-1], segs[1:]):  # continuity up to the acceleration
        np.testing.assert_allclose(a.end_state, b.start, atol=1e-9)
    assert all(s.duration <= problem.max_connection_duration_s + 1e-9 for s in segs) or name == "decoupled"
    # stored tubes are the tubes of the whole desired trajectory from the root conditions
    res = problem.tubes(concatenate(segs), problem.root_conditions)
    np.testing.assert_allclose(r.tubes.r_q, res.r_q, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(r.tubes.u_n, res.u_n, rtol=1e-12)
    if PLANNERS[name][1] not in ("RRT", "RRTStar", "SSTStar", "RandUPRRT"):
        assert r.robust
        assert problem.checker.check(res.q_n, res.r_pos, res.u_n, res.r_u).feasible


def test_optimal_planners_do_not_lose_to_their_first_solution(results):
    for name in ("rrt_star", "sarrt_star", "lazy_sarrt_star", "sst_star"):
        h = results[name].stats.cost_history
        assert h and all(b[2] < a[2] for a, b in zip(h, h[1:]))  # (iteration, time, cost): costs decrease


def test_decoupled_improves_the_sensitivity(results):
    r = results["decoupled"]
    assert r.cost["sensitivity_m2s"] < r.stats.extra["lazy_sensitivity_m2s"]


def test_sarrt_star_tree_conditions_are_chained(problem):
    """After rewiring, every node's S_F is what chaining its path from the root gives (children were re-solved)."""
    pl = planner_class("sarrt_star")(problem)
    pl.solve(np.random.default_rng(3), StopCondition(max_iterations=250, time_limit_s=None, cost_convergence=None))
    assert pl.stats.rewires > 0
    for n in [n for n in pl.nodes if n.alive][::7]:
        cond = problem.root_conditions
        for c in path_to(n)[1:]:
            res = problem.tubes(c.segment.desired, cond)
            assert problem.robust_check(res).feasible
            cond = res.final
        np.testing.assert_allclose(cond.state, n.cond.state, atol=1e-12)
        np.testing.assert_allclose(cond.Pi, n.cond.Pi, atol=1e-12)


def test_same_seed_same_plan(problem):
    a = planner_class("sarrt")(problem).solve(np.random.default_rng(0), StopCondition(400, None))
    b = planner_class("sarrt")(problem).solve(np.random.default_rng(0), StopCondition(400, None))
    c = planner_class("sarrt")(problem).solve(np.random.default_rng(1), StopCondition(400, None))
    assert a.stats.counts() == b.stats.counts()
    np.testing.assert_array_equal(a.desired.samples, b.desired.samples)
    assert c.desired is None or c.desired.samples.shape != a.desired.samples.shape or not np.array_equal(c.desired.samples, a.desired.samples)


def test_nearest_neighbors_match_brute_force():
    rng = np.random.default_rng(0)
    nn = NearestNeighbors(6, capacity=4)
    pts = rng.normal(size=(700, 6))
    for x in pts:
        nn.add(x)
    assert nn.rebuilds > 0 and nn.n > nn.n_kd
    for q in rng.normal(size=(20, 6)):
        d = np.linalg.norm(pts - q, axis=1)
        keep = lambda i: i % 3 != 0
        want = [int(i) for i in np.argsort(d, kind="stable") if keep(int(i))][:9]
        assert nn.nearest(q, 9, keep) == want
        assert sorted(nn.within(q, 1.5, keep)) == sorted(int(i) for i in np.flatnonzero(d <= 1.5) if keep(int(i)))


def test_plan_file_round_trip_and_byte_identical(tmp_path, capsys):
    args = ["plan", FREE, "--planner", "sarrt", "--seed", "2", "--max-iterations", "400", "-q"]
    assert main(args + ["-o", str(tmp_path / "a.json"), "--stats", str(tmp_path / "s.json")]) == 0
    assert main(args + ["-o", str(tmp_path / "b.json")]) == 0
    assert (tmp_path / "a.json").read_bytes() == (tmp_path / "b.json").read_bytes()
    assert "phase_times_s" in json.loads((tmp_path / "s.json").read_text())
    plan = load_plan(tmp_path / "a.json")
    assert plan.planner == "sarrt" and plan.seed == 2 and plan.mission_name == "free_space" and plan.robust
    assert (plan.integrator, plan.substeps) == ("rk4", 1)  # the accurate tubes by default
    n = len(plan.desired)
    assert plan.q_n.shape == (n, 13) and plan.u_n.shape == (n, 4) and plan.r_q.shape == (n, 13) and plan.r_u.shape == (n, 4)
    # segments reproduce the samples exactly, and the tubes recomputed from the file equal the stored ones
    np.testing.assert_allclose(plan.samples_from_segments(), plan.desired.samples, atol=1e-12)
    cl = plan.closed_loop()
    res = cl.tubes(plan.desired)
    np.testing.assert_allclose(res.r_q, plan.r_q, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(res.u_n, plan.u_n, rtol=1e-12)
    np.testing.assert_allclose(plan.desired["pos"][0], [-2.0, -1.5, 1.0])
    np.testing.assert_allclose(plan.desired["pos"][-1], [2.0, 1.5, 1.5])


def test_cli_exit_codes(tmp_path, capsys):
    rc = main(["plan", "missions/window.toml", "--planner", "sarrt", "--max-iterations", "5", "-o", str(tmp_path / "x.json"),
               "--stats", str(tmp_path / "s.json")])
    err = capsys.readouterr().err.strip()
    assert rc == 1 and len(err.splitlines()) == 1 and "no solution" in err
    assert not (tmp_path / "x.json").exists() and json.loads((tmp_path / "s.json").read_text())["iterations"] == 5
    assert main(["plan", FREE, "--planner", "nope"]) == 2
    assert main(["plan", str(tmp_path / "missing.toml")]) == 2
    assert main(["plan", FREE, "--planner", "rrt", "--option", "bogus=1", "--dry-run"]) == 2


def test_integrator_is_selectable_and_recorded(tmp_path):
    args = ["plan", FREE, "--planner", "sarrt", "--seed", "2", "--max-iterations", "400", "-q", "--integrator", "euler"]
    assert main(args + ["-o", str(tmp_path / "e.json")]) == 0
    plan = load_plan(tmp_path / "e.json")
    assert plan.integrator == "euler"
    res = plan.closed_loop().tubes(plan.desired)  # the recorded scheme reproduces the stored tubes
    np.testing.assert_allclose(res.r_q, plan.r_q, rtol=1e-12, atol=1e-15)


def test_deep_planners_default_to_their_models_integrator():
    from importlib import resources

    from flightsamp.planning.registry import default_integrator

    card = json.loads(resources.files("flightsamp.learning").joinpath("models/gru_quadrotor_ch6.card.json").read_text())
    trained = card["valid_for"]["closed_loop"]["integrator"]
    assert default_integrator("deep_sarrt") == default_integrator("deep_sarrt_star") == trained
    assert default_integrator("sarrt") == "rk4"


@pytest.mark.parametrize("name", ["rrt_star", "sarrt_star"])
def test_optimal_planners_stop_on_cost_convergence(problem, name):
    """5 % convergence (§4.1.5): two consecutive improving solutions within 5 %, or none for the patience window."""
    stop = StopCondition(max_iterations=20000, time_limit_s=None, cost_convergence=0.05, convergence_patience=150)
    r = planner_class(name)(problem).solve(np.random.default_rng(0), stop)
    st = r.stats
    assert r.solved and st.iterations < stop.max_iterations
    h = [c for _, _, c in st.cost_history]
    patience = stop.convergence_patience
    assert (len(h) >= 2 and h[-2] - h[-1] < 0.05 * h[-2]) or st.iterations - st.cost_history[-1][0] >= patience


def test_a_time_limited_run_compiles_before_its_clock_starts(problem, monkeypatch, results):
    """The wall-clock budget is for planning: a warm-up that takes longer than the whole budget (as numba's first
    compile can on a fresh install, longer than a demo's whole budget) leaves the run its iterations, and the plan is the one the
    iteration budget alone gives (the warm-up draws no random numbers and changes no state)."""
    import time

    warm = problem.warm_up

    def slow_warm_up():
        t0 = time.perf_counter()
        time.sleep(1.5)
        warm()
        return time.perf_counter() - t0

    monkeypatch.setattr(problem, "warm_up", slow_warm_up)
    res = planner_class("sarrt")(problem).solve(np.random.default_rng(0), StopCondition(max_iterations=ITER["sarrt"], time_limit_s=1.0))
    ref = results["sarrt"]
    assert res.stats.warm_up_s >= 1.5 and ref.stats.warm_up_s == 0.0
    assert res.solved and res.stats.iterations == ref.stats.iterations
    assert res.cost == ref.cost
