"""``validate --ranges`` draws the calibrated model: every source of the ranges file that the SIL quadrotor represents
(constant forces, drag, initial-state offsets, the fitted mass, CoM and inertia) in the file's ellipsoid, from the hover
equilibrium its settled sources hold, judged against the calibrated tubes (first order: inside, the draws ×1.5 not)."""

from __future__ import annotations

import numpy as np
import pytest
from flightsamp.sim.monte_carlo import MonteCarloConfig, run_monte_carlo
from sim_plans import window_problem

from flightsamp.calibration.model import ranges_file_fields, ranges_from_dict
from flightsamp.calibration.sources import FITTED_PARAMETRIC_SETTLED, PAYLOAD_SOURCES, SETTLED_SOURCES, no_parametric, with_fitted_parametric
from flightsamp.cli.validate import calibrated_draws, calibrated_problem
from flightsamp.control.lee import LeeGains
from flightsamp.dynamics.params import QuadrotorParams

GROUPS, SETTLED = with_fitted_parametric(PAYLOAD_SOURCES, SETTLED_SOURCES)
#: a ``--parametric fitted`` model of the shape calibrate writes (SI units: N, N s/m, m, m/s, rad, kg, kg m²)
FITTED = {"f_ext_x": 0.6, "f_ext_y": 0.5, "f_ext_z": 0.3, "c_drag": 0.25, "x0": 0.01, "y0": 0.0, "z0": 0.0, "vx0": 0.0,
          "vy0": 0.02, "vz0": 0.0, "roll0": 0.0, "pitch0": 0.0, "m": 0.08, "x_cx": 0.015, "x_cy": 0.0, "J_x": 0.002,
          "J_y": 0.002, "J_z": 0.3, "ring_mass_kg": 0.01}


def _model(ranges: dict, delay_s: float = 0.0):
    d = ranges_file_fields(GROUPS, no_parametric(), QuadrotorParams(), LeeGains(), 0.05, "rk4")
    d.update(ranges={g: float(ranges.get(g, 0.0)) for g in GROUPS}, settled=list(SETTLED), reference_delay_s=delay_s,
             target_coverage=0.95, coverage={}, parametric_coverage={})
    return ranges_from_dict(d)


@pytest.fixture(scope="module")
def window():
    return window_problem(with_tubes=False)


def _report(problem, rollouts=64, seed=0):
    return run_monte_carlo(problem, rollouts, seed, config=MonteCarloConfig(check_collisions=False), executor="serial")


def test_the_draws_are_the_calibrated_sources_the_sil_represents():
    cd = calibrated_draws(_model(FITTED, delay_s=0.02), QuadrotorParams())
    assert set(cd.uncertainty.names) == {g for g, v in FITTED.items() if v} - {"J_z", "ring_mass_kg"}
    assert cd.uncertainty.delta[cd.uncertainty.names.index("f_ext_x")] == 0.6
    assert set(cd.undrawn) == {"J_z", "ring_mass_kg", "reference_delay_s"}     # J_z ± 0.3 > 0.007: no rigid body
    assert cd.settled == ("f_ext_x", "f_ext_y", "f_ext_z", "m", "x_cx") and cd.mirrored == ("c_drag",)
    assert set(FITTED_PARAMETRIC_SETTLED) - {"x_cy"} <= set(cd.settled)


#: a model whose settled forces and mass dominate the position (three sources, one per axis): a draw's worst ratio is
#: its largest relative source, so draws ×1.5 leave the tubes in about half of the rollouts
FEW = {"f_ext_x": 0.6, "f_ext_y": 0.5, "m": 0.08}


