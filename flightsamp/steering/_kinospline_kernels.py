"""Numba kernels of the snap-limited kinospline (thesis §3.2.2.2, after [BCS19]).

Pure functions over floats and small arrays; :mod:`flightsamp.steering.kinospline` wraps them.

One axis is a chain of four integrators x' = v, v' = a, a' = j, j' = s with |v| ≤ V, |a| ≤ A,
|j| ≤ J, |s| ≤ S, from (x0, v0, a0, j=0) to (x1, v1, a1, j=0). A profile is a list of
``NPIECE`` pieces of constant snap: ``dur[k]`` (s) and ``snap[k]`` (m/s⁴); pieces of zero duration
are padding.

Building blocks
---------------
*Jerk pulse* JP(a → b): snap σS for τ, 0 for t_j (jerk held at σJ), −σS for τ, with σ = sign(b − a),
τ = √(|b − a|/S) and t_j = 0 when |b − a| ≤ J²/S, else τ = J/S and t_j = |b − a|/J − J/S. It takes
the acceleration from a to b with zero jerk at both ends in minimum time; its mean acceleration is
(a + b)/2, so it changes the velocity by dur·(a + b)/2.

*Velocity change* (v, a) → (v', a'): JP(a → p), plateau at p (only when |p| = A), JP(p → a'):
the time-optimal snap-limited transfer of the (v, a, j) sub-chain (the third-order problem one
derivative up, as solved by ruckig for jerk). ``_vsolve`` finds the peak p.

Families (candidates; the solver keeps the fastest one within all bounds)
-------------------------------------------------------------------------
* ``S2`` — JP(a0 → p1), plateau, JP(p1 → p2), plateau, JP(p2 → a1): three jerk pulses whose middle
  one crosses a = 0 with jerk ≠ 0. Without active bounds this is the bang-bang snap profile with
  three switchings (+, −, +, − of durations τ1, τ1+τ2, τ2+τ3, τ3), the time-optimal structure of a
  fourth-order chain. p1 (or the plateau length) is scanned and refined so that x(T) = x1; p2 is
  set by the velocity condition (the time-optimal velocity change (v, p1) → (v1, a1)).
* mirrored ``S2`` — the same pulses with p2 (or its plateau) scanned and p1 set by the velocity
  condition. A velocity change of a given Δv can have several peaks; S2 keeps the time-optimal one
  for its second part, so a profile whose second part is not time-optimal on its own (an a_max
  hold, then a dip below zero and back up) is only here. Scanned where the S2 scan jumps (its
  velocity change switches peak there) or neither S2 nor S1 has a member.
* ``S1`` — velocity change to (±V, 0), cruise at ±V, velocity change to (v1, a1).
* ``F3`` — the nested structure of the thesis (Fig. 3.6): velocity change to (vc, 0), cruise for
  tc ≥ 0, velocity change; vc is scanned. Used as a fallback when S1 and S2 give nothing valid,
  and, with the duration fixed, to synchronise axes (a secant on vc from the mean velocity).

Synchronisation (:func:`steer_axes`) solves the axis with the largest estimated duration and fits
the others to its duration T with F3 directly; an axis is solved on its own only when that fails.
An axis that cannot last T at all (T lies in one of its blocked intervals) gives the next duration
it can last, from its F3 duration set (:func:`duration_set`: intervals, computed once) and the jump
of its snap-scaled optimum; T moves to the largest of these over the axes until every axis lasts it:
the smallest common duration ≥ the slowest optimum in the axes' feasible sets.
Truncation with zero end jerk: :func:`truncate_zero_jerk`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Pieces per axis profile: 4 jerk pulses × 3, 2 acceleration plateaus and 1 cruise.
NPIECE = 15

# Status codes of the kernels (mapped to messages in kinospline.py).
OK = 0
INFEASIBLE_START = 1
INFEASIBLE_GOAL = 2
NO_SOLUTION = 3
BAD_LIMITS = 4

_N_SCAN_S2 = 29
_N_SCAN_F3 = 25
_N_TRUNC = 8  # leave points tried by truncate_zero_jerk: t_b, then t_b − c·(T − t_b), c = 1/4 … 16


@njit(cache=True)
def _prop(x, v, a, j, s, t):
    """State (x, v, a, j) after t seconds of constant snap s."""
    t2 = t * t
    t3 = t2 * t
    return (
        x + v * t + 0.5 * a * t2 + j * t3 / 6.0 + s * t2 * t2 / 24.0,
        v + a * t + 0.5 * j * t2 + s * t3 / 6.0,
        a + j * t + 0.5 * s * t2,
        j + s * t,
    )


@njit(cache=True)
def _jp_times(da, s_max, j_max):
    """(τ, t_j) of a jerk pulse changing the acceleration by da ≥ 0."""
    if da * s_max <= j_max * j_max:
        return math.sqrt(da / s_max), 0.0
    tau = j_max / s_max
    return tau, da / j_max - tau


@njit(cache=True)
def _jp_dur(da, s_max, j_max):
    """Duration of a jerk pulse changing the acceleration by |da| and its derivative in |da|."""
    da = abs(da)
    if da * s_max <= j_max * j_max:
        r = math.sqrt(da / s_max)
        d = 1.0 / (s_max * r) if r > 0.0 else 1e300  # 1/√(S·da)
        return 2.0 * r, d
    return da / j_max + j_max / s_max, 1.0 / j_max


@njit(cache=True)
def _jp_len(da, s_max, j_max):
    """Duration of a jerk pulse changing the acceleration by |da| (the value of :func:`_jp_dur`)."""
    da = abs(da)
    if da * s_max <= j_max * j_max:
        return 2.0 * math.sqrt(da / s_max)
    return da / j_max + j_max / s_max


@njit(cache=True)
def _f_val(p, a, at, s_max, j_max):
    """Velocity change of JP(a → p) + JP(p → at) (the value of :func:`_f_dv`)."""
    return 0.5 * (_jp_len(p - a, s_max, j_max) * (a + p) + _jp_len(at - p, s_max, j_max) * (p + at))


@njit(cache=True)
def _f_dv(p, a, at, s_max, j_max):
    """Velocity change of JP(a → p) + JP(p → at) and its derivative in p."""
    t1, d1 = _jp_dur(p - a, s_max, j_max)
    t2, d2 = _jp_dur(at - p, s_max, j_max)
    g1 = d1 if p >= a else -d1
    g2 = d2 if p >= at else -d2
    f = 0.5 * (t1 * (a + p) + t2 * (p + at))
    df = 0.5 * (g1 * (a + p) + t1 + g2 * (p + at) + t2)
    return f, df


@njit(cache=True)
def _vsolve(v, a, vt, at, a_max, j_max, s_max):
    """Peak acceleration p and plateau length of the time-optimal (v, a) → (vt, at) transfer."""
    return _vsolve_from(v, a, vt, at, a_max, j_max, s_max, math.nan)


@njit(cache=True)
def _vsolve_from(v, a, vt, at, a_max, j_max, s_max, guess):
    """:func:`_vsolve` with the Newton iteration started at ``guess`` where it lies inside the bracket.

    Up-down (p ≥ max(a, at)) when the velocity must grow more than a direct JP(a → at) gives,
    down-up otherwise; a bracketed Newton iteration (bisection where a step leaves the bracket)
    finds the root. The scans call it with the peak of their previous trial (a warm start: a few
    iterations instead of about six from the bracket end).
    """
    dv = vt - v
    t0 = _jp_len(at - a, s_max, j_max)
    dvd = 0.5 * t0 * (a + at)
    if dv >= dvd:
        sg = 1.0
        lo = max(a, at)
        hi = a_max
    else:
        sg = -1.0
        lo = min(a, at)
        hi = -a_max
    fhi = _f_val(hi, a, at, s_max, j_max)
    if sg * (fhi - dv) <= 0.0:
        return hi, max((dv - fhi) / hi, 0.0)
    # at p = lo one pulse vanishes and the other is JP(a → at): f(lo) = dvd (bit for bit)
    if sg * (dvd - dv) >= 0.0:
        return lo, 0.0
    pl = lo
    ph = hi
    p = guess if (guess - lo) * (guess - hi) < 0.0 else hi
    tol = 1e-15 * (1.0 + abs(dv))
    for _ in range(80):
        f, df = _f_dv(p, a, at, s_max, j_max)
        phi = sg * (f - dv)
        if phi > 0.0:
            ph = p
        else:
            pl = p
        if abs(phi) <= tol or abs(ph - pl) <= 1e-16 * (1.0 + abs(p)):
            break
        pn = 0.5 * (pl + ph)
        if df != 0.0 and abs(df) < 1e299:
            cand = p - (f - dv) / df
            if (cand - pl) * (cand - ph) < 0.0:
                pn = cand
        p = pn
    return p, 0.0


@njit(cache=True)
def _emit_jp(dur, snap, k, a, b, s_max, j_max):
    """Write JP(a → b) into pieces k, k+1, k+2."""
    da = b - a
    sg = 1.0 if da >= 0.0 else -1.0
    tau, tj = _jp_times(abs(da), s_max, j_max)
    dur[k] = tau
    snap[k] = sg * s_max
    dur[k + 1] = tj
    snap[k + 1] = 0.0
    dur[k + 2] = tau
    snap[k + 2] = -sg * s_max


@njit(cache=True)
def _emit_jp_hold(dur, snap, k, a, b, t_hold, s_max, j_max):
    """Write JP(a → b) into pieces k … k+2 and a hold of t_hold at zero snap and jerk into piece k+3."""
    _emit_jp(dur, snap, k, a, b, s_max, j_max)
    dur[k + 3] = t_hold
    snap[k + 3] = 0.0


@njit(cache=True)
def _run(x, v, a, dur, snap, k0, k1):
    """Propagate (x, v, a, j=0) through pieces k0 … k1-1; returns (x, v, a, j, elapsed)."""
    j = 0.0
    t = 0.0
    for k in range(k0, k1):
        d = dur[k]
        if d > 0.0:
            x, v, a, j = _prop(x, v, a, j, snap[k], d)
            t += d
    return x, v, a, j, t


@njit(cache=True)
def _extrema(x, v, a, dur, snap, n):
    """Largest |v|, |a|, |j| reached over the pieces, exactly (piecewise polynomials)."""
    j = 0.0
    vm = abs(v)
    am = abs(a)
    jm = 0.0
    for k in range(n):
        d = dur[k]
        if d <= 0.0:
            continue
        s = snap[k]
        # v' = a + j t + s t²/2 = 0 inside the piece
        if s != 0.0:
            disc = j * j - 2.0 * s * a
            if disc >= 0.0:
                r = math.sqrt(disc)
                for t in ((-j + r) / s, (-j - r) / s):
                    if 0.0 < t < d:
                        vm = max(vm, abs(_prop(x, v, a, j, s, t)[1]))
            t = -j / s
            if 0.0 < t < d:
                am = max(am, abs(a + j * t + 0.5 * s * t * t))
        elif j != 0.0:
            t = -a / j
            if 0.0 < t < d:
                vm = max(vm, abs(v + a * t + 0.5 * j * t * t))
        x, v, a, j = _prop(x, v, a, j, s, d)
        vm = max(vm, abs(v))
        am = max(am, abs(a))
        jm = max(jm, abs(j))
    return vm, am, jm


@njit(cache=True)
def _within(v0, a0, dur, snap, lim):
    vm, am, jm = _extrema(0.0, v0, a0, dur, snap, NPIECE)
    tol = 1e-10
    return vm <= lim[0] * (1.0 + tol) and am <= lim[1] * (1.0 + tol) and jm <= lim[2] * (1.0 + tol)


@njit(cache=True)
def _total(dur):
    t = 0.0
    for k in range(NPIECE):
        t += dur[k]
    return t


@njit(cache=True)
def _keep(v0, a0, lim, dur, snap, best_dur, best_snap, t_best):
    """t_best, replaced by the duration of dur/snap (copied into best_*) when shorter and within the bounds."""
    t = _total(dur)
    if t < t_best and _within(v0, a0, dur, snap, lim):
        best_dur[:] = dur
        best_snap[:] = snap
        return t
    return t_best


# --------------------------------------------------------------------------------------------
# Bracketed root refinement (Illinois), shared by the families and the synchronisation
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def _illinois_point(xl, gl, xh, gh):
    """Next trial point of the bracket [xl, xh] with residuals gl, gh of opposite signs."""
    xm = (xl * gh - xh * gl) / (gh - gl)
    if not (min(xl, xh) < xm < max(xl, xh)):
        xm = 0.5 * (xl + xh)
    return xm


@njit(cache=True)
def _illinois_update(xl, gl, xh, gh, side, xm, gm):
    """The bracket after a trial (xm, gm): the end with the sign of gm moves there; the other end's
    residual is halved when the same end moved twice in a row (Illinois). Returns (xl, gl, xh, gh, side)."""
    if (gm > 0.0) == (gh > 0.0):
        if side == 1:
            gl *= 0.5
        return xl, gl, xm, gm, 1
    if side == -1:
        gh *= 0.5
    return xm, gm, xh, gh, -1


# --------------------------------------------------------------------------------------------
# Family S2: three jerk pulses
# --------------------------------------------------------------------------------------------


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
    _emit_jp_hold(dur, snap, 0, a0, p1, t1, smax, jmax)
    _emit_jp_hold(dur, snap, 4, p1, p2, t2, smax, jmax)
    _emit_jp(dur, snap, 8, p2, a1, smax, jmax)
    for k in range(11, NPIECE):
        dur[k] = 0.0
        snap[k] = 0.0
    x, _, _, _, _ = _run(0.0, v0, a0, dur, snap, 0, NPIECE)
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


# --------------------------------------------------------------------------------------------
# Families S1 / F3: velocity change, cruise, velocity change
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def _f3_build(vc, v0, a0, v1, a1, lim, dur, snap):
    """Fill the two velocity changes around a cruise at vc (cruise length left 0).

    Returns (DA, DB, tA, tB): distances and durations of the two velocity changes.
    """
    amax, jmax, smax = lim[1], lim[2], lim[3]
    pa, ta = _vsolve(v0, a0, vc, 0.0, amax, jmax, smax)
    _emit_jp_hold(dur, snap, 0, a0, pa, ta, smax, jmax)
    _emit_jp_hold(dur, snap, 4, pa, 0.0, 0.0, smax, jmax)  # piece 7: the cruise
    pb, tb = _vsolve(vc, 0.0, v1, a1, amax, jmax, smax)
    _emit_jp_hold(dur, snap, 8, 0.0, pb, tb, smax, jmax)
    _emit_jp(dur, snap, 12, pb, a1, smax, jmax)
    xa, _, _, _, t_a = _run(0.0, v0, a0, dur, snap, 0, 7)
    xb, _, _, _, t_b = _run(0.0, vc, 0.0, dur, snap, 8, NPIECE)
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
                        best_dur[:] = dur
                        best_snap[:] = snap
                        return _total(dur)
                else:
                    t_best = _keep(v0, a0, lim, dur, snap, best_dur, best_snap, t_best)
        elif use and r == 0.0 and t_fix >= 0.0:
            dur[7] = tc
            if _within(v0, a0, dur, snap, lim):
                best_dur[:] = dur
                best_snap[:] = snap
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


# --------------------------------------------------------------------------------------------
# One axis
# --------------------------------------------------------------------------------------------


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
    t_best, jumps = _s2_best(v0, a0, dx, v1, a1, lim, dur, snap, t_best, False)
    t_best = _s1_best(v0, a0, dx, v1, a1, lim, dur, snap, t_best)
    if jumps > 0 or t_best >= 1e299:
        t_best, _ = _s2_best(v0, a0, dx, v1, a1, lim, dur, snap, t_best, True)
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


@njit(cache=True)
def solve_fixed(v0, a0, dx, v1, a1, lim, t_fix, t_opt, dur, snap):
    """A profile of one axis lasting exactly t_fix ≥ t_opt; returns (T, status, t_next).

    First F3 with the cruise velocity as unknown; then the time-optimal profile under a reduced
    snap bound (:func:`_snap_scaled`). When neither reaches t_fix (a blocked interval), ``t_next`` is
    the shortest duration above t_fix that was met, or −1.
    """
    if t_fix - t_opt <= 1e-13 * (1.0 + t_fix):
        t, st = solve_opt(v0, a0, dx, v1, a1, lim, dur, snap)
        return t, st, -1.0
    t = _f3_fixed(v0, a0, dx, v1, a1, lim, dur, snap, t_fix)
    if t < 1e299 and abs(t - t_fix) <= 1e-11 * (1.0 + t_fix):
        return t, OK, -1.0
    return _snap_scaled(v0, a0, dx, v1, a1, lim, t_fix, t_opt, dur, snap)


# --------------------------------------------------------------------------------------------
# Feasible durations of one axis (the F3 family), for the synchronisation
# --------------------------------------------------------------------------------------------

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


# --------------------------------------------------------------------------------------------
# Several axes, evaluation
# --------------------------------------------------------------------------------------------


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
    for i in range(n):
        v0, a0, dx, v1, a1 = start[i, 1], start[i, 2], goal[i, 0] - start[i, 0], goal[i, 1], goal[i, 2]
        st = check_boundary(v0, a0, v1, a1, lim[i])
        if st != OK:
            return -1.0, st, i
        t_axis[i] = -1.0
        lbs[i] = duration_lower_bound(v0, a0, dx, v1, a1, lim[i])
        est[i] = lbs[i] + _jp_len(lim[i, 1], lim[i, 3], lim[i, 2]) if dx != 0.0 or v0 != v1 or a0 != a1 else 0.0
    order = np.argsort(-est)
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
            v0, a0, dx, v1, a1 = start[i, 1], start[i, 2], goal[i, 0] - start[i, 0], goal[i, 1], goal[i, 2]
            tol = 1e-13 * (1.0 + t_sync)
            if t_axis[i] >= 0.0 and t_sync - t_axis[i] <= tol:
                if fitted[i] != t_axis[i]:
                    solve_opt(v0, a0, dx, v1, a1, lim[i], dur[i], snap[i])
                    fitted[i] = t_axis[i]
                if t_axis[i] > t_sync:
                    bump = max(bump, t_axis[i])
                    break
                fitted[i] = t_sync
                continue
            if n_set[i] >= 0:
                # the set is known: T is in it (fit there) or the set's next duration is a candidate
                if _fit_from_set(v0, a0, dx, v1, a1, lim[i], t_sync, set_lo[i], set_hi[i], set_clo[i], set_chi[i], n_set[i], dur[i], snap[i]):
                    fitted[i] = t_sync
                    continue
            elif t_sync > 0.0 and lbs[i] <= t_sync:
                t = _f3_fixed(v0, a0, dx, v1, a1, lim[i], dur[i], snap[i], t_sync)
                if t < 1e299 and abs(t - t_sync) <= 1e-11 * (1.0 + t_sync):
                    fitted[i] = t_sync
                    continue
            if t_axis[i] < 0.0:
                t, st = solve_opt(v0, a0, dx, v1, a1, lim[i], dur[i], snap[i])
                if st != OK:
                    return -1.0, st, i
                t_axis[i] = t
                fitted[i] = t
                if t_sync - t <= tol:
                    if t > t_sync:  # slower: T becomes its optimum, the others are fitted again
                        bump = max(bump, t)
                        break
                    fitted[i] = t_sync
                    continue
            if t_sync < ss_next[i]:
                # T lies in a jump of T(λ) already met (or above all of it): no snap-scaled member lasts T
                st, t_next = NO_SOLUTION, ss_next[i] if ss_next[i] < math.inf else -1.0
            else:
                t, st, t_next = _snap_scaled(v0, a0, dx, v1, a1, lim[i], t_sync, t_axis[i], dur[i], snap[i])
                if st == OK:
                    fitted[i] = t_sync
                    continue
                ss_next[i] = t_next if t_next > t_sync else math.inf
            fitted[i] = -1.0
            if n_set[i] < 0:
                n_set[i] = duration_set(v0, a0, dx, v1, a1, lim[i], set_lo[i], set_hi[i], set_clo[i], set_chi[i])
                if _fit_from_set(v0, a0, dx, v1, a1, lim[i], t_sync, set_lo[i], set_hi[i], set_clo[i], set_chi[i], n_set[i], dur[i], snap[i]):
                    fitted[i] = t_sync
                    continue
            # T is blocked for this axis: the next duration it can last is the smaller of the next one of
            # its F3 set and the snap-scaled one just above the jump of T(λ) that skips T
            t_in, _ = next_in_set(t_sync, set_lo[i], set_hi[i], n_set[i])
            cand = math.inf
            if t_in > t_sync:
                cand = t_in
            if t_next > t_sync:
                cand = min(cand, t_next)
            if cand == math.inf:
                cand = t_sync * (1.0 + 1e-3 * 2.0 ** min(it, 8))  # neither knows one: a growing step
            bump = max(bump, cand)
        if bump < 0.0:
            return t_sync, OK, -1
        t_sync = bump
    return -1.0, NO_SOLUTION, -1


@njit(cache=True)
def knots(x0, v0, a0, dur, snap):
    """Start times and states (x, v, a, j) of every piece; (NPIECE+1,) and (NPIECE+1, 4)."""
    tk = np.zeros(NPIECE + 1)
    st = np.zeros((NPIECE + 1, 4))
    _knots_into(x0, v0, a0, dur, snap, tk, st)
    return tk, st


@njit(cache=True)
def evaluate(tk, st, snap, t_end, ts, out):
    """(x, v, a, j, s) at the times ts (clamped to [0, t_end]) into out (len(ts), 5)."""
    for m in range(ts.shape[0]):
        x, v, a, j, s = _eval1(tk, st, snap, min(max(ts[m], 0.0), t_end))
        out[m, 0] = x
        out[m, 1] = v
        out[m, 2] = a
        out[m, 3] = j
        out[m, 4] = s


@njit(cache=True)
def evaluate_axes(tks, sts, snaps, t_ends, ts, out):
    """All axes at the times ts into out (len(ts), axes, 5); tks (axes, NPIECE+1), sts (axes, NPIECE+1, 4)."""
    row = np.empty((ts.shape[0], 5))
    for i in range(tks.shape[0]):
        evaluate(tks[i], sts[i], snaps[i], t_ends[i], ts, row)
        out[:, i, :] = row


# --------------------------------------------------------------------------------------------
# Fast paths of kinospline.py: everything of steer / truncate / sample in one call each
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def _knots_into(x0, v0, a0, dur, snap, tk, st):
    """:func:`knots` into preallocated tk (NPIECE+1,) and st (NPIECE+1, 4)."""
    x, v, a, j = x0, v0, a0, 0.0
    tk[0] = 0.0
    st[0, 0], st[0, 1], st[0, 2], st[0, 3] = x, v, a, j
    t = 0.0
    for k in range(NPIECE):
        d = dur[k]
        if d > 0.0:
            x, v, a, j = _prop(x, v, a, j, snap[k], d)
        t += d
        tk[k + 1] = t
        st[k + 1, 0], st[k + 1, 1], st[k + 1, 2], st[k + 1, 3] = x, v, a, j


@njit(cache=True)
def steer_knots(start, goal, lim, dur, snap, t_axis, tks, sts):
    """:func:`steer_axes`, then the knots of every axis into tks (n, NPIECE+1), sts (n, NPIECE+1, 4).

    Returns (T, status, failing axis, number of axes whose optimal duration t_axis holds).
    """
    t, st, axis = steer_axes(start, goal, lim, dur, snap, t_axis)
    n_solved = 0
    if st == OK:
        for i in range(start.shape[0]):
            _knots_into(start[i, 0], start[i, 1], start[i, 2], dur[i], snap[i], tks[i], sts[i])
            if t_axis[i] >= 0.0:
                n_solved += 1
    return t, st, axis, n_solved


@njit(cache=True)
def _eval1(tk, st, snap, t):
    """(x, v, a, j, s) of one axis at t (already clamped to [0, tk[-1]] by the caller or not)."""
    t = min(max(t, 0.0), tk[NPIECE])
    for k in range(NPIECE):
        if tk[k + 1] > tk[k] and t <= tk[k + 1]:
            s = snap[k]
            x, v, a, j = _prop(st[k, 0], st[k, 1], st[k, 2], st[k, 3], s, t - tk[k])
            return x, v, a, j, s
    x, v, a, j = _prop(st[NPIECE, 0], st[NPIECE, 1], st[NPIECE, 2], st[NPIECE, 3], 0.0, t - tk[NPIECE])
    return x, v, a, j, 0.0


@njit(cache=True)
def end_states(tks, sts, snaps, t):
    """(x, v, a) of every axis at time t, shape (axes, 3)."""
    n = tks.shape[0]
    out = np.empty((n, 3))
    for i in range(n):
        x, v, a, _, _ = _eval1(tks[i], sts[i], snaps[i], t)
        out[i, 0] = x
        out[i, 1] = v
        out[i, 2] = a
    return out


@njit(cache=True)
def _fill_axis(tk, st, snap, t_end, dt, n, qb, qstride, qcols, eb, estride, ecols):
    """Axis (x, v, a, j, s) on t = m·dt (clamped to [0, t_end]) into qb[m·qstride + qcols[c]] and
    eb[m·estride + ecols[c]] for each of the five quantities c (a column < 0: not written there).

    The times increase, so the piece index only moves forward.
    """
    kk = 0
    t_end = min(t_end, tk[NPIECE])
    val = np.empty(5)
    for m in range(n):
        t = min(max(dt * m, 0.0), t_end)
        while kk < NPIECE and not (tk[kk + 1] > tk[kk] and t <= tk[kk + 1]):
            kk += 1
        if kk < NPIECE:
            s = snap[kk]
            x, v, a, j = _prop(st[kk, 0], st[kk, 1], st[kk, 2], st[kk, 3], s, t - tk[kk])
        else:
            s = 0.0
            x, v, a, j = _prop(st[NPIECE, 0], st[NPIECE, 1], st[NPIECE, 2], st[NPIECE, 3], 0.0, t - tk[NPIECE])
        val[0] = x
        val[1] = v
        val[2] = a
        val[3] = j
        val[4] = s
        for c in range(5):
            if qcols[c] >= 0:
                qb[m * qstride + qcols[c]] = val[c]
            if ecols[c] >= 0:
                eb[m * estride + ecols[c]] = val[c]


@njit(cache=True)
def sample_desired(tks, sts, snaps, t_end, dt, n, pos_axes, yaw_axis, lay, buf):
    """Desired states on t = m·dt (clamped to t_end) into the flat buffer buf, length n·(size + 8).

    lay = (size, pos, vel, acc, yaw, yaw_rate) offsets. buf holds, one after the other, q (n, size),
    jerk (n, 3), snap (n, 3), yaw_acc (n,) and time (n,), each C-contiguous.
    """
    size = lay[0]
    nq = n * size
    buf[:] = 0.0
    qb = buf[:nq]
    jb = buf[nq : nq + 3 * n]
    sb = buf[nq + 3 * n : nq + 6 * n]
    yb = buf[nq + 6 * n : nq + 7 * n]
    qc = np.empty(5, np.int64)
    ec = np.empty(5, np.int64)
    for c in range(pos_axes.shape[0]):
        i = pos_axes[c]
        qc[0] = lay[1] + c
        qc[1] = lay[2] + c
        qc[2] = lay[3] + c
        qc[3] = -1
        qc[4] = -1
        ec[:] = -1
        ec[3] = c
        _fill_axis(tks[i], sts[i], snaps[i], t_end, dt, n, qb, size, qc, jb, 3, ec)
        _fill_snap(tks[i], snaps[i], t_end, dt, n, sb, 3, c)
    if yaw_axis >= 0:
        qc[:] = -1
        qc[0] = lay[4]
        qc[1] = lay[5]
        ec[:] = -1
        ec[2] = 0
        _fill_axis(tks[yaw_axis], sts[yaw_axis], snaps[yaw_axis], t_end, dt, n, qb, size, qc, yb, 1, ec)
    for m in range(n):
        buf[nq + 7 * n + m] = dt * m


@njit(cache=True)
def _fill_snap(tk, snap, t_end, dt, n, out, stride, col):
    """The snap of one axis on t = m·dt (clamped) into out[m·stride + col] (piecewise constant)."""
    kk = 0
    t_end = min(t_end, tk[NPIECE])
    for m in range(n):
        t = min(max(dt * m, 0.0), t_end)
        while kk < NPIECE and not (tk[kk + 1] > tk[kk] and t <= tk[kk + 1]):
            kk += 1
        out[m * stride + col] = snap[kk] if kk < NPIECE else 0.0


@njit(cache=True)
def all_finite_positive(start, goal, lim):
    """Whether start and goal are finite and the limits finite and > 0 (the checks of kinospline.steer)."""
    for i in range(start.shape[0]):
        for c in range(3):
            if not (math.isfinite(start[i, c]) and math.isfinite(goal[i, c])):
                return False
        for c in range(4):
            if not (math.isfinite(lim[i, c]) and lim[i, c] > 0.0):
                return False
    return True


# --------------------------------------------------------------------------------------------
# Truncation with zero jerk at the new end (§4.1.5.1)
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def _ramp_start(tk, st, snap, t_end, s_max):
    """Last time t_b ≤ t_end with |j(t_b)| = s_max·(t_end − t_b), and the index of its piece.

    h(t) = |j(t)| − s_max·(t_end − t) is non-decreasing (|dj/dt| ≤ s_max), negative at 0 when
    t_end > 0 and ≥ 0 at t_end: its last root is where a ramp of the jerk to zero at full snap must
    start to end at t_end. The jerk is linear on each piece, so the root is found piece by piece,
    from the last piece with a start before t_end backwards. Returns (t_b, k) or (−1, −1).
    """
    for k in range(NPIECE - 1, -1, -1):
        t0 = tk[k]
        if t0 >= t_end or tk[k + 1] <= t0:
            continue
        t1 = min(tk[k + 1], t_end)
        j0 = st[k, 3]
        s = snap[k]
        j1 = j0 + s * (t1 - t0)
        if abs(j1) - s_max * (t_end - t1) < 0.0:
            return -1.0, -1  # h < 0 at the end of this piece: the root was in a later piece (not possible)
        if abs(j0) - s_max * (t_end - t0) > 0.0:
            continue  # h > 0 on the whole piece: the root is earlier
        # root of |j0 + s (t − t0)| = s_max (t_end − t) on [t0, t1]; the jerk keeps its sign on the
        # piece up to the root (h < 0 where j crosses 0 before t_end), so try both signs
        best = -1.0
        for sg in (1.0, -1.0):
            den = sg * s + s_max
            if den == 0.0:
                continue
            t = (s_max * t_end - sg * (j0 - s * t0)) / den
            if t0 - 1e-15 <= t <= t1 + 1e-15 and sg * (j0 + s * (t - t0)) >= 0.0:
                best = max(best, min(max(t, t0), t1))
        if best < 0.0:
            # h ≡ 0 on the piece (the original already ramps at full snap): start at the piece start
            best = t0
        return best, k
    return -1.0, -1


@njit(cache=True)
def _piece_at(tk, t):
    """Index of the non-empty piece holding time t (the last one if t is beyond the end)."""
    last = 0
    for k in range(NPIECE):
        if tk[k + 1] > tk[k]:
            last = k
            if t <= tk[k + 1]:
                return k
    return last


@njit(cache=True)
def _ramp_profile(tk, st, snap, durs, t_end, tb, kb, s_max, sigma, out_dur, out_snap):
    """The profile up to tb (in piece kb), then bang-bang snap bringing the jerk to zero at t_end.

    With d = t_end − tb and jb = j(tb): snap σ·s_max for u = d/2 − jb/(2σ·s_max), then −σ·s_max for
    d − u (σ = −sign(jb) with d = |jb|/s_max: a single ramp to zero). Returns False when u ∉ [0, d]
    or there is no room for the pieces.
    """
    _, _, _, jb, _ = _eval1(tk, st, snap, tb)
    d = t_end - tb
    u = 0.5 * d - jb / (2.0 * sigma * s_max)
    eps = 1e-15 * (1.0 + t_end)
    if u < -eps or u > d + eps:
        return False
    u = min(max(u, 0.0), d)
    for k in range(NPIECE):
        out_dur[k] = 0.0
        out_snap[k] = 0.0
    for k in range(kb):
        out_dur[k] = durs[k]
        out_snap[k] = snap[k]
    k = kb
    if tb > tk[kb]:
        out_dur[k] = tb - tk[kb]
        out_snap[k] = snap[kb]
        k += 1
    for dd, ss in ((u, sigma * s_max), (d - u, -sigma * s_max)):
        if dd > 0.0:
            if k >= NPIECE:
                return False
            out_dur[k] = dd
            out_snap[k] = ss
            k += 1
    return True


@njit(cache=True)
def truncate_zero_jerk(tks, sts, snaps, durs, lims, x0s, t_end, out_dur, out_snap, out_tk, out_st, mode):
    """Every axis on [0, t_end] ending at zero jerk, into out_* (same shapes as the inputs).

    An axis whose jerk at t_end is already 0 (≤ 1e-12·j_max) is the exact restriction (mode 0). Any
    other follows its profile up to the time t_b of :func:`_ramp_start` and then ramps its jerk to
    zero at full snap, reaching it exactly at t_end (mode 1). Its acceleration stays between a(t_b)
    and the original's (the original's jerk can move towards zero no faster than the ramp's), so
    |a| ≤ a_max; the velocity is checked exactly. Where that ramp breaks the velocity bound (an axis
    reaching v_max at the end of a pulse: the ramp stops the jerk before the original would and
    overshoots), the profile leaves the original earlier, at t_b − c·(t_end − t_b) for c = 1/4, 1/2,
    … 16, with two full-snap phases of either sign order (:func:`_ramp_profile`): the first
    position in that order within the bounds is taken (mode 1 too). If none is within the bounds the axis keeps its exact restriction and its end jerk
    (mode 2; 2 of 1600 random cut axes, all next to v_max).
    """
    n = tks.shape[0]
    tol = 1e-10
    for i in range(n):
        out_dur[i, :] = durs[i]
        out_snap[i, :] = snaps[i]
        mode[i] = 0
        _, _, _, j, _ = _eval1(tks[i], sts[i], snaps[i], t_end)
        s_max = lims[i, 3]
        if abs(j) > 1e-12 * lims[i, 2]:
            mode[i] = 2
            tb, kb = _ramp_start(tks[i], sts[i], snaps[i], t_end, s_max)
            if kb >= 0:
                for m in range(2 * _N_TRUNC):
                    c = m // 2
                    t = tb if c == 0 else tb - 0.25 * 2.0 ** (c - 1) * (t_end - tb)
                    if t < 0.0:
                        break
                    sigma = 1.0 if m % 2 == 0 else -1.0
                    if c == 0:
                        sigma = 1.0 if j < 0.0 else -1.0  # the single full-snap ramp (tried once)
                        if m % 2 == 1:
                            continue
                    k = kb if c == 0 else _piece_at(tks[i], t)
                    if not _ramp_profile(tks[i], sts[i], snaps[i], durs[i], t_end, t, k, s_max, sigma, out_dur[i], out_snap[i]):
                        continue
                    vm, am, jm = _extrema(0.0, sts[i, 0, 1], sts[i, 0, 2], out_dur[i], out_snap[i], NPIECE)
                    if vm <= lims[i, 0] * (1.0 + tol) and am <= lims[i, 1] * (1.0 + tol) and jm <= lims[i, 2] * (1.0 + tol):
                        mode[i] = 1
                        break
            if mode[i] == 2:
                out_dur[i, :] = durs[i]
                out_snap[i, :] = snaps[i]
        _knots_into(x0s[i], sts[i, 0, 1], sts[i, 0, 2], out_dur[i], out_snap[i], out_tk[i], out_st[i])


@njit(cache=True)
def truncated_zero_jerk(tks, sts, snaps, durs, lims, t_end):
    """:func:`truncate_zero_jerk` into new arrays: returns (durs, snaps, tks, sts, mode, ends)."""
    n = tks.shape[0]
    out_dur = np.empty((n, NPIECE))
    out_snap = np.empty((n, NPIECE))
    out_tk = np.empty((n, NPIECE + 1))
    out_st = np.empty((n, NPIECE + 1, 4))
    mode = np.empty(n, np.int64)
    x0s = np.empty(n)
    for i in range(n):
        x0s[i] = sts[i, 0, 0]
    truncate_zero_jerk(tks, sts, snaps, durs, lims, x0s, t_end, out_dur, out_snap, out_tk, out_st, mode)
    ends = np.empty(n)
    for i in range(n):
        ends[i] = out_tk[i, NPIECE]
    return out_dur, out_snap, out_tk, out_st, mode, ends
