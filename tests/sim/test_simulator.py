"""The SIL simulator against the core engine, and its input, motor and mocap models."""

import numpy as np
import pytest
from flightsamp.sim import rigid_body
from flightsamp.sim.simulator import MocapModel, SimConfig, Simulator

from flightsamp.dynamics import quadrotor
from flightsamp.dynamics.params import QuadrotorParams
from flightsamp.examples import quadrotor_figure_eight
from flightsamp.systems.quadrotor import quadrotor_lee

#: Same integrator and step as the core engine: equal to rounding (fast-math reassociation).
EXACT_ATOL = 1e-9
#: RK4 at 500 Hz with a 500 Hz zero-order-hold controller vs the core engine's Euler at 20 Hz (the thesis's
#: scheme), position, on the 5 s figure of eight: 3.7 cm, the Euler discretisation error.
RK4_VS_EULER_POS_M = 0.05
#: The same against the converged continuous-time closed loop (core RK4, 25 sub-steps): 0.085 mm on the figure of eight,
#: the zero-order hold of the controller.
RK4_ZOH_VS_CONTINUOUS_POS_M = 5e-4


@pytest.fixture(scope="module")
def setup():
    cl = quadrotor_lee(integrator="euler")  # the engine's one-step-per-sample Euler: what the simulator reproduces at 20 Hz
    traj = quadrotor_figure_eight(100)
    P = cl.uncertainty.sample_ellipsoid(np.random.default_rng(3), 4)
    P[0] = cl.uncertainty.nominal  # p = p_n
    return cl, traj, P


def _sim(cl, **cfg):
    return Simulator(cl.nominal, cl.gains, SimConfig(**cfg))


def test_full_inertia_body_is_the_planning_model_with_zero_products():
    rng = np.random.default_rng(0)
    p = QuadrotorParams(m=1.2, x_cx=0.02, x_cy=-0.03, x_cz=0.01, J_x=0.016, J_y=0.014, J_z=0.008)
    b = rigid_body.body_vector(p)
    for _ in range(20):
        q = rng.normal(size=13)
        u = rng.uniform(0, 9000, 4)
        np.testing.assert_allclose(rigid_body.dynamics(q, u, b), quadrotor.dynamics(q, u, p), rtol=1e-12, atol=1e-12)


def test_external_disturbances_are_the_planning_model_s():
    rng = np.random.default_rng(1)
    p = QuadrotorParams(m=1.2, x_cx=0.02, x_cy=-0.03, x_cz=0.01, f_ext_x=0.3, f_ext_y=-0.2, f_ext_z=0.5, tau_ext_x=0.01,
                        tau_ext_y=-0.02, tau_ext_z=0.005, c_drag=0.4)
    b = rigid_body.body_vector(p)
    for _ in range(20):
        q = rng.normal(size=13)
        u = rng.uniform(0, 9000, 4)
        np.testing.assert_allclose(rigid_body.dynamics(q, u, b), quadrotor.dynamics(q, u, p, disturbances=True), rtol=1e-12, atol=1e-12)


def test_drawn_disturbances_and_initial_offsets_fly_as_in_the_core_engine():
    """A calibrated-style uncertainty (mass, a constant wind force, drag, initial position and yaw offsets): the
    simulator at the engine's scheme equals ClosedLoop.simulate, which draws the same sources."""
    from flightsamp.dynamics.params import UncertainParameters

    unc = UncertainParameters.relative(QuadrotorParams(), ("m", "f_ext_x", "c_drag", "x0", "yaw0"),
                                       (0.07, ("abs", 0.4), ("abs", 0.2), ("abs", 0.05), ("abs", 0.05)))
    cl = quadrotor_lee(uncertainty=unc, integrator="euler")
    traj = quadrotor_figure_eight(60)
    P = unc.sample_box(np.random.default_rng(4), 3)
    P[:, 2] = np.abs(P[:, 2])  # drag ≥ 0
    ref = cl.simulate(traj, P)
    sim = _sim(cl, rate_hz=20, integrator="euler", controller_rate_hz=20, clip_inputs=False, record_rate_hz=None)
    res = sim.run(traj, sim.bodies_from_draws(unc.names, P), x0=sim.initial_states(traj, unc.names, P))
    np.testing.assert_allclose(res.q_samples, ref.q, atol=EXACT_ATOL, rtol=0)
    free = sim.run(traj, sim.bodies_from_params([cl.nominal] * 3))
    assert np.abs(free.q_samples[:, -1, 0:3] - res.q_samples[:, -1, 0:3]).max() > 1e-3  # the sources do act


