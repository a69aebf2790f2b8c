"""Families S1 and F3: velocity change, cruise, velocity change (thesis Fig. 3.6; see the package docstring)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flightsamp.steering._kinospline.common import (
    NPIECE,
    _copy_into,
    _emit_jp,
    _emit_jp_hold,
    _illinois_point,
    _illinois_update,
    _keep,
    _run,
    _total,
    _vsolve,
    _within,
)

_N_SCAN_F3 = 25


@njit(cache=True)
def _f3_build(vc, v0, a0, v1, a1, lim, dur, snap):
    """Fill the two velocity changes around a cruise at vc (cruise length left 0).

    Returns (DA, DB, tA, tB): distances and durations of the two velocity changes.
    """
    amax, jmax, smax = lim[1], lim[2], lim[3]
    pa, ta = _vsolve(v0, a0, vc, 0.0, amax, jmax, smax)
    _emit_jp_hold(dur, snap, np.int64(0), a0, pa, ta, smax, jmax)
    _emit_jp_hold(dur, snap, np.int64(4), pa, 0.0, 0.0, smax, jmax)  # piece 7: the cruise
    pb, tb = _vsolve(vc, 0.0, v1, a1, amax, jmax, smax)
    _emit_jp_hold(dur, snap, np.int64(8), 0.0, pb, tb, smax, jmax)
    _emit_jp(dur, snap, np.int64(12), pb, a1, smax, jmax)
    xa, _, _, _, t_a = _run(0.0, v0, a0, dur, snap, np.int64(0), np.int64(7))
    xb, _, _, _, t_b = _run(0.0, vc, 0.0, dur, snap, np.int64(8), np.int64(NPIECE))
    return xa, xb, t_a, t_b


@njit(cache=True)
def _s1_best(v0, a0, dx, v1, a1, lim, best_dur, best_snap, t_best):
    dur = np.zeros(NPIECE)
    snap = np.zeros(NPIECE)
    for sg in (1.0, -1.0):
        vc = sg * lim[0]
        xa, xb, ta, tb = _f3_build(vc, v0, a0, v1, a1, lim, dur, snap)
        tc = (dx - xa - xb) / vc
        if tc < -1e-14 * (1.0 + abs(dx)):
            continue
        dur[7] = max(tc, 0.0)
        t_best = _keep(v0, a0, lim, dur, snap, best_dur, best_snap, t_best)
    return t_best


@njit(cache=True)
def _f3_eval(vc, v0, a0, dx, v1, a1, lim, dur, snap, t_fix):
    """Residual of F3 at cruise velocity vc.

    Free duration (t_fix < 0): residual of the zero-cruise condition, dx − DA − DB; the profile's
    cruise is set from it when it has the sign of vc. Fixed duration: tc = t_fix − tA − tB and the
    residual is DA + DB + vc·tc − dx. Returns (residual, tc).
    """
    xa, xb, ta, tb = _f3_build(vc, v0, a0, v1, a1, lim, dur, snap)
    if t_fix < 0.0:
        r = dx - xa - xb
        tc = r / vc if vc != 0.0 else (0.0 if r == 0.0 else -1.0)
        return r, tc
    tc = t_fix - ta - tb
    return xa + xb + vc * tc - dx, tc


@njit(cache=True)
def _f3_refine(cl, rl, ch, rh, v0, a0, dx, v1, a1, lim, dur, snap, t_fix, tol):
    """Illinois refinement of the F3 residual on the cruise-velocity bracket [cl, ch].

    Returns (residual, tc) of the last trial, whose profile dur/snap hold (cruise length not set).
    """
    side = 0
    rm = rh
    tcm = -1.0
    for _ in range(100):
        cm = _illinois_point(cl, rl, ch, rh)
        rm, tcm = _f3_eval(cm, v0, a0, dx, v1, a1, lim, dur, snap, t_fix)
        if abs(rm) <= tol or abs(ch - cl) < 1e-16:
            break
        cl, rl, ch, rh, side = _illinois_update(cl, rl, ch, rh, side, cm, rm)
    return rm, tcm


@njit(cache=True)
def _f3_best(v0, a0, dx, v1, a1, lim, best_dur, best_snap, t_best, t_fix):
    """Scan the cruise velocity of F3 (free duration: fastest member; fixed: any member)."""
    dur = np.zeros(NPIECE)
    snap = np.zeros(NPIECE)
    vmax = lim[0]
    tol = 1e-13 * (1.0 + abs(dx) + abs(v0) + abs(v1))
    n = _N_SCAN_F3
    r_prev = 0.0
    c_prev = 0.0
    ok_prev = False
    for i in range(n):
        u = -1.0 + 2.0 * i / (n - 1)
        vc = vmax * u * abs(u)  # denser near zero cruise velocity
        r, tc = _f3_eval(vc, v0, a0, dx, v1, a1, lim, dur, snap, t_fix)
        okc = tc >= 0.0
        # a member with positive cruise (free duration only)
        if t_fix < 0.0 and okc:
            dur[7] = tc
            t_best = _keep(v0, a0, lim, dur, snap, best_dur, best_snap, t_best)
        use = okc if t_fix >= 0.0 else True
        if i > 0 and use and (ok_prev or t_fix < 0.0) and r != 0.0 and r_prev != 0.0 and (r > 0.0) != (r_prev > 0.0):
            rm, tcm = _f3_refine(c_prev, r_prev, vc, r, v0, a0, dx, v1, a1, lim, dur, snap, t_fix, tol)
            if abs(rm) <= 1e3 * tol and tcm >= -1e-12:
                dur[7] = max(tcm, 0.0) if t_fix >= 0.0 else 0.0
                if t_fix >= 0.0:
                    if _within(v0, a0, dur, snap, lim):
                        _copy_into(best_dur, dur)
                        _copy_into(best_snap, snap)
                        return _total(dur)
                else:
                    t_best = _keep(v0, a0, lim, dur, snap, best_dur, best_snap, t_best)
        elif use and r == 0.0 and t_fix >= 0.0:
            dur[7] = tc
            if _within(v0, a0, dur, snap, lim):
                _copy_into(best_dur, dur)
                _copy_into(best_snap, snap)
                return _total(dur)
        r_prev = r
        c_prev = vc
        ok_prev = okc
    return t_best


@njit(cache=True)
def _f3_fixed_secant(v0, a0, dx, v1, a1, lim, dur, snap, t_fix, tol):
    """F3 lasting t_fix by a secant on the cruise velocity from the mean velocity dx / t_fix.

    The residual r = DA + DB + vc·tc − dx grows with vc at a rate close to tc + (tA + tB)/2 (the
    cruise, plus about half of each velocity change), which gives the first step; once two trials
    bracket the root the secant becomes Illinois. Returns the duration (dur/snap hold the member,
    cruise set) or 1e300 when it does not reach a valid member within a few trials (the caller
    then scans).
    """
    vmax = lim[0]
    cl = max(-vmax, min(vmax, dx / t_fix))
    rl, tcl = _f3_eval(cl, v0, a0, dx, v1, a1, lim, dur, snap, t_fix)
    c, r, tc = cl, rl, tcl  # the last trial, whose profile dur/snap hold
    ch, rh = cl, rl
    bracket = False
    side = 0
    for it in range(12):
        if abs(r) <= tol:
            break
        if it == 0:
            cm = cl - rl / max(0.5 * (t_fix + tcl), 1e-3 * t_fix)
        elif bracket:
            cm = _illinois_point(cl, rl, ch, rh)
        else:
            cm = ch - rh * (ch - cl) / (rh - rl) if rh != rl else ch
        cm = max(-vmax, min(vmax, cm))
        if cm == c:
            return 1e300
        rm, tcm = _f3_eval(cm, v0, a0, dx, v1, a1, lim, dur, snap, t_fix)
        c, r, tc = cm, rm, tcm
        if it == 0:
            ch, rh = cm, rm
            bracket = rm != 0.0 and (rm > 0.0) != (rl > 0.0)
        elif bracket:
            cl, rl, ch, rh, side = _illinois_update(cl, rl, ch, rh, side, cm, rm)
            if abs(ch - cl) < 1e-16:
                break
        else:
            bracket = rm != 0.0 and (rm > 0.0) != (rh > 0.0)
            cl, rl = ch, rh
            ch, rh = cm, rm
    if not (abs(r) <= 1e3 * tol and tc >= -1e-12):
        return 1e300
    dur[7] = max(tc, 0.0)
    if _within(v0, a0, dur, snap, lim):
        return _total(dur)
    return 1e300


@njit(cache=True)
def _f3_fixed(v0, a0, dx, v1, a1, lim, dur, snap, t_fix):
    """An F3 member lasting exactly t_fix > 0, written into dur/snap; returns its duration or 1e300.

    First :func:`_f3_fixed_secant`; failing that, the same grid of cruise velocities and the same
    bracket conditions as :func:`_f3_best` with a fixed duration, the brackets tried outward from the
    mean velocity dx / t_fix, where the cruise of a stretched axis usually lies.
    """
    vmax = lim[0]
    tol = 1e-13 * (1.0 + abs(dx) + abs(v0) + abs(v1))
    t = _f3_fixed_secant(v0, a0, dx, v1, a1, lim, dur, snap, t_fix, tol)
    if t < 1e299:
        return t
    n = _N_SCAN_F3
    rs = np.empty(n)
    tcs = np.empty(n)
    done = np.zeros(n, np.bool_)
    # fractional grid index of the mean velocity (vc = vmax·u|u|, u = −1 + 2i/(n − 1))
    w = max(-1.0, min(1.0, dx / t_fix / vmax))
    u0 = math.copysign(math.sqrt(abs(w)), w)
    pos = 0.5 * (u0 + 1.0) * (n - 1)
    lo = min(max(int(math.floor(pos)), 0), n - 2)
    hi = lo + 1
    use_lo = True
    for _ in range(n - 1):
        # next interval [k, k + 1], alternating below and above the start
        if (use_lo and lo >= 0) or hi > n - 2:
            k = lo
            lo -= 1
        else:
            k = hi
            hi += 1
        use_lo = not use_lo
        for e in (k, k + 1):
            if not done[e]:
                u = -1.0 + 2.0 * e / (n - 1)
                rs[e], tcs[e] = _f3_eval(vmax * u * abs(u), v0, a0, dx, v1, a1, lim, dur, snap, t_fix)
                done[e] = True
        for e in (k, k + 1):
            if rs[e] == 0.0 and tcs[e] >= 0.0:
                u = -1.0 + 2.0 * e / (n - 1)
                _f3_eval(vmax * u * abs(u), v0, a0, dx, v1, a1, lim, dur, snap, t_fix)
                dur[7] = tcs[e]
                if _within(v0, a0, dur, snap, lim):
                    return _total(dur)
        rl, rh = rs[k], rs[k + 1]
        if not (tcs[k] >= 0.0 and tcs[k + 1] >= 0.0 and rl != 0.0 and rh != 0.0 and (rl > 0.0) != (rh > 0.0)):
            continue
        ul = -1.0 + 2.0 * k / (n - 1)
        uh = -1.0 + 2.0 * (k + 1) / (n - 1)
        rm, tcm = _f3_refine(vmax * ul * abs(ul), rl, vmax * uh * abs(uh), rh, v0, a0, dx, v1, a1, lim, dur, snap, t_fix, tol)
        if abs(rm) <= 1e3 * tol and tcm >= -1e-12:
            dur[7] = max(tcm, 0.0)
            if _within(v0, a0, dur, snap, lim):
                return _total(dur)
    return 1e300
