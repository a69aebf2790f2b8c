"""Physical limits on fitted ranges: a source that is a positive parameter (mass, inertia, k_f) or the centre of mass
(inside the rotors) gets θ ≤ PHYSICAL_RANGE_SHARE × its distance to that limit, enforced inside the fit (lp and
greedy) and after a margin, and the bound travels through the ranges file.

Synthetic flights: a force source whose unit radius is flat and an inertia source J_z whose unit radius follows the
deviations' shape exactly. Unbounded, the mean-radius optimum explains everything with J_z, at a range above its
nominal value (a rigid body with negative inertia inside the tube); bounded, J_z stops at its bound and the force
covers the rest, still ≥ target on every flight."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flightsamp.calibration.flights import FlightSensitivity
from flightsamp.calibration.model import ranges_file_fields, ranges_from_dict
from flightsamp.calibration.ranges import PHYSICAL_RANGE_SHARE, fit_ranges, physical_range_limits
from flightsamp.calibration.sources import FITTED_PARAMETRIC_SOURCES
from flightsamp.control.lee import LeeGains
from flightsamp.dynamics.params import QuadrotorParams, UncertainParameters

GROUPS = ("f_ext_x", "J_z")
J_Z_NOMINAL = QuadrotorParams().J_z          # kg m²
#: m of position radius on x per kg m² of J_z range at the shape's peak: the deviation (peak 5 cm) needs J_z 0.02
J_GAIN_M = 2.5


def _flight(name: str, rng: np.random.Generator, n: int = 200) -> FlightSensitivity:
    t = np.linspace(0.0, 4.0, n)
    shape = np.sin(np.pi * t / 4.0) ** 2                          # the manoeuvre's bump, 0 at both ends
    dev = np.zeros((n, 3))
    dev[:, 0] = 0.05 * shape * rng.uniform(0.6, 1.0, n) * rng.choice([-1.0, 1.0], n)
    dev[:, 1:] = 0.002 * rng.standard_normal((n, 2))
    unit = np.zeros((2, n, 3))
    unit[0] = 1.0                                                   # m² per N²: 1 m of radius per N, every axis
    unit[1, :, 0] = (J_GAIN_M * shape) ** 2                         # J_z only moves x, along the bump
    return FlightSensitivity(name=name, time_s=t, dev_m=dev, r2_param=np.full((n, 3), 1e-6), r2_unit=unit, groups=GROUPS)


@pytest.fixture(scope="module")
def flights():
    rng = np.random.default_rng(7)
    return [_flight(f"exp{i}/v/Traj_{i}", rng) for i in range(4)]


def test_limits_are_a_share_of_the_distance_to_the_physical_limit():
    p = QuadrotorParams(m=1.5)
    lim = physical_range_limits(("m", "x_cx", "x_cy", "J_x", "J_y", "J_z", "k_f", "f_ext_x"), p)
    assert PHYSICAL_RANGE_SHARE == 0.5
    assert lim == pytest.approx({"m": 0.75, "x_cx": 0.5 * p.l, "x_cy": 0.5 * p.l, "J_x": 0.5 * p.J_x,
                                 "J_y": 0.5 * p.J_y, "J_z": 0.5 * p.J_z, "k_f": 0.5 * p.k_f})
    assert "f_ext_x" not in lim   # a force has no physical limit


def test_unbounded_fit_uses_inertia_as_a_shape_basis_past_its_nominal(flights):
    fit = fit_ranges(flights, 0.95, limits={})
    assert fit.ranges["J_z"] > J_Z_NOMINAL          # the tube holds J_z < 0: no rigid body
    assert fit.ranges["f_ext_x"] < 0.01


@pytest.mark.parametrize("method", ["lp", "greedy"])
def test_the_default_fit_keeps_inertia_within_its_bound_and_the_target(flights, method):
    fit = fit_ranges(flights, 0.95, method=method)
    bound = PHYSICAL_RANGE_SHARE * J_Z_NOMINAL
    assert fit.range_limits == pytest.approx({"J_z": bound})
    assert fit.ranges["J_z"] <= bound * (1 + 1e-9)
    assert min(fit.coverage.values()) >= 0.95      # the force covers what the bounded inertia does not
    assert fit.ranges["f_ext_x"] > 0.01
    # the optimum under the bound, not a clip of the unbounded one: the clipped unbounded ranges miss the target
    free = fit_ranges(flights, 0.95, method=method, limits={})
    clipped = np.minimum(free.theta, [np.inf, bound])
    assert min(f.coverage(clipped) for f in flights) < 0.95


def test_lp_under_the_bound_is_no_worse_than_greedy(flights):
    lp, greedy = fit_ranges(flights, 0.95), fit_ranges(flights, 0.95, method="greedy")
    assert lp.mean_radius_m <= greedy.mean_radius_m * (1 + 1e-3)


@pytest.mark.parametrize("margin", [3.0, "loo", "group-loo"])
def test_a_margin_is_capped_at_the_bound_and_reported(flights, margin):
    fit = fit_ranges(flights, 0.95, margin=margin)
    bound = PHYSICAL_RANGE_SHARE * J_Z_NOMINAL
    assert fit.ranges["J_z"] <= bound * (1 + 1e-9)
    if margin == 3.0:
        base = fit_ranges(flights, 0.95)
        assert fit.ranges["f_ext_x"] == pytest.approx(3.0 * base.ranges["f_ext_x"])
        assert fit.ranges["J_z"] == pytest.approx(bound) and fit.as_dict()["at_range_limit"] == ["J_z"]
    assert min(fit.coverage.values()) >= 0.95


def test_bad_limits_are_refused(flights):
    with pytest.raises(ValueError, match="range limits"):
        fit_ranges(flights, 0.95, limits={"J_z": -1.0})
    with pytest.raises(ValueError, match="physical limits|coverage"):
        fit_ranges([f for f in flights], 0.95, limits={"J_z": 0.0, "f_ext_x": 0.0})


def test_range_limits_travel_through_the_ranges_file(flights, tmp_path):
    fit = fit_ranges(flights, 0.95)
    groups = {"f_ext_x": ("f_ext_x",), "J_z": FITTED_PARAMETRIC_SOURCES["J_z"]}
    empty = UncertainParameters((), np.zeros(0), np.zeros(0))
    report = {**ranges_file_fields(groups, empty, QuadrotorParams(), LeeGains(), 0.05, "rk3"), **fit.as_dict()}
    path = tmp_path / "ranges.json"
    path.write_text(json.dumps(report))
    back = ranges_from_dict(json.loads(path.read_text()), str(path))
    assert back.fit.range_limits == fit.range_limits and back.fit.ranges == fit.ranges
    for bad in ({"J_z": -0.1}, {"J_q": 0.1}, {"J_z": "x"}):
        with pytest.raises(Exception, match="range limits|range_limits"):
            ranges_from_dict({**report, "range_limits": bad}, str(path))
