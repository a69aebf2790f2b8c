"""``--ranges RANGES.json`` on conformance, review and validate: the calibrated model that ``calibrate --json`` writes
is rebuilt (ranges, settled forces, reference delay, gains, parametric δp, integrator, step) and its tubes are the
fit's on the flights it was fitted on, for calibrate's default model (``--parametric fitted``) and for the thesis's
parametric floor (``--parametric thesis``); files that are not calibrate results are refused in one line, exit 2."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from flightsamp import cli
from flightsamp.calibration.flights import flight_sensitivity
from flightsamp.calibration.model import RANGES_FORMAT, RangesFileError, load_ranges
from flightsamp.calibration.sources import FITTED_PARAMETRIC_SETTLED, FITTED_PARAMETRIC_SOURCES, SETTLED_SOURCES, SHAPED_SOURCES
from flightsamp.dynamics.params import QuadrotorParams
from flightsamp.logs.genom import read_genom_flight

FLIGHTS = Path(__file__).resolve().parents[2] / "data" / "camp-flights"
#: two of the shared real flights (one fit, ~5 s): the fit's step 0.05 s, its delay 20 ms (not a multiple of 0.05 s)
DIRS = [FLIGHTS / "window" / "RRTstar" / "Traj_0", FLIGHTS / "window" / "SARRTstar" / "Traj_0"]


def _calibrate(tmp_path_factory, *extra):
    if not all(d.is_dir() for d in DIRS):
        pytest.fail(f"the shared real flights are missing under {FLIGHTS}")
    out = tmp_path_factory.mktemp("ranges") / "ranges.json"
    assert cli.main(["calibrate", *map(str, DIRS), "--reference-delays", "0.02", "--no-loo", *extra, "--json", str(out)]) == 0
    return out, json.loads(out.read_text())


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    """calibrate's default model (``--parametric fitted``): its file and its content."""
    return _calibrate(tmp_path_factory)


@pytest.fixture(scope="module")
def fitted_thesis(tmp_path_factory):
    """The thesis's parametric ranges kept as a floor (``--parametric thesis``)."""
    return _calibrate(tmp_path_factory, "--parametric", "thesis")


#: the round trips run on both files: calibrate's default model and the thesis floor
BOTH = pytest.mark.parametrize("which", ["fitted", "fitted_thesis"])


@BOTH
def test_calibrate_writes_what_rebuilds_the_model(which, request):
    path, rep = request.getfixturevalue(which)
    assert rep["format"] == RANGES_FORMAT and rep["version"] == 2 and rep["dt_s"] == 0.05 and rep["integrator"] == "rk3"
    assert rep["gains"]["k_x"] == [20.0, 20.0, 25.0]
    model = load_ranges(path)
    assert model.fit.ranges == rep["ranges"] and model.fit.reference_delay_s == 0.02
    assert model.nominal.m == rep["nominal_mass_kg"]
    if which == "fitted_thesis":   # the thesis's δp, kept as the floor of every tube
        assert rep["parametric_sources"] == "thesis" and rep["parametric"]["names"][0] == "m"
        assert model.parametric.names == tuple(rep["parametric"]["names"])
        assert model.fit.settled == SETTLED_SOURCES and model.groups == SHAPED_SOURCES
    else:   # the default: no parametric floor, the thesis's parametric sources fitted groups (mass and CoM settled)
        assert rep["parametric_sources"] == "fitted" and rep["parametric"] == {"names": [], "nominal": [], "delta": []}
        assert model.parametric.names == ()
        assert model.groups == {**SHAPED_SOURCES, **FITTED_PARAMETRIC_SOURCES}
        assert model.fit.settled == (*SETTLED_SOURCES, *FITTED_PARAMETRIC_SETTLED)
        # positive parameters within half their nominal value, the CoM within half the arm length (physical_range_limits)
        nom = QuadrotorParams(m=rep["nominal_mass_kg"])
        assert rep["range_limits"] == pytest.approx({**{n: 0.5 * getattr(nom, n) for n in ("m", "J_x", "J_y", "J_z")},
                                                     "x_cx": 0.5 * nom.l, "x_cy": 0.5 * nom.l})
        assert all(rep["ranges"][g] <= x * (1 + 1e-9) for g, x in rep["range_limits"].items())
        assert model.fit.range_limits == rep["range_limits"]
    assert set(rep["ranges"]) == set(model.groups)
    # the report's parametric column is the thesis's parametric tubes alone either way
    assert rep["parametric_coverage_on_time"] == request.getfixturevalue("fitted_thesis")[1]["parametric_coverage_on_time"]
    assert max(rep["parametric_coverage_on_time"].values()) < 0.95 <= min(rep["coverage"].values())


