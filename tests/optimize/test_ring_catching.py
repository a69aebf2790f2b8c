"""Ring catching (thesis §6.3.2): the mission plans robustly piece by piece, A-Optim keeps it robust and keeps
threading the rings, and the SIL simulator at the nominal parameters catches both rings along the plan."""

from __future__ import annotations

import numpy as np
import pytest

from flightsamp.layout import QUADROTOR_DESIRED as D
from flightsamp.optimize.aoptim import accuracy_problem, base_problem, plan_list_d
from flightsamp.optimize.base import OptimizeStop
from flightsamp.optimize.shortcut_gains import SAShortcutGains
from flightsamp.planning.base import StopCondition
from flightsamp.planning.sarrt import SARRTStar
from flightsamp.worlds import load_mission
from flightsamp.worlds.rings import perch_tip_from_desired, perch_tip_from_state


@pytest.fixture(scope="module")
def ring_plan():
    m = load_mission("missions/ring_catching.toml")
    p = base_problem(m, integrator="rk4")
    # first solution per piece, iteration budget (reproducible): the three pieces take a few hundred iterations
    lp = plan_list_d(p, m.list_d, SARRTStar, np.random.default_rng(0),
                     StopCondition(max_iterations=3000, time_limit_s=120, first_solution=True))
    yield m, p, lp
    p.close()


def robust(p, cand):
    """Tubes of ``cand`` recomputed from the root with its own gains, and the robust check on them."""
    t = p.closed_loop.with_options(gains=cand.gains).tubes(cand.desired, p.root_conditions)
    return t, p.checker.check(t.q_n, t.r_pos, t.u_n, t.r_u)


def threads_the_rings(m, cand):
    """The desired trajectory puts the perch tip at each ring centre, moving along the ring axis."""
    d = cand.desired.samples
    for k, w in zip(cand.target_samples(), m.list_d):
        if w.ring is None:
            continue
        ring = m.ring(w.ring)
        np.testing.assert_allclose(perch_tip_from_desired(d[k], m.robot.perch), ring.center_m, atol=1e-9)
        np.testing.assert_allclose(d[k][D["vel"]], ring.approach_speed_m_s * ring.normal, atol=1e-9)
        np.testing.assert_allclose(d[k][D["acc"]], 0.0, atol=1e-9)


def test_ring_mission_plans_robustly(ring_plan):
    m, p, lp = ring_plan
    assert lp.solved, lp.message
    assert len(lp.candidate.pieces) == len(m.list_d) - 1 == 3
    threads_the_rings(m, lp.candidate)
    _, res = robust(p, lp.candidate)
    assert res.feasible, res.reason
    # the stands are obstacles: with the tip 8.2 cm to the side of ring 1's centre and 10 cm past its plane, the perch
    # lies on a fork tine
    t, _ = robust(p, lp.candidate)
    k = lp.candidate.target_samples()[1]
    ring = m.ring("ring_1")
    q = t.q_n[k : k + 1].copy()
    want = ring.center_m + 0.082 * np.array([-ring.normal[1], ring.normal[0], 0.0]) + 0.1 * ring.normal
    q[0, :3] += want - perch_tip_from_state(q[0], m.robot.perch)
    hit = p.checker.check_states(q)
    assert not hit.feasible and hit.part == "perch" and hit.obstacle.startswith("ring_1/tine"), hit.reason


