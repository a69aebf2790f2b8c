"""Tube conformance of a flight: the share of measured samples inside the nominal ± r_q of its desired trajectory.

For a :class:`~flightsamp.logs.flight.Flight` (imported real flight, SIL or live log) the tubes of its desired
trajectory come from its plan (``/plan`` with ``q_n``, ``r_q``; or a plan file) or are recomputed by the
engine (:func:`flight_tubes`) with given δp and gains. At every measured sample (mocap by default) inside
the desired time span, q_n and r_q are linearly interpolated and the deviation Δ = p_meas − p_n is
compared with r per axis.

Reported (:class:`Conformance`): the share inside per axis and on all axes at once, the worst ratio
|Δ_i| / r_i (over samples with r_i ≥ ``radius_floor_m``, where the ratio is meaningful; the tube is 0 at
the start by construction), its time, and the first time a sample leaves the tube on any axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

AXES = ("x", "y", "z")


@dataclass(frozen=True)
class Conformance:
    """Result of :func:`tube_conformance`. Times in s from the flight's origin (the first desired sample)."""

    flight: str
    measured: str
    tube_source: str
    n_samples: int
    share_inside: dict[str, float]
    share_inside_all: float
    worst_ratio: float
    worst_ratio_axis: str
    worst_ratio_time_s: float
    first_exit_time_s: float | None
    radius_floor_m: float
    n_below_floor: int
    max_radius_m: dict[str, float]
    rms_deviation_m: dict[str, float]
    time_s: np.ndarray
    deviation_m: np.ndarray
    radius_m: np.ndarray
    settings: dict
    n_invalid: int = 0

    def to_dict(self) -> dict:
        return {
            "flight": self.flight, "measured": self.measured, "tube_source": self.tube_source, "n_samples": self.n_samples,
            "share_inside": self.share_inside, "share_inside_all": self.share_inside_all, "worst_ratio": self.worst_ratio,
            "worst_ratio_axis": self.worst_ratio_axis, "worst_ratio_time_s": self.worst_ratio_time_s,
            "first_exit_time_s": self.first_exit_time_s, "radius_floor_m": self.radius_floor_m, "n_below_floor": self.n_below_floor,
            "max_radius_m": self.max_radius_m, "rms_deviation_m": self.rms_deviation_m, "settings": self.settings,
            "n_invalid_samples": self.n_invalid,
        }


def parse_delta_p(text: str, base=None):
    """``"chapter6"`` or ``"m=7%,x_cx=0.03,J_x=10%"`` (``%``: relative to the nominal value; else absolute SI) →
    :class:`~flightsamp.dynamics.params.UncertainParameters`."""
    from flightsamp.dynamics.params import QUADROTOR_UNCERTAIN_NAMES, QuadrotorParams, UncertainParameters, chapter4_uncertainty, chapter6_uncertainty

    base = base or QuadrotorParams()
    t = text.strip()
    presets = {"chapter6": lambda: chapter6_uncertainty(base), "chapter4-low": lambda: chapter4_uncertainty("low", base),
               "chapter4-high": lambda: chapter4_uncertainty("high", base)}
    if t in presets:
        return presets[t]()
    names, specs = [], []
    for item in filter(None, (s.strip() for s in t.split(","))):
        if "=" not in item:
            raise ValueError(f"delta p item {item!r} is not NAME=VALUE")
        k, v = (s.strip() for s in item.split("=", 1))
        if k not in QUADROTOR_UNCERTAIN_NAMES:
            raise ValueError(f"unknown uncertain parameter {k!r}; choose from {', '.join(QUADROTOR_UNCERTAIN_NAMES)}")
        try:
            specs.append(float(v[:-1]) / 100.0 if v.endswith("%") else ("abs", float(v)))
        except ValueError:
            raise ValueError(f"delta p value {v!r} of {k} is not a number") from None
        names.append(k)
    if not names:
        raise ValueError("empty delta p")
    return UncertainParameters.relative(base, tuple(names), tuple(specs))


