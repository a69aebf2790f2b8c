"""Known payloads (rings on the perch) and the thrust coefficient as calibration sources: their sensitivities are the
exact closed-loop derivatives (checked against finite differences of closed-loop rollouts that hover first), and a
flight that carries a known payload is measured from the centre that payload moves."""

from types import SimpleNamespace

import numpy as np
import pytest
from hover_trajectories import rest_to_rest, with_hover

from flightsamp.calibration.flights import flight_sensitivity
from flightsamp.calibration.sources import (
    PAYLOAD_PARAMETERS,
    RING_MASS_SOURCE,
    SHAPED_SOURCES,
    extend_uncertainty,
    flight_payload_rings,
    payload_direction,
    payload_step,
    settled_conditions,
)
from flightsamp.control.lee import LeeGains
from flightsamp.dynamics.params import QuadrotorParams, UncertainParameters
from flightsamp.logs.flight import Series
from flightsamp.optimize.base import attach_payload
from flightsamp.systems.quadrotor import quadrotor_lee

BASE = QuadrotorParams()
#: a small parametric model (mass ±2 %) so that the payload, not the thesis's wide tube, decides the fits here
SMALL_PARAMETRIC = UncertainParameters(("m",), np.array([BASE.m]), np.array([0.02 * BASE.m]))


def payload_model():
    """The closed loop with every parameter a point mass changes (the model flight_sensitivity builds for a payload)."""
    unc = UncertainParameters(PAYLOAD_PARAMETERS, BASE.vector(PAYLOAD_PARAMETERS), np.ones(len(PAYLOAD_PARAMETERS)))
    return quadrotor_lee(uncertainty=unc, nominal=BASE, integrator="rk3")


def loaded_vector(cl, mass_kg):
    """The closed loop's true-parameter vector with a point mass ``mass_kg`` at the perch tip."""
    loaded = attach_payload(BASE, mass_kg, np.array([0.5 * np.cos(np.pi / 4), 0.5 * np.sin(np.pi / 4), -0.0875]))
    return loaded.vector(cl.uncertainty.names)


def test_flight_payload_rings_reads_the_perch_experiments():
    assert flight_payload_rings("Perche/2Ring/2Ring_3") == 2
    assert flight_payload_rings("arena/Perche/1Ring/1Ring_0") == 1
    assert flight_payload_rings("Perche/0Ring/0Ring_5") == 0
    assert flight_payload_rings("rings1/Opti/Traj_2") == 0 and flight_payload_rings("window/RRTstar/Traj_0") == 0


def test_ring_mass_sensitivity_is_the_derivative_of_closed_loop_rollouts_that_hover_with_the_ring():
    """Σ_k Π_k ∂p_k/∂μ of the settled closed loop equals central differences of rollouts whose plant carries a ring of
    mass ±ε at the perch tip (controller on the nominal model) through the 10 s hover and the flight."""
    cl = payload_model()
    names = cl.uncertainty.names
    traj = rest_to_rest()
    res = cl.tubes(traj, settled_conditions(cl, traj, ("m", "x_cx", "x_cy", "x_cz")), store_sensitivity=True)
    d = payload_direction(BASE, 1, 0.0)
    column = sum(res.Pi[:, :, names.index(n)] * d[n] for n in PAYLOAD_PARAMETERS)
    long, k = with_hover(traj)
    eps = 1e-4
    sim = cl.simulate(long, np.stack([loaded_vector(cl, eps), loaded_vector(cl, -eps)]))
    fd = (sim.q[0, k:, :6] - sim.q[1, k:, :6]) / (2 * eps)
    assert np.max(np.abs(column[:, 2])) > 0.1   # a ring sags the hover: Δz ≈ −g/(m k_z) per kg
    np.testing.assert_allclose(column[:, :3], fd[:, :3], atol=1e-5 * np.max(np.abs(fd[:, :3])))
    np.testing.assert_allclose(column[:, 3:6], fd[:, 3:6], atol=1e-4 * np.max(np.abs(fd[:, 3:6])))
    # the direction at n rings is the chain rule of the loaded parameters (payload_step) in μ
    h = 1e-6
    for n_rings, mu in ((1, 0.0), (2, 0.03)):
        up, down = payload_step(BASE, n_rings, mu + h), payload_step(BASE, n_rings, mu - h)
        d = payload_direction(BASE, n_rings, mu)
        for n in PAYLOAD_PARAMETERS:
            assert d[n] == pytest.approx((up[n] - down[n]) / (2 * h), rel=1e-6, abs=1e-9), (n_rings, n)


