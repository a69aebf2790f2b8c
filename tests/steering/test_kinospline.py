"""Kinosplines: bounds, boundary conditions, continuity, optimality (ruckig, LP), synchronisation."""

from __future__ import annotations

import numpy as np
import pytest
import ruckig
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from kino_reference import brute_force_common_duration, exact_extrema, lp_feasible, piece_states
from numba import njit

from flightsamp.layout import QUADROTOR_DESIRED
from flightsamp.steering import _kinospline as kk
from flightsamp.steering import kinospline as ks
from flightsamp.steering._kinospline import f3, sync

BC_TOL = 1e-9  # boundary conditions, relative to the scale of the move
BOUND_TOL = 1e-9  # bounds, relative
LIM = ks.POSITION_LIMITS


def feasible(start, goal, lim) -> bool:
    return kk.check_boundary(start[1], start[2], goal[1], goal[2], np.asarray(lim, float)) == kk.OK


def random_case(rng, lim=LIM, dx_scale=3.0):
    """A random feasible (start, goal) pair of one axis, with states anywhere inside the bounds."""
    v_max, a_max = lim[0], lim[1]
    while True:
        start = np.array([rng.uniform(-1, 1), rng.uniform(-v_max, v_max), rng.uniform(-a_max, a_max)])
        goal = np.array([start[0] + dx_scale * rng.standard_normal(), rng.uniform(-v_max, v_max), rng.uniform(-a_max, a_max)])
        k = rng.integers(4)  # sometimes states at rest or at the bounds
        if k == 1:
            start[1:] = 0.0
            goal[1:] = 0.0
        elif k == 2:
            start[2] = a_max * np.sign(start[2])
        if feasible(start, goal, lim):
            return start, goal


def check_profile(p, start, goal, lim):
    """Boundary conditions, bounds and continuity of one axis profile."""
    scale = 1.0 + abs(goal[0] - start[0]) + abs(start[1]) + abs(goal[1])
    x, v, a, j = p.evaluate(0.0)
    assert np.allclose([x, v, a, j], [*start, 0.0], rtol=0, atol=BC_TOL * scale)
    x, v, a, j = p.evaluate(p.duration)
    assert abs(x - goal[0]) <= BC_TOL * scale
    assert abs(v - goal[1]) <= BC_TOL * scale
    assert abs(a - goal[2]) <= BC_TOL * scale
    assert abs(j) <= BC_TOL * scale * lim[2]
    # end state of an independent numpy integration of the pieces agrees
    _, end = piece_states(p)
    assert np.allclose(end, [goal[0], goal[1], goal[2], 0.0], rtol=0, atol=BC_TOL * scale * max(1.0, lim[2]))
    vm, am, jm, sm = exact_extrema(p)
    assert vm <= lim[0] * (1 + BOUND_TOL)
    assert am <= lim[1] * (1 + BOUND_TOL)
    assert jm <= lim[2] * (1 + BOUND_TOL)
    assert sm <= lim[3] * (1 + BOUND_TOL)
    # continuity of x, v, a, j across every switching time
    for t in p.switch_times[1:-1]:
        if 0 < t < p.duration:
            left = np.array(p.evaluate(t - 1e-10))
            right = np.array(p.evaluate(t + 1e-10))
            assert np.allclose(left, right, rtol=0, atol=1e-8 * max(1.0, lim[3]))


def ruckig_duration(start, goal, lim):
    otg = ruckig.Ruckig(1)
    inp = ruckig.InputParameter(1)
    inp.current_position, inp.current_velocity, inp.current_acceleration = [start[0]], [start[1]], [start[2]]
    inp.target_position, inp.target_velocity, inp.target_acceleration = [goal[0]], [goal[1]], [goal[2]]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [lim[0]], [lim[1]], [lim[2]]
    traj = ruckig.Trajectory(1)
    res = otg.calculate(inp, traj)
    assert res in (ruckig.Result.Working, ruckig.Result.Finished)
    return traj.duration


