"""Truncation with zero jerk at the new end (thesis §4.1.5.1)."""

from __future__ import annotations

import numpy as np
from numba import njit

from flightsamp.steering._kinospline.common import NPIECE, _copy_into, _extrema
from flightsamp.steering._kinospline.evaluate import _eval1, _knots_into

_N_TRUNC = 8  # leave points tried by truncate_zero_jerk: t_b, then t_b − c·(T − t_b), c = 1/4 … 16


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
        _copy_into(out_dur[i], durs[i])
        _copy_into(out_snap[i], snaps[i])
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
                _copy_into(out_dur[i], durs[i])
                _copy_into(out_snap[i], snaps[i])
        _knots_into(x0s[i], sts[i, 0, 1], sts[i, 0, 2], out_dur[i], out_snap[i], out_tk[i], out_st[i])


def truncated_zero_jerk(tks, sts, snaps, durs, lims, t_end):
    """:func:`truncate_zero_jerk` into new arrays: returns (durs, snaps, tks, sts, mode, ends).

    A Python function (allocations and copies only): a kernel calling :func:`truncate_zero_jerk` would link and
    re-optimise it once more.
    """
    n = tks.shape[0]
    out_dur = np.empty((n, NPIECE))
    out_snap = np.empty((n, NPIECE))
    out_tk = np.empty((n, NPIECE + 1))
    out_st = np.empty((n, NPIECE + 1, 4))
    mode = np.empty(n, np.int64)
    x0s = sts[:, 0, 0].copy()
    truncate_zero_jerk(tks, sts, snaps, durs, lims, x0s, float(t_end), out_dur, out_snap, out_tk, out_st, mode)
    ends = out_tk[:, NPIECE].copy()
    return out_dur, out_snap, out_tk, out_st, mode, ends