def payload_flight(name, ring_kg):
    """A rest-to-rest flight whose plant carries rings of ``ring_kg`` in all at the perch tip through the hover and the
    flight (mocap = the simulated positions)."""
    cl = payload_model()
    traj = rest_to_rest()
    long, k = with_hover(traj)
    sim = cl.simulate(long, loaded_vector(cl, ring_kg)[None])
    return SimpleNamespace(name=name, desired=traj, mocap=Series(traj.time_s, {"pos": sim.q[0, k:, :3]}), controller=None)


def test_a_known_payload_moves_the_centre_and_its_range_covers_the_ring_mass_spread():
    groups = {**SHAPED_SOURCES, RING_MASS_SOURCE: (RING_MASS_SOURCE,)}
    kw = dict(parametric=SMALL_PARAMETRIC, groups=groups, settled=("f_ext_x", "f_ext_y", "f_ext_z"))
    flight = payload_flight("Perche/2Ring/2Ring_0", 2 * 0.03)
    known = flight_sensitivity(flight, LeeGains(), BASE, **kw)
    unknown = flight_sensitivity(flight, LeeGains(), BASE, payload_rings=0, **kw)
    assert known.payload_rings == 2 and unknown.payload_rings == 0
    # two rings of 30 g sag the hover by ≈ 2 cm and tilt it (≈ 2.6 cm in x, y); from the loaded centre only the
    # second-order rest is left
    assert np.max(np.abs(unknown.dev_m[:, 2])) > 0.015 and np.min(np.abs(unknown.dev_m[:, :2])) > 0.02
    assert np.max(np.abs(known.dev_m[:, 2])) < 0.1 * np.max(np.abs(unknown.dev_m[:, 2]))
    assert np.max(np.abs(known.dev_m)) < 0.2 * np.max(np.abs(unknown.dev_m))
    g = known.groups.index(RING_MASS_SOURCE)
    assert np.all(unknown.r2_unit[g] == 0) and np.max(known.r2_unit[g]) > 0
    # rings 10 g lighter each than the nominal: outside the parametric tube, inside with a ring range of 10 g
    light = flight_sensitivity(payload_flight("Perche/2Ring/2Ring_1", 2 * 0.02), LeeGains(), BASE, **kw)
    theta = np.zeros(len(groups))
    assert light.coverage(theta) < 0.5
    theta[g] = 0.011
    assert light.coverage(theta) == 1.0
    # the pseudo-source is no parameter: a plan's model is the parametric one plus the real sources
    unc = extend_uncertainty(SMALL_PARAMETRIC, BASE, {RING_MASS_SOURCE: 0.01, "f_ext_z": 0.1}, groups)
    assert unc.names == ("m", "f_ext_z")


