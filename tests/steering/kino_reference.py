"""Independent references for the kinospline tests: exact piecewise checks and a discretised LP."""

from __future__ import annotations

import numpy as np
from scipy.optimize import linprog


def piece_states(profile):
    """Start state (x, v, a, j) of every non-empty piece and its (duration, snap), by numpy integration."""
    x, v, a = profile.start
    j = 0.0
    out = []
    for d, s in zip(profile.durations, profile.snaps, strict=True):
        if d <= 0:
            continue
        out.append(((x, v, a, j), d, s))
        x, v, a, j = (
            x + v * d + a * d**2 / 2 + j * d**3 / 6 + s * d**4 / 24,
            v + a * d + j * d**2 / 2 + s * d**3 / 6,
            a + j * d + s * d**2 / 2,
            j + s * d,
        )
    return out, (x, v, a, j)


def exact_extrema(profile):
    """max |v|, |a|, |j|, |s| over the profile, from the roots of each piece's derivative polynomials."""
    pieces, end = piece_states(profile)
    vm, am, jm, sm = abs(profile.start[1]), abs(profile.start[2]), 0.0, 0.0
    for (_x, v, a, j), d, s in pieces:
        vpoly = np.polynomial.Polynomial([v, a, j / 2, s / 6])
        apoly = np.polynomial.Polynomial([a, j, s / 2])
        ts = [0.0, d]
        for r in vpoly.deriv().roots():
            if abs(r.imag) < 1e-12 and 0 < r.real < d:
                ts.append(r.real)
        vm = max(vm, max(abs(vpoly(t)) for t in ts))
        ts = [0.0, d] + ([-j / s] if s != 0 and 0 < -j / s < d else [])
        am = max(am, max(abs(apoly(t)) for t in ts))
        jm = max(jm, abs(j), abs(j + s * d))
        sm = max(sm, abs(s))
    return vm, am, jm, sm


def lp_feasible(T, start, goal, lim, n=160):
    """Is there a piecewise-constant snap on n equal steps reaching goal at T within the bounds (at the grid)?"""
    v_max, a_max, j_max, s_max = lim
    h = T / n
    phi = np.array([[1, h, h * h / 2, h**3 / 6], [0, 1, h, h * h / 2], [0, 0, 1, h], [0, 0, 0, 1]])
    gam = np.array([h**4 / 24, h**3 / 6, h * h / 2, h])
    z0 = np.array([0.0, start[1], start[2], 0.0])
    # z_k = Φ^k z0 + Σ_{i<k} Φ^{k-1-i} Γ u_i
    powers = [np.eye(4)]
    for _ in range(n):
        powers.append(phi @ powers[-1])
    pg = np.array([p @ gam for p in powers])  # (n+1, 4)
    m = np.zeros((n + 1, 4, n))
    f = np.array([p @ z0 for p in powers])
    for k in range(1, n + 1):
        m[k, :, :k] = pg[k - 1 :: -1][:k].T
    a_ub, b_ub = [], []
    for comp, bound in ((1, v_max), (2, a_max), (3, j_max)):
        a_ub += [m[1:, comp, :], -m[1:, comp, :]]
        b_ub += [bound - f[1:, comp], bound + f[1:, comp]]
    beq = np.array([goal[0] - start[0], goal[1], goal[2], 0.0]) - f[n]
    r = linprog(np.zeros(n), A_ub=np.vstack(a_ub), b_ub=np.concatenate(b_ub), A_eq=m[n], b_eq=beq, bounds=[(-s_max, s_max)] * n, method="highs")
    return r.status == 0


# ----------------------------------------------------------------------------------------------
# Brute force of the synchronisation: the durations each axis can last, on a fine grid
# ----------------------------------------------------------------------------------------------


def _nested_table(start, goal, lim, n):
    """Velocity changes around a cruise at vc for vc on a dense grid (zero included): vc, DA + DB, tA + tB, ok.

    The nested family of the thesis (Fig. 3.6): velocity change (v0, a0) → (vc, 0), cruise at vc, velocity
    change (vc, 0) → (v1, a1); ``ok``: both changes keep |v| ≤ v_max, |a| ≤ a_max, |j| ≤ j_max.
    """
    from flightsamp.steering import _kinospline as kk
    from flightsamp.steering._kinospline import common, f3

    u = np.linspace(-1.0, 1.0, n)
    vcs = lim[0] * u * np.abs(u)
    dist = np.empty(n)
    dur_ab = np.empty(n)
    ok = np.empty(n, bool)
    d, s = np.zeros(kk.NPIECE), np.zeros(kk.NPIECE)
    for k, vc in enumerate(vcs):
        xa, xb, ta, tb = f3._f3_build(vc, start[1], start[2], goal[1], goal[2], lim, d, s)
        dist[k], dur_ab[k] = xa + xb, ta + tb
        ok[k] = common._within(start[1], start[2], d, s, lim)
    return vcs, dist, dur_ab, ok


