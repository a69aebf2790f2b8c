"""Shaped calibration: settled disturbances (exact sensitivity from the hover equilibrium), the linear-programming
range fit, the leave-one-out margin, and the command on the thesis's real flights."""

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hover_trajectories import rest_to_rest, simulated_flights, with_hover

from flightsamp.calibration.flights import flight_sensitivity
from flightsamp.calibration.ranges import fit_ranges, loo_margin
from flightsamp.calibration.sources import FITTED_PARAMETRIC_SOURCES, SHAPED_SOURCES, extend_uncertainty, settled_conditions
from flightsamp.control.lee import LeeGains
from flightsamp.dynamics.params import QuadrotorParams, UncertainParameters
from flightsamp.logs.flight import Series
from flightsamp.systems.quadrotor import quadrotor_lee

FLIGHTS = Path(__file__).resolve().parents[2] / "data" / "camp-flights"
SOURCES = {n: (n,) for n in ("f_ext_x", "f_ext_y", "f_ext_z", "c_drag", "x0", "y0", "vx0", "vy0")}
SETTLED = ("f_ext_x", "f_ext_y", "f_ext_z")
WIND_N = (0.6, 0.4, 0.3)
#: a small parametric model (mass ±2 %) so that the wind, not the thesis's wide parametric tube, explains x and y
SMALL_PARAMETRIC = UncertainParameters(("m",), np.array([QuadrotorParams().m]), np.array([0.02 * QuadrotorParams().m]))


def model():
    """The closed loop with the sources of these tests (the model flight_sensitivity builds: one kernel)."""
    base = QuadrotorParams()
    unc = extend_uncertainty(SMALL_PARAMETRIC, base, {g: 1.0 for g in SOURCES}, SOURCES)
    return quadrotor_lee(uncertainty=unc, nominal=base, integrator="rk3")


def wind_draws(cl, rng, n):
    """n true-parameter vectors of ``cl``: nominal, with a wind force drawn in the box |f| ≤ WIND_N."""
    P = np.tile(cl.uncertainty.nominal, (n, 1))
    for name, d in zip(SETTLED, WIND_N):
        P[:, cl.uncertainty.names.index(name)] = rng.uniform(-d, d, n)
    return P


def test_settled_sensitivity_is_the_derivative_of_flights_that_hover_in_the_disturbance_first():
    """Π from settled_conditions equals central differences of rollouts that hover 10 s with the disturbance and
    then fly (the vehicle reaches the disturbance's equilibrium before t0)."""
    cl = model()
    unc = cl.uncertainty
    traj = rest_to_rest()
    res = cl.tubes(traj, settled_conditions(cl, traj, ("f_ext_x", "f_ext_z")), store_sensitivity=True)
    long, n = with_hover(traj)
    eps = 1e-3
    for name in ("f_ext_x", "f_ext_z"):
        j = unc.names.index(name)
        P = np.tile(unc.nominal, (2, 1))
        P[0, j] += eps
        P[1, j] -= eps
        sim = cl.simulate(long, P)
        fd = (sim.q[0, n:, :6] - sim.q[1, n:, :6]) / (2 * eps)
        np.testing.assert_allclose(res.Pi[:, :6, j], fd, atol=1e-6, err_msg=name)
        # at t0 the position is already displaced by f/k_x (the equilibrium of the Lee loop)
        k = LeeGains().k_x[0 if name == "f_ext_x" else 2]
        assert res.Pi[0, 0 if name == "f_ext_x" else 2, j] == pytest.approx(1 / k, rel=1e-4)
    # unsettled columns keep the root conditions: the mass tube starts at zero, the offset at its unit direction
    assert np.all(res.Pi[0, :, unc.names.index("m")] == 0) and res.Pi[0, 0, unc.names.index("x0")] == 1.0


def test_settled_conditions_reject_a_moving_start():
    cl = model()
    from flightsamp.examples import quadrotor_figure_eight

    with pytest.raises(ValueError, match="starts at rest"):
        settled_conditions(cl, quadrotor_figure_eight(40), ("f_ext_x",))
    with pytest.raises(ValueError, match="cannot settle"):
        settled_conditions(cl, rest_to_rest(), ("x0",))


def synthetic_settled_flights(n, seed, goals=((2.0, 1.0, 0.5), (-1.5, 2.0, 0.0))):
    """Rest-to-rest flights simulated by the engine at the nominal parameters with a constant wind force drawn in
    the box |f| ≤ (0.6, 0.4, 0.3) N that already blows during the 10 s hover before the start; mocap = the
    simulated positions."""
    return simulated_flights(model(), wind_draws, n, seed, goals, "settled_{seed}_{i}_{b}")


def sens(flights, settled):
    return [flight_sensitivity(f, LeeGains(), QuadrotorParams(), parametric=SMALL_PARAMETRIC, groups=SOURCES, settled=settled)
            for f in flights]


