"""The README tells the truth: its Python snippet runs, its command table matches the parser and every command in it
is run by a test, its demo numbers are those ``make docs`` recorded (tools/docs/readme_numbers.py), and the
commands behave as documented (``tubes --integrator``, ``plan -o``)."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from flightsamp.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
sys.path.insert(0, str(ROOT / "tools" / "docs"))
import readme_numbers  # noqa: E402


def _section(text: str, title: str) -> str:
    start = text.index(title)
    nxt = re.search(r"^## ", text[start + len(title):], flags=re.M)
    return text[start: start + len(title) + (nxt.start() if nxt else len(text))]


# ----------------------------------------------------------------------------------------------- the snippet
def python_snippet() -> str:
    block = re.search(r"```python\n(.*?)```", _section(README.read_text(), "## Using the engine from Python"), flags=re.S)
    assert block, "README: no ```python block under 'Using the engine from Python'"
    return block.group(1)


def test_the_python_snippet_runs_and_means_what_it_says():
    ns: dict = {}
    exec(compile(python_snippet(), "README.md:python", "exec"), ns)
    traj, res, nxt, batch, sim, P = (ns[k] for k in ("traj", "res", "nxt", "batch", "sim", "P"))
    pos = res.state_layout["pos"]
    assert np.all(np.isfinite(res.r_q)) and res.r_q[-1, pos].min() > 0
    # chained from S_F: the next segment's tube starts where the first one ended (one sample on), not from zero
    assert np.allclose(nxt.r_q[0, pos], res.r_q[-1, pos], rtol=0.05)
    assert len(batch.r_q) == 512 and np.allclose(batch.r_q[0][: len(traj)], res.r_q)
    # the rollouts with parameters drawn in the δp ellipsoid stay within the first-order tube (5 % for the linearisation)
    dev = np.abs(sim.q[..., pos] - res.q_n[:, pos])
    assert P.shape == (sim.q.shape[0], ns["cl"].n_p) and (dev <= 1.05 * res.r_q[:, pos] + 1e-9).mean() > 0.99
    assert ns["accurate"].integrator == "rk4"


# --------------------------------------------------------------------------------------------- the commands
def command_table() -> list[str]:
    """The code spans of the first column of the README's command table, ``flightsamp `` removed, pipes unescaped."""
    table = _section(README.read_text(), "## Commands").split("\n\n")[1]
    spans = []
    for row in table.splitlines()[2:]:
        first = row.split(" | ")[0]
        spans += [s.replace("\\|", "|").removeprefix("flightsamp ").strip() for s in re.findall(r"`([^`]+)`", first)]
    return spans


def _subparsers(parser) -> dict:
    for a in parser._actions:
        if a.__class__.__name__ == "_SubParsersAction":
            return a.choices
    return {}


def documented_commands() -> list[tuple[tuple[str, ...], str]]:
    """((command words), the span's rest) for every command the table documents."""
    top = _subparsers(build_parser())
    out = []
    for span in command_table():
        words = span.split()
        name = words[0]
        assert name in top, f"README documents `flightsamp {name}`, which does not exist"
        sub = _subparsers(top[name])
        if sub:
            for s in words[1].split("|"):
                assert s in sub, f"README documents `flightsamp {name} {s}`, which does not exist"
                out.append(((name, s), " ".join(words[2:])))
        else:
            out.append(((name,), " ".join(words[1:])))
    return out


def _parser_of(words):
    p = build_parser()
    for w in words:
        p = _subparsers(p)[w]
    return p


def test_the_command_table_matches_the_parser():
    """Every option the table shows exists, and every literal value it lists for one is accepted."""
    problems = []
    for words, rest in documented_commands():
        opts = {s: a for a in _parser_of(words)._actions for s in a.option_strings}
        for opt, value in re.findall(r"(--?[a-zA-Z][\w-]*)(?:[ =]([^\s\[\]]+))?", rest):
            if opt not in opts:
                problems.append(f"{' '.join(words)} {opt}: no such option")
                continue
            action = opts[opt]
            for v in (value or "").split("|"):
                if not re.fullmatch(r"[a-z][a-z0-9_]*", v):   # a metavar (N, PLAN.json, SCALE) or nothing
                    continue
                if action.choices is not None:
                    ok = v in action.choices
                else:
                    try:
                        action.type(v) if action.type else None
                        ok = action.type is not None
                    except Exception:
                        ok = False
                if not ok:
                    problems.append(f"{' '.join(words)} {opt} {v}: not accepted")
    assert not problems, "\n".join(problems)


