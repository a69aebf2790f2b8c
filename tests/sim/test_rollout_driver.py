"""The simulators' one RK4/ZOH rollout driver (flightsamp.sim.rollout_driver): every simulator's generated module carries it
and defines the hooks it calls."""

import ast

import pytest
from flightsamp.sim import diff_drive, kernels, rollout_driver

HOOKS = {"plant", "controller", "desired_at", "measure", "start", "post_step", "finish", "ext_at"}
CONSTANTS = {"NX", "NXI", "NU", "ND", "NAUX", "FASTMATH"}


@pytest.mark.parametrize("generator", [kernels.generate_source, diff_drive.generate_source], ids=["quadrotor", "diff_drive"])
def test_each_simulator_uses_the_one_driver_and_defines_its_hooks(generator):
    src = generator()
    assert src.endswith(rollout_driver.DRIVER) and src.count("def rollout(") == 1
    tree = ast.parse(src)
    defined = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assigned = {t.id for n in tree.body if isinstance(n, ast.Assign) for t in n.targets if isinstance(t, ast.Name)}
    assert HOOKS <= defined and CONSTANTS <= assigned
    assert kernels.INFO_FIELDS == diff_drive.INFO_FIELDS == rollout_driver.INFO_FIELDS
