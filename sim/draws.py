"""Draws of the true parameters and ring masses for Monte Carlo rollouts (thesis §4.1.5.1).

Every draw takes an explicit ``np.random.Generator``. Any subset of the quadrotor's uncertain
parameters (m, x_cx, x_cy, x_cz, J_x, J_y, J_z, k_f, k_tau) can be drawn: the set is the
:class:`~flightsamp.dynamics.params.UncertainParameters` of the plan.

>>> import numpy as np
>>> from flightsamp.dynamics.params import chapter6_uncertainty
>>> P = draw_parameters(chapter6_uncertainty(), np.random.default_rng(0), 5)
>>> P.shape
(5, 6)
"""

from __future__ import annotations

import numpy as np

from flightsamp.dynamics.params import UncertainParameters

DRAWS = ("ellipsoid", "box")


def draw_parameters(uncertainty: UncertainParameters, rng: np.random.Generator, n: int, kind: str | None = "ellipsoid") -> np.ndarray:
    """``n`` true-parameter vectors (n, n_p): uniform inside the δp ellipsoid (§4.1.5.1), or in the box p_n ± δp, or
    (``kind=None``) in the uncertainty's own set (``uncertainty.set``, the set its tubes bound)."""
    if kind is None:
        kind = uncertainty.set
    if kind == "ellipsoid":
        return uncertainty.sample_ellipsoid(rng, n)
    if kind == "box":
        return uncertainty.sample_box(rng, n)
    raise ValueError(f"draws must be one of {DRAWS}, got {kind!r}")


def draw_ring_masses(rings, rng: np.random.Generator, n: int) -> np.ndarray:
    """Mass of every ring per rollout (n, R), kg, uniform in each ring's ``mass_kg`` range (§6.3.2: 10–50 g)."""
    lo = np.array([r.mass_kg[0] for r in rings], dtype=float)
    hi = np.array([r.mass_kg[1] for r in rings], dtype=float)
    return lo + (hi - lo) * rng.random((n, len(lo)))
