"""The closed-loop models of the thesis, as kernel specifications (§3.2).

Each model is ``rhs(s, q_d, p, p_n, k_c, M) -> (ṡ, u)`` with s = [q, ξ]: the plant of
:mod:`flightsamp.dynamics` driven by the controller of :mod:`flightsamp.control`.
"""

from __future__ import annotations

from dataclasses import fields

from flightsamp.control import dfl, lee
from flightsamp.dynamics import diff_drive, quadrotor
from flightsamp.dynamics.params import DiffDriveParams, QuadrotorParams
from flightsamp.sensitivity.kernels import KernelSpec


def quadrotor_lee_rhs(s, qd, p, pn, k, M, disturbances=False):
    """Quadrotor (eq. 3.17) under the Lee controller (eq. 3.24); no controller state.
    ``disturbances`` adds the external force/torque/drag terms (see quadrotor.dynamics)."""
    u = lee.lee_control(s, qd, pn, k, M)
    return quadrotor.dynamics(s, u, p, M, disturbances), u


def diff_drive_dfl_rhs(s, qd, p, pn, k, M):
    """Differential drive (eq. 3.11) under DFL (eq. 3.13-3.14); s = [x, y, θ, ξ_v, ξ_x, ξ_y]."""
    xi_dot, u = dfl.dfl_control(s[0:3], s[3:6], qd, pn, k, M)
    return (*diff_drive.dynamics(s[0:3], u, p, M), *xi_dot), u


QUADROTOR_LEE = KernelSpec(
    name="quadrotor_lee",
    n_state=13,
    n_input=4,
    n_desired=11,
    param_fields=tuple(f.name for f in fields(QuadrotorParams)),
    n_gains=12,
    rhs=quadrotor_lee_rhs,
    source_files=(quadrotor.__file__, lee.__file__, __file__),
    unit_block=(6, 10),
)

DIFF_DRIVE_DFL = KernelSpec(
    name="diff_drive_dfl",
    n_state=6,
    n_input=2,
    n_desired=6,
    param_fields=tuple(f.name for f in fields(DiffDriveParams)),
    n_gains=3,
    rhs=diff_drive_dfl_rhs,
    source_files=(diff_drive.__file__, dfl.__file__, __file__),
    singular_index=3,
)
