"""Family S2 (and mirrored S2): three jerk pulses, the middle one crossing a = 0 (see the package docstring)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flightsamp.steering._kinospline.common import (
    NPIECE,
    _emit_jp,
    _emit_jp_hold,
    _illinois_point,
    _illinois_update,
    _jp_len,
    _keep,
    _run,
    _vsolve_from,
)

_N_SCAN_S2 = 29


@njit(cache=True)
def _s2_build(q, v0, a0, v1, a1, lim, dur, snap, mirror, guess):
    """Fill an S2 profile for scan parameter q ∈ [−2, 2]; returns x(T) − x0.

    q sets the first peak p1 = q·a_max (|q| ≤ 1) or p1 = ±a_max with a hold of (|q| − 1)·2v_max/a_max;
    the time-optimal velocity change (v, p1) → (v1, a1) gives p2 and its hold. Mirrored (``mirror``):
    q sets p2 and its hold, and the velocity change (v0, a0) → (v, p2) gives p1. The velocity change
    of a given Δv can have several peaks; each parametrisation keeps only the time-optimal one for
    its solved part, so a profile whose second (first) part is not a time-optimal velocity change
    on its own is only in the other one. ``guess``: a start for the solved peak (NaN: none).
    Returns (x(T) − x0, the solved peak).
    """
    vmax, amax, jmax, smax = lim[0], lim[1], lim[2], lim[3]
    if abs(q) <= 1.0:
        pq = q * amax
        tq = 0.0
    else:
        pq = amax if q > 0.0 else -amax
        tq = (abs(q) - 1.0) * 2.0 * vmax / amax
    if mirror:
        p2, t2 = pq, tq
        vq = v1 - 0.5 * _jp_len(a1 - p2, smax, jmax) * (p2 + a1) - p2 * t2
        p1, t1 = _vsolve_from(v0, a0, vq, p2, amax, jmax, smax, guess)
        ps = p1
    else:
        p1, t1 = pq, tq
        vp = v0 + 0.5 * _jp_len(p1 - a0, smax, jmax) * (a0 + p1) + p1 * t1
        p2, t2 = _vsolve_from(vp, p1, v1, a1, amax, jmax, smax, guess)
        ps = p2
    _emit_jp_hold(dur, snap, np.int64(0), a0, p1, t1, smax, jmax)
    _emit_jp_hold(dur, snap, np.int64(4), p1, p2, t2, smax, jmax)
    _emit_jp(dur, snap, np.int64(8), p2, a1, smax, jmax)
    for k in range(11, NPIECE):
        dur[k] = 0.0
        snap[k] = 0.0
    x, _, _, _, _ = _run(0.0, v0, a0, dur, snap, np.int64(0), np.int64(NPIECE))
    return x, ps


@njit(cache=True)
def _s2_best(v0, a0, dx, v1, a1, lim, best_dur, best_snap, t_best, mirror):
    """Scan and refine S2 (or its mirror); keeps in best_* the fastest valid profile faster than t_best.

    Returns (t_best, jumps): jumps counts the sign changes of x(T) − dx that are jumps, not roots
    (where the solved velocity change switches between its up-down and down-up peaks).
    """
    dur = np.zeros(NPIECE)
    snap = np.zeros(NPIECE)
    xtol = 1e-13 * (1.0 + abs(dx) + abs(v0) + abs(v1))
    q_prev = 0.0
    g_prev = 0.0
    jumps = 0
    p_prev = math.nan
    # the scanned pulse vanishes at q = a0/a_max (a1/a_max mirrored), where x(T) has a square-root cusp:
    # roots on both sides of it would fall in one grid interval, so it is a scan point too
    qc = (a1 if mirror else a0) / lim[1]
    h = 4.0 / (_N_SCAN_S2 - 1)
    ic = int(math.floor((qc + 2.0) / h))  # the cusp is scanned after grid point ic
    for i in range(_N_SCAN_S2 + 1):
        if i <= ic:
            q = -2.0 + h * i
        elif i == ic + 1:
            q = qc
        else:
            q = -2.0 + h * (i - 1)
        if i == ic + 1 and (q == q_prev or q == -2.0 + h * i):
            continue  # the cusp is a grid point
        x, p_prev = _s2_build(q, v0, a0, v1, a1, lim, dur, snap, mirror, p_prev)
        g = x - dx
        root = False
        if g == 0.0:
            root = True
        elif i > 0 and (g > 0.0) != (g_prev > 0.0) and g_prev != 0.0:
            ql, gl, qh, gh = q_prev, g_prev, q, g
            side = 0
            gm = g
            p_m = p_prev
            for _ in range(100):
                qm = _illinois_point(ql, gl, qh, gh)
                x, p_m = _s2_build(qm, v0, a0, v1, a1, lim, dur, snap, mirror, p_m)
                gm = x - dx
                if abs(gm) <= xtol or abs(qh - ql) < 1e-16:
                    break
                # a jump of x(T) across dx, not a root: the bracket has collapsed and the residual stays
                # large (a root with even a square-root slope has |g| ≤ 1e6·xtol at this width)
                if abs(qh - ql) < 1e-12 * (1.0 + abs(qm)) and abs(gm) > 1e6 * xtol:
                    break
                ql, gl, qh, gh, side = _illinois_update(ql, gl, qh, gh, side, qm, gm)
            root = abs(gm) <= 1e3 * xtol  # dur/snap hold the refined profile
            if not root:
                jumps += 1
        if root:
            t_best = _keep(v0, a0, lim, dur, snap, best_dur, best_snap, t_best)
        q_prev = q
        g_prev = g
    return t_best, jumps