# ----------------------------------------------------------------------------------------------
# One axis: contracts
# ----------------------------------------------------------------------------------------------

state = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(s=state, g=state, dx=st.floats(-6, 6), lim_k=st.sampled_from([0, 1, 2, 3]))
def test_bounds_boundary_conditions_continuity(s, g, dx, lim_k):
    lim = [LIM, ks.YAW_LIMITS, np.array([2.0, 3.0, 4.0, 50.0]), np.array([1.0, 0.5, 0.4, 0.3])][lim_k]
    start = np.array([0.3, s[1] * lim[0], s[2] * lim[1]])
    goal = np.array([0.3 + dx, g[1] * lim[0], g[2] * lim[1]])
    if not feasible(start, goal, lim):
        with pytest.raises(ValueError, match="infeasible"):
            ks.solve_axis(start, goal, lim)
        return
    p = ks.solve_axis(start, goal, lim)
    check_profile(p, start, goal, lim)


@pytest.mark.parametrize(
    "start, goal",
    [
        ([0, 0, 0], [0, 0, 0]),  # no move
        ([0, 2, 0], [0, 2, 0]),  # same state while moving: zero duration
        ([0, 0, 0], [1e-9, 0, 0]),  # tiny move
        ([0, 0, 0], [100, 0, 0]),  # long move, cruise at v_max
        ([0, 5, 0], [30, 5, 0]),  # start and end at v_max
        ([0, -5, 0], [30, 5, 0]),  # reverse from -v_max
        ([0, 4, 0], [0.1, 4, 0]),  # overshoot and come back
        ([0, 0, 1.5], [0, 0, -1.5]),  # accelerations at the bounds
        ([0, -2.51, 1.08], [-0.17, 2.13, 1.13]),
        ([0, 4.9, 0.5], [1, -4.9, 0.5]),
    ],
)
def test_edge_cases(start, goal):
    start, goal = np.array(start, float), np.array(goal, float)
    p = ks.solve_axis(start, goal, LIM)
    check_profile(p, start, goal, LIM)


def test_long_move_is_analytic():
    # rest to rest over 100 m: T = 100/v + time of one velocity change 0 → v_max
    p = ks.solve_axis([0, 0, 0], [100, 0, 0], LIM)
    v_max, a_max, _, s_max = LIM
    tau = np.sqrt(a_max / s_max)  # jerk pulse to a_max (jerk peak 6.7 < 15: no jerk plateau)
    t_vel_change = 2 * (2 * tau) + (v_max / a_max - 2 * tau)
    assert p.duration == pytest.approx(100 / v_max + t_vel_change, rel=1e-12)


@pytest.mark.parametrize(
    "start, goal, lim, what",
    [
        ([0, 6, 0], [1, 0, 0], LIM, "start state infeasible"),
        ([0, 0, 2], [1, 0, 0], LIM, "start state infeasible"),
        ([0, 0, 0], [1, 0, -1.6], LIM, "goal state infeasible"),
        ([0, 4.99, 1.5], [1, 0, 0], LIM, "start state infeasible"),  # overshoots v_max while braking the acceleration
        ([0, 0, 0], [1, 4.99, -1.5], LIM, "goal state infeasible"),
        ([0, 0, 0], [1, 0, 0], [5, 1.5, 0, 30], "positive"),
    ],
)
def test_infeasible_raises(start, goal, lim, what):
    with pytest.raises(ValueError, match=what):
        ks.solve_axis(start, goal, lim)


def test_bad_shapes_raise():
    with pytest.raises(ValueError, match="shape"):
        ks.steer(np.zeros((4, 2)), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="limits"):
        ks.steer(np.zeros((2, 3)), np.zeros((2, 3)), np.ones((3, 4)))


# ----------------------------------------------------------------------------------------------
# Optimality
# ----------------------------------------------------------------------------------------------


