"""Exactness of Π, Π_ξ and Θ: central finite differences of closed-loop rollouts, chaining, batching,
integrators."""

import numpy as np
import pytest

from flightsamp.dynamics.params import QUADROTOR_UNCERTAIN_NAMES, QuadrotorParams, UncertainParameters, chapter6_uncertainty
from flightsamp.examples import diff_drive_slalom, quadrotor_figure_eight
from flightsamp.sensitivity.closed_loop import SensitivityConditions
from flightsamp.systems.diff_drive import diff_drive_dfl
from flightsamp.systems.quadrotor import quadrotor_lee

FD_RTOL = 1e-6


def all_nine():
    base = QuadrotorParams()
    spec = (0.07, ("abs", 0.03), ("abs", 0.03), ("abs", 0.01), 0.1, 0.1, 0.1, 0.1, 0.1)
    return UncertainParameters.relative(base, QUADROTOR_UNCERTAIN_NAMES, spec)


def central_differences(cl, traj, initial=None, rel_step=1e-5):
    """∂(q, ξ, u)/∂p_j by central differences of rollouts with true p = p_n ± h e_j (controller on p_n)."""
    pn = cl.uncertainty.nominal
    h = rel_step * np.maximum(np.abs(pn), 0.01)
    P = np.concatenate([pn + np.diag(h), pn - np.diag(h)])
    sim = cl.simulate(traj, P, initial)
    n = cl.n_p
    d = lambda a: (a[:n] - a[n:]) / (2 * h)[:, None, None]
    return d(sim.q), d(sim.xi), d(sim.u), (sim.q_final[:n] - sim.q_final[n:]) / (2 * h)[:, None]


def assert_close_rel(actual, expected, rtol=FD_RTOL):
    """Max error relative to the magnitude of the whole array (FD noise floor ~1e-10 of it)."""
    scale = np.max(np.abs(expected))
    assert scale > 0
    err = np.max(np.abs(actual - expected)) / scale
    assert err <= rtol, f"relative error {err:.2e} > {rtol:.0e}"
    return err


@pytest.mark.parametrize("integrator,substeps", [("euler", 1), ("rk3", 1), ("rk4", 2)])
def test_quadrotor_sensitivity_equals_finite_differences(integrator, substeps):
    cl = quadrotor_lee(integrator=integrator, substeps=substeps)
    traj = quadrotor_figure_eight(60)
    res = cl.tubes(traj, store_sensitivity=True)
    dq, _, du, dqf = central_differences(cl, traj)
    for j in range(cl.n_p):
        assert_close_rel(res.Pi[:, :, j], dq[j])
        assert_close_rel(res.Theta[:, :, j], du[j])
        assert_close_rel(res.final.Pi[:, j], dqf[j])
    # the tubes are the projection eq. 3.8 of the stored sensitivity
    np.testing.assert_allclose(res.r_q, np.sqrt(((res.Pi * cl.uncertainty.delta) ** 2).sum(-1)), rtol=1e-12)
    np.testing.assert_allclose(res.r_u, np.sqrt(((res.Theta * cl.uncertainty.delta) ** 2).sum(-1)), rtol=1e-12)
    assert res.r_q[-1, :3].min() > 1e-3  # non-trivial: centimetre-scale position tubes


def test_all_nine_quadrotor_parameters_equal_finite_differences():
    cl = quadrotor_lee(uncertainty=all_nine(), nominal=QuadrotorParams())
    traj = quadrotor_figure_eight(40)
    res = cl.tubes(traj, store_sensitivity=True)
    dq, _, du, _ = central_differences(cl, traj)
    for j, name in enumerate(cl.uncertainty.names):
        assert np.max(np.abs(res.Pi[:, :, j])) > 0, f"no sensitivity to {name}"
        assert_close_rel(res.Pi[:, :, j], dq[j])
        assert_close_rel(res.Theta[:, :, j], du[j])


