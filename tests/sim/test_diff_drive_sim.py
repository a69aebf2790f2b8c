"""The differential-drive SIL simulator against the core engine, its tubes, and its Monte Carlo verdicts."""

import json
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from flightsamp.sim.diff_drive import DiffDriveSimulator
from flightsamp.sim.monte_carlo import MonteCarloConfig, ValidationProblem, draw_rollouts, run_monte_carlo, tube_coverage_interval
from flightsamp.sim.simulator import MocapModel, SimConfig
from flightsamp.sim.success import OUTCOME_CODES, Outcome
from sim_plans import CORRIDOR_ROBUST_POSES, MISSIONS, diff_drive_problem

from flightsamp.dynamics.params import UncertainParameters
from flightsamp.examples import diff_drive_slalom
from flightsamp.systems.diff_drive import diff_drive_dfl
from flightsamp.worlds import load_mission
from flightsamp.worlds.feasibility import CollisionWorld
from flightsamp.worlds.schema import InputLimits

#: Same integrator and step as the core engine: equal to rounding (1e-15 Euler, 5e-14 RK4 ×25 on these cases).
EXACT_ATOL = 1e-9
#: RK4 500 Hz with the controller at 500 Hz (ZOH, its integrators stepped at 500 Hz) vs the core engine's Euler at
#: 20 Hz (the thesis's scheme), position, on the 5 s slalom: 3.5 cm, Euler's discretisation error.
RK4_VS_EULER_POS_M = 0.05
#: The same against the converged continuous-time closed loop (core RK4, 25 sub-steps): 0.33 mm on the slalom (the hold).
RK4_ZOH_VS_CONTINUOUS_POS_M = 1e-3

#: A way down between block_d and the east divider, 8 cm from the divider: its desired and nominal states are
#: collision-free (what a planner without tubes accepts) but its tubes touch the divider.
GRAZING_POSES = ((-0.5, 1.4, 0.0), (1.55, 0.4, -np.pi / 2), (1.55, -1.5, -np.pi / 2))


@pytest.fixture(scope="module")
def setup():
    cl = diff_drive_dfl(integrator="euler")  # the engine's one-step-per-sample Euler: what the simulator reproduces at 20 Hz
    traj = diff_drive_slalom(100)
    P = cl.uncertainty.sample_ellipsoid(np.random.default_rng(3), 4)
    P[0] = cl.uncertainty.nominal  # p = p_n
    return cl, traj, P


@pytest.fixture(scope="module")
def mission():
    return load_mission(MISSIONS / "diff_drive_corridor.toml", check_collisions=False)


def _sim(cl, **cfg):
    return DiffDriveSimulator(cl.nominal, cl.gains, SimConfig(**cfg))


@pytest.mark.parametrize("scheme", ["euler", "rk4"])
def test_same_integrator_and_step_as_the_core_engine(setup, scheme):
    cl, traj, P = setup
    if scheme == "euler":  # one Euler step per sample, controller (and its integrators) once per step
        ref = cl.simulate(traj, P)
        sim = _sim(cl, rate_hz=20, integrator="euler", controller_rate_hz=20, clip_inputs=False, record_rate_hz=None)
    else:  # RK4, 25 sub-steps, the controller at every stage with [q, ξ] integrated together
        ref = cl.with_options(integrator="rk4", substeps=25).simulate(traj, P)
        sim = _sim(cl, rate_hz=500, controller_rate_hz=None, clip_inputs=False, record_rate_hz=None)
    res = sim.run(traj, sim.bodies_from_draws(cl.uncertainty.names, P))
    np.testing.assert_allclose(res.q_samples, ref.q, atol=EXACT_ATOL, rtol=0)
    np.testing.assert_allclose(res.xi[:, res.sample_index], ref.xi, atol=EXACT_ATOL, rtol=0)
    np.testing.assert_allclose(res.q[:, -1], ref.q_final, atol=EXACT_ATOL, rtol=0)
    np.testing.assert_allclose(res.u[:, res.sample_index], ref.u, atol=1e-8, rtol=1e-9)
    assert not res.saturated.any() and not res.diverged.any()


def test_rk4_500hz_with_zero_order_hold_against_the_engine_euler_and_the_continuous_loop(setup):
    cl, traj, P = setup
    res = _sim(cl).run(traj, _sim(cl).bodies_from_draws(cl.uncertainty.names, P))
    euler = cl.simulate(traj, P)
    cont = cl.with_options(integrator="rk4", substeps=25).simulate(traj, P)
    d_euler = np.abs(res.q_samples[..., :2] - euler.q[..., :2]).max()
    d_cont = np.abs(res.q_samples[..., :2] - cont.q[..., :2]).max()
    assert d_euler < RK4_VS_EULER_POS_M
    assert d_cont < RK4_ZOH_VS_CONTINUOUS_POS_M
    assert d_cont < 0.05 * d_euler  # the simulator is the continuous loop; Euler at 20 Hz is what differs


