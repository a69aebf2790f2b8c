"""Feasible durations of one axis (the F3 family), for the synchronisation of the axes."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flightsamp.steering._kinospline.common import NPIECE, _illinois_point, _illinois_update, _total, _within
from flightsamp.steering._kinospline.f3 import _f3_build

#: Cruise velocities scanned by :func:`duration_set` (vc = V·u|u| on a uniform u grid without u = 0).
_N_SET = 40
#: Most intervals :func:`duration_set` returns (runs of valid cruise velocities; at most _N_SET/2 + 1).
MAX_RUNS = 24


@njit(cache=True)
def _f3_at(vc, v0, a0, dx, v1, a1, lim, dur, snap):
    """The F3 member cruising at vc ≠ 0 whose cruise length covers the displacement.

    Returns (T, r, ok): its duration tA + tc + tB, the zero-cruise residual r = dx − DA − DB (the
    cruise lasts tc = r / vc) and whether it is a member: tc ≥ 0 and every bound holds. dur/snap
    hold the profile with its cruise set (when tc ≥ 0).
    """
    xa, xb, ta, tb = _f3_build(vc, v0, a0, v1, a1, lim, dur, snap)
    r = dx - xa - xb
    tc = r / vc
    if not tc >= 0.0:
        return ta + tb + tc, r, False
    dur[7] = tc
    return ta + tb + tc, r, _within(v0, a0, dur, snap, lim)


@njit(cache=True)
def _set_edge(c_bad, c_good, v0, a0, dx, v1, a1, lim, dur, snap):
    """The end of a run of F3 members between a non-member c_bad and a member c_good (bisection to
    the last double); returns (c, T) of the member next to the edge."""
    tg, _, _ = _f3_at(c_good, v0, a0, dx, v1, a1, lim, dur, snap)
    for _ in range(60):
        cm = 0.5 * (c_bad + c_good)
        if cm == c_bad or cm == c_good:
            break
        tm, _, okm = _f3_at(cm, v0, a0, dx, v1, a1, lim, dur, snap)
        if okm:
            c_good, tg = cm, tm
        else:
            c_bad = cm
    return c_good, tg


@njit(cache=True)
def _set_extremum(cl, cm, ch, tm, sg, v0, a0, dx, v1, a1, lim, dur, snap):
    """Golden-section refinement of a local minimum (sg = 1) or maximum (sg = −1) of the F3
    duration bracketed by cl < cm < ch with T(cm) = tm; returns (c, T) of the best member met."""
    best_c, best_t = cm, tm
    g = 0.3819660112501051
    a, b = cl, ch
    x1 = a + g * (b - a)
    x2 = b - g * (b - a)
    t1, _, ok1 = _f3_at(x1, v0, a0, dx, v1, a1, lim, dur, snap)
    t2, _, ok2 = _f3_at(x2, v0, a0, dx, v1, a1, lim, dur, snap)
    for _ in range(48):
        if ok1 and sg * (t1 - best_t) < 0.0:
            best_c, best_t = x1, t1
        if ok2 and sg * (t2 - best_t) < 0.0:
            best_c, best_t = x2, t2
        f1 = sg * t1 if ok1 else 1e300
        f2 = sg * t2 if ok2 else 1e300
        if f1 <= f2:
            b = x2
            x2, t2, ok2 = x1, t1, ok1
            x1 = a + g * (b - a)
            t1, _, ok1 = _f3_at(x1, v0, a0, dx, v1, a1, lim, dur, snap)
        else:
            a = x1
            x1, t1, ok1 = x2, t2, ok2
            x2 = b - g * (b - a)
            t2, _, ok2 = _f3_at(x2, v0, a0, dx, v1, a1, lim, dur, snap)
        if b - a <= 1e-13 * (abs(a) + abs(b)):
            break
    return best_c, best_t


@njit(cache=True)
def duration_set(v0, a0, dx, v1, a1, lim, lo, hi, clo, chi):
    """Durations the F3 family can last exactly, as intervals [lo[k], hi[k]] (hi = inf: unbounded).

    An F3 member is fixed by its cruise velocity vc (the cruise length covers the displacement), and
    its duration T(vc) is continuous in vc, so over each run of cruise velocities that give members
    (cruise ≥ 0, bounds kept) the durations fill [min T, max T]. The runs are found on the grid
    vc = V·u|u| (:data:`_N_SET` points); their ends are bisected to the edge of membership, and an
    interior extremum of T is refined by golden section; T → ∞ where a run reaches vc → 0 with the
    displacement still to cover on its side; at vc = 0 itself, when the two velocity changes
    through rest already cover it, every duration above theirs is one (the cruise at rest). clo[k],
    chi[k]: the cruise velocities where the duration is lo[k] and hi[k] (for :func:`fit_in_set`).

    The intervals are an inner bracket of the family's feasible durations: a duration in one has a
    member with its cruise velocity between clo and chi wherever membership holds between the grid
    points of the run (:func:`fit_in_set` checks the member it fits, so a duration that has none is
    refused, not returned); they miss only runs narrower than the grid and the last digits of the
    extrema. Returns their number (≤ :data:`MAX_RUNS`).
    """
    n = _N_SET
    vmax = lim[0]
    dur = np.zeros(NPIECE)
    snap = np.zeros(NPIECE)
    cs = np.empty(n)
    ts = np.empty(n)
    rs = np.empty(n)
    oks = np.empty(n, np.bool_)
    for i in range(n):
        u = -1.0 + 2.0 * i / (n - 1)
        cs[i] = vmax * u * abs(u)
        ts[i], rs[i], oks[i] = _f3_at(cs[i], v0, a0, dx, v1, a1, lim, dur, snap)
    tol = 1e-12 * (1.0 + abs(dx) + abs(v0) + abs(v1))
    # vc = 0: a member for every cruise length if the velocity changes through rest cover dx
    xa, xb, ta, tb = _f3_build(0.0, v0, a0, v1, a1, lim, dur, snap)
    r0 = dx - xa - xb
    m = 0
    if abs(r0) <= tol and _within(v0, a0, dur, snap, lim):
        lo[m], hi[m], clo[m], chi[m] = ta + tb, math.inf, 0.0, 0.0
        m += 1
    i = 0
    while i < n and m < MAX_RUNS:
        if not oks[i]:
            i += 1
            continue
        pos = cs[i] > 0.0
        j = i
        while j + 1 < n and oks[j + 1] and (cs[j + 1] > 0.0) == pos:
            j += 1
        kmin = i
        kmax = i
        for k in range(i, j + 1):
            if ts[k] < ts[kmin]:
                kmin = k
            if ts[k] > ts[kmax]:
                kmax = k
        t_min, c_min, t_max, c_max = ts[kmin], cs[kmin], ts[kmax], cs[kmax]
        if kmin > i and kmin < j:
            c_min, t_min = _set_extremum(cs[kmin - 1], cs[kmin], cs[kmin + 1], t_min, 1.0, v0, a0, dx, v1, a1, lim, dur, snap)
        if kmax > i and kmax < j:
            c_max, t_max = _set_extremum(cs[kmax - 1], cs[kmax], cs[kmax + 1], t_max, -1.0, v0, a0, dx, v1, a1, lim, dur, snap)
        for e in range(2):
            k = i if e == 0 else j
            kb = k - 1 if e == 0 else k + 1
            if kb < 0 or kb >= n or (cs[kb] > 0.0) != pos:
                continue  # the grid's end (|vc| = V) or the side of vc = 0
            c, t = _set_edge(cs[kb], cs[k], v0, a0, dx, v1, a1, lim, dur, snap)
            if t < t_min:
                t_min, c_min = t, c
            if t > t_max:
                t_max, c_max = t, c
        # the end next to vc = 0: the cruise tc = r/vc grows without bound if r keeps the sign of vc
        k0 = i if pos else j
        k0b = k0 - 1 if pos else k0 + 1
        at_zero = 0 <= k0b < n and (cs[k0b] > 0.0) != pos
        if at_zero and ((r0 > tol and pos) or (r0 < -tol and not pos)):
            t_max, c_max = math.inf, cs[k0]
        lo[m], hi[m], clo[m], chi[m] = t_min, t_max, c_min, c_max
        m += 1
        i = j + 1
    return m


@njit(cache=True)
def next_in_set(t, lo, hi, m):
    """Smallest duration ≥ t in the union of the intervals of :func:`duration_set`, and its interval
    index; (−1, −1) when there is none."""
    best = math.inf
    kb = -1
    for k in range(m):
        if lo[k] <= t <= hi[k]:
            return t, k
        if lo[k] > t and lo[k] < best:
            best = lo[k]
            kb = k
    if kb < 0:
        return -1.0, -1
    return best, kb


@njit(cache=True)
def fit_in_set(v0, a0, dx, v1, a1, lim, t_fix, lo, hi, clo, chi, dur, snap):
    """The F3 member lasting exactly t_fix ∈ [lo, hi] (an interval of :func:`duration_set`) into dur/snap.

    Its cruise velocity is the root of T(vc) − t_fix between clo and chi (T(clo) = lo ≤ t_fix ≤
    T(chi), or T → ∞ towards vc = 0 when hi = inf), by Illinois; the cruise is then set to t_fix − tA − tB,
    so the duration is t_fix to rounding and the displacement error |vc|·|T(vc) − t_fix|.
    Returns the duration, or 1e300 when no member within the bounds was reached.
    """
    tol = 1e-13 * (1.0 + t_fix)
    if clo == 0.0 and chi == 0.0:
        c = 0.0  # the cruise at rest
    else:
        cl, ch = clo, chi
        gl = lo - t_fix
        th, _, ok = _f3_at(ch, v0, a0, dx, v1, a1, lim, dur, snap)
        gh = th - t_fix if ok else 1e300
        if hi == math.inf:
            # walk towards vc = 0, where T grows without bound, until the root is bracketed
            for _ in range(200):
                if gh >= 0.0:
                    break
                cl, gl = ch, gh
                ch = 0.5 * ch
                th, _, ok = _f3_at(ch, v0, a0, dx, v1, a1, lim, dur, snap)
                gh = th - t_fix if ok else 1e300
        if not (gl <= 0.0 <= gh) or gh >= 1e299:
            return 1e300
        if gl == 0.0:
            c = cl
        elif gh == 0.0:
            c = ch
        else:
            side = 0
            c = ch
            for _ in range(200):
                c = _illinois_point(cl, gl, ch, gh)
                tm, _, ok = _f3_at(c, v0, a0, dx, v1, a1, lim, dur, snap)
                gm = tm - t_fix if ok else 1e300
                if abs(gm) <= tol or abs(ch - cl) <= 1e-16 * (abs(cl) + abs(ch)):
                    break
                if not ok:
                    return 1e300
                cl, gl, ch, gh, side = _illinois_update(cl, gl, ch, gh, side, c, gm)
    xa, xb, ta, tb = _f3_build(c, v0, a0, v1, a1, lim, dur, snap)
    tc = t_fix - ta - tb
    if tc < -1e-12 * (1.0 + t_fix):
        return 1e300
    tc = max(tc, 0.0)
    if abs(xa + xb + c * tc - dx) > 1e-10 * (1.0 + abs(dx) + abs(v0) + abs(v1)):
        return 1e300
    dur[7] = tc
    if not _within(v0, a0, dur, snap, lim):
        return 1e300
    return _total(dur)


@njit(cache=True)
def _fit_from_set(v0, a0, dx, v1, a1, lim, t_fix, lo, hi, clo, chi, m, dur, snap):
    """Whether t_fix lies in one of the m intervals of :func:`duration_set` and :func:`fit_in_set` fits
    a member lasting it into dur/snap."""
    t_in, k = next_in_set(t_fix, lo, hi, m)
    if t_in != t_fix:
        return False
    t = fit_in_set(v0, a0, dx, v1, a1, lim, t_fix, lo[k], hi[k], clo[k], chi[k], dur, snap)
    return t < 1e299 and abs(t - t_fix) <= 1e-11 * (1.0 + t_fix)
