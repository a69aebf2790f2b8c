"""The simulated quadrotor body: a body vector for the planning model of :mod:`flightsamp.dynamics.quadrotor`.

The Newton–Euler equations (eq. 3.15-3.17, the external disturbances, the full inertia tensor about O_B) are
those of :func:`flightsamp.dynamics.quadrotor.dynamics`: there is one quadrotor model. This module keeps only
what the simulator adds to it:

- the body as a flat vector ``b`` (:data:`BODY_FIELDS`, SI units), so that numba kernels and the SIL vehicle
  carry one array per rollout: m (kg), c = x_c (m, body FLU), the inertia tensor about O_B (kg m²: J_x, J_y,
  J_z and the products as tensor entries J_xy = −∫xy dm, J_xz, J_yz,
  :data:`~flightsamp.dynamics.params.INERTIA_PRODUCT_NAMES`), k_f (N/(rad/s)²), k_τ (m), l (m), g (m/s²), and the
  constant external disturbances: force f_ext (N, world ENU, on the CoM), torque τ_ext (N m, body FLU) and
  linear drag c_drag (N s/m, −c_drag v on the CoM), zero unless the uncertainty model names them;
- a ring caught on the perch: a point mass at the perch tip, off every body axis, so from then on the
  inertia about O_B has products of inertia (:func:`attach_point_mass`; the numba driver of
  :mod:`flightsamp.sim.kernels` does the same in place);
- the SIL vehicle's per-step evaluation (:func:`dynamics` on plain floats: the disturbance terms and zero
  products are skipped, so it costs what the diagonal model costs).

:mod:`flightsamp.sim.kernels` traces :func:`dynamics` over a vector of symbols into numba code (every term kept).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from flightsamp.dynamics import quadrotor
from flightsamp.dynamics.params import INERTIA_PRODUCT_NAMES, QUADROTOR_DISTURBANCE_NAMES, QuadrotorParams, check_inertia

#: Layout of the body vector b: QuadrotorParams' names, the products of inertia after J_z, the
#: disturbances last (as QUADROTOR_DISTURBANCE_NAMES).
BODY_FIELDS = ("m", "x_cx", "x_cy", "x_cz", "J_x", "J_y", "J_z", *INERTIA_PRODUCT_NAMES, "k_f", "k_tau", "l", "g",
               *QUADROTOR_DISTURBANCE_NAMES)
BODY_SIZE = len(BODY_FIELDS)
_DIST = slice(BODY_FIELDS.index(QUADROTOR_DISTURBANCE_NAMES[0]), BODY_SIZE)

#: The body vector's entries by name: the params-like view :func:`flightsamp.dynamics.quadrotor.dynamics` reads.
Body = namedtuple("Body", BODY_FIELDS)


def body_vector(p: QuadrotorParams, products=(0.0, 0.0, 0.0)) -> np.ndarray:
    """b of the planning parameters ``p`` with the products of inertia ``products`` = (J_xy, J_xz, J_yz)
    (kg m², tensor entries about O_B; default: diagonal J), shape (BODY_SIZE,). Raises ValueError unless the
    inertia tensor is positive definite."""
    products = tuple(float(v) for v in products)
    if len(products) != 3:
        raise ValueError(f"products of inertia must be (J_xy, J_xz, J_yz), got {len(products)} values")
    if any(products):
        check_inertia(p.J_x, p.J_y, p.J_z, *products)
    return np.array([p.m, p.x_cx, p.x_cy, p.x_cz, p.J_x, p.J_y, p.J_z, *products, p.k_f, p.k_tau, p.l, p.g,
                     *(getattr(p, n) for n in QUADROTOR_DISTURBANCE_NAMES)])


def dynamics(q, u, b, M=math, disturbances=None):
    """q̇ = f(q, u, b): :func:`flightsamp.dynamics.quadrotor.dynamics` for the rigid body b.

    Parameters
    ----------
    q : 13 scalars, QUADROTOR_STATE.  u : 4 scalars, squared rotor speeds (rad/s)².
    b : BODY_SIZE scalars, :data:`BODY_FIELDS` (or a :class:`Body`).  M : math namespace (uniform kernel signature).
    disturbances : include the external force, torque and drag terms; None (default): unless they are all plain
        zeros (so the SIL vehicle's per-step Python evaluation costs nothing for them; traced kernels keep them).

    Returns
    -------
    tuple of 13 scalars.
    """
    if not isinstance(b, Body):
        b = Body._make(b)
    if disturbances is None:
        disturbances = not all(isinstance(v, (int, float)) and v == 0.0 for v in b[_DIST])
    return quadrotor.dynamics(q, u, b, M, disturbances)


def attach_point_mass(b: np.ndarray, mass_kg: float, r_body_m) -> np.ndarray:
    """Body after rigidly attaching a point mass ``mass_kg`` at ``r_body_m`` (body FLU, from O_B).

    m' = m + m_r;  c' = (m c + m_r r) / m';  J'_O = J_O + m_r (‖r‖² I − r rᵀ) (inertia tensor about O_B, so
    J'_xy = J_xy − m_r r_x r_y). The numba driver (:mod:`flightsamp.sim.kernels`) does the same in place when a ring is caught.
    """
    b = np.array(b, dtype=float)
    r = np.asarray(r_body_m, dtype=float)
    m0 = b[0]
    m1 = m0 + mass_kg
    b[1:4] = (m0 * b[1:4] + mass_kg * r) / m1
    b[0] = m1
    b[4] += mass_kg * (r[1] ** 2 + r[2] ** 2)
    b[5] += mass_kg * (r[0] ** 2 + r[2] ** 2)
    b[6] += mass_kg * (r[0] ** 2 + r[1] ** 2)
    b[7] -= mass_kg * r[0] * r[1]
    b[8] -= mass_kg * r[0] * r[2]
    b[9] -= mass_kg * r[1] * r[2]
    return b