def test_wheel_speeds_are_clipped_and_saturation_is_counted(setup):
    cl, traj, P = setup
    free = _sim(cl).run(traj, _sim(cl).bodies_from_draws(cl.uncertainty.names, P))
    top = float(free.u_max_commanded.min())  # every rollout commands at least this much
    sim = DiffDriveSimulator(cl.nominal, cl.gains, SimConfig(), u_min=-60.0, u_max=0.9 * top)
    res = sim.run(traj, sim.bodies_from_draws(cl.uncertainty.names, P))
    assert np.all(res.saturated) and np.all(res.n_saturated > 0)
    assert np.nanmax(res.u) <= 0.9 * top + 1e-12  # the applied input never exceeds the limit
    assert np.all(res.u_max_commanded > 0.9 * top)  # the raw commands did
    assert np.all(np.isfinite(res.first_saturation_s))
    assert not free.saturated.any()


def test_wheel_lag_and_mocap_noise(setup):
    cl, traj, P = setup
    bodies = _sim(cl).bodies_from_draws(cl.uncertainty.names, P)
    base = _sim(cl).run(traj, bodies)
    fast = _sim(cl, motor_tau_s=1e-3).run(traj, bodies)
    slow = _sim(cl, motor_tau_s=0.05).run(traj, bodies)
    d_fast = np.abs(fast.q_samples - base.q_samples).max()
    d_slow = np.abs(slow.q_samples - base.q_samples).max()
    assert d_fast < d_slow / 20 and 1e-4 < d_slow < 0.1  # the lag tends to no lag; small but visible at 50 ms
    with pytest.raises(ValueError, match="too short"):  # h/τ = 20: explicit RK4 would blow up
        _sim(cl, motor_tau_s=1e-4).run(traj, bodies)
    noisy = _sim(cl, mocap=MocapModel(pos_sigma_m=0.002, att_sigma_rad=0.002))
    a = noisy.run(traj, bodies, rng=np.random.default_rng(5))
    b = noisy.run(traj, bodies, rng=np.random.default_rng(5))
    np.testing.assert_array_equal(a.q, b.q)
    assert 1e-4 < np.abs(a.q_samples - base.q_samples).max() < 0.05
    with pytest.raises(ValueError, match="velocity"):
        _sim(cl, mocap=MocapModel(vel_sigma_m_s=0.01))
    with pytest.raises(ValueError, match="hold"):
        _sim(cl, hold_s=1.0)


def test_initial_state_offsets_are_drawn_into_the_initial_state(setup):
    cl, traj, _ = setup
    sim = _sim(cl)
    names = ("r", "x0", "theta0")
    X0 = sim.initial_states(traj, names, np.array([[0.1, 0.02, 0.01], [0.1, -0.03, 0.0]]))
    s0 = sim.initial_state(traj)
    np.testing.assert_allclose(X0[:, 0] - s0[0], [0.02, -0.03])
    np.testing.assert_allclose(X0[:, 2] - s0[2], [0.01, 0.0])
    np.testing.assert_allclose(X0[:, 3:], np.broadcast_to(s0[3:], (2, 3)))
    np.testing.assert_allclose(sim.bodies_from_draws(names, [[0.11, 0.0, 0.0]]), [[0.11, 0.4]])


