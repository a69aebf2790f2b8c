"""A wheel of the project, installed into a fresh virtual environment without torch, is self-contained (issue 20).

The test copies the working tree as a clean clone would have it (tracked and untracked-but-not-ignored files),
builds a wheel from it with setuptools' PEP 517 backend (``build_wheel``, what ``pip wheel`` and ``python -m build``
call; run in this interpreter, no build isolation), creates a venv that does not see this one's site-packages, and
``pip install``s the wheel there: its dependencies resolve from pip's configured indexes (the local registries),
and torch, now the ``flightsamp[learn]`` extra, must not come with them. Then, from an empty folder (so that
nothing of the source tree can be imported):

- flightsamp is imported from the venv, torch is not installed there, and importing the planners (DeepSARRT
  included) and the learned backend works;
- ``flightsamp demo --no-fly`` (few rollouts) finds the window mission in the package data, plans, validates and
  writes its review;
- ``plan --planner deep_sarrt`` on a packaged mission loads the shipped ``.npz`` model and plans, without torch in
  ``sys.modules`` afterwards;
- ``train`` exits 2 with one line naming the extra, ``bench`` exits 2 saying it needs a source checkout.

Its time is the pip install from the local registries (without bytecode compilation) and numba compiling the
installed package's functions (a fresh install has no numba cache), so it is marked ``wheel``; CI runs it (``make test``
selects every marker). Skip locally with ``-m "not wheel"``. The generated-kernel cache (``FLIGHTSAMP_CACHE_DIR``)
is inherited: it is keyed by the generated code, not by where flightsamp is installed.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from source_tree import copy_tracked_files

ROOT = Path(__file__).resolve().parents[2]


def _copy_clean_tree(dest: Path) -> None:
    copy_tracked_files(ROOT, dest)


def _env() -> dict:
    """This environment without the running venv (no VIRTUAL_ENV, its bin/ off PATH, no PYTHONPATH)."""
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH", "PYTEST_ADDOPTS", "PYTEST_CURRENT_TEST")}
    venv = os.environ.get("VIRTUAL_ENV") or sys.prefix
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep) if not p.startswith(venv))
    return env


@pytest.mark.wheel
@pytest.mark.skipif(shutil.which("git") is None or not (ROOT / ".git").exists(), reason="needs git and a git checkout")
def test_wheel_in_a_fresh_venv_without_torch_plans_from_its_package_data(tmp_path):
    tree, dist, venv, work = tmp_path / "src", tmp_path / "dist", tmp_path / "venv", tmp_path / "work"
    _copy_clean_tree(tree)
    env = _env()
    r = subprocess.run([sys.executable, "-c", f"from setuptools import build_meta as b; print(b.build_wheel({str(dist)!r}))"],
                       cwd=tree, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    wheel = dist / r.stdout.split()[-1]
    names = set(zipfile.ZipFile(wheel).namelist())
    missions = sorted(p.name for p in (ROOT / "missions").glob("*.toml"))
    assert missions and all(f"flightsamp/missions/{m}" in names for m in missions), sorted(names)[:20]
    assert {"flightsamp/learning/models/gru_quadrotor_ch6.npz", "flightsamp/learning/models/gru_diff_drive.npz"} <= names
    assert not any(n.endswith(".pt") for n in names) and not any(n.startswith(("tests/", "tools/")) for n in names)
    # the simulator is the subpackage flightsamp.sim (the sim/ folder), no top-level ``sim`` module
    assert "flightsamp/sim/simulator.py" in names and "flightsamp/sim/sitl/vehicle.py" in names, sorted(names)[:20]
    assert not any(n.startswith("sim/") for n in names), sorted(n for n in names if n.startswith("sim/"))[:5]
    top_level = next(n for n in names if n.endswith(".dist-info/top_level.txt"))
    assert zipfile.ZipFile(wheel).read(top_level).decode().split() == ["flightsamp"]
    metadata = zipfile.ZipFile(wheel).read(f"{wheel.name.split('-')[0]}-{wheel.name.split('-')[1]}.dist-info/METADATA").decode()
    torch_reqs = [line for line in metadata.splitlines() if line.startswith("Requires-Dist: torch")]
    assert torch_reqs and all('extra == "learn"' in line for line in torch_reqs), torch_reqs

    subprocess.run([sys.executable, "-m", "venv", str(venv)], env=env, check=True, timeout=300)
    python, flightsamp = venv / "bin" / "python", venv / "bin" / "flightsamp"
    # --no-compile: no bytecode for the hundreds of dependency modules nothing here imports (the ones imported are
    # compiled on import); what is installed, and how it resolves, is the same
    pip = subprocess.run([str(python), "-m", "pip", "install", "--quiet", "--no-compile", str(wheel)], env=env, capture_output=True,
                         text=True, timeout=1200)
    assert pip.returncode == 0, (pip.stdout + pip.stderr)[-3000:]
    work.mkdir()

    def run(*argv, timeout=600):
        return subprocess.run([str(a) for a in argv], cwd=work, env=env, capture_output=True, text=True, timeout=timeout)

    probe = run(python, "-c", "import importlib.util, json, sys; import flightsamp, flightsamp.planning.deep, flightsamp.learning.backend; "
                "from flightsamp.bundled import missions_dir; print(json.dumps({'flightsamp': flightsamp.__file__, "
                "'missions': str(missions_dir()), 'torch_installed': importlib.util.find_spec('torch') is not None, "
                "'torch_imported': 'torch' in sys.modules}))")
    assert probe.returncode == 0, probe.stderr[-2000:]
    info = json.loads(probe.stdout.strip().splitlines()[-1])
    site = Path(info["flightsamp"]).resolve()
    assert site.is_relative_to(venv.resolve()) and not info["torch_installed"] and not info["torch_imported"], info
    assert Path(info["missions"]).resolve() == site.parent / "missions", info

    demo = run(flightsamp, "demo", "--no-fly", "--rollouts", "4", "--out", work / "demo")
    assert demo.returncode == 0, demo.stdout[-2000:] + demo.stderr[-2000:]
    plan = json.loads((work / "demo" / "window_plan.json").read_text())
    assert plan["mission"]["name"] == "window" and (work / "demo" / "window.rrd").stat().st_size > 0

    deep = run(python, "-c", "import sys; from flightsamp.bundled import bundled_mission; from flightsamp.cli import main; "
               "rc = main(['plan', str(bundled_mission('free_space')), '--planner', 'deep_sarrt', '--max-iterations', '300', "
               "'--seed', '0', '-o', 'deep.json', '-q']); print('rc', rc, 'torch' in sys.modules)")
    assert deep.returncode == 0 and deep.stdout.split()[-3:] == ["rc", "0", "False"], deep.stdout[-1000:] + deep.stderr[-2000:]
    assert json.loads((work / "deep.json").read_text())["planner"]["name"] == "deep_sarrt"

    train = run(flightsamp, "train", work, "-o", work / "m.pt")
    expected = 'flightsamp train: training needs torch, which is not installed: pip install "flightsamp[learn]"'
    assert train.returncode == 2 and train.stderr.strip() == expected, train.stderr
    bench = run(flightsamp, "bench")
    assert bench.returncode == 2 and "source checkout" in bench.stderr and len(bench.stderr.strip().splitlines()) == 1, bench.stderr


# ----------------------------------------------------------------------------------------------- fast checks (unmarked)
def test_bundled_missions_come_from_package_data_when_installed_else_from_the_checkout(tmp_path, monkeypatch):
    from flightsamp import bundled
    from flightsamp.cli import demo
    from flightsamp.logs.genom import guess_mission

    assert bundled.missions_dir() == ROOT / "missions" and demo.DEFAULT_MISSION == ROOT / "missions" / "window.toml"
    assert bundled.bundled_mission("window") == ROOT / "missions" / "window.toml"
    assert guess_mission("Traj_3_window") == str(ROOT / "missions" / "window.toml")
    with pytest.raises(FileNotFoundError, match="no bundled mission 'nowhere'.*available: corridor"):
        bundled.bundled_mission("nowhere")
    # a wheel's layout: the missions are package data beside the package's modules
    pkg = tmp_path / "site-packages" / "flightsamp"
    (pkg / "missions").mkdir(parents=True)
    (pkg / "missions" / "window.toml").write_text("# packaged\n")
    monkeypatch.setattr(bundled.resources, "files", lambda name: pkg if name == "flightsamp" else None)
    assert bundled.missions_dir() == pkg / "missions" and bundled.bundled_mission("window").read_text() == "# packaged\n"


def test_bench_outside_a_source_checkout_says_it_needs_one(tmp_path, monkeypatch, capsys):
    from flightsamp import cli
    from flightsamp.cli import bench

    assert bench.in_source_checkout() and "feasibility" in bench.available()
    monkeypatch.setattr(bench, "SOURCE_ROOT", tmp_path)  # site-packages: neither pyproject.toml nor tools/bench
    monkeypatch.setattr(bench, "BENCH_DIR", tmp_path / "tools" / "bench")
    assert not bench.in_source_checkout() and bench.available() == []
    assert cli.main(["bench", "-o", str(tmp_path / "r.md")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "source checkout (tools/bench/)" in err[0] and "pip install -e ." in err[0], err
    assert not (tmp_path / "r.md").exists()