def test_ruckig_is_a_lower_bound_and_limit():
    """Same v/a/j: ruckig's jerk-limited optimum ≤ ours; with s_max → 1e6, ours → ruckig's.

    Measured on 600 cases (seed 7): all within 0.5 %, the worst 0.0053 % (before the mirrored S2
    family: 599, the worst 0.59 %).
    """
    rng = np.random.default_rng(7)
    ratios = []
    for _ in range(200):
        start, goal = random_case(rng)
        t_r = ruckig_duration(start, goal, LIM)
        t = ks.solve_axis(start, goal, LIM).duration
        assert t >= t_r * (1 - 1e-9)
        lim_hi = np.array([LIM[0], LIM[1], LIM[2], 1e6])
        if not feasible(start, goal, lim_hi):
            continue
        t_hi = ks.solve_axis(start, goal, lim_hi).duration
        assert t_hi >= t_r * (1 - 1e-9)
        ratios.append(t_hi / t_r)
    ratios = np.array(ratios)
    assert ratios.max() <= 1.005, np.sort(ratios)[-5:]


@pytest.mark.parametrize(
    "start, goal",
    [
        # an a_max hold, then a dip below zero and back up: the velocity change after the hold is not
        # the time-optimal one on its own (its up-down peak is faster for that Δv), so only the
        # mirrored S2 (the first change solved, the dip scanned) holds it
        ([0.2890432460469494, 2.209727918099774, 1.490313495093941], [3.182040350630235, 3.4302506684158622, 0.831347427159546]),
        # the same with the roles swapped: needs the F3 fallback scan
        ([-0.051553427822365494, 1.0560264601159544, -1.5], [1.5926079308929713, 2.1554603149552607, 1.308707473689703]),
        # a reversal from −4 m/s to +4.5 m/s: neither S2 nor S1 has a member, only F3 (cruise)
        ([0.2358256837689039, -3.996193075960747, -0.7190817995098957], [1.6164484625835445, 4.522319384229336, 0.9513958262351125]),
    ],
)
def test_ruckig_limit_regressions(start, goal):
    """Hard cases of the seed-7 set (each needs the family named above it): with s_max = 1e6 within 0.1 % of ruckig."""
    start, goal = np.array(start), np.array(goal)
    lim_hi = np.array([LIM[0], LIM[1], LIM[2], 1e6])
    p = ks.solve_axis(start, goal, lim_hi)
    check_profile(p, start, goal, lim_hi)
    t_r = ruckig_duration(start, goal, LIM)
    assert t_r * (1 - 1e-9) <= p.duration <= 1.001 * t_r
    # and at the default snap bound: never slower than the nested structure, within bounds
    p = ks.solve_axis(start, goal, LIM)
    check_profile(p, start, goal, LIM)
    dur, snap = np.zeros(kk.NPIECE), np.zeros(kk.NPIECE)
    t_nested = f3._f3_best(start[1], start[2], goal[0] - start[0], goal[1], goal[2], LIM, dur, snap, 1e300, -1.0)
    assert p.duration <= t_nested * (1 + 1e-9)


def test_within_one_percent_of_lp_optimum():
    """Against the discretised LP optimum: within 1 % on ≥ 95 % of random cases, never more than 10 % off.

    "Within 1 %" is "the LP has no solution in duration t / 1.01" (and "10 % off" the same at t / 1.1): one LP
    solve per case, taking the LP's feasibility as non-decreasing in the duration, as a bisection of its optimum does.
    """
    rng = np.random.default_rng(11)
    cases = slow = 0
    for i in range(24):
        lim = LIM if i % 3 else np.array([2.0, 1.0, 1.5, 4.0])  # the second set makes the jerk bound bind
        start, goal = random_case(rng, lim, dx_scale=1.5)
        t = ks.solve_axis(start, goal, lim).duration
        if t < 1e-6:
            continue
        cases += 1
        if lp_feasible(t / 1.01, start, goal, lim):
            slow += 1
            assert not lp_feasible(t / 1.1, start, goal, lim), (start.tolist(), goal.tolist(), lim.tolist(), t)
    assert cases >= 20 and slow <= 0.05 * cases, (cases, slow)


