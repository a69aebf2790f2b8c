"""Robust feasibility (appendix A): known poses, tube monotonicity, input check, result object."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from worlds_testdata import MINIMAL, MINIMAL_BLOCK, MISSIONS_DIR

from flightsamp.layout import QUADROTOR_STATE
from flightsamp.worlds import load_mission, loads_mission
from flightsamp.worlds.feasibility import CollisionWorld, FeasibilityChecker, Status
from flightsamp.worlds.geometry import Box, Cylinder, Sphere


def states(pos, yaw=0.0):
    """Hovering quadrotor states at positions (N, 3) with heading ``yaw``."""
    pos = np.atleast_2d(np.asarray(pos, dtype=float))
    q = np.zeros((len(pos), QUADROTOR_STATE.size))
    q[:, QUADROTOR_STATE["pos"]] = pos
    q[:, 6] = math.cos(yaw / 2)
    q[:, 9] = math.sin(yaw / 2)
    return q


def tube(n, r):
    return np.full((n, 3), float(r))


# (position, tube radius, expected obstacle or None) in the window world; frame box ±0.25 x ±0.25, z −0.15 … +0.04
KNOWN = [
    ((0.05, 0.60, 1.00), 0.0, None),  # centre of the window
    ((0.05, 0.60, 1.00), 0.05, None),  # margins 0.30 (y) and 0.20/0.31 (z) > 0.05
    ((0.05, 0.60, 1.00), 0.25, "window/bottom"),  # z margin below is 0.20
    ((0.05, 0.00, 1.00), 0.0, "window/left"),  # in the wall
    ((-1.00, 0.00, 1.00), 0.30, None),  # open space
    ((0.05, 0.60, 1.30), 0.0, None),  # top of the frame 1.34 < 1.35
    ((0.05, 0.60, 1.30), 0.02, "window/top"),
    ((-0.35, 0.00, 1.00), 0.0, None),  # 0.05 m in front of the wall
    ((-0.35, 0.00, 1.00), 0.06, "window/left"),
    ((-0.35, 0.00, 1.00), 0.04, None),
    ((-1.00, 0.00, 0.32), 0.0, None),  # frame bottom 0.17, floor top 0.15
    ((-1.00, 0.00, 0.32), 0.03, "floor"),
]


@pytest.mark.parametrize("pos,r,hit", KNOWN)
def test_known_poses_in_the_window_world(window_checker, pos, r, hit):
    res = window_checker.check_states(states(pos), tube(1, r) if r else None)
    assert (res.obstacle if not res.feasible else None) == hit, res.reason


def test_millimetre_resolution(window_checker):
    # frame bottom 1 mm into / above the floor top (z = 0.15)
    assert not window_checker.check_states(states((-1.0, 0.0, 0.299))).feasible
    assert window_checker.check_states(states((-1.0, 0.0, 0.301))).feasible
    assert not window_checker.check_states(states((-1.0, 0.0, 0.311)), tube(1, 0.012)).feasible
    assert window_checker.check_states(states((-1.0, 0.0, 0.311)), tube(1, 0.010)).feasible


def test_rotation_matters(window_checker):
    # 0.30 m from the wall: free when axis-aligned (half-width 0.25), hits with 45° yaw (half-diagonal 0.354)
    p = (-0.35, 0.0, 1.0)
    assert window_checker.check_states(states(p, 0.0)).feasible
    res = window_checker.check_states(states(p, math.pi / 4))
    assert res.status is Status.COLLISION and res.obstacle == "window/left"


def test_first_failing_sample_of_a_segment(window_checker):
    x = np.linspace(-1.5, 0.05, 20)
    q = states(np.column_stack([x, np.zeros(20), np.full(20, 1.0)]))
    res = window_checker.check_states(q)
    first = int(np.argmax(x + 0.25 >= -0.05))
    assert res.index == first and res.part == "frame" and res.obstacle == "window/left"
    assert res.n_samples == 20
    assert "sample" in res.reason and "window/left" in res.reason
    assert not res and bool(window_checker.check_states(q[:first]))


def test_bounds_with_tubes(window_checker):
    res = window_checker.check_states(states((-2.45, -1.0, 1.0)), tube(1, 0.1))
    assert res.status is Status.OUT_OF_BOUNDS and res.input_name == "x" and res.bound == "min"
    assert res.value == pytest.approx(-2.55) and res.limit == pytest.approx(-2.5)


def _random_segment(rng, n=20):
    p0 = rng.uniform([-2.3, -1.5, 0.4], [2.3, 1.5, 2.2])
    v = rng.normal(scale=1.0, size=3)
    pos = p0 + np.outer(np.linspace(0.0, 1.0, n), v)
    pos = np.clip(pos, [-2.4, -1.9, 0.05], [2.4, 1.9, 2.45])
    yaw = rng.uniform(-math.pi, math.pi)
    return states(pos, yaw)


def test_tube_inflation_is_monotone(window_checker):
    """Larger radii never turn an infeasible segment feasible (random segments and radii)."""
    rng = np.random.default_rng(4)
    grew = 0
    for _ in range(150):
        q = _random_segment(rng)
        r = rng.uniform(0.0, 0.15, (20, 3))
        scale = 1.0 + rng.uniform(0.0, 1.5)
        small, large = window_checker.check_states(q, r), window_checker.check_states(q, r * scale)
        plain = window_checker.check_states(q)
        assert plain.feasible or not small.feasible, "tubes made a colliding segment feasible"
        assert small.feasible or not large.feasible, "larger tubes made an infeasible segment feasible"
        grew += small.feasible and not large.feasible
    assert grew > 0  # the property was exercised


@settings(max_examples=60, deadline=None)
@given(
    x=st.floats(-0.6, 0.6),
    z=st.floats(0.45, 1.55),
    r=st.floats(0.0, 0.2),
    extra=st.floats(0.0, 0.2),
)
def test_monotone_near_the_window(window_checker, x, z, r, extra):
    q = states((x, 0.6, z))
    small = window_checker.check_states(q, tube(1, r))
    large = window_checker.check_states(q, tube(1, r + extra))
    assert small.feasible or not large.feasible


def test_robust_check_is_exact_for_a_box_against_a_box():
    """Box robot vs box obstacle, axis-aligned: the tube box collides iff the grown AABBs overlap."""
    with CollisionWorld([Box("b", (0.0, 0.0, 0.0), (1.0, 1.0, 1.0))], [Box("robot", (0, 0, 0), (0.2, 0.2, 0.2))]) as w:
        fc = FeasibilityChecker(w)
        rng = np.random.default_rng(1)
        for _ in range(300):
            p = rng.uniform(-1.2, 1.2, 3)
            r = rng.uniform(0.0, 0.3, 3)
            gap = np.abs(p) - 0.6 - r  # per axis; overlap iff every gap < 0
            if np.any(np.abs(gap) < 1e-6):
                continue
            expect_hit = bool(np.all(gap < 0))
            res = fc.check_states(states(p), r[None])
            assert (not res.feasible) == expect_hit, (p, r)


def test_plain_check_with_sphere_and_cylinder():
    obstacles = [Sphere("ball", (1.0, 0.0, 1.0), 0.3), Cylinder("post", (-1.0, 0.0, 1.0), 0.1, 2.0)]
    with CollisionWorld(obstacles, [Sphere("robot", (0, 0, 0), 0.2)]) as w:
        fc = FeasibilityChecker(w)
        assert not fc.check_states(states((1.0, 0.45, 1.0))).feasible  # 0.45 < 0.5
        assert fc.check_states(states((1.0, 0.55, 1.0))).feasible
        assert fc.check_states(states((-1.0, 0.35, 1.0))).feasible  # 0.35 > 0.3
        res = fc.check_states(states((-1.0, 0.35, 1.0)), tube(1, 0.06))
        assert res.obstacle == "post"


def test_perch_is_part_of_the_robot():
    m = load_mission(MISSIONS_DIR / "ring_catching.toml")
    with FeasibilityChecker.from_mission(m) as fc:
        names = {p.name for p in fc.world.parts}
        assert "perch" in names and names == {s.name for s in m.robot.parts()}
        # the perch tip (0.354, 0.354) hits a post that the body (hub, arms, rotors, landers) misses
        post = (-1.0 + 0.33, 0.0 + 0.33, 1.0 + 0.0)
        with CollisionWorld([Cylinder("post", (post[0], post[1], 1.0), 0.02, 2.0)], m.robot.parts()) as w:
            res = FeasibilityChecker(w).check_states(states((-1.0, 0.0, 1.0)))
            assert res.part == "perch" and res.obstacle == "post"


def test_input_check_first_and_reports_the_input(window_checker):
    n = 20
    u = np.full((n, 4), 5000.0)
    r_u = np.full((n, 4), 100.0)
    assert window_checker.check_inputs(u, r_u).feasible
    u[7, 2] = 9950.0
    res = window_checker.check_inputs(u, r_u)
    assert res.status is Status.SATURATION and res.index == 7 and res.input_name == "u3" and res.bound == "max"
    assert res.value == pytest.approx(10050.0) and res.limit == 10000.0
    u[3, 0] = 50.0  # u − r_u < 0: the Lee controller asking for a negative squared speed is saturation too
    res = window_checker.check_inputs(u, r_u)
    assert res.index == 3 and res.input_name == "u1" and res.bound == "min"
    # inputs are checked before the (colliding) states
    colliding = states(np.tile([0.05, 0.0, 1.0], (n, 1)))
    assert window_checker.check(colliding, tube(n, 0.1), u, r_u).status is Status.SATURATION
    assert window_checker.check(colliding, tube(n, 0.1), np.full((n, 4), 5000.0), r_u).status is Status.COLLISION
    # plain check ignores tubes
    u_ok = np.full((n, 4), 9950.0)
    assert window_checker.check_plain(states(np.tile([-1.0, 0.0, 1.0], (n, 1))), u_ok).feasible
    assert not window_checker.check(states(np.tile([-1.0, 0.0, 1.0], (n, 1))), tube(n, 0.0), u_ok, r_u).feasible


def test_input_and_tube_shapes_are_checked(window_checker):
    with pytest.raises(ValueError, match="r_q"):
        window_checker.check_states(states((0, 0, 1)), np.zeros((1, 2)))
    with pytest.raises(ValueError, match="r_q"):
        window_checker.check_states(states((0, 0, 1)), -np.ones((1, 3)))
    with pytest.raises(ValueError, match="13"):
        window_checker.check_states(np.zeros((3, 12)))
    with pytest.raises(ValueError, match="inputs"):
        window_checker.check_inputs(np.zeros((3, 3)))


def test_diff_drive_world():
    m = load_mission(MISSIONS_DIR / "diff_drive_corridor.toml")
    with FeasibilityChecker.from_mission(m) as fc:
        # the corridor above the east divider: y in [2.55, 3.0]; chassis 0.40 wide when heading along x
        q = np.array([[2.0, 2.775, 0.0]])
        assert fc.check_states(q).feasible
        assert not fc.check_states(q, np.array([[0.0, 0.04]])).feasible  # 0.025 m margin each side
        assert not fc.check_states(np.array([[2.0, 2.775, math.pi / 2]])).feasible  # 0.49 long across the gap
        res = fc.check_states(np.array([[-4.0, -2.0, 0.0]]), np.array([[0.1, 0.1]]))
        assert res.feasible
        assert fc.check_inputs(np.array([[59.0, -59.0]]), np.array([[1.5, 0.5]])).index == 0


def test_empty_world_and_close():
    m = loads_mission(MINIMAL.replace('[[world.obstacles]]\nname = "block"\n' + MINIMAL_BLOCK, ""))
    fc = FeasibilityChecker.from_mission(m)
    assert fc.check_states(states((0.0, 0.0, 1.0)), tube(1, 0.5)).feasible
    fc.close()
    fc.close()  # idempotent


def test_rotated_box_is_not_its_bounding_box():
    """A box turned 45°: a point inside its AABB but outside the box is free (broad phase only nominates it)."""
    diamond = Box("diamond", (0.0, 0.0, 1.0), (1.0, 1.0, 2.0), (0.0, 0.0, math.pi / 4))
    with CollisionWorld([diamond], [Sphere("robot", (0, 0, 0), 0.05)]) as w:
        fc = FeasibilityChecker(w)
        corner = states((0.6, 0.6, 1.0))  # |x| + |y| = 1.2 > 0.707 + 0.05·√2: outside the diamond
        assert w.broad_phase(*w.poses(corner)).any()
        assert fc.check_states(corner).feasible
        assert not fc.check_states(states((0.7, 0.0, 1.0))).feasible  # vertex at x = 0.707
        assert fc.check_states(states((0.8, 0.0, 1.0))).feasible
        assert not fc.check_states(states((0.8, 0.0, 1.0)), tube(1, 0.06)).feasible


def test_monotone_with_thin_geometry():
    """Perch rod (1 cm) and fork tines (1 cm) near the ring stands: the exact narrow phase stays monotone."""
    m = load_mission(MISSIONS_DIR / "ring_catching.toml")
    rng = np.random.default_rng(7)
    centre = m.list_d[1].q_d[:3]
    checked = grew = 0
    with FeasibilityChecker.from_mission(m) as fc:
        for _ in range(600):
            q = states(centre + rng.uniform(-0.25, 0.25, 3), -0.75 + rng.uniform(-0.5, 0.5))
            if not fc.check_states(q).feasible:
                continue
            r = rng.uniform(0.0, 0.1, (1, 3))
            small, large = fc.check_states(q, r), fc.check_states(q, r * (1.0 + rng.uniform(0.0, 1.0)))
            assert small.feasible or not large.feasible
            checked += 1
            grew += small.feasible and not large.feasible
    assert checked > 100 and grew > 10


def test_sampling_narrow_phase_of_appendix_a(window_mission):
    """The thesis's placements on the tube-box surface agree with the exact test on the known poses."""
    with FeasibilityChecker.from_mission(window_mission, narrow_phase="samples") as fc:
        for pos, r, hit in KNOWN:
            res = fc.check_states(states(pos), tube(1, r) if r else None)
            assert (res.obstacle if not res.feasible else None) == hit, (pos, r, res.reason)
    with pytest.raises(ValueError, match="narrow_phase"):
        CollisionWorld([], [Box("b", (0, 0, 0), (1, 1, 1))], narrow_phase="magic")


def test_cylinder_exact_test_is_conservative_by_at_most_two_percent():
    post = Cylinder("post", (0.0, 0.0, 1.0), 0.5, 2.0)
    with CollisionWorld([post], [Box("robot", (0, 0, 0), (0.02, 0.02, 0.02))]) as w:
        fc = FeasibilityChecker(w)
        for ang in np.linspace(0.0, 2 * np.pi, 17):
            d = np.array([math.cos(ang), math.sin(ang), 0.0])
            # robot centre 0.71 m from the axis (0.2 m gap); the 16-gon prism is at most 0.0098 m outside the
            # 0.5 m cylinder, the robot's corner 0.0141 m from its centre
            q = states(d * 0.71 + [0, 0, 1.0])
            assert fc.check_states(q, (np.abs(d) * 0.17)[None]).feasible  # reaches 0.54 - 0.014 > 0.51
            assert not fc.check_states(q, (np.abs(d) * 0.22)[None]).feasible  # reaches 0.49 - … < 0.5
