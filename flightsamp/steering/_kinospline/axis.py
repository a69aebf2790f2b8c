"""One axis: boundary check, the time-optimal profile (fastest family within all bounds), snap-scaled fixed durations."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flightsamp.steering._kinospline.common import (
    BAD_LIMITS,
    INFEASIBLE_GOAL,
    INFEASIBLE_START,
    NO_SOLUTION,
    OK,
    _illinois_point,
    _illinois_update,
    _jp_len,
    _total,
)
from flightsamp.steering._kinospline.f3 import _f3_best, _s1_best
from flightsamp.steering._kinospline.s2 import _s2_best


@njit(cache=True)
def check_boundary(v0, a0, v1, a1, lim):
    """Status of the boundary states: both must be able to come to zero acceleration within |v| ≤ V."""
    vmax, amax, jmax, smax = lim[0], lim[1], lim[2], lim[3]
    if not (vmax > 0.0 and amax > 0.0 and jmax > 0.0 and smax > 0.0):
        return BAD_LIMITS
    tol = 1e-12
    if abs(v0) > vmax * (1 + tol) or abs(a0) > amax * (1 + tol):
        return INFEASIBLE_START
    if abs(v1) > vmax * (1 + tol) or abs(a1) > amax * (1 + tol):
        return INFEASIBLE_GOAL
    d0 = _jp_len(a0, smax, jmax)
    if abs(v0 + 0.5 * d0 * a0) > vmax * (1 + tol):
        return INFEASIBLE_START
    d1 = _jp_len(a1, smax, jmax)
    if abs(v1 - 0.5 * d1 * a1) > vmax * (1 + tol):
        return INFEASIBLE_GOAL
    return OK


@njit(cache=True)
def solve_opt(v0, a0, dx, v1, a1, lim, dur, snap):
    """Time-optimal profile of one axis (relative position dx); returns (T, status).

    S2 and S1, with the mirrored S2 where the S2 scan jumps or neither has a member, hold the
    optimum wherever a valid member exists (a cruise below v_max is never faster than going faster,
    and F3 without cruise is S2 with the middle pulse stopped at a = 0), so the nested family F3 is
    only scanned when none has one. On 3,200 random axes neither the mirror scanned always nor F3
    gives a faster profile.
    """
    st = check_boundary(v0, a0, v1, a1, lim)
    if st != OK:
        return -1.0, st
    if dx == 0.0 and v0 == v1 and a0 == a1:
        dur[:] = 0.0
        snap[:] = 0.0
        return 0.0, OK
    t_best = 1e300
    t_best, jumps = _s2_best(v0, a0, dx, v1, a1, lim, dur, snap, t_best, np.bool_(False))
    t_best = _s1_best(v0, a0, dx, v1, a1, lim, dur, snap, t_best)
    if jumps > 0 or t_best >= 1e299:
        t_best, _ = _s2_best(v0, a0, dx, v1, a1, lim, dur, snap, t_best, np.bool_(True))
    if t_best >= 1e299:
        t_best = _f3_best(v0, a0, dx, v1, a1, lim, dur, snap, t_best, -1.0)
    if t_best >= 1e299:
        return -1.0, NO_SOLUTION
    return _total(dur), OK  # = t_best up to rounding; exactly the profile's length


@njit(cache=True)
def _snap_scaled(v0, a0, dx, v1, a1, lim, t_fix, t_opt, dur, snap):
    """A profile lasting exactly t_fix > t_opt: the time-optimal one under a reduced snap bound λS.

    λ is found by a bracketed secant on log λ (the optimal duration grows as the snap bound shrinks).
    Returns (T, status, t_next); when no λ gives t_fix (a jump of T(λ) across it: a blocked interval),
    ``t_next`` is the shortest duration above t_fix that was met, or −1.
    """
    lim2 = lim.copy()
    # bracket: log(λ) in [ll, lh] with T(ll) ≥ t_fix ≥ T(lh)
    lh = 0.0
    th = t_opt
    ll = 4.0 * math.log(max(t_opt, 1e-9) / t_fix) - 1.0
    tl = -1.0
    for _ in range(8):
        lim2[3] = lim[3] * math.exp(ll)
        tl, st = solve_opt(v0, a0, dx, v1, a1, lim2, dur, snap)
        if st != OK:
            return -1.0, NO_SOLUTION, -1.0
        if tl >= t_fix:
            break
        lh = ll
        th = tl
        ll -= 4.0
    if tl < t_fix:
        return -1.0, NO_SOLUTION, -1.0
    side = 0
    gl = tl - t_fix
    gh = th - t_fix
    for _ in range(100):
        lm = _illinois_point(ll, gl, lh, gh)
        lim2[3] = lim[3] * math.exp(lm)
        tm, st = solve_opt(v0, a0, dx, v1, a1, lim2, dur, snap)
        gm = tm - t_fix
        if abs(gm) <= 1e-13 * (1.0 + t_fix):
            return tm, OK, -1.0
        if abs(lh - ll) < 1e-15:
            break
        # a jump of T(λ) across t_fix: a continuous T (|dT/dlog λ| ≤ T) would be within 1e-10·T here
        if abs(lh - ll) < 1e-10 and abs(gm) > 1e-7 * (1.0 + t_fix):
            break
        ll, gl, lh, gh, side = _illinois_update(ll, gl, lh, gh, side, lm, gm)
    # a jump of T(λ) across t_fix: report the duration just above it (ll is the end with T ≥ t_fix)
    lim2[3] = lim[3] * math.exp(ll)
    tm, st = solve_opt(v0, a0, dx, v1, a1, lim2, dur, snap)
    return -1.0, NO_SOLUTION, tm
