"""A fitted centre: a nominal bias of settled forces fitted on the training flights moves the tubes' centre, the
ranges cover the spread around it (first order, exact settled sensitivities), and the ranges file carries it."""

import json

import numpy as np
import pytest
from hover_trajectories import simulated_flights, with_hover
from test_shaped_ranges import SETTLED, SMALL_PARAMETRIC, SOURCES, model

from flightsamp.calibration.crossval import group_cross_validation
from flightsamp.calibration.flights import FlightSensitivity, fit_centre, flight_sensitivity
from flightsamp.calibration.model import calibrated_tubes, ranges_file_fields, ranges_from_dict
from flightsamp.calibration.ranges import fit_ranges
from flightsamp.control.lee import LeeGains
from flightsamp.dynamics.params import QuadrotorParams

BIAS_N = np.array([0.5, -0.3, 0.25])   # the flights' common force, N (world ENU)
SPREAD_N = np.array([0.08, 0.06, 0.05])   # their run-to-run spread around it (box half-widths), N


def biased_flights(n, seed, goals=((2.0, 1.0, 0.5), (-1.5, 2.0, 0.0)), group="exp"):
    """Rest-to-rest flights simulated by the engine with a constant force BIAS_N ± SPREAD_N that already blows during
    the 10 s hover before the start; mocap = the simulated positions."""
    return simulated_flights(model(), _bias_draws, n, seed, goals, group + "{i}/run_{seed}_{b}")


def _bias_draws(cl, rng, n):
    """n true-parameter vectors of ``cl``: nominal, with a force BIAS_N ± SPREAD_N."""
    P = np.tile(cl.uncertainty.nominal, (n, 1))
    for c, name in enumerate(SETTLED):
        P[:, cl.uncertainty.names.index(name)] = BIAS_N[c] + rng.uniform(-SPREAD_N[c], SPREAD_N[c], n)
    return P


def sens(flights, centre=SETTLED):
    return [flight_sensitivity(f, LeeGains(), QuadrotorParams(), parametric=SMALL_PARAMETRIC, groups=SOURCES,
                               settled=SETTLED, centre=centre) for f in flights]


def test_centre_columns_are_the_signed_settled_sensitivities():
    f = sens(biased_flights(1, 1, goals=((2.0, 1.0, 0.5),)))[0]
    assert f.centre_sources == SETTLED and f.centre_unit.shape == (3, len(f.time_s), 3)
    for c, name in enumerate(SETTLED):
        np.testing.assert_allclose(f.centre_unit[c] ** 2, f.r2_unit[f.groups.index(name)], rtol=1e-12, atol=1e-18)
    k = LeeGains().k_x   # at the start (hover) a force f moves the position by f / k_x on its own axis
    assert f.centre_unit[0, 0, 0] == pytest.approx(1 / k[0], rel=1e-4) and f.centre_unit[2, 0, 2] == pytest.approx(1 / k[2], rel=1e-4)
    with pytest.raises(ValueError, match="not settled"):
        flight_sensitivity(biased_flights(1, 1, goals=((2.0, 1.0, 0.5),))[0], LeeGains(), QuadrotorParams(),
                           parametric=SMALL_PARAMETRIC, groups=SOURCES, settled=("f_ext_x",), centre=("f_ext_z",))


def test_fitted_centre_recovers_the_common_force_and_its_ranges_cover_the_spread():
    flights = sens(biased_flights(3, 2))
    centre = fit_centre(flights)
    np.testing.assert_allclose(centre, BIAS_N, atol=0.6 * SPREAD_N.max())
    fit = fit_ranges(flights, 0.95)
    plain = fit_ranges(sens(biased_flights(3, 2), centre=()), 0.95)
    assert fit.centre == pytest.approx(dict(zip(SETTLED, centre)))
    assert plain.centre == {}
    assert min(fit.coverage.values()) >= 0.95 and min(plain.coverage.values()) >= 0.95
    # the ranges only need the spread around the centre: the nominal-centred model needs the bias itself
    for c, name in enumerate(SETTLED):
        assert fit.ranges[name] <= 2.05 * SPREAD_N[c] < plain.ranges[name], (name, fit.ranges[name], plain.ranges[name])
    assert fit.mean_radius_m < 0.5 * plain.mean_radius_m
    # the coverage is measured from the centre: the same flights from the nominal lie mostly outside these ranges
    assert min(f.coverage(fit.theta) for f in flights) < 0.5
    assert min(f.centred(centre).coverage(fit.theta) for f in flights) >= 0.95


