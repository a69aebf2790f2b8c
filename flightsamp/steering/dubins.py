"""Dubins curves: shortest forward-only paths of bounded curvature (thesis §3.2.1.2, [Dub57]).

A path joins two poses (x, y, θ) by three segments — left turn L, right turn R, straight S — of
turning radius ρ; the shortest is one of the six words LSL, RSR, LSR, RSL, RLR, LRL (closed forms
of Shkel & Lumelsky 2001 in the normalised frame). The robot follows it at the constant speed
v_magn (1 m/s default); sampling gives positions every dt with finite-difference velocities and
zero desired acceleration, as the thesis does (the velocity of a Dubins curve is continuous but not
differentiable), and the heading θ in ``extras["heading"]``.

>>> p = shortest_path([0.0, 0.0, 0.0], [4.0, 0.0, 0.0], turning_radius=1.0)
>>> p.word, round(p.length, 6)
('LSL', 4.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from flightsamp.layout import DIFF_DRIVE_DESIRED
from flightsamp.steering.base import LocalTrajectory, Steering, _desired_unchecked
from flightsamp.trajectory import DesiredTrajectory

#: The six words, in the order of the kernel's index. Each letter: +1 left, 0 straight, −1 right.
WORDS = ("LSL", "RSR", "LSR", "RSL", "RLR", "LRL")
_WORD_INDEX = {w: i for i, w in enumerate(WORDS)}
_TURNS = np.array([[1, 0, 1], [-1, 0, -1], [1, 0, -1], [-1, 0, 1], [-1, 1, -1], [1, -1, 1]], dtype=np.float64)
#: Default speed along the path, m/s (§4.1.5.1).
V_MAGN = 1.0
#: Default maximum local length, m (§4.1.5.1).
MAX_LOCAL_LENGTH_M = 1.0

_TWO_PI = 2.0 * math.pi


@njit(cache=True)
def _mod2pi(a):
    r = a - _TWO_PI * math.floor(a / _TWO_PI)
    return 0.0 if r >= _TWO_PI else r


@njit(cache=True)
def word_lengths(alpha, beta, d, out):
    """Normalised segment lengths (t, p, q) of the six words; NaN rows where a word does not exist.

    alpha, beta: start and goal headings relative to the start→goal direction, rad; d: distance / ρ.
    out: (6, 3).
    """
    sa = math.sin(alpha)
    sb = math.sin(beta)
    ca = math.cos(alpha)
    cb = math.cos(beta)
    cab = math.cos(alpha - beta)
    nan = math.nan
    for i in range(6):
        out[i, 0] = nan
        out[i, 1] = nan
        out[i, 2] = nan
    # LSL
    p2 = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sa - sb)
    if p2 >= 0.0:
        th = math.atan2(cb - ca, d + sa - sb)
        out[0, 0] = _mod2pi(-alpha + th)
        out[0, 1] = math.sqrt(p2)
        out[0, 2] = _mod2pi(beta - th)
    # RSR
    p2 = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sb - sa)
    if p2 >= 0.0:
        th = math.atan2(ca - cb, d - sa + sb)
        out[1, 0] = _mod2pi(alpha - th)
        out[1, 1] = math.sqrt(p2)
        out[1, 2] = _mod2pi(-beta + th)
    # LSR
    p2 = -2.0 + d * d + 2.0 * cab + 2.0 * d * (sa + sb)
    if p2 >= 0.0:
        p = math.sqrt(p2)
        th = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, p)
        out[2, 0] = _mod2pi(-alpha + th)
        out[2, 1] = p
        out[2, 2] = _mod2pi(-beta + th)
    # RSL
    p2 = -2.0 + d * d + 2.0 * cab - 2.0 * d * (sa + sb)
    if p2 >= 0.0:
        p = math.sqrt(p2)
        th = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, p)
        out[3, 0] = _mod2pi(alpha - th)
        out[3, 1] = p
        out[3, 2] = _mod2pi(beta - th)
    # RLR
    c = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sa - sb)) / 8.0
    if abs(c) <= 1.0:
        p = _mod2pi(_TWO_PI - math.acos(c))
        t = _mod2pi(alpha - math.atan2(ca - cb, d - sa + sb) + 0.5 * p)
        out[4, 0] = t
        out[4, 1] = p
        out[4, 2] = _mod2pi(alpha - beta - t + p)
    # LRL
    c = (6.0 - d * d + 2.0 * cab - 2.0 * d * (sa - sb)) / 8.0
    if abs(c) <= 1.0:
        p = _mod2pi(_TWO_PI - math.acos(c))
        t = _mod2pi(-alpha + math.atan2(-ca + cb, d + sa - sb) + 0.5 * p)
        out[5, 0] = t
        out[5, 1] = p
        out[5, 2] = _mod2pi(beta - alpha - t + p)


@njit(cache=True)
def _shortest(x0, y0, th0, x1, y1, th1, rho, seg):
    """Index of the shortest word and its segment lengths (m) into seg (3,); -1 if none."""
    dx = x1 - x0
    dy = y1 - y0
    phi = math.atan2(dy, dx)
    d = math.hypot(dx, dy) / rho
    alpha = _mod2pi(th0 - phi)
    beta = _mod2pi(th1 - phi)
    lens = np.empty((6, 3))
    word_lengths(alpha, beta, d, lens)
    best = -1
    best_len = math.inf
    for i in range(6):
        s = lens[i, 0] + lens[i, 1] + lens[i, 2]
        if s == s and s < best_len:
            best_len = s
            best = i
    if best >= 0:
        for k in range(3):
            seg[k] = lens[best, k] * rho
    return best


@njit(cache=True)
def _poses(x0, y0, th0, rho, turns, seg, s_arr, out):
    """Poses (x, y, θ) at arc lengths s_arr (clamped to the path) into out (n, 3)."""
    total = seg[0] + seg[1] + seg[2]
    for m in range(s_arr.shape[0]):
        s = min(max(s_arr[m], 0.0), total)
        x, y, th = x0, y0, th0
        for k in range(3):
            ds = min(s, seg[k])
            if turns[k] == 0.0:
                x += ds * math.cos(th)
                y += ds * math.sin(th)
            else:
                w = turns[k] / rho
                th1 = th + w * ds
                x += (math.sin(th1) - math.sin(th)) / w
                y -= (math.cos(th1) - math.cos(th)) / w
                th = th1
            s -= ds
            if s <= 0.0:
                break
        out[m, 0] = x
        out[m, 1] = y
        out[m, 2] = th


@njit(cache=True)
def _sample(x0, y0, th0, rho, turns, seg, length, speed, dt, n, exact, out, heading, times):
    """Desired states on t = k·dt into out (n, 6): x, y, vx, vy, ax (= 0), ay (= 0); θ into heading (n,), t into times (n,).

    Velocities: second-order finite differences of the positions (one-sided at the ends), or the
    exact v_magn along the heading when ``exact``.
    """
    s_arr = np.empty(n)
    for k in range(n):
        s_arr[k] = min(speed * dt * k, length)
    poses = np.empty((n, 3))
    _poses(x0, y0, th0, rho, turns, seg, s_arr, poses)
    for k in range(n):
        out[k, 0] = poses[k, 0]
        out[k, 1] = poses[k, 1]
        out[k, 4] = 0.0
        out[k, 5] = 0.0
        heading[k] = poses[k, 2]
        times[k] = dt * k
    for c in range(2):
        if exact or n < 2:
            for k in range(n):
                out[k, 2 + c] = speed * (math.cos(poses[k, 2]) if c == 0 else math.sin(poses[k, 2]))
        elif n == 2:
            d = (poses[1, c] - poses[0, c]) / dt
            out[0, 2 + c] = d
            out[1, 2 + c] = d
        else:
            for k in range(1, n - 1):
                out[k, 2 + c] = (poses[k + 1, c] - poses[k - 1, c]) / (2.0 * dt)
            out[0, 2 + c] = (-3.0 * poses[0, c] + 4.0 * poses[1, c] - poses[2, c]) / (2.0 * dt)
            out[n - 1, 2 + c] = (3.0 * poses[n - 1, c] - 4.0 * poses[n - 2, c] + poses[n - 3, c]) / (2.0 * dt)


@dataclass(frozen=True, eq=False)
class DubinsPath(LocalTrajectory):
    """A Dubins path followed at constant speed.

    Attributes
    ----------
    start : ndarray, shape (3,)
        Start pose (x m, y m, θ rad), world ENU plane.
    turning_radius : float
        ρ, m.
    word : str
        One of :data:`WORDS`.
    segments : ndarray, shape (3,)
        Segment lengths, m.
    speed : float
        v_magn, m/s.
    max_length : float
        Path is cut at this arc length, m (after :meth:`truncated`); the full length otherwise.
    """

    start: np.ndarray
    turning_radius: float
    word: str
    segments: np.ndarray
    speed: float = V_MAGN
    max_length: float = math.inf

    def __post_init__(self) -> None:
        self.__dict__["_full"] = float(self.segments.sum())
        self.__dict__["_start3"] = (float(self.start[0]), float(self.start[1]), float(self.start[2]))

    @classmethod
    def _fast(cls, start3: tuple, turning_radius: float, word: str, segments: np.ndarray, speed: float) -> DubinsPath:
        """Path from already validated floats (no checks; what :func:`shortest_path` builds)."""
        p = object.__new__(cls)
        d = p.__dict__
        d["start"] = np.array(start3)
        d["turning_radius"] = turning_radius
        d["word"] = word
        d["segments"] = segments
        d["speed"] = speed
        d["max_length"] = math.inf
        d["_full"] = float(segments[0] + segments[1] + segments[2])
        d["_start3"] = start3
        return p

    @property
    def full_length(self) -> float:
        """Length of the uncut path, m."""
        return self._full

    @property
    def length(self) -> float:
        """Arc length of the (possibly truncated) path, m; the distance of §4.1.5.1."""
        return min(self._full, self.max_length)

    @property
    def duration(self) -> float:
        """Time to follow the path at ``speed``, s."""
        return self.length / self.speed

    def pose_at_length(self, s) -> np.ndarray:
        """(x, y, θ) at arc length(s) s, m; shape (3,) or (len(s), 3)."""
        ss = np.minimum(np.atleast_1d(np.asarray(s, dtype=np.float64)), self.length)
        out = np.empty((ss.shape[0], 3))
        turns = _TURNS[_WORD_INDEX[self.word]]
        _poses(float(self.start[0]), float(self.start[1]), float(self.start[2]), self.turning_radius, turns, self.segments, ss, out)
        return out[0] if np.ndim(s) == 0 else out

    def evaluate(self, t) -> np.ndarray:
        """Exact (x, y, θ, vx, vy) at time(s) t, s; shape (5,) or (len(t), 5)."""
        p = self.pose_at_length(self.speed * np.asarray(t, dtype=np.float64))
        v = self.speed * np.stack([np.cos(p[..., 2]), np.sin(p[..., 2])], axis=-1)
        return np.concatenate([p, v], axis=-1)

    @property
    def end_state(self) -> np.ndarray:
        """Pose (x, y, θ) at the end, θ wrapped to [−π, π)."""
        p = self.pose_at_length(self.length)
        p[2] = (p[2] + math.pi) % (2 * math.pi) - math.pi
        return p

    def truncated(self, max_length: float = MAX_LOCAL_LENGTH_M) -> DubinsPath:
        """The same path cut at arc length ``max_length``, m (the local bound of §4.1.5.1 is a length)."""
        if not max_length > 0:
            raise ValueError(f"max_length must be > 0, got {max_length}")
        if max_length >= self.length:
            return self
        p = object.__new__(DubinsPath)
        p.__dict__.update(self.__dict__)
        p.__dict__["max_length"] = float(max_length)
        return p

    def sample(self, dt: float = 0.05, velocity: str = "finite_difference") -> DesiredTrajectory:
        """Desired states on t = k·dt in :data:`~flightsamp.layout.DIFF_DRIVE_DESIRED` (§3.2.1.2).

        velocity: ``"finite_difference"`` (the thesis: second-order differences of the sampled
        positions, one-sided at the ends) or ``"exact"`` (v_magn along the heading). The desired
        acceleration is zero. Extras: ``"heading"`` (N,) rad, ``"time"`` (N,) s.
        """
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be positive, got {dt}")
        if velocity not in ("finite_difference", "exact"):
            raise ValueError(f"velocity must be 'finite_difference' or 'exact', got {velocity!r}")
        length = self.length
        n = int(math.floor(length / self.speed / dt + 1e-9)) + 1
        out = np.empty((n, 6))
        heading = np.empty(n)
        times = np.empty(n)
        x0, y0, th0 = self._start3
        _sample(
            x0, y0, th0, self.turning_radius, _TURNS[_WORD_INDEX[self.word]],
            self.segments, length, self.speed, float(dt), n, velocity == "exact", out, heading, times,
        )  # fmt: skip
        return _desired_unchecked(out, float(dt), DIFF_DRIVE_DESIRED, 0.0, {"heading": heading, "time": times})


def shortest_path(start, goal, turning_radius: float, speed: float = V_MAGN) -> DubinsPath:
    """Shortest Dubins path between two poses.

    Parameters
    ----------
    start, goal : array_like, shape (3,)
        Poses (x m, y m, θ rad).
    turning_radius : float
        ρ > 0, m.
    speed : float
        v_magn > 0, m/s (used for timing only).
    """
    if len(start) != 3 or len(goal) != 3:
        raise ValueError(f"poses must have shape (3,) as (x, y, theta), got {np.shape(start)} and {np.shape(goal)}")
    x0, y0, th0 = (float(v) for v in start)
    x1, y1, th1 = (float(v) for v in goal)
    if not (turning_radius > 0 and speed > 0):
        raise ValueError(f"turning_radius and speed must be > 0, got {turning_radius}, {speed}")
    if not math.isfinite(x0 + y0 + th0 + x1 + y1 + th1):
        raise ValueError("poses must be finite")
    seg = np.zeros(3)
    w = _shortest(x0, y0, th0, x1, y1, th1, float(turning_radius), seg)
    if w < 0:  # cannot happen: LSL or RSR always exists; kept as a guard
        raise ValueError(f"no Dubins word found from {start} to {goal}")
    return DubinsPath._fast((x0, y0, th0), float(turning_radius), WORDS[w], seg, float(speed))


class DubinsSteering(Steering):
    """Dubins steering of the differential-drive robot (§3.2.1.2, §4.1.5.1).

    Parameters
    ----------
    turning_radius : float
        ρ, m.
    speed : float
        v_magn, m/s.
    max_length : float or None
        Local paths are truncated to this length, m (1 m default; None: no truncation).

    States are poses (x, y, θ); :meth:`distance` is the Dubins length, m.
    """

    def __init__(self, turning_radius: float, speed: float = V_MAGN, max_length: float | None = MAX_LOCAL_LENGTH_M):
        self.turning_radius = float(turning_radius)
        self.speed = float(speed)
        self.max_length = max_length

    def steer(self, start, goal) -> DubinsPath:
        p = shortest_path(start, goal, self.turning_radius, self.speed)
        return p if self.max_length is None else p.truncated(self.max_length)

    def distance(self, start, goal) -> float:
        return shortest_path(start, goal, self.turning_radius, self.speed).full_length

    # ------------------------------------------------------------------ planner edges
    @property
    def max_local_duration_s(self) -> float:
        """``max_length`` / v_magn, s (inf without truncation)."""
        return math.inf if self.max_length is None else self.max_length / self.speed

    @property
    def segment_limits(self) -> np.ndarray:
        """[ρ m, v_magn m/s] (a new array)."""
        return np.array([self.turning_radius, self.speed])

    def steering_goal(self, start, goal) -> np.ndarray:
        """``goal`` as a float pose (Dubins paths steer to the pose as given)."""
        return np.array(goal, dtype=float)

    def _steer_full(self, start, goal) -> DubinsPath:
        return shortest_path(start, goal, self.turning_radius, self.speed)

    def cut(self, trajectory: DubinsPath, duration: float, *, zero_jerk: bool = True) -> tuple[DubinsPath, float, tuple]:
        """Cut at the arc length ``duration`` · v_magn; the cut is recorded as (length m, False), none when the path is
        not shortened (``zero_jerk`` does not apply: a pose has no jerk)."""
        p = trajectory.truncated(duration * self.speed)
        return p, p.duration, ((float(p.length), False),) if p.length < trajectory.length else ()

    def apply_cut(self, trajectory: DubinsPath, cut: tuple) -> DubinsPath:
        """``DubinsPath.truncated(length)`` of a cut (length m, False)."""
        return trajectory.truncated(cut[0])

    def state_at(self, trajectory: DubinsPath, t: float) -> np.ndarray:
        """Pose (x, y, θ) at local time ``t`` s (arc length v_magn · t), θ wrapped to [−π, π)."""
        p = np.array(trajectory.pose_at_length(min(max(float(t), 0.0), trajectory.duration) * self.speed), dtype=float)
        p[2] = (p[2] + math.pi) % (2 * math.pi) - math.pi
        return p

    def sample_edge(self, trajectory: DubinsPath, dt: float) -> DesiredTrajectory:
        """Samples with the exact velocity v_magn (cos θ, sin θ): every edge's first sample is its start pose driven at
        v_magn, whatever the edge."""
        return trajectory.sample(dt, velocity="exact")

    def duration_lower_bound(self, start, goal) -> float:
        """Euclidean distance / v_magn, s: a Dubins path is never shorter than the straight line."""
        return float(math.hypot(goal[0] - start[0], goal[1] - start[1]) / self.speed)

    def duration_lower_bounds(self, starts, goal) -> np.ndarray:
        st = np.asarray(starts, dtype=float)
        return np.hypot(goal[0] - st[:, 0], goal[1] - st[:, 1]) / self.speed

    def duration_lower_bounds_from(self, start, goals) -> np.ndarray:
        gs = np.asarray(goals, dtype=float)
        return np.hypot(gs[:, 0] - start[0], gs[:, 1] - start[1]) / self.speed


__all__ = ["DubinsPath", "DubinsSteering", "MAX_LOCAL_LENGTH_M", "V_MAGN", "WORDS", "shortest_path", "word_lengths"]
