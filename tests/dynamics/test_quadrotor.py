"""The quadrotor model against physics: allocation, hover equilibrium, and the same rigid body written
about its centre of mass (an independent Newton–Euler formulation)."""

from dataclasses import asdict
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from flightsamp.dynamics import quadrotor as quad
from flightsamp.dynamics.params import QuadrotorParams


def test_allocation_matches_rotor_positions_and_inverts():
    p = QuadrotorParams()
    rng = np.random.default_rng(0)
    u = rng.uniform(1000, 9000, 4)
    f, tau = quad.allocation(u, p.l, p.k_f, p.k_tau)
    # τ = Σ r_i × (k_f u_i e_z) + yaw reactions, rotors at l·ROTOR_DIRECTIONS in body FLU
    tau_ref = np.zeros(3)
    for i, (dx, dy) in enumerate(quad.ROTOR_DIRECTIONS):
        tau_ref += np.cross([p.l * dx, p.l * dy, 0.0], [0.0, 0.0, p.k_f * u[i]])
        tau_ref[2] += quad.ROTOR_YAW_SIGNS[i] * p.k_f * p.k_tau * u[i]
    assert f == pytest.approx(p.k_f * u.sum())
    np.testing.assert_allclose(tau, tau_ref, rtol=1e-12)
    u_back = quad.allocation_inverse(f, tau, p.l, p.k_f, p.k_tau)
    np.testing.assert_allclose(u_back, u, rtol=1e-12)
    T = quad.allocation_matrix(p.l, p.k_f, p.k_tau)
    np.testing.assert_allclose(T @ u, [f, *tau], rtol=1e-12)


def test_hover_is_an_equilibrium():
    p = QuadrotorParams()
    q = quad.hover_state([1.0, -2.0, 3.0], yaw_rad=0.7)
    qdot = quad.dynamics_np(q, quad.hover_input(p), p)
    np.testing.assert_allclose(qdot, 0.0, atol=1e-12)


def _com_formulation_rhs(p, u_of_t):
    """See below; external force (world, at the CoM, minus drag on v of O_B) and torque (body) included."""
    return _com_rhs(p, u_of_t)


def _com_rhs(p, u_of_t):
    """Newton–Euler about the CoM: state [p_C (world), v_C (world), quat, ω]; J_C by the parallel-axis
    theorem; each rotor force applied at its position relative to the CoM."""
    c = np.array([p.x_cx, p.x_cy, p.x_cz])
    J_xy, J_xz, J_yz = (getattr(p, n, 0.0) for n in ("J_xy", "J_xz", "J_yz"))  # tensor entries (−∫xy dm)
    J_O = np.array([[p.J_x, J_xy, J_xz], [J_xy, p.J_y, J_yz], [J_xz, J_yz, p.J_z]])
    J_C = J_O - p.m * (c @ c * np.eye(3) - np.outer(c, c))
    J_C_inv = np.linalg.inv(J_C)
    rotors = [np.array([p.l * dx, p.l * dy, 0.0]) for dx, dy in quad.ROTOR_DIRECTIONS]

    def rhs(t, x):
        u = u_of_t(t)
        quat, w = x[6:10], x[10:13]
        R = Rotation.from_quat([quat[1], quat[2], quat[3], quat[0]]).as_matrix()
        forces = [np.array([0.0, 0.0, p.k_f * ui]) for ui in u]
        v_O = x[3:6] - R @ np.cross(w, c)  # velocity of O_B from that of the CoM
        f_ext = np.array([p.f_ext_x, p.f_ext_y, p.f_ext_z]) - p.c_drag * v_O
        F_world = R @ sum(forces) - np.array([0.0, 0.0, p.m * p.g]) + f_ext
        tau_C = sum(np.cross(r - c, f) for r, f in zip(rotors, forces)) + np.array([p.tau_ext_x, p.tau_ext_y, p.tau_ext_z])
        tau_C = tau_C + np.array([0.0, 0.0, sum(s * p.k_f * p.k_tau * ui for s, ui in zip(quad.ROTOR_YAW_SIGNS, u))])
        wdot = J_C_inv @ (tau_C - np.cross(w, J_C @ w))
        return np.concatenate([x[3:6], F_world / p.m, quad.quat_derivative(quat, w), wdot])

    return rhs


