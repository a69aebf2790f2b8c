"""The box uncertainty set: kernels (both backends) against Σ_j |Π_ij| δp_j, Monte Carlo over box draws and corners,
the exact relations between the box and the ellipsoid radii, the box's worst-case cost."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from flightsamp.dynamics.params import UncertainParameters, chapter6_uncertainty
from flightsamp.examples import diff_drive_slalom, quadrotor_figure_eight
from flightsamp.sensitivity import tubes as T
from flightsamp.systems.diff_drive import diff_drive_dfl
from flightsamp.systems.quadrotor import quadrotor_lee


def _scaled(unc: UncertainParameters, factor: float, kind: str) -> UncertainParameters:
    return UncertainParameters(unc.names, unc.nominal, unc.delta * factor, kind)


def test_uncertainty_set_is_checked_and_kept():
    unc = chapter6_uncertainty()
    assert unc.set == "ellipsoid"
    box = unc.with_set("box")
    assert box.set == "box" and box.names == unc.names and np.array_equal(box.delta, unc.delta)
    with pytest.raises(ValueError, match="uncertainty set must be one of"):
        unc.with_set("cube")
    # the closed loop reorders the columns (parameters before initial offsets) and keeps the set
    mixed = UncertainParameters(("x0", "m"), np.array([0.0, 1.0]), np.array([0.01, 0.07]), "box")
    assert quadrotor_lee(uncertainty=mixed).uncertainty.set == "box"
    rng = np.random.default_rng(3)
    P = box.sample(rng, 5000)
    assert np.all(np.abs(P - box.nominal) <= box.delta)
    assert np.mean(np.sum(((P - box.nominal) / box.delta) ** 2, axis=1) > 1.0) > 0.5  # most of the box is outside the ball


@pytest.mark.parametrize("backend", ["c", "numba"])
def test_box_kernels_return_the_first_order_worst_case(monkeypatch, backend):
    """r_box = Σ_j |Π_ij| δp_j (state, controller state) and Σ_j |Θ_ij| δp_j (inputs), from the same kernels; the
    ellipsoid radii of the same run unchanged."""
    from flightsamp.sensitivity import ckernels

    if backend == "c" and ckernels.compiler() is None:
        pytest.fail("no C compiler: the C backend (the default where one exists) cannot be checked")
    monkeypatch.setenv("FLIGHTSAMP_KERNEL_BACKEND", backend)
    for cl, traj in ((quadrotor_lee(integrator="euler"), quadrotor_figure_eight(40)), (diff_drive_dfl(), diff_drive_slalom(40))):
        assert getattr(cl.kernels(), "BACKEND", "numba") == backend
        box_cl = cl.with_options(uncertainty=cl.uncertainty.with_set("box"))
        ell, box = cl.tubes(traj, store_sensitivity=True), box_cl.tubes(traj, store_sensitivity=True)
        d = cl.uncertainty.delta
        np.testing.assert_array_equal(box.q_n, ell.q_n)
        np.testing.assert_allclose(box.r_q, np.abs(box.Pi) @ d, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(box.r_xi, np.abs(box.Pi_xi) @ d, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(box.r_u, np.abs(box.Theta) @ d, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(ell.r_q, np.sqrt(box.Pi**2 @ d**2), rtol=1e-12, atol=1e-15)
        # the batched drivers give the same radii
        b = box_cl.tubes_batch([traj, traj]).item(1)
        np.testing.assert_allclose(b.r_q, box.r_q, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(b.r_u, box.r_u, rtol=1e-12, atol=1e-9)
        assert np.any(box.r_q > 1.2 * ell.r_q)  # not the ellipsoid's radii by another name


def test_box_kernels_agree_across_backends(monkeypatch):
    from flightsamp.sensitivity import ckernels

    if ckernels.compiler() is None:
        pytest.fail("no C compiler: the C backend cannot be checked")
    traj = quadrotor_figure_eight(50)
    out = {}
    for be in ("c", "numba"):
        monkeypatch.setenv("FLIGHTSAMP_KERNEL_BACKEND", be)
        cl = quadrotor_lee(uncertainty=chapter6_uncertainty().with_set("box"), integrator="rk2")
        assert getattr(cl.kernels(), "BACKEND", "numba") == be  # else both runs are numba's, compared with itself
        out[be] = (cl.tubes(traj), cl.tubes_batch([traj, traj]).item(0))
    for a, b in zip(out["c"], out["numba"]):
        np.testing.assert_allclose(a.r_q, b.r_q, rtol=1e-9, atol=1e-13)
        np.testing.assert_allclose(a.r_u, b.r_u, rtol=1e-9, atol=1e-8)


def test_box_tube_bounds_box_draws_and_corners_at_small_delta():
    """To first order (δp small enough for δq ≈ Π Δp), every rollout with its parameters in the box, the corners
    included, stays inside the box tube, and the corner sign(Π_i·) δp reaches it; the ellipsoid tube of the same δp
    does not hold the corners."""
    traj = quadrotor_figure_eight(60)
    small = _scaled(chapter6_uncertainty(), 0.05, "box")
    cl = quadrotor_lee(uncertainty=small)
    box = cl.tubes(traj, store_sensitivity=True)
    ell = cl.with_options(uncertainty=small.with_set("ellipsoid")).tubes(traj)
    corners = small.nominal + np.array(list(itertools.product((-1.0, 1.0), repeat=small.n))) * small.delta
    draws = small.sample(np.random.default_rng(7), 200)
    pos = box.state_layout["pos"]
    for P in (corners, draws):
        dev = np.abs(cl.simulate(traj, P).q - box.q_n)[..., pos]
        r = box.r_q[:, pos]
        inside = dev <= 1.02 * r + 1e-12
        assert inside.mean() >= 0.99
    dev = np.abs(cl.simulate(traj, corners).q - box.q_n)[..., pos]
    # tight: for each position component at the end, the best corner reaches ≥ 95 % of the box radius
    k = len(traj) - 1
    assert np.all(dev[:, k].max(axis=0) >= 0.95 * box.r_q[k, pos])
    # the worst corner leaves the ellipsoid tube of the same δp (the box's corners are up to √n_p farther out)
    assert (dev / np.maximum(ell.r_q[:, pos], 1e-300)).max() > 1.3


def test_box_and_ellipsoid_radii_relation_on_the_kernels():
    """r_ell ≤ r_box ≤ √n_p r_ell (Cauchy–Schwarz), and the ellipsoid with semi-axes √n_p δp (which contains the box)
    gives radii ≥ the box's."""
    traj = quadrotor_figure_eight(60)
    unc = chapter6_uncertainty()
    r_ell = quadrotor_lee(uncertainty=unc).tubes(traj)
    r_box = quadrotor_lee(uncertainty=unc.with_set("box")).tubes(traj)
    r_big = quadrotor_lee(uncertainty=_scaled(unc, np.sqrt(unc.n), "ellipsoid")).tubes(traj)
    for a in ("r_q", "r_u"):
        e, b, g = getattr(r_ell, a), getattr(r_box, a), getattr(r_big, a)
        assert np.all(e <= b * (1 + 1e-12) + 1e-300)
        assert np.all(b <= np.sqrt(unc.n) * e * (1 + 1e-12) + 1e-300)
        assert np.all(b <= g * (1 + 1e-12) + 1e-300)
        assert np.max(b / np.maximum(e, 1e-300)) > 1.3  # the gap is real on this trajectory