def flight_tubes(flight, uncertainty=None, gains=None, nominal=None, integrator: str | None = None, start: str = "desired"):
    """Tubes of the flight's desired trajectory recomputed by the engine: a TubeResult.

    ``integrator``: None is the library's (:data:`~flightsamp.sensitivity.closed_loop.DEFAULT_INTEGRATOR`).
    ``start="desired"``: from the desired first sample with zero sensitivity (the thesis);
    ``"measured"``: from the measured state estimate at the first desired sample (position, velocity,
    attitude, rate), still with zero sensitivity.
    """
    from flightsamp.sensitivity.closed_loop import DEFAULT_INTEGRATOR, SensitivityConditions
    from flightsamp.systems.quadrotor import quadrotor_lee

    if flight.desired is None:
        raise ValueError(f"flight {flight.name} has no desired trajectory")
    cl = quadrotor_lee(uncertainty=uncertainty, gains=gains, nominal=nominal, integrator=integrator or DEFAULT_INTEGRATOR)
    S0 = None
    if start == "measured":
        if flight.state is None or not len(flight.state):
            raise ValueError(f"flight {flight.name} has no state estimate to start from")
        t0 = flight.desired.t0_s
        q = flight.state.q
        q0 = np.array([np.interp(t0, flight.state.time_s, q[:, i]) for i in range(q.shape[1])])
        q0[6:10] /= np.linalg.norm(q0[6:10])
        S0 = SensitivityConditions(q0, np.zeros(0), np.zeros((cl.n_q, cl.n_p)), np.zeros((0, cl.n_p)), t0)
    elif start != "desired":
        raise ValueError(f"start must be 'desired' or 'measured', got {start!r}")
    return cl.tubes(flight.desired, S0)


def tube_conformance(flight, q_n: np.ndarray, r_q: np.ndarray, tube_time_s: np.ndarray, *, measured: str = "mocap",
                     radius_floor_m: float = 1e-3, tube_source: str = "", settings: dict | None = None) -> Conformance:
    """Compare the flight's measured positions with the position tubes ``q_n``/``r_q`` (N, ≥3) at ``tube_time_s`` (N,).

    Samples that are not poses (drop-outs with a zero quaternion, non-finite values:
    :func:`~flightsamp.logs.flight.valid_pose_mask`) are left out and counted in ``n_invalid``.
    """
    from flightsamp.logs.flight import valid_pose_mask

    series = getattr(flight, measured, None)
    if series is None or not len(series):
        raise ValueError(f"flight {flight.name} has no {measured} samples")
    t_tube = np.asarray(tube_time_s, dtype=float)
    m = (series.time_s >= t_tube[0]) & (series.time_s <= t_tube[-1])
    valid = valid_pose_mask(series["pos"], series["quat"]) if "quat" in series else np.isfinite(series["pos"]).all(axis=1)
    n_invalid = int((m & ~valid).sum())
    m &= valid
    t = series.time_s[m]
    if len(t) == 0:
        raise ValueError(f"no {measured} sample of {flight.name} lies inside the desired time span")
    p = series["pos"][m]
    pn = np.column_stack([np.interp(t, t_tube, q_n[:, i]) for i in range(3)])
    r = np.column_stack([np.interp(t, t_tube, r_q[:, i]) for i in range(3)])
    dev = p - pn
    inside = np.abs(dev) <= r
    ok = r >= radius_floor_m
    ratio = np.where(ok, np.abs(dev) / np.where(ok, r, 1.0), 0.0)
    k, a = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    out_any = ~inside.all(axis=1)
    first = float(t[np.argmax(out_any)]) if out_any.any() else None
    return Conformance(
        flight=flight.name, measured=measured, tube_source=tube_source, n_samples=int(len(t)),
        share_inside={ax: float(inside[:, i].mean()) for i, ax in enumerate(AXES)}, share_inside_all=float(inside.all(axis=1).mean()),
        worst_ratio=float(ratio[k, a]), worst_ratio_axis=AXES[a], worst_ratio_time_s=float(t[k]), first_exit_time_s=first,
        radius_floor_m=radius_floor_m, n_below_floor=int((~ok).any(axis=1).sum()),
        max_radius_m={ax: float(r_q[:, i].max()) for i, ax in enumerate(AXES)},
        rms_deviation_m={ax: float(np.sqrt(np.mean(dev[:, i] ** 2))) for i, ax in enumerate(AXES)},
        time_s=t, deviation_m=dev, radius_m=r, settings=settings or {}, n_invalid=n_invalid,
    )
