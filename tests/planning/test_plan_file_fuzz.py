"""Property-based tests over plan files (hypothesis): a mutated plan file is either refused with one line
(:class:`PlanFileError`) or loads into a plan whose every number is finite, whose flown reference is finite, and —
for a version 3 file that was not resealed with a new hash — whose flown and judged content is the original's."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from flightsamp.bridge.reference import FlightPlan
from flightsamp.cli import main
from flightsamp.planning.plan_file import HASHED_KEYS, MAX_COORD_M, PlanFileError, content_hash, load_plan, normalize_plan


@pytest.fixture(scope="module")
def original(tmp_path_factory):
    out = tmp_path_factory.mktemp("fuzz") / "window.json"
    assert main(["plan", "missions/window.toml", "--planner", "sarrt", "--seed", "0", "--max-iterations", "400", "-q", "-o", str(out)]) == 0
    text = out.read_text()
    obj = json.loads(text)
    return {"text": text, "paths": list(_paths(obj)), "hashed": {k: normalize_plan(obj)[k] for k in HASHED_KEYS},
            "dir": tmp_path_factory.mktemp("fuzz_files")}


def _paths(o, prefix=()):
    """Every key / index path of a JSON object (array rows of the big arrays sampled, not all 1400 of them)."""
    items = o.items() if isinstance(o, dict) else enumerate(o) if isinstance(o, list) else ()
    for k, v in items:
        if isinstance(o, list) and len(o) > 8 and k not in (0, 1, len(o) // 2, len(o) - 1):
            continue
        yield prefix + (k,)
        yield from _paths(v, prefix + (k,))


junk = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, 10**400, -(10**400), 2**64, 10**30, 1e38, -1e38, 1e308, True, False, None,
                     "1.0", "", [], {}, [[[]]], 0, -1, 0.5, 1, {"a": 1}]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(),
    st.text(max_size=5),
    st.recursive(st.just(0.0), lambda c: st.lists(c, min_size=1, max_size=2), max_leaves=50),
)


def _at(o, path):
    for p in path:
        o = o[p]
    return o


def _mutate(o, data, paths):
    path = data.draw(st.sampled_from(paths))
    parent, key = _at(o, path[:-1]), path[-1]
    action = data.draw(st.sampled_from(["replace", "replace", "nudge", "delete", "add"]))
    if action == "nudge" and type(parent[key]) is float:  # a number that passes the schema: the rebuild and hash must see it
        parent[key] += data.draw(st.sampled_from([1e-9, 1e-3, 0.6, -0.6, 100.0]))
    elif action == "delete" and isinstance(parent, dict):
        del parent[key]
    elif action == "add" and isinstance(parent, dict):
        parent[data.draw(st.sampled_from(["extra", "x", "q_n2", "cutz"]))] = data.draw(junk)
    else:
        parent[key] = data.draw(junk)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_mutated_plan_files_are_refused_in_one_line_or_load_finite(original, data):
    o = json.loads(original["text"])
    for _ in range(data.draw(st.integers(1, 3))):
        try:
            _mutate(o, data, original["paths"])
        except (KeyError, IndexError, TypeError):
            pass  # the path went away with an earlier mutation
    version = data.draw(st.sampled_from([3, 3, 2]))
    resealed = False
    if isinstance(o, dict):
        if version == 2 and o.get("version") == 3:
            o["version"] = 2
            o.pop("content_hash", None)
        elif data.draw(st.booleans()):
            try:
                o["content_hash"] = content_hash(normalize_plan(o))
                resealed = True
            except PlanFileError:
                pass
    path = original["dir"] / "p.json"
    path.write_text(json.dumps(o))
    try:
        plan = load_plan(path)
    except PlanFileError as e:
        msg = str(e)
        assert "\n" not in msg and msg.startswith(f"{path}: ") and len(msg) < 1000, msg
        event("refused: " + ("content_hash" if "content_hash" in msg else "rebuild" if "disagree" in msg else "schema"))
        return
    event(f"accepted (version {plan.version}, resealed {resealed})")
    # accepted: nothing non-finite, positions within the bound, the flown reference finite
    for a in (plan.desired.samples, plan.q_n, plan.u_n, plan.r_q, plan.r_u, plan.u_min, plan.u_max, plan.gains.vector(),
              plan.uncertainty.delta, *[np.concatenate([s.start.ravel(), s.goal.ravel(), s.limits.ravel()]) for s in plan.segments]):
        assert np.all(np.isfinite(a))
    assert np.abs(plan.desired.samples[:, 0:3]).max() <= MAX_COORD_M
    fp = FlightPlan.from_plan(plan)
    for t in np.linspace(-1.0, plan.time_s[-1] + 1.0, 23):
        assert np.all(np.isfinite(fp.reference(float(t)))), t
        pos, r = fp.tube_at(float(t))
        assert np.all(np.isfinite(pos)) and np.all(np.isfinite(r)) and np.all(r >= 0)
    if plan.version == 3 and not resealed:  # the hash held: what is flown and judged is the original
        assert {k: normalize_plan(json.loads(path.read_text()))[k] for k in HASHED_KEYS} == original["hashed"]
