"""Building blocks shared by the kinospline families: pieces, jerk pulses, velocity changes, bounds, Illinois.

See :mod:`flightsamp.steering._kinospline` for the profile model and the jerk pulse JP(a → b)."""

from __future__ import annotations

import math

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
    """Write JP(a → b) into pieces k, k+1, k+2.

    Callers pass piece indices and flags as typed values (``np.int64(8)``, ``np.bool_(True)``), not literals: numba
    compiles a separate specialisation of a callee for every literal argument, which costs first-run compile time."""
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
def _copy_into(dst, src):
    """dst[k] = src[k] for every k of dst (1-D arrays of the same length): an element loop, not ``dst[:] = src``,
    whose shape check compiles numba's error-message formatting (its unicode and repr functions) at the first run."""
    for k in range(dst.shape[0]):
        dst[k] = src[k]


@njit(cache=True)
def _keep(v0, a0, lim, dur, snap, best_dur, best_snap, t_best):
    """t_best, replaced by the duration of dur/snap (copied into best_*) when shorter and within the bounds."""
    t = _total(dur)
    if t < t_best and _within(v0, a0, dur, snap, lim):
        _copy_into(best_dur, dur)
        _copy_into(best_snap, snap)
        return t
    return t_best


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
