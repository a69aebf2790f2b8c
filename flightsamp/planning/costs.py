"""Planner objectives: duration (length), the sensitivity integral (thesis §4.1.4, eq. 4.1–4.2) and their weighted
sums (OMPL's ``MultiOptimizationObjective``).

A cost is additive over edges: ``edge(segment, tubes)`` is the cost of one edge given its tubes (None for costs
that do not need them), the cost of a path is the sum over its edges; ``needs_tubes`` says whether ``edge`` needs the
tubes with Π (``store_sensitivity=True``). The accuracy cost of eq. 6.1 is not additive over edges (mean and variance
over target states): it is the local optimisers' objective, :class:`flightsamp.optimize.base.AccuracyCost`. The sensitivity cost depends on the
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
    duration_weight: float = 1.0  # cost ≥ duration_weight · duration: the planners' lower bounds from durations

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
    duration_weight: float = 0.0

    def lambdas(self, tubes, delta) -> np.ndarray:
        pos = tubes.state_layout["pos"]  # x, y, z (quadrotor) or x, y (differential drive)
        return T.sensitivity_norm(tubes.Pi, delta, p=self.p, indices=range(pos.start, pos.stop), set=tubes.uncertainty.set)

    def edge(self, segment, tubes=None) -> float:
        if tubes is None or tubes.Pi is None:
            raise ValueError("the sensitivity cost needs tubes computed with store_sensitivity=True")
        return T.integral_cost(self.lambdas(tubes, tubes.uncertainty.delta), segment.desired.dt_s)


@dataclass(frozen=True)
class WeightedSum:
    """Σ wᵢ cᵢ over ``terms`` ((weight, cost) pairs, weights ≥ 0 and finite): one additive objective (its path value
    is the same weighted sum of the terms' path values in :func:`path_costs`)."""

    terms: tuple
    name: str = "weighted_sum"
    key: str = "weighted_sum"

    def __post_init__(self):
        if not self.terms:
            raise ValueError("a weighted sum needs at least one (weight, cost) term")
        for w, c in self.terms:
            if not (np.isfinite(w) and w >= 0.0):
                raise ValueError(f"weights must be finite and >= 0, got {w!r} for {getattr(c, 'name', c)!r}")
            if not hasattr(c, "edge") or not hasattr(c, "key"):
                raise ValueError(f"a term must be a cost (edge, key), got {c!r}")

    @property
    def needs_tubes(self) -> bool:
        return any(c.needs_tubes for _, c in self.terms)

    @property
    def duration_weight(self) -> float:
        """The cost is at least this many times the duration (each term is at least its own factor times it)."""
        return float(sum(w * c.duration_weight for w, c in self.terms))

    def edge(self, segment, tubes=None) -> float:
        return float(sum(w * c.edge(segment, tubes) for w, c in self.terms))

    def path_value(self, costs: dict) -> float:
        """The weighted sum of the terms' path values (``costs``: :func:`path_costs`'s dict)."""
        return float(sum(w * costs[c.key] for w, c in self.terms))


COSTS = {"duration": DurationCost, "sensitivity": SensitivityCost}


def make_cost(name: str):
    """A cost by name (``"duration"`` or ``"sensitivity"``)."""
    try:
        return COSTS[name]()
    except KeyError:
        raise ValueError(f"unknown cost {name!r}; known: {sorted(COSTS)}") from None


def path_costs(problem, segments, tubes, objective=None) -> dict:
    """Both costs of a whole path (tubes with Π of the concatenated desired trajectory from the root), and the value of
    a composite ``objective`` (one with ``path_value``) under its ``key``."""
    sens = SensitivityCost()
    lam = sens.lambdas(tubes, tubes.uncertainty.delta)
    out = {
        "duration_s": float(sum(s.duration for s in segments)),
        "executed_duration_s": float(len(tubes.q_n) * problem.dt_s),
        "sensitivity_m2s": T.integral_cost(lam, problem.dt_s),
        "max_position_radius_m": [float(v) for v in tubes.r_pos.max(axis=0)],
    }
    if objective is not None and hasattr(objective, "path_value"):
        out[objective.key] = objective.path_value(out)
    return out
