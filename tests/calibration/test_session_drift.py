"""Session-drift centre: the OU (first-order Gauss–Markov) posterior of a flight's steady force bias from the training
flights' dates, checked against the hand formulas of the OU kernel; the tube it gives (centre moved by Σ Π_f b̂, the
posterior std in quadrature with the force ranges); the hyperparameters recovered from a simulated drift."""

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from flightsamp.calibration.flights import FlightSensitivity
from flightsamp.calibration.session import (
    BiasPosterior,
    SessionDrift,
    bias_posterior,
    fit_drift,
    fit_session,
    flight_bias,
    flight_day,
    ou_covariance,
    session_group_cross_validation,
    with_posterior,
)

CENTRE = ("f_ext_x", "f_ext_y", "f_ext_z")
GROUPS = (*CENTRE, "x0")
COL_M_PER_N = 0.05   # settled position per unit force, m/N (1 / k_x of the thesis's gains)


def drift1(tau=5.0, sigma=0.3, noise=0.05) -> SessionDrift:
    return SessionDrift(tau_days=tau, sigma_b=np.array([sigma]), noise=np.array([noise]))


def test_one_observation_simple_kriging_is_the_hand_formula():
    tau, s, n, mu, b, dt = 5.0, 0.3, 0.05, 0.1, 0.4, 2.0
    rho = np.exp(-dt / tau)
    p = bias_posterior(drift1(tau, s, n), [10.0], [[b]], 10.0 + dt, mean=[mu])
    w = rho * s**2 / (s**2 + n**2)
    assert p.mean[0] == pytest.approx(mu + w * (b - mu), rel=1e-12)
    assert p.std[0] ** 2 == pytest.approx(s**2 - rho**2 * s**4 / (s**2 + n**2) + n**2, rel=1e-12)


def test_one_observation_ordinary_kriging_adds_the_mean_uncertainty():
    tau, s, n, b, dt = 5.0, 0.3, 0.05, 0.4, 2.0
    rho = np.exp(-dt / tau)
    p = bias_posterior(drift1(tau, s, n), [10.0], [[b]], 10.0 + dt)
    v = s**2 + n**2
    assert p.mean[0] == pytest.approx(b, rel=1e-12)   # μ̂ = the only observation
    hand = v - (rho * s**2) ** 2 / v + (1 - rho * s**2 / v) ** 2 * v
    assert p.std[0] ** 2 == pytest.approx(hand, rel=1e-12)


def test_two_observations_match_the_kernel_matrix_formula_and_the_markov_screening():
    """Noise-free OU: the prediction beyond the later observation depends on it alone (Markov), its weight e^(−Δ/τ)."""
    tau, s = 4.0, 0.2
    d = SessionDrift(tau, np.array([s]), np.array([1e-9]))
    days, b = np.array([0.0, 3.0]), np.array([[0.1], [0.5]])
    p = bias_posterior(d, days, b, 5.0, mean=[0.0])
    assert p.mean[0] == pytest.approx(np.exp(-2.0 / tau) * 0.5, rel=1e-6)
    assert p.std[0] ** 2 == pytest.approx(s**2 * (1 - np.exp(-4.0 / tau)), rel=1e-6)
    K = ou_covariance(days, days, tau, s)
    k = ou_covariance(days, [5.0], tau, s)[:, 0]
    assert p.mean[0] == pytest.approx(k @ np.linalg.solve(K, b[:, 0]), rel=1e-6)


def test_far_from_every_training_flight_the_std_is_the_prior_and_on_their_day_about_the_noise():
    tau, s, n = 5.0, 0.3, 0.05
    rng = np.random.default_rng(0)
    days = np.concatenate([np.full(100, 20.0), np.full(100, 40.0)])
    b = rng.normal(0.2, n, (200, 1))
    d = drift1(tau, s, n)
    far = bias_posterior(d, days, b, 1e4, mean=[0.2])
    assert far.std[0] == pytest.approx(np.hypot(s, n), rel=1e-9) and far.mean[0] == pytest.approx(0.2, abs=1e-12)
    far_ok = bias_posterior(d, days, b, 1e4)   # ordinary kriging: the prior plus the GLS mean's variance
    assert np.hypot(s, n) < far_ok.std[0] < 1.5 * np.hypot(s, n)
    same = bias_posterior(d, days, b, 20.0)
    assert n <= same.std[0] < 1.03 * n
    assert same.mean[0] == pytest.approx(b[:100, 0].mean(), abs=3 * n / 10)
    mid = bias_posterior(d, days, b, 30.0)   # halfway between the two days: in between
    assert same.std[0] < mid.std[0] < far_ok.std[0]


