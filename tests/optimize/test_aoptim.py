"""Algorithm 6.1: list_d pieces planned with chained conditions, concatenated, optimised; CLI and plan file."""

from __future__ import annotations

import dataclasses

import numpy as np

from flightsamp.optimize.aoptim import base_problem, default_targets, plan_list_d
from flightsamp.planning.base import StopCondition
from flightsamp.planning.sarrt import SARRT
from flightsamp.worlds import load_mission
from flightsamp.worlds.schema import Waypoint


def three_state_mission():
    m = load_mission("missions/free_space.toml")
    mid = m.list_d[0].q_d.copy()
    mid[:3] = 0.5 * (m.list_d[0].q_d[:3] + m.list_d[-1].q_d[:3]) + np.array([0.0, 0.4, 0.2])
    mid[3:6] = 0.0  # at rest (SARRT rarely connects exactly to a moving state)
    return dataclasses.replace(m, list_d=(m.list_d[0], Waypoint("via", mid, 0.0), m.list_d[-1]))


def test_pieces_are_chained_and_pass_through_list_d():
    m = three_state_mission()
    with base_problem(m, integrator="euler") as p:  # one step per sample: exact chaining
        lp = plan_list_d(p, m.list_d, SARRT, np.random.default_rng(0), StopCondition(max_iterations=3000, time_limit_s=120))
        assert lp.solved, lp.message
        c = lp.candidate
        assert len(c.pieces) == 2
        d = c.desired.samples
        for k, w in zip(c.target_samples(), m.list_d):
            np.testing.assert_allclose(d[k, :6], w.q_d[:6], atol=1e-9)
        # the second piece was checked with tubes chained from the first: the whole trajectory's tubes from the
        # root reproduce the piece planner's tubes exactly
        whole = p.closed_loop.tubes(c.desired, p.root_conditions)
        k1 = c.target_samples()[1]
        piece2 = lp.results[1].tubes
        np.testing.assert_allclose(whole.r_q[k1 : k1 + len(piece2.r_q)], piece2.r_q, rtol=1e-9, atol=1e-12)
        assert p.checker.check(whole.q_n, whole.r_pos, whole.u_n, whole.r_u).feasible
    assert default_targets(m) == (1, 2)
    assert default_targets(load_mission("missions/ring_catching.toml")) == (1, 2)


def test_cli_optimize_writes_a_robust_plan_with_gains(tmp_path):
    from flightsamp.cli import main
    from flightsamp.planning.plan_file import load_plan

    out = tmp_path / "p.json"
    rc = main(["plan", "missions/corridor.toml", "--planner", "sarrt", "--seed", "2", "--max-iterations", "4000",
               "--optimize", "shortcut", "--optimize-gains", "--optimize-time-limit", "3", "-q", "-o", str(out)])
    assert rc == 0
    plan = load_plan(out)
    assert plan.robust and plan.stats["accuracy_cost"] <= plan.stats["accuracy_cost_initial"]
    t = plan.closed_loop().tubes(plan.desired)  # the file's gains reproduce its tubes
    np.testing.assert_allclose(t.r_q, plan.r_q, rtol=1e-9, atol=1e-12)


def test_an_optimiser_that_finds_nothing_robust_from_a_non_robust_start_says_so(tmp_path, monkeypatch, capsys):
    """success is whether the output passes is_robust (a ring mission's start can fail its extended check); the plan
    CLI then writes nothing and exits 1 with one line, as for a planner without a solution."""
    from flightsamp.cli import main
    from flightsamp.optimize.aoptim import accuracy_problem
    from flightsamp.optimize.base import AccuracyProblem, OptimizeStop
    from flightsamp.optimize.shortcut_gains import SAShortcutGains

    m = load_mission("missions/free_space.toml")
    with base_problem(m) as p:
        lp = plan_list_d(p, m.list_d, SARRT, np.random.default_rng(0), StopCondition(max_iterations=3000, time_limit_s=60))
        ap = accuracy_problem(p, m)
        ok = SAShortcutGains(optimize_gains=True).minimize(ap, lp.candidate, np.random.default_rng(0), OptimizeStop(max_iterations=5))
        assert ok.success
        monkeypatch.setattr(AccuracyProblem, "is_robust", lambda self, ev: False)
        res = SAShortcutGains(optimize_gains=True).minimize(ap, lp.candidate, np.random.default_rng(0), OptimizeStop(max_iterations=5))
        assert not res.success and res.naccepted == 0 and "no robust candidate" in res.message
    out = tmp_path / "p.json"
    rc = main(["plan", "missions/free_space.toml", "--planner", "sarrt", "--seed", "0", "--max-iterations", "3000",
               "--optimize", "shortcut", "--optimize-gains", "--optimize-patience", "5", "-q", "-o", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 1 and not out.exists() and len(err.splitlines()) == 1 and "no robust candidate" in err