def test_settled_model_recovers_the_wind_and_beats_the_zero_start_model():
    flights = synthetic_settled_flights(4, 5)
    held_out = synthetic_settled_flights(2, 6, goals=((1.0, -2.0, -0.5),))
    shaped, zero_start = sens(flights, SETTLED), sens(flights, ())
    fit = fit_ranges(shaped, 0.95)
    fit0 = fit_ranges(zero_start, 0.95)
    print("settled", {k: round(v, 3) for k, v in fit.ranges.items()}, fit.mean_radius_m, "zero-start", fit0.mean_radius_m)
    assert min(fit.parametric_coverage.values()) < 0.95 and min(fit.coverage.values()) >= 0.95
    # the wind is found on its axes, within its true ranges (the true ranges cover every draw: the fit needs no more)
    for name, true in zip(SETTLED, WIND_N):
        assert 0.3 * true < fit.ranges[name] <= 1.02 * true, (name, fit.ranges[name])
    assert fit.ranges["c_drag"] < 0.05 and fit.ranges["x0"] < 0.005
    # a tube that starts at the equilibrium follows these deviations: smaller than the zero-start sources need
    assert fit.mean_radius_m < 0.9 * fit0.mean_radius_m
    # flights it has not seen: the leave-one-out margin covers them
    robust = fit_ranges(shaped, 0.95, margin="loo")
    test = sens(held_out, SETTLED)
    cover = [f.coverage(robust.theta) for f in test]
    print("margin", robust.margin, "held-out coverage", cover, "plain fit", [f.coverage(fit.theta) for f in test])
    assert np.mean(cover) >= 0.9
    for f in shaped + test:  # never below the parametric tube
        assert np.all(f.radii(fit.theta) >= f.radii(np.zeros_like(fit.theta)) - 1e-15)


def test_lp_fit_is_no_wider_than_the_greedy_fit_and_the_loo_margin_covers_every_left_out_flight():
    flights = sens(synthetic_settled_flights(2, 7), SETTLED)
    lp, greedy = fit_ranges(flights, 0.95, method="lp"), fit_ranges(flights, 0.95, method="greedy")
    print("mean radius lp", lp.mean_radius_m, "greedy", greedy.mean_radius_m)
    assert min(lp.coverage.values()) >= 0.95 and min(greedy.coverage.values()) >= 0.95
    assert lp.mean_radius_m <= greedy.mean_radius_m * (1 + 1e-6)
    m = loo_margin(flights, 0.95)
    assert m >= 1.0
    for i, f in enumerate(flights):  # the definition: the others' ranges, scaled by m, hold the one left out
        theta = fit_ranges(flights[:i] + flights[i + 1 :], 0.95).theta
        assert f.coverage(theta * m) >= 0.95
    robust = fit_ranges(flights, 0.95, margin="loo")
    assert robust.margin == pytest.approx(m) and robust.mean_radius_m >= lp.mean_radius_m
    with pytest.raises(ValueError, match="margin"):
        fit_ranges(flights, 0.95, margin=0.5)