def test_the_calibrated_tubes_centre_is_the_hovered_closed_loop_with_the_fitted_force():
    """Finite difference: the centre shift equals, to first order, the nominal closed loop with the fitted force that
    hovered in it before the start (the rollouts the settled sensitivity differentiates)."""
    flights = biased_flights(2, 3, goals=((2.0, 1.0, 0.5),))
    fit = fit_ranges(sens(flights), 0.95)
    traj = flights[0].desired
    res, cl = calibrated_tubes(fit, traj, SMALL_PARAMETRIC, QuadrotorParams(), LeeGains(), groups=SOURCES)
    nominal, _ = calibrated_tubes(fit_ranges(sens(flights, centre=()), 0.95), traj, SMALL_PARAMETRIC, QuadrotorParams(),
                                  LeeGains(), groups=SOURCES)
    long, k = with_hover(traj)
    for eps in (0.01, 0.02):   # the shift is linear in the force: (q(d̄ ε) − q(0)) / ε → Π d̄
        P = np.tile(cl.uncertainty.nominal, (2, 1))
        for name, v in fit.centre.items():
            P[0, cl.uncertainty.names.index(name)] += eps * v
        sim = cl.simulate(long, P)
        fd = (sim.q[0, k:, :3] - sim.q[1, k:, :3]) / eps
        np.testing.assert_allclose(res.q_n[:, :3] - nominal.q_n[:, :3], fd, atol=2e-4 + 0.02 * np.abs(fd).max())
    # the radii are the fit's: the centre moves, the tube keeps its size
    s = sens(flights)[0]
    np.testing.assert_allclose(res.r_q[:, :3], s.radii(fit.theta), rtol=1e-9, atol=1e-12)
    # the fit's coverage of a flight it was fitted on, from the moved centre
    dev = flights[0].mocap["pos"] - res.q_n[:, :3]
    assert np.mean(np.all(np.abs(dev) <= res.r_q[:, :3], axis=1)) == pytest.approx(fit.coverage[flights[0].name])


def test_ranges_file_carries_the_centre_and_reads_version_1():
    flights = sens(biased_flights(2, 4, goals=((2.0, 1.0, 0.5),)))
    fit = fit_ranges(flights, 0.95)
    d = json.loads(json.dumps({**ranges_file_fields(SOURCES, SMALL_PARAMETRIC, QuadrotorParams(), LeeGains(), 0.05, "rk3"),
                               **fit.as_dict()}))
    assert d["version"] == 2 and set(d["centre"]) == set(SETTLED)
    m = ranges_from_dict(d)
    assert m.fit.centre == pytest.approx(fit.centre)
    v1 = {k: v for k, v in d.items() if k != "centre"} | {"version": 1}
    assert ranges_from_dict(v1).fit.centre == {}   # a version-1 file: the nominal centre, as before
    with pytest.raises(ValueError, match="centre"):
        ranges_from_dict({**d, "centre": {"c_drag": 0.1}})
    with pytest.raises(ValueError, match="centre"):
        ranges_from_dict({**d, "centre": {"f_ext_x": float("nan")}})


def test_group_cv_fits_the_centre_on_the_training_groups_only():
    """A held-out group's own bias cannot move its fold's centre."""
    rng = np.random.default_rng(0)
    t = np.linspace(0, 5, 60)
    out = []
    for g, bias in (("a/X", 0.02), ("a/Y", 0.025), ("b/X", 0.018), ("b/Y", 0.022)):
        for r in range(2):
            dev = np.full((60, 3), bias) + rng.normal(0, 0.002, (60, 3))
            out.append(FlightSensitivity(name=f"{g}/run{r}", time_s=t, dev_m=dev, r2_param=np.full((60, 3), 1e-6),
                                         r2_unit=np.ones((1, 60, 3)), groups=("f_ext_x",), settled=("f_ext_x",),
                                         centre_sources=("f_ext_x",), centre_unit=np.ones((1, 60, 3))))
    cv = group_cross_validation({0.0: out}, 0.9)
    for v in cv.groups.values():
        train = [f for f in out if f.name in v["train_flights"]]
        assert v["centre"]["f_ext_x"] == pytest.approx(np.mean([f.dev_m.mean() for f in train]))
        assert v["ranges"]["f_ext_x"] < 0.01   # the spread around the training centre, not the bias of ≈ 2 cm


def test_observed_start_centres_each_flight_on_the_force_its_first_hover_shows():
    from flightsamp.calibration.flights import observe_start

    flights = sens(biased_flights(2, 5, goals=((2.0, 1.0, 0.5),)))
    for f in flights:
        o = observe_start(f, 0.2)
        assert o.n_excluded == int(np.sum(f.time_s - f.time_s[0] <= 0.2 + 1e-9)) == 5
        assert len(o.flight.time_s) == len(f.time_s) - o.n_excluded and o.flight.centre_sources == ()
        # each flight's own force (BIAS_N ± SPREAD_N), read from its hover: within the spread's share of a mm
        assert np.all(np.abs(o.centre - BIAS_N) <= SPREAD_N + 1e-3)
        np.testing.assert_allclose(o.flight.dev_m, (f.dev_m - f.centre_shift(o.centre))[o.n_excluded:])
        # the flight flies in that constant force: from the observed centre, what is left is the first-order residue
        assert np.abs(o.flight.dev_m).max() < 0.1 * np.abs(f.dev_m).max()
    fit = fit_ranges([observe_start(f).flight for f in flights], 0.95)
    assert fit.centre == {} and max(fit.ranges[n] for n in SETTLED) < SPREAD_N.min()
    with pytest.raises(ValueError, match="centre sources"):
        observe_start(sens(biased_flights(1, 5, goals=((2.0, 1.0, 0.5),)), centre=())[0])