@pytest.mark.parametrize("scheme", ["euler", "rk4"])
def test_same_integrator_and_step_as_the_core_engine(setup, scheme):
    cl, traj, P = setup
    if scheme == "euler":  # one Euler step per sample, controller once per step = the engine's Euler
        ref = cl.simulate(traj, P)
        sim = _sim(cl, rate_hz=20, integrator="euler", controller_rate_hz=20, clip_inputs=False, record_rate_hz=None)
    else:  # RK4 with 25 sub-steps and feedback at every stage = the engine's rk4
        ref = cl.with_options(integrator="rk4", substeps=25).simulate(traj, P)
        sim = _sim(cl, rate_hz=500, controller_rate_hz=None, clip_inputs=False, record_rate_hz=None)
    res = sim.run(traj, sim.bodies_from_draws(cl.uncertainty.names, P))
    np.testing.assert_allclose(res.q_samples, ref.q, atol=EXACT_ATOL, rtol=0)
    np.testing.assert_allclose(res.q[:, -1], ref.q_final, atol=EXACT_ATOL, rtol=0)
    np.testing.assert_allclose(res.u[:, res.sample_index], ref.u, rtol=1e-9)


def test_rk4_500hz_against_euler_20hz_within_the_documented_bound(setup):
    cl, traj, P = setup
    euler = cl.simulate(traj, P[:1])
    cont = cl.with_options(integrator="rk4", substeps=25).simulate(traj, P[:1])
    sim = _sim(cl)
    res = sim.run(traj, sim.bodies_from_draws(cl.uncertainty.names, P[:1]))
    err_euler = np.abs(res.q_samples[0, :, :3] - euler.q[0, :, :3]).max()
    err_cont = np.abs(res.q_samples[0, :, :3] - cont.q[0, :, :3]).max()
    assert err_euler < RK4_VS_EULER_POS_M
    assert err_cont < RK4_ZOH_VS_CONTINUOUS_POS_M
    assert err_cont < err_euler / 10  # the difference to Euler is Euler's, not the hold's


def test_inputs_are_clipped_and_saturation_counted(setup):
    cl, traj, P = setup
    sim = Simulator(cl.nominal, cl.gains, SimConfig(), u_max=4900.0)
    res = sim.run(traj, sim.bodies_from_draws(cl.uncertainty.names, P))
    assert np.nanmax(res.u) <= 4900.0
    assert res.saturated.all() and np.all(res.u_max_commanded > 4900.0)
    assert np.all(np.isfinite(res.first_saturation_s))
    free = Simulator(cl.nominal, cl.gains, SimConfig(clip_inputs=False), u_max=4900.0)
    raw = free.run(traj, free.bodies_from_draws(cl.uncertainty.names, P))
    assert np.nanmax(raw.u) > 4900.0 and raw.saturated.all()
    roomy = Simulator(cl.nominal, cl.gains, SimConfig()).run(traj, sim.bodies_from_draws(cl.uncertainty.names, P))
    assert not roomy.saturated.any()


def test_motor_lag_is_a_first_order_response(setup):
    cl, traj, P = setup
    bodies = _sim(cl).bodies_from_draws(cl.uncertainty.names, P[:1])
    ref = _sim(cl).run(traj, bodies)
    errs = []
    for tau in (0.005, 0.05):
        res = _sim(cl, motor_tau_s=tau).run(traj, bodies)
        errs.append(np.abs(res.q[0, :, :3] - ref.q[0, :, :3]).max())
        np.testing.assert_allclose(res.u[0, 0], ref.u[0, 0])  # the motors start at the first command
    assert 0 < errs[0] < errs[1]


def test_mocap_noise_is_reproducible_and_latency_degrades_tracking(setup):
    cl, traj, P = setup
    sim = _sim(cl, mocap=MocapModel(pos_sigma_m=0.002, att_sigma_rad=0.002))
    bodies = sim.bodies_from_draws(cl.uncertainty.names, P[:2])
    a = sim.run(traj, bodies, rng=np.random.default_rng(5))
    b = sim.run(traj, bodies, rng=np.random.default_rng(5))
    c = sim.run(traj, bodies, rng=np.random.default_rng(6))
    np.testing.assert_array_equal(a.q, b.q)
    assert np.abs(a.q - c.q).max() > 1e-5
    with pytest.raises(ValueError, match="Generator"):
        sim.run(traj, bodies)
    clean = _sim(cl).run(traj, bodies)
    late = _sim(cl, mocap=MocapModel(latency_s=0.02)).run(traj, bodies)
    err = lambda r: np.abs(r.q_samples[..., :3] - traj["pos"][None]).max()  # noqa: E731
    assert err(late) > err(clean)


def test_grid_rejects_rates_that_do_not_divide(setup):
    cl, traj, _ = setup
    with pytest.raises(ValueError, match="integer"):
        _sim(cl, rate_hz=510).grid(traj)
    with pytest.raises(ValueError, match="controller_rate_hz"):
        _sim(cl, controller_rate_hz=300).grid(traj)
    with pytest.raises(ValueError, match="mocap"):
        SimConfig(controller_rate_hz=None, mocap=MocapModel(latency_s=0.01))
