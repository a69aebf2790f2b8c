"""Planner objectives: duration (length) and the sensitivity integral (thesis §4.1.4, eq. 4.1–4.2).

A cost is additive over edges: ``edge(segment, tubes)`` is the cost of one edge given its tubes (None for costs
that do not need them), the cost of a path is the sum over its edges. The sensitivity cost depends on the
edge's initial conditions S₀, so a rewire changes the cost of the whole subtree (the planners recompute it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flightsamp.sensitivity import tubes as T


@dataclass(frozen=True)
class DurationCost:
    """Σ kinospline durations, s (time-optimal planning, Tables 6.1–6.2)."""

    name: str = "duration"
    key: str = "duration_s"
    needs_tubes: bool = False

    def edge(self, segment, tubes=None) -> float:
        return float(segment.duration)


@dataclass(frozen=True)
class SensitivityCost:
    """c = ∫ λ_max dτ (eq. 4.2) with λ_max the p-norm of the eigenvalues of the position block of Π W Πᵀ (eq. 4.1),
    m² s; rectangle rule on the sample grid (each sample covers one dt). Over the box (``uncertainty.set``), λ_max is
    the largest squared position deviation ‖Π_pos Δp‖² over the box's corners (:func:`~flightsamp.sensitivity.tubes.
    box_worst_case_sq`)."""

    p: float = 8.0
    name: str = "sensitivity"
    key: str = "sensitivity_m2s"
    needs_tubes: bool = True

    def lambdas(self, tubes, delta) -> np.ndarray:
        pos = tubes.state_layout["pos"]  # x, y, z (quadrotor) or x, y (differential drive)
        return T.sensitivity_norm(tubes.Pi, delta, p=self.p, indices=range(pos.start, pos.stop), set=tubes.uncertainty.set)

    def edge(self, segment, tubes=None) -> float:
        if tubes is None or tubes.Pi is None:
            raise ValueError("the sensitivity cost needs tubes computed with store_sensitivity=True")
        return T.integral_cost(self.lambdas(tubes, tubes.uncertainty.delta), segment.desired.dt_s)


COSTS = {"duration": DurationCost, "sensitivity": SensitivityCost}


def make_cost(name: str):
    """A cost by name (``"duration"`` or ``"sensitivity"``)."""
    try:
        return COSTS[name]()
    except KeyError:
        raise ValueError(f"unknown cost {name!r}; known: {sorted(COSTS)}") from None


def path_costs(problem, segments, tubes) -> dict:
    """Both costs of a whole path (tubes with Π of the concatenated desired trajectory from the root)."""
    sens = SensitivityCost()
    lam = sens.lambdas(tubes, tubes.uncertainty.delta)
    return {
        "duration_s": float(sum(s.duration for s in segments)),
        "executed_duration_s": float(len(tubes.q_n) * problem.dt_s),
        "sensitivity_m2s": T.integral_cost(lam, problem.dt_s),
        "max_position_radius_m": [float(v) for v in tubes.r_pos.max(axis=0)],
    }