_mat = arrays(np.float64, (3, 5), elements=st.floats(-10, 10, allow_nan=False, allow_subnormal=False))
_dp = arrays(np.float64, (5,), elements=st.floats(0.0, 2.0, allow_nan=False, allow_subnormal=False))


@settings(max_examples=60, deadline=None)
@given(_mat, _dp)
def test_radii_are_the_worst_cases_over_their_sets(Pi, dp):
    """The box radius is max |Π_i Δp| over the 2^n_p corners, reached at sign(Π_i) δp; the ellipsoid radius is reached at
    Δp* = W Π_iᵀ / r_i on the ellipsoid's surface. r_ell ≤ r_box ≤ √n_p r_ell."""
    corners = np.array(list(itertools.product((-1.0, 1.0), repeat=5))) * dp
    r_box = T.radii(Pi, dp, "box")
    np.testing.assert_allclose(r_box, np.abs(Pi @ corners.T).max(axis=1), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(r_box, np.abs(np.sum(Pi * np.sign(Pi) * dp, axis=1)), rtol=1e-12, atol=1e-12)
    r_ell = T.radii(Pi, dp)
    for i in np.flatnonzero(r_ell > 1e-9):
        star = dp**2 * Pi[i] / r_ell[i]
        assert np.sum((star / np.where(dp > 0, dp, 1.0)) ** 2) == pytest.approx(1.0, rel=1e-9)
        assert Pi[i] @ star == pytest.approx(r_ell[i], rel=1e-9)
    assert np.all(r_ell <= r_box * (1 + 1e-12) + 1e-12)
    assert np.all(r_box <= np.sqrt(5) * r_ell * (1 + 1e-12) + 1e-12)
    # the worst-case squared deviation over the box: the largest ‖Π Δp‖² over the corners
    w = T.sensitivity_norm(Pi, dp, set="box")
    assert w == pytest.approx(np.max(np.sum((Pi @ corners.T) ** 2, axis=0)), rel=1e-12, abs=1e-12)
    lam_max = np.linalg.eigvalsh(T.kernel_matrix(Pi, dp)).max()
    assert w >= lam_max * (1 - 1e-9) - 1e-12  # the box contains the ellipsoid
    assert np.max(r_box**2) * (1 - 1e-12) - 1e-12 <= w <= np.sum(r_box**2) * (1 + 1e-12) + 1e-12


def test_box_worst_case_bound_above_the_corner_limit():
    rng = np.random.default_rng(0)
    Pi, dp = rng.normal(size=(3, T.MAX_CORNER_PARAMS + 1)), rng.random(T.MAX_CORNER_PARAMS + 1)
    assert T.box_worst_case_sq(Pi, dp) == pytest.approx(np.sum(T.radii(Pi, dp, "box") ** 2))
    with pytest.raises(ValueError, match="uncertainty set must be"):
        T.radii(Pi, dp, "cube")


def test_planner_cost_follows_the_set():
    from flightsamp.planning.costs import SensitivityCost

    traj = quadrotor_figure_eight(40)
    unc = chapter6_uncertainty()
    ell = quadrotor_lee(uncertainty=unc).tubes(traj, store_sensitivity=True)
    box = quadrotor_lee(uncertainty=unc.with_set("box")).tubes(traj, store_sensitivity=True)
    c = SensitivityCost()
    lam_e, lam_b = c.lambdas(ell, unc.delta), c.lambdas(box, unc.delta)
    np.testing.assert_array_equal(lam_e, T.sensitivity_norm(ell.Pi, unc.delta, indices=range(3)))
    np.testing.assert_allclose(lam_b, T.box_worst_case_sq(box.Pi[:, :3], unc.delta), rtol=1e-12)
    lam_max = np.linalg.eigvalsh(T.kernel_matrix(ell.Pi[:, :3], unc.delta)).max(axis=-1)
    assert np.all(lam_b >= lam_max * (1 - 1e-12))  # the box contains the ellipsoid
    assert lam_b[-1] > 1.5 * lam_e[-1]
