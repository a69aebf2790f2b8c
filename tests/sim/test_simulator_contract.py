"""The simulator contract over every registered system (:data:`flightsamp.systems.registry.SYSTEMS`, each with its
simulator ``System.simulator_ref``: :class:`flightsamp.sim.simulator.Simulator`, :class:`flightsamp.sim.diff_drive.DiffDriveSimulator`):
arrays shaped by the System's layouts, a nominal rollout (p = p_n, no noise) that stays inside the core engine's tubes
around its nominal closed loop and so tracks the desired trajectory, and the same seed giving the same rollouts."""

from __future__ import annotations

import numpy as np
import pytest
from flightsamp.sim.monte_carlo import simulator_class
from flightsamp.sim.simulator import MocapModel, SimConfig

from flightsamp.examples import diff_drive_slalom, quadrotor_figure_eight
from flightsamp.systems.registry import SYSTEMS

#: A desired trajectory per system, 100 samples (5 s at 20 Hz): a new system needs one here.
EXAMPLES = {"quadrotor": quadrotor_figure_eight, "diff_drive": diff_drive_slalom}
#: The simulator (RK4 500 Hz, controller on a 500 Hz zero-order hold) against the converged continuous closed loop
#: the tubes are computed on (core RK4, 25 sub-steps): the hold's error, in the state's units (m, rad, m/s …).
HOLD_TOLERANCE = 1e-3
#: How far a nominal rollout's position may stray from the desired one (m): measured 0.029 m on the quadrotor's figure
#: eight, 0.0003 m on the diff drive's slalom. The tube check alone bounds the rollout by the nominal closed loop, which
#: a controller that does not track would move along with it.
TRACKING_M = 0.05


def test_every_registered_system_has_an_example_trajectory():
    assert set(EXAMPLES) == set(SYSTEMS)


@pytest.fixture(scope="module", params=sorted(SYSTEMS))
def case(request):
    system = SYSTEMS[request.param]
    cl = system.closed_loop(integrator="rk4", substeps=25)
    traj = EXAMPLES[system.name](100)
    sim = simulator_class(system.name)(cl.nominal, cl.gains, SimConfig())
    return system, cl, traj, sim


def test_arrays_follow_the_systems_layouts(case):
    system, cl, traj, sim = case
    P = cl.uncertainty.sample_ellipsoid(np.random.default_rng(0), 3)
    res = sim.run(traj, sim.bodies_from_draws(cl.uncertainty.names, P))
    B, T = 3, len(res.time_s)
    assert res.q.shape == (B, T, system.state_layout.size)
    assert res.u.shape == (B, T, system.input_layout.size)
    assert res.q_samples.shape == (B, len(traj), system.state_layout.size)
    if system.controller_layout is None:
        assert res.xi is None
    else:
        assert res.xi.shape == (B, T, system.controller_layout.size)
    assert np.all(np.diff(res.time_s) > 0) and res.time_s[0] == pytest.approx(traj.t0_s)
    assert res.n_saturated.shape == res.diverged.shape == (B,) and not res.diverged.any()
    assert np.all(np.isfinite(res.q)) and np.all(np.isfinite(res.u))


def test_a_nominal_rollout_stays_in_its_tube_and_tracks_the_desired_trajectory(case):
    system, cl, traj, sim = case
    tubes = cl.tubes(traj)
    res = sim.run(traj, sim.bodies_from_params([cl.nominal]))
    q = res.q_samples[0]
    assert q.shape == tubes.q_n.shape
    assert np.all(np.abs(q - tubes.q_n) <= tubes.r_q + HOLD_TOLERANCE), np.abs(q - tubes.q_n).max(axis=0)
    pos = system.state_layout["pos"]
    err = np.linalg.norm(q[:, pos] - traj["pos"], axis=1)
    allowed = np.linalg.norm(tubes.q_n[:, pos] - traj["pos"], axis=1) + np.linalg.norm(tubes.r_q[:, pos], axis=1)
    assert np.all(err <= allowed + HOLD_TOLERANCE), (err - allowed).max()
    assert err.max() < TRACKING_M, err.max()


def test_the_same_seed_gives_the_same_rollouts(case):
    _, cl, traj, sim = case
    noisy = type(sim)(cl.nominal, cl.gains, SimConfig(mocap=MocapModel(pos_sigma_m=0.002, att_sigma_rad=0.002)))
    P = cl.uncertainty.sample_ellipsoid(np.random.default_rng(1), 2)
    bodies = noisy.bodies_from_draws(cl.uncertainty.names, P)
    a = noisy.run(traj, bodies, rng=np.random.default_rng(5))
    b = noisy.run(traj, bodies, rng=np.random.default_rng(5))
    c = noisy.run(traj, bodies, rng=np.random.default_rng(6))
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.u, b.u)
    assert np.abs(a.q - c.q).max() > 1e-6