def test_thrust_coefficient_sensitivity_is_the_derivative_of_rollouts_that_hover_with_it():
    """The settled ∂q/∂k_f equals central differences of rollouts with k_f ± ε through the hover and the flight; the
    voltage source is that column times the flight's battery voltage minus the reference (a k_f 3 % low sags the hover
    and the climb)."""
    from flightsamp.calibration.sources import BATTERY_REF_V, KF_VOLTAGE_SOURCE, THRUST_SOURCES

    unc = UncertainParameters(("m", "k_f"), BASE.vector(("m", "k_f")), np.array([0.02 * BASE.m, 1e-5]))
    cl = quadrotor_lee(uncertainty=unc, nominal=BASE, integrator="rk3")
    traj = rest_to_rest()
    res = cl.tubes(traj, settled_conditions(cl, traj, ("k_f",)), store_sensitivity=True)
    long, k = with_hover(traj)
    eps = 1e-3 * BASE.k_f
    P = np.tile(unc.nominal, (3, 1))
    P[0, 1] += eps
    P[1, 1] -= eps
    P[2, 1] *= 0.97
    sim = cl.simulate(long, P)
    fd = (sim.q[0, k:, :6] - sim.q[1, k:, :6]) / (2 * eps)
    col = res.Pi[:, :6, 1]
    np.testing.assert_allclose(col, fd, atol=1e-5 * np.max(np.abs(fd)))
    assert col[0, 2] > 0 and sim.q[2, k, 2] < traj.samples[0, 2] - 1e-3   # less thrust: the hover sags
    # the per-volt source of a flight flown at V̄ = V_ref + 0.4 V: the same column × 0.4
    flight = SimpleNamespace(name="w/X/Traj_0", desired=traj, mocap=Series(traj.time_s, {"pos": sim.q[2, k:, :3]}),
                             controller=None, motors=Series(traj.time_s, {"battery_v": np.full(len(traj), BATTERY_REF_V + 0.4)}))
    fs = flight_sensitivity(flight, LeeGains(), BASE, parametric=SMALL_PARAMETRIC, groups=THRUST_SOURCES,
                            settled=("f_ext_x", "f_ext_y", "f_ext_z", "k_f"))
    g, g0 = fs.groups.index(KF_VOLTAGE_SOURCE), fs.groups.index("k_f")
    np.testing.assert_allclose(fs.r2_unit[g], 0.16 * fs.r2_unit[g0], rtol=1e-9, atol=1e-30)
    np.testing.assert_allclose(np.sqrt(fs.r2_unit[g0][:, 2]), np.abs(res.Pi[:, 2, 1]), rtol=1e-9)
    # the 3 % thrust loss is inside the tube of a k_f range of 3.3 % (not of half of it), outside the parametric one
    theta = np.zeros(len(fs.groups))
    assert fs.coverage(theta) < 0.5
    theta[g0] = 0.033 * BASE.k_f   # (a few samples where ∂q/∂k_f crosses zero keep a second-order rest)
    assert fs.coverage(theta) >= 0.95 and fs.coverage(0.5 * theta) < 0.9
    no_battery = SimpleNamespace(**{**vars(flight), "motors": None})
    with pytest.raises(ValueError, match="battery voltage"):
        flight_sensitivity(no_battery, LeeGains(), BASE, parametric=SMALL_PARAMETRIC, groups=THRUST_SOURCES)


def test_phase_report_splits_the_samples_by_reference_speed():
    """Every sample falls in one phase of the reference speed; each phase's coverage and radius / RMS are those of its
    own samples (a flight calm in hover, rough in the fast transit)."""
    from flightsamp.calibration.crossval import PHASES, flight_phases, phase_report
    from flightsamp.calibration.flights import FlightSensitivity

    speed = np.array([0.0, 0.05, 0.3, 0.5, 1.0, 2.0])
    dev = np.array([[0.001] * 3, [0.001] * 3, [0.01] * 3, [0.01] * 3, [0.05] * 3, [0.03] * 3])
    f = FlightSensitivity("a/X/Traj_0", np.arange(6) * 0.05, dev, np.full((6, 3), 0.02**2), np.zeros((1, 6, 3)), ("f",),
                          ref_speed_m_s=speed)
    masks = flight_phases(f)
    assert set(masks) == set(PHASES) and np.all(sum(m.astype(int) for m in masks.values()) == 1)
    rep = phase_report([(f, np.zeros(1))])
    assert rep["hover"]["n_samples"] == 2 and rep["hover"]["coverage"] == 1.0
    assert rep["hover"]["mean_radius_over_rms_dev"] == pytest.approx(20.0)
    assert rep["transit"]["mean_radius_over_rms_dev"] == pytest.approx(2.0)
    assert rep["fast_transit"]["coverage"] == 0.0
    assert phase_report([(FlightSensitivity("b", f.time_s, dev, f.r2_param, f.r2_unit, ("f",)), np.zeros(1))]) == {}
