"""Planned paths are continuous up to the jerk: tree edges are cut with ``Kinospline.truncated(T, zero_jerk=True)``
(the node's state has zero jerk, like the start of every kinospline), shortcuts start from the zero-jerk cut of the
piece before them, and plan files (version 2) record the cuts so that the segments they rebuild are the planned ones;
version 1 files (exact cuts) still load."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flightsamp.cli import main
from flightsamp.optimize.base import OptimizeStop
from flightsamp.optimize.shortcut import SAShortcut, SensitivityProblem
from flightsamp.planning.base import concatenate
from flightsamp.planning.costs import SensitivityCost
from flightsamp.planning.plan_file import VERSION, PlanSegment, load_plan

WINDOW = "missions/window.toml"


def boundary_gaps(splines):
    """Per boundary: (max |Δ(x, v, a)|, max |Δj|) between a segment's end and the next one's start, all axes."""
    out = []
    for a, b in zip(splines[:-1], splines[1:]):
        d = np.abs(a.state(a.duration)[:, :4] - b.state(0.0)[:, :4])
        out.append((float(d[:, :3].max()), float(d[:, 3].max())))
    return np.array(out).reshape(-1, 2)


def assert_jerk_continuous(splines):
    g = boundary_gaps(splines)
    assert len(g) >= 1
    assert g[:, 0].max() <= 1e-9, g
    assert g[:, 1].max() <= 1e-6, g


def test_tree_edges_are_zero_jerk_cuts_and_the_path_is_jerk_continuous(window, window_sarrt_plan):
    segs = window_sarrt_plan.segments
    cut = [s for s in segs if s.cuts]
    assert cut, "the plan has no truncated edge: the test would not test anything"
    for s in cut:
        assert s.cuts == ((window.max_local_duration_s, True),) and s.duration == window.max_local_duration_s
        assert np.abs(s.spline.state(s.duration)[:, 3]).max() <= 1e-6  # the node's jerk is zero
    for a, b in zip(segs[:-1], segs[1:]):
        np.testing.assert_array_equal(b.start, a.end_state)  # the child starts exactly at the node's state
    assert_jerk_continuous([s.spline for s in segs])
    # the plain restriction would not be: its end jerk jumps to the next kinospline's zero start jerk
    from flightsamp.steering import kinospline

    s = cut[0]
    exact = kinospline.steer(np.ascontiguousarray(s.start), s.goal, s.limits).truncated(s.duration)
    assert np.abs(exact.state(s.duration)[:, 3]).max() > 1e-3


def test_sashortcut_keeps_the_path_jerk_continuous(window, window_sarrt_plan):
    sp = SensitivityProblem(window, SensitivityCost())
    res = SAShortcut().minimize(sp, sp.candidate(window_sarrt_plan.segments), np.random.default_rng(3),
                                OptimizeStop(120, None, 0.05, 60))
    segs, st = res.candidate.segments, res.stats
    assert st.solutions >= 1, "no shortcut accepted: the test would not test the shortcut"
    assert any(len(s.cuts) >= 1 and s.cuts[-1][0] < window.max_local_duration_s for s in segs)  # a shortcut's head cut
    assert_jerk_continuous([s.spline for s in segs])
    # the stored samples are the segments' splines (what the tubes were computed on)
    d = concatenate(segs)
    k = 0
    for s in segs:
        np.testing.assert_allclose(d["pos"][k], s.spline.state(0.0)[:3, 0], atol=1e-12)
        k += s.n_samples
    assert k == len(d)


def _segments_reproduce_samples(plan):
    np.testing.assert_allclose(plan.samples_from_segments(), plan.desired.samples, atol=1e-12)


def test_plan_file_v2_records_the_cuts_and_v1_still_loads(tmp_path):
    args = ["plan", WINDOW, "--planner", "sarrt", "--seed", "0", "--max-iterations", "400", "-q"]
    assert main(args + ["-o", str(tmp_path / "a.json")]) == 0
    assert main(args + ["-o", str(tmp_path / "b.json")]) == 0
    assert (tmp_path / "a.json").read_bytes() == (tmp_path / "b.json").read_bytes()
    obj = json.loads((tmp_path / "a.json").read_text())
    assert obj["version"] == VERSION == 3
    assert any(g["cuts"] == [{"duration_s": 1.0, "zero_jerk": True}] for g in obj["segments"])
    plan = load_plan(tmp_path / "a.json")
    _segments_reproduce_samples(plan)
    assert_jerk_continuous([s.spline() for s in plan.segments])
    # a version 1 file (no cuts: every segment is the exact restriction at duration_s) still loads and reads as such;
    # with the zero-jerk samples it disagrees with its own segments and is refused, with the samples a version 1
    # writer stored (the exact cuts sampled) it loads
    v1 = dict(obj, version=1, segments=[{k: v for k, v in g.items() if k != "cuts"} for g in obj["segments"]])
    del v1["content_hash"]
    (tmp_path / "v1.json").write_text(json.dumps(v1))
    with pytest.raises(ValueError, match=r"segments\[0\]: rebuilds samples .* disagree"):
        load_plan(tmp_path / "v1.json")
    exact = np.vstack([PlanSegment(np.array(g["start"]), np.array(g["goal"]), np.array(g["limits"]), g["duration_s"], g["n_samples"],
                                   g["t0_s"], g["terminal"], ((g["duration_s"], False),)).samples(plan.dt_s) for g in obj["segments"]]
                      + [plan.desired.samples[-1:]])
    L = plan.desired.layout
    v1["samples"] = dict(v1["samples"], pos_m=exact[:, L["pos"]].tolist(), vel_m_s=exact[:, L["vel"]].tolist(), acc_m_s2=exact[:, L["acc"]].tolist(),
                         yaw_rad=exact[:, L["yaw"]][:, 0].tolist(), yaw_rate_rad_s=exact[:, L["yaw_rate"]][:, 0].tolist())
    (tmp_path / "v1.json").write_text(json.dumps(v1))
    old = load_plan(tmp_path / "v1.json")
    assert old.version == 1 and all(s.cuts == ((s.duration, False),) for s in old.segments)
    np.testing.assert_allclose(old.samples_from_segments(), old.desired.samples, atol=1e-12)
    end_jerks = []
    for s_new, s_old in zip(plan.segments, old.segments):
        sp_old = s_old.spline()
        assert sp_old.duration == s_new.duration
        if s_new.cuts:
            end_jerks.append(np.abs(sp_old.state(sp_old.duration)[:, 3]).max())
    assert max(end_jerks) > 1e-3  # read as exact cuts, some segment ends at non-zero jerk (the v1 meaning)
    # a v2 file with a malformed cut is refused in one line
    bad = dict(obj, segments=[dict(g, cuts=[{"duration_s": 1.0, "zero_jerk": "yes"}]) for g in obj["segments"]])
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    with pytest.raises(ValueError, match="zero_jerk"):
        load_plan(tmp_path / "bad.json")


@pytest.mark.parametrize("optimizer", ["shortcut", "extended_shortcut"])
def test_optimized_plan_is_jerk_continuous(tmp_path, optimizer):
    out = tmp_path / "o.json"
    assert main(["plan", WINDOW, "--planner", "sarrt", "--seed", "0", "--max-iterations", "400", "-q", "--optimize", optimizer,
                 "--optimize-time-limit", "3", "-o", str(out)]) == 0
    plan = load_plan(out)
    _segments_reproduce_samples(plan)
    assert_jerk_continuous([s.spline() for s in plan.segments])
