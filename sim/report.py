"""The Monte Carlo validation report (JSON for scripts; arrays for :mod:`sim.plot`).

JSON keys (``ValidationReport.to_dict``): ``rollouts``, ``seed``, ``success_rate``, ``collision_rate``,
``saturation_rate``, ``ring_success_rate`` (ring missions; share of rollouts that caught every ring),
``tube_coverage`` (share of rollouts whose deviation stays inside the tubes at every sample; null without
tubes), ``worst_tube_ratio`` (max |Δq_i| / r_q,i), ``wall_s``, and more (outcome counts, per-ring catch rates
and perch-tip miss distances, goal errors, the simulator settings, executor and workers).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

#: Keys that depend on how the report was computed, not on what: left out of determinism checks.
RUN_KEYS = ("wall_s", "executor", "workers")


@dataclass(frozen=True)
class ValidationReport:
    """Result of :func:`sim.monte_carlo.run_monte_carlo`.

    Attributes
    ----------
    summary : dict   the JSON report (see the module docstring).
    time_s : (N,)    desired sample times, s.
    desired_pos : (N, 3)   desired positions, m.
    nominal_pos : (N, 3)   the simulated nominal rollout (p = p_n), m.
    paths : (K, T, 3)      recorded positions of the first K rollouts, m;  path_time_s : (T,).
    path_success : (K,) bool.
    deviation_max : (N, n_c)  max over rollouts of |Δq| per tube component;  tube : (N, n_c) r_q or None.
    tube_components : tuple of str.
    per_rollout : dict of (B,) arrays: outcome, success, goal_error_m, worst_tube_ratio, ring_miss_m (B, R).
    """

    summary: dict
    time_s: np.ndarray
    desired_pos: np.ndarray
    nominal_pos: np.ndarray
    paths: np.ndarray
    path_time_s: np.ndarray
    path_success: np.ndarray
    deviation_max: np.ndarray
    tube: np.ndarray | None
    tube_components: tuple[str, ...]
    per_rollout: dict = field(default_factory=dict)

    def __getitem__(self, key: str):
        return self.summary[key]

    @property
    def success_rate(self) -> float:
        return self.summary["success_rate"]

    def to_dict(self) -> dict:
        return dict(self.summary)

    def deterministic_dict(self) -> dict:
        """The report without the keys that depend on the executor (wall time, executor, workers)."""
        return {k: v for k, v in self.summary.items() if k not in RUN_KEYS}

    def to_json(self, path=None, indent: int = 2) -> str:
        text = json.dumps(self.summary, indent=indent, allow_nan=False)
        if path is not None:
            with open(path, "w") as f:
                f.write(text + "\n")
        return text
