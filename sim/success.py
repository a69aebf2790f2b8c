"""Collision and success of simulated rollouts (thesis §4.1.5, §6.3.2).

A rollout **succeeds** when, along the whole simulated path (the recorded states, 100 Hz by default):

1. it stays finite (no divergence);
2. the robot's collision shape (frame and perch) touches no obstacle of the mission world, ring stands
   included (pybullet, :class:`~flightsamp.worlds.feasibility.CollisionWorld`, no tubes);
3. no controller command leaves [u_min, u_max] (saturation is a failure, as in the thesis, even though
   the simulator clips the command);
4. every ring of the mission is caught (the perch tip crosses the ring plane within its inner radius);
5. the goal is reached: at the end of the run (the trajectory plus the hold time) the position is within
   ``goal_tolerance_m`` of the last desired position. The differential drive has no hold (its DFL controller
   is singular at rest): its position at the last desired sample's time is compared with that sample.

The differential drive is checked the same way, with its collision shape standing on z = 0 and yawed by θ
(rule 4 does not apply: it catches no rings).

The first failing check in that order is the rollout's :class:`Outcome`.
"""

from __future__ import annotations

import enum
import hashlib
import math
import pickle
from dataclasses import dataclass

import numpy as np


class Outcome(enum.Enum):
    """Outcome of one rollout; the value is a readable message."""

    SUCCESS = "success"
    DIVERGED = "diverged"
    COLLISION = "collision"
    SATURATION = "input saturation"
    RING_MISSED = "ring not caught"
    GOAL_MISSED = "goal not reached"


OUTCOME_CODES = tuple(Outcome)


@dataclass(frozen=True)
class Outcomes:
    """Per-rollout verdicts of a batch (B rollouts, R rings).

    Attributes
    ----------
    outcome : (B,) int   index into :data:`OUTCOME_CODES`.
    collided : (B,) bool;  obstacle : list of str or None (first obstacle hit);  collision_s : (B,) time, s.
    saturated : (B,) bool;  rings_caught : (B, R) bool;  goal_error_m : (B,);  diverged : (B,) bool.
    """

    outcome: np.ndarray
    collided: np.ndarray
    obstacle: list
    collision_s: np.ndarray
    saturated: np.ndarray
    rings_caught: np.ndarray
    goal_error_m: np.ndarray
    diverged: np.ndarray

    @property
    def success(self) -> np.ndarray:
        return self.outcome == OUTCOME_CODES.index(Outcome.SUCCESS)


_worlds: dict[str, object] = {}


def collision_world(mission):
    """The pybullet world of ``mission``, built once per process (cached by content)."""
    key = hashlib.sha256(pickle.dumps((mission.obstacles_with_rings(), mission.robot.parts(), mission.system))).hexdigest()
    if key not in _worlds:
        from flightsamp.worlds.feasibility import CollisionWorld

        _worlds[key] = CollisionWorld.from_mission(mission)
    return _worlds[key]


def first_collision(world, q: np.ndarray, time_s: np.ndarray):
    """(time s, obstacle name) of the first recorded state whose robot pose touches an obstacle, or None.

    ``q``: (T, 13) QUADROTOR_STATE, or (T, 3) [x, y, θ] for a planar (diff-drive) world (the robot on z = 0,
    yawed by θ)."""
    ok = np.all(np.isfinite(q), axis=1)
    q = q[ok]
    if len(q) == 0:
        return None
    pos, R = world.poses(q)
    hits, _ = world.collide(pos, R, None, first_only=True)
    if not hits:
        return None
    i, _, obstacle = hits[0]
    return float(time_s[ok][i]), obstacle


