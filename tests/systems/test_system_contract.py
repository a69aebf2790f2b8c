"""Every registered System agrees with its kernel spec, builds its dataclasses and closed loop from its defaults,
and its steering factory returns a Steering of the interface in flightsamp.steering.base."""

from __future__ import annotations

import re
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
    # the steering a plan segment is rebuilt with: the same kind, from the limits the mission's steering records, untruncated
    seg = s.segment_steering_factory(steering.segment_limits)
    assert type(seg) is type(steering) and np.array_equal(seg.segment_limits, steering.segment_limits)
    g = steering.steering_goal(problem.start, problem.goal)
    edge = steering.connect(problem.start, g, max_duration=steering.max_local_duration_s)
    back = seg.rebuild(problem.start, g, edge.cuts, edge.duration)
    assert np.array_equal(seg.sample_edge(back, m.dt_s).samples, steering.sample_edge(edge.trajectory, m.dt_s).samples)


def test_unknown_system_is_a_one_line_error_naming_the_known_ones():
    with pytest.raises(ValueError) as e:
        get_system("hexapod")
    msg = str(e.value)
    assert "\n" not in msg and "hexapod" in msg and all(n in msg for n in SYSTEM_NAMES)


# ---------------------------------------------------------------------- the hooks ClosedLoop calls

#: Per system: how to break a state so that its kernels cannot start from it, and the one-line error expected.
_BROKEN_STATE = {
    "quadrotor": (lambda s, sys_: s.__setitem__((slice(None), sys_.state_layout["quat"]), 0.0), "initial quaternion has zero norm"),
    "diff_drive": (lambda s, sys_: s.__setitem__((slice(None), sys_.state_layout.size), 0.0),
                   "DFL needs a non-zero initial speed state xi_v (the law is singular at 0)"),
}


def _steady_trajectory(s: System, n: int = 21, dt_s: float = 0.05):
    """Desired samples of steady motion over (n - 1) dt_s = 1 s: a hover for a robot that can hold, otherwise a
    straight line at 0.5 m/s along x (the DFL controller is singular at rest); zero acceleration, zero yaw."""
    from flightsamp.trajectory import DesiredTrajectory

    L = s.desired_layout
    v = np.zeros(s.dim)
    if not s.has_hold:
        v[0] = 0.5
    t = dt_s * np.arange(n)
    qd = np.zeros((n, L.size))
    qd[:, L["pos"]] = np.array([0.3, -0.2, 1.0][: s.dim]) + t[:, None] * v
    qd[:, L["vel"]] = v
    return DesiredTrajectory(qd, dt_s, L)


@pytest.mark.parametrize("name", SYSTEM_NAMES)
def test_the_state_on_a_steady_desired_sample_is_an_equilibrium_of_the_closed_loop(name):
    """Started from ``state_from_desired`` of its first sample with p = p_n, the closed loop stays on the states the
    hook gives for every later sample for 1 s (zero tracking error is kept), within 1e-9."""
    s = get_system(name)
    cl = s.closed_loop()
    traj = _steady_trajectory(s)
    q0, xi0 = s.state_from_desired(traj.samples[0], cl.nominal)
    assert q0.shape == (cl.n_q,) and xi0.shape == (cl.n_xi,)
    ic = cl.initial_conditions(traj)
    assert np.array_equal(ic.state, q0) and np.array_equal(ic.controller_state, xi0)
    res = cl.tubes(traj)
    for k in range(len(traj)):
        qk, xik = s.state_from_desired(traj.samples[k], cl.nominal)
        assert np.allclose(res.q_n[k], qk, rtol=0.0, atol=1e-9), (k, res.q_n[k] - qk)
        assert np.allclose(res.xi_n[k], xik, rtol=0.0, atol=1e-9), (k, res.xi_n[k] - xik)


@pytest.mark.parametrize("name", SYSTEM_NAMES)
def test_check_initial_states_refuses_what_the_kernels_cannot_start_from(name):
    s = get_system(name)
    cl = s.closed_loop()
    traj = _steady_trajectory(s, n=5)
    q0, xi0 = s.state_from_desired(traj.samples[0], cl.nominal)
    good = np.concatenate([q0, xi0])[None, :].repeat(3, axis=0)
    s.check_initial_states(good)  # a state on a desired sample is accepted
    breaker, message = _BROKEN_STATE[name]
    bad = good.copy()
    breaker(bad[1:2], s)
    with pytest.raises(ValueError) as e:
        s.check_initial_states(bad)
    assert str(e.value) == message and "\n" not in message
    # the closed loop refuses it through the hook, on its stacked and on its per-trajectory paths
    S0 = np.zeros((3, good.shape[1], cl.n_p))
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        cl.tubes_batch_arrays(np.stack([traj.samples] * 3), bad, S0, traj.dt_s)
    ic = cl.initial_conditions(traj)
    from flightsamp.sensitivity.closed_loop import SensitivityConditions

    broken = SensitivityConditions(bad[1, : cl.n_q], bad[1, cl.n_q:], ic.Pi, ic.Pi_xi, ic.t_s)
    with pytest.raises(ValueError) as e:
        cl.simulate(traj, np.zeros((1, cl.n_p)) + cl.uncertainty.nominal, initial=broken)
    assert str(e.value) == message


@pytest.mark.parametrize("name", SYSTEM_NAMES)
def test_kernel_options_are_keywords_of_the_model(name):
    """Whatever the nominal parameters and uncertain names, the options are (keyword, value) pairs of the spec's rhs."""
    import inspect

    s = get_system(name)
    keywords = set(inspect.signature(s.spec.rhs).parameters) - {"s", "qd", "p", "pn", "k", "M"}
    assert s.kernel_options(s.params_type(), ()) == ()
    for source in s.uncertain_sources:
        options = s.kernel_options(s.params_type(), (source,))
        assert isinstance(options, tuple) and all(len(o) == 2 and o[0] in keywords for o in options), (source, options)
    assert s.goal_tolerance_m > 0.0


def test_an_uncertain_disturbance_switches_on_the_disturbance_terms_of_the_quadrotor_model():
    from flightsamp.dynamics.params import QUADROTOR_DISTURBANCE_NAMES

    s = get_system("quadrotor")
    for n in QUADROTOR_DISTURBANCE_NAMES:
        assert s.kernel_options(s.params_type(), ("m", n)) == (("disturbances", True),)
    assert s.kernel_options(s.params_type(), ("m", "J_x")) == ()