def test_calibrate_command_on_the_window_flights(tmp_path, capsys):
    from flightsamp import cli

    dirs = sorted(str(d) for d in FLIGHTS.glob("window/*/Traj_*"))
    if len(dirs) != 4:
        pytest.fail(f"the shared real flights are missing under {FLIGHTS}")
    out = tmp_path / "ranges.json"
    assert cli.main(["calibrate", *dirs, "--no-loo", "--parametric", "thesis", "--json", str(out)]) == 0
    rep = json.loads(out.read_text())
    assert rep["sources"] == "shaped" and rep["settled"] == ["f_ext_x", "f_ext_y", "f_ext_z"] and rep["method"] == "lp"
    assert set(rep["ranges"]) == set(SHAPED_SOURCES) and min(rep["coverage"].values()) >= 0.95
    assert rep["parametric_sources"] == "thesis" and rep["parametric_coverage"] == rep["parametric_coverage_on_time"]
    # the default model: the thesis's parametric sources fitted like the others (mass and CoM settled), no floor
    assert cli.main(["calibrate", *dirs, "--no-loo", "--json", str(out)]) == 0
    default = json.loads(out.read_text())
    assert default["parametric_sources"] == "fitted" and default["parametric"]["names"] == []
    assert set(default["ranges"]) == set(SHAPED_SOURCES) | set(FITTED_PARAMETRIC_SOURCES)
    assert default["settled"] == ["f_ext_x", "f_ext_y", "f_ext_z", "m", "x_cx", "x_cy"]
    assert min(default["coverage"].values()) >= 0.95 and set(default["parametric_coverage"].values()) == {0.0}
    assert default["parametric_coverage_on_time"] == rep["parametric_coverage_on_time"]   # the thesis's tubes alone
    # the first model has no fitted parametric sources: its default keeps the thesis's floor, and fitted is refused
    assert cli.main(["calibrate", *dirs[:2], "--sources", "legacy", "--no-loo", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["parametric_sources"] == "thesis"
    capsys.readouterr()
    assert cli.main(["calibrate", *dirs[:2], "--sources", "legacy", "--parametric", "fitted", "--no-loo"]) == 2
    assert "need a shaped source model" in capsys.readouterr().err
    assert cli.main(["calibrate", *dirs, "--margin", "0.5"]) == 2
    assert "--margin must be" in capsys.readouterr().err
    assert cli.main(["calibrate", *dirs[:2], "--margin", "loo"]) == 2
    assert cli.main(["calibrate", *dirs, "--reference-delays", "0.0123"]) == 2
    assert cli.main(["calibrate", *dirs, "--reference-delays", "0,0.02", "--no-loo", "--json", str(out)]) == 0
    rep = json.loads(out.read_text())
    assert rep["reference_delay_s"] in (0.0, 0.02) and min(rep["parametric_coverage_on_time"].values()) < 0.95


def test_reference_delay_is_found_on_flights_that_follow_their_reference_late():
    """Flights whose controller receives the reference 30 ms late (plus the settled wind): the pipeline picks 30 ms
    among 0-40 ms, and its nominal is the on-time nominal shifted by the delay."""
    from flightsamp.calibration.flights import delay_reference, resample_desired
    from flightsamp.calibration.ranges import calibrate_ranges, leave_one_out_calibration

    fine = rest_to_rest(dt=0.005)
    late = delay_reference(fine, 0.03)
    np.testing.assert_array_equal(late.samples[6:], fine.samples[:-6])
    np.testing.assert_array_equal(late.samples[:6], np.repeat(fine.samples[:1], 6, axis=0))
    with pytest.raises(ValueError, match="multiple"):
        delay_reference(fine, 0.0123)
    wind = model()
    on_time = wind.tubes(resample_desired(fine, 0.05)).q_n
    delayed = wind.tubes(resample_desired(delay_reference(fine, 0.05), 0.05)).q_n
    np.testing.assert_allclose(delayed[1:], on_time[:-1], atol=1e-12)  # nominal: at rest until the reference moves

    rng = np.random.default_rng(11)
    flights = []
    for i, goal in enumerate([(2.0, 1.0, 0.5), (-1.5, 2.0, 0.0), (1.0, -2.0, -0.5)]):
        traj = rest_to_rest(goal, dt=0.005)
        long, k = with_hover(resample_desired(delay_reference(traj, 0.03), 0.05))
        sim = wind.simulate(long, wind_draws(wind, rng, 2))
        t = traj.t0_s + 0.05 * np.arange(len(sim.q[0]) - k)
        flights += [SimpleNamespace(name=f"late_{i}_{b}", desired=traj, mocap=Series(t, {"pos": sim.q[b, k:, :3]}), controller=None)
                    for b in range(2)]
    cands = {tau: [flight_sensitivity(f, LeeGains(), QuadrotorParams(), parametric=SMALL_PARAMETRIC, groups=SOURCES,
                                      settled=SETTLED, reference_delay_s=tau) for f in flights]
             for tau in (0.0, 0.01, 0.02, 0.03, 0.04)}
    fit = calibrate_ranges(cands, 0.95)
    assert fit.reference_delay_s == 0.03 and fit.as_dict()["reference_delay_s"] == 0.03
    assert min(fit.coverage.values()) >= 0.95
    loo = leave_one_out_calibration(cands, 0.95)
    assert all(v["reference_delay_s"] == 0.03 for v in loo.values())


def test_calibrated_model_gives_the_engine_the_fitted_tubes():
    """Round trip: the model built from a fit (ranges, settled sources, delay) has, in the engine, exactly the radii
    the fit was made with."""
    from flightsamp.calibration.model import calibrated_tubes

    flights = synthetic_settled_flights(2, 8)
    sens_ = [flight_sensitivity(f, LeeGains(), QuadrotorParams(), parametric=SMALL_PARAMETRIC, groups=SOURCES, settled=SETTLED,
                                reference_delay_s=0.05) for f in flights]
    fit = fit_ranges(sens_, 0.95)
    assert fit.reference_delay_s == 0.05
    assert sum(v > 0 for v in fit.ranges.values()) >= 2
    for f, s in zip(flights, sens_):
        res, _ = calibrated_tubes(fit, f.desired, SMALL_PARAMETRIC, QuadrotorParams(), LeeGains(), groups=SOURCES)
        np.testing.assert_allclose(res.r_q[:, :3], s.radii(fit.theta), rtol=1e-9, atol=1e-12)
