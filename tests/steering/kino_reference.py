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


def lp_duration(start, goal, lim, t_guess, n=160, iters=7, lo_frac=0.9):
    """LP estimate of the optimal duration by bisection on [lo_frac·t_guess, 1.02·t_guess]."""
    lo, hi = lo_frac * t_guess, 1.02 * t_guess
    if lp_feasible(lo, start, goal, lim, n):
        return lo
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        if lp_feasible(mid, start, goal, lim, n):
            hi = mid
        else:
            lo = mid
    return hi