@BOTH
def test_the_loaded_models_tubes_are_the_fits_radii_on_its_flights(which, request):
    """Round trip through the file: the engine's tubes of the loaded model equal the radii the fit was made with."""
    path, rep = request.getfixturevalue(which)
    model = load_ranges(path)
    theta = model.fit.theta
    for d in DIRS:
        flight = read_genom_flight(d)
        sens = flight_sensitivity(flight, model.gains, model.nominal, model.parametric, groups=model.groups,
                                  settled=model.fit.settled, dt_s=0.05, reference_delay_s=0.02)
        res, _ = model.tubes(flight.desired)
        m = (res.time_s >= flight.mocap.time_s[0]) & (res.time_s <= flight.mocap.time_s[-1])
        np.testing.assert_allclose(res.r_q[m, :3], sens.radii(theta), rtol=1e-9, atol=1e-12)
        assert sens.coverage(theta) == pytest.approx(rep["coverage"][flight.name], abs=1e-12)


@BOTH
def test_conformance_with_ranges_reproduces_the_fits_coverage(which, request, tmp_path, capsys):
    path, rep = request.getfixturevalue(which)
    for d in DIRS:
        out = tmp_path / "c.json"
        assert cli.main(["conformance", str(d), "--ranges", str(path), "--json", str(out)]) == 0
        c = json.loads(out.read_text())
        cal = c["settings"]["calibrated"]
        name = c["flight"]
        # calibrate's measure (mocap at the tube samples) exactly, the per-mocap-sample share close to it
        assert cal["share_inside_all_at_tube_samples"] == pytest.approx(rep["coverage"][name], abs=1e-12)
        assert abs(c["share_inside_all"] - rep["coverage"][name]) <= 0.03, (c["share_inside_all"], rep["coverage"][name])
        assert cal["reference_delay_s"] == 0.02 and c["tube_source"].startswith("calibrated")
        # the thesis's parametric tubes alone cover much less of these flights
        assert cli.main(["conformance", str(d), "--delta-p", "chapter6", "--integrator", "rk3", "--json", str(out)]) == 0
        assert json.loads(out.read_text())["share_inside_all"] < rep["coverage"][name] - 0.15
    assert "calibrate's measure" in capsys.readouterr().out


def _scalars(rrd, entity):
    import rerun.chunk as rc

    chunks = [c for c in rc.RrdReader(rrd).store().stream().to_chunks() if c.entity_path == entity and not c.is_static]
    rb = [c.to_record_batch() for c in chunks]
    t = np.concatenate([b.column("t").cast("int64").to_numpy() for b in rb]) * 1e-9
    v = np.concatenate([np.array([x[0] for x in b.column("Scalars:scalars").to_pylist()]) for b in rb])
    return t[np.argsort(t)], v[np.argsort(t)]


@BOTH
def test_review_with_ranges_shows_the_calibrated_tubes(which, request, tmp_path):
    path, _ = request.getfixturevalue(which)
    model = load_ranges(path)
    flight = read_genom_flight(DIRS[0])
    res, _ = model.tubes(flight.desired)
    rrd = tmp_path / "cal.rrd"
    assert cli.main(["review", str(DIRS[0]), "--ranges", str(path), "-o", str(rrd)]) == 0
    for i, ax in enumerate("xyz"):
        t, r = _scalars(rrd, f"/error/{ax}/upper")
        np.testing.assert_allclose(t, res.time_s, atol=1e-6)
        np.testing.assert_allclose(r, res.r_q[:, i], rtol=1e-9)
    plain = tmp_path / "plain.rrd"
    assert cli.main(["review", str(DIRS[0]), "-o", str(plain)]) == 0
    assert _scalars(plain, "/error/x/upper")[1].max() != pytest.approx(res.r_q[:, 0].max(), rel=1e-3)


@pytest.fixture(scope="module")
def plan_path(tmp_path_factory):
    out = tmp_path_factory.mktemp("plan") / "window.json"
    assert cli.main(["plan", "missions/window.toml", "--planner", "sarrt", "--seed", "0", "--max-iterations", "400", "-q",
                     "-o", str(out)]) == 0
    return out


