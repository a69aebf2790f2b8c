"""The quadrotor with the geometric (Lee) controller and kinospline steering (thesis §4.1.5.2, §6.2.1): its
:class:`~flightsamp.systems.base.System` :data:`QUADROTOR` and the closed-loop builder :func:`quadrotor_lee`."""

from __future__ import annotations

import numpy as np

from flightsamp.control.lee import LeeGains, desired_rotation
from flightsamp.dynamics.params import (
    QUADROTOR_DISTURBANCE_NAMES,
    QUADROTOR_UNCERTAIN_SOURCES,
    QuadrotorParams,
    UncertainParameters,
    chapter4_uncertainty,
    chapter6_uncertainty,
)
from flightsamp.dynamics.quadrotor import quaternion_from_matrix
from flightsamp.layout import QUADROTOR_DESIRED, QUADROTOR_INPUT, QUADROTOR_STATE
from flightsamp.sensitivity.closed_loop import DEFAULT_INTEGRATOR, ClosedLoop
from flightsamp.sensitivity.models import QUADROTOR_LEE
from flightsamp.systems.base import System

#: Kinospline axes in the order of the limits' rows and of the steering states.
KINOSPLINE_AXES = ("x", "y", "z", "yaw")

_OFFSETS = {
    **{n: ("add", i) for i, n in enumerate(("x0", "y0", "z0", "vx0", "vy0", "vz0"))},
    **{n: ("rot", i) for i, n in enumerate(("roll0", "pitch0", "yaw0"))},
    **{n: ("add", 10 + i) for i, n in enumerate(("wx0", "wy0", "wz0"))},
}


def _read_state(t) -> tuple[np.ndarray, float]:
    """A ``[start]``/``[goal]``/``[[list_d]]`` table: position, velocity, acceleration (ENU), yaw and yaw rate."""
    pos = t.vector("pos_m", 3, unit="m")
    vel = t.vector("vel_m_s", 3, default=[0.0, 0.0, 0.0], unit="m/s")
    acc = t.vector("acc_m_s2", 3, default=[0.0, 0.0, 0.0], unit="m/s^2")
    yaw = t.number("yaw_rad", default=0.0, unit="rad")
    yaw_rate = t.number("yaw_rate_rad_s", default=0.0, unit="rad/s")
    return np.concatenate([pos, vel, acc, [yaw, yaw_rate]]), yaw


def _pose(q_d: np.ndarray, heading_rad: float, params: QuadrotorParams) -> tuple[np.ndarray, np.ndarray]:
    """Position and the attitude that produces the desired acceleration with the desired yaw (differential flatness)."""
    from flightsamp.worlds.geometry import matrix_to_quat

    s = QUADROTOR_DESIRED
    R = desired_rotation(q_d[s["acc"]], float(q_d[s["yaw"]][0]), params.g)
    return q_d[s["pos"]].copy(), matrix_to_quat(R)


def _steering(mission):
    """Kinospline steering with the mission's limits, truncated at ``max_local_length`` s, planar at a fixed altitude."""
    from flightsamp.steering.kinospline import KinosplineSteering

    limits = np.ascontiguousarray([mission.steering.limits[a] for a in KINOSPLINE_AXES], dtype=float)
    return KinosplineSteering(limits, max_duration=mission.planner.max_local_length, yaw_axis=3,
                              planar=mission.planner.fixed_altitude_m is not None)


def _segment_steering(limits):
    """Kinospline steering with a plan segment's (4, 4) limits (v, a, j, s), untruncated."""
    from flightsamp.steering.kinospline import KinosplineSteering

    return KinosplineSteering(limits, max_duration=None)


def quadrotor_lee(
    uncertainty: UncertainParameters | None = None,
    nominal: QuadrotorParams | None = None,
    gains: LeeGains | None = None,
    integrator: str = DEFAULT_INTEGRATOR,
    substeps: int = 1,
) -> ClosedLoop:
    """Quadrotor + Lee controller; defaults: Chapter 6 uncertainty and gains (§6.2.1)."""
    return QUADROTOR.closed_loop(uncertainty, nominal, gains, integrator, substeps)


