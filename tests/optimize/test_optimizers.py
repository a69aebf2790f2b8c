"""Contracts of every registered robust local optimiser (thesis §4.2, §6.1.2): robust preservation, monotone cost, start
and goal kept, stop, determinism; the registry is the one the CLI offers."""

from __future__ import annotations

import numpy as np
import pytest

from flightsamp.optimize.aoptim import base_problem, plan_list_d
from flightsamp.optimize.base import AccuracyCost, AccuracyProblem, LocalOptimizer, LocalResult, OptimizeStatus, OptimizeStop, attitude_radii
from flightsamp.optimize.registry import OPTIMIZERS, optimizer_class, optimizer_names
from flightsamp.optimize.shortcut import SensitivityProblem
from flightsamp.planning.base import StopCondition
from flightsamp.planning.sarrt import SARRT
from flightsamp.sensitivity.tubes import accuracy_cost
from flightsamp.worlds import load_mission

OPTIONS = {"shortcut": {"batch": 4}, "stomp": {"rollouts": 6}, "extended_shortcut": {"k": 2, "delta": 0.1},
           "cobyla": {}, "sashortcut": {"resteer": 0.5}}


@pytest.fixture(scope="module")
def setup():
    """A robust SARRT plan around the corridor divider (obstacles make robust checks fail)."""
    m = load_mission("missions/corridor.toml")
    p = base_problem(m)
    for seed in range(2, 8):  # the first seed whose plan SARRT finds within the budget (it depends on the steering)
        lp = plan_list_d(p, m.list_d, SARRT, np.random.default_rng(seed), StopCondition(max_iterations=4000, time_limit_s=60))
        if lp.solved:
            break
    assert lp.solved, lp.message
    ap = AccuracyProblem(p, p.root_conditions, (1,), AccuracyCost())
    yield m, p, ap, lp.candidate
    p.close()


def run(name, ap, start, seed, gains=False, iters=12, **extra):
    accepted = []
    kw = {"optimize_gains": gains} if gains else {}
    opt = optimizer_class(name)(callback=accepted.append, **kw, **{**OPTIONS[name], **extra})
    res = opt.minimize(ap, start, np.random.default_rng(seed), OptimizeStop(max_iterations=iters, time_limit_s=60, patience=iters))
    return res, accepted


def problem_for(name, setup):
    """(problem, start candidate) of the objective the optimiser ``name`` is registered for."""
    _, p, ap, start = setup
    if name in optimizer_names("sensitivity"):
        sp = SensitivityProblem(p)
        return sp, sp.candidate(start.segments)
    return ap, start


def test_every_registered_optimizer_is_a_local_optimizer_and_the_cli_offers_the_accuracy_ones():
    assert set(optimizer_names()) == set(OPTIMIZERS) and "sashortcut" in optimizer_names("sensitivity")
    for name in OPTIMIZERS:
        assert issubclass(optimizer_class(name), LocalOptimizer) and optimizer_class(name).name == name
    with pytest.raises(ValueError, match="unknown optimizer 'sashortcut'; known: none, cobyla"):
        optimizer_class("sashortcut", "accuracy")
    import argparse

    from flightsamp.cli.plan import add_plan_parser

    sub = argparse.ArgumentParser().add_subparsers()
    add_plan_parser(sub)
    (action,) = [a for a in sub.choices["plan"]._actions if a.dest == "optimize"]
    assert tuple(action.choices) == ("none", *optimizer_names("accuracy"))


@pytest.mark.parametrize("name", list(OPTIMIZERS))
def test_contract(name, setup):
    m, p, _, _ = setup
    ap, start = problem_for(name, setup)
    assert ap.is_robust(ap.evaluate([start])[0])
    res, accepted = run(name, ap, start, 0, gains=name == "shortcut")
    assert isinstance(res, LocalResult)
    # the result's cost is its trajectory's cost, not worse than the start's
    assert ap.evaluate([res.candidate])[0].cost == pytest.approx(res.fun, rel=1e-12)
    # cost never increases, history is the accepted sequence, the output is the last accepted
    costs = [c for _, _, c in res.history]
    assert costs[0] == pytest.approx(res.initial_cost)
    assert all(b < a for a, b in zip(costs, costs[1:]))
    assert res.fun <= res.initial_cost and len(accepted) == res.naccepted == len(costs) - 1
    # every accepted candidate passes the robust feasibility checker, re-checked here from scratch
    for ev in accepted:
        t = p.closed_loop.with_options(gains=ev.candidate.gains).tubes(ev.candidate.desired, p.root_conditions)
        assert p.checker.check(t.q_n, t.r_pos, t.u_n, t.r_u).feasible
        np.testing.assert_allclose(t.r_q, ev.tubes.r_q, rtol=1e-9, atol=1e-12)
    # list_d states are kept: the trajectory still starts and ends where the mission says
    d = res.candidate.desired.samples
    np.testing.assert_allclose(d[0, :3], m.list_d[0].q_d[:3], atol=1e-9)
    np.testing.assert_allclose(d[-1, :3], m.list_d[-1].q_d[:3], atol=1e-9)
    assert res.status in (OptimizeStatus.MAX_ITERATIONS, OptimizeStatus.CONVERGED) and res.success