def test_aoptim_keeps_the_ring_plan_robust_and_catches_both_rings(ring_plan):
    from flightsamp.sim.simulator import SimConfig, Simulator

    m, p, lp = ring_plan
    ap = accuracy_problem(p, m)
    assert ap.targets == (1, 2)
    accepted = []
    res = SAShortcutGains(optimize_gains=True, callback=accepted.append).minimize(
        ap, lp.candidate, np.random.default_rng(1), OptimizeStop(max_iterations=100, time_limit_s=60, patience=100))
    assert res.fun <= res.initial_cost and res.naccepted >= 1
    for ev in accepted + [res.evaluation]:
        t, chk = robust(p, ev.candidate)
        assert chk.feasible, chk.reason
        np.testing.assert_allclose(t.r_q, ev.tubes.r_q, rtol=1e-9, atol=1e-12)
        # and the flight with the caught rings on the perch stays clear with the same tubes around it
        for q, u in zip(ev.payload.q, ev.payload.u):
            k = ev.payload.start
            assert p.checker.check(q, t.r_pos[k:], u, t.r_u[k:]).feasible
    threads_the_rings(m, res.candidate)
    gains = np.concatenate([np.asarray(getattr(res.candidate.gains, f)) for f in ("k_x", "k_v", "k_R", "k_omega")])
    nominal = np.concatenate([np.asarray(getattr(m.controller_gains(), f)) for f in ("k_x", "k_v", "k_R", "k_omega")])
    assert np.all(gains >= 0.5 * nominal - 1e-12) and np.all(gains <= 1.5 * nominal + 1e-12)
    # at the nominal parameters the SIL closed loop (500 Hz RK4) threads both rings with the optimised gains
    sim = Simulator.from_mission(m, res.candidate.gains, SimConfig())
    nominal_params = m.params.with_values(m.uncertainty.names, m.uncertainty.nominal)
    batch = sim.run(res.candidate.desired, sim.bodies_from_params([nominal_params]), ring_mass_kg=np.zeros((1, 2)))
    assert np.all(np.isfinite(batch.ring_caught_s)), batch.ring_miss_m
    assert np.all(batch.ring_miss_m < [r.inner_radius_m for r in m.rings])


