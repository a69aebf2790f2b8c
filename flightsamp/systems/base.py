"""The :class:`System` object: everything that differs between robots, in one place.

A System is a robot + controller pair as the rest of flightsamp sees it: the sensitivity kernel spec (model and
controller, :mod:`flightsamp.sensitivity.models`), the parameter and gain dataclasses, the layouts of the state,
controller state, input and desired trajectory (:mod:`flightsamp.layout`), the initial-state offsets that may be
uncertain, the uncertain sources and their presets, the input limits and units, the dimension of the world the robot
moves in, its steering method and its simulator, the success radius at the goal, and the hooks the closed loop
(:class:`~flightsamp.sensitivity.closed_loop.ClosedLoop`) calls where robots differ: kernel options, the initial state
on a desired sample and the check of initial states. Every System is registered in :mod:`flightsamp.systems.registry`;
code looks it up with :func:`~flightsamp.systems.registry.get_system` instead of comparing system names.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from flightsamp.layout import Layout
from flightsamp.sensitivity.closed_loop import ClosedLoop
from flightsamp.sensitivity.integrators import DEFAULT_INTEGRATOR


@dataclass(frozen=True)
class System:
    """A robot/controller pair (see the module docstring).

    Attributes
    ----------
    name : str                     the mission and plan files' ``system`` value.
    spec : KernelSpec              closed-loop model of the sensitivity kernels.
    params_type, gains_type : type  parameter (``QuadrotorParams`` …) and gain (``LeeGains`` …) dataclasses.
    state_layout, controller_layout, input_layout, desired_layout : Layout (controller_layout None without a state).
    initial_offsets : dict         initial-state offset name -> ("add", state index) or ("rot", body axis).
    uncertain_sources : tuple      names a mission may make uncertain (model parameters and initial offsets).
    default_uncertainty : callable  params -> UncertainParameters, the default ranges.
    uncertainty_presets : dict     preset name -> callable(params) -> UncertainParameters.
    default_gains : dict           gain name -> default value: a tuple (one value per axis) or a float.
    input_names : tuple; input_unit : str; default_input_limits : (lo, hi) per input, in input_unit.
    nonnegative_inputs : bool      inputs that cannot be negative (squared rotor speeds).
    dim : int                      dimension of the world positions (bounds, obstacles): 3 or 2 (planar).
    steering_kind : str            the steering method of its missions (``SteeringSpec.kind``).
    steering_factory : callable    mission -> :class:`~flightsamp.steering.base.Steering` of that mission.
    segment_steering_factory : callable  a plan segment's ``limits`` -> the untruncated
                                   :class:`~flightsamp.steering.base.Steering` that rebuilds its segments
                                   (:meth:`~flightsamp.steering.base.Steering.rebuild`).
    state_space_factory : callable  () -> :class:`~flightsamp.planning.spaces.StateSpace` of the planners' tree states
                                   (states the steering connects).
    supports_perch : bool          whether a perch (and so rings, §6.3.2) can be mounted.
    has_hold : bool                whether the robot can stop and hold at the goal (a DFL controller cannot).
    simulator_ref : str            ``"module:Class"`` of its simulator in the ``sim`` package, imported by ``sim`` only
                                   (no module of flightsamp outside its CLI imports ``sim``).
    desired_state_reader : callable  mission-file state table -> (q_d in desired_layout, heading/yaw rad).
    pose_of_desired : callable     (q_d, heading rad, params) -> (position (3,) m, quaternion (qw, qx, qy, qz)), world ENU.
    goal_tolerance_m : float       default success radius at the goal of a Monte Carlo validation, m.
    kernel_options : callable      (nominal params, uncertain names) -> the kernel spec's options, a tuple of
                                   (name, value) pairs (() for the plain model).
    state_from_desired : callable  (q_d (n_d,), nominal params) -> (q (n_q,), ξ (n_ξ,)): the closed loop's state on a
                                   desired sample (a tree root); ValueError (one line) where none exists.
    check_initial_states : callable  s (B, n_q + n_ξ) stacked [q, ξ] -> None; ValueError (one line) for states the
                                   kernels cannot start from (zero quaternion, singular controller state).
    """

    name: str
    spec: object
    params_type: type
    gains_type: type
    state_layout: Layout
    controller_layout: Layout | None
    input_layout: Layout
    desired_layout: Layout
    initial_offsets: dict
    uncertain_sources: tuple[str, ...]
    default_uncertainty: Callable
    uncertainty_presets: dict
    default_gains: dict
    input_names: tuple[str, ...]
    input_unit: str
    default_input_limits: tuple[float, float]
    nonnegative_inputs: bool
    dim: int
    steering_kind: str
    steering_factory: Callable
    supports_perch: bool
    has_hold: bool
    simulator_ref: str
    desired_state_reader: Callable
    pose_of_desired: Callable
    goal_tolerance_m: float
    kernel_options: Callable
    state_from_desired: Callable
    check_initial_states: Callable
    state_space_factory: Callable = field(repr=False)
    segment_steering_factory: Callable = field(repr=False)

    @property
    def planar(self) -> bool:
        """Whether the robot moves in the plane z = 0 (collision checks in 2-D)."""
        return self.dim == 2

    def gains_from_arrays(self, gains: dict[str, np.ndarray]):
        """The gains dataclass from a mission's gain arrays (one value per axis, or one value for a scalar gain)."""
        kw = {}
        for k, v in gains.items():
            kw[k] = tuple(float(x) for x in v) if isinstance(self.default_gains[k], tuple) else float(v[0])
        return self.gains_type(**kw)

    def closed_loop(self, uncertainty=None, nominal=None, gains=None, integrator: str = DEFAULT_INTEGRATOR,
                    substeps: int = 1):
        """The :class:`~flightsamp.sensitivity.closed_loop.ClosedLoop` of this system (p, δp, nominal parameters and
        gains default to the thesis's: ``default_uncertainty()``, ``params_type()``, ``gains_type()``; the integrator to
        :data:`~flightsamp.sensitivity.closed_loop.DEFAULT_INTEGRATOR`)."""
        return ClosedLoop(self, uncertainty or self.default_uncertainty(), nominal or self.params_type(),
                          gains or self.gains_type(), integrator, substeps)
