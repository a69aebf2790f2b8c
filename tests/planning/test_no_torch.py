"""Planning never imports torch: learned-tube inference is NumPy (issue 21)."""

import subprocess
import sys

_IMPORT_ALL = """
import importlib, pkgutil, sys
{block}
import flightsamp.planning as P
names = ["flightsamp.planning"] + [f"flightsamp.planning.{{m.name}}" for m in pkgutil.iter_modules(P.__path__)]
for n in names:
    importlib.import_module(n)
import flightsamp.sensitivity.tube_backends
assert "flightsamp.planning.deep" in sys.modules and "flightsamp.planning.edges" in sys.modules
{after}
print(len(names))
"""


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)


def test_every_planning_module_imports_with_torch_blocked():
    # sys.modules["torch"] = None makes every "import torch" raise ImportError; the shipped model loads and predicts
    after = """
import numpy as np
from flightsamp.systems.quadrotor import quadrotor_lee
from flightsamp.sensitivity.tube_backends import DeepConditions, LearnedTubes
from flightsamp.layout import QUADROTOR_DESIRED
from flightsamp.trajectory import DesiredTrajectory
cl = quadrotor_lee(integrator="euler")
be = LearnedTubes(cl, 0.05)
t = be.predict(DesiredTrajectory(np.zeros((20, QUADROTOR_DESIRED.size)), 0.05), DeepConditions(be.model.initial_state(), np.zeros(13)))
assert t.r_pos.shape == (20, 3) and np.all(np.isfinite(t.r_pos))
"""
    r = _run(_IMPORT_ALL.format(block='sys.modules["torch"] = None', after=after))
    assert r.returncode == 0, r.stderr[-2000:]
    assert int(r.stdout.split()[-1]) > 10


def test_importing_planning_leaves_torch_out():
    r = _run(_IMPORT_ALL.format(block="", after='assert "torch" not in sys.modules, "planning imported torch"'))
    assert r.returncode == 0, r.stderr[-2000:]