def test_fit_drift_recovers_a_simulated_ou_drift():
    rng = np.random.default_rng(3)
    tau, s, n = 6.0, 0.3, 0.05
    t = np.sort(rng.uniform(0, 200, 40))
    z = [rng.normal(0, s)]
    for dt in np.diff(t):   # exact OU transition
        rho = np.exp(-dt / tau)
        z.append(rho * z[-1] + rng.normal(0, s * np.sqrt(1 - rho**2)))
    days = np.repeat(t, 3)
    b = 0.4 + np.repeat(z, 3) + rng.normal(0, n, len(days))
    d = fit_drift(days, b[:, None])
    assert tau / 2.5 < d.tau_days < tau * 2.5
    assert d.sigma_b[0] == pytest.approx(s, rel=0.4) and d.noise[0] == pytest.approx(n, rel=0.3)
    with pytest.raises(ValueError, match="at least 3"):
        fit_drift(days[:2], b[:2, None])


def test_the_profiled_likelihood_is_the_restricted_likelihood_at_its_best_variance():
    from flightsamp.calibration.session import _reml_profile

    rng = np.random.default_rng(1)
    days = np.sort(rng.uniform(0, 30, 12))
    b = rng.normal(0.3, 0.1, 12)

    def reml(s2, lam, tau=4.0):   # the restricted log likelihood from its definition, K = s2 (R + λ I)
        K = s2 * (ou_covariance(days, days, tau, 1.0) + lam * np.eye(12))
        Ki = np.linalg.inv(K)
        one = np.ones(12)
        mu = one @ Ki @ b / (one @ Ki @ one)
        r = b - mu
        return -0.5 * (r @ Ki @ r + np.linalg.slogdet(K)[1] + np.log(one @ Ki @ one) + 11 * np.log(2 * np.pi))

    ll, var = _reml_profile(days, b, 4.0, [0.1, 2.0])
    for k, lam in enumerate((0.1, 2.0)):
        assert ll[k] == pytest.approx(reml(var[k], lam), rel=1e-9)
        assert reml(var[k] * 1.01, lam) < ll[k] and reml(var[k] / 1.01, lam) < ll[k]   # σ̂² maximises it


def flight(name, bias_n, n=60, jitter=0.0, seed=0) -> FlightSensitivity:
    """A hovering flight whose deviation is the settled position of a constant force ``bias_n`` (3,) N (the column
    COL_M_PER_N on its own axis), plus white noise of ``jitter`` m."""
    rng = np.random.default_rng(seed)
    col = np.zeros((3, n, 3))
    for c in range(3):
        col[c, :, c] = COL_M_PER_N
    dev = np.einsum("c,cnk->nk", np.asarray(bias_n, dtype=float), col) + rng.normal(0, jitter, (n, 3))
    r2 = np.stack([col[c] ** 2 for c in range(3)] + [np.full((n, 3), 1e-6)])
    return FlightSensitivity(name=name, time_s=np.arange(n) * 0.05, dev_m=dev, r2_param=np.zeros((n, 3)), r2_unit=r2,
                             groups=GROUPS, settled=CENTRE, centre_sources=CENTRE, centre_unit=col)


def test_the_centre_moves_the_tube_by_the_settled_columns_times_the_predicted_bias():
    f = flight("e/a", [0.4, -0.2, 0.1])
    np.testing.assert_allclose(flight_bias(f), [0.4, -0.2, 0.1], atol=1e-12)
    post = BiasPosterior(mean=np.array([0.3, -0.1, 0.0]), std=np.array([0.1, 0.2, 0.05]))
    g = with_posterior(f, post)
    np.testing.assert_allclose(g.dev_m, f.dev_m - COL_M_PER_N * post.mean, atol=1e-15)
    assert g.centre_sources == () and g.centre_unit is None
    theta = np.array([0.2, 0.0, 0.1, 0.0])   # the force ranges add in quadrature with the posterior std
    np.testing.assert_allclose(g.radii(theta), np.broadcast_to(COL_M_PER_N * np.hypot(theta[:3], post.std), g.dev_m.shape),
                               rtol=1e-12)