def test_roots_next_to_the_vanishing_first_pulse():
    """x(T) of S2 has a square-root cusp where its first pulse vanishes (p1 = a0); roots on both sides of it
    fall into one scan interval unless the scan brackets the cusp. This bench case (x axis) must find the
    LP optimum within 1 % (missing the roots gives a profile about ten times longer)."""
    start = np.array([0.3632489945880195, -1.965115070342995, -0.6174208455150481])
    goal = np.array([-0.7469550759006998, -2.0555820455361182, -0.18238092911865111])
    p = ks.solve_axis(start, goal, LIM)
    check_profile(p, start, goal, LIM)
    assert p.duration < 0.55
    assert not lp_feasible(p.duration / 1.01, start, goal, LIM)


def test_never_slower_than_the_nested_thesis_structure():
    """Fig. 3.6's structure (velocity change, cruise at any velocity, velocity change) is never faster."""
    rng = np.random.default_rng(3)
    dur, snap = np.zeros(kk.NPIECE), np.zeros(kk.NPIECE)
    for _ in range(300):
        start, goal = random_case(rng)
        t = ks.solve_axis(start, goal, LIM).duration
        t_nested = f3._f3_best(start[1], start[2], goal[0] - start[0], goal[1], goal[2], LIM, dur, snap, 1e300, -1.0)
        assert t <= t_nested * (1 + 1e-9)


def test_short_move_beats_zero_jerk_at_zero_acceleration():
    """Rest to rest over a short move: the acceleration crosses zero at nonzero jerk (≈ 7 % faster)."""
    dur, snap = np.zeros(kk.NPIECE), np.zeros(kk.NPIECE)
    p = ks.solve_axis([0, 0, 0], [0.05, 0, 0], LIM)
    t_nested = f3._f3_best(0.0, 0.0, 0.05, 0.0, 0.0, LIM, dur, snap, 1e300, -1.0)
    assert p.duration < 0.95 * t_nested
    # bang-bang snap with three switchings: arcs τ, (1+√2)τ, (1+√2)τ, τ (a(T) = 0 needs τ2 = √2 τ1)
    arcs = []
    for d, s in zip(p.durations, p.snaps, strict=True):
        if d > 0:
            if arcs and arcs[-1][1] == s:
                arcs[-1][0] += d
            else:
                arcs.append([d, s])
    assert [s for _, s in arcs] == [LIM[3], -LIM[3], LIM[3], -LIM[3]]
    tau = arcs[0][0]
    assert np.allclose([d for d, _ in arcs], np.array([1, 1 + 2**0.5, 1 + 2**0.5, 1]) * tau, rtol=1e-9)


# ----------------------------------------------------------------------------------------------
# Several axes
# ----------------------------------------------------------------------------------------------


def random_multi(rng, n_axes=4):
    lims = ks.DEFAULT_LIMITS[:n_axes]
    pairs = [random_case(rng, lims[i], dx_scale=1.0) for i in range(n_axes)]
    return np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs]), lims


def test_synchronised_axes():
    rng = np.random.default_rng(5)
    for _ in range(40):
        start, goal, lims = random_multi(rng)
        k = ks.steer(start, goal, lims)
        assert k.duration >= k.optimal_durations.max() * (1 - 1e-12)
        for i, p in enumerate(k.axes):
            assert abs(p.duration - k.duration) <= 1e-12 * (1 + k.duration)
            check_profile(p, start[i], goal[i], lims[i])
        end = k.evaluate(k.duration)
        scale = 1 + np.abs(goal - start).max()
        assert np.allclose(end[:, :3], goal, rtol=0, atol=BC_TOL * scale)
        assert ks.distance(start, goal, lims) == pytest.approx(k.optimal_durations.max(), rel=1e-12)


