"""Session-drift centre: the steady force bias of a flight predicted from its date (issue: honest tubes).

The shared flights' deviations are dominated by a steady per-flight bias that follows the calendar (one session of
flying to the next), not the experiment. This module models the settled force bias b(t) (N, world ENU, one per
:data:`~flightsamp.calibration.sources.CENTRE_SOURCES` axis) as a first-order Gauss–Markov (Ornstein–Uhlenbeck)
process in calendar time t (days), observed once per flight with white flight-to-flight scatter:

    b_i = μ + z(t_i) + ε_i,   cov z(t) z(t') = σ_b² exp(−|t − t'| / τ),   ε_i ~ N(0, σ_n²),

each axis its own μ, σ_b, σ_n, the correlation time τ (days) shared. A flight's observed bias b_i is the least-squares
settled force of its own deviations (:func:`flight_bias`, :func:`~flightsamp.calibration.flights.fit_centre` on that
flight alone). Given training flights' biases and dates, :func:`bias_posterior` gives the kriging (GP posterior) mean
of a new flight's bias at its date, μ̂ estimated by generalised least squares (ordinary kriging), and the predictive
std s(t) of that flight's bias: ≈ σ_n on a day with many training flights, sqrt(σ_b² + σ_n² + var μ̂) far from every
training flight. :func:`fit_drift` fits τ, σ_b, σ_n on the training flights only (restricted marginal likelihood).

The tube of a flight (:func:`with_posterior`): its centre is the nominal closed loop moved by Σ_f Π_f b̂_f (first order,
the settled force columns, as a fitted centre), and the force sources' ranges are the fitted residual spread θ_f and
the posterior std s_f in quadrature, r² = r²_other + (θ_f² + s_f²) Π_f². The ranges θ are fitted
(:func:`fit_session`) on the training flights each centred on its own leave-its-experiment-out posterior (so the
residual is what a held-out experiment shows) with its own s in the tube; a margin (``group-loo``: the largest scale,
on the whole radius, that a training experiment left out of an inner fit needs) scales the radius.

What it needs and guarantees: the flight's date (Genom3 logs' epoch time stamps, ``Flight.epoch_ns``; a flight without
one is refused) and training flights close to it in time. It is measured on held-out experiments
(:func:`session_group_cross_validation`). For planning a future flight the posterior at its date is the prior (no
recent training flight is known to the ranges file, which does not carry the training dates).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from flightsamp.calibration.flights import FlightSensitivity, fit_centre, group_indices
from flightsamp.calibration.ranges import MARGIN_CAP, _lp_theta, smallest_scale

DAY_S = 86400.0

#: Correlation times tried by :func:`fit_drift`, days.
TAU_GRID_DAYS = tuple(float(x) for x in np.geomspace(0.25, 200.0, 25))

#: Smallest std of :func:`fit_drift`, N (keeps K well conditioned).
MIN_STD_N = 1e-4


def flight_day(flight) -> float:
    """The flight's date, days since the Unix epoch (UTC), from its log's epoch time stamp (``flight.epoch_ns``, the
    first reference sample). ValueError when the log carries none."""
    ns = getattr(flight, "epoch_ns", None)
    if ns is None or isinstance(ns, bool) or not np.isfinite(float(ns)) or float(ns) <= 0:
        raise ValueError(f"{getattr(flight, 'name', flight)}: the session-drift centre needs the flight's date, and its "
                         "log carries no epoch time stamp")
    return float(ns) * 1e-9 / DAY_S


def flight_bias(f: FlightSensitivity) -> np.ndarray:
    """(C,) the settled biases of ``f``'s centre sources (N for forces) that best explain its own deviations (least
    squares over its samples and axes, :func:`fit_centre` on this flight alone)."""
    if not f.centre_sources or f.centre_unit is None:
        raise ValueError(f"{f.name}: a flight bias needs centre sources (flight_sensitivity(..., centre=CENTRE_SOURCES))")
    return fit_centre([f])


@dataclass(frozen=True)
class SessionDrift:
    """Hyperparameters of the bias process (module doc): ``tau_days`` correlation time, days; ``sigma_b`` (C,)
    stationary std of the drift, ``noise`` (C,) flight-to-flight std at one date, both in the centre sources' units
    (N); ``log_likelihood`` the restricted log marginal likelihood of the data they were fitted on."""

    tau_days: float
    sigma_b: np.ndarray
    noise: np.ndarray
    log_likelihood: float = float("nan")

    def as_dict(self) -> dict:
        return {"tau_days": self.tau_days, "sigma_b_N": [float(x) for x in self.sigma_b],
                "noise_N": [float(x) for x in self.noise], "log_likelihood": self.log_likelihood}


@dataclass(frozen=True)
class BiasPosterior:
    """A flight's predicted bias: ``mean`` (C,) kriging mean, ``std`` (C,) predictive std of that flight's bias (the
    drift's posterior and the flight's own scatter σ_n), N."""

    mean: np.ndarray
    std: np.ndarray


def ou_covariance(t1, t2, tau_days: float, sigma: float) -> np.ndarray:
    """σ² exp(−|t1_i − t2_j| / τ): the OU drift's covariance between dates ``t1`` and ``t2`` (days)."""
    d = np.abs(np.asarray(t1, dtype=float)[:, None] - np.asarray(t2, dtype=float)[None, :])
    return sigma**2 * np.exp(-d / tau_days)


