"""Monte Carlo against tubes, tracking of the nominal closed loop, cost functions, bad input."""

import numpy as np
import pytest

from flightsamp.dynamics.params import QuadrotorParams
from flightsamp.examples import diff_drive_slalom, quadrotor_figure_eight
from flightsamp.sensitivity import tubes as T
from flightsamp.sensitivity.closed_loop import SensitivityConditions
from flightsamp.systems.diff_drive import diff_drive_dfl
from flightsamp.systems.quadrotor import quadrotor_lee
from flightsamp.trajectory import DesiredTrajectory, hover


def coverage(r, dev, factor=1.05):
    """Share of sampled deviations inside factor × r (where r = 0 the deviation must be ~0), worst ratio."""
    ok = np.abs(dev) <= factor * r + 1e-12
    ratio = np.abs(dev) / np.maximum(r, 1e-300)
    worst = np.max(np.where(r > 1e-9, ratio, 0.0))
    return ok.mean(), worst


@pytest.mark.parametrize("system", ["quadrotor", "diff_drive"])
def test_tubes_bound_monte_carlo_deviations(system):
    rng = np.random.default_rng(42)
    if system == "quadrotor":
        cl, traj = quadrotor_lee(), quadrotor_figure_eight(100)
    else:
        cl, traj = diff_drive_dfl(), diff_drive_slalom(100)
    res = cl.tubes(traj)
    P = cl.uncertainty.sample_ellipsoid(rng, 400)
    sim = cl.simulate(traj, P)
    pos = res.state_layout["pos"]
    share_pos, worst_pos = coverage(res.r_q[:, pos], (sim.q - res.q_n)[..., pos])
    share_q, worst_q = coverage(res.r_q, sim.q - res.q_n)
    share_u, worst_u = coverage(res.r_u, sim.u - res.u_n)
    print(
        f"{system}: position share {share_pos:.4f} worst {worst_pos:.3f}; full state share {share_q:.4f} "
        f"worst {worst_q:.2f}; input share {share_u:.4f} worst {worst_u:.3f}"
    )
    # the tubes the planners use (position, thesis §6.2.1, and inputs) hold at the seed's δp
    assert share_pos >= 0.99
    assert share_u >= 0.99
    # velocity, attitude and rate radii pass through zero where a sensitivity changes sign; there the
    # second-order deviation is outside a first-order tube: a few percent of samples (this seeded case: 98.7 % inside)
    assert share_q >= 0.97
    # the tubes are tight, not just large: some rollout reaches at least 80 % of the position radius
    assert worst_pos > 0.8


def test_ellipsoid_samples_are_inside_and_fill_it():
    rng = np.random.default_rng(1)
    U = quadrotor_lee().uncertainty
    P = U.sample_ellipsoid(rng, 20000)
    z = (P - U.nominal) / U.delta
    r2 = (z**2).sum(1)
    assert r2.max() <= 1 + 1e-12
    # uniform in a 6-ball: P(|z| ≤ ρ) = ρ⁶
    assert np.mean(r2 <= 0.5**2) == pytest.approx(0.5**6, abs=0.005)
    box = U.sample_box(rng, 1000)
    assert np.all(np.abs(box - U.nominal) <= U.delta)