def test_monte_carlo_coverage_is_what_the_first_order_tubes_predict(mission):
    """Each rollout's worst |Δq|/r is the one the linearisation Π Δp predicts for its draw, to a second-order
    error that shrinks with δp (2.9 % at δp = 3 %, 0.4 % at 0.3 % for these seeded draws). Hence the coverage the tube theory
    predicts: every ellipsoid draw inside (|Π_i Δp| ≤ r_i by Cauchy–Schwarz; the simulator: ≥ 96 %, the draws
    near the ellipsoid's surface poke out by the second-order term), and for box draws the linearised share
    (73 %), with worst ratios up to √n_p."""
    des = diff_drive_slalom(200)
    gains = mission.controller_gains()
    rel_err = {}
    for rel in (0.03, 0.003):
        unc = UncertainParameters.relative(mission.params, ("r", "d"), (rel, rel))
        tb = diff_drive_dfl(unc, mission.params, gains, integrator="rk4", substeps=2).tubes(des, store_sensitivity=True)
        pb = ValidationProblem(mission, des, gains, unc, q_n=tb.q_n, r_q=tb.r_q)
        for draws in ("ellipsoid", "box"):
            rep = run_monte_carlo(pb, 100, seed=0, config=MonteCarloConfig(check_collisions=False, draws=draws))
            assert rep["success_rate"] == 1.0
            P = draw_rollouts(pb, 0, 0, 100, draws)[0]  # the run's draws
            lin = np.abs(np.einsum("nij,bj->bni", tb.Pi[:, 0:2], P - unc.nominal))
            r = tb.r_q[:, 0:2]
            mask = r > 1e-6
            lin_worst = np.where(mask[None], lin / np.where(mask, r, 1.0)[None], 0.0).max(axis=(1, 2))
            worst = rep.per_rollout["worst_tube_ratio"]
            rel_err[rel, draws] = np.max(np.abs(worst / lin_worst - 1.0))
            lin_coverage = np.mean(lin_worst <= 1.0)
            if draws == "ellipsoid":
                assert lin_worst.max() <= 1.0 + 1e-9 and lin_coverage == 1.0
                assert rep["tube_coverage"] >= 0.9 and rep["worst_tube_ratio"] < 1.05
            else:
                assert 1.2 < lin_worst.max() <= np.sqrt(2) + 1e-9  # Σ|a_j|δ_j ≤ √n_p ‖a δ‖
                assert abs(rep["tube_coverage"] - lin_coverage) <= 0.05
    for draws in ("ellipsoid", "box"):
        assert rel_err[0.03, draws] < 0.05
        assert rel_err[0.003, draws] < min(0.01, 0.3 * rel_err[0.03, draws])  # second order: ~ δp


@pytest.fixture(scope="module")
def robust():
    return diff_drive_problem()


def test_the_robust_corridor_plan_is_collision_free_with_its_tubes(robust):
    w = CollisionWorld.from_mission(robust.mission)
    pos, R = w.poses(robust.q_n)
    assert w.collide(pos, R, np.c_[robust.r_q[:, 0:2], np.zeros(len(pos))])[0] == []
    assert len(robust.desired) * robust.desired.dt_s > 20.0
    np.testing.assert_allclose(robust.desired.samples[0, 0:2], CORRIDOR_ROBUST_POSES[0][0:2], atol=1e-12)
    np.testing.assert_allclose(robust.desired.samples[-1, 0:2], robust.mission.goal.q_d[0:2], atol=0.05)  # within a step


def test_a_robust_plan_succeeds_and_a_grazing_one_is_reported_failing(robust):
    rep = run_monte_carlo(robust, 30, seed=1)
    s = rep.summary
    assert s["system"] == "diff_drive" and "ring_success_rate" not in s
    assert s["success_rate"] == 1.0 and s["collision_rate"] == 0.0 and s["saturation_rate"] == 0.0
    assert s["goal_error_m"]["max"] < robust.goal_tolerance_m == 0.25
    assert rep.paths.shape[2] == 2
    json.loads(rep.to_json())

    bad = diff_drive_problem(GRAZING_POSES)
    w = CollisionWorld.from_mission(bad.mission)
    d = bad.desired.samples
    assert w.collide(*w.poses(np.c_[d[:, 0:2], np.arctan2(d[:, 3], d[:, 2])]), None)[0] == []  # vanilla: fine
    assert w.collide(*w.poses(bad.q_n), None)[0] == []
    assert w.collide(*w.poses(bad.q_n), np.c_[bad.r_q[:, 0:2], np.zeros(len(d))])[0] != []  # robust: not
    rep = run_monte_carlo(bad, 30, seed=1)
    assert rep["success_rate"] < 0.8 and rep["collision_rate"] > 0.2
    assert set(rep["obstacles_hit"]) == {"divider_east"}


#: Rollouts and seed of the tube check on the robust corridor plan: 200 make the 95 % interval of the share inside
#: narrow enough (± 5 %) to tell the plan's tubes from tubes 15 % smaller.
TUBE_ROLLOUTS, TUBE_SEED = 200, 1
#: The share of rollouts inside the robust corridor plan's tubes guaranteed at 95 % confidence.
TUBE_COVERAGE_MIN = 0.80