def test_faster_axes_are_stretched_exactly():
    start = np.array([[0, 0, 0], [0, 1, 0], [0, 0, 0.5], [0, 0, 0]], float)
    goal = np.array([[3, 0, 0], [0.2, 0, 0], [0, 0, 0], [0.1, 0, 0]], float)
    k = ks.steer(start, goal)
    assert k.optimal_durations[0] == k.optimal_durations.max()
    assert k.duration == pytest.approx(k.optimal_durations[0], rel=1e-13)
    assert np.allclose(k.evaluate(k.duration)[:, :3], goal, atol=1e-9)


def test_axis_looping_back_to_its_moving_start_state():
    """An axis whose goal is its start state while moving: optimal duration 0, but lasting T > 0 needs a loop
    (ahead, back and through again), which no duration below some T_min allows. The common duration stays
    that of a short loop, not the far longer snap-scaled duration of the axis."""
    start = np.zeros((4, 3))
    start[:, 1] = [1.0, 0.2, 0.0, 0.1]
    goal = start.copy()
    goal[0, 0] = 0.5
    k = ks.steer(start, goal)
    assert k.optimal_durations[1] == 0.0 and k.optimal_durations[3] == 0.0
    assert k.duration < 6.0
    for i, p in enumerate(k.axes):
        assert abs(p.duration - k.duration) <= 1e-12 * (1 + k.duration)
        check_profile(p, start[i], goal[i], ks.DEFAULT_LIMITS[i])


def check_synchronised(k, start, goal, lims):
    """Every axis lasts the common duration, starts and ends exactly in its states, within its bounds."""
    for i, p in enumerate(k.axes):
        assert abs(p.duration - k.duration) <= 1e-12 * (1 + k.duration)
        check_profile(p, start[i], goal[i], lims[i])
    scale = 1 + np.abs(goal - start).max()
    assert np.allclose(k.evaluate(k.duration)[:, :3], goal, rtol=0, atol=BC_TOL * scale)


def test_blocked_axis_takes_the_shortest_loop():
    """Issue 23: y moves at 2 m/s and must come back to the same state, so it lasts 0 s or a loop of at
    least 6.228 s (decelerate to −2 m/s and back, the thesis's synchronisation); x alone takes 3.718 s.
    The common duration is that loop, not the 7.493 s the stepped search reached."""
    start = np.array([[0, 0, 0], [1, 2, 0], [0, 0, 0], [0, 0, 0]], float)
    goal = np.array([[4, 0, 0], [1, 2, 0], [1, 0, 0], [0.5, 0, 0]], float)
    lims = ks.DEFAULT_LIMITS
    k = ks.steer(start, goal, lims)
    assert np.allclose(k.optimal_durations, [3.7183, 0.0, 2.0904, 3.0803], atol=1e-4)
    assert k.optimal_durations.max() < k.duration <= 6.23
    check_synchronised(k, start, goal, lims)
    # no common duration below it on a fine scan: the loop is the shortest one
    t_bf = brute_force_common_duration(start, goal, lims, 1.01 * k.duration)
    assert t_bf is not None and k.duration <= 1.001 * t_bf
    assert t_bf >= k.duration * (1 - 2.5e-4)


def moving_multi(rng, lims=ks.DEFAULT_LIMITS):
    """A 4-axis case whose axes often move at both ends: per axis the goal is the start state moved a
    little, or that with the velocity reversed, or an independent state."""
    while True:
        start, goal = np.zeros((4, 3)), np.zeros((4, 3))
        for i in range(4):
            v, a = lims[i, 0], lims[i, 1]
            start[i] = [rng.uniform(-2, 2), rng.uniform(-v, v) / 2, rng.uniform(-a, a) / 2]
            kind = rng.integers(4)
            if kind < 3:
                goal[i] = [start[i, 0] + 0.04 * v * rng.standard_normal(), start[i, 1] * (1 if kind < 2 else -1), start[i, 2]]
            else:
                goal[i] = [rng.uniform(-2, 2), rng.uniform(-v, v) / 2, rng.uniform(-a, a) / 2]
        if all(feasible(start[i], goal[i], lims[i]) for i in range(4)):
            return start, goal