@pytest.mark.parametrize("ranges", [FITTED, FEW], ids=["fitted", "forces_and_mass"])
def test_rollouts_drawn_from_the_calibrated_model_stay_in_its_tubes_and_wider_draws_do_not(window, ranges):
    model = _model(ranges)
    rep = _report(calibrated_problem(window, model))
    assert rep["uncertainty"] == pytest.approx({n: v for n, v in ranges.items() if v and n not in ("J_z", "ring_mass_kg")})
    assert rep["tube_coverage"] >= 0.95 and rep["worst_tube_ratio"] <= 1.1 and not rep.warnings   # first order: inside
    assert rep["worst_tube_ratio"] > 0.5
    wide = _report(calibrated_problem(window, model, scale=1.5))
    assert wide.warnings and wide["worst_tube_ratio"] > 1.1         # the check can fail: wider draws leave the tubes
    if ranges is FEW:
        assert wide["tube_coverage"] < 0.95


def test_plan_draws_keep_the_plans_uncertainty(window):
    p = calibrated_problem(window, _model(FITTED), draws="plan")
    assert p.uncertainty is window.uncertainty and p.settled == () and p.r_q is not None


#: source → the position axis it moves most (world ENU)
AXIS = {"f_ext_x": 0, "f_ext_y": 1, "f_ext_z": 2, "m": 2, "x0": 0, "y0": 1, "z0": 2, "vx0": 0, "vy0": 1, "vz0": 2,
        "roll0": 1, "pitch0": 0, "x_cx": 0, "x_cy": 1}
SINGLE = {"f_ext_x": 0.5, "f_ext_y": 0.5, "f_ext_z": 0.5, "c_drag": 0.3, "x0": 0.02, "y0": 0.02, "z0": 0.02, "vx0": 0.05,
          "vy0": 0.05, "vz0": 0.05, "roll0": 0.02, "pitch0": 0.02, "m": 0.05, "x_cx": 0.01, "x_cy": 0.01, "J_x": 0.005,
          "J_y": 0.005, "J_z": 0.001}


@pytest.mark.parametrize("source", list(SINGLE))
def test_each_drawn_source_reaches_the_simulator_as_its_tube_says(window, source):
    """One source alone (a 1-D ellipsoid: uniform in ±θ): on the axis its tube moves most, the rollouts spread as far
    as the tube's widest radius and no farther (first order); a settled force moves its own axis and hardly the
    others. (Per sample, a single source's component radius |Π_i| θ passes through 0 where Π_i changes sign, where
    the second-order term is all the deviation: the worst per-sample ratio is no test of one source.)"""
    rep = _report(calibrated_problem(window, _model({source: SINGLE[source]})), rollouts=16)
    assert rep["uncertainty"] == {source: SINGLE[source]}
    dev = rep.deviation_max.max(axis=0)                   # (3,) m, largest |Δx|, |Δy|, |Δz| over rollouts and time
    r = rep.tube.max(axis=0)                              # (3,) m, widest radius per axis
    a = int(np.argmax(r))
    assert 0.5 < dev[a] / r[a] < 1.1, (dev, r)
    if source in AXIS:
        assert a == AXIS[source], r
    if source.startswith("f_ext_"):
        assert np.delete(dev, a).max() < 0.1 * dev[a], dev


def test_draw_from_without_ranges_is_bad_input(tmp_path, capsys):
    from flightsamp import cli

    plan = tmp_path / "plan.json"
    plan.write_text("{}")
    assert cli.main(["validate", str(plan), "--draw-from", "plan"]) == 2
    err = capsys.readouterr().err
    assert "--draw-from needs --ranges" in err and len(err.strip().splitlines()) == 1


def test_a_ranges_closed_loop_other_than_the_plans_is_warned(window):
    from flightsamp.cli.validate import closed_loop_mismatch

    assert closed_loop_mismatch(_model(FEW), window) is None           # window.toml: the thesis's mass and gains
    other = _model(FEW)
    heavier = type(other)(**{**other.__dict__, "nominal": QuadrotorParams(m=1.3), "gains": LeeGains(k_x=(10.0, 10.0, 10.0))})
    why = closed_loop_mismatch(heavier, window)
    assert "nominal mass 1.3 kg vs the plan's 1.113 kg" in why and "gains" in why