@pytest.mark.parametrize("disturbed, products", [(False, False), (True, False), (False, True), (True, True)])
def test_geometric_centre_model_equals_centre_of_mass_model(disturbed, products):
    p = QuadrotorParams(x_cx=0.03, x_cy=-0.02, x_cz=0.015, m=1.2, J_x=0.016, J_y=0.014, J_z=0.008)
    if disturbed:  # wind-like force, a torque and linear drag
        p = p.with_values(
            ("f_ext_x", "f_ext_y", "f_ext_z", "tau_ext_x", "tau_ext_y", "tau_ext_z", "c_drag"), (0.8, -0.5, 0.3, 0.01, -0.02, 0.005, 0.4)
        )
    if products:  # a full inertia tensor about O_B (a 60 g ring at (0.3, 0.05, -0.1) m adds about these)
        p = SimpleNamespace(**asdict(p), J_xy=-9e-4, J_xz=1.8e-3, J_yz=3e-4)
    hover_u = p.m * p.g / (4 * p.k_f)

    def u_of_t(t):  # asymmetric open-loop inputs: the vehicle rolls, pitches and yaws
        return hover_u * np.array([1.0 + 0.02 * np.sin(3 * t), 1.0 - 0.015 * np.cos(2 * t), 1.0 + 0.01 * t, 0.99])

    q0 = quad.hover_state([0.0, 0.0, 1.0], yaw_rad=0.3)
    q0[10:13] = [0.2, -0.1, 0.3]
    q0[3:6] = [0.5, 0.0, -0.2]
    sol_O = solve_ivp(lambda t, q: quad.dynamics_np(q, u_of_t(t), p), (0, 1.5), q0, rtol=1e-11, atol=1e-12, dense_output=True)
    # the same initial condition expressed at the CoM: p_C = x + R c, v_C = v + R (ω × c)
    c = np.array([p.x_cx, p.x_cy, p.x_cz])
    R0 = Rotation.from_quat([*q0[7:10], q0[6]]).as_matrix()
    x0 = np.concatenate([q0[0:3] + R0 @ c, q0[3:6] + R0 @ np.cross(q0[10:13], c), q0[6:13]])
    sol_C = solve_ivp(_com_formulation_rhs(p, u_of_t), (0, 1.5), x0, rtol=1e-11, atol=1e-12, dense_output=True)
    for t in np.linspace(0, 1.5, 7):
        qO, xC = sol_O.sol(t), sol_C.sol(t)
        R = Rotation.from_quat([*xC[7:10], xC[6]]).as_matrix()
        np.testing.assert_allclose(qO[0:3], xC[0:3] - R @ c, atol=1e-8)  # O_B moves identically
        np.testing.assert_allclose(qO[6:13], xC[6:13], atol=1e-8)
    # and the motion is not trivial: it moved and rotated noticeably
    assert np.linalg.norm(sol_O.sol(1.5)[0:3] - q0[0:3]) > 0.5
    if products:  # the products matter: the diagonal body ends elsewhere
        p_diag = QuadrotorParams(**{k: v for k, v in vars(p).items() if k not in ("J_xy", "J_xz", "J_yz")})
        sol_d = solve_ivp(lambda t, q: quad.dynamics_np(q, u_of_t(t), p_diag), (0, 1.5), q0, rtol=1e-11, atol=1e-12)
        assert np.linalg.norm(sol_d.y[10:13, -1] - sol_O.sol(1.5)[10:13]) > 1e-2


def test_rotation_matrix_is_scale_invariant_and_orthonormal():
    q = np.array([0.9, 0.1, -0.3, 0.2])
    R1 = np.array(quad.rotation_matrix(tuple(q)))
    R2 = np.array(quad.rotation_matrix(tuple(3.0 * q)))
    np.testing.assert_allclose(R1, R2, atol=1e-14)
    np.testing.assert_allclose(R1 @ R1.T, np.eye(3), atol=1e-14)
    qn = q / np.linalg.norm(q)
    np.testing.assert_allclose(R1, Rotation.from_quat([*qn[1:], qn[0]]).as_matrix(), atol=1e-14)


@pytest.mark.parametrize(
    "kwargs", [dict(m=-1.0), dict(J_x=0.0), dict(k_f=float("nan")), dict(l=-0.2), dict(x_cx=float("inf"))]
)
def test_bad_parameters_raise(kwargs):
    with pytest.raises(ValueError, match="quadrotor parameter"):
        QuadrotorParams(**kwargs)


def test_bad_state_shape_raises():
    with pytest.raises(ValueError, match="shape"):
        quad.dynamics_np(np.zeros(12), np.zeros(4), QuadrotorParams())
