"""Calibration of tubes from logs: synthetic flights with known sources, then the thesis's real flights."""

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from flightsamp.calibration.flights import flight_sensitivity
from flightsamp.calibration.gains import identify_gains
from flightsamp.calibration.ranges import fit_ranges, leave_one_out
from flightsamp.control.lee import LeeGains
from flightsamp.dynamics.params import QuadrotorParams, UncertainParameters, chapter6_uncertainty
from flightsamp.examples import quadrotor_figure_eight
from flightsamp.logs.flight import Series
from flightsamp.systems.quadrotor import quadrotor_lee

FLIGHTS = Path(__file__).resolve().parents[2] / "data" / "camp-flights"
GROUPS = {"pos0_m": ("x0", "y0", "z0"), "vel0_m_s": ("vx0", "vy0", "vz0"), "force_xy_N": ("f_ext_x", "f_ext_y")}


def synthetic_flights(n, seed, with_extra_sources):
    """Flights of the figure of eight simulated by the engine (RK3) with drawn true parameters and, when asked,
    drawn initial offsets and wind-like forces: mocap = the simulated positions."""
    base = QuadrotorParams()
    par = chapter6_uncertainty(base)
    if with_extra_sources:
        names = par.names + ("x0", "y0", "z0", "vx0", "vy0", "f_ext_x", "f_ext_y")
        delta = np.r_[par.delta, 0.04, 0.04, 0.04, 0.1, 0.1, 0.5, 0.5]
        unc = UncertainParameters(names, np.zeros(len(names)) + np.r_[par.nominal, np.zeros(7)], delta)
    else:
        unc = par
    cl = quadrotor_lee(uncertainty=unc, nominal=base, integrator="rk3")
    traj = quadrotor_figure_eight(120)
    P = unc.sample_ellipsoid(np.random.default_rng(seed), n)
    sim = cl.simulate(traj, P)
    return [
        SimpleNamespace(name=f"synthetic_{seed}_{b}", desired=traj, mocap=Series(traj.time_s, {"pos": sim.q[b, :, :3]}), controller=None)
        for b in range(n)
    ]


def sensitivities(flights):
    return [flight_sensitivity(f, LeeGains(), QuadrotorParams(), groups=GROUPS) for f in flights]


def test_parametric_only_flights_need_no_extra_ranges():
    sens = sensitivities(synthetic_flights(4, 1, with_extra_sources=False))
    fit = fit_ranges(sens, 0.95)
    assert all(v == 0.0 for v in fit.ranges.values()), fit.ranges
    assert min(fit.parametric_coverage.values()) >= 0.95


def test_calibration_recovers_ranges_that_cover_unseen_flights_and_never_shrinks_tubes():
    train = sensitivities(synthetic_flights(8, 2, with_extra_sources=True))
    fit = fit_ranges(train, 0.95)
    assert min(fit.parametric_coverage.values()) < 0.95  # the thesis's tubes do not hold these flights
    assert min(fit.coverage.values()) >= 0.95
    print("ranges", fit.ranges)
    assert sum(v > 0 for v in fit.ranges.values()) >= 1
    # not inflated: no wider on average than the tubes of the true source ranges (sources can stand in for
    # each other, so single ranges need not match the true ones)
    true_theta = np.array([0.04, 0.1, 0.5])
    fitted = np.mean([f.radii(fit.theta).mean() for f in train])
    true = np.mean([f.radii(true_theta).mean() for f in train])
    print(f"mean radius fitted {fitted:.4f} m vs true-range tubes {true:.4f} m")
    assert fitted <= 1.1 * true
    test = sensitivities(synthetic_flights(6, 3, with_extra_sources=True))
    cover = [f.coverage(fit.theta) for f in test]
    print("held-out coverage", np.round(cover, 3), "ranges", fit.ranges)
    assert np.mean(cover) >= 0.9
    for f in train + test:
        assert np.all(f.radii(fit.theta) >= f.radii(np.zeros_like(fit.theta)) - 1e-15)
    loo = leave_one_out(train[:4], 0.95)
    assert set(loo) == {f.name for f in train[:4]}


def test_real_flights_gains_and_ranges():
    from flightsamp.logs.genom import read_genom_flight

    dirs = sorted(FLIGHTS.glob("*/*/Traj_*"))
    if not dirs:
        pytest.fail(f"the shared real flights are missing under {FLIGHTS}")
    flights = [read_genom_flight(d) for d in dirs]
    ident = identify_gains(flights)
    # the attitude gains of the onboard controller are the thesis's (k_R 4.6/4.6/0.8, k_ω 0.5/0.5/0.08) within 10 %
    np.testing.assert_allclose(ident.gains.k_R, (4.6, 4.6, 0.8), rtol=0.1)
    np.testing.assert_allclose(ident.gains.k_omega, (0.5, 0.5, 0.08), rtol=0.1)
    assert min(ident.torque_r2) > 0.9 and 1.0 < ident.mass_feedforward_kg < 1.3
    sens = [flight_sensitivity(f, LeeGains(), QuadrotorParams()) for f in flights]
    fit = fit_ranges(sens, 0.95)
    assert min(fit.parametric_coverage.values()) < 0.6  # the thesis's tubes (measured 0.49-0.94)
    assert min(fit.coverage.values()) >= 0.95