def test_synchronised_duration_against_brute_force():
    """Seeded cases with blocked axes: the common duration is within 0.1 % of the smallest one a brute-force
    scan of every axis's feasible durations finds (relative grid step 2.5e-4), never far below
    it (that would be a duration the scan says some axis cannot last), and every axis fits it exactly."""
    rng = np.random.default_rng(23)
    lims = ks.DEFAULT_LIMITS
    blocked = 0
    for _ in range(400):
        start, goal = moving_multi(rng)
        k = ks.steer(start, goal, lims)
        check_synchronised(k, start, goal, lims)
        t_lo = k.optimal_durations.max()
        assert k.duration >= t_lo * (1 - 1e-12)
        if k.duration <= t_lo * (1 + 1e-12):
            continue
        blocked += 1
        t_bf = brute_force_common_duration(start, goal, lims, 1.02 * k.duration)
        assert t_bf is not None
        assert t_bf * (1 - 1e-3) <= k.duration <= 1.001 * t_bf, (start.tolist(), goal.tolist(), k.duration, t_bf)
        if blocked == 4:
            break
    assert blocked == 4


def test_moving_starts_equal_to_goals():
    """Axes that must come back to their moving start state: each lasts 0 s or at least its own shortest
    loop, so the common duration is the longest of those loops (each measured next to an axis at rest)."""
    lims = ks.DEFAULT_LIMITS
    start = np.array([[0.5, 2.0, 0.0], [-1.0, -1.0, 0.0], [1.0, 0.5, 0.3], [0.2, 0.1, 0.0]])
    goal = start.copy()
    goal[2, 0] += 0.0  # the same state exactly
    loops = []
    for i in range(4):
        s2 = np.array([start[i], [0.0, 0.0, 0.0]])
        g2 = np.array([goal[i], [1e-3, 0.0, 0.0]])
        k2 = ks.steer(s2, g2, lims[[i, 0]])
        assert k2.optimal_durations[0] == 0.0 and k2.duration > 1.0
        check_synchronised(k2, s2, g2, lims[[i, 0]])
        loops.append(k2.duration)
    # all four together, and then with one of them moving on: the longest loop
    goal[0, 0] += 1e-3
    k = ks.steer(start, goal, lims)
    check_synchronised(k, start, goal, lims)
    t_bf = brute_force_common_duration(start, goal, lims, 1.02 * k.duration)
    assert t_bf is not None and k.duration <= 1.001 * t_bf
    assert k.duration >= max(loops[1:]) * (1 - 1e-9)


def test_zero_displacement_axes_with_opposite_velocities():
    """An axis from +v to −v over no displacement can cruise at rest for any time: never blocked; here two
    of them next to an axis that must loop back to its moving state, which sets the duration."""
    lims = ks.DEFAULT_LIMITS
    start = np.array([[0.0, 2.0, 0.0], [0.0, -1.5, 0.0], [0.3, 1.0, 0.0], [0.0, 0.2, 0.0]])
    goal = np.array([[0.0, -2.0, 0.0], [0.0, 1.5, 0.0], [0.3, 1.0, 0.0], [0.0, -0.2, 0.0]])
    k = ks.steer(start, goal, lims)
    check_synchronised(k, start, goal, lims)
    s2, g2 = np.array([start[2], [0, 0, 0]]), np.array([goal[2], [1e-3, 0, 0]])
    t_loop = ks.steer(s2, g2, lims[[2, 0]]).duration
    assert k.duration == pytest.approx(max(t_loop, k.optimal_durations.max()), rel=1e-9)
    t_bf = brute_force_common_duration(start, goal, lims, 1.02 * k.duration)
    assert t_bf is not None and k.duration <= 1.001 * t_bf
    # on their own (no blocked axis) they take the slowest optimum exactly
    k = ks.steer(start[[0, 1, 3]], goal[[0, 1, 3]], lims[[0, 1, 3]])
    check_synchronised(k, start[[0, 1, 3]], goal[[0, 1, 3]], lims[[0, 1, 3]])
    assert k.duration == pytest.approx(k.optimal_durations.max(), rel=1e-12)


