"""Interface of a steering method (local planner), thesis §2.2 and §3.2.

A steering method connects a start state to a goal state without looking at obstacles. The
sampling-based planners call these, thousands of times each:

* :meth:`Steering.steer` — the local trajectory from start to goal (a :class:`LocalTrajectory`), truncated to the
  method's maximum local length;
* :meth:`Steering.connect` — the edge of a planner's tree: the local trajectory cut at a given duration
  (extension), or only when it reaches the goal within that duration (exact connection, rewiring), as a
  :class:`SteerResult` that says whether and where it was cut;
* :meth:`Steering.duration_lower_bound` (and its batched forms) — a cheap lower bound of the duration of
  :meth:`connect`, which lets the optimal planners skip steers that cannot succeed;
* :meth:`Steering.distance` — a cheap (quasi-)metric for nearest-neighbour queries;
* :meth:`Steering.cut` and :meth:`Steering.state_at` — an edge cut at a local time (with the cut in the method's
  terms) and the state on an edge at a local time: what the shortcut optimisers need to split a plan's edges;
* :meth:`Steering.rebuild` (with :meth:`Steering.apply_cut`) — an edge again from what a plan file records of it
  (start, goal, cuts, duration): how a plan's segments are flown and checked;
* :meth:`LocalTrajectory.truncated` — the same trajectory cut at a maximum local length
  (§4.1.5.1: 1 s for kinosplines, 1 m for Dubins curves).

A :class:`LocalTrajectory` is exact in continuous time (:meth:`~LocalTrajectory.evaluate`, for the
bridge streaming at 50–250 Hz) and can be sampled on a fixed grid into a
:class:`~flightsamp.trajectory.DesiredTrajectory` for the sensitivity engine.

``tests/steering/test_steering_conformance.py`` checks every implementation against this interface.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from flightsamp.trajectory import DesiredTrajectory


class LocalTrajectory(ABC):
    """A local trajectory of a steering method, defined on [0, duration]."""

    #: Length of the trajectory along its time axis, s.
    duration: float

    @abstractmethod
    def evaluate(self, t):
        """Exact state at time(s) t (s), clamped to [0, duration]; the layout is the method's."""

    @abstractmethod
    def sample(self, dt: float) -> DesiredTrajectory:
        """Desired states on the grid t = k·dt, k = 0 … ⌊duration/dt⌋."""

    @abstractmethod
    def truncated(self, max_duration: float) -> LocalTrajectory:
        """The same trajectory on [0, min(duration, max_duration)]."""

    @property
    @abstractmethod
    def end_state(self) -> np.ndarray:
        """State at ``duration``, in the layout :meth:`Steering.steer` takes as its goal."""


@dataclass(frozen=True, eq=False)
class SteerResult:
    """One edge of :meth:`Steering.connect`.

    Attributes
    ----------
    trajectory : LocalTrajectory   the local trajectory, cut when ``truncated``.
    goal : ndarray                 the goal as steered to (the end state differs when the trajectory is cut).
    duration : float               length of the edge along its time axis, s.
    cuts : tuple of (float, bool)  the cuts applied to the steered trajectory, in order, in the method's own terms
                                   (kinospline: (duration s, zero_jerk); Dubins: (arc length m, False)); empty when
                                   the edge is not shortened.
    truncated : bool               whether the edge was cut at ``max_duration`` (so it does not reach ``goal``).
    """

    trajectory: LocalTrajectory
    goal: np.ndarray
    duration: float
    cuts: tuple = ()
    truncated: bool = False


