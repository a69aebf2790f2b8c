"""Desired trajectories sampled at a fixed time step.

A :class:`DesiredTrajectory` is what a steering method produces and what the
sensitivity engine, the simulator and the bridge consume: ``N`` desired
states q_d on the grid ``t0_s + k * dt_s`` (k = 0 … N-1), laid out by one of
the desired-state layouts of :mod:`flightsamp.layout`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flightsamp.layout import DIFF_DRIVE_DESIRED, QUADROTOR_DESIRED, Layout


@dataclass(frozen=True)
class DesiredTrajectory:
    """Desired states q_d sampled every ``dt_s`` seconds.

    Attributes
    ----------
    samples : ndarray, shape (N, layout.size)
        Desired states, one row per sample, columns as ``layout``.
    dt_s : float
        Sample period, s (> 0).
    layout : Layout
        :data:`~flightsamp.layout.QUADROTOR_DESIRED` or :data:`~flightsamp.layout.DIFF_DRIVE_DESIRED`.
    t0_s : float
        Time of the first sample, s.
    extras : dict of str to ndarray
        Optional per-sample extra channels with N rows (``"jerk"``, ``"snap"``, m/s³, m/s⁴, world ENU).
    """

    samples: np.ndarray
    dt_s: float
    layout: Layout = QUADROTOR_DESIRED
    t0_s: float = 0.0
    extras: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        s = np.ascontiguousarray(self.samples, dtype=np.float64)
        if s.ndim != 2 or s.shape[1] != self.layout.size:
            raise ValueError(
                f"desired trajectory samples must have shape (N, {self.layout.size}) for {self.layout.name}, got {np.shape(self.samples)}"
            )
        if s.shape[0] < 1:
            raise ValueError("desired trajectory needs at least one sample")
        if not np.all(np.isfinite(s)):
            bad = np.argwhere(~np.isfinite(s))[0]
            raise ValueError(f"desired trajectory sample {bad[0]} component {self.layout.components[bad[1]]} is not finite")
        if not (np.isfinite(self.dt_s) and self.dt_s > 0):
            raise ValueError(f"dt_s must be a positive finite number, got {self.dt_s}")
        for k, v in self.extras.items():
            if len(v) != s.shape[0]:
                raise ValueError(f"extra channel {k!r} has {len(v)} rows, expected {s.shape[0]}")
        s.setflags(write=False)
        object.__setattr__(self, "samples", s)

    def __len__(self) -> int:
        return self.samples.shape[0]

    def __getitem__(self, name: str) -> np.ndarray:
        """A field by name, e.g. ``traj["pos"]`` (shape (N, 3))."""
        return self.samples[:, self.layout[name]]

    @property
    def time_s(self) -> np.ndarray:
        """Sample times, s, shape (N,)."""
        return self.t0_s + self.dt_s * np.arange(len(self))

    @property
    def duration_s(self) -> float:
        """Time from the first to the last sample, s."""
        return self.dt_s * (len(self) - 1)

    @classmethod
    def from_fields(
        cls, dt_s: float, layout: Layout = QUADROTOR_DESIRED, t0_s: float = 0.0, **fields: np.ndarray
    ) -> DesiredTrajectory:
        """Build from named fields (``pos=…, vel=…``); missing fields are zero."""
        n = max(len(np.atleast_1d(v)) for v in fields.values())
        out = np.zeros((n, layout.size))
        for name, value in fields.items():
            out[:, layout[name]] = np.asarray(value, dtype=float).reshape(n, -1)
        return cls(out, dt_s, layout, t0_s)

    def concatenate(self, other: DesiredTrajectory) -> DesiredTrajectory:
        """Join ``other`` after this one (same dt and layout); ``other`` starts one dt after our last sample."""
        if other.layout is not self.layout or not np.isclose(other.dt_s, self.dt_s):
            raise ValueError("can only concatenate trajectories with the same layout and dt")
        extras = {k: np.concatenate([v, other.extras[k]]) for k, v in self.extras.items() if k in other.extras}
        return DesiredTrajectory(np.vstack([self.samples, other.samples]), self.dt_s, self.layout, self.t0_s, extras)


def hold_last(samples: np.ndarray, n: int) -> np.ndarray:
    """The first ``n`` rows of ``samples``, the last row repeated when there are fewer (a spline sampled on the grid
    t = k dt stops at its end; a segment of N = ⌈T/dt⌉ samples holds that state for the missing grid points)."""
    if len(samples) < n:
        samples = np.vstack([samples, np.repeat(samples[-1:], n - len(samples), axis=0)])
    return samples[:n]


def hover(position_m, n_samples: int, dt_s: float = 0.05, yaw_rad: float = 0.0) -> DesiredTrajectory:
    """Quadrotor hover at ``position_m`` (world ENU) for ``n_samples`` samples."""
    pos = np.broadcast_to(np.asarray(position_m, dtype=float), (n_samples, 3))
    return DesiredTrajectory.from_fields(dt_s, QUADROTOR_DESIRED, pos=pos, yaw=np.full(n_samples, yaw_rad))


__all__ = ["DesiredTrajectory", "hold_last", "hover", "QUADROTOR_DESIRED", "DIFF_DRIVE_DESIRED"]