@BOTH
def test_validate_with_ranges_judges_coverage_against_the_calibrated_tubes(which, request, plan_path, tmp_path, capsys):
    """The fit's delay (20 ms) does not divide the plan's step (50 ms): the tubes come from the plan's segments
    resampled at 10 ms, delayed, then at the fit's step: on the plan's samples."""
    from flightsamp.cli.validate import calibrated_problem, problem_from_plan
    from flightsamp.planning.plan_file import load_plan

    path, _ = request.getfixturevalue(which)
    plan = load_plan(plan_path)
    model = load_ranges(path)
    problem = calibrated_problem(problem_from_plan(plan, plan_path), model, plan)
    assert problem.r_q.shape == plan.r_q.shape and np.all(np.isfinite(problem.r_q))
    res, _ = model.plan_tubes(plan)
    np.testing.assert_allclose(problem.r_q[:, :3], res.r_q[:, :3], rtol=1e-9, atol=1e-12)
    if which == "fitted_thesis":
        # with the thesis's floor a calibrated tube never shrinks below the parametric one of the same closed loop;
        # here it is wider than the plan's
        assert problem.r_q[:, :3].mean() > plan.r_q[:, :3].mean()
    rep = {}
    for name, extra in (("plan", []), ("calibrated", ["--ranges", str(path), "--draw-from", "plan"]),
                        ("drawn", ["--ranges", str(path)])):
        out = tmp_path / f"{name}.json"
        assert cli.main(["validate", str(plan_path), "--rollouts", "4", "--executor", "serial", "--no-collisions", "-q",
                         "--json", str(out), *extra]) == 0
        rep[name] = json.loads(out.read_text())
    assert main_out_says_calibrated(capsys, plan_path, path)
    assert rep["calibrated"]["tube_source"] == "calibrated" and rep["plan"]["tube_source"] == "plan"
    assert rep["calibrated"]["calibrated"]["reference_delay_s"] == 0.02
    assert rep["calibrated"]["success_rate"] == rep["plan"]["success_rate"]       # the same draws and rollouts
    assert rep["calibrated"]["uncertainty"] == rep["plan"]["uncertainty"] and rep["calibrated"]["calibrated"]["draws"] == "plan"
    drawn = rep["drawn"]["calibrated"]      # the default: the calibrated model's sources, from their settled start
    assert drawn["draws"] == "calibrated" and rep["drawn"]["uncertainty"] == drawn["drawn"]
    assert set(drawn["drawn"]) | set(drawn["undrawn"]) >= {g for g, v in drawn["ranges"].items() if v > 0}
    assert "reference_delay_s" in drawn["undrawn"] and set(drawn["settled_start"]) <= set(drawn["settled"])
    if which == "fitted_thesis":
        assert rep["calibrated"]["worst_tube_ratio"] < rep["plan"]["worst_tube_ratio"]  # judged against wider tubes
    else:   # judged against the fitted tubes, which need not contain the plan's parametric tube the draws come from
        assert rep["calibrated"]["worst_tube_ratio"] != pytest.approx(rep["plan"]["worst_tube_ratio"], rel=1e-3)


def test_review_of_a_plan_with_ranges_shows_the_calibrated_tubes_of_its_segments_resampled(fitted, plan_path, tmp_path):
    """The 20 ms delay on a 50 ms plan: the plan's segments are resampled at 10 ms (every 5th row the plan's own
    sample), delayed, and the tubes computed at the fit's 50 ms step: the plan's grid."""
    from flightsamp.calibration.model import fine_plan_desired
    from flightsamp.planning.plan_file import SAMPLE_TOLERANCE, load_plan

    path, _ = fitted
    plan, model = load_plan(plan_path), load_ranges(path)
    fine = fine_plan_desired(plan, plan.dt_s / 5)
    assert len(fine) == 5 * (len(plan.desired) - 1) + 1
    np.testing.assert_allclose(fine.samples[::5], plan.desired.samples, atol=SAMPLE_TOLERANCE)
    assert np.max(np.abs(np.diff(fine["pos"], axis=0))) < 0.5 * np.max(np.abs(np.diff(plan.desired["pos"], axis=0)))
    res, _ = model.plan_tubes(plan)
    np.testing.assert_allclose(res.time_s, plan.desired.time_s, atol=1e-9)
    rrd = tmp_path / "plan.rrd"
    assert cli.main(["review", str(plan_path), "--ranges", str(path), "-o", str(rrd)]) == 0
    t, r = _scalars(rrd, "/error/z/upper")
    np.testing.assert_allclose(r, res.r_q[:, 2], rtol=1e-9)
    assert not np.allclose(r, plan.r_q[:, 2], rtol=0.05)


