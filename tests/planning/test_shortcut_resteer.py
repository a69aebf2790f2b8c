"""SAShortcut's re-steered ends (Algorithm 4.6 lines 7–8): a candidate's head may be one kinospline start → q(t₁)
and its tail one kinospline q(t₂) → goal. The result stays robust, starts at the start, ends on the goal and is
continuous up to the jerk, and on the window it beats the classic shortcut (ends kept) for the same iterations."""

from __future__ import annotations

import numpy as np
import pytest

from flightsamp.optimize.base import OptimizeStop
from flightsamp.optimize.shortcut import SAShortcut, SensitivityProblem
from flightsamp.planning.base import concatenate
from flightsamp.planning.costs import SensitivityCost, path_costs


def _gaps(segs):
    out = []
    for a, b in zip(segs[:-1], segs[1:]):
        d = np.abs(a.spline.state(a.duration)[:, :4] - b.spline.state(0.0)[:, :4])
        out.append((float(d[:, :3].max()), float(d[:, 3].max())))
    return np.array(out).reshape(-1, 2)


def test_resteered_shortcut_is_robust_continuous_and_ends_on_the_goal(window, window_sarrt_plan):
    sp = SensitivityProblem(window, SensitivityCost())
    res = SAShortcut(resteer=1.0).minimize(sp, sp.candidate(window_sarrt_plan.segments), np.random.default_rng(1),
                                           OptimizeStop(80, None, 0.05, 10_000))
    segs, cost, st = res.candidate.segments, res.fun, res.stats
    assert st.solutions >= 1, "no candidate accepted: the test would not test anything"
    # Algorithm 4.6 with both ends re-steered: start → q1, q1 → q2, q2 → goal, three kinosplines, none cut
    assert len(segs) == 3 and all(not s.cuts for s in segs)
    np.testing.assert_allclose(segs[0].start, window.start, atol=1e-12)
    assert segs[-1].terminal and not any(s.terminal for s in segs[:-1])
    np.testing.assert_allclose(segs[-1].end_state[:3], window.goal[:3], atol=1e-6)
    g = _gaps(segs)
    assert g[:, 0].max() <= 1e-9 and g[:, 1].max() <= 1e-6, g  # continuous up to the jerk
    res = window.tubes(concatenate(segs), window.root_conditions, store_sensitivity=True)
    assert window.robust_check(res).feasible
    assert cost == pytest.approx(path_costs(window, segs, res)["sensitivity_m2s"], rel=1e-12)  # eq. 4.2 of the path
    h = [c for _, _, c in st.cost_history]
    assert all(b < a for a, b in zip(h, h[1:]))


def test_resteering_beats_the_classic_shortcut_on_the_window(window, window_sarrt_plan):
    # the classic shortcut must meet the plan's velocity and acceleration at both states and stays near the SARRT
    # plan's detours. 150 iterations, seeds 2-4 (seeded and iteration-bounded, so the same on every machine): costs
    # classic 5.7 / 6.5 / 7.0e-3 m²·s, re-steering 5.8 / 5.9 / 5.7e-3 m²·s
    mean = {}
    sp = SensitivityProblem(window, SensitivityCost())
    for rs in (0.0, 0.5):
        mean[rs] = np.mean([SAShortcut(resteer=rs).minimize(sp, sp.candidate(window_sarrt_plan.segments),
                                                            np.random.default_rng(seed), OptimizeStop(150, None, 0.05, 10_000)).fun
                            for seed in (2, 3, 4)])
    assert mean[0.5] < 0.95 * mean[0.0], mean


def test_resteer_is_a_probability(window):
    with pytest.raises(ValueError, match="resteer"):
        SAShortcut(resteer=1.5)


def test_decoupled_plan_file_is_byte_identical_and_optimises_the_sensitivity(tmp_path):
    # the decoupled approach optimises eq. 4.2 (§4.2) by default on the CLI too, and its stats hold counts only
    import json

    from flightsamp.cli import main

    args = ["plan", "missions/free_space.toml", "--planner", "decoupled", "--seed", "2", "--max-iterations", "250",
            "--option", "shortcut_iterations=150", "--option", "patience=60", "-q"]
    assert main(args + ["-o", str(tmp_path / "a.json")]) == 0
    assert main(args + ["-o", str(tmp_path / "b.json")]) == 0
    assert (tmp_path / "a.json").read_bytes() == (tmp_path / "b.json").read_bytes()
    d = json.loads((tmp_path / "a.json").read_text())
    assert d["cost"]["objective_name"] == "sensitivity"
    assert d["cost"]["sensitivity_m2s"] < d["stats"]["lazy_sensitivity_m2s"]
