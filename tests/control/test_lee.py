"""The Lee controller's parts (flightsamp.control.lee): outer loop (position → thrust, R_d), inner loop (attitude →
torques), and their composition, the controller the core engine traces."""

import math

import numpy as np
import pytest

from flightsamp.control.lee import LeeGains, lee_control, lee_inner, lee_outer, lee_torque, limit_tilt
from flightsamp.dynamics.params import QuadrotorParams
from flightsamp.dynamics.quadrotor import allocation, hover_state, rotation_matrix


def _random_state(rng):
    q = rng.normal(size=13)
    q[6:10] /= np.linalg.norm(q[6:10])
    return q, rng.normal(size=11)


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5])
def test_hover_at_the_reference_asks_for_the_weight_and_no_torque(yaw):
    p, g = QuadrotorParams(), LeeGains()
    q = hover_state((1.0, -2.0, 1.5), yaw)
    qd = np.zeros(11)
    qd[0:3] = (1.0, -2.0, 1.5)
    qd[9] = yaw
    out = lee_outer(q, qd, p, g.vector())
    assert out.thrust_n == pytest.approx(p.m * p.g, rel=1e-14)
    assert np.allclose(np.array(out.R_d), rotation_matrix(tuple(q[6:10])), atol=1e-15)
    R = rotation_matrix(tuple(q[6:10]))
    assert np.allclose(lee_torque(R, q[10:13], out.R_d, g.k_R, g.k_omega), 0.0, atol=1e-15)
    u = np.array(lee_control(q, qd, p, g.vector()))
    assert np.allclose(u, p.m * p.g / (4 * p.k_f), rtol=1e-12)          # four equal rotors carry the weight
    f, tau = allocation(tuple(u), p.l, p.k_f, p.k_tau)
    assert f == pytest.approx(p.m * p.g, rel=1e-12) and np.allclose(tau, 0.0, atol=1e-12)


def test_attitude_error_is_zero_at_the_desired_attitude_and_only_rate_damping_remains():
    rng = np.random.default_rng(7)
    g = LeeGains()
    for _ in range(50):
        R = rotation_matrix(tuple(rng.normal(size=4)))
        omega = rng.normal(size=3)
        assert np.allclose(lee_torque(R, (0.0, 0.0, 0.0), R, g.k_R, g.k_omega), 0.0, atol=1e-15)
        assert np.allclose(lee_torque(R, omega, R, g.k_R, g.k_omega), -np.array(g.k_omega) * omega, atol=1e-14)


def test_attitude_error_grows_as_the_rotation_vector_near_the_desired_attitude():
    """Finite difference of e_R = ½ (R_dᵀR − RᵀR_d)^∨ in the angle θ of R = R_d exp(θ [a]×): de_R/dθ at 0 is the unit
    axis a (body frame), so τ ≈ −k_R θ a: the restoring torque turns the body back about the axis it was turned."""
    rng = np.random.default_rng(11)
    k_R, zero = (1.0, 1.0, 1.0), (0.0, 0.0, 0.0)
    for _ in range(10):
        Rd = rotation_matrix(tuple(rng.normal(size=4)))
        a = rng.normal(size=3)
        a /= np.linalg.norm(a)
        h = 1e-6
        for th, sign in ((h, 1.0), (-h, -1.0)):
            half = 0.5 * th
            dq = (math.cos(half), *(math.sin(half) * a))
            R = np.array(Rd) @ rotation_matrix(dq)
            e_R = -np.array(lee_torque(R, zero, Rd, k_R, (1.0, 1.0, 1.0)))
            assert np.allclose(e_R / th, a, atol=1e-6), sign


def test_outer_then_inner_is_the_engine_controller_bit_for_bit():
    """The bridge (lee_outer) + SIL vehicle (lee_inner) split gives exactly the controller the core engine traces."""
    rng = np.random.default_rng(3)
    p = QuadrotorParams()
    for _ in range(200):
        g = LeeGains.from_vector(rng.uniform(0.05, 30.0, size=12))
        q, qd = _random_state(rng)
        out = lee_outer(q, qd, p, g.vector())
        assert not out.tilt_limited
        split = lee_inner(q[6:10], q[10:13], out.R_d, out.thrust_n, p, g.k_R, g.k_omega)
        assert np.array_equal(np.array(split), np.array(lee_control(q, qd, p, g.vector())))


def test_desired_axes_are_orthonormal_and_thrust_is_along_b3():
    rng = np.random.default_rng(5)
    p, g = QuadrotorParams(), LeeGains()
    for _ in range(100):
        q, qd = _random_state(rng)
        out = lee_outer(q, qd, p, g.vector())
        Rd = np.array(out.R_d)
        assert np.allclose(Rd.T @ Rd, np.eye(3), atol=1e-12) and np.linalg.det(Rd) == pytest.approx(1.0, abs=1e-12)
        e_x, e_v = q[0:3] - qd[0:3], q[3:6] - qd[3:6]
        F = -np.array(g.k_x) * e_x - np.array(g.k_v) * e_v + p.m * (qd[6:9] + [0.0, 0.0, p.g])
        assert np.allclose(Rd[:, 2], F / np.linalg.norm(F), atol=1e-12)
        R = rotation_matrix(tuple(q[6:10]))
        assert out.thrust_n == pytest.approx(F @ np.array(R)[:, 2], rel=1e-12, abs=1e-12)


def _tilt_deg(F):
    return math.degrees(math.atan2(math.hypot(F[0], F[1]), F[2]))


def test_tilt_limit_keeps_lift_first_and_leaves_small_tilts_alone():
    rng = np.random.default_rng(3)
    lim, lift = math.radians(45.0), 0.3
    for _ in range(500):
        F = tuple(rng.normal(scale=8.0, size=3))
        G, limited = limit_tilt(F, lim, lift)
        assert _tilt_deg(G) <= 45.0 + 1e-9 and G[2] >= lift
        if F[2] >= lift and _tilt_deg(F) <= 45.0:
            assert G == F and not limited
        else:
            assert limited
            if F[2] >= lift:
                assert G[2] == F[2]          # the vertical component is kept; only the horizontal part shrinks
            assert math.atan2(G[1], G[0]) == pytest.approx(math.atan2(F[1], F[0]), abs=1e-12) or math.hypot(F[0], F[1]) == 0


def test_tilt_limited_outer_loop_stays_within_the_limit():
    rng = np.random.default_rng(9)
    p, g = QuadrotorParams(), LeeGains()
    lim = math.radians(30.0)
    for _ in range(100):
        q, qd = _random_state(rng)
        q[0:3] *= 5.0
        out = lee_outer(q, qd, p, g.vector(), max_tilt_rad=lim)
        assert math.acos(min(1.0, out.b3[2])) <= lim + 1e-9