def main_out_says_calibrated(capsys, plan_path, ranges) -> bool:
    capsys.readouterr()
    assert cli.main(["validate", str(plan_path), "--rollouts", "2", "--executor", "serial", "--no-collisions",
                     "--ranges", str(ranges)]) == 0
    return f"[calibrated tubes of {ranges}]" in capsys.readouterr().out


def _bad(tmp_path, d, name="bad.json"):
    p = tmp_path / name
    p.write_text(d if isinstance(d, str) else json.dumps(d))
    return p


@pytest.mark.parametrize("edit, match", [
    (lambda d: "{not json", "not JSON"),
    (lambda d: {"success_rate": 1.0, "rollouts": []}, "not a flightsamp calibrate result"),
    (lambda d: [1, 2], "not a flightsamp calibrate result"),
    (lambda d: {**d, "format": "other"}, "format 'other'"),
    (lambda d: {k: v for k, v in d.items() if k not in ("format", "version")}, "older flightsamp"),
    (lambda d: {**d, "version": 3}, "version 3 is not supported"),
    (lambda d: {k: v for k, v in d.items() if k != "gains"}, "lacks gains"),
    (lambda d: {**d, "ranges": {**d["ranges"], "x0": -1.0}}, "'x0' must be a finite number >= 0"),
    (lambda d: {**d, "ranges": {**d["ranges"], "x0": "nan"}}, "'x0' must be a finite number"),
    (lambda d: {**d, "groups": {**d["groups"], "x0": ["warp"]}}, "warp"),
    (lambda d: {**d, "settled": ["x0"]}, "settled sources"),
    (lambda d: {**d, "dt_s": 0}, "'dt_s' must be a finite number > 0"),
    (lambda d: {**d, "integrator": "rk9"}, "integrator"),
    (lambda d: {**d, "gains": {"k_x": [1, 2]}}, "k_x"),
])
def test_a_file_that_is_not_a_usable_calibrate_result_is_refused(fitted, tmp_path, capsys, edit, match):
    path, rep = fitted
    bad = _bad(tmp_path, edit(json.loads(json.dumps(rep))))
    with pytest.raises(RangesFileError, match=match):
        load_ranges(bad)
    for argv in (["conformance", str(DIRS[0]), "--ranges", str(bad)], ["review", str(DIRS[0]), "--ranges", str(bad), "-o",
                 str(tmp_path / "x.rrd")], ["validate", str(bad), "--ranges", str(bad)]):
        capsys.readouterr()
        assert cli.main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err, err
        if argv[0] != "validate":
            assert match.split("'")[0] in err, err


@pytest.mark.parametrize("extra, clash", [
    (["--delta-p", "chapter6"], "--delta-p"), (["--gains", '{"k_x": [1, 1, 1]}'], "--gains"), (["--plan", "{plan}"], "--plan"),
    (["--integrator", "rk4"], "--integrator"), (["--start", "measured"], "--start"),
])
def test_conformance_ranges_excludes_the_other_tube_sources(fitted, plan_path, capsys, extra, clash):
    path, _ = fitted
    extra = [e.replace("{plan}", str(plan_path)) for e in extra]
    assert cli.main(["conformance", str(DIRS[0]), "--ranges", str(path), *extra]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"drop {clash}" in err, err


def test_review_ranges_excludes_delta_p_and_monte_carlo_reports(fitted, tmp_path, capsys):
    path, _ = fitted
    assert cli.main(["review", str(DIRS[0]), "--ranges", str(path), "--delta-p", "chapter6", "-o", str(tmp_path / "a.rrd")]) == 2
    assert "drop --delta-p" in capsys.readouterr().err
    mc = _bad(tmp_path, {"success_rate": 1.0, "rollouts": 1}, "mc.json")
    assert cli.main(["review", str(mc), "--ranges", str(path), "-o", str(tmp_path / "b.rrd")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Monte Carlo report" in err, err
