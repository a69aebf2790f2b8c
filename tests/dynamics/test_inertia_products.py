"""The full inertia tensor of the quadrotor model (products of inertia, a ring caught at the perch tip):
positive-definiteness check, the diagonal case bit for bit, conservation laws of the torque-free body,
and the simulator's compiled plant (flightsamp.sim.rigid_body traced into numba) against the Python model."""

from dataclasses import asdict
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flightsamp.dynamics import quadrotor as quad
from flightsamp.dynamics.params import INERTIA_PRODUCT_NAMES, QuadrotorParams, check_inertia


def _tensor(p):
    J_xy, J_xz, J_yz = (getattr(p, n, 0.0) for n in INERTIA_PRODUCT_NAMES)
    return np.array([[p.J_x, J_xy, J_xz], [J_xy, p.J_y, J_yz], [J_xz, J_yz, p.J_z]])


def _random_params(rng, products=None, disturbed=False):
    kw = dict(m=rng.uniform(0.8, 1.5), x_cx=rng.normal(0, 0.03), x_cy=rng.normal(0, 0.03), x_cz=rng.normal(0, 0.03),
              J_x=rng.uniform(0.01, 0.02), J_y=rng.uniform(0.01, 0.02), J_z=rng.uniform(0.005, 0.01))
    if disturbed:
        kw.update(f_ext_x=rng.normal(), f_ext_y=rng.normal(), f_ext_z=rng.normal(), tau_ext_x=rng.normal(0, 0.01),
                  tau_ext_y=rng.normal(0, 0.01), tau_ext_z=rng.normal(0, 0.01), c_drag=rng.uniform(0, 0.5))
    p = QuadrotorParams(**kw)
    return p if products is None else SimpleNamespace(**asdict(p), **dict(zip(INERTIA_PRODUCT_NAMES, products)))


def test_inertia_check_accepts_positive_definite_and_rejects_the_rest():
    check_inertia(0.015, 0.015, 0.007, -1e-3, 2e-3, 5e-4)
    # every 2×2 minor positive but the determinant negative: J_xy = J_xz = J_yz = −0.6 on a unit diagonal
    J = np.eye(3) + (np.ones((3, 3)) - np.eye(3)) * -0.6
    assert np.linalg.eigvalsh(J).min() < 0
    for bad in [(1.0, 1.0, 1.0, -0.6, -0.6, -0.6), (0.015, 0.015, 0.007, 0.02, 0.0, 0.0), (-0.01, 0.015, 0.007)]:
        with pytest.raises(ValueError, match="positive definite"):
            check_inertia(*bad)
    with pytest.raises(ValueError, match="finite"):
        check_inertia(0.015, 0.015, 0.007, float("nan"))


def test_sim_body_with_non_positive_definite_inertia_is_refused():
    from flightsamp.sim.rigid_body import body_vector

    with pytest.raises(ValueError, match="positive definite"):
        body_vector(QuadrotorParams(), products=(0.02, 0.0, 0.0))
    b = body_vector(QuadrotorParams(), products=(-1e-3, 2e-3, 5e-4))
    np.testing.assert_array_equal(b[7:10], [-1e-3, 2e-3, 5e-4])


def test_zero_products_through_the_full_tensor_formulas_are_the_diagonal_model_bit_for_bit():
    # 0-d arrays are not plain zeros: the full-tensor arithmetic runs (as in the traced kernels) and must give
    # exactly the diagonal model's q̇ on many random states
    rng = np.random.default_rng(3)
    zeros = tuple(np.array(0.0) for _ in INERTIA_PRODUCT_NAMES)
    assert quad.inertia_products(SimpleNamespace(J_xy=zeros[0], J_xz=zeros[1], J_yz=zeros[2])) is not None
    n = 0
    for trial in range(40):
        p = _random_params(rng, disturbed=trial % 2 == 0)
        full = SimpleNamespace(**asdict(p), **dict(zip(INERTIA_PRODUCT_NAMES, zeros)))
        for _ in range(50):
            q, u = tuple(rng.normal(size=13)), tuple(rng.uniform(0, 9000, 4))
            a = np.array(quad.dynamics(q, u, p), dtype=float)
            b = np.array(quad.dynamics(q, u, full), dtype=float)
            np.testing.assert_array_equal(a, b)
            n += 1
    assert n == 2000


def test_torque_free_body_with_products_keeps_its_angular_momentum_and_energy():
    # no thrust: gravity acts at the CoM, so about the CoM the body is torque-free. With products and an
    # offset CoM, ω precesses, but H = R J_c ω (world) and T = ½ ωᵀ J_c ω stay constant.
    p = _random_params(np.random.default_rng(5), products=(-9e-4, 1.8e-3, 3e-4))
    c = np.array([p.x_cx, p.x_cy, p.x_cz])
    Jc = _tensor(p) - p.m * (c @ c * np.eye(3) - np.outer(c, c))
    q0 = quad.hover_state([0.0, 0.0, 5.0], yaw_rad=0.4)
    q0[10:13] = [3.0, -2.0, 5.0]
    sol = solve_ivp(lambda t, q: quad.dynamics_np(q, np.zeros(4), p), (0, 2.0), q0, rtol=1e-11, atol=1e-12, dense_output=True)

    def invariants(q):
        R = np.array(quad.rotation_matrix(tuple(q[6:10])))
        return R @ Jc @ q[10:13], 0.5 * q[10:13] @ Jc @ q[10:13]

    H0, T0 = invariants(q0)
    for t in np.linspace(0.1, 2.0, 8):
        H, T = invariants(sol.sol(t))
        np.testing.assert_allclose(H, H0, rtol=1e-8, atol=1e-10)
        assert T == pytest.approx(T0, rel=1e-8)
    assert np.linalg.norm(sol.sol(2.0)[10:13] - q0[10:13]) > 0.1  # ω did change (the check is not vacuous)


def test_compiled_sim_plant_is_the_python_model():
    # flightsamp.sim.rigid_body traced into numba (no fast-math): with zero products it is the planning model bit for bit;
    # with the products of a caught ring it is the Python full-tensor evaluation, also bit for bit.
    from flightsamp.sim import kernels, rigid_body

    plant = kernels.build().plant
    rng = np.random.default_rng(7)
    xdot = np.empty(13)
    for trial in range(20):
        p = _random_params(rng, disturbed=trial % 2 == 0)
        b0 = rigid_body.body_vector(p)
        b1 = rigid_body.attach_point_mass(b0, rng.uniform(0.02, 0.1), rng.normal(0, 0.2, 3))
        assert np.all(b1[7:10] != 0)
        for _ in range(20):
            q, u = rng.normal(size=13), rng.uniform(0, 9000, 4)
            plant(b0, q, u, xdot)
            np.testing.assert_array_equal(xdot, quad.dynamics_np(q, u, p))
            plant(b1, q, u, xdot)
            np.testing.assert_array_equal(xdot, rigid_body.dynamics(tuple(q), tuple(u), b1))