def evaluate(batch, world, goal_pos_m, goal_tolerance_m: float, goal_record: int = -1) -> Outcomes:
    """Verdicts of a :class:`~flightsamp.sim.simulator.RolloutBatch` (``world`` None: no collision check).

    The goal error is the distance of the position at record ``goal_record`` (default: the end of the run) to
    ``goal_pos_m`` (3 coordinates for the quadrotor, 2 for the differential drive)."""
    B = batch.q.shape[0]
    collided = np.zeros(B, dtype=bool)
    collision_s = np.full(B, np.nan)
    obstacle: list = [None] * B
    if world is not None:
        for b in range(B):
            hit = first_collision(world, batch.q[b], batch.time_s)
            if hit is not None:
                collided[b], collision_s[b], obstacle[b] = True, hit[0], hit[1]
    rings_caught = np.isfinite(batch.ring_caught_s)
    goal_pos_m = np.asarray(goal_pos_m, dtype=float)
    final = batch.q[:, goal_record, 0 : len(goal_pos_m)]
    goal_error = np.linalg.norm(final - goal_pos_m, axis=1)
    goal_error = np.where(np.isfinite(goal_error), goal_error, np.inf)
    code = np.full(B, OUTCOME_CODES.index(Outcome.SUCCESS))
    checks = (
        (Outcome.GOAL_MISSED, ~(goal_error <= goal_tolerance_m)),
        (Outcome.RING_MISSED, ~rings_caught.all(axis=1)),
        (Outcome.SATURATION, batch.saturated),
        (Outcome.COLLISION, collided),
        (Outcome.DIVERGED, batch.diverged),
    )
    for o, bad in checks:  # the last assignment wins: the first check in the documented order
        code = np.where(bad, OUTCOME_CODES.index(o), code)
    return Outcomes(code, collided, obstacle, collision_s, batch.saturated.copy(), rings_caught, goal_error, batch.diverged.copy())


# ---------------------------------------------------------------------------------------------- confidence intervals
@dataclass(frozen=True)
class SuccessInterval:
    """A two-sided Clopper–Pearson ("exact") confidence interval of a success probability from ``successes`` of ``n``
    independent rollouts (the Beta quantiles of the binomial; the same as ``scipy.stats.binomtest(k, n)
    .proportion_ci(level, "exact")``). Each side misses with probability at most (1 − level)/2 at a fixed n."""

    successes: int
    n: int
    level: float
    lower: float
    upper: float
    method: str = "clopper-pearson"

    @property
    def rate(self) -> float:
        return self.successes / self.n if self.n else math.nan

    def to_dict(self) -> dict:
        return {"successes": self.successes, "n": self.n, "level": self.level, "lower": self.lower, "upper": self.upper,
                "method": self.method}

    def text(self) -> str:
        """``"96.7 % (95 % CI 82.8–99.9 %, 29/30)"``."""
        return (f"{100 * self.rate:.1f} % ({100 * self.level:g} % CI {100 * self.lower:.1f}–{100 * self.upper:.1f} %, "
                f"{self.successes}/{self.n})")


def success_interval(successes: int, n: int, level: float = 0.95) -> SuccessInterval:
    """The two-sided Clopper–Pearson interval at ``level`` of ``successes`` out of ``n`` (see :class:`SuccessInterval`):
    lower = Beta⁻¹((1 − level)/2; k, n − k + 1) (0 when k = 0), upper = Beta⁻¹((1 + level)/2; k + 1, n − k) (1 when
    k = n). With no failure the lower bound is ((1 − level)/2)^(1/n): 0.884 for 30 rollouts at 95 %."""
    from scipy.stats import beta

    k, n = int(successes), int(n)
    if n < 1 or not 0 <= k <= n:
        raise ValueError(f"need 0 <= successes <= n and n >= 1, got {k} of {n}")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level}")
    a = 1.0 - level
    lower = 0.0 if k == 0 else float(beta.ppf(a / 2, k, n - k + 1))
    upper = 1.0 if k == n else float(beta.ppf(1 - a / 2, k + 1, n - k))
    return SuccessInterval(k, n, float(level), lower, upper)


def sequential_lower_bound(successes: int, n: int, level: float, planned_looks: int) -> float:
    """A lower bound of the success probability that stays valid under a stopping rule looking at the data at most
    ``planned_looks`` times (Bonferroni): the Clopper–Pearson lower bound at level 1 − (1 − level)/looks. Its miss
    probability over all the looks together is at most (1 − level)/2, that of the nominal bound at one fixed n."""
    looks = max(1, int(planned_looks))
    return success_interval(successes, n, 1.0 - (1.0 - level) / looks).lower