def _axis_posterior(days, b, day, tau, sigma, noise, mean):
    K = ou_covariance(days, days, tau, sigma) + noise**2 * np.eye(len(days))
    L = np.linalg.cholesky(K)
    solve = lambda v: np.linalg.solve(L.T, np.linalg.solve(L, v))  # noqa: E731
    k = ou_covariance(days, [day], tau, sigma)[:, 0]
    Kk = solve(k)
    var = sigma**2 - k @ Kk + noise**2
    if mean is None:   # ordinary kriging: the constant mean by GLS, its uncertainty in the variance
        one = np.ones(len(days))
        K1 = solve(one)
        mu = (K1 @ b) / (K1 @ one)
        var += (1.0 - one @ Kk) ** 2 / (K1 @ one)
    else:
        mu = mean
    return mu + Kk @ (b - mu), float(max(var, 0.0))


def bias_posterior(drift: SessionDrift, days, biases, day: float, mean=None) -> BiasPosterior:
    """The predicted bias of a flight on ``day`` (days) from training flights' ``biases`` (n, C) on ``days`` (n,):
    the GP posterior of the OU drift plus the flight's own scatter, per axis. ``mean`` (C,): a known prior mean μ
    (simple kriging); None: μ estimated by GLS, its variance added (ordinary kriging)."""
    days = np.asarray(days, dtype=float)
    biases = np.asarray(biases, dtype=float).reshape(len(days), -1)
    if not len(days):
        raise ValueError("a bias posterior needs at least one training flight")
    C = biases.shape[1]
    m, v = np.zeros(C), np.zeros(C)
    for c in range(C):
        m[c], v[c] = _axis_posterior(days, biases[:, c], float(day), drift.tau_days, float(drift.sigma_b[c]),
                                     float(drift.noise[c]), None if mean is None else float(mean[c]))
    return BiasPosterior(mean=m, std=np.sqrt(v))


#: Ratios σ_n² / σ_b² tried by :func:`fit_drift`.
RATIO_GRID = tuple(float(x) for x in np.geomspace(1e-3, 1e3, 61))


def _reml_profile(days, b, tau, ratios) -> tuple[np.ndarray, np.ndarray]:
    """For each λ = σ_n²/σ_b² of ``ratios``: the restricted log marginal likelihood of one axis' biases ``b`` (constant
    mean profiled out by GLS) at the σ_b² that maximises it, and that σ_b². K = σ_b² (R + λ I), R the OU correlation."""
    n = len(days)
    w, Q = np.linalg.eigh(ou_covariance(days, days, tau, 1.0))
    w = np.maximum(w, 0.0)
    q1, qb = Q.T @ np.ones(n), Q.T @ b
    ll, var = [], []
    for lam in ratios:
        d = w + lam
        s11 = np.sum(q1**2 / d)
        mu = np.sum(q1 * qb / d) / s11
        quad = np.sum((qb - mu * q1) ** 2 / d)
        s2 = max(quad / (n - 1), 1e-30)
        ll.append(-0.5 * ((n - 1) * np.log(2 * np.pi * s2) + (n - 1) + np.sum(np.log(d)) + np.log(s11)))
        var.append(s2)
    return np.array(ll), np.array(var)


