"""Mission files with numbers no float holds, absurd magnitudes, deep nesting or wrong types: ``flightsamp mission
check`` exits 2 with one line naming the key (never "(internal)", never a traceback), and a mission it accepts holds
only finite numbers within the stated bounds (``docs/missions.md``, "Limits")."""

from __future__ import annotations

import argparse
import io
import tomllib
from dataclasses import fields

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_mission_fuzz import _paths, dumps
from worlds_testdata import MINIMAL, MISSIONS_DIR

from flightsamp.cli.mission import EXIT_BAD_INPUT, EXIT_OK, add_mission_parser, run_mission
from flightsamp.worlds import MissionError, load_mission, loads_mission
from flightsamp.worlds._reader import MAX_COORD_M, MAX_MAGNITUDE

WINDOW = (MISSIONS_DIR / "window.toml").read_text()
BIG = "9" * 400  # no float holds it: float() raises OverflowError


def check(path):
    parser = argparse.ArgumentParser(prog="flightsamp")
    add_mission_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["mission", "check", "--no-collisions", str(path)])
    out, err = io.StringIO(), io.StringIO()
    return run_mission(args, out=out, err=err), out.getvalue(), err.getvalue()


@pytest.mark.parametrize("text,needle", [
    (WINDOW.replace("m = 1.113", f"m = {BIG}"), "parameters.m: number out of range (a 400-digit integer)"),
    (WINDOW.replace("bounds_min_m = [-2.5, -2.0, 0.0]", f"bounds_min_m = [-{BIG}, -2.0, 0.0]"), "world.bounds_min_m[0]: number out of range"),
    (WINDOW.replace("cost_convergence = 0.05", f"cost_convergence = 0.05\nseed = {BIG}"), "planner.seed: must be a 64-bit integer"),
    (WINDOW + f"\n[planner.options]\nmax_iterations = {BIG}\n", "planner.options.max_iterations: must be a 64-bit integer"),
    (WINDOW + "\n[planner.options]\nx = " + "[" * 100_000 + "]" * 100_000 + "\n", "(syntax): malformed TOML: nested too deeply"),
    (WINDOW + "\n[planner.options]\nx = " + "{a=" * 100_000 + "1" + "}" * 100_000 + "\n", "(syntax): malformed TOML: nested too deeply"),
    (WINDOW.replace("m = 1.113", "m = 1" + "0" * 5000), "(syntax): malformed TOML"),  # beyond int()'s 4300 digits
    # a start state in a 1e38 m box
    (WINDOW.replace("bounds_min_m = [-2.5, -2.0, 0.0]", "bounds_min_m = [-1e38, -1e38, -1e38]")
     .replace("bounds_max_m = [2.5, 2.0, 2.5]", "bounds_max_m = [1e38, 1e38, 1e38]")
     .replace("pos_m = [-2.0, -1.0, 1.5]", "pos_m = [1e37, -1.0, 1.5]"),
     "world.bounds_min_m[0]: must be within ±10000 m, got -1e+38"),
    (WINDOW.replace("size_m = [6.0, 3.5, 0.15]", "size_m = [1e300, 3.5, 0.15]"), "world.obstacles[0].size_m[0]: must be within ±10000 m"),
    (WINDOW.replace("m = 1.113", "m = 1e300"), "parameters.m: must be within ±1e+09"),
    (WINDOW.replace("u_max = 10000.0", "u_max = 1e300"), "inputs.u_max[0]: must be within ±1e+09 (rad/s)^2"),
    (WINDOW.replace("time_limit_s = 120.0", "time_limit_s = 1e300"), "planner.time_limit_s: must be within ±1e+09 s"),
    (WINDOW.replace("dt_s = 0.05 ", "dt_s = 20.0 "), "dt_s: must be <= 10 s, got 20"),
    (WINDOW + "\n[planner.options]\nx = 1e308\n", "planner.options.x: must be finite and within ±1e+09"),
    (WINDOW.replace("x = [5.0, 1.5, 15.0, 30.0]", "x = [5.0, 1.5, 15.0, 1e7]"), "steering.limits.x: limits must be within [1e-06, 1e+06]"),
    (WINDOW.replace("version = 1", "version = true"), "version: expected an integer, got a boolean"),
    (WINDOW.replace('name = "window"', "name = 5"), "name: expected a string, got int 5"),
    (WINDOW.replace("pos_m = [1.0, 1.0, 1.0]", 'pos_m = [1.0, "1.0", 1.0]'), "goal.pos_m[1]: expected a number in m, got the string '1.0'"),
    (WINDOW.replace("yaw_rad = 0.0\n\n[goal]", "yaw_rad = true\n\n[goal]"), "start.yaw_rad: expected a number in rad, got a boolean"),
])
def test_bad_numbers_and_types_exit_2_with_one_line(tmp_path, text, needle):
    path = tmp_path / "m.toml"
    path.write_text(text)
    code, out, err = check(path)
    assert code == EXIT_BAD_INPUT and out == ""
    assert err.count("\n") == 1 and err.startswith(f"{path}: ") and "(internal)" not in err, err
    assert needle in err, err