def test_nominal_closed_loop_holds_hover_and_tracks():
    cl = quadrotor_lee()
    res = cl.tubes(hover([0.5, -0.3, 1.2], 200, yaw_rad=0.4))
    np.testing.assert_allclose(res.q_n[:, :3], [[0.5, -0.3, 1.2]] * 200, atol=1e-9)
    np.testing.assert_allclose(res.u_n, 1.113 * 9.81 / (4 * 5.9e-4), rtol=1e-9)
    # from a 0.3 m offset the error decays to zero along a straight line at constant velocity
    t = 0.05 * np.arange(200)
    line = DesiredTrajectory.from_fields(0.05, pos=np.c_[0.8 * t, -0.5 * t, 1 + 0.1 * t], vel=np.tile([0.8, -0.5, 0.1], (200, 1)),
                                         yaw=np.full(200, 0.3))
    ic = cl.initial_conditions(line)
    q0 = ic.state.copy()
    q0[:3] += [0.3, -0.2, 0.1]
    r = cl.tubes(line, SensitivityConditions(q0, ic.controller_state, ic.Pi, ic.Pi_xi))
    err = np.linalg.norm(r.q_n[:, :3] - line["pos"], axis=1)
    assert err[0] == pytest.approx(np.linalg.norm([0.3, -0.2, 0.1]))
    assert err[-20:].max() < 1e-4 * err[0]
    # along the figure of eight the thesis's e_ω = ω (no angular-rate feed-forward, eq. 3.22) leaves a
    # bounded lag error of a few centimetres (4.8 cm on this trajectory), not a divergence
    eight = quadrotor_figure_eight(200)
    r8 = cl.tubes(eight)
    err8 = np.linalg.norm(r8.q_n[:, :3] - eight["pos"], axis=1)
    assert err8.max() < 0.06
    # explicit Euler alone grows |ρ| by (1 + dt²|ω|²/4)^½ per step (9 % in this transient); the kernels
    # renormalise after every step, so the quaternion stays unit
    drift = max(np.abs(np.linalg.norm(x.q_n[:, 6:10], axis=1) - 1).max() for x in (r, r8))
    assert drift < 1e-12


def test_simulate_arrays_restarts_the_nominal_and_takes_full_parameters():
    """simulate_arrays from a mid-trajectory nominal state continues the nominal exactly; with full parameter objects it
    reaches fields outside the uncertain set (the CoM height x_cz), and it matches simulate() on the uncertain ones."""
    cl = quadrotor_lee(integrator="rk4")
    eight = quadrotor_figure_eight(160)
    res = cl.tubes(eight)
    k = 70
    s0 = np.concatenate([res.q_n[k], res.xi_n[k]])
    qd = eight.samples[None, k:]
    s, u = cl.simulate_arrays(qd, s0[None], eight.dt_s, [cl.nominal])
    np.testing.assert_allclose(s[0, :, :13], res.q_n[k:], atol=1e-12)
    np.testing.assert_allclose(u[0], res.u_n[k:], rtol=1e-12)
    heavy = cl.nominal.with_values(("m", "x_cx"), (1.2, 0.02))
    s_h, _ = cl.simulate_arrays(eight.samples[None], np.concatenate([res.q_n[0], res.xi_n[0]])[None], eight.dt_s, [heavy])
    ref = cl.simulate(eight, np.array([[1.2, 0.02, 0.0, 0.015, 0.015, 0.007]])).q[0]
    np.testing.assert_allclose(s_h[0, :, :13], ref, atol=1e-12)
    low = cl.nominal.with_values(("x_cz",), (-0.05,))  # not an uncertain parameter: simulate() cannot reach it
    s_z, _ = cl.simulate_arrays(qd, s0[None], eight.dt_s, [low])
    assert np.abs(s_z[0, -1, :3] - res.q_n[-1, :3]).max() > 1e-4
    with pytest.raises(ValueError, match="s0 must have shape"):
        cl.simulate_arrays(qd, s0[None], eight.dt_s, [cl.nominal, cl.nominal])


def test_diff_drive_nominal_tracks():
    cl = diff_drive_dfl()
    traj = diff_drive_slalom(200)
    r = cl.tubes(traj)
    err = np.linalg.norm(r.q_n[:, :2] - traj["pos"], axis=1)
    assert err.max() < 0.05


def test_cost_functions():
    rng = np.random.default_rng(3)
    Pi = rng.normal(size=(5, 13, 6))
    d = rng.uniform(0.01, 0.1, 6)
    K = T.kernel_matrix(Pi, d)
    np.testing.assert_allclose(T.radii(Pi, d), np.sqrt(np.einsum("kii->ki", K)), rtol=1e-12)
    lam = np.linalg.eigvalsh(K[:, :3, :3])
    np.testing.assert_allclose(T.sensitivity_norm(Pi, d, p=8, indices=[0, 1, 2]), (lam**8).sum(1) ** (1 / 8), rtol=1e-10)
    # a large p approaches the largest eigenvalue, from above
    big = T.sensitivity_norm(Pi, d, p=200, indices=[0, 1, 2])
    assert np.all(big >= lam.max(1) * (1 - 1e-12)) and np.allclose(big, lam.max(1), rtol=0.01)
    assert T.integral_cost(np.array([1.0, 2.0, 3.0]), 0.05) == pytest.approx(0.3)
    r = np.array([[0.1, 0.2], [0.3, 0.1]])
    L = (r**8).sum(1) ** (1 / 8)
    assert T.accuracy_cost(r, w1=2.0, w2=3.0) == pytest.approx(2 * L.mean() + 3 * L.var())