def test_flight_day_is_the_epoch_date_and_a_log_without_one_is_refused():
    assert flight_day(SimpleNamespace(name="a", epoch_ns=int(19700 * 86400e9))) == pytest.approx(19700.0)
    for bad in (None, 0, float("nan")):
        with pytest.raises(ValueError, match="needs the flight's date"):
            flight_day(SimpleNamespace(name="a", epoch_ns=bad))


def drifting_experiments():
    """Experiments of 2 flights each on their own day; their common bias follows the date (x: +0.1 N on day 0 rising
    to +0.6 N by day 30), the flights scatter by 0.03 N (std) around it."""
    rng = np.random.default_rng(7)
    fl, days = [], {}
    for e, day in enumerate((0.0, 1.0, 15.0, 16.0, 29.0, 30.0)):
        level = np.array([0.1 + day / 60, -0.1, 0.05])
        for i in range(2):
            name = f"exp{e}/run{i}"
            fl.append(flight(name, level + rng.normal(0, 0.03, 3), jitter=0.002, seed=10 * e + i))
            days[name] = day
    return fl, days


def test_the_grouped_cross_validation_predicts_the_held_out_day_and_covers_it():
    fl, days = drifting_experiments()
    out = session_group_cross_validation({0.0: fl}, days, 0.95, margin="group-loo")
    # a flight's bias is a draw of the posterior: its tube holds most held-out flights, not every one
    assert out["flights_at_target"] >= len(fl) - 2
    for name, v in out["flights"].items():   # the predicted bias follows the date: within 3 std of the observed one
        assert abs(v["predicted_bias_N"][0] - v["observed_bias_N"][0]) <= 3 * v["posterior_std_N"][0], name
    # a centre that follows the date makes the tube narrower than the spread of the biases across the days
    spread = np.ptp([flight_bias(f)[0] for f in fl]) * COL_M_PER_N
    assert out["mean_radius_m"] < 0.5 * spread
    # a flight on a day far from every training flight gets the wide tube on the axis that drifts (x), never a
    # narrower one on the others
    fit = fit_session(fl, [days[f.name] for f in fl], 0.95, margin=1.0)
    near, far = fit.posterior(15.5), fit.posterior(400.0)
    assert far.std[0] > 3 * near.std[0] and np.all(far.std >= near.std)
    assert all(v["n_train_flights"] == len(fl) - 2 for v in out["groups"].values())
    with pytest.raises(ValueError, match="no date"):
        session_group_cross_validation({0.0: fl}, {}, 0.95)
    with pytest.raises(ValueError, match="centre sources"):
        flight_bias(dataclasses.replace(fl[0], centre_sources=(), centre_unit=None))


def test_a_new_day_hides_the_other_experiments_of_that_day_and_widens_the_tube():
    fl, days = drifting_experiments()
    fl = fl + [flight(f"same{i}/run0", flight_bias(f), seed=99 + i) for i, f in enumerate(fl[4:6])]
    days.update({f"same{i}/run0": 15.0 + 0.01 * i for i in range(2)})   # another experiment on day 15
    seen = session_group_cross_validation({0.0: fl}, days, 0.95, margin=1.0)
    new = session_group_cross_validation({0.0: fl}, days, 0.95, margin=1.0, hide_same_day=True)
    assert seen["groups"]["exp2"]["n_train_flights"] == len(fl) - 2
    assert new["groups"]["exp2"]["n_train_flights"] == len(fl) - 4   # its day's other experiment left out
    f = "exp2/run0"
    assert new["flights"][f]["posterior_std_N"][0] > 1.5 * seen["flights"][f]["posterior_std_N"][0]


def test_a_genom3_flight_is_dated_by_its_epoch_time_stamps():
    """window/SARRTstar/Traj_0 of the repository's flights was flown on 5 December 2023 at 09:46 UTC (its man.log)."""
    from pathlib import Path

    from flightsamp.logs.genom import read_genom_flight

    folder = Path(__file__).resolve().parents[2] / "data" / "camp-flights" / "window" / "SARRTstar" / "Traj_0"
    day = flight_day(read_genom_flight(folder))
    assert np.datetime64(int(round(day * 86400)), "s").astype("datetime64[m]") == np.datetime64("2023-12-05T09:46")