def test_limits_are_inclusive_and_the_shipped_missions_are_far_inside():
    at_limit = MINIMAL.replace("bounds_min_m = [-2.0, -2.0, 0.0]", f"bounds_min_m = [{-MAX_COORD_M}, -2.0, 0.0]")
    assert loads_mission(at_limit, check_collisions=False).world.bounds_min_m[0] == -MAX_COORD_M
    with pytest.raises(MissionError, match="must be within"):
        loads_mission(at_limit.replace(f"[{-MAX_COORD_M}, -2.0", f"[{-MAX_COORD_M * 1.0001}, -2.0"), check_collisions=False)
    for path in sorted(MISSIONS_DIR.glob("*.toml")):
        m = load_mission(path, check_collisions=False)
        assert np.abs(m.world.bounds_min_m).max() < MAX_COORD_M / 100 and np.abs(m.world.bounds_max_m).max() < MAX_COORD_M / 100


def _mission_numbers(m) -> np.ndarray:
    """Every number a planner or a vehicle takes from a mission, flattened."""
    vals = [m.world.bounds_min_m, m.world.bounds_max_m, m.input_limits.u_min, m.input_limits.u_max,
            m.params.vector([f.name for f in fields(m.params)]), m.uncertainty.nominal, m.uncertainty.delta, [m.dt_s]]
    vals += [w.q_d for w in m.list_d] + list(m.gains.values())
    vals += [np.asarray(v, float) for v in m.steering.limits.values()]
    return np.concatenate([np.ravel(np.asarray(v, dtype=float)) for v in vals])


def _nested(depth: int):
    v = 1
    for _ in range(depth):
        v = [v]
    return v


junk = st.one_of(
    st.sampled_from([10**400, -(10**400), 2**63, 10**20, 1e38, -1e38, 1e300, float("nan"), float("inf"), -float("inf"), 0, -1, True, "1.0"]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(),
    st.lists(st.sampled_from([10**400, 1e38, float("nan"), 1.0]), min_size=1, max_size=4),
    st.integers(1, 60).map(lambda depth: _nested(depth)),  # [[[…1…]]]
)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_mutated_missions_exit_0_or_2_and_accepted_ones_are_finite_and_bounded(tmp_path, data):
    doc = tomllib.loads(WINDOW)
    paths = list(_paths(doc))
    for _ in range(data.draw(st.integers(1, 3))):
        path = data.draw(st.sampled_from(paths))
        parent = doc
        try:
            for p in path[:-1]:
                parent = parent[p]
            parent[path[-1]] = data.draw(junk)
        except (KeyError, IndexError, TypeError):
            continue
    f = tmp_path / "fuzz.toml"
    f.write_text(dumps(doc))
    code, out, err = check(f)
    assert code in (EXIT_OK, EXIT_BAD_INPUT)
    if code == EXIT_BAD_INPUT:
        assert err.count("\n") == 1 and err.startswith(f"{f}: ") and "(internal)" not in err, err
        return
    m = load_mission(f, check_collisions=False)
    nums = _mission_numbers(m)
    assert np.all(np.isfinite(nums)) and np.abs(nums).max() <= MAX_MAGNITUDE
    assert np.abs(np.concatenate([m.world.bounds_min_m, m.world.bounds_max_m])).max() <= MAX_COORD_M
