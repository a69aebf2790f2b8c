"""The README's quick start, as written, in a fresh virtual environment (issue 11).

The README's "Quick start" block is the contract: exactly two commands that work on a fresh machine.
This test copies the working tree (tracked and untracked-but-not-ignored files, as a clean clone
would have them) into a temporary folder without any ``.venv``, then runs:

1. the first command exactly as written (``make demo``: creates the venv, installs, plans, validates,
   flies in the SIL vehicle and writes the rerun recording), and checks every output the README names;
2. the second command exactly as written (``make test``) in the venv that the first created, with
   ``PYTEST_ADDOPTS=--collect-only`` so that it imports and collects the whole suite in the fresh
   environment without running it a second time (CI's ``.ci/run`` runs it in full, also from a fresh
   venv).

Most of its time is pip installing torch and the other dependencies from the local registries, so it is marked
``quickstart``; CI runs it (``make test`` selects every marker). Skip locally with
``-m "not quickstart"``. The compiled-kernel cache (``FLIGHTSAMP_CACHE_DIR``) is inherited and numba's cache files
copied with the sources to keep it inside the time budget: compilation itself is covered by the rest of the suite.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from source_tree import copy_tracked_files

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"


def quick_start_commands(readme_text: str) -> list[str]:
    """The commands of the README's "Quick start" fenced block, without their ``# comments``."""
    section = readme_text.split("## Quick start", 1)[1]
    block = re.search(r"```[^\n]*\n(.*?)```", section, flags=re.S)
    assert block, "README: no fenced block under '## Quick start'"
    commands = [line.split("#", 1)[0].strip() for line in block.group(1).splitlines()]
    return [c for c in commands if c]


def test_readme_quick_start_has_exactly_two_commands():
    commands = quick_start_commands(README.read_text())
    assert commands == ["make demo", "make test"], commands


def _copy_working_tree(dest: Path) -> None:
    copy_tracked_files(ROOT, dest)
    # numba's on-disk cache of the copied sources (index + object files in __pycache__, keyed by the source's mtime and
    # size, which copy2 keeps): like the kernel cache, compilation is covered by the rest of the suite (and a
    # time-limited plan compiles before its clock starts), and recompiling would take most of this test's time
    for cache in ROOT.glob("**/__pycache__/*.nb[ic]"):
        rel = cache.relative_to(ROOT)
        if rel.parts[0] != ".venv" and (dest / rel.parent.parent).is_dir():
            (dest / rel.parent).mkdir(exist_ok=True)
            shutil.copy2(cache, dest / rel)


@pytest.mark.quickstart
@pytest.mark.skipif(shutil.which("make") is None or shutil.which("git") is None or not (ROOT / ".git").exists(),
                    reason="needs make, git and a git checkout")
def test_quick_start_commands_as_written_in_a_fresh_venv(tmp_path):
    tree = tmp_path / "flightsamp"
    _copy_working_tree(tree)
    assert not (tree / ".venv").exists() and (tree / "Makefile").exists()
    demo_cmd, test_cmd = quick_start_commands((tree / "README.md").read_text())
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH", "PYTEST_ADDOPTS",
                                                             "PYTEST_CURRENT_TEST")}
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep)
                                  if not os.environ.get("VIRTUAL_ENV") or not p.startswith(os.environ["VIRTUAL_ENV"]))
    # pip's `--no-compile` as configuration (PIP_COMPILE=0; the commands stay as written): no bytecode for the
    # thousands of modules of torch and the other dependencies that neither the demo nor the collection imports
    # (those imported are compiled on import); what is installed, and how it resolves, is the same
    env["PIP_COMPILE"] = "0"

    demo = subprocess.run(demo_cmd, shell=True, cwd=tree, env=env, capture_output=True, text=True, timeout=600)
    noise = ("WARNING: Location", "BuildBackendWarning")
    tail = demo.stdout[-2500:] + "\n".join(l for l in demo.stderr.splitlines() if not l.startswith(noise))[-1500:]
    assert demo.returncode == 0, tail
    python = tree / ".venv" / "bin" / "python"
    assert python.exists(), "make demo did not create .venv"
    # the venv's flightsamp is this copy, not the checkout that runs the test
    where = subprocess.run([str(python), "-c", "import flightsamp; print(flightsamp.__file__)"], capture_output=True,
                           text=True, cwd="/", env=env, check=True).stdout.strip()
    assert Path(where).resolve().is_relative_to(tree.resolve()), where

    out = tree / "out" / "demo"
    report = json.loads((out / "validation.json").read_text())
    assert report["rollouts"] >= 100 and report["success_rate"] >= 0.9, report
    for name in ("window_plan.json", "validation.png", "flight.mcap", "window.rrd"):
        path = out / name
        assert path.stat().st_size > 0, name
        assert str(Path("out/demo") / name) in demo.stdout, f"the demo does not print where {name} is"
    assert "flightsamp demo finished" in demo.stdout
    plan = json.loads((out / "window_plan.json").read_text())
    assert plan["mission"]["name"] == "window" and plan["planner"], plan["mission"]
    # the README's demo numbers (recorded by `make docs`) hold for this fresh run, within their bands
    (out / "console.txt").write_text(demo.stdout)
    check = subprocess.run([str(python), "tools/docs/readme_numbers.py", "--check-only", str(out)], cwd=tree, env=env,
                           capture_output=True, text=True, timeout=120)
    assert check.returncode == 0, check.stderr[-2000:]

    env_collect = dict(env, PYTEST_ADDOPTS="--collect-only")
    tests = subprocess.run(test_cmd, shell=True, cwd=tree, env=env_collect, capture_output=True, text=True,
                           timeout=600)
    assert tests.returncode == 0, (tests.stdout + tests.stderr)[-3000:]
    collected = re.search(r"(\d+) tests? collected", tests.stdout)
    assert collected and int(collected.group(1)) > 300, tests.stdout[-1000:]
    assert "error" not in tests.stdout.splitlines()[-1].lower(), tests.stdout[-1000:]