@pytest.mark.parametrize("name", list(OPTIMIZERS))
def test_deterministic_for_a_seed(name, setup):
    ap, start = problem_for(name, setup)
    a, _ = run(name, ap, start, 5, iters=8)
    b, _ = run(name, ap, start, 5, iters=8)
    assert [c for _, _, c in a.history] == [c for _, _, c in b.history] and a.nit == b.nit and a.nfev == b.nfev
    np.testing.assert_array_equal(a.candidate.desired.samples, b.candidate.desired.samples)
    np.testing.assert_array_equal(a.x, b.x)


def test_shortcut_improves_and_converges(setup):
    _, _, ap, start = setup
    accepted = []
    opt = optimizer_class("shortcut")(optimize_gains=True, batch=8, callback=accepted.append)
    res = opt.minimize(ap, start, np.random.default_rng(1), OptimizeStop(max_iterations=400, time_limit_s=60, patience=40))
    assert res.status is OptimizeStatus.CONVERGED
    assert res.fun < 0.9 * res.initial_cost
    # converged: the last `patience` iterations brought no 1 % improvement
    last_big = max(i for i, _, c in res.history)
    assert res.nit - last_big >= 40 or res.history[-1][2] > (1 - 0.01) * res.history[-2][2]


def test_time_limit_stops():
    m = load_mission("missions/free_space.toml")
    with base_problem(m) as p:
        lp = plan_list_d(p, m.list_d, SARRT, np.random.default_rng(0), StopCondition(max_iterations=2000, time_limit_s=30))
        ap = AccuracyProblem(p, p.root_conditions, (1,))
        opt = optimizer_class("shortcut")(optimize_gains=True)
        res = opt.minimize(ap, lp.candidate, np.random.default_rng(0), OptimizeStop(max_iterations=None, time_limit_s=0.3, patience=10**9))
    assert res.status is OptimizeStatus.TIME_LIMIT and 0.3 <= res.time_s < 1.5


def test_accuracy_cost_is_eq_6_1(setup):
    _, p, ap, start = setup
    ev = ap.evaluate([start])[0]
    k = start.target_samples()[1]
    r = np.concatenate([ev.tubes.r_q[k, 0:3], attitude_radii(ev.tubes.q_n[k, 6:10], ev.tubes.Pi[k, 6:10], p.closed_loop.uncertainty.delta),
                        ev.tubes.r_q[k, 10:13]])
    assert ev.cost == pytest.approx(accuracy_cost(r[None, :]))
    L = np.array([np.max(r) * 1.0])
    assert ev.cost >= L[0]  # p-norm ≥ max


def test_attitude_radii_match_finite_differences():
    """δθ = 2 [q̄ ⊗ δq]_vec is the body rotation: perturb a quaternion by a known body rotation and read it back."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(0)
    q = rng.standard_normal(4)
    q /= np.linalg.norm(q)
    theta = np.array([1e-6, -2e-6, 3e-6])
    r0 = Rotation.from_quat([*q[1:], q[0]])
    q1 = (r0 * Rotation.from_rotvec(theta)).as_quat()
    q1 = np.array([q1[3], *q1[:3]])
    if q1 @ q < 0:
        q1 = -q1
    Pi = (q1 - q)[:, None] / 1.0  # one "parameter" with delta = 1
    r = attitude_radii(q, Pi, np.array([1.0]))
    np.testing.assert_allclose(r, np.abs(theta), rtol=1e-4)


def test_gain_moves_stay_in_range_and_are_validated(setup):
    """SAShortcut's local gain steps stay inside 50–150 % of the nominal gains; "uniform" is the thesis's rule."""
    from flightsamp.optimize.shortcut_gains import SAShortcutGains

    _, _, ap, start = setup
    with pytest.raises(ValueError, match="gain_moves"):
        SAShortcutGains(gain_moves="local")
    k0 = ap.nominal_gains.vector()
    for moves in ("mixed", "uniform"):
        accepted = []
        res = SAShortcutGains(optimize_gains=True, gain_moves=moves, batch=4, callback=accepted.append).minimize(
            ap, start, np.random.default_rng(3), OptimizeStop(max_iterations=30, time_limit_s=60, patience=30))
        for ev in accepted + [res.evaluation]:
            k = ev.candidate.gains.vector()
            assert np.all(k >= 0.5 * k0 - 1e-12) and np.all(k <= 1.5 * k0 + 1e-12)
    opt = SAShortcutGains(optimize_gains=True)
    opt.problem, opt.rng, opt.gain_range = ap, np.random.default_rng(0), (0.5, 1.5)
    opt.best = ap.evaluate([start.with_gains(type(start.gains).from_vector(1.5 * k0))])[0]
    steps = np.stack([opt.step_gains().vector() for _ in range(200)])
    assert np.all(steps <= 1.5 * k0 + 1e-12) and np.all(steps >= 0.5 * k0 - 1e-12)
    changed = np.mean(~np.isclose(steps, 1.5 * k0), axis=0)
    assert 0.05 < changed.min() and changed.max() < 0.4  # local: about 30 % of the gains move per step