def test_sample_layout_and_exact_evaluation():
    rng = np.random.default_rng(9)
    start, goal, lims = random_multi(rng)
    k = ks.steer(start, goal, lims)
    tr = k.sample(0.05)
    assert tr.layout is QUADROTOR_DESIRED
    assert len(tr) == int(np.floor(k.duration / 0.05 + 1e-9)) + 1
    t = tr.time_s
    ev = k.evaluate(t)
    assert np.allclose(tr["pos"], ev[:, :3, 0])
    assert np.allclose(tr["vel"], ev[:, :3, 1])
    assert np.allclose(tr["acc"], ev[:, :3, 2])
    assert np.allclose(tr["yaw"][:, 0], ev[:, 3, 0])
    assert np.allclose(tr["yaw_rate"][:, 0], ev[:, 3, 1])
    assert np.allclose(tr.extras["jerk"], ev[:, :3, 3])
    assert tr.extras["snap"].shape == (len(tr), 3)
    # velocity is the derivative of position (exact evaluation between samples)
    h = 1e-6
    tm = 0.37 * k.duration
    fd = (k.evaluate(tm + h) - k.evaluate(tm - h)) / (2 * h)
    assert np.allclose(fd[:, 0], k.evaluate(tm)[:, 1], atol=1e-6)


def test_truncation():
    start = np.zeros((4, 3))
    goal = np.array([[4, 0, 0], [1, 0, 0], [0, 0, 0], [0.5, 0, 0]], float)
    k = ks.steer(start, goal)
    assert k.duration > 1.0
    kt = k.truncated(1.0)
    assert kt.duration == 1.0
    assert np.allclose(kt.end_state, k.evaluate(1.0)[:, :3])
    assert np.allclose(kt.goal, kt.end_state)
    # each axis's own optimum (solved on first use for the axes the synchronisation only fitted)
    # refers to the goal steered to, also after a cut
    own = [ks.solve_axis(start[i], goal[i], ks.DEFAULT_LIMITS[i]).duration for i in range(4)]
    for kk_ in (kt, k.truncated(1.0, zero_jerk=True), k):
        assert np.allclose(kk_.optimal_durations, own, rtol=1e-12)
    assert len(kt.sample(0.05)) == 21
    steering = ks.KinosplineSteering()
    assert steering.steer(start, goal).duration == 1.0
    assert ks.KinosplineSteering(max_duration=None).steer(start, goal).duration == pytest.approx(k.duration)