def fit_drift(days, biases, tau_grid=TAU_GRID_DAYS, ratio_grid=RATIO_GRID) -> SessionDrift:
    """τ (from ``tau_grid``, days, shared by the axes) and σ_b, σ_n per axis of largest restricted marginal likelihood
    of ``biases`` (n, C) observed on ``days`` (n,): for each τ and each axis the ratio σ_n²/σ_b² from ``ratio_grid``,
    σ_b² in closed form; both stds at least :data:`MIN_STD_N`. At least 3 flights."""
    days = np.asarray(days, dtype=float)
    biases = np.asarray(biases, dtype=float).reshape(len(days), -1)
    if len(days) < 3:
        raise ValueError(f"fitting a session drift needs at least 3 training flights, got {len(days)}")
    ratios = np.asarray(ratio_grid, dtype=float)
    best = None
    for tau in tau_grid:
        sig, noi, total = [], [], 0.0
        for c in range(biases.shape[1]):
            ll, var = _reml_profile(days, biases[:, c], tau, ratios)
            k = int(np.argmax(ll))
            sig.append(max(np.sqrt(var[k]), MIN_STD_N))
            noi.append(max(np.sqrt(var[k] * ratios[k]), MIN_STD_N))
            total += float(ll[k])
        if best is None or total > best.log_likelihood:
            best = SessionDrift(tau_days=float(tau), sigma_b=np.array(sig), noise=np.array(noi), log_likelihood=total)
    return best


def force_groups(f: FlightSensitivity) -> list[int]:
    """The indices in ``f.groups`` of its centre sources' own range groups (one member each: their radius term is
    the settled column squared, the column the centre moves along)."""
    try:
        return [f.groups.index(n) for n in f.centre_sources]
    except ValueError:
        raise ValueError(f"{f.name}: every centre source needs a range group of its own in {list(f.groups)}") from None


def with_posterior(f: FlightSensitivity, post: BiasPosterior) -> FlightSensitivity:
    """``f`` measured from the centre its predicted bias moves (Σ_f Π_f b̂_f) with the posterior std in its tube: the
    force groups' radius terms s_f² Π_f² added to ``r2_param`` (so a range θ_f adds in quadrature); no centre sources
    left (a range fit does not move it again)."""
    g = f.centred(post.mean)
    extra = np.einsum("c,cnk->nk", post.std**2, f.r2_unit[force_groups(f)])
    return dataclasses.replace(g, r2_param=g.r2_param + extra, centre_sources=(), centre_unit=None)


def _coverage(f: FlightSensitivity, theta, scale: float) -> float:
    r = scale * f.radii(theta)
    return float(np.mean(np.all(np.abs(f.dev_m) <= r, axis=1)))


def needed_scale(f: FlightSensitivity, theta, target: float, s_max: float = MARGIN_CAP) -> float:
    """The smallest s ≥ 1 (at most ``s_max``) with which the whole radius s · r(θ) holds ``target`` of ``f``."""
    return smallest_scale(lambda s: _coverage(f, theta, s), target, s_max)[0]


@dataclass(frozen=True)
class SessionFit:
    """A session-drift calibration (:func:`fit_session`): ``drift`` its hyperparameters, ``theta`` (G,) the residual
    ranges (margin not included), ``margin`` the scale on the whole radius, ``days``/``biases`` the training flights'
    dates (days) and observed biases (n, C; N), ``mean_radius_m`` of the training flights' own tubes (margin 1)."""

    drift: SessionDrift
    theta: np.ndarray
    margin: float
    days: np.ndarray
    biases: np.ndarray
    mean_radius_m: float
    reference_delay_s: float = 0.0

    def posterior(self, day: float) -> BiasPosterior:
        return bias_posterior(self.drift, self.days, self.biases, day)

    def tube_flight(self, f: FlightSensitivity, day: float) -> FlightSensitivity:
        """``f`` (a flight not among the training ones) measured from its predicted centre, its tube's posterior
        std included (:func:`with_posterior`); its radius is ``margin * f.radii(theta)``."""
        return with_posterior(f, self.posterior(day))


