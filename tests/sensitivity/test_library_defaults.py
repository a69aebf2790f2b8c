"""Defaults stated once: the library's tube integrator and g."""

import inspect

import pytest

from flightsamp.calibration.gains import identify_gains
from flightsamp.control import lee
from flightsamp.dynamics.params import GRAVITY_M_S2, QuadrotorParams
from flightsamp.logs import conformance
from flightsamp.optimize import aoptim
from flightsamp.planning import registry
from flightsamp.planning.base import Problem, flat_states
from flightsamp.sensitivity import closed_loop
from flightsamp.systems.diff_drive import diff_drive_dfl
from flightsamp.systems.quadrotor import quadrotor_lee
from flightsamp.worlds import rings


@pytest.mark.parametrize("fn", [quadrotor_lee, diff_drive_dfl, Problem.from_mission, aoptim.base_problem])
def test_library_entry_points_default_to_the_library_integrator(fn):
    assert inspect.signature(fn).parameters["integrator"].default == closed_loop.LIBRARY_INTEGRATOR == "euler"


def test_closed_loop_and_conformance_use_the_library_integrator():
    cl = quadrotor_lee()
    assert cl.integrator == closed_loop.LIBRARY_INTEGRATOR
    assert inspect.signature(conformance.flight_tubes).parameters["integrator"].default is None


def test_the_plan_cli_default_is_its_own_role():
    assert registry.default_integrator("sarrt") == registry.DEFAULT_INTEGRATOR == "rk4"
    assert registry.DEFAULT_INTEGRATOR in closed_loop.INTEGRATORS


@pytest.mark.parametrize("fn", [flat_states, lee.desired_rotation, rings.ring_waypoint, rings.perch_tip_from_desired,
                                identify_gains])
def test_every_default_g_is_the_one_constant(fn):
    assert inspect.signature(fn).parameters["g"].default is GRAVITY_M_S2


def test_quadrotor_params_g():
    assert QuadrotorParams().g == GRAVITY_M_S2 == 9.81
