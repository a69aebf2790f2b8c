"""Frames at the PX4 boundary: world ENU ↔ NED, body FLU ↔ FRD.

Inside flightsamp: world ENU (x east, y north, z up), body FLU, scalar-first quaternions body → world.
PX4: world NED (x north, y east, z down), body FRD. Both maps are involutions::

    ENU → NED: (x, y, z) → (y, x, −z)      FLU → FRD: (x, y, z) → (x, −y, −z)

so ``enu_to_ned`` and ``ned_to_enu`` are the same permutation. A rotation body → world changes as
R_ned_frd = T R_enu_flu F with T the ENU→NED matrix and F = diag(1, −1, −1); in quaternions
q_ned_frd = q_T ⊗ q_enu_flu ⊗ q_F with q_T = (0, √½, √½, 0) (half turn about (x + y)/√2) and
q_F = (0, 1, 0, 0) (half turn about x). Yaw: ψ_ned = π/2 − ψ_enu (heading from north, clockwise).

>>> enu_to_ned([1.0, 2.0, 3.0]).tolist()
[2.0, 1.0, -3.0]
>>> round(float(yaw_enu_to_ned(0.0)), 6)   # facing east in ENU is heading 90° in NED
1.570796
"""

from __future__ import annotations

import math

import numpy as np

#: ENU → NED (and NED → ENU) as a matrix.
T_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: FLU → FRD (and back).
T_FLU_FRD = np.diag([1.0, -1.0, -1.0])
_S = math.sqrt(0.5)
_Q_T = np.array([0.0, _S, _S, 0.0])
_Q_F = np.array([0.0, 1.0, 0.0, 0.0])


def enu_to_ned(v) -> np.ndarray:
    """World vectors (..., 3) ENU → NED (positions, velocities, accelerations)."""
    v = np.asarray(v, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


ned_to_enu = enu_to_ned


def flu_to_frd(v) -> np.ndarray:
    """Body vectors (..., 3) FLU → FRD (angular rates, body forces)."""
    v = np.asarray(v, dtype=float)
    return np.stack([v[..., 0], -v[..., 1], -v[..., 2]], axis=-1)


frd_to_flu = flu_to_frd


def quat_multiply(a, b) -> np.ndarray:
    """Hamilton product a ⊗ b of scalar-first quaternions (..., 4)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def quat_frame_swap(w: float, x: float, y: float, z: float) -> tuple:
    """q_T ⊗ q ⊗ q_F on plain floats, normalised, scalar ≥ 0: the same map as :func:`quat_enu_flu_to_ned_frd` (and its
    inverse) in closed form, for one attitude at telemetry rate: no numpy array is built per call (``tools/bench/bridge.py``
    prints the tick's CPU time).

    With q_T = (0, √½, √½, 0) and q_F = (0, 1, 0, 0) the product is √½ (−(w + z), −(x + y), y − x, z − w).
    Raises ``ValueError`` for a zero or non-finite quaternion."""
    a, b, c, d = -(w + z), -(x + y), y - x, z - w
    n2 = a * a + b * b + c * c + d * d
    if not (n2 > 0.0 and math.isfinite(n2)):
        raise ValueError("zero or non-finite quaternion")
    s = 1.0 / math.sqrt(n2)
    if a < 0.0:
        s = -s
    return a * s, b * s, c * s, d * s


def _canonical(q: np.ndarray) -> np.ndarray:
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def quat_enu_flu_to_ned_frd(q) -> np.ndarray:
    """Attitude body FLU → world ENU (scalar-first, (..., 4)) as body FRD → world NED, unit, qw ≥ 0."""
    return _canonical(quat_multiply(quat_multiply(_Q_T, q), _Q_F))


def quat_ned_frd_to_enu_flu(q) -> np.ndarray:
    """Attitude body FRD → world NED as body FLU → world ENU (the inverse map; both half turns are involutions)."""
    return _canonical(quat_multiply(quat_multiply(_Q_T, q), _Q_F))


def wrap_angle(a):
    """Angle(s) wrapped to [−π, π); a float stays a float (no array round trip at setpoint rate)."""
    if not isinstance(a, float):
        a = np.asarray(a, dtype=float)
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def yaw_enu_to_ned(yaw_rad):
    """Yaw about ENU z (from x east, counter-clockwise) → PX4 yaw about NED z (from north, clockwise), wrapped."""
    return wrap_angle(0.5 * math.pi - (yaw_rad if isinstance(yaw_rad, float) else np.asarray(yaw_rad, dtype=float)))


yaw_ned_to_enu = yaw_enu_to_ned   # the map is its own inverse (as ENU ↔ NED)


def yaw_rate_enu_to_ned(rate_rad_s):
    """Yaw rate (about up) → PX4 yaw rate (about down)."""
    return -np.asarray(rate_rad_s, dtype=float)


yaw_rate_ned_to_enu = yaw_rate_enu_to_ned
