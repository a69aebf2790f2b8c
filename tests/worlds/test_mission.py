"""Mission files: shipped missions load; the schema rejects bad files with one-line errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from worlds_testdata import MINIMAL, MINIMAL_BLOCK, MISSIONS_DIR, SHIPPED

from flightsamp.dynamics.params import chapter4_uncertainty, chapter6_uncertainty
from flightsamp.layout import QUADROTOR_DESIRED
from flightsamp.worlds import MissionError, load_mission, loads_mission
from flightsamp.worlds.geometry import aabb

EXPECTED = {
    "window.toml",
    "ring_catching.toml",
    "two_ways.toml",
    "u_shape.toml",
    "three_d.toml",
    "window_obstacle.toml",
    "corridor.toml",
    "free_space.toml",
    "diff_drive_corridor.toml",
}


def test_every_mission_of_the_issue_is_shipped():
    assert EXPECTED <= {p.name for p in SHIPPED}


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_shipped_mission_loads_and_its_states_are_free(path):
    m = load_mission(path)  # includes the pybullet collision check of every desired state
    assert m.version == 1
    assert len(m.list_d) >= 2
    assert np.all(m.world.inside(m.start.q_d)) and np.all(m.world.inside(m.goal.q_d))
    names = [o.name for o in m.obstacles_with_rings()]
    assert len(names) == len(set(names))


def test_window_geometry_matches_the_arena_mesh(window_mission):
    """Boxes of LAAS_indoor_window.obj (camp-flights README §6.1)."""
    want = {
        "window/left": ([-0.05, -1.75, 0.0], [0.15, 0.05, 2.525]),
        "window/right": ([-0.05, 1.15, 0.0], [0.15, 1.75, 2.525]),
        "window/bottom": ([-0.05, 0.05, 0.0], [0.15, 1.15, 0.65]),
        "window/top": ([-0.05, 0.05, 1.35], [0.15, 1.15, 2.525]),
        "floor": ([-3.0, -1.75, 0.0], [3.0, 1.75, 0.15]),
    }
    got = {o.name: aabb(o) for o in window_mission.world.obstacles}
    for name, (lo, hi) in want.items():
        np.testing.assert_allclose(got[name][0], lo, atol=1e-12)
        np.testing.assert_allclose(got[name][1], hi, atol=1e-12)
    np.testing.assert_allclose(window_mission.start.q_d[QUADROTOR_DESIRED["pos"]], [-2.0, -1.0, 1.5])
    np.testing.assert_allclose(window_mission.goal.q_d[QUADROTOR_DESIRED["pos"]], [1.0, 1.0, 1.0])


def test_window_model_matches_thesis_chapter6(window_mission):
    ref = chapter6_uncertainty()
    assert window_mission.uncertainty.names == ref.names
    np.testing.assert_allclose(window_mission.uncertainty.delta, ref.delta)
    np.testing.assert_allclose(window_mission.input_limits.u_max, 10000.0)
    np.testing.assert_allclose(window_mission.gains["k_x"], [20.0, 20.0, 25.0])
    assert window_mission.steering.limits["yaw"] == (0.5, 0.25, 8.0, 16.0)


def test_two_ways_uses_high_uncertainty_and_a_fixed_altitude():
    m = load_mission(MISSIONS_DIR / "two_ways.toml")
    np.testing.assert_allclose(m.uncertainty.delta, chapter4_uncertainty("high").delta)
    assert m.planner.fixed_altitude_m == 1.0


def test_diff_drive_mission():
    m = load_mission(MISSIONS_DIR / "diff_drive_corridor.toml")
    assert m.system == "diff_drive" and m.steering.kind == "dubins"
    np.testing.assert_allclose(m.input_limits.u_min, [-60.0, -60.0])
    np.testing.assert_allclose(m.uncertainty.delta, [0.003, 0.012])
    assert m.desired_layout.size == 6 and math.isclose(m.start.heading_rad, math.pi / 2)


def test_gains_convert_lazily_to_the_controller_dataclass(window_mission):
    g = window_mission.controller_gains()
    assert type(g).__name__ == "LeeGains" and g.k_omega == (0.5, 0.5, 0.08)


def test_minimal_mission_defaults():
    m = loads_mission(MINIMAL)
    assert m.dt_s == 0.05 and m.uncertainty.names == chapter6_uncertainty().names
    assert m.robot.perch is None and m.rings == ()


def _replace(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


UNC = "\n[uncertainty]\n"


def _top(text: str, line: str) -> str:
    """Add a top-level key (before the first table)."""
    return _replace(text, 'system = "quadrotor"', 'system = "quadrotor"\n' + line)


# (mutation of MINIMAL, substring of the expected error's key, substring of the problem)
BAD = [
    (lambda s: s + "\n[[[", "(syntax)", "malformed TOML"),
    (lambda s: _replace(s, 'version = 1', 'version = 7'), "version", "unsupported version 7"),
    (lambda s: _replace(s, 'version = 1\n', ''), "version", "missing required key"),
    (lambda s: _replace(s, 'format = "flightsamp-mission"', 'format = "other"'), "format", "must be"),
    (lambda s: _replace(s, 'system = "quadrotor"', 'system = "boat"'), "system", "must be one of"),
    (lambda s: s + '\ncolour = "red"\n', "colour", "unknown key"),
    (lambda s: _replace(s, "size_m = [0.4, 0.4, 2.0]", "size_m = [0.4, -0.4, 2.0]"), "world.obstacles[0].size_m[1]", "> 0"),
    (lambda s: _replace(s, "size_m = [0.4, 0.4, 2.0]", "size_m = [0.4, 0.4]"), "world.obstacles[0].size_m", "expected 3"),
    (lambda s: _replace(s, "size_m = [0.4, 0.4, 2.0]", 'size_m = "big"'), "world.obstacles[0].size_m", "expected an array"),
    (lambda s: _replace(s, "size_m = [0.4, 0.4, 2.0]", "size_cm = [40, 40, 200]"), "world.obstacles[0].size_cm", "wrong unit"),
    (lambda s: _replace(s, 'kind = "box"\ncenter_m = [0.0, 0.0, 1.0]', 'kind = "blob"\ncenter_m = [0.0, 0.0, 1.0]'),
     "world.obstacles[0].kind", "must be one of"),
    (lambda s: _replace(s, "pos_m = [-1.5, 0.0, 1.0]", "pos_m = [-3.5, 0.0, 1.0]"), "start.pos_m", "outside the world bounds"),
    (lambda s: _replace(s, "pos_m = [1.5, 0.0, 1.0]", "pos_m = [0.2, 0.0, 1.0]"), "goal.pos_m", "collides with obstacle 'block'"),
    (lambda s: _replace(s, "[goal]\npos_m = [1.5, 0.0, 1.0]\n", ""), "goal", "missing required key"),
    (lambda s: _replace(s, "bounds_max_m = [2.0, 2.0, 2.0]", "bounds_max_m = [2, -3, 2]"), "world.bounds_max_m[1]", "greater"),
    (lambda s: s + "\n[inputs]\nu_min = 0.0\nu_max = -1.0\n", "inputs.u_max[0]", "greater than u_min"),
    (lambda s: s + "\n[gains]\nk_x = [20.0, 0.0, 25.0]\n", "gains.k_x[1]", "> 0"),
    (lambda s: s + "\n[parameters]\nm = -1.0\n", "parameters.m", "positive"),
    (lambda s: s + "\n[parameters]\nmass = 1.0\n", "parameters.mass", "unknown key"),
    (lambda s: s + UNC + 'preset = "chapter4_low"\n[uncertainty.delta]\nm = {rel = 0.1}\n', "uncertainty.preset", "exactly one"),
    (lambda s: s + UNC + "[uncertainty.delta]\nwind = { rel = 0.1 }\n", "uncertainty.delta.wind", "not an uncertain parameter"),
    (lambda s: s + UNC + "[uncertainty.delta]\nx_cx = { rel = 0.1 }\n", "uncertainty.delta.x_cx.rel", "nominal value 0"),
    (lambda s: s + UNC + "[uncertainty.delta]\nm = { rel = 0.1, abs = 0.1 }\n", "uncertainty.delta.m.rel", "exactly one"),
    (lambda s: s + UNC + 'preset = "diff_drive"\n', "uncertainty.preset", "does not fit"),
    (lambda s: _top(s, 'dt_s = "0.05 s"'), "dt_s", "expected a number in s"),
    (lambda s: _top(s, "dt_s = true"), "dt_s", "expected a number"),
    (lambda s: _top(s, "dt_s = nan"), "dt_s", "finite"),
    (lambda s: _top(s, "dt_s = -0.05"), "dt_s", "> 0"),
    (lambda s: _top(s, 'colour = "red"'), "colour", "unknown key"),
    (lambda s: s + "\n[planner]\nfixed_altitude_m = 1.5\n", "start.pos_m", "differs from planner.fixed_altitude_m"),
    (lambda s: s + "\n[[list_d]]\npos_m = [0, 1, 1]\n", "list_d", "not both"),
    (lambda s: s + '\n[[rings]]\nname = "r"\ncenter_m = [1, 1, 1]\nyaw_rad = 0.0\n', "rings[0].name", "no [robot.perch]"),
]


@pytest.mark.parametrize("mutate,key,problem", BAD)
def test_bad_file_gives_one_line_error_naming_key_and_problem(tmp_path, mutate, key, problem):
    f = tmp_path / "bad.toml"
    f.write_text(mutate(MINIMAL))
    with pytest.raises(MissionError) as ei:
        load_mission(f)
    e = ei.value
    msg = str(e)
    assert "\n" not in msg
    assert msg.startswith(str(f) + ": ")
    assert key in e.key, msg
    assert problem in e.problem, msg


def test_missing_and_binary_files(tmp_path):
    with pytest.raises(MissionError, match="no such file"):
        load_mission(tmp_path / "nope.toml")
    b = tmp_path / "b.toml"
    b.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(MissionError, match="not UTF-8"):
        load_mission(b)
    with pytest.raises(MissionError, match="directory"):
        load_mission(tmp_path)


def test_mesh_obstacle_resolves_relative_to_the_file(tmp_path):
    (tmp_path / "cube.obj").write_text(
        "o c\n" + "".join(f"v {x} {y} {z}\n" for x in (-0.2, 0.2) for y in (-0.2, 0.2) for z in (0.0, 2.0))
        + "f 1 2 4 3\nf 5 6 8 7\nf 1 2 6 5\nf 3 4 8 7\nf 1 3 7 5\nf 2 4 8 6\n"
    )
    text = _replace(MINIMAL, MINIMAL_BLOCK, 'kind = "mesh"\nfile = "cube.obj"\n')
    f = tmp_path / "m.toml"
    f.write_text(text)
    m = load_mission(f)
    lo, hi = aabb(m.world.obstacles[0])
    np.testing.assert_allclose(lo, [-0.2, -0.2, 0.0])
    np.testing.assert_allclose(hi, [0.2, 0.2, 2.0])
    f.write_text(_replace(text, "cube.obj", "missing.obj"))
    with pytest.raises(MissionError, match="not found"):
        load_mission(f)