def test_chained_segments_equal_one_segment_and_finite_differences():
    # Euler: one step per sample needs no sample of the next segment, so chaining reproduces one segment exactly
    cl = quadrotor_lee(integrator="euler")
    full = quadrotor_figure_eight(80)
    a = type(full)(full.samples[:35], full.dt_s)
    b = type(full)(full.samples[35:], full.dt_s, t0_s=35 * full.dt_s)
    ra = cl.tubes(a)
    rb = cl.tubes(b, ra.final, store_sensitivity=True)
    rf = cl.tubes(full, store_sensitivity=True)
    assert rb.final.t_s == pytest.approx(80 * full.dt_s)
    np.testing.assert_allclose(rb.q_n, rf.q_n[35:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(rb.Pi, rf.Pi[35:], rtol=0, atol=1e-9 * np.abs(rf.Pi).max())
    # finite differences of segment b alone, started from segment a's perturbed final states
    pn = cl.uncertainty.nominal
    h = 1e-5 * np.maximum(np.abs(pn), 0.01)
    for j in range(cl.n_p):
        qb = []
        for sign in (1, -1):
            p = pn.copy()
            p[j] += sign * h[j]
            sa = cl.simulate(a, p[None])
            start = SensitivityConditions(sa.q_final[0], sa.xi_final[0], np.zeros((13, cl.n_p)), np.zeros((0, cl.n_p)))
            qb.append(cl.simulate(b, p[None], start).q[0])
        assert_close_rel(rb.Pi[:, :, j], (qb[0] - qb[1]) / (2 * h[j]))


def test_diff_drive_sensitivity_equals_finite_differences():
    cl = diff_drive_dfl()
    traj = diff_drive_slalom(80)
    res = cl.tubes(traj, store_sensitivity=True)
    dq, dxi, du, _ = central_differences(cl, traj)
    for j in range(cl.n_p):
        assert_close_rel(res.Pi[:, :, j], dq[j])
        assert_close_rel(res.Pi_xi[:, :, j], dxi[j])
        assert_close_rel(res.Theta[:, :, j], du[j])
    assert res.r_q[-1, :2].max() > 1e-3


def test_diff_drive_chained_segments():
    cl = diff_drive_dfl(integrator="euler")  # one step per sample: chaining is exact (see above)
    full = diff_drive_slalom(60)
    a = type(full)(full.samples[:25], full.dt_s, full.layout)
    b = type(full)(full.samples[25:], full.dt_s, full.layout, 25 * full.dt_s)
    rb = cl.tubes(b, cl.tubes(a).final)
    rf = cl.tubes(full)
    np.testing.assert_allclose(rb.r_q, rf.r_q[25:], rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(rb.xi_n, rf.xi_n[25:], rtol=1e-12, atol=1e-14)


def test_batched_equals_single_with_different_lengths():
    cl = quadrotor_lee()
    trajs = [quadrotor_figure_eight(n, t0_s=0.1 * n) for n in (30, 55, 41)]
    batch = cl.tubes_batch(trajs, store_sensitivity=True)
    # the same arithmetic compiled in two contexts (fast-math lets LLVM contract differently): equal to rounding
    tol = dict(rtol=1e-9, atol=1e-12)
    for b, t in enumerate(trajs):
        single = cl.tubes(t, store_sensitivity=True)
        item = batch.item(b)
        np.testing.assert_allclose(item.q_n, single.q_n, **tol)
        np.testing.assert_allclose(item.r_q, single.r_q, **tol)
        np.testing.assert_allclose(item.r_u, single.r_u, rtol=1e-9, atol=1e-8)
        np.testing.assert_allclose(item.Pi, single.Pi, **tol)
        np.testing.assert_allclose(item.final.Pi, single.final.Pi, **tol)


def test_rk4_converges_to_the_continuous_time_tubes():
    traj = quadrotor_figure_eight(60)
    ref = quadrotor_lee(integrator="rk4", substeps=64).tubes(traj)
    errs = []
    for n in (1, 2, 4, 8):
        r = quadrotor_lee(integrator="rk4", substeps=n).tubes(traj)
        errs.append(np.max(np.abs(r.r_q[:, :3] - ref.r_q[:, :3])) / np.max(ref.r_q[:, :3]))
    assert errs[-1] < 1e-5
    assert all(e2 < e1 / 8 for e1, e2 in zip(errs, errs[1:]))  # fourth order: ~16× per halving
    euler = quadrotor_lee(integrator="euler").tubes(traj)
    assert np.max(np.abs(euler.r_q[:, :3] - ref.r_q[:, :3])) / np.max(ref.r_q[:, :3]) > 10 * errs[0]


def test_solve_ivp_on_the_augmented_ode_agrees_with_converged_rk4():
    from scipy.integrate import solve_ivp

    cl = quadrotor_lee(integrator="rk4", substeps=32)
    traj = quadrotor_figure_eight(40)
    ref = cl.tubes(traj, store_sensitivity=True)
    f, y0 = cl.augmented_ode(traj)
    n_s, n_p = 13, cl.n_p
    sol = solve_ivp(f, (0, traj.duration_s), y0, t_eval=traj.time_s, rtol=1e-10, atol=1e-12)
    Pi = sol.y[n_s:].T.reshape(-1, n_s, n_p)
    np.testing.assert_allclose(Pi, ref.Pi, atol=2e-6 * np.abs(ref.Pi).max())


def test_chapter4_uncertainty_runs_and_has_tubes():
    from flightsamp.dynamics.params import chapter4_uncertainty

    for level in ("low", "high"):
        cl = quadrotor_lee(uncertainty=chapter4_uncertainty(level))
        r = cl.tubes(quadrotor_figure_eight(40))
        assert r.r_q.shape == (40, 13) and np.all(np.isfinite(r.r_q)) and r.r_pos[-1].max() > 1e-3
    low = quadrotor_lee(uncertainty=chapter4_uncertainty("low")).tubes(quadrotor_figure_eight(40))
    high = quadrotor_lee(uncertainty=chapter4_uncertainty("high")).tubes(quadrotor_figure_eight(40))
    assert np.all(high.r_pos[5:] > low.r_pos[5:]) and np.all(high.r_pos >= low.r_pos)


def test_default_is_chapter6():
    cl = quadrotor_lee()
    assert cl.uncertainty.names == chapter6_uncertainty().names
    np.testing.assert_allclose(cl.uncertainty.delta, [0.07 * 1.113, 0.03, 0.03, 0.0015, 0.0015, 0.0007])


def all_sources():
    """Model parameters, external disturbances and initial-state offsets together (issue: honest tubes)."""
    base = QuadrotorParams(c_drag=0.2)
    names = ("m", "x_cx", "J_x", "f_ext_x", "f_ext_z", "tau_ext_y", "c_drag", "x0", "vy0", "roll0", "yaw0", "wz0")
    spec = (0.07, ("abs", 0.03), 0.1, ("abs", 0.3), ("abs", 0.3), ("abs", 0.01), 0.5,
            ("abs", 0.05), ("abs", 0.1), ("abs", 0.05), ("abs", 0.05), ("abs", 0.1))
    return base, UncertainParameters.relative(base, names, spec)


@pytest.mark.parametrize("integrator", ["euler", "rk3"])
def test_disturbance_and_initial_state_sensitivities_equal_finite_differences(integrator):
    base, unc = all_sources()
    cl = quadrotor_lee(uncertainty=unc, nominal=base, integrator=integrator)
    assert cl.uncertainty.initial_offset_names == ("x0", "vy0", "roll0", "yaw0", "wz0")
    traj = quadrotor_figure_eight(50)
    res = cl.tubes(traj, store_sensitivity=True)
    dq, _, du, _ = central_differences(cl, traj)
    for j, name in enumerate(cl.uncertainty.names):
        assert np.max(np.abs(res.Pi[:, :, j])) > 0, name
        assert_close_rel(res.Pi[:, :, j], dq[j])
        assert_close_rel(res.Theta[:, :, j], du[j])
    # the tube starts at the initial-offset ranges instead of zero
    np.testing.assert_allclose(res.r_q[0, 0], 0.05, rtol=1e-12)
    np.testing.assert_allclose(res.r_q[0, 4], 0.1, rtol=1e-12)
    assert res.r_q[0, 1] == 0.0


def test_parameter_order_puts_model_parameters_first():
    base, unc = all_sources()
    shuffled = UncertainParameters(unc.names[::-1], unc.nominal[::-1], unc.delta[::-1])
    cl = quadrotor_lee(uncertainty=shuffled, nominal=base)
    assert cl.uncertainty.names[:7] == unc.names[:7][::-1]
    assert set(cl.uncertainty.names[7:]) == set(unc.initial_offset_names)
    ref = quadrotor_lee(uncertainty=unc, nominal=base).tubes(quadrotor_figure_eight(30))
    np.testing.assert_allclose(cl.tubes(quadrotor_figure_eight(30)).r_q, ref.r_q, rtol=1e-10, atol=1e-14)


def test_c_and_numba_backends_agree(monkeypatch):
    """The SIMD C kernels and the numba kernels are two compilations of the same traced model."""
    from flightsamp.sensitivity import ckernels

    if ckernels.compiler() is None:
        pytest.fail("no C compiler: the C backend (the default where one exists) cannot be checked")
    traj = quadrotor_figure_eight(60)
    out = {}
    for be in ("c", "numba"):
        monkeypatch.setenv("FLIGHTSAMP_KERNEL_BACKEND", be)
        cl = quadrotor_lee(integrator="euler")
        assert getattr(cl.kernels(), "BACKEND", "numba") == be
        out[be] = (cl.tubes(traj, store_sensitivity=True), cl.tubes_batch([traj, traj]).item(1))
    for a, b in zip(out["c"], out["numba"]):
        np.testing.assert_allclose(a.q_n, b.q_n, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(a.r_q, b.r_q, rtol=1e-9, atol=1e-13)
        np.testing.assert_allclose(a.r_u, b.r_u, rtol=1e-9, atol=1e-8)
    np.testing.assert_allclose(out["c"][0].Pi, out["numba"][0].Pi, rtol=1e-9, atol=1e-13)


def test_batch_arrays_with_reused_outputs_equal_the_list_api():
    cl = quadrotor_lee()
    trajs = [quadrotor_figure_eight(40, t0_s=0.1 * b) for b in range(5)]
    ics = [cl.initial_conditions(t) for t in trajs]
    ref = cl.tubes_batch(trajs, ics)
    qd = np.stack([t.samples for t in trajs])
    s0, S0 = np.stack([ic.state for ic in ics]), np.stack([ic.Pi for ic in ics])
    first = cl.tubes_batch_arrays(qd, s0, S0, 0.05)
    again = cl.tubes_batch_arrays(qd[::-1].copy(), s0[::-1].copy(), S0[::-1].copy(), 0.05, out=first)
    assert again.r_s is first.r_s  # the memory was reused ...
    np.testing.assert_allclose(again.r_q[::-1], ref.r_q, rtol=1e-12)  # ... and overwritten with the new batch
    np.testing.assert_allclose(again.q_n[::-1], ref.q_n, rtol=1e-12, atol=1e-14)
    with pytest.raises(ValueError, match="shape"):
        cl.tubes_batch_arrays(qd[:, :, :5], s0, S0, 0.05)
    bad = qd.copy()
    bad[2, 3, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        cl.tubes_batch_arrays(bad, s0, S0, 0.05)
    s0_bad = s0.copy()
    s0_bad[1, 0] = np.inf
    with pytest.raises(ValueError, match="NaN or inf"):
        cl.tubes_batch_arrays(qd, s0_bad, S0, 0.05)