def test_the_robust_corridor_tubes_hold_their_rollouts_and_tubes_15_percent_smaller_would_not(robust):
    """What it guarantees: at 95 % confidence (Clopper–Pearson) at least 80 % of the rollouts drawn in the δp
    ellipsoid stay inside the plan's first-order tubes (x, y) all along the 22 s way, and none leaves them by more
    than half a radius (3 % δp over 22 s: the rest poke out by the second-order term). The check can fail on wrong
    tubes: the same rollouts against tubes 15 % smaller fail it (their whole interval lies below 80 %), and against
    tubes 10 % smaller they hold fewer than 95 %, so the tubes are not loose either."""
    rep = run_monte_carlo(robust, TUBE_ROLLOUTS, seed=TUBE_SEED, config=MonteCarloConfig(check_collisions=False))
    worst = rep.per_rollout["worst_tube_ratio"]   # per rollout: max over samples and x, y of |Δq_i| / r_q,i
    ci = rep["tube_coverage_ci"]
    assert ci["lower"] >= TUBE_COVERAGE_MIN and rep["worst_tube_ratio"] < 1.5, (ci, rep["worst_tube_ratio"])

    def inside(scale):  # the validation's coverage interval of the same rollouts against tubes scale · r_q
        return tube_coverage_interval(worst, scale=scale)

    assert inside(1.0).lower == ci["lower"]
    assert inside(0.85).upper < TUBE_COVERAGE_MIN, inside(0.85)
    assert inside(0.9).upper < 0.95, inside(0.9)


def test_saturation_fails_a_diff_drive_rollout():
    bad = diff_drive_problem(GRAZING_POSES)
    sim = bad.simulator(SimConfig())
    P = draw_rollouts(bad, 2, 0, 30)[0]  # the run's draws
    top = np.median(sim.run(bad.desired, sim.bodies_from_draws(bad.uncertainty.names, P)).u_max_commanded)
    tight = replace(bad, mission=replace(bad.mission, input_limits=InputLimits(np.full(2, -60.0), np.full(2, top), ("w_r", "w_l"))))
    rep = run_monte_carlo(tight, 30, seed=2, config=MonteCarloConfig(check_collisions=False))
    assert 0 < rep["saturation_rate"] < 1
    sat = OUTCOME_CODES.index(Outcome.SATURATION)
    assert rep["outcomes"][Outcome.SATURATION.value] == int(round(rep["saturation_rate"] * 30))
    assert np.all(~rep.per_rollout["success"][rep.per_rollout["outcome"] == sat])


def test_same_seed_same_diff_drive_report_whatever_the_executor():
    pb = diff_drive_problem(GRAZING_POSES)
    cfg = MonteCarloConfig(sim=SimConfig(mocap=MocapModel(pos_sigma_m=0.001)), chunk_size=4)
    ref = run_monte_carlo(pb, 12, seed=7, config=cfg, executor="serial")
    for r in (run_monte_carlo(pb, 12, seed=7, config=cfg, executor="process", workers=2),
              run_monte_carlo(pb, 12, seed=7, config=cfg, executor="dask", workers=2)):
        assert r.deterministic_dict() == ref.deterministic_dict()
        np.testing.assert_array_equal(r.paths, ref.paths)
    assert 0 < ref["collision_rate"] < 1  # a report with both outcomes


def test_validate_cli_on_a_diff_drive_plan(robust, tmp_path, monkeypatch, capsys):
    """``flightsamp validate`` on a diff-drive plan: the plan file format has no diff-drive variant yet
    (docs/plans.md, planning), so the loader is given the plan object a diff-drive plan file would hold."""
    import matplotlib.image

    from flightsamp.cli import main
    from flightsamp.cli import validate as cli

    plan = SimpleNamespace(system="diff_drive", mission_path=str(MISSIONS / "diff_drive_corridor.toml"), desired=robust.desired,
                           gains=robust.gains, uncertainty=robust.uncertainty, params=robust.nominal, q_n=robust.q_n, r_q=robust.r_q)
    monkeypatch.setattr(cli, "_load_plan", lambda path: plan)
    (tmp_path / "plan.json").write_text("{}")   # the command line names an existing file (read by the patched loader)
    out, png = tmp_path / "r.json", tmp_path / "r.png"
    rc = main(["validate", str(tmp_path / "plan.json"), "--rollouts", "8", "--seed", "3", "--executor", "serial",
               "--json", str(out), "--plot", str(png), "--min-success", "1.0"])
    assert rc == 0
    s = json.loads(out.read_text())
    assert s["rollouts"] == 8 and s["success_rate"] == 1.0 and s["simulator"]["hold_s"] == 0.0 and s["goal_tolerance_m"] == 0.25
    assert matplotlib.image.imread(png).shape[0] > 100
    assert "diff_drive_corridor: 8 rollouts" in capsys.readouterr().out
    rc = main(["validate", str(tmp_path / "plan.json"), "--rollouts", "2", "--hold-s", "1", "--executor", "serial"])
    assert rc == 2 and "hold" in capsys.readouterr().err
