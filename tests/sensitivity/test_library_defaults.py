"""Defaults stated once: the tube integrator (library and CLI) and g."""

import inspect

import pytest

from flightsamp.calibration.gains import identify_gains
from flightsamp.control import lee
from flightsamp.dynamics.params import GRAVITY_M_S2, QuadrotorParams
from flightsamp.learning.dataset import TRAINING_INTEGRATOR, closed_loop_for
from flightsamp.logs import conformance
from flightsamp.optimize import aoptim
from flightsamp.planning import registry
from flightsamp.planning.base import Problem, flat_states
from flightsamp.sensitivity import closed_loop
from flightsamp.systems import get_system
from flightsamp.systems.diff_drive import diff_drive_dfl
from flightsamp.systems.quadrotor import quadrotor_lee
from flightsamp.worlds import rings


@pytest.mark.parametrize("fn", [quadrotor_lee, diff_drive_dfl, Problem.from_mission, aoptim.base_problem,
                                get_system("quadrotor").closed_loop, get_system("diff_drive").closed_loop])
def test_library_entry_points_default_to_the_one_integrator(fn):
    assert inspect.signature(fn).parameters["integrator"].default is closed_loop.DEFAULT_INTEGRATOR == "rk4"
    assert closed_loop.DEFAULT_INTEGRATOR in closed_loop.INTEGRATORS


def test_closed_loop_and_conformance_use_the_one_integrator():
    assert quadrotor_lee().integrator == diff_drive_dfl().integrator == closed_loop.DEFAULT_INTEGRATOR
    assert inspect.signature(conformance.flight_tubes).parameters["integrator"].default is None  # None: the default
    assert not hasattr(closed_loop, "LIBRARY_INTEGRATOR")


def test_the_cli_default_is_the_library_default():
    assert registry.DEFAULT_INTEGRATOR is closed_loop.DEFAULT_INTEGRATOR
    assert registry.default_integrator("sarrt") == closed_loop.DEFAULT_INTEGRATOR
    # the learned-model planners keep the scheme their model was trained on, named explicitly
    assert registry.default_integrator("deep_sarrt") == TRAINING_INTEGRATOR == closed_loop_for("quadrotor").integrator == "euler"


@pytest.mark.parametrize("argv", [["plan", "missions/window.toml", "-o", "x.json"], ["conformance", "README.md"],
                                  ["tubes"]])
def test_cli_integrator_default_is_the_library_default(argv):
    """Every ``--integrator`` of the CLI resolves to the one default (None: the library's, which is the same)."""
    from flightsamp.cli import build_parser

    parser = build_parser()
    ns = parser.parse_args(argv)
    assert ns.integrator in (None, closed_loop.DEFAULT_INTEGRATOR)


@pytest.mark.parametrize("fn", [flat_states, lee.desired_rotation, rings.ring_waypoint, rings.perch_tip_from_desired,
                                identify_gains])
def test_every_default_g_is_the_one_constant(fn):
    assert inspect.signature(fn).parameters["g"].default is GRAVITY_M_S2


def test_quadrotor_params_g():
    assert QuadrotorParams().g == GRAVITY_M_S2 == 9.81