def test_fitted_parametric_sources_replace_the_thesis_floor_and_start_settled():
    from flightsamp.calibration.sources import FITTED_PARAMETRIC_SOURCES, no_parametric, with_fitted_parametric

    groups, settled = with_fitted_parametric(SOURCES, SETTLED)
    assert set(FITTED_PARAMETRIC_SOURCES) <= set(groups) and {"m", "x_cx", "x_cy"} <= set(settled)
    fl = biased_flights(1, 6, goals=((2.0, 1.0, 0.5),))[0]
    f = flight_sensitivity(fl, LeeGains(), QuadrotorParams(), parametric=no_parametric(), groups=groups, settled=settled)
    thesis = flight_sensitivity(fl, LeeGains(), QuadrotorParams(), parametric=SMALL_PARAMETRIC, groups=SOURCES,
                                settled=SETTLED)
    assert np.all(f.r2_param == 0) and np.all(thesis.r2_param[1:, 2] > 0)   # no floor: every range is fitted
    # a mass error is already a steady z offset at t0 (the hover before the start): Δz = −Δm g / k_z
    g, k_z = 9.81, LeeGains().k_x[2]
    assert np.sqrt(f.r2_unit[f.groups.index("m"), 0, 2]) == pytest.approx(g / k_z, rel=2e-3)
    assert f.r2_unit[f.groups.index("J_x"), 0].max() == 0   # the inertia does not move the hover: zero at t0
    fit = fit_ranges([f], 0.95)
    assert min(fit.coverage.values()) >= 0.95
    # the engine's tubes of the fitted model (no thesis floor, mass and CoM settled) are the fit's radii
    res, _ = calibrated_tubes(fit, fl.desired, no_parametric(), QuadrotorParams(), LeeGains(), groups=groups)
    np.testing.assert_allclose(res.r_q[:, :3], f.radii(fit.theta), rtol=1e-9, atol=1e-12)


def test_lp_fit_with_calm_samples_and_a_weak_source_is_not_declared_infeasible():
    """Without a parametric floor, near-zero deviations make a source's column scale huge; the LP's rows are scaled so
    that the samples the source barely moves still read as constraints (they need θ = 5 cm / 1 mm per unit = 50)."""
    n = 40
    dev = np.zeros((n, 3))
    dev[:20], dev[20:] = 1e-6, 0.05   # calm samples, then a 5 cm deviation
    unit = np.zeros((1, n, 3))
    unit[0, :20], unit[0, 20:] = 1.0, 1e-3   # 1 m per unit at first, 1 mm per unit later
    f = FlightSensitivity(name="a", time_s=np.arange(n) * 0.05, dev_m=dev, r2_param=np.zeros((n, 3)), r2_unit=unit**2,
                          groups=("g",))
    fit = fit_ranges([f], 0.95)
    assert fit.ranges["g"] == pytest.approx(50.0, rel=1e-4) and fit.coverage["a"] == 1.0


def test_calibrate_source_models_of_parametric_and_centre():
    from flightsamp.calibration.sources import CENTRE_SOURCES, FITTED_PARAMETRIC_SOURCES
    from flightsamp.calibration.sources import source_model as _source_model

    default = _source_model("shaped")
    assert "parametric" not in default and "centre" not in default   # the defaults: thesis δp, nominal centre
    m = _source_model("payload", "fitted", "fitted")
    assert set(FITTED_PARAMETRIC_SOURCES) <= set(m["groups"]) and "ring_mass_kg" in m["groups"]
    assert m["parametric"].names == () and m["centre"] == CENTRE_SOURCES and set(CENTRE_SOURCES) <= set(m["settled"])
    with pytest.raises(ValueError, match="legacy"):
        _source_model("legacy", "fitted")
    with pytest.raises(ValueError, match="unknown source model"):
        _source_model("nonsense")
    with pytest.raises(ValueError, match="unknown parametric model 'fited'"):
        _source_model("shaped", "fited")
    with pytest.raises(ValueError, match="unknown centre"):
        _source_model("shaped", "thesis", "middle")


def test_calibrate_source_choices_are_the_source_sets():
    """The CLI spells ``--sources``'s choices out (its parser imports no numerics): they are SOURCE_SETS's keys."""
    from flightsamp.calibration.sources import SOURCE_SETS, source_model
    from flightsamp.cli.calibrate import CENTRE_CHOICES, PARAMETRIC_CHOICES, SOURCE_CHOICES

    assert SOURCE_CHOICES == tuple(SOURCE_SETS)
    for parametric in PARAMETRIC_CHOICES:   # every --parametric/--centre choice is a model the library knows
        for centre in CENTRE_CHOICES:
            source_model("shaped", parametric, centre)
