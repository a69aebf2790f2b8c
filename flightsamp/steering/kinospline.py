"""Kinosplines: time-optimal snap-limited trajectories, axis by axis, synchronised (thesis §3.2.2.2).

Each axis of γ = [x, y, z, ψ] is a chain of four integrators driven by a bang-bang snap, from
(x0, v0, a0, jerk 0) to (x1, v1, a1, jerk 0) under |v| ≤ v_max, |a| ≤ a_max, |j| ≤ j_max,
|s| ≤ s_max. The axis profile is the fastest valid member of three families of jerk pulses
(see :mod:`flightsamp.steering._kinospline`): three pulses with the middle one crossing
a = 0 at nonzero jerk (the bang-bang structure of a fourth-order chain, with acceleration and
jerk plateaus where bounds bind), a cruise at ±v_max, and, as a fallback, the nested structure of
the thesis's Fig. 3.6 (velocity change, cruise at any velocity, velocity change). All axes are
then given one duration T exactly: a faster axis either cruises at a lower velocity (the thesis's
own way) or, when T is too close to its optimum for that, takes the time-optimal profile under a
reduced snap bound that lasts T. T is the slowest axis's optimum unless an axis cannot last it (an
axis moving at both ends may be blocked: one moving at 2 m/s that must come back to the same state
lasts 0 s or at least the duration of a loop), and then the smallest duration above it that every
axis can last, from each axis's set of feasible durations (its optimum, the intervals its cruise
family covers, the durations its reduced-snap optimum takes).

Entry points
------------
``solve_axis(start, goal, limits)`` → :class:`AxisProfile` (one axis); ``steer(start, goal, limits)``
→ :class:`Kinospline` (several axes, synchronised); ``distance(start, goal, limits)`` — the
quasi-metric of §4.1.5.2 (the largest per-axis optimal duration); :class:`KinosplineSteering` —
the :class:`~flightsamp.steering.base.Steering` used by the planners (yaw wrapping, 1 s truncation).

>>> import numpy as np
>>> p = solve_axis([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [5.0, 1.5, 15.0, 30.0])
>>> round(p.duration, 4)
2.0904
>>> x, v, a, j = p.evaluate(p.duration)
>>> bool(abs(x - 1.0) < 1e-9 and abs(v) < 1e-9)
True
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from flightsamp.layout import QUADROTOR_DESIRED
from flightsamp.steering import _kinospline as _k
from flightsamp.steering.base import LocalTrajectory, Steering, _desired_unchecked
from flightsamp.trajectory import DesiredTrajectory

logger = logging.getLogger(__name__)

#: Default bounds [v_max, a_max, j_max, s_max] of the x, y, z axes (m/s, m/s², m/s³, m/s⁴), thesis §4.1.5.2.
POSITION_LIMITS = np.array([5.0, 1.5, 15.0, 30.0])
#: Default bounds of the yaw axis (rad/s, rad/s², rad/s³, rad/s⁴), from the thesis's code.
YAW_LIMITS = np.array([0.5, 0.25, 8.0, 16.0])
#: Default limits of the four axes (x, y, z, ψ), shape (4, 4).
DEFAULT_LIMITS = np.vstack([POSITION_LIMITS, POSITION_LIMITS, POSITION_LIMITS, YAW_LIMITS])
#: Maximum local duration of a kinospline in the planners, s (§4.1.5.1).
MAX_LOCAL_DURATION_S = 1.0

_LAY = QUADROTOR_DESIRED
_LAY_ARGS = np.array([_LAY.size, _LAY["pos"].start, _LAY["vel"].start, _LAY["acc"].start, _LAY["yaw"].start, _LAY["yaw_rate"].start], dtype=np.int64)
_POS_AXES = {n: np.array([i for i in range(n) if i != (3 if n >= 4 else -1)][:3], dtype=np.int64) for n in range(1, 9)}

_MESSAGES = {
    _k.INFEASIBLE_START: "start state infeasible",
    _k.INFEASIBLE_GOAL: "goal state infeasible",
    _k.NO_SOLUTION: "no profile found",
    _k.BAD_LIMITS: "limits must be positive",
}


def _fast_states(x, n: int) -> bool:
    """Whether x is already a float64 C-contiguous (n, 3) array (finiteness is checked by the kernel)."""
    return type(x) is np.ndarray and x.dtype == np.float64 and x.shape == (n, 3) and x.flags.c_contiguous


def _as_states(x, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must have shape (axes, 3) with rows (x, v, a), got {np.shape(x)}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    return np.ascontiguousarray(a)


def _as_limits(limits, n: int) -> np.ndarray:
    lim = np.asarray(limits, dtype=np.float64)
    if lim.ndim == 1:
        lim = np.broadcast_to(lim, (n, lim.shape[0]))
    if lim.shape != (n, 4):
        raise ValueError(f"limits must have shape (4,) or ({n}, 4) with columns (v, a, j, s), got {np.shape(limits)}")
    if not (np.all(np.isfinite(lim)) and np.all(lim > 0)):
        raise ValueError(f"limits must be positive and finite, got {lim.tolist()}")
    return np.ascontiguousarray(lim)


def _explain(status: int, axis: int, start: np.ndarray, goal: np.ndarray, lim: np.ndarray) -> str:
    v_max, a_max, j_max, s_max = lim[axis]
    msg = _MESSAGES.get(status, f"status {status}")
    if status == _k.INFEASIBLE_START:
        state = start[axis]
        why = "its velocity overshoots v_max before its acceleration can be brought to zero"
    elif status == _k.INFEASIBLE_GOAL:
        state = goal[axis]
        why = "it cannot be reached from zero acceleration without exceeding v_max"
    else:
        state = goal[axis]
        why = "internal solver failure"
    if abs(state[1]) > v_max or abs(state[2]) > a_max:
        why = f"|v| ≤ {v_max} and |a| ≤ {a_max} are required"
    return f"kinospline axis {axis}: {msg} (x, v, a) = {state.tolist()} under (v, a, j, s) ≤ {lim[axis].tolist()}: {why}"


@dataclass(frozen=True, eq=False)
class AxisProfile:
    """Bang-bang snap profile of one axis.

    Attributes
    ----------
    start : ndarray, shape (3,)
        (x0, v0, a0); the jerk starts at 0.
    durations : ndarray, shape (NPIECE,)
        Piece durations, s (zero-length pieces are padding).
    snaps : ndarray, shape (NPIECE,)
        Constant snap of each piece, unit/s⁴ (one of −s_max, 0, s_max).
    duration : float
        Length of the profile, s.
    """

    start: np.ndarray
    durations: np.ndarray
    snaps: np.ndarray
    duration: float

    def __post_init__(self) -> None:
        tk, st = _k.knots(float(self.start[0]), float(self.start[1]), float(self.start[2]), self.durations, self.snaps)
        object.__setattr__(self, "_tk", tk)
        object.__setattr__(self, "_st", st)

    @classmethod
    def _fast(cls, start: np.ndarray, durations: np.ndarray, snaps: np.ndarray, tk: np.ndarray, st: np.ndarray) -> AxisProfile:
        """Profile from already computed knots (no validation, no recomputation)."""
        p = object.__new__(cls)
        object.__setattr__(p, "start", start)
        object.__setattr__(p, "durations", durations)
        object.__setattr__(p, "snaps", snaps)
        object.__setattr__(p, "duration", float(durations.sum()))
        object.__setattr__(p, "_tk", tk)
        object.__setattr__(p, "_st", st)
        return p

    @property
    def switch_times(self) -> np.ndarray:
        """Start times of the pieces and the end time, s, shape (NPIECE + 1,)."""
        return self._tk.copy()

    def state(self, t) -> np.ndarray:
        """(x, v, a, j, s) at time(s) t clamped to [0, duration]; shape (5,) or (len(t), 5)."""
        ts = np.atleast_1d(np.asarray(t, dtype=np.float64))
        out = np.empty((ts.shape[0], 5))
        _k.evaluate(self._tk, self._st, self.snaps, self._tk[-1], ts, out)
        return out[0] if np.ndim(t) == 0 else out

    def evaluate(self, t):
        """(x, v, a, j) at time(s) t, exact (piecewise quartic); floats or arrays like t."""
        s = self.state(t)
        if s.ndim == 1:
            return float(s[0]), float(s[1]), float(s[2]), float(s[3])
        return s[:, 0], s[:, 1], s[:, 2], s[:, 3]


def solve_axis(start, goal, limits) -> AxisProfile:
    """Time-optimal snap-limited profile of one axis.

    Parameters
    ----------
    start, goal : array_like, shape (3,)
        (x, v, a) at both ends (the jerk is zero at both ends), SI units of the axis.
    limits : array_like, shape (4,)
        (v_max, a_max, j_max, s_max), > 0.

    Returns
    -------
    AxisProfile

    Raises
    ------
    ValueError
        If a boundary state is infeasible: |v| > v_max, |a| > a_max, or a velocity that must overshoot
        v_max before the acceleration can reach (or leave) zero.
    """
    s = _as_states(start, "start")
    g = _as_states(goal, "goal")
    if s.shape[0] != 1 or g.shape[0] != 1:
        raise ValueError("solve_axis takes one axis; use steer() for several")
    lim = _as_limits(limits, 1)
    dur = np.zeros(_k.NPIECE)
    snap = np.zeros(_k.NPIECE)
    t, st = _k.solve_opt(s[0, 1], s[0, 2], g[0, 0] - s[0, 0], g[0, 1], g[0, 2], lim[0], dur, snap)
    if st != _k.OK:
        raise ValueError(_explain(st, 0, s, g, lim))
    return AxisProfile(s[0].copy(), dur, snap, float(dur.sum()))


@dataclass(frozen=True, eq=False)
class Kinospline(LocalTrajectory):
    """Synchronised multi-axis kinospline on [0, duration].

    Attributes
    ----------
    axes : tuple of AxisProfile
        One profile per axis, all lasting ``duration`` (to 1e-13 relative).
    duration : float
        Common duration T, s; possibly shorter than the profiles after :meth:`truncated`.
    optimal_durations : ndarray, shape (axes,)
        Each axis's own time-optimal duration, s (``duration`` ≥ their maximum before truncation).
    goal : ndarray, shape (axes, 3)
        The (x, v, a) the profiles reach at their end.
    limits : ndarray, shape (axes, 4) or None
        The (v, a, j, s) bounds the kinospline was steered under (None: not known; needed by
        :meth:`truncated` with ``zero_jerk=True``).
    """

    axes: tuple[AxisProfile, ...]
    duration: float
    optimal_durations: np.ndarray
    goal: np.ndarray
    limits: np.ndarray | None = None

    @property
    def n_axes(self) -> int:
        return self._tks.shape[0]

    @property
    def start(self) -> np.ndarray:
        """(x, v, a) of every axis at t = 0, shape (axes, 3)."""
        return self._sts[:, 0, :3].copy()

    def __post_init__(self) -> None:
        object.__setattr__(self, "_tks", np.stack([a._tk for a in self.axes]))
        object.__setattr__(self, "_sts", np.stack([a._st for a in self.axes]))
        object.__setattr__(self, "_snaps", np.stack([a.snaps for a in self.axes]))
        object.__setattr__(self, "_durs", np.stack([a.durations for a in self.axes]))
        object.__setattr__(self, "_ends", np.array([a._tk[-1] for a in self.axes]))

    @classmethod
    def _fast(cls, durs, snaps, tks, sts, duration: float, t_axis, goal, limits, all_solved: bool = True) -> Kinospline:
        """Kinospline from the arrays of :func:`_kinospline.steer_knots`.

        ``axes`` is built on first use, and so is ``optimal_durations`` where t_axis is −1 (the axes the
        synchronisation fitted to the common duration without solving them).
        """
        k = object.__new__(cls)
        d = k.__dict__
        d["duration"] = duration
        if all_solved:
            d["optimal_durations"] = t_axis
        else:
            d["_t_axis"] = t_axis
            d["_goal0"] = goal
        d["limits"] = limits
        d["goal"] = goal
        d["_tks"] = tks
        d["_sts"] = sts
        d["_snaps"] = snaps
        d["_durs"] = durs
        d["_ends"] = tks[:, -1].copy()
        return k

    def __getattr__(self, name: str):
        # only reached for attributes not set: ``axes`` and ``optimal_durations`` of a kinospline built by _fast
        d = self.__dict__
        if name == "axes" and "_tks" in d:
            axes = tuple(
                AxisProfile._fast(d["_sts"][i, 0, :3].copy(), d["_durs"][i], d["_snaps"][i], d["_tks"][i], d["_sts"][i])
                for i in range(d["_tks"].shape[0])
            )
            d["axes"] = axes
            return axes
        if name == "goal" and "_tks" in d:
            goal = _k.end_states(d["_tks"], d["_sts"], d["_snaps"], d["duration"])
            d["goal"] = goal
            return goal
        if name == "optimal_durations" and "_t_axis" in d:
            # the synchronisation solves only the axes it needs: the others are solved here, on first use
            t_axis = d["_t_axis"].copy()
            s, g, lim = d["_sts"][:, 0, :3], d["_goal0"], d["limits"]  # the goal steered to, not a cut's end
            dur = np.zeros(_k.NPIECE)
            snap = np.zeros(_k.NPIECE)
            for i in np.flatnonzero(t_axis < 0.0):
                t_axis[i], _ = _k.solve_opt(s[i, 1], s[i, 2], g[i, 0] - s[i, 0], g[i, 1], g[i, 2], lim[i], dur, snap)
            d["optimal_durations"] = t_axis
            return t_axis
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def state(self, t) -> np.ndarray:
        """(x, v, a, j, s) of every axis at time(s) t; shape (axes, 5) or (len(t), axes, 5)."""
        ts = np.clip(np.atleast_1d(np.asarray(t, dtype=np.float64)), 0.0, self.duration)
        out = np.empty((ts.shape[0], self.n_axes, 5))
        _k.evaluate_axes(self._tks, self._sts, self._snaps, self._ends, ts, out)
        return out[0] if np.ndim(t) == 0 else out

    def evaluate(self, t) -> np.ndarray:
        """(x, v, a, j) of every axis at time(s) t; shape (axes, 4) or (len(t), axes, 4)."""
        return self.state(t)[..., :4]

    @property
    def end_state(self) -> np.ndarray:
        """(x, v, a) of every axis at ``duration``, shape (axes, 3) (jerk may be ≠ 0 after truncation)."""
        return _k.end_states(self._tks, self._sts, self._snaps, self.duration)

    def truncated(self, max_duration: float = MAX_LOCAL_DURATION_S, *, zero_jerk: bool = False) -> Kinospline:
        """The kinospline cut at T' = min(duration, max_duration) (§4.1.5.1).

        ``zero_jerk=False`` (default): the same kinospline on [0, T'], exactly; its end state is the
        state at T', whose jerk is generally not zero. A kinospline steered on from there starts at
        zero jerk, so a chain of such segments is continuous up to the acceleration only.

        ``zero_jerk=True`` (tree extension): the result still lasts exactly T' and starts like the
        original, but every axis whose jerk at T' is not zero follows the original only up to the
        time t_b ≤ T' from which a full-snap ramp brings the jerk to zero exactly at T', and then takes
        that ramp (:func:`_kinospline.truncate_zero_jerk`). The end state (``end_state``) then
        differs slightly from the original's state at T' but has zero jerk, so the next kinospline
        steered from it continues the path continuously up to the jerk. The bounds hold (the
        acceleration of the ramp lies between a(t_b) and the original's; the velocity is checked, and
        an axis whose ramp would break it keeps the exact cut). Re-steering to the state reached at
        T' with zero jerk was the alternative: on random truncations at 1 s it is reachable within
        1 s on almost no axis whose jerk is nonzero there (the state lies inside a jerk pulse). Needs
        ``limits`` (set by :func:`steer`).
        """
        if not max_duration > 0:
            raise ValueError(f"max_duration must be > 0, got {max_duration}")
        if max_duration >= self.duration:
            return self
        t_end = float(max_duration)
        k = object.__new__(Kinospline)
        d = k.__dict__
        d.update(self.__dict__)
        d["duration"] = t_end
        if zero_jerk:
            lim = self.limits
            if lim is None:
                raise ValueError("truncated(zero_jerk=True) needs the kinospline's limits (steer() sets them)")
            durs, snaps, tks, sts, mode, ends = _k.truncated_zero_jerk(self._tks, self._sts, self._snaps, self._durs, lim, t_end)
            d["_durs"], d["_snaps"], d["_tks"], d["_sts"], d["_ends"] = durs, snaps, tks, sts, ends
            d.pop("axes", None)
            d["_truncation_modes"] = mode  # per axis: 0 exact (jerk already 0), 1 ramp, 2 exact (ramp left a bound)
        d.pop("goal", None)  # the state at t_end: computed on first use (__getattr__)
        return k

    def sample(self, dt: float = 0.05, yaw_axis: int | None = None) -> DesiredTrajectory:
        """Desired states q_d on t = k·dt, k = 0 … ⌊duration/dt⌋ (thesis §3.2.2.2).

        Axes 0–2 (as many as there are, up to three) fill pos/vel/acc of
        :data:`~flightsamp.layout.QUADROTOR_DESIRED`; ``yaw_axis`` (default: axis 3 when there are four
        axes; a negative index: none) gives yaw and yaw_rate; an index ≥ the number of axes is a ValueError.
        Extras: ``"jerk"``, ``"snap"`` (N, 3), ``"yaw_acc"`` (N,), ``"time"``.
        """
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be positive, got {dt}")
        n = math.floor(self.duration / dt + 1e-9) + 1
        na = self.n_axes
        if yaw_axis is None:
            yaw_axis = 3 if na >= 4 else -1
            pos_axes = _POS_AXES.get(na)
        else:
            if yaw_axis >= na:
                raise ValueError(f"yaw_axis must be below the number of axes ({na}), got {yaw_axis}")
            pos_axes = None
        if pos_axes is None:
            pos_axes = np.array([i for i in range(na) if i != yaw_axis][:3], dtype=np.int64)
        size = _LAY.size
        nq = n * size
        buf = np.empty(nq + 8 * n)
        _k.sample_desired(self._tks, self._sts, self._snaps, float(self.duration), float(dt), n, pos_axes, int(yaw_axis), _LAY_ARGS, buf)
        q = buf[:nq].reshape(n, size)
        jerk = buf[nq : nq + 3 * n].reshape(n, 3)
        snap = buf[nq + 3 * n : nq + 6 * n].reshape(n, 3)
        yaw_acc = buf[nq + 6 * n : nq + 7 * n]
        ts = buf[nq + 7 * n :]
        extras = {"jerk": jerk, "snap": snap, "time": ts}
        if yaw_axis >= 0:
            extras["yaw_acc"] = yaw_acc
        return _desired_unchecked(q, float(dt), _LAY, 0.0, extras)


def steer(start, goal, limits=DEFAULT_LIMITS) -> Kinospline:
    """Synchronised time-optimal kinospline between two multi-axis states.

    Parameters
    ----------
    start, goal : array_like, shape (axes, 3)
        (x, v, a) per axis at both ends; the jerk is zero at both ends.
    limits : array_like, shape (axes, 4) or (4,)
        (v_max, a_max, j_max, s_max) per axis, > 0 (default: :data:`DEFAULT_LIMITS`, four axes).

    Returns
    -------
    Kinospline
        All axes last the same ``duration`` = the slowest axis's optimal duration, unless an axis
        cannot last exactly that long (a blocked interval), in which case the smallest longer duration
        that every axis can last (the smallest common point of the axes' feasible-duration sets,
        :func:`_kinospline.steer_axes`).

    Raises
    ------
    ValueError
        On infeasible boundary states (see :func:`solve_axis`) or mismatched shapes.
    """
    _k.announce_compile_once()  # says, the first time, that the kernels compile when numba has not cached them
    n = start.shape[0] if type(start) is np.ndarray and start.ndim == 2 else -1
    if (
        n > 0
        and _fast_states(start, n)
        and _fast_states(goal, n)
        and type(limits) is np.ndarray
        and limits.dtype == np.float64
        and limits.shape == (n, 4)
        and limits.flags.c_contiguous
        and _k.all_finite_positive(start, goal, limits)
    ):
        s, g, lim = start, goal, limits
    else:
        s = _as_states(start, "start")
        g = _as_states(goal, "goal")
        if s.shape != g.shape:
            raise ValueError(f"start and goal must have the same shape, got {s.shape} and {g.shape}")
        n = s.shape[0]
        lim = _as_limits(limits, n)
    dur = np.zeros((n, _k.NPIECE))
    snap = np.zeros((n, _k.NPIECE))
    t_axis = np.zeros(n)
    tks = np.empty((n, _k.NPIECE + 1))
    sts = np.empty((n, _k.NPIECE + 1, 4))
    t, st, axis, n_solved = _k.steer_knots(s, g, lim, dur, snap, t_axis, tks, sts)
    if st != _k.OK:
        if axis < 0:
            raise ValueError(f"kinospline: axes could not be synchronised from {s.tolist()} to {g.tolist()} under {lim.tolist()}")
        raise ValueError(_explain(st, axis, s, g, lim))
    return Kinospline._fast(dur, snap, tks, sts, t, t_axis, g.copy(), lim.copy(), n_solved == n)


def distance(start, goal, limits=DEFAULT_LIMITS) -> float:
    """Quasi-metric of §4.1.5.2: max over axes of the axis's time-optimal duration, s.

    It is the duration of :func:`steer` except where a blocked interval forces a longer one, so it is
    a lower bound of the true cost-to-go in time; it is zero iff start = goal and is not symmetric.
    """
    s = _as_states(start, "start")
    g = _as_states(goal, "goal")
    lim = _as_limits(limits, s.shape[0])
    dur = np.zeros(_k.NPIECE)
    snap = np.zeros(_k.NPIECE)
    out = 0.0
    for i in range(s.shape[0]):
        t, st = _k.solve_opt(s[i, 1], s[i, 2], g[i, 0] - s[i, 0], g[i, 1], g[i, 2], lim[i], dur, snap)
        if st != _k.OK:
            raise ValueError(_explain(st, i, s, g, lim))
        out = max(out, t)
    return out


def wrap_angle(a):
    """Angle(s) wrapped to [−π, π), rad."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


class KinosplineSteering(Steering):
    """Kinospline steering of a quadrotor (x, y, z, ψ) for the planners (§3.2.2.2, §4.1.5.2).

    Parameters
    ----------
    limits : array_like, shape (4, 4) or (4,)
        Per-axis (v, a, j, s) bounds; default :data:`DEFAULT_LIMITS`.
    max_duration : float or None
        Local trajectories are truncated to this duration, s (default 1 s; None: no truncation), with
        zero jerk at the new end (:meth:`Kinospline.truncated` with ``zero_jerk=True``).
    yaw_axis : int or None
        Axis whose goal angle is moved by a multiple of 2π to the one closest to the start (None: no axis).
    planar : bool
        2-D missions: the z axis (index 2) keeps the start's altitude, zero velocity and acceleration.

    States are arrays of shape (axes, 3) with rows (x, v, a).
    """

    def __init__(self, limits=DEFAULT_LIMITS, max_duration: float | None = MAX_LOCAL_DURATION_S, yaw_axis: int | None = 3, planar: bool = False):
        self.limits = np.array(limits, dtype=float)
        self.max_duration = max_duration
        self.yaw_axis = yaw_axis
        self.planar = planar
        _k.announce_compile_once()

    def steering_goal(self, start, goal) -> np.ndarray:
        """``goal`` with the yaw axis's angle moved by 2π k next to the start's and, when planar, the start's altitude."""
        g = np.array(goal, dtype=float, copy=True)
        if self.yaw_axis is not None and self.yaw_axis < g.shape[0]:
            y = self.yaw_axis
            g[y, 0] = start[y, 0] + wrap_angle(g[y, 0] - start[y, 0])
        if self.planar:
            g[2] = [start[2, 0], 0.0, 0.0]
        return g

    def steer(self, start, goal) -> Kinospline:
        s = _as_states(start, "start")
        traj = steer(s, self.steering_goal(s, goal), self.limits)
        return traj if self.max_duration is None else traj.truncated(self.max_duration, zero_jerk=True)

    def distance(self, start, goal) -> float:
        s = _as_states(start, "start")
        return distance(s, self.steering_goal(s, goal), self.limits)

    # ------------------------------------------------------------------ planner edges
    @property
    def max_local_duration_s(self) -> float:
        return self.max_duration

    @property
    def segment_limits(self) -> np.ndarray:
        """The (axes, 4) limits (v, a, j, s), shared by every segment."""
        return self.limits

    def _steer_full(self, start, goal) -> Kinospline:
        return steer(np.ascontiguousarray(start), goal, self.limits)

    def cut(self, trajectory: Kinospline, duration: float, *, zero_jerk: bool = True) -> tuple[Kinospline, float, tuple]:
        """``Kinospline.truncated(duration, zero_jerk=…)``, recorded as (duration s, zero_jerk). A zero-jerk cut ends
        with zero jerk like the start of the next kinospline (jerk-continuous tree)."""
        duration = float(duration)
        return trajectory.truncated(duration, zero_jerk=zero_jerk), duration, ((duration, bool(zero_jerk)),)

    def apply_cut(self, trajectory: Kinospline, cut: tuple) -> Kinospline:
        """``Kinospline.truncated(duration, zero_jerk=zero_jerk)`` of a cut (duration s, zero_jerk)."""
        t_cut, zero_jerk = cut
        return trajectory.truncated(t_cut, zero_jerk=zero_jerk)

    def _trim(self, trajectory: Kinospline, duration: float) -> Kinospline:
        """The exact cut ``Kinospline.truncated(duration)`` (what a plan segment of version 1 records)."""
        return trajectory.truncated(duration)

    def state_at(self, trajectory: Kinospline, t: float) -> np.ndarray:
        """Kinospline state (axes, 3): value, rate, acceleration at local time ``t`` s."""
        return np.ascontiguousarray(trajectory.state(t)[:, :3])

    def duration_lower_bound(self, start, goal) -> float:
        """On every axis |Δv| ≤ a_max T, |Δx| ≤ v_max T and |Δx| ≤ |v₀| T + a_max T²/2 (|a| ≤ a_max), s."""
        return float(_duration_lower_bounds(self.limits, start, goal))

    def duration_lower_bounds(self, starts, goal) -> np.ndarray:
        return _duration_lower_bounds(self.limits, np.asarray(starts, dtype=float), goal)

    def duration_lower_bounds_from(self, start, goals) -> np.ndarray:
        return _duration_lower_bounds(self.limits, start, np.asarray(goals, dtype=float))


def _duration_lower_bounds(limits: np.ndarray, starts: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """:meth:`KinosplineSteering.duration_lower_bound` from ``starts`` to ``goals``, states (…, axes, 3) broadcast
    against each other, s (…)."""
    v = limits[:, 0]
    a = limits[:, 1]
    dx = np.abs(goals[..., 0] - starts[..., 0])
    v0 = np.abs(starts[..., 1])
    t_v = np.abs(goals[..., 1] - starts[..., 1]) / a
    t_x = (np.sqrt(v0 * v0 + 2.0 * a * dx) - v0) / a
    return np.maximum(np.maximum(t_v.max(axis=-1), t_x.max(axis=-1)), (dx / v).max(axis=-1))


__all__ = [
    "AxisProfile",
    "DEFAULT_LIMITS",
    "Kinospline",
    "KinosplineSteering",
    "MAX_LOCAL_DURATION_S",
    "POSITION_LIMITS",
    "YAW_LIMITS",
    "distance",
    "solve_axis",
    "steer",
    "wrap_angle",
]
