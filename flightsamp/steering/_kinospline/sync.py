"""Several axes: the duration lower bound and the synchronisation of all axes to one common duration."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flightsamp.steering._kinospline.axis import _snap_scaled, check_boundary, solve_opt
from flightsamp.steering._kinospline.common import NO_SOLUTION, OK, _jp_len, _vsolve
from flightsamp.steering._kinospline.duration_set import MAX_RUNS, _fit_from_set, duration_set, next_in_set
from flightsamp.steering._kinospline.f3 import _f3_fixed


@njit(cache=True)
def _t2_opt(v0, dx, v1, vmax, amax):
    """Time-optimal duration of the double integrator (0, v0) → (dx, v1) under |v| ≤ vmax, |a| ≤ amax, s.

    Bang-bang acceleration (±a_max, cruise at ±v_max if reached, ∓a_max); a lower bound of the
    snap-limited optimum (every snap-limited profile is such a double-integrator trajectory).
    """
    best = 1e300
    for sg in (1.0, -1.0):
        vp2 = 0.5 * (v0 * v0 + v1 * v1) + sg * amax * dx
        if vp2 < 0.0:
            continue
        vp = sg * math.sqrt(vp2)
        if sg * (vp - v0) < -1e-12 * (1.0 + abs(v0)) or sg * (vp - v1) < -1e-12 * (1.0 + abs(v1)):
            continue
        if abs(vp) <= vmax:
            t = sg * (2.0 * vp - v0 - v1) / amax
        else:
            vc = sg * vmax
            d = dx - sg * (2.0 * vc * vc - v0 * v0 - v1 * v1) / (2.0 * amax)
            t = sg * (2.0 * vc - v0 - v1) / amax + d / vc
        best = min(best, t)
    return best


@njit(cache=True)
def duration_lower_bound(v0, a0, dx, v1, a1, lim):
    """A lower bound of the optimal duration of one axis, s (cheap: one velocity change).

    The larger of the time-optimal (v0, a0) → (v1, a1) velocity change (position ignored) and the
    double-integrator optimum of :func:`_t2_opt` (jerk and snap ignored).
    """
    vmax, amax, jmax, smax = lim[0], lim[1], lim[2], lim[3]
    p, tp = _vsolve(v0, a0, v1, a1, amax, jmax, smax)
    t_v = _jp_len(p - a0, smax, jmax) + tp + _jp_len(a1 - p, smax, jmax)
    return max(t_v, _t2_opt(v0, dx, v1, vmax, amax))


@njit(cache=True)
def steer_axes(start, goal, lim, dur, snap, t_axis):
    """Synchronised profiles of all axes; returns (T, status, failing axis).

    start, goal: (n, 3) rows (x, v, a); lim: (n, 4); dur, snap: (n, NPIECE) outputs; t_axis: (n,)
    output of each axis's own optimal duration, or −1 where it was not needed.

    Axes are taken in decreasing order of an estimate of their duration (:func:`duration_lower_bound`
    plus one jerk pulse to a_max); the first is solved, T is its optimum. Every other axis is fitted
    to T directly (F3 with the cruise velocity as unknown: a member of duration T proves the axis's
    optimum ≤ T, so it need not be solved). Only an axis that F3 cannot fit, or whose lower bound
    exceeds T, is solved on its own: it may be slower (T grows to its optimum and the axes are
    fitted again) or need the reduced-snap stretch of :func:`_snap_scaled`.

    An axis that neither reaches is blocked at T. Its feasible durations are its optimum, the image
    of its snap-scaled optimum T(λ) (non-decreasing as λ falls, with jumps) and the intervals of
    its F3 set (:func:`duration_set`, computed the first time the axis is blocked). The smallest of
    them above T is the smaller of the set's next duration (:func:`next_in_set`) and the upper end of
    the jump of T(λ) that skips T (``t_next`` of :func:`_snap_scaled`; remembered, so each jump is
    searched once). Every axis is blocked below its candidate, so the common duration is at least
    their maximum: T moves there and all axes are fitted again (an axis whose set holds T by
    :func:`fit_in_set`), until one pass fits all. The result is the smallest common duration of the
    sets (to the precision of their brackets), ≥ the slowest axis's optimum.
    """
    n = start.shape[0]
    lbs = np.empty(n)
    est = np.empty(n)
    st, bad = _estimate_axes(start, goal, lim, t_axis, lbs, est)
    if st != OK:
        return -1.0, st, bad
    order = _order_decreasing(est)
    # fitted[i]: the duration the profile in dur[i] lasts (−1: none yet)
    fitted = np.full(n, -1.0)
    i0 = order[0]
    t_sync, st = solve_opt(start[i0, 1], start[i0, 2], goal[i0, 0] - start[i0, 0], goal[i0, 1], goal[i0, 2], lim[i0], dur[i0], snap[i0])
    if st != OK:
        return -1.0, st, i0
    t_axis[i0] = t_sync
    fitted[i0] = t_sync
    # the F3 duration sets, computed for an axis the first time neither fit reaches T (n_set = −1: not yet)
    n_set = np.full(n, -1, np.int64)
    set_lo = np.empty((n, MAX_RUNS))
    set_hi = np.empty((n, MAX_RUNS))
    set_clo = np.empty((n, MAX_RUNS))
    set_chi = np.empty((n, MAX_RUNS))
    # ss_next[i]: no snap-scaled profile of axis i lasts any duration in [T met, ss_next[i]) (its T(λ) jumps
    # over them, or never reaches them: inf); T only grows, so _snap_scaled runs at most once per jump
    ss_next = np.full(n, -1.0)
    for it in range(60):
        bump = -1.0
        for k in range(n):
            i = order[k]
            if fitted[i] == t_sync:
                continue
            res, t, st = _fit_axis(i, it, t_sync, start, goal, lim, dur, snap, t_axis, lbs, fitted, n_set,
                                   set_lo, set_hi, set_clo, set_chi, ss_next)
            if res == _FAILED:
                return -1.0, st, i
            if res == _FITTED:
                continue
            bump = max(bump, t)
            if res == _SLOWER:  # T becomes this axis's optimum: the others are fitted again
                break
        if bump < 0.0:
            return t_sync, OK, -1
        t_sync = bump
    return -1.0, NO_SOLUTION, -1


@njit(cache=True)
def _order_decreasing(est):
    """Indices of ``est`` by decreasing value, NaN last: an insertion sort of −est, the algorithm and comparison
    (``a < b or (isnan(b) and not isnan(a))``) of numba's ``np.argsort(-est)`` below 16 elements (its quicksort
    sorts such short arrays by insertion), so the same order for up to 15 axes; stable for more. Written out so
    that the solver does not compile numba's quicksort."""
    n = est.shape[0]
    key = -est
    order = np.arange(n)
    for i in range(1, n):
        k = order[i]
        v = key[k]
        j = i
        while j > 0 and (v < key[order[j - 1]] or (math.isnan(key[order[j - 1]]) and not math.isnan(v))):
            order[j] = order[j - 1]
            j -= 1
        order[j] = k
    return order


