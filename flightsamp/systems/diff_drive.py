"""The differential-drive robot with the dynamic feedback linearisation (DFL) controller and Dubins steering
(thesis §3.2.1, §4.1.5.1)."""

from __future__ import annotations

import numpy as np

from flightsamp.control.dfl import DFLGains
from flightsamp.dynamics.params import DIFF_DRIVE_UNCERTAIN_SOURCES, DiffDriveParams, diff_drive_uncertainty
from flightsamp.layout import DIFF_DRIVE_CONTROLLER_STATE, DIFF_DRIVE_DESIRED, DIFF_DRIVE_INPUT, DIFF_DRIVE_STATE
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


def _state_space():
    from flightsamp.planning.spaces import PoseSpace

    return PoseSpace()


def _closed_loop(**kw):
    from flightsamp.sensitivity.closed_loop import diff_drive_dfl

    return diff_drive_dfl(**kw)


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
    supports_perch=False,
    has_hold=False,
    simulator_ref="sim.diff_drive:DiffDriveSimulator",
    desired_state_reader=_read_state,
    pose_of_desired=_pose,
    closed_loop_builder=_closed_loop,
    state_space_factory=_state_space,
)
