"""Ring catching: the payload physics and the catch detection."""

import numpy as np
import pytest
from flightsamp.sim import kernels
from flightsamp.sim.rigid_body import attach_point_mass, body_vector, dynamics
from flightsamp.sim.simulator import SimConfig, Simulator

from flightsamp.dynamics.params import QuadrotorParams
from flightsamp.trajectory import DesiredTrajectory
from flightsamp.worlds.rings import ring_desired_state
from flightsamp.worlds.schema import Perch, Ring

TIP = Perch().tip_body_m


def test_attached_mass_moves_the_mass_com_and_inertia():
    b0 = body_vector(QuadrotorParams())
    mr = 0.05
    b = attach_point_mass(b0, mr, TIP)
    assert b[0] == pytest.approx(1.113 + 0.05)
    np.testing.assert_allclose(b[1:4], mr * TIP / (1.113 + mr))  # c' = (m·0 + m_r t) / (m + m_r)
    # inertia about O_B of the point mass: m_r (|t|² I − t tᵀ), added to the diagonal J
    J = np.diag(b0[4:7]) + mr * (TIP @ TIP * np.eye(3) - np.outer(TIP, TIP))
    np.testing.assert_allclose(b[4:10], [J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2]])
    out = b0.copy()
    kernels.build().attach(out, mr, TIP)  # the driver's in-place version is the same
    np.testing.assert_allclose(out, b, rtol=1e-14)


def test_point_mass_weight_tilts_the_body_as_a_rigid_body_should():
    # at rest, level, hover thrust of the composite: the weight of the mass at the tip pitches/rolls the body
    mr = 0.05
    b = attach_point_mass(body_vector(QuadrotorParams()), mr, TIP)
    q = np.zeros(13)
    q[6] = 1.0
    u = np.full(4, b[0] * 9.81 / (4 * b[10]))
    qdot = np.array(dynamics(q, u, b))
    # about the composite CoM the weight has no moment; the thrust acts at O_B, so the net moment is
    # c' × (−f e₃) with f = (m + m_r) g: η = J_c⁻¹ (−c' × f e₃)
    c = b[1:4]
    Jc = np.array([[b[4], b[7], b[8]], [b[7], b[5], b[9]], [b[8], b[9], b[6]]]) + b[0] * (np.outer(c, c) - c @ c * np.eye(3))
    eta = np.linalg.solve(Jc, np.cross(c, [0.0, 0.0, -b[0] * 9.81]))
    np.testing.assert_allclose(qdot[10:13], eta, rtol=1e-10, atol=1e-12)


def _through_ring(offset_m: float, speed=0.5, n=60, dt=0.05):
    ring = Ring("r", np.array([0.0, 0.0, 1.2]), np.array([1.0, 0.0, 0.0]), 0.02, 0.034, 0.01, (0.01, 0.05), speed)
    perch = Perch()
    q_ring = ring_desired_state(ring, perch)
    t = dt * np.arange(n) - 1.5
    rows = np.tile(q_ring, (n, 1))
    rows[:, 0] += speed * t
    rows[:, 1] += offset_m
    return ring, perch, DesiredTrajectory(rows, dt)


def test_a_ring_is_caught_when_the_tip_crosses_inside_and_its_mass_joins_from_then_on():
    ring, perch, traj = _through_ring(0.0)
    p = QuadrotorParams()
    sim = Simulator(p, config=SimConfig(), rings=(ring,), perch=perch)
    bodies = sim.bodies_from_params([p, p])
    res = sim.run(traj, bodies, ring_mass_kg=[[0.04], [0.0]])
    t_catch = res.ring_caught_s[0, 0]
    assert 1.4 < t_catch < 1.7  # the desired tip reaches the ring at t = 1.5 s
    assert res.ring_miss_m[0, 0] < 0.02
    np.testing.assert_allclose(res.bodies_final[0], attach_point_mass(bodies[0], 0.04, perch.tip_body_m))
    before = res.time_s < t_catch - 1e-9
    np.testing.assert_array_equal(res.q[0, before], res.q[1, before])  # identical until the catch
    assert np.abs(res.q[0, -1, :3] - res.q[1, -1, :3]).max() > 1e-3  # the payload changes the flight after it


def test_a_ring_is_missed_when_the_tip_passes_outside():
    ring, perch, traj = _through_ring(0.05)
    sim = Simulator(QuadrotorParams(), rings=(ring,), perch=perch)
    res = sim.run(traj, sim.bodies_from_params([QuadrotorParams()]))
    assert np.isnan(res.ring_caught_s[0, 0])
    assert res.ring_miss_m[0, 0] == pytest.approx(0.05, abs=0.01)
    np.testing.assert_array_equal(res.bodies_final[0], sim.bodies_from_params([QuadrotorParams()])[0])
