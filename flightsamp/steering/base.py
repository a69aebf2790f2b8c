"""Interface of a steering method (local planner), thesis §2.2 and §3.2.

A steering method connects a start state to a goal state without looking at obstacles. The
sampling-based planners call three things, thousands of times each:

* :meth:`Steering.steer` — the local trajectory from start to goal (a :class:`LocalTrajectory`);
* :meth:`Steering.distance` — a cheap (quasi-)metric for nearest-neighbour queries;
* :meth:`LocalTrajectory.truncated` — the same trajectory cut at a maximum local length
  (§4.1.5.1: 1 s for kinosplines, 1 m for Dubins curves).

A :class:`LocalTrajectory` is exact in continuous time (:meth:`~LocalTrajectory.evaluate`, for the
bridge streaming at 50–250 Hz) and can be sampled on a fixed grid into a
:class:`~flightsamp.trajectory.DesiredTrajectory` for the sensitivity engine.

``tests/steering/test_conformance.py`` checks every implementation against this interface.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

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


class Steering(ABC):
    """A steering method: start/goal states in, :class:`LocalTrajectory` out."""

    @abstractmethod
    def steer(self, start, goal) -> LocalTrajectory:
        """Local trajectory from ``start`` to ``goal``; truncated to the method's maximum local length."""

    @abstractmethod
    def distance(self, start, goal) -> float:
        """Quasi-metric from ``start`` to ``goal`` (≥ 0, 0 iff equal; need not be symmetric)."""


def _desired_unchecked(samples: np.ndarray, dt_s: float, layout, t0_s: float, extras: dict) -> DesiredTrajectory:
    """A :class:`DesiredTrajectory` without its input validation, for the steering methods' own output.

    ``samples`` must already be a finite C-contiguous float64 array of shape (N ≥ 1, layout.size),
    ``dt_s`` > 0 and every extra channel N rows long: the steering kernels guarantee it. Skips the public
    constructor's checks (array conversion, shape, finiteness), which every local trajectory would otherwise repeat.
    """
    tr = object.__new__(DesiredTrajectory)
    samples.setflags(write=False)
    object.__setattr__(tr, "samples", samples)
    object.__setattr__(tr, "dt_s", dt_s)
    object.__setattr__(tr, "layout", layout)
    object.__setattr__(tr, "t0_s", t0_s)
    object.__setattr__(tr, "extras", extras)
    return tr
