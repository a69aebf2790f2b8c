"""Publishable validation: confidence intervals, the sequential stopping rule, tube-exit warnings, the figure's
contents (matplotlib objects, not pixels) and the Monte Carlo review recording (rerun's own reader)."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from flightsamp.sim.monte_carlo import DRAW_BLOCK, SequentialRule, draw_rollouts, run_monte_carlo
from flightsamp.sim.report import SIDECAR_SAMPLES, load_rollouts, rollouts_path
from flightsamp.sim.success import sequential_lower_bound, success_interval
from sim_plans import MISSIONS, window_problem


# ------------------------------------------------------------------------------------------- intervals
@pytest.mark.parametrize("n", [1, 2, 7, 30, 100, 1000])
def test_clopper_pearson_is_scipys_exact_binomial_interval(n):
    from scipy.stats import binomtest

    for k in sorted({0, 1, n // 3, n // 2, n - 1, n}):
        for level in (0.9, 0.95, 0.99):
            ci = success_interval(k, n, level)
            ref = binomtest(k, n).proportion_ci(confidence_level=level, method="exact")
            assert ci.lower == pytest.approx(ref.low, abs=1e-12) and ci.upper == pytest.approx(ref.high, abs=1e-12), (k, n, level)
            assert 0.0 <= ci.lower <= k / n <= ci.upper <= 1.0


def test_thirty_rollouts_certify_at_most_88_percent():
    no_failure = success_interval(30, 30)   # the thesis's certification: 30 of 30
    assert no_failure.lower == pytest.approx(0.025 ** (1 / 30), rel=1e-12) and round(no_failure.lower, 3) == 0.884
    assert no_failure.upper == 1.0 and no_failure.rate == 1.0
    none = success_interval(0, 30)
    assert none.lower == 0.0 and none.upper == pytest.approx(1 - 0.025 ** (1 / 30), rel=1e-12)
    assert success_interval(29, 30).lower < no_failure.lower
    # a 95 % lower bound of 0.95 with no failure needs 72 rollouts: (0.025)^(1/n) >= 0.95
    assert success_interval(72, 72).lower >= 0.95 > success_interval(71, 71).lower
    with pytest.raises(ValueError):
        success_interval(31, 30)
    with pytest.raises(ValueError):
        success_interval(3, 30, 1.0)


def test_the_sequential_bound_is_the_nominal_one_for_one_look_and_lower_for_more():
    assert sequential_lower_bound(40, 40, 0.95, 1) == success_interval(40, 40).lower
    b = [sequential_lower_bound(40, 40, 0.95, k) for k in (1, 2, 5, 20)]
    assert all(x > y for x, y in zip(b, b[1:]))
    assert b[2] == pytest.approx(success_interval(40, 40, 1 - 0.05 / 5).lower)


# ------------------------------------------------------------------------------------------- the sequential rule
@pytest.fixture(scope="module")
def good():
    return window_problem()


def test_a_rollouts_draw_depends_only_on_the_seed_and_its_index(good):
    P, M = draw_rollouts(good, 5, 0, 3 * DRAW_BLOCK)
    for a, b in ((0, 10), (10, DRAW_BLOCK + 7), (DRAW_BLOCK - 1, 2 * DRAW_BLOCK + 1), (70, 71)):
        Pa, Ma = draw_rollouts(good, 5, a, b)
        np.testing.assert_array_equal(Pa, P[a:b])
        assert Ma.shape == (b - a, 0)
    assert not np.array_equal(draw_rollouts(good, 6, 0, 10)[0], P[:10])


def _stop(batch: int, lower: float, level: float = 0.95) -> int:
    """First multiple of ``batch`` whose no-failure Clopper–Pearson lower bound ((1 − level)/2)^(1/n) reaches ``lower``."""
    n_min = math.log((1 - level) / 2) / math.log(lower)
    return batch * math.ceil(n_min / batch)


def test_the_sequential_rule_stops_at_the_level_and_is_deterministic_across_batch_sizes(good):
    rule = SequentialRule(until_lower=0.9, max_rollouts=64)
    a = run_monte_carlo(good, 8, seed=1, sequential=rule)
    b = run_monte_carlo(good, 12, seed=1, sequential=rule)
    assert a["success_rate"] == 1.0 and b["success_rate"] == 1.0   # then the stop is known in closed form
    assert a["rollouts"] == _stop(8, 0.9) == 40 and b["rollouts"] == _stop(12, 0.9) == 36
    assert a["success_ci"]["lower"] >= 0.9 > success_interval(32, 32).lower
    q = a["sequential"]
    assert q["stopped"] == "reached" and q["looks"] == 5 and q["planned_looks"] == 8 and q["batch"] == 8
    assert q["valid_lower"] == pytest.approx(sequential_lower_bound(40, 40, 0.95, 8)) and q["valid_lower"] < a["success_ci"]["lower"]
    fixed = run_monte_carlo(good, 40, seed=1, config=None)
    for k in ("outcome", "goal_error_m", "worst_tube_ratio"):
        np.testing.assert_array_equal(a.per_rollout[k], fixed.per_rollout[k])
        np.testing.assert_array_equal(b.per_rollout[k], fixed.per_rollout[k][:36])
    da = a.deterministic_dict()
    da.pop("sequential")
    assert da == fixed.deterministic_dict()
    np.testing.assert_array_equal(a.ratio_max, fixed.ratio_max)


def test_the_sequential_rule_stops_when_the_budget_is_spent(good):
    rep = run_monte_carlo(good, 8, seed=1, sequential=SequentialRule(until_lower=0.99, max_rollouts=20))
    assert rep["rollouts"] == 20 and rep["sequential"]["stopped"] == "budget" and rep["sequential"]["looks"] == 3
    assert any("budget of 20 rollouts" in w for w in rep["warnings"])
    seen = []
    run_monte_carlo(good, 8, seed=1, sequential=SequentialRule(0.99, 20), on_batch=lambda n, k, ci: seen.append((n, k, ci.lower)))
    assert [s[0] for s in seen] == [8, 16, 20] and seen[-1][2] == pytest.approx(success_interval(20, 20).lower)
    with pytest.raises(ValueError):
        SequentialRule(until_lower=1.0, max_rollouts=10)


# ------------------------------------------------------------------------------------------- tube exits, plot, review
@pytest.fixture(scope="module")
def reports(good):
    """A plan inside its tubes, and the same plan with tubes 0.6 times too narrow: its rollouts leave them."""
    ok = run_monte_carlo(good, 12, seed=2)
    narrow = run_monte_carlo(replace(good, r_q=0.6 * good.r_q), 12, seed=2)
    return ok, narrow


def test_rollouts_leaving_their_tubes_are_warned(reports):
    ok, narrow = reports
    assert ok["warnings"] == [] and ok["tube_coverage"] >= 0.95
    assert narrow["worst_tube_ratio"] > 1.1 and narrow["tube_coverage"] < 0.95 and len(narrow["warnings"]) == 1
    w = narrow["warnings"][0]
    assert "leave their tubes" in w and f"{100 * narrow['tube_coverage']:.1f} % inside" in w
    assert narrow["tube_coverage_ci"]["n"] == 12
    # the ratio is per axis: its max over time and axes is the worst rollout's worst ratio
    assert narrow.ratio_max.shape == (len(narrow.time_s), 3)
    assert narrow.ratio_max.max() == pytest.approx(narrow["worst_tube_ratio"])


def _axes(fig) -> dict:
    return {a.get_label(): a for a in fig.axes if a.get_label()}


def test_the_figure_has_a_side_view_through_the_window_markers_legends_units_and_ratio_panels(good, reports):
    import matplotlib.pyplot as plt
    from flightsamp.sim.plot import figure_report

    ok, narrow = reports
    fig = figure_report(ok, good.mission)
    ax = _axes(fig)
    assert {"top view", "side view", "ratio x", "ratio y", "ratio z"} <= ax.keys()
    top, side = ax["top view"], ax["side view"]
    assert top.get_xlabel() == "x (m, ENU)" and top.get_ylabel() == "y (m, ENU)"
    assert side.get_xlabel() == "x (m, ENU)" and side.get_ylabel() == "z (m, ENU)"
    assert len(fig.legends) == 1   # the maps' legend, below them
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    for needle in ("desired path", "start", "goal", "obstacle", "success", "failure"):
        assert any(needle in s for s in labels), (needle, labels)
    assert side.get_legend() is not None
    # the side view shows the window's bars below 0.65 m and above 1.35 m, nothing in the opening at the wall
    bars = [(p.get_x(), p.get_y(), p.get_y() + p.get_height()) for p in side.patches if p.get_label().startswith("window")]
    assert sorted((round(lo, 3), round(hi, 3)) for _, lo, hi in bars) == [(0.0, 0.65), (1.35, 2.525)]
    assert not any(p.get_label() in ("window/left", "window/right") for p in side.patches)   # the posts beside the path
    for i, c in enumerate("xyz"):
        a = ax[f"ratio {c}"]
        assert a.get_ylabel() == f"|Δ{c}| / r (–)"
        assert any(np.allclose(line.get_ydata(), 1.0) for line in a.get_lines()), "the tube edge"
        np.testing.assert_allclose(a.get_lines()[0].get_ydata(), ok.ratio_max[:, i])
    assert ax["ratio z"].get_xlabel() == "t (s)" and ax["ratio x"].get_legend() is not None
    title = fig._suptitle.get_text()
    assert "95 % CI 73.5–100.0 %" in title and "12/12" in title   # 0.025^(1/12) = 0.735
    assert not [t for t in fig.texts if t.get_gid() == "warning"]
    plt.close(fig)
    fig = figure_report(narrow, good.mission)
    warn = [t.get_text() for t in fig.texts if t.get_gid() == "warning"]
    assert len(warn) == 1 and "leave their tubes" in warn[0]
    assert any(c.get_label() == "outside the tube" for c in _axes(fig)["ratio z"].collections)
    plt.close(fig)


def test_a_reviewed_monte_carlo_report_shows_the_rollouts_in_3d_and_the_ratios(tmp_path, reports):
    import flightsamp.sim.report
    import rerun.chunk as rc

    from flightsamp.logs.review import monte_carlo_input, write_review

    _, narrow = reports
    report = tmp_path / "mc.json"
    narrow.summary["mission_path"] = str(MISSIONS / "window.toml")
    narrow.to_json(report)
    d = json.loads(report.read_text())
    side = rollouts_path(report)
    assert d["rollouts_file"] == side.name == "mc.rollouts.npz" and side.stat().st_size < 200_000
    z = load_rollouts(side)
    assert z["paths"].shape[0] == 12 and z["paths"].shape[1] <= SIDECAR_SAMPLES + 1 and z["paths"].dtype == np.float32
    np.testing.assert_allclose(z["paths"][:, -1], narrow.paths[:, -1], atol=1e-6)   # the end of the run is kept
    out = tmp_path / "mc.rrd"
    counts = write_review(monte_carlo_input(report, d, rollouts=flightsamp.sim.report), out)
    assert counts["obstacles"] > 0   # the world came from the report's mission_path
    reader = rc.RrdReader(out)
    static, rows = set(), {}
    for ch in reader.store().stream().to_chunks():
        if ch.is_static:
            static.add(ch.entity_path)
        else:
            rows[ch.entity_path] = rows.get(ch.entity_path, 0) + ch.num_rows
    assert {"/world/rollouts/success", "/world/plan/desired", "/world/plan/nominal", "/world/obstacles", "/report"} <= static
    assert rows["/world/rollouts/points"] == z["paths"].shape[1]        # one row per time, all rollouts in it
    for c in "xyz":
        assert rows[f"/ratio/{c}/max"] == len(narrow.time_s) and rows[f"/ratio/{c}/edge"] == 2
    strips = [c for c in reader.store().stream().to_chunks() if c.entity_path == "/world/rollouts/success"][0].to_record_batch()
    col = [n for n in strips.schema.names if n.endswith("strips")][0]
    assert len(strips.column(col)[0]) == int(narrow.path_success.sum())
    text = [c for c in reader.store().stream().to_chunks() if c.entity_path == "/report"][0].to_record_batch()
    assert "leave their tubes" in str(text.column([n for n in text.schema.names if n.endswith("text")][0])[0])

    # the same through ``flightsamp review REPORT.json -o OUT.rrd``
    from flightsamp.cli import review
    from flightsamp.cli.args import OneLineParser

    parser = OneLineParser(prog="flightsamp")
    review.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["review", str(report), "-o", str(tmp_path / "cli.rrd")])
    assert args.func(args) == 0
    paths = {c.entity_path for c in rc.RrdReader(tmp_path / "cli.rrd").store().stream().to_chunks()}
    assert {"/world/rollouts/success", "/world/rollouts/points", "/world/obstacles", "/ratio/z/max"} <= paths