def _snap_scaled_image(start, goal, lim, n=161, log_span=16.0):
    """Optimal durations T(λ) under the snap bound λ·s_max, λ = e^0 … e^−log_span: (T(1), T(λ_min), gaps).

    T(λ) does not decrease as λ does; ``gaps`` are the open intervals (T_a, T_b) it jumps over, located by
    bisecting log λ wherever two consecutive samples differ by more than 2e-4·T.
    """
    from flightsamp.steering import _kinospline as kk

    d, s = np.zeros(kk.NPIECE), np.zeros(kk.NPIECE)
    args = (start[1], start[2], goal[0] - start[0], goal[1], goal[2])

    def t_of(log_lam):
        lim2 = np.array(lim, float)
        lim2[3] *= np.exp(log_lam)
        return kk.solve_opt(*args, lim2, d, s)[0]

    ls = np.linspace(0.0, -log_span, n)
    ts = np.array([t_of(x) for x in ls])
    gaps = []
    for k in range(n - 1):
        if ts[k + 1] - ts[k] <= 2e-4 * (1.0 + ts[k + 1]):
            continue
        la, lb, ta, tb = ls[k], ls[k + 1], ts[k], ts[k + 1]
        for _ in range(45):
            lm = 0.5 * (la + lb)
            tm = t_of(lm)
            if tm - ta < tb - tm:
                la, ta = lm, tm
            else:
                lb, tb = lm, tm
        if tb - ta > 1e-6 * (1.0 + tb):
            gaps.append((ta, tb))
    return ts[0], ts[-1], gaps


def axis_feasible(start, goal, lim, t_grid, n_vc=2001):
    """Which durations of t_grid one axis can last exactly (boolean array), by brute force.

    A duration is feasible if it is the axis's optimum, or a nested-family member lasts it (the position
    residual DA + DB + vc·(T − tA − tB) − dx changes sign between two neighbouring cruise velocities of a
    dense grid, both with a cruise ≥ 0 and within the bounds), or the time-optimal profile under some
    reduced snap bound lasts it (:func:`_snap_scaled_image`).
    """
    from flightsamp.steering import _kinospline as kk

    start, goal, lim = np.asarray(start, float), np.asarray(goal, float), np.asarray(lim, float)
    d, s = np.zeros(kk.NPIECE), np.zeros(kk.NPIECE)
    t_opt = kk.solve_opt(start[1], start[2], goal[0] - start[0], goal[1], goal[2], lim, d, s)[0]
    t_grid = np.asarray(t_grid, float)
    out = np.abs(t_grid - t_opt) <= 1e-12 * (1.0 + t_opt)
    vcs, dist, dur_ab, ok = _nested_table(start, goal, lim, n_vc)
    dx = goal[0] - start[0]
    for c0 in range(0, len(t_grid), 256):
        tg = t_grid[c0 : c0 + 256, None]
        tc = tg - dur_ab[None, :]
        r = dist[None, :] + vcs[None, :] * tc - dx
        good = ok[None, :] & (tc >= 0.0)
        pair = good[:, :-1] & good[:, 1:] & (r[:, :-1] * r[:, 1:] <= 0.0)
        out[c0 : c0 + 256] |= pair.any(axis=1)
    t1, t_last, gaps = _snap_scaled_image(start, goal, lim)
    ss = (t_grid >= t1) & (t_grid <= t_last)
    for ta, tb in gaps:
        ss &= ~((t_grid > ta) & (t_grid < tb))
    return out | ss


def brute_force_common_duration(start, goal, lims, t_max, rel_step=2.5e-4):
    """Smallest duration on a grid from T_lo to t_max that every axis can last (:func:`axis_feasible`);
    None when there is none.

    T_lo is the largest optimal duration of the axes; the grid is T_lo, then T_k = T_0·(1 + rel_step)^k
    from T_0 = max(T_lo, 1e-3·t_max) (a relative step: the scan resolves durations to rel_step).
    """
    from flightsamp.steering import _kinospline as kk

    start, goal, lims = np.asarray(start, float), np.asarray(goal, float), np.asarray(lims, float)
    d, s = np.zeros(kk.NPIECE), np.zeros(kk.NPIECE)
    t_lo = max(kk.solve_opt(a[1], a[2], b[0] - a[0], b[1], b[2], lm, d, s)[0] for a, b, lm in zip(start, goal, lims, strict=True))
    t0 = max(t_lo, 1e-3 * t_max)
    n = int(np.floor(np.log(t_max / t0) / np.log1p(rel_step))) + 1
    grid = np.concatenate([[t_lo], t0 * (1.0 + rel_step) ** np.arange(n)])
    feas = np.ones(len(grid), bool)
    for a, b, lm in zip(start, goal, lims, strict=True):
        feas &= axis_feasible(a, b, lm, grid)
    hits = np.flatnonzero(feas)
    return float(grid[hits[0]]) if len(hits) else None