#: Outcomes of :func:`_fit_axis`.
_FITTED, _SLOWER, _BLOCKED, _FAILED = 0, 1, 2, 3


@njit(cache=True)
def _estimate_axes(start, goal, lim, t_axis, lbs, est):
    """Boundary check of every axis, its duration lower bound into ``lbs`` and its estimated duration into ``est``
    (the lower bound plus one jerk pulse to a_max; 0 for an axis at its goal), s; ``t_axis`` reset to −1. Returns
    (status, failing axis or −1)."""
    for i in range(start.shape[0]):
        v0, a0, dx, v1, a1 = start[i, 1], start[i, 2], goal[i, 0] - start[i, 0], goal[i, 1], goal[i, 2]
        st = check_boundary(v0, a0, v1, a1, lim[i])
        if st != OK:
            return st, i
        t_axis[i] = -1.0
        lbs[i] = duration_lower_bound(v0, a0, dx, v1, a1, lim[i])
        est[i] = lbs[i] + _jp_len(lim[i, 1], lim[i, 3], lim[i, 2]) if dx != 0.0 or v0 != v1 or a0 != a1 else 0.0
    return OK, -1


@njit(cache=True)
def _fit_axis(i, it, t_sync, start, goal, lim, dur, snap, t_axis, lbs, fitted, n_set, set_lo, set_hi, set_clo, set_chi,
              ss_next):
    """One pass of :func:`steer_axes` over axis ``i`` at the common duration ``t_sync`` s (pass ``it``): fit it to T
    (its optimum, its F3 set, F3 directly, its own optimum, its snap-scaled stretch, in that order), updating its
    profile ``dur[i]``, ``snap[i]`` and the bookkeeping arrays. Returns (outcome, duration s, status):
    (_FITTED, 0, OK); (_SLOWER, its optimum > T, OK); (_BLOCKED, the next duration it can last > T, OK);
    (_FAILED, 0, the solver's status)."""
    v0, a0, dx, v1, a1 = start[i, 1], start[i, 2], goal[i, 0] - start[i, 0], goal[i, 1], goal[i, 2]
    tol = 1e-13 * (1.0 + t_sync)
    if t_axis[i] >= 0.0 and t_sync - t_axis[i] <= tol:
        if fitted[i] != t_axis[i]:
            solve_opt(v0, a0, dx, v1, a1, lim[i], dur[i], snap[i])
            fitted[i] = t_axis[i]
        if t_axis[i] > t_sync:
            return _SLOWER, t_axis[i], OK
        fitted[i] = t_sync
        return _FITTED, 0.0, OK
    if n_set[i] >= 0:
        # the set is known: T is in it (fit there) or the set's next duration is a candidate
        if _fit_from_set(v0, a0, dx, v1, a1, lim[i], t_sync, set_lo[i], set_hi[i], set_clo[i], set_chi[i], n_set[i], dur[i], snap[i]):
            fitted[i] = t_sync
            return _FITTED, 0.0, OK
    elif t_sync > 0.0 and lbs[i] <= t_sync:
        t = _f3_fixed(v0, a0, dx, v1, a1, lim[i], dur[i], snap[i], t_sync)
        if t < 1e299 and abs(t - t_sync) <= 1e-11 * (1.0 + t_sync):
            fitted[i] = t_sync
            return _FITTED, 0.0, OK
    if t_axis[i] < 0.0:
        t, st = solve_opt(v0, a0, dx, v1, a1, lim[i], dur[i], snap[i])
        if st != OK:
            return _FAILED, 0.0, st
        t_axis[i] = t
        fitted[i] = t
        if t_sync - t <= tol:
            if t > t_sync:  # slower: T becomes its optimum, the others are fitted again
                return _SLOWER, t, OK
            fitted[i] = t_sync
            return _FITTED, 0.0, OK
    if t_sync < ss_next[i]:
        # T lies in a jump of T(λ) already met (or above all of it): no snap-scaled member lasts T
        t_next = ss_next[i] if ss_next[i] < math.inf else -1.0
    else:
        t, st, t_next = _snap_scaled(v0, a0, dx, v1, a1, lim[i], t_sync, t_axis[i], dur[i], snap[i])
        if st == OK:
            fitted[i] = t_sync
            return _FITTED, 0.0, OK
        ss_next[i] = t_next if t_next > t_sync else math.inf
    fitted[i] = -1.0
    if n_set[i] < 0:
        n_set[i] = duration_set(v0, a0, dx, v1, a1, lim[i], set_lo[i], set_hi[i], set_clo[i], set_chi[i])
        if _fit_from_set(v0, a0, dx, v1, a1, lim[i], t_sync, set_lo[i], set_hi[i], set_clo[i], set_chi[i], n_set[i], dur[i], snap[i]):
            fitted[i] = t_sync
            return _FITTED, 0.0, OK
    return _BLOCKED, _next_duration(t_sync, it, t_next, set_lo[i], set_hi[i], n_set[i]), OK


@njit(cache=True)
def _next_duration(t_sync, it, t_next, set_lo, set_hi, n_set):
    """The next duration > ``t_sync`` s a blocked axis can last: the smaller of the next one of its F3 set and the
    snap-scaled one ``t_next`` just above the jump of T(λ) that skips T; a step growing with the pass ``it`` when
    neither knows one."""
    t_in, _ = next_in_set(t_sync, set_lo, set_hi, n_set)
    cand = math.inf
    if t_in > t_sync:
        cand = t_in
    if t_next > t_sync:
        cand = min(cand, t_next)
    if cand == math.inf:
        cand = t_sync * (1.0 + 1e-3 * 2.0 ** min(it, 8))  # neither knows one: a growing step
    return cand
