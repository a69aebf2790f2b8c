"""The controllers' plain-float rotation helpers (:mod:`flightsamp.control.rotations`) against scipy."""

import numpy as np

from flightsamp.control.rotations import quaternion_of_axes
from flightsamp.dynamics.quadrotor import quaternion_from_matrix, rotation_matrix


def test_quaternion_of_axes_matches_scipy_on_every_branch():
    rng = np.random.default_rng(4)
    quats = [rng.normal(size=4) for _ in range(200)]
    quats += [np.array(v, float) for v in ([1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0.01, 1, 0.02, 0],
                                           [0.01, 0, 1, 0.03], [0.02, 0, 0.01, 1])]          # half turns: each branch
    for q in quats:
        R = np.array(rotation_matrix(tuple(q / np.linalg.norm(q))))
        mine = np.array(quaternion_of_axes(R[:, 0], R[:, 1], R[:, 2]))
        ref = quaternion_from_matrix(R)
        assert mine[0] >= 0 and abs(np.linalg.norm(mine) - 1) < 1e-12
        assert min(np.abs(mine - ref).max(), np.abs(mine + ref).max()) < 1e-12   # ±q when qw = 0
