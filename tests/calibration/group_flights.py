"""Synthetic flights of four experiments for the cross-validation tests (test_group_cv, test_nominal_ratio)."""

from __future__ import annotations

import numpy as np

from flightsamp.calibration.flights import FlightSensitivity

GROUPS = ("a/X", "a/Y", "b/Z", "b/W")
#: position per unit of each centre source, m (one source per axis, constant over the flight)
CENTRE_GAIN_M = 0.01


def grouped_flights(seed=0, per_group=3, n=120, common_bias_m=(0.0, 0.0, 0.0), centre=False, spread=None,
                    ref_speed=False):
    """Flights of the 4 :data:`GROUPS` (2 range sources), each group with its own steady bias plus ``common_bias_m``
    (world, m) shared by all, so that groups differ more than flights; ``centre``: 3 centre sources, one per axis,
    each moving the centre by :data:`CENTRE_GAIN_M` m per unit. ``spread``: group → deviation scale, m (default 0.01,
    and no bias when given). ``ref_speed``: a reference speed, so that every phase has samples."""
    rng = np.random.default_rng(seed)
    out = []
    for g in GROUPS:
        bias = rng.normal(0.0, 0.02, 3) + np.asarray(common_bias_m)
        s = 0.01 if spread is None else spread[g]
        for k in range(per_group):
            t = np.linspace(0.0, 6.0, n)
            dev = (bias if spread is None else 0.0) + s * rng.standard_normal((n, 3)) + s * np.sin(t)[:, None]
            unit = np.stack([np.full((n, 3), 0.02**2), (0.03 * np.abs(np.sin(t)) + 0.002)[:, None] ** 2 * np.ones((1, 3))])
            cu = np.stack([np.broadcast_to(CENTRE_GAIN_M * np.eye(3)[c], (n, 3)).copy() for c in range(3)]) if centre else None
            out.append(FlightSensitivity(
                name=f"{g}/Traj_{k}", time_s=t, dev_m=dev, r2_param=np.full((n, 3), 0.005**2), r2_unit=unit,
                groups=("bias_N", "drag"), ref_speed_m_s=np.abs(np.sin(t)) if ref_speed else None,
                settled=("fx", "fy", "fz") if centre else (), centre_sources=("fx", "fy", "fz") if centre else (),
                centre_unit=cu))
    return out