def test_perch_tip_sensitivity_matches_finite_differences():
    """∂(x + R t_B)/∂p from Π (body_point_sensitivity) against central differences of closed-loop rollouts."""
    from flightsamp.optimize.base import body_point_radii, body_point_sensitivity
    from flightsamp.planning.base import desired_to_state

    m = load_mission("missions/ring_catching.toml")
    with base_problem(m, integrator="rk4") as p:
        cl = p.closed_loop
        seg = p.steer(desired_to_state(m.list_d[0].q_d), desired_to_state(m.list_d[1].q_d), truncate=False)
        traj = seg.desired
        res = cl.tubes(traj, store_sensitivity=True)
        tip_b = m.robot.perch.tip_body_m
        ks = [len(traj) // 2, len(traj) - 1]
        S = body_point_sensitivity(res.q_n[ks], res.Pi[ks][:, 0:3], res.Pi[ks][:, 6:10], tip_b)
        pn, delta = cl.uncertainty.nominal, cl.uncertainty.delta
        h = 1e-3 * delta
        P = np.concatenate([pn + np.diag(h), pn - np.diag(h)])
        q = cl.simulate(traj, P).q[:, ks]
        tips = np.stack([perch_tip_from_state(q[b], m.robot.perch) for b in range(len(P))])  # (2 n_p, len(ks), 3)
        n = len(pn)
        fd = (tips[:n] - tips[n:]) / (2 * h[:, None, None])  # (n_p, len(ks), 3)
        np.testing.assert_allclose(np.moveaxis(fd, 0, -1), S, rtol=2e-3, atol=1e-4 * np.abs(S).max())
        # radii by eq. 3.8; the tip moves more than the body origin (attitude errors times the 0.5 m lever arm)
        r_tip = body_point_radii(res.q_n[ks], res.Pi[ks][:, 0:3], res.Pi[ks][:, 6:10], delta, tip_b)
        np.testing.assert_allclose(r_tip, np.sqrt(((S * delta) ** 2).sum(-1)), rtol=1e-12)
        assert np.linalg.norm(r_tip[-1]) > np.linalg.norm(res.r_pos[ks[-1]])


def test_ring_missions_optimise_the_perch_tip_in_the_ring_planes():
    from flightsamp.optimize.aoptim import default_cost
    from flightsamp.optimize.base import DEFAULT_INTERESTS, AccuracyCost

    m = load_mission("missions/ring_catching.toml")
    c = default_cost(m)
    assert c.interest == ("tip",) and np.allclose(c.tip_body_m, m.robot.perch.tip_body_m)
    assert [tuple(n) for _, n in c.tip_targets] == [tuple(r.normal) for r in m.rings]
    assert default_cost(load_mission("missions/free_space.toml")).interest == DEFAULT_INTERESTS
    with pytest.raises(ValueError, match="tip_body_m"):
        AccuracyCost(interest=("tip",))


def test_payload_rollouts_match_the_sil_ring_catch(ring_plan):
    """The cost's rollouts with ring 1 on the perch (planning model, RK4 at dt, diagonal inertia) move the tip at ring 2
    as the SIL simulator (500 Hz, ring attached at the plane crossing, with its products of inertia) does. The residual
    is the products of inertia the planning model lacks (the SIL alone, 50 g attached from the start, gives
    full tensor vs diagonal 1.0 cm at ring 2, against a 4.4 cm displacement; 10 g: 1 mm)."""
    from flightsamp.sim.rigid_body import attach_point_mass, body_vector
    from flightsamp.sim.simulator import SimConfig, Simulator

    from flightsamp.optimize.base import attach_payload

    m, p, lp = ring_plan
    ap = accuracy_problem(p, m)
    assert ap.cost.payloads == tuple(tuple(r.mass_kg) for r in m.rings)
    ev = ap.evaluate([lp.candidate])[0]
    pr = ev.payload
    k1, k2 = (lp.candidate.target_samples()[t] for t in ap.targets)
    assert pr.start == k1 and pr.q.shape == (2, len(ev.tubes.q_n) - k1, 13) and pr.u.shape == (2, len(ev.tubes.q_n) - k1, 4)
    np.testing.assert_allclose(pr.q[:, 0], ev.tubes.q_n[[k1, k1]], atol=1e-12)  # the catch starts on the nominal
    sim = Simulator.from_mission(m, lp.candidate.gains, SimConfig())
    nominal = m.params.with_values(m.uncertainty.names, m.uncertainty.nominal)
    tip_nominal = perch_tip_from_state(ev.tubes.q_n[k2], m.robot.perch)
    for scn, ring_kg in enumerate((m.rings[0].mass_kg[0], m.rings[0].mass_kg[1])):
        batch = sim.run(lp.candidate.desired, sim.bodies_from_params([nominal]), ring_mass_kg=np.array([[ring_kg, 0.0]]))
        assert np.isfinite(batch.ring_caught_s[0, 0])
        sil_dev = perch_tip_from_state(batch.q_samples[0, k2], m.robot.perch) - tip_nominal
        plan_dev = perch_tip_from_state(pr.q[scn, k2 - k1], m.robot.perch) - tip_nominal
        assert np.linalg.norm(plan_dev - sil_dev) < 0.3 * np.linalg.norm(sil_dev) + 2e-3
        if scn == 1:  # 50 g at the tip moves it by centimetres: the check has teeth
            assert np.linalg.norm(sil_dev) > 2e-2
    # the payload model is the SIL's point mass without the products of inertia
    tip_b = m.robot.perch.tip_body_m
    a = attach_payload(nominal, 0.03, tip_b)
    b = attach_point_mass(body_vector(nominal), 0.03, tip_b)
    np.testing.assert_allclose([a.m, a.x_cx, a.x_cy, a.x_cz, a.J_x, a.J_y, a.J_z], b[:7], rtol=1e-12)


def test_plane_crossing_finds_the_forward_crossing_nearest_the_sample():
    from flightsamp.optimize.base import plane_crossing

    n, c = np.array([1.0, 0.0, 0.0]), np.zeros(3)
    x = np.linspace(-0.35, 0.65, 11)  # crosses x = 0 between samples 3 (−0.05) and 4 (+0.05)
    pts = np.c_[x, 0.1 * x, np.zeros(11)]
    i, lam = plane_crossing(pts, 8, c, n)
    assert i == 3 and lam == pytest.approx(0.5)
    assert plane_crossing(pts[::-1], 5, c, n) is None  # backwards through the plane: not threading it
    assert plane_crossing(pts + [1.0, 0, 0], 5, c, n) is None
    back = np.r_[pts, pts[::-1][1:], pts[1:]]  # forward at 3.5, back, forward again at 23.5: the nearest wins
    assert plane_crossing(back, 22, c, n)[0] == 23 and plane_crossing(back, 2, c, n)[0] == 3


def test_ring_cost_is_taken_where_the_nominal_tip_crosses_the_ring_plane(ring_plan):
    """The SIL judges a catch where the tip crosses the ring plane; the cost's bias is taken there too: at p_n and
    without ring masses the SIL's miss at ring 1 equals the planning nominal's in-plane offset at its crossing."""
    from flightsamp.sim.simulator import SimConfig, Simulator

    from flightsamp.optimize.base import body_point, plane_crossing, ring_plane_basis

    m, p, lp = ring_plan
    ap = accuracy_problem(p, m)
    ev = ap.evaluate([lp.candidate])[0]
    k1 = lp.candidate.target_samples()[1]
    ring = m.ring("ring_1")
    tips = body_point(ev.tubes.q_n, m.robot.perch.tip_body_m)
    i, lam = plane_crossing(tips, k1, ring.center_m, ring.normal)
    at = (1 - lam) * tips[i] + lam * tips[i + 1] - ring.center_m
    sim = Simulator.from_mission(m, lp.candidate.gains, SimConfig())
    nominal = m.params.with_values(m.uncertainty.names, m.uncertainty.nominal)
    batch = sim.run(lp.candidate.desired, sim.bodies_from_params([nominal]), ring_mass_kg=np.zeros((1, 2)))
    assert abs(np.linalg.norm(at) - batch.ring_miss_m[0, 0]) < 2e-3
    # the cost's ring-1 values are at least that offset along the lateral and the vertical directions
    U = ring_plane_basis(ring.normal)
    assert np.all(ev.radii[0] >= np.abs(U @ at) - 1e-12)


def test_validation_measures_tube_coverage_until_the_first_catch(ring_plan):
    """The tubes bound the vehicle without payload: a rollout's tube ratio counts the samples before its first catch
    only (after it, the caught ring's mass is outside the parametric model)."""
    from flightsamp.sim.monte_carlo import MonteCarloConfig, ValidationProblem, default_sim_config, run_monte_carlo

    m, p, lp = ring_plan
    t = p.closed_loop.tubes(lp.candidate.desired, p.root_conditions)
    vp = ValidationProblem(m, lp.candidate.desired, lp.candidate.gains, m.uncertainty, q_n=t.q_n, r_q=t.r_q)
    cfg = MonteCarloConfig(keep_paths=0)
    rep = run_monte_carlo(vp, rollouts=12, seed=3, config=cfg)
    assert rep["tube_window"] == "until the first ring is caught"
    # recompute one caught rollout's ratio by hand from the simulator, before and after its catch
    from flightsamp.sim.monte_carlo import draw_rollouts

    P, masses = draw_rollouts(vp, 3, 0, 12, "ellipsoid")   # the run's draws
    sim = vp.simulator(default_sim_config("quadrotor"))
    names = m.uncertainty.names
    batch = sim.run(vp.desired, sim.bodies_from_draws(names, P), ring_mass_kg=masses, x0=sim.initial_states(vp.desired, names, P))
    nom = sim.run(vp.desired, sim.bodies_from_params([m.params.with_values(names, m.uncertainty.nominal)]),
                  ring_mass_kg=np.zeros((1, 2))).q_samples[0]
    caught = np.flatnonzero(np.isfinite(batch.ring_caught_s[:, 0]))
    assert caught.size
    r = t.r_q[:, :3]
    ok = r > 1e-6
    after_exceeds = 0
    for b in caught:
        before = vp.desired.time_s < batch.ring_caught_s[b, 0]
        ratio = np.where(ok, np.abs(batch.q_samples[b, :, :3] - nom[:, :3]) / np.where(ok, r, 1.0), 0.0)
        assert rep.per_rollout["worst_tube_ratio"][b] == pytest.approx(ratio[before].max(), rel=1e-9)
        after_exceeds += ratio[~before].max() > ratio[before].max() + 0.05
    assert after_exceeds  # the window matters: after a catch some rollout leaves its tube by more
