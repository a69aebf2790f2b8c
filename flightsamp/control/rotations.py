"""Rotation helpers the controllers run once per tick on plain floats (no NumPy, no scipy): the attitude quaternion
of a desired body frame given by its axes, as the Lee outer loop (:func:`flightsamp.control.lee.lee_outer`) and the
PX4-like position cascade produce it. Quaternions are scalar first (qw, qx, qy, qz), rotating body FLU vectors into
world ENU, as :data:`flightsamp.layout.QUADROTOR_STATE`; and the test of whether a measured pose is one.
"""

from __future__ import annotations

import math


def quaternion_of_axes(b1, b2, b3) -> tuple:
    """Scalar-first unit quaternion (qw ≥ 0) of the rotation with columns b1, b2, b3 (body axes in the world), on plain
    floats: Shepperd's method (the largest of 1 + tr R, 1 + 2 R_ii − tr R taken under the root, so no division by a
    small number). The same numbers as :func:`~flightsamp.dynamics.quadrotor.quaternion_from_matrix` (scipy; tested)
    without scipy's per-call overhead, so it fits in the bridge's 250 Hz tick and the SIL vehicle's position cascade
    (:mod:`flightsamp.sim.sitl.px4_control`)."""
    r00, r10, r20 = b1
    r01, r11, r21 = b2
    r02, r12, r22 = b3
    tr = r00 + r11 + r22
    if tr >= r00 and tr >= r11 and tr >= r22:
        s4 = 2.0 * math.sqrt(max(1.0 + tr, 0.0))
        w, x, y, z = 0.25 * s4, (r21 - r12) / s4, (r02 - r20) / s4, (r10 - r01) / s4
    elif r00 >= r11 and r00 >= r22:
        s4 = 2.0 * math.sqrt(max(1.0 + 2.0 * r00 - tr, 0.0))
        w, x, y, z = (r21 - r12) / s4, 0.25 * s4, (r01 + r10) / s4, (r02 + r20) / s4
    elif r11 >= r22:
        s4 = 2.0 * math.sqrt(max(1.0 + 2.0 * r11 - tr, 0.0))
        w, x, y, z = (r02 - r20) / s4, (r01 + r10) / s4, 0.25 * s4, (r12 + r21) / s4
    else:
        s4 = 2.0 * math.sqrt(max(1.0 + 2.0 * r22 - tr, 0.0))
        w, x, y, z = (r10 - r01) / s4, (r02 + r20) / s4, (r12 + r21) / s4, 0.25 * s4
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0.0:
        n = -n
    return w / n, x / n, y / n, z / n


#: A motion-capture quaternion is a unit quaternion to rounding (the thesis's OptiTrack logs: |‖q‖ − 1| < 1e-6); a
#: pose whose quaternion norm is farther from 1 than this is not a pose (a drop-out is logged as (0, 0, 0), (0, 0, 0, 0)).
QUAT_NORM_TOLERANCE = 1e-2


def pose_is_valid(pos, quat_wxyz) -> bool:
    """Whether one pose (position 3 m, quaternion 4 scalar-first) is a pose, on plain floats: every value finite and the
    quaternion's norm within :data:`QUAT_NORM_TOLERANCE` of 1 (a drop-out, (0, 0, 0) with (0, 0, 0, 0), or a NaN is
    not). :func:`flightsamp.logs.flight.valid_pose_mask` judges arrays the same way; the mocap sources and the replay
    hand out only poses."""
    try:
        vals = [float(v) for v in pos] + [float(v) for v in quat_wxyz]
    except (TypeError, ValueError):
        return False
    if len(vals) != 7 or not all(math.isfinite(v) for v in vals):
        return False
    return abs(math.sqrt(sum(v * v for v in vals[3:])) - 1.0) <= QUAT_NORM_TOLERANCE