def test_zero_jerk_truncation_is_continuous_up_to_the_jerk():
    """A node at a truncated end: the next kinospline starts at zero jerk, and so does the cut's end.

    Over random long moves cut at random times: the cut lasts exactly T, starts like the original and
    follows it up to where its jerk ramp begins, keeps every bound (exact extrema), and ends at zero
    jerk; the kinospline steered on from its end state joins it continuously in x, v, a and j.
    """
    rng = np.random.default_rng(21)
    lims = ks.DEFAULT_LIMITS
    ramped = 0
    for _ in range(60):
        start, goal, _ = random_multi(rng)
        goal[:, 0] = start[:, 0] + 4 * (goal[:, 0] - start[:, 0])
        k = ks.steer(start, goal, lims)
        if k.duration <= 1.0:
            continue
        t_cut = float(rng.uniform(0.2, 1.0))
        kt = k.truncated(t_cut, zero_jerk=True)
        assert kt.duration == t_cut
        ramped += int(np.sum(kt._truncation_modes == 1))
        assert np.allclose(kt.evaluate(0.0), k.evaluate(0.0), rtol=0, atol=1e-12)
        end = kt.state(t_cut)
        modes = kt._truncation_modes
        assert np.all(np.abs(end[modes != 2, 3]) <= 1e-9 * lims[modes != 2, 2])
        assert np.allclose(kt.end_state, end[:, :3], rtol=0, atol=1e-12)
        for i, p in enumerate(kt.axes):
            cut = np.diff(np.minimum(np.concatenate([[0.0], np.cumsum(p.durations)]), t_cut))
            vm, am, jm, sm = exact_extrema(ks.AxisProfile(p.start, cut, p.snaps, t_cut))
            assert vm <= lims[i, 0] * (1 + BOUND_TOL) and am <= lims[i, 1] * (1 + BOUND_TOL)
            assert jm <= lims[i, 2] * (1 + BOUND_TOL) and sm <= lims[i, 3] * (1 + BOUND_TOL)
            # the cut follows the original until its ramp begins (at least up to the last knot before it)
            t_same = p.switch_times[p.switch_times < t_cut - 1e-12]
            t_same = t_same[-2] if len(t_same) >= 2 else 0.0
            ts = np.linspace(0.0, t_same, 5)
            assert np.allclose(kt.state(ts)[:, i], k.state(ts)[:, i], rtol=0, atol=1e-9)
        try:
            nxt = ks.steer(kt.end_state, goal, lims)
        except ValueError:
            continue  # an end state that cannot stop its acceleration within v_max: no next edge
        junction = np.abs(nxt.state(0.0)[:, :4] - end[:, :4])
        assert np.all(junction <= 1e-9 * (1 + np.abs(end[:, :4]))), junction
    assert ramped >= 20  # the ramp is exercised, not only cuts that already had zero jerk
    # the planners' Steering uses it; the default cut stays the exact restriction
    steering = ks.KinosplineSteering()
    start, goal, _ = random_multi(np.random.default_rng(4))
    goal[:, 0] += 5.0
    assert abs(steering.steer(start, goal).state(1.0)[:, 3]).max() <= 1e-9 * lims[:, 2].max()
    k = ks.steer(start, goal, lims)
    assert np.array_equal(k.truncated(0.7).state(0.7), k.state(0.7))


def test_yaw_wrap_and_planar():
    steering = ks.KinosplineSteering(planar=True)
    start = np.array([[0, 0, 0], [0, 0, 0], [1.0, 0, 0], [3.0, 0, 0]], float)
    goal = np.array([[0.5, 0, 0], [0, 0, 0], [2.0, 0.1, 0], [-3.0, 0, 0]], float)
    k = steering.steer(start, goal)
    end = ks.KinosplineSteering(planar=True, max_duration=None).steer(start, goal).end_state
    assert end[2, 0] == pytest.approx(1.0)  # z kept
    assert end[3, 0] == pytest.approx(-3.0 + 2 * np.pi)  # the short way round
    assert k.duration <= 1.0


def test_quasi_metric():
    a = np.array([[0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]], float)
    b = np.array([[1, 1, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]], float)
    assert ks.distance(a, a) == 0.0
    assert ks.distance(b, b) == 0.0
    d_ab, d_ba = ks.distance(a, b), ks.distance(b, a)
    assert d_ab > 0 and d_ba > 0 and d_ab != pytest.approx(d_ba)  # not symmetric
    assert ks.steer(a, b).duration == pytest.approx(d_ab)


@njit
def _numba_argsort_neg(est):
    return np.argsort(-est)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.sampled_from([0.0, 1.0, 2.5, -1.0, 2.5, np.inf, -np.inf, np.nan]), min_size=0, max_size=15))
def test_axis_order_is_numbas_argsort(values):
    """The synchronisation's axis order (decreasing estimate, NaN last) is numba's np.argsort(-est) for up to
    15 axes, ties and NaN included."""
    est = np.array(values, dtype=np.float64)
    assert sync._order_decreasing(est).tolist() == _numba_argsort_neg(est).tolist()