class Steering(ABC):
    """A steering method: start/goal states in, :class:`LocalTrajectory` out."""

    @abstractmethod
    def steer(self, start, goal) -> LocalTrajectory:
        """Local trajectory from ``start`` to ``goal``; truncated to the method's maximum local length."""

    @abstractmethod
    def distance(self, start, goal) -> float:
        """Quasi-metric from ``start`` to ``goal`` (≥ 0, 0 iff equal; need not be symmetric)."""

    # ------------------------------------------------------------------ planner edges
    @property
    @abstractmethod
    def max_local_duration_s(self) -> float:
        """The method's maximum local length as a duration, s (what :meth:`steer` truncates at)."""

    @property
    @abstractmethod
    def segment_limits(self) -> np.ndarray:
        """The method's parameters as a plan file stores them with each segment (kinospline: (4, 4) limits;
        Dubins: [ρ m, v m/s])."""

    @abstractmethod
    def steering_goal(self, start, goal) -> np.ndarray:
        """The goal :meth:`steer` steers to from ``start`` (a new float array: angles moved next to the start's …)."""

    @abstractmethod
    def duration_lower_bound(self, start, goal) -> float:
        """A lower bound of the duration of the untruncated local trajectory from ``start`` to ``goal``, s."""

    @abstractmethod
    def duration_lower_bounds(self, starts, goal) -> np.ndarray:
        """:meth:`duration_lower_bound` from each of ``starts`` (K states) to ``goal``, s (K,)."""

    @abstractmethod
    def duration_lower_bounds_from(self, start, goals) -> np.ndarray:
        """:meth:`duration_lower_bound` from ``start`` to each of ``goals`` (K states), s (K,)."""

    @abstractmethod
    def _steer_full(self, start, goal) -> LocalTrajectory:
        """The untruncated local trajectory from ``start`` to ``goal`` as given; ValueError when there is none."""

    @abstractmethod
    def cut(self, trajectory: LocalTrajectory, duration: float, *, zero_jerk: bool = True) -> tuple[LocalTrajectory, float, tuple]:
        """(cut trajectory, its duration s, the cuts it adds) of ``trajectory`` cut at local time ``duration`` s; the
        cuts are in the method's terms (see :class:`SteerResult`), empty when the trajectory is not shortened.
        ``zero_jerk``: the cut ends at zero jerk (methods whose states carry no jerk ignore it)."""

    @abstractmethod
    def state_at(self, trajectory: LocalTrajectory, t: float) -> np.ndarray:
        """The state of ``trajectory`` at local time ``t`` s, in the layout :meth:`steer` takes (a new array)."""

    @abstractmethod
    def apply_cut(self, trajectory: LocalTrajectory, cut: tuple) -> LocalTrajectory:
        """``trajectory`` cut as one recorded cut says (an entry of :attr:`SteerResult.cuts`, in the method's terms)."""

    def _trim(self, trajectory: LocalTrajectory, duration: float) -> LocalTrajectory:
        """The end of :meth:`rebuild`: ``trajectory`` at most ``duration`` s long where the method's record implies it
        (default: unchanged, the cuts being the whole record)."""
        return trajectory

    def rebuild(self, start, goal, cuts: tuple = (), duration: float | None = None) -> LocalTrajectory:
        """The edge recorded as (``start``, ``goal``, ``cuts``, ``duration`` s): the untruncated trajectory from
        ``start`` to ``goal`` as given (:meth:`_steer_full`), cut by each of ``cuts`` in order (:meth:`apply_cut`), then
        :meth:`_trim` at ``duration`` (skipped when None); ValueError when the method cannot steer it."""
        traj = self._steer_full(start, goal)
        for c in cuts:
            traj = self.apply_cut(traj, c)
        return traj if duration is None else self._trim(traj, duration)

    def sample_edge(self, trajectory: LocalTrajectory, dt: float) -> DesiredTrajectory:
        """The desired samples of an edge on the grid t = k·dt (the method's default sampling)."""
        return trajectory.sample(dt)

    def connect(self, start, goal, *, max_duration: float, truncate: bool = True, exact: bool = False) -> SteerResult | None:
        """The edge from ``start`` to ``goal`` (steered to as given: see :meth:`steering_goal`); None if the method
        fails, if the edge is not longer than 1e-9 s, or, with ``exact``, if it does not reach ``goal`` within
        ``max_duration`` s (its lower bound is tried first). With ``truncate`` an edge longer than ``max_duration`` is cut
        there (:meth:`cut`, zero jerk) and marked ``truncated``."""
        if exact and self.duration_lower_bound(start, goal) > max_duration + 1e-9:
            return None
        try:
            traj = self._steer_full(start, goal)
        except ValueError:
            return None
        dur = traj.duration
        if exact and dur > max_duration + 1e-12:
            return None
        cuts = ()
        truncated = False
        if truncate and dur > max_duration:
            traj, dur, cuts = self.cut(traj, max_duration, zero_jerk=True)
            truncated = True
        if not dur > 1e-9:
            return None
        return SteerResult(traj, goal, dur, cuts, truncated)


def _desired_unchecked(samples: np.ndarray, dt_s: float, layout, t0_s: float, extras: dict) -> DesiredTrajectory:
    """A :class:`DesiredTrajectory` without its input validation, for the steering methods' own output.

    ``samples`` must already be a finite C-contiguous float64 array of shape (N ≥ 1, layout.size),
    ``dt_s`` > 0 and every extra channel N rows long: the steering kernels guarantee it. Skips the public
    constructor's checks (array conversion, shape, finiteness), which every local trajectory would otherwise repeat.
    """
    tr = object.__new__(DesiredTrajectory)
    samples.setflags(write=False)
    d = tr.__dict__  # the frozen dataclass's fields, set directly (no per-field object.__setattr__ call)
    d["samples"] = samples
    d["dt_s"] = dt_s
    d["layout"] = layout
    d["t0_s"] = t0_s
    d["extras"] = extras
    return tr
