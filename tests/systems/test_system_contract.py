"""Every registered System agrees with its kernel spec, builds its dataclasses and closed loop from its defaults,
and its steering factory returns a Steering of the interface in flightsamp.steering.base."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from flightsamp.steering.base import LocalTrajectory, Steering
from flightsamp.systems import SYSTEM_NAMES, SYSTEMS, System, get_system
from flightsamp.worlds.mission import load_mission

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


def _mission_of(system: System):
    for p in sorted(MISSIONS.glob("*.toml")):
        if f'system = "{system.name}"' in p.read_text():
            return load_mission(p, check_collisions=False)
    pytest.fail(f"no shipped mission of system {system.name}")


@pytest.mark.parametrize("name", SYSTEM_NAMES)
def test_layouts_agree_with_the_kernel_spec(name):
    s = get_system(name)
    assert s.name == name and SYSTEMS[name] is s
    spec = s.spec
    n_xi = 0 if s.controller_layout is None else s.controller_layout.size
    cl = s.closed_loop()
    assert cl.system is s
    assert cl.n_q == s.state_layout.size and cl.n_xi == n_xi
    assert len(s.input_names) == s.input_layout.size
    assert set(spec.param_fields) <= {f.name for f in fields(s.params_type)}
    # initial offsets index the state (adds) or the three body axes (rotations)
    for kind, index in s.initial_offsets.values():
        assert (kind == "add" and 0 <= index < s.state_layout.size) or (kind == "rot" and index in (0, 1, 2))
    # every uncertain source is a model parameter or an initial offset
    for n in s.uncertain_sources:
        assert n in spec.param_fields or n in s.initial_offsets, n
    assert s.dim in (2, 3) and s.planar == (s.dim == 2)
    assert s.desired_layout["pos"].stop - s.desired_layout["pos"].start == s.dim


@pytest.mark.parametrize("name", SYSTEM_NAMES)
def test_defaults_build_the_dataclasses(name):
    s = get_system(name)
    params = s.params_type()
    gains = s.gains_from_arrays({k: np.atleast_1d(np.asarray(v, dtype=float)) for k, v in s.default_gains.items()})
    assert isinstance(gains, s.gains_type)
    for k, v in s.default_gains.items():
        assert getattr(gains, k) == v
    for make in (s.default_uncertainty, *s.uncertainty_presets.values()):
        unc = make(params)
        assert set(unc.names) <= set(s.uncertain_sources)
        assert np.all(np.asarray(unc.delta) >= 0)
    lo, hi = s.default_input_limits
    assert hi > lo and (lo >= 0 or not s.nonnegative_inputs)


@pytest.mark.parametrize("name", SYSTEM_NAMES)
def test_steering_factory_and_mission_hooks(name):
    s = get_system(name)
    m = _mission_of(s)
    assert m.system_info is s and m.steering.kind == s.steering_kind
    steering = s.steering_factory(m)
    assert isinstance(steering, Steering)
    from flightsamp.planning.base import Problem

    with Problem.from_mission(m) as problem:
        traj = steering.steer(problem.start, problem.goal)
    assert isinstance(traj, LocalTrajectory) and traj.duration > 0
    assert steering.distance(problem.start, problem.goal) > 0
    assert traj.sample(m.dt_s).layout is s.desired_layout
    pos, quat = s.pose_of_desired(m.start.q_d, m.start.heading_rad, m.params)
    assert pos.shape == (3,) and np.isclose(np.linalg.norm(quat), 1.0)
    assert np.allclose(pos[: s.dim], m.start.q_d[s.desired_layout["pos"]])


def test_unknown_system_is_a_one_line_error_naming_the_known_ones():
    with pytest.raises(ValueError) as e:
        get_system("hexapod")
    msg = str(e.value)
    assert "\n" not in msg and "hexapod" in msg and all(n in msg for n in SYSTEM_NAMES)