def test_bad_inputs_raise_clear_errors():
    cl = quadrotor_lee()
    traj = quadrotor_figure_eight(10)
    with pytest.raises(ValueError, match="not finite"):
        bad = traj.samples.copy()
        bad[3, 2] = np.nan
        DesiredTrajectory(bad, 0.05)
    with pytest.raises(ValueError, match="shape"):
        DesiredTrajectory(np.zeros((10, 9)), 0.05)
    with pytest.raises(ValueError, match="dt_s"):
        DesiredTrajectory(traj.samples, -0.05)
    with pytest.raises(ValueError, match="tracks"):
        cl.tubes(diff_drive_slalom(10))
    ic = cl.initial_conditions(traj)
    with pytest.raises(ValueError, match="sensitivity"):
        cl.tubes(traj, SensitivityConditions(ic.state, ic.controller_state, np.zeros((13, 4)), np.zeros((0, 4))))
    nan_state = ic.state.copy()
    nan_state[0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        cl.tubes(traj, SensitivityConditions(nan_state, ic.controller_state, ic.Pi, ic.Pi_xi))
    with pytest.raises(ValueError, match="shape"):
        cl.simulate(traj, np.zeros((3, 5)))
    with pytest.raises(ValueError, match="positive"):
        QuadrotorParams(m=-1.0)
    with pytest.raises(ValueError, match="integrator"):
        quadrotor_lee(integrator="dopri")
    with pytest.raises(ValueError, match="unknown uncertain parameter"):
        from flightsamp.dynamics.params import UncertainParameters

        quadrotor_lee(uncertainty=UncertainParameters(("mass",), [1.0], [0.1]))
    with pytest.raises(ValueError, match="non-zero desired speed"):
        diff_drive_dfl().tubes(DesiredTrajectory(np.zeros((5, 6)), 0.05, diff_drive_slalom(2).layout))


def test_tubes_with_disturbances_and_initial_offsets_bound_monte_carlo():
    from flightsamp.dynamics.params import UncertainParameters

    base = QuadrotorParams(c_drag=0.2)
    names = ("m", "x_cx", "x_cy", "J_x", "J_y", "J_z", "f_ext_x", "f_ext_y", "f_ext_z", "x0", "y0", "z0", "vx0", "vy0")
    spec = (0.07, ("abs", 0.03), ("abs", 0.03), 0.1, 0.1, 0.1, ("abs", 0.2), ("abs", 0.2), ("abs", 0.2),
            ("abs", 0.05), ("abs", 0.05), ("abs", 0.05), ("abs", 0.1), ("abs", 0.1))
    cl = quadrotor_lee(uncertainty=UncertainParameters.relative(base, names, spec), nominal=base)
    traj = quadrotor_figure_eight(100)
    res = cl.tubes(traj)
    sim = cl.simulate(traj, cl.uncertainty.sample_ellipsoid(np.random.default_rng(7), 300))
    pos = res.state_layout["pos"]
    share, worst = coverage(res.r_q[:, pos], (sim.q - res.q_n)[..., pos])
    print(f"all sources: position share {share:.4f} worst {worst:.3f}")
    # 14 sources: uniform draws in a 14-ball rarely reach its rim in the worst direction (these seeded draws reach 0.78)
    assert share >= 0.99 and worst > 0.6
    # the tube is wider than the parameters-only tube everywhere (more sources, same parameters)
    only = quadrotor_lee(nominal=base).tubes(traj)
    assert np.all(res.r_q[:, pos] >= only.r_q[:, pos] - 1e-15)