def _theta(train: list[FlightSensitivity], days: np.ndarray, biases: np.ndarray, drift: SessionDrift, target: float):
    """Residual ranges θ of the training flights, each centred on its leave-its-experiment-out posterior with that
    posterior's std in its tube; and their mean radius."""
    centred = []
    for idx in group_indices(train).values():
        keep = np.setdiff1d(np.arange(len(train)), idx)
        if not len(keep):
            raise ValueError("a session fit needs training flights of at least 2 experiments")
        for i in idx:
            centred.append(with_posterior(train[i], bias_posterior(drift, days[keep], biases[keep], days[i])))
    G = len(train[0].groups)
    if min(_coverage(f, np.zeros(G), 1.0) for f in centred) >= target:
        theta = np.zeros(G)
    else:
        theta = _lp_theta(centred, target)
    return theta, float(np.mean(np.concatenate([f.radii(theta).ravel() for f in centred])))


def fit_session(train: list[FlightSensitivity], days, target: float = 0.95, margin: float | str = "group-loo",
                tau_grid=TAU_GRID_DAYS) -> SessionFit:
    """The session-drift calibration of ``train`` (flights with centre sources, their ``days``): biases, the drift's
    hyperparameters, the residual ranges, and ``margin`` (a number ≥ 1, or "group-loo": the largest
    :func:`needed_scale` over the flights of every training experiment left out of the same pipeline on the others,
    hyperparameters refitted; at least 3 experiments)."""
    days = np.asarray(days, dtype=float)
    if len(days) != len(train):
        raise ValueError(f"{len(train)} flights but {len(days)} dates")
    biases = np.array([flight_bias(f) for f in train])
    drift = fit_drift(days, biases, tau_grid)
    theta, radius = _theta(train, days, biases, drift, target)
    if margin == "group-loo":
        groups = group_indices(train)
        if len(groups) < 3:
            raise ValueError(f"a group-loo margin needs flights of at least 3 experiments, got {len(groups)}")
        scales = []
        for idx in groups.values():
            keep = [i for i in range(len(train)) if i not in set(idx)]
            inner = fit_session([train[i] for i in keep], days[keep], target, 1.0, tau_grid)
            scales += [needed_scale(inner.tube_flight(train[i], days[i]), inner.theta, target) for i in idx]
        margin = max(scales)
    margin = float(margin)
    if not (np.isfinite(margin) and margin >= 1.0):
        raise ValueError(f"margin must be a number >= 1 or 'group-loo', got {margin}")
    return SessionFit(drift=drift, theta=theta, margin=margin, days=days, biases=biases, mean_radius_m=radius,
                      reference_delay_s=train[0].reference_delay_s)


def session_calibration(candidates: dict[float, list[FlightSensitivity]], days, target: float = 0.95,
                        margin: float | str = "group-loo", tau_grid=TAU_GRID_DAYS) -> SessionFit:
    """The reference delay among ``candidates`` (delay → flights) whose margin-1 session fit has the smallest mean
    radius, then :func:`fit_session` with ``margin`` at it."""
    size = {}
    for tau, fl in candidates.items():
        try:
            size[tau] = fit_session(fl, days, target, 1.0, tau_grid).mean_radius_m
        except ValueError:
            continue
    if not size:
        raise ValueError(f"no reference delay of {sorted(candidates)} s reaches {target:.0%} on every training flight")
    best = min(size, key=size.get)
    return fit_session(candidates[best], days, target, margin, tau_grid)


