"""Fuzzed mission files never raise anything but MissionError (hypothesis)."""

from __future__ import annotations

import tomllib

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from worlds_testdata import MINIMAL, MISSIONS_DIR

from flightsamp.worlds import MissionError, loads_mission

BASES = [MINIMAL, (MISSIONS_DIR / "ring_catching.toml").read_text(), (MISSIONS_DIR / "diff_drive_corridor.toml").read_text()]

scalars = st.one_of(
    st.booleans(),
    st.integers(-10**6, 10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.lists(st.floats(-5, 5), max_size=5),
    st.lists(st.text(max_size=3), max_size=3),
    st.dictionaries(st.text(max_size=5), st.floats(-5, 5), max_size=3),
)


def _paths(d, prefix=()):
    for k, v in d.items():
        yield prefix + (k,)
        if isinstance(v, dict):
            yield from _paths(v, prefix + (k,))
        elif isinstance(v, list):
            for i, x in enumerate(v):
                yield prefix + (k, i)
                if isinstance(x, dict):
                    yield from _paths(x, prefix + (k, i))


def _dump(v) -> str:
    """A tiny TOML writer (inline tables), enough for fuzzed documents."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return {float("inf"): "inf", float("-inf"): "-inf"}.get(v, "nan" if v != v else repr(v))
    if isinstance(v, str):
        return '"' + "".join(c if c.isalnum() or c in " _-./" else "" for c in v) + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_dump(x) for x in v) + "]"
    return "{" + ", ".join(f'"{_key(k)}" = {_dump(x)}' for k, x in v.items()) + "}"


def _key(k: str) -> str:
    return "".join(c for c in str(k) if c.isalnum() or c == "_") or "k"


def dumps(doc: dict) -> str:
    return "\n".join(f'"{_key(k)}" = {_dump(v)}' for k, v in doc.items())


def _check(text: str) -> None:
    try:
        loads_mission(text, source="fuzz.toml")
    except MissionError as e:
        assert "\n" not in str(e) and str(e).startswith("fuzz.toml: ")


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(base=st.sampled_from(BASES), data=st.data())
def test_mutated_documents(base, data):
    doc = tomllib.loads(base)
    paths = list(_paths(doc))
    for _ in range(data.draw(st.integers(1, 3))):
        path = data.draw(st.sampled_from(paths))
        parent = doc
        try:
            for p in path[:-1]:
                parent = parent[p]
            action = data.draw(st.sampled_from(["replace", "delete", "add"]))
            if action == "delete":
                del parent[path[-1]]
            elif action == "replace":
                parent[path[-1]] = data.draw(scalars)
            elif isinstance(parent, dict):
                parent[data.draw(st.text(min_size=1, max_size=6))] = data.draw(scalars)
        except (KeyError, IndexError, TypeError):
            continue
    _check(dumps(doc))


@settings(max_examples=150, deadline=None)
@given(base=st.sampled_from(BASES), cut=st.floats(0, 1), junk=st.text(max_size=20))
def test_truncated_and_garbled_text(base, cut, junk):
    i = int(cut * len(base))
    _check(base[:i] + junk + base[i:])
