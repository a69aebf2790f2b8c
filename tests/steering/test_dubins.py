"""Dubins curves: the closed forms against a brute-force search over the six words."""

from __future__ import annotations

import numpy as np
import pytest

from flightsamp.layout import DIFF_DRIVE_DESIRED
from flightsamp.steering import dubins as db


def follow(start, turns, lengths, rho):
    """End pose after segments of given turn (+1 L, 0 S, −1 R) and length, by exact integration."""
    x, y, th = start
    for w, s in zip(turns, lengths, strict=True):
        if w == 0:
            x, y = x + s * np.cos(th), y + s * np.sin(th)
        else:
            k = w / rho
            x, y, th = x + (np.sin(th + k * s) - np.sin(th)) / k, y - (np.cos(th + k * s) - np.cos(th)) / k, th + k * s
    return np.array([x, y, th])


def pose_error(end, goal):
    d = end - goal
    d[2] = (d[2] + np.pi) % (2 * np.pi) - np.pi
    return d


TURNS = {"L": 1, "S": 0, "R": -1}


def _normal(th):
    return np.stack([-np.sin(th), np.cos(th)], axis=-1)


def brute_force(start, goal, rho, n_grid=4000):
    """Shortest path over the six words by scanning the first arc and solving the tangency geometrically.

    For a first arc of length t the pose P1 is known; CSC words need the line from P1 to be tangent to
    the goal's last circle, CCC words need the middle circle at P1 to touch it (centres 2ρ apart). The
    roots in t are bracketed on a fine grid and bisected; each candidate is checked by integration.
    """
    best = np.inf
    cg_of = lambda c: goal[:2] + c * rho * _normal(goal[2])
    for word in db.WORDS:
        a, b, c = (TURNS[ch] for ch in word)
        cg = cg_of(c)

        def pose1(t, a=a):
            th = start[2] + a * np.asarray(t) / rho
            xy = start[:2] + a * rho * (_normal(start[2]) - _normal(th))
            return xy, th

        def resid(t, b=b, c=c, cg=cg):
            xy, th = pose1(t)
            if b == 0:
                w = cg - xy - c * rho * _normal(th)
                return np.cos(th) * w[..., 1] - np.sin(th) * w[..., 0]
            cm = xy + b * rho * _normal(th)
            return np.linalg.norm(cm - cg, axis=-1) - 2 * rho

        ts = np.linspace(0, 2 * np.pi * rho, n_grid)
        r = resid(ts)
        roots = list(ts[r == 0])
        for i in np.nonzero(np.sign(r[:-1]) * np.sign(r[1:]) < 0)[0]:
            lo, hi = ts[i], ts[i + 1]
            for _ in range(80):
                mid = 0.5 * (lo + hi)
                if np.sign(resid(mid)) == np.sign(resid(lo)):
                    lo = mid
                else:
                    hi = mid
            roots.append(0.5 * (lo + hi))
        for t in roots:
            xy, th = pose1(t)
            if b == 0:
                w = cg - xy - c * rho * _normal(th)
                p = np.cos(th) * w[0] + np.sin(th) * w[1]
                if p < -1e-9:
                    continue
                th2 = th
            else:
                cm = xy + b * rho * _normal(th)
                n2 = -((cm + cg) / 2 - cm) / (b * rho)
                th2 = np.arctan2(-n2[0], n2[1])
                p = rho * ((b * (th2 - th)) % (2 * np.pi))
            q = rho * ((c * (goal[2] - th2)) % (2 * np.pi))
            lengths = [t, max(p, 0.0), q]
            if np.abs(pose_error(follow(start, [a, b, c], lengths, rho), goal)).max() < 1e-6:
                best = min(best, sum(lengths))
    return best


def random_pose(rng):
    return np.array([rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-np.pi, np.pi)])


def test_closed_forms_reach_the_goal():
    rng = np.random.default_rng(0)
    lens = np.empty((6, 3))
    for _ in range(300):
        s, g, rho = random_pose(rng), random_pose(rng), rng.uniform(0.2, 2.0)
        p = db.shortest_path(s, g, rho)
        assert np.abs(pose_error(follow(s, [TURNS[c] for c in p.word], p.segments, rho), g)).max() < 1e-9
        # every word that the kernel says exists reaches the goal too
        d = g[:2] - s[:2]
        phi = np.arctan2(d[1], d[0])
        db.word_lengths((s[2] - phi) % (2 * np.pi), (g[2] - phi) % (2 * np.pi), np.hypot(*d) / rho, lens)
        for i, word in enumerate(db.WORDS):
            if np.isfinite(lens[i]).all():
                end = follow(s, [TURNS[c] for c in word], lens[i] * rho, rho)
                assert np.abs(pose_error(end, g)).max() < 1e-9, word


def test_equals_brute_force():
    rng = np.random.default_rng(1)
    for _ in range(100):
        s, g, rho = random_pose(rng), random_pose(rng), rng.uniform(0.3, 1.5)
        if rng.random() < 0.4:  # close poses, where CCC words win
            g[:2] = s[:2] + rng.uniform(-rho, rho, 2)
        p = db.shortest_path(s, g, rho)
        assert p.length == pytest.approx(brute_force(s, g, rho), abs=1e-6)


def test_known_paths():
    p = db.shortest_path([0, 0, 0], [4, 0, 0], 1.0)
    assert p.word in ("LSL", "RSR") and p.length == pytest.approx(4.0)
    # U-turn to the left at distance 2ρ: a half circle
    p = db.shortest_path([0, 0, 0], [0, 2, np.pi], 1.0)
    assert p.length == pytest.approx(np.pi)


def test_sampling_and_truncation():
    p = db.shortest_path([0, 0, 0.3], [2, 1, -1.0], 0.5, speed=1.0)
    assert p.duration == pytest.approx(p.length)
    tr = p.sample(0.05)
    assert tr.layout is DIFF_DRIVE_DESIRED
    assert len(tr) == int(np.floor(p.duration / 0.05 + 1e-9)) + 1
    assert np.allclose(tr["acc"], 0.0)
    assert np.allclose(tr["pos"][0], [0, 0])
    # finite-difference velocities: speed ≈ v_magn, direction ≈ heading
    speed = np.linalg.norm(tr["vel"], axis=1)
    assert np.allclose(speed, 1.0, atol=0.01)
    assert np.allclose(np.arctan2(tr["vel"][:, 1], tr["vel"][:, 0]), (tr.extras["heading"] + np.pi) % (2 * np.pi) - np.pi, atol=0.02)
    exact = p.sample(0.05, velocity="exact")
    assert np.allclose(np.linalg.norm(exact["vel"], axis=1), 1.0)
    t = p.truncated(1.0)
    assert t.length == pytest.approx(1.0) and t.duration == pytest.approx(1.0)
    assert len(t.sample(0.05)) == 21
    assert np.allclose(t.end_state[:2], p.pose_at_length(1.0)[:2])
    st = db.DubinsSteering(0.5)
    assert st.steer([0, 0, 0.3], [2, 1, -1.0]).length == pytest.approx(1.0)
    assert st.distance([0, 0, 0.3], [2, 1, -1.0]) == pytest.approx(p.length)


def test_rejects_bad_input():
    with pytest.raises(ValueError, match="turning_radius"):
        db.shortest_path([0, 0, 0], [1, 0, 0], 0.0)
    with pytest.raises(ValueError, match="shape"):
        db.shortest_path([0, 0], [1, 0, 0], 1.0)