def session_group_cross_validation(candidates: dict[float, list[FlightSensitivity]], days: dict[str, float],
                                   target: float = 0.95, margin: float | str = "group-loo", progress=None,
                                   tau_grid=TAU_GRID_DAYS, hide_same_day: bool = False) -> dict:
    """Leave each experiment out of :func:`session_calibration` (delay, drift, ranges, margin fitted on the other
    experiments' flights and dates), judged on the held-out flights from their predicted centres. ``days``: flight
    name → date (days, :func:`flight_day`). Flights of other experiments flown on a held-out flight's calendar day
    (UTC) stay in the training set, unless ``hide_same_day`` (a new day of flying: they are left out of that fold).

    Returns a dict: ``coverage_min``, ``flights_at_target``, ``n_flights``, ``mean_radius_m``, ``rms_deviation_m``
    (from the tubes' centres), ``nominal_rms_deviation_m`` (from the nominal closed loop),
    ``mean_radius_over_rms_dev`` and ``mean_radius_over_nominal_rms_dev`` (pooled over samples and axes), per
    ``groups`` and ``flights``."""
    taus = list(candidates)
    base = candidates[taus[0]]
    if missing := [f.name for f in base if f.name not in days]:
        raise ValueError(f"no date for the flights {missing}")
    all_days = np.array([days[f.name] for f in base])
    groups = group_indices(base)
    if len(groups) < 2:
        raise ValueError(f"a leave-one-group-out cross-validation needs at least 2 groups, got {len(groups)}")
    flights_out, groups_out = {}, {}
    R, D, N = [], [], []
    for g, idx in groups.items():
        held_days = set(np.floor(all_days[idx]))
        keep = [i for i in range(len(base)) if i not in set(idx)
                and not (hide_same_day and np.floor(all_days[i]) in held_days)]
        fit = session_calibration({t: [fl[i] for i in keep] for t, fl in candidates.items()}, all_days[keep], target,
                                  margin, tau_grid)
        r_g, d_g, n_g, cov = [], [], [], []
        for i in idx:
            f0 = candidates[fit.reference_delay_s][i]
            post = fit.posterior(all_days[i])
            f = with_posterior(f0, post)
            r = fit.margin * f.radii(fit.theta)
            c = float(np.mean(np.all(np.abs(f.dev_m) <= r, axis=1)))
            flights_out[f0.name] = {"group": g, "day": float(all_days[i]), "coverage": c,
                                    "mean_radius_m": float(r.mean()), "rms_deviation_m": float(np.sqrt(np.mean(f.dev_m**2))),
                                    "nominal_rms_deviation_m": float(np.sqrt(np.mean(f0.dev_m**2))),
                                    "observed_bias_N": [float(x) for x in flight_bias(f0)],
                                    "predicted_bias_N": [float(x) for x in post.mean],
                                    "posterior_std_N": [float(x) for x in post.std]}
            r_g.append(r.ravel())
            d_g.append((f.dev_m**2).ravel())
            n_g.append((f0.dev_m**2).ravel())
            cov.append(c)
        r_g, d_g, n_g = map(np.concatenate, (r_g, d_g, n_g))
        R.append(r_g)
        D.append(d_g)
        N.append(n_g)
        groups_out[g] = {"n_flights": len(idx), "n_train_flights": len(keep), "coverage_min": float(min(cov)),
                         "flights_at_target": int(sum(c >= target for c in cov)), "mean_radius_m": float(r_g.mean()),
                         "mean_radius_over_rms_dev": float(r_g.mean() / np.sqrt(d_g.mean())),
                         "mean_radius_over_nominal_rms_dev": float(r_g.mean() / np.sqrt(n_g.mean())),
                         "margin": fit.margin, "reference_delay_s": fit.reference_delay_s, "drift": fit.drift.as_dict(),
                         "ranges": dict(zip(base[0].groups, map(float, fit.theta * fit.margin)))}
        if progress is not None:
            progress(len(groups_out), len(groups))
    R, D, N = map(np.concatenate, (R, D, N))
    cov_all = [v["coverage"] for v in flights_out.values()]
    return {"target_coverage": target, "coverage_min": float(min(cov_all)),
            "flights_at_target": int(sum(c >= target for c in cov_all)), "n_flights": len(cov_all),
            "mean_radius_m": float(R.mean()), "rms_deviation_m": float(np.sqrt(D.mean())),
            "nominal_rms_deviation_m": float(np.sqrt(N.mean())),
            "mean_radius_over_rms_dev": float(R.mean() / np.sqrt(D.mean())),
            "mean_radius_over_nominal_rms_dev": float(R.mean() / np.sqrt(N.mean())),
            "groups": groups_out, "flights": flights_out}
