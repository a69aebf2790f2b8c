"""The Monte Carlo validation report (JSON for scripts; arrays for :mod:`flightsamp.sim.plot`).

JSON keys (``ValidationReport.to_dict``): ``rollouts``, ``seed``, ``success_rate``, ``success_ci`` (two-sided
Clopper–Pearson interval: ``lower``, ``upper``, ``level``, ``successes``, ``n``, ``method``), ``collision_rate``,
``saturation_rate``, ``ring_success_rate`` (ring missions; share of rollouts that caught every ring),
``tube_coverage`` (share of rollouts whose deviation stays inside the tubes at every sample; null without
tubes; ``tube_coverage_ci``), ``worst_tube_ratio`` (max |Δq_i| / r_q,i), ``warnings`` (:func:`tube_warnings`, the
sequential rule's budget), ``sequential`` (runs with a stopping rule), ``wall_s``, and more (outcome counts, per-ring catch rates
and perch-tip miss distances, goal errors, the simulator settings, executor and workers).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: Keys that depend on how the report was computed, not on what: left out of determinism checks.
RUN_KEYS = ("wall_s", "executor", "workers")
#: A plan's rollouts "leave their tubes" (:func:`tube_warnings`) when fewer than this share stays inside ...
TUBE_WARN_COVERAGE = 0.95
#: ... or when a rollout's worst |Δq_i| / r_q,i exceeds this (ellipsoid draws poke out of first-order tubes by their
#: second-order term, a few per cent; beyond this the tubes under-estimate the spread)
TUBE_WARN_RATIO = 1.10
#: Sidecar format (``ValidationReport.save_rollouts``)
ROLLOUTS_FORMAT = "flightsamp-rollouts"
#: Rollout paths are kept at about this many samples (decimated from the simulator's record rate) in the sidecar
SIDECAR_SAMPLES = 400


def tube_warnings(summary: dict) -> list[str]:
    """Warnings of a report summary: its rollouts leave their tubes (coverage below :data:`TUBE_WARN_COVERAGE` or a
    worst |Δ|/r above :data:`TUBE_WARN_RATIO`): the tubes do not bound the simulated spread, and a planner relying
    on them to keep clear of obstacles is over-confident."""
    cov, worst = summary.get("tube_coverage"), summary.get("worst_tube_ratio")
    if cov is None:
        return []
    if cov < TUBE_WARN_COVERAGE or worst is None or worst > TUBE_WARN_RATIO:
        w = "inf (a rollout diverged)" if worst is None else f"{worst:.2f}"
        return [f"rollouts leave their tubes: {100 * cov:.1f} % inside, worst |Δ|/r {w} "
                f"(warned below {100 * TUBE_WARN_COVERAGE:g} % inside or above {TUBE_WARN_RATIO:g})"]
    return []


@dataclass(frozen=True)
class ValidationReport:
    """Result of :func:`flightsamp.sim.monte_carlo.run_monte_carlo`.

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
    ratio_max : (N, n_c)  max over rollouts of |Δq_i| / r_q,i (0 where r_q,i is below the floor; (N, 0) without tubes).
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
    ratio_max: np.ndarray | None = None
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

    @property
    def warnings(self) -> list[str]:
        return list(self.summary.get("warnings", []))

    def to_json(self, path=None, indent: int = 2, rollouts_file: bool = True) -> str:
        """The JSON text; with ``path``, also written there, and (``rollouts_file``) the rollouts next to it in
        :func:`rollouts_path` (``REPORT.rollouts.npz``), named in the JSON's ``rollouts_file`` (relative)."""
        summary = dict(self.summary)
        if path is not None and rollouts_file:
            side = rollouts_path(path)
            self.save_rollouts(side)
            summary["rollouts_file"] = side.name
        text = json.dumps(summary, indent=indent, allow_nan=False)
        if path is not None:
            with open(path, "w") as f:
                f.write(text + "\n")
        return text

    def save_rollouts(self, path) -> None:
        """The arrays of the report (compressed .npz, float32): ``paths`` (K, T', 3) of the kept rollouts decimated
        to ≈ :data:`SIDECAR_SAMPLES` samples with their ``path_time_s``, ``path_success``; the per-sample
        ``time_s``, ``desired_pos``, ``nominal_pos``, ``deviation_max``, ``ratio_max``, ``tube`` (NaN without tubes),
        ``tube_components``; per rollout ``outcome``, ``worst_tube_ratio``, ``goal_error_m``; ``format``, ``version``."""
        step = max(1, -(-self.paths.shape[1] // SIDECAR_SAMPLES)) if self.paths.ndim == 3 and self.paths.shape[1] else 1
        keep = np.arange(0, self.paths.shape[1], step) if self.paths.ndim == 3 else np.zeros(0, dtype=int)
        if self.paths.ndim == 3 and self.paths.shape[1] and keep[-1] != self.paths.shape[1] - 1:
            keep = np.append(keep, self.paths.shape[1] - 1)   # the end of the run, where the goal is judged
        f32 = lambda a: np.asarray(a, dtype=np.float32)  # noqa: E731
        n_c = len(self.tube_components)
        ratio = self.ratio_max if self.ratio_max is not None else np.zeros((len(self.time_s), 0))
        pr = self.per_rollout
        np.savez_compressed(
            path, format=np.array(ROLLOUTS_FORMAT), version=np.array(1),
            paths=f32(self.paths[:, keep] if self.paths.ndim == 3 else self.paths), path_time_s=np.asarray(self.path_time_s)[keep],
            path_success=np.asarray(self.path_success, dtype=bool), time_s=np.asarray(self.time_s, dtype=float),
            desired_pos=f32(self.desired_pos), nominal_pos=f32(self.nominal_pos), deviation_max=f32(self.deviation_max),
            ratio_max=f32(np.where(np.isfinite(ratio), ratio, np.finfo(np.float32).max)),
            tube=f32(self.tube if self.tube is not None else np.full((len(self.time_s), n_c), np.nan)),
            tube_components=np.array(self.tube_components, dtype=str),
            outcome=np.asarray(pr.get("outcome", []), dtype=np.int8),
            worst_tube_ratio=f32(pr.get("worst_tube_ratio", [])), goal_error_m=f32(pr.get("goal_error_m", [])),
        )


def rollouts_path(report_path) -> Path:
    """The sidecar of a report file: ``REPORT.json`` → ``REPORT.rollouts.npz`` (same folder)."""
    p = Path(report_path)
    return p.with_name(p.stem + ".rollouts.npz")


def load_rollouts(path) -> dict:
    """The arrays of a sidecar written by :meth:`ValidationReport.save_rollouts` (ValueError when it is not one)."""
    with np.load(path, allow_pickle=False) as z:
        if "format" not in z.files or str(z["format"]) != ROLLOUTS_FORMAT:
            raise ValueError(f"{path}: not a {ROLLOUTS_FORMAT} file")
        return {k: z[k] for k in z.files}
