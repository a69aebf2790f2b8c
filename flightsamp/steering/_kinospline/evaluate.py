"""Knots and evaluation of axis profiles, and the fast paths of kinospline.py (steer / sample in one call)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flightsamp.steering._kinospline.common import NPIECE, OK, _prop
from flightsamp.steering._kinospline.sync import steer_axes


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
        for m in range(ts.shape[0]):
            for c in range(5):
                out[m, i, c] = row[m, c]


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


def steer_knots(start, goal, lim, dur, snap, t_axis, tks, sts):
    """:func:`steer_axes`, then the knots of every axis into tks (n, NPIECE+1), sts (n, NPIECE+1, 4)
    (:func:`knots_axes`).

    Returns (T, status, failing axis, number of axes whose optimal duration t_axis holds). A Python function over
    two kernels: a kernel calling :func:`steer_axes` would link and re-optimise the whole solver once more.
    """
    t, st, axis = steer_axes(start, goal, lim, dur, snap, t_axis)
    n_solved = 0
    if st == OK:
        n_solved = knots_axes(start, dur, snap, t_axis, tks, sts)
    return t, st, axis, n_solved


@njit(cache=True)
def knots_axes(start, dur, snap, t_axis, tks, sts):
    """The knots of every axis (start (n, 3) rows x, v, a; profiles dur, snap (n, NPIECE)) into tks (n, NPIECE+1),
    sts (n, NPIECE+1, 4); returns the number of axes with t_axis ≥ 0."""
    n_solved = 0
    for i in range(start.shape[0]):
        _knots_into(start[i, 0], start[i, 1], start[i, 2], dur[i], snap[i], tks[i], sts[i])
        if t_axis[i] >= 0.0:
            n_solved += 1
    return n_solved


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
def sample_desired(tks, sts, snaps, t_end, dt, n, pos_axes, yaw_axis, lay, buf):
    """Desired states on t = m·dt, m = 0 … n−1 (clamped to [0, t_end]), into the flat buffer buf, length n·(size + 8).

    lay = (size, pos, vel, acc, yaw, yaw_rate) offsets (int64 array); pos_axes (int64) the axes of x, y, z (up to
    three), yaw_axis the axis of ψ (< 0: none; it must be < the number of axes). buf holds, one after the other,
    q (n, size), jerk (n, 3), snap (n, 3), yaw_acc (n,) and time (n,), each C-contiguous; what no axis fills is 0.
    Axis c of pos_axes gives (x, v, a) to q's pos/vel/acc column c, its jerk and snap to column c of jerk and snap;
    the yaw axis gives (ψ, ψ', ψ'') to yaw, yaw_rate and yaw_acc. One kernel over every axis, calling only
    :func:`~.common._prop`; element loops, no slice assignment (whose shape check compiles numba's error
    formatting).
    """
    size = lay[0]
    nq = n * size
    for m in range(buf.shape[0]):
        buf[m] = 0.0
    n_pos = pos_axes.shape[0]
    for c in range(n_pos + 1):
        if c < n_pos:
            i = pos_axes[c]
        elif yaw_axis >= 0:
            i = yaw_axis
        else:
            break
        tk = tks[i]
        st = sts[i]
        snap = snaps[i]
        te = min(t_end, tk[NPIECE])
        kk = 0
        for m in range(n):
            # the times increase, so the piece index only moves forward
            t = min(max(dt * m, 0.0), te)
            while kk < NPIECE and not (tk[kk + 1] > tk[kk] and t <= tk[kk + 1]):
                kk += 1
            if kk < NPIECE:
                s = snap[kk]
                x, v, a, j = _prop(st[kk, 0], st[kk, 1], st[kk, 2], st[kk, 3], s, t - tk[kk])
            else:
                s = 0.0
                x, v, a, j = _prop(st[NPIECE, 0], st[NPIECE, 1], st[NPIECE, 2], st[NPIECE, 3], 0.0, t - tk[NPIECE])
            if c < n_pos:
                q = m * size
                buf[q + lay[1] + c] = x
                buf[q + lay[2] + c] = v
                buf[q + lay[3] + c] = a
                buf[nq + 3 * m + c] = j
                buf[nq + 3 * n + 3 * m + c] = s
            else:
                q = m * size
                buf[q + lay[4]] = x
                buf[q + lay[5]] = v
                buf[nq + 6 * n + m] = a
    for m in range(n):
        buf[nq + 7 * n + m] = dt * m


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