def _state_space():
    from flightsamp.planning.spaces import KinosplineSpace

    return KinosplineSpace()


def quadrotor_state_from_desired(qd0: np.ndarray, params: QuadrotorParams) -> np.ndarray:
    """The quadrotor state (13,) on a desired sample: position and velocity as desired, attitude from the
    differential flatness (thrust along a_d + g e₃, yaw ψ_d: :func:`~flightsamp.control.lee.desired_rotation`),
    zero angular velocity."""
    L = QUADROTOR_DESIRED
    R = desired_rotation(qd0[L["acc"]], float(qd0[L["yaw"]][0]), params.g)
    q = np.zeros(QUADROTOR_STATE.size)
    q[QUADROTOR_STATE["pos"]] = qd0[L["pos"]]
    q[QUADROTOR_STATE["vel"]] = qd0[L["vel"]]
    q[QUADROTOR_STATE["quat"]] = quaternion_from_matrix(R)
    return q


def _kernel_options(nominal: QuadrotorParams, names) -> tuple:
    """The disturbance terms of the model (external force and torque) when the nominal has any or one is uncertain."""
    if nominal.has_disturbances or any(n in QUADROTOR_DISTURBANCE_NAMES for n in names):
        return (("disturbances", True),)
    return ()


def _state_from_desired(qd0: np.ndarray, nominal: QuadrotorParams) -> tuple[np.ndarray, np.ndarray]:
    """(q, ξ) on a desired sample: :func:`quadrotor_state_from_desired`; the Lee controller has no state."""
    return quadrotor_state_from_desired(qd0, nominal), np.zeros(0)


def _check_initial_states(s0: np.ndarray) -> None:
    """ValueError where a stacked state (B, 13) has a zero quaternion (the attitude is undefined)."""
    if np.min(np.sum(s0[:, QUADROTOR_STATE["quat"]] ** 2, axis=1)) < 1e-18:
        raise ValueError("initial quaternion has zero norm")


QUADROTOR = System(
    name="quadrotor",
    spec=QUADROTOR_LEE,
    params_type=QuadrotorParams,
    gains_type=LeeGains,
    state_layout=QUADROTOR_STATE,
    controller_layout=None,
    input_layout=QUADROTOR_INPUT,
    desired_layout=QUADROTOR_DESIRED,
    initial_offsets=_OFFSETS,
    uncertain_sources=QUADROTOR_UNCERTAIN_SOURCES,
    default_uncertainty=chapter6_uncertainty,
    uncertainty_presets={
        "chapter6": chapter6_uncertainty,
        "chapter4_low": lambda p: chapter4_uncertainty("low", p),
        "chapter4_high": lambda p: chapter4_uncertainty("high", p),
    },
    # thesis §4.1.5.2, §6.2.1
    default_gains={"k_x": (20.0, 20.0, 25.0), "k_v": (9.0, 9.0, 12.0), "k_R": (4.6, 4.6, 0.8), "k_omega": (0.5, 0.5, 0.08)},
    input_names=("u1", "u2", "u3", "u4"),
    input_unit="(rad/s)^2",
    default_input_limits=(0.0, 10000.0),  # squared rotor speeds, §6.2.1
    nonnegative_inputs=True,
    dim=3,
    steering_kind="kinospline",
    steering_factory=_steering,
    segment_steering_factory=_segment_steering,
    supports_perch=True,
    has_hold=True,
    simulator_ref="flightsamp.sim.simulator:Simulator",
    desired_state_reader=_read_state,
    pose_of_desired=_pose,
    goal_tolerance_m=0.10,  # after the hold at the goal
    kernel_options=_kernel_options,
    state_from_desired=_state_from_desired,
    check_initial_states=_check_initial_states,
    state_space_factory=_state_space,
)
