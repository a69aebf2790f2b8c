"""The differential-drive robot with the dynamic feedback linearisation (DFL) controller and Dubins steering
(thesis §3.2.1, §4.1.5.1): its :class:`~flightsamp.systems.base.System` :data:`DIFF_DRIVE` and the closed-loop builder
:func:`diff_drive_dfl`."""

from __future__ import annotations

import math

import numpy as np

from flightsamp.control.dfl import DFLGains
from flightsamp.dynamics.params import (
    DIFF_DRIVE_UNCERTAIN_SOURCES,
    DiffDriveParams,
    UncertainParameters,
    diff_drive_uncertainty,
)
from flightsamp.layout import DIFF_DRIVE_CONTROLLER_STATE, DIFF_DRIVE_DESIRED, DIFF_DRIVE_INPUT, DIFF_DRIVE_STATE
from flightsamp.sensitivity.closed_loop import DEFAULT_INTEGRATOR, ClosedLoop
from flightsamp.sensitivity.models import DIFF_DRIVE_DFL
from flightsamp.systems.base import System


def _read_state(t) -> tuple[np.ndarray, float]:
    """A ``[start]``/``[goal]``/``[[list_d]]`` table: planar position, velocity, acceleration and the heading."""
    pos = t.vector("pos_m", 2, unit="m")
    vel = t.vector("vel_m_s", 2, default=[0.0, 0.0], unit="m/s")
    acc = t.vector("acc_m_s2", 2, default=[0.0, 0.0], unit="m/s^2")
    heading = t.number("heading_rad", default=0.0, unit="rad")
    return np.concatenate([pos, vel, acc]), heading


def _pose(q_d: np.ndarray, heading_rad: float, params) -> tuple[np.ndarray, np.ndarray]:
    """The robot stands on z = 0, turned by its heading about z."""
    from flightsamp.worlds.geometry import yaw_quat

    return np.array([q_d[0], q_d[1], 0.0]), yaw_quat(heading_rad)


def _steering(mission):
    """Dubins steering with the mission's turning radius and speed, truncated at ``max_local_length`` m."""
    from flightsamp.steering.dubins import DubinsSteering

    return DubinsSteering(float(mission.steering.turning_radius_m), float(mission.steering.speed_m_s),
                          max_length=float(mission.planner.max_local_length))


def _segment_steering(limits):
    """Dubins steering with a plan segment's limits [ρ m, v_magn m/s], untruncated."""
    from flightsamp.steering.dubins import DubinsSteering

    return DubinsSteering(float(limits[0]), float(limits[1]), max_length=None)


def diff_drive_dfl(
    uncertainty: UncertainParameters | None = None,
    nominal: DiffDriveParams | None = None,
    gains: DFLGains | None = None,
    integrator: str = DEFAULT_INTEGRATOR,
    substeps: int = 1,
) -> ClosedLoop:
    """Differential drive + DFL controller; defaults of §4.1.5.1."""
    return DIFF_DRIVE.closed_loop(uncertainty, nominal, gains, integrator, substeps)


def _state_space():
    from flightsamp.planning.spaces import PoseSpace

    return PoseSpace()


def diff_drive_state_from_desired(qd0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Diff-drive state on a desired sample: (q = [x, y, θ] (m, m, rad), ξ = [ξ_v, 0, 0]) with the heading and the
    speed state ξ_v (m/s) from the desired velocity; ValueError at zero desired speed."""
    L = DIFF_DRIVE_DESIRED
    v = np.asarray(qd0[L["vel"]])
    speed = float(np.linalg.norm(v))
    if speed < 1e-9:
        raise ValueError("the DFL controller needs a non-zero desired speed at the start (singular at rest)")
    return np.array([qd0[0], qd0[1], math.atan2(v[1], v[0])]), np.array([speed, 0.0, 0.0])


def _kernel_options(nominal: DiffDriveParams, names) -> tuple:
    """The DFL model has no options."""
    return ()


def _state_from_desired(qd0: np.ndarray, nominal: DiffDriveParams) -> tuple[np.ndarray, np.ndarray]:
    """(q, ξ) on a desired sample: :func:`diff_drive_state_from_desired` (the nominal parameters do not enter)."""
    return diff_drive_state_from_desired(qd0)


def _check_initial_states(s0: np.ndarray) -> None:
    """ValueError where a stacked state (B, 6) has a zero speed state ξ_v (the DFL law divides by it)."""
    if np.min(np.abs(s0[:, DIFF_DRIVE_STATE.size])) < 1e-9:
        raise ValueError("DFL needs a non-zero initial speed state xi_v (the law is singular at 0)")


DIFF_DRIVE = System(
    name="diff_drive",
    spec=DIFF_DRIVE_DFL,
    params_type=DiffDriveParams,
    gains_type=DFLGains,
    state_layout=DIFF_DRIVE_STATE,
    controller_layout=DIFF_DRIVE_CONTROLLER_STATE,
    input_layout=DIFF_DRIVE_INPUT,
    desired_layout=DIFF_DRIVE_DESIRED,
    initial_offsets={"x0": ("add", 0), "y0": ("add", 1), "theta0": ("add", 2)},
    uncertain_sources=DIFF_DRIVE_UNCERTAIN_SOURCES,
    default_uncertainty=diff_drive_uncertainty,
    uncertainty_presets={"diff_drive": diff_drive_uncertainty},
    default_gains={"k_p": 1.5, "k_v": 8.0, "k_i": 0.2},  # §4.1.5.1
    input_names=("w_r", "w_l"),
    input_unit="rad/s",
    default_input_limits=(-60.0, 60.0),  # wheel speeds, §4.1.5.1
    nonnegative_inputs=False,
    dim=2,
    steering_kind="dubins",
    steering_factory=_steering,
    segment_steering_factory=_segment_steering,
    supports_perch=False,
    has_hold=False,
    simulator_ref="flightsamp.sim.diff_drive:DiffDriveSimulator",
    desired_state_reader=_read_state,
    pose_of_desired=_pose,
    goal_tolerance_m=0.25,  # about half the robot's length: the DFL controller lags its Dubins reference by up to 0.2 m
    kernel_options=_kernel_options,
    state_from_desired=_state_from_desired,
    check_initial_states=_check_initial_states,
    state_space_factory=_state_space,
)