def _invoked_in_tests(words: tuple[str, ...]) -> bool:
    # an argv list or tuple, or the arguments of a helper: main(["plan", …]), ("replay", LOG, …), run("log", "info", …)
    pattern = re.compile(r"[\[(]\s*" + r",\s*".join(f'"{re.escape(w)}"' for w in words) + r"\s*[,\])]")
    for path in (ROOT / "tests").rglob("*.py"):
        if path.name != Path(__file__).name and pattern.search(path.read_text(errors="replace")):
            return True
    return False


def test_every_documented_command_is_run_by_a_test_and_has_help(capsys):
    missing = []
    for words, _ in documented_commands():
        if not _invoked_in_tests(words):
            missing.append(" ".join(words))
        assert main([*words, "--help"]) == 0, words
        assert "usage: flightsamp " + " ".join(words) in capsys.readouterr().out
    assert not missing, f"commands in the README's table that no test runs: {missing}"


def test_the_table_lists_every_command():
    documented = {w[0] for w, _ in documented_commands()}
    assert set(_subparsers(build_parser())) <= documented


# ------------------------------------------------------------------------------------- documented behaviours
@pytest.mark.parametrize("integrator", ["rk2", "rk3"])
def test_tubes_integrators_as_documented(integrator, tmp_path):
    """``tubes --integrator rk2|rk3`` (README): the continuous-time tubes, close to RK4's (README: RK3 within 0.14 %,
    RK2 1.3 % of the converged tubes on the example), unlike the thesis's Euler tubes (≈ 21 % off)."""
    radii = {}
    for scheme in (integrator, "rk4", "euler"):
        out = tmp_path / f"{scheme}.json"
        assert main(["tubes", "--integrator", scheme, "--samples", "60", "--json", str(out)]) == 0
        s = json.loads(out.read_text())
        assert s["integrator"] == scheme
        radii[scheme] = np.array(list(s["max_position_radius_m"].values()))
    rel = np.abs(radii[integrator] / radii["rk4"] - 1)
    assert rel.max() < 0.03 < np.abs(radii["euler"] / radii["rk4"] - 1).max()


def test_plan_without_output_is_refused_before_planning(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    stats = tmp_path / "stats.json"
    assert main(["plan", str(ROOT / "missions/free_space.toml"), "--planner", "rrt", "--stats", str(stats)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "-o PLAN.json" in err and "--dry-run" in err
    assert not stats.exists() and list(tmp_path.iterdir()) == []   # refused before any work: nothing planned


def test_plan_dry_run_plans_and_writes_nothing(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["plan", str(ROOT / "missions/free_space.toml"), "--planner", "sarrt", "--seed", "2", "--max-iterations", "400",
                 "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "sarrt (seed 2)" in out and "duration" in out and list(tmp_path.iterdir()) == []
    assert main(["plan", str(ROOT / "missions/free_space.toml"), "--dry-run", "-o", str(tmp_path / "p.json")]) == 2


# ------------------------------------------------------------------------------------------ the demo numbers
def test_the_readme_shows_the_numbers_make_docs_recorded():
    recorded = json.loads(readme_numbers.NUMBERS.read_text())["numbers"]
    text = README.read_text()
    spans = readme_numbers.SPAN.findall(text)
    assert len(spans) >= 10
    for key, shown in spans:
        assert key in recorded, f"README span {key!r} is not in docs/readme_numbers.json"
        assert shown == recorded[key]["text"], f"README shows {key} = {shown!r}, make docs recorded {recorded[key]['text']!r}"
    assert readme_numbers.rewrite_readme(text, recorded) == text
    assert readme_numbers.PICTURE.stat().st_size > 10_000


def test_the_recorded_numbers_lie_in_their_own_bands():
    """The record is consistent: every banded number satisfies its band (a plan that leaves its tubes, a failed
    rollout or a flight past its tracking limit cannot be recorded as the README's)."""
    recorded = json.loads(readme_numbers.NUMBERS.read_text())["numbers"]
    assert readme_numbers.check(recorded, recorded) == []
    for key in ("plan_duration_s", "success_pct", "inside_pct", "worst_ratio", "flight_s", "rollouts", "euler_inside_pct", "rk4_inside_pct"):
        assert recorded[key].get("band"), key
    # the flight lasts the plan plus its take-off leg and landing
    assert recorded["flight_s"]["value"] > recorded["plan_duration_s"]["value"]


def test_the_band_check_catches_a_drift():
    recorded = json.loads(readme_numbers.NUMBERS.read_text())["numbers"]
    drifted = json.loads(json.dumps(recorded))
    drifted["plan_duration_s"]["value"] *= 1.2
    drifted["success_pct"]["value"] = 80.0
    problems = readme_numbers.check(recorded, drifted)
    assert any(p.startswith("plan_duration_s") for p in problems) and any(p.startswith("success_pct") for p in problems)
