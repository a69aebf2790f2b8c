"""Cross-validation by experiment (leave one variant out, not one flight) and the mocap hygiene of ``calibrate``:
the grouping of the shipped flights, folds that never fit on the group they judge, the report's fields, and a
short run of the command on real flights."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from genom_edit import copy_with_pom_meas
from group_flights import GROUPS, grouped_flights

from flightsamp.calibration import crossval as C
from flightsamp.calibration import ranges as R
from flightsamp.calibration.crossval import group_cross_validation
from flightsamp.calibration.flights import FlightSensitivity, clean_mocap, flight_group, flight_sensitivity, group_indices
from flightsamp.calibration.ranges import calibrate_ranges, fit_ranges, group_loo_margin, leave_one_out_calibration
from flightsamp.calibration.sources import source_model
from flightsamp.control.lee import LeeGains
from flightsamp.dynamics.params import QuadrotorParams
from flightsamp.logs.flight import Series, invalid_pose_reasons
from flightsamp.logs.genom import flight_name, read_genom_flight

FLIGHTS = Path(__file__).resolve().parents[2] / "data" / "camp-flights"


def _dirs():
    dirs = sorted({p.parent for p in FLIGHTS.rglob("man.log*")})
    if not dirs:
        pytest.fail(f"the shared real flights are missing under {FLIGHTS}")
    return dirs


def test_grouping_of_the_shipped_flights():
    names = [flight_name(d) for d in _dirs()]
    groups = group_indices([type("F", (), {"name": n}) for n in names])
    assert {g: [names[i] for i in idx] for g, idx in groups.items()} == {
        "rings2/No_opti": ["rings2/No_opti/Traj_0", "rings2/No_opti/Traj_1"],
        "rings2/Opti": ["rings2/Opti/Traj_0", "rings2/Opti/Traj_1"],
        "window/RRTstar": ["window/RRTstar/Traj_0", "window/RRTstar/Traj_1"],
        "window/SARRTstar": ["window/SARRTstar/Traj_0", "window/SARRTstar/Traj_1"],
    }
    # the perch flights are one folder deeper: their name is the last three parts, the group their payload
    assert flight_group(flight_name(Path("/x/camp-flights/arena/Perche/2Ring/2Ring_4"))) == "Perche/2Ring"
    assert flight_group("rings1/Opti/Traj_7") == "rings1/Opti"
    assert flight_group("flight.mcap") == "flight.mcap"   # no folder: its own group


def test_group_cv_never_fits_on_the_held_out_group(monkeypatch):
    flights = grouped_flights()
    cands = {0.0: flights}
    fold = {}
    seen = []
    real_cal, real_fit = C.calibrate_ranges, R._fit_theta

    def cal(c, *a, **kw):
        fold["train"] = {f.name for f in c[0.0]}
        return real_cal(c, *a, **kw)

    def fit(fl, *a, **kw):
        seen.append((frozenset(fold.get("train", ())), {f.name for f in fl}))
        return real_fit(fl, *a, **kw)

    monkeypatch.setattr(C, "calibrate_ranges", cal)
    monkeypatch.setattr(R, "_fit_theta", fit)
    R._FITS.clear()
    cv = group_cross_validation(cands, 0.9, margin="group-loo")
    monkeypatch.undo()
    assert set(cv.groups) == set(GROUPS)
    for g, v in cv.groups.items():
        assert sorted(v["flights"]) == [f"{g}/Traj_{k}" for k in range(3)]
        assert set(v["train_flights"]) == {f.name for f in flights} - set(v["flights"])
    # every fit made inside a fold (the ranges and the inner group-LOO margin) reads only that fold's training flights
    assert seen and all(train and names <= train for train, names in seen)
    assert {train for train, _ in seen} == {frozenset(v["train_flights"]) for v in cv.groups.values()}
    # the held-out group's data cannot move its own fold's ranges: scramble group a/X, its fold is unchanged
    moved = [FlightSensitivity(f.name, f.time_s, f.dev_m * 5 + 0.1, f.r2_param, f.r2_unit, f.groups)
             if flight_group(f.name) == "a/X" else f for f in flights]
    cv2 = group_cross_validation({0.0: moved}, 0.9, margin="group-loo")
    assert cv2.groups["a/X"]["ranges"] == cv.groups["a/X"]["ranges"]
    assert cv2.groups["a/X"]["coverage_min"] < cv.groups["a/X"]["coverage_min"]
    assert cv2.groups["a/Y"]["ranges"] != cv.groups["a/Y"]["ranges"]   # where a/X trains, it does


def test_group_cv_report_fields():
    flights = grouped_flights(seed=3)
    target = 0.9
    cv = group_cross_validation({0.0: flights}, target)
    d = cv.as_dict()
    assert {"coverage_min", "flights_at_target", "n_flights", "mean_radius_over_rms_dev", "parametric_only_coverage",
            "groups", "flights", "target_coverage"} <= set(d)
    by_name = {f.name: f for f in flights}
    radii, dev2 = [], []
    for g, v in cv.groups.items():
        fit = fit_ranges([by_name[n] for n in v["train_flights"]], target)   # margin 1, one delay: the fold's fit
        assert v["ranges"] == pytest.approx(fit.ranges)
        cov = [by_name[n].coverage(fit.theta) for n in v["flights"]]
        assert v["coverage_min"] == pytest.approx(min(cov))
        assert v["flights_at_target"] == sum(c >= target for c in cov)
        r = np.concatenate([by_name[n].radii(fit.theta).ravel() for n in v["flights"]])
        e = np.concatenate([(by_name[n].dev_m ** 2).ravel() for n in v["flights"]])
        assert v["mean_radius_over_rms_dev"] == pytest.approx(r.mean() / np.sqrt(e.mean()))
        radii.append(r)
        dev2.append(e)
        for n in v["flights"]:
            assert cv.flights[n]["group"] == g
            assert cv.flights[n]["parametric_coverage"] == pytest.approx(by_name[n].coverage(np.zeros(2)))
    assert cv.coverage_min == pytest.approx(min(v["coverage"] for v in cv.flights.values()))
    assert cv.flights_at_target == sum(v["coverage"] >= target for v in cv.flights.values())
    assert cv.mean_radius_over_rms_dev == pytest.approx(np.concatenate(radii).mean() / np.sqrt(np.concatenate(dev2).mean()))
    assert cv.parametric_only_coverage == pytest.approx(min(v["parametric_coverage"] for v in cv.flights.values()))
    # groups differ more than flights: leaving one flight out is the optimistic estimate
    loo = leave_one_out_calibration({0.0: flights}, target)
    assert min(v["coverage"] for v in loo.values()) >= cv.coverage_min
    json.dumps(d)   # JSON-able


def test_group_loo_margin_covers_every_held_out_group():
    flights = grouped_flights(seed=5)
    m = group_loo_margin(flights, 0.9)
    assert m > 1.0
    for idx in group_indices(flights).values():
        theta = fit_ranges([f for i, f in enumerate(flights) if i not in idx], 0.9).theta
        assert min(flights[i].coverage(theta * m * (1 + 2e-3)) for i in idx) >= 0.9
    with pytest.raises(ValueError, match="at least 3 groups"):
        group_loo_margin([f for f in flights if flight_group(f.name) in GROUPS[:2]], 0.9)
    with pytest.raises(ValueError, match="at least 2 groups"):
        group_cross_validation({0.0: [f for f in flights if flight_group(f.name) == "a/X"]}, 0.9)


def test_clean_mocap_drops_and_counts_by_reason():
    f = read_genom_flight(FLIGHTS / "window/SARRTstar/Traj_0")
    mo = f.mocap
    pos, quat = mo["pos"].copy(), mo["quat"].copy()
    pos[10:13], quat[10:13] = 0.0, 0.0                # 3 drop-outs
    pos[20, 1] = np.nan                               # non-finite
    quat[30] = [0.5, 0.0, 0.0, 0.0]                   # not a unit quaternion
    assert invalid_pose_reasons(pos, quat) == {"dropout": 3, "non_finite": 1, "not_unit_quaternion": 1}
    import dataclasses

    bad = dataclasses.replace(f, mocap=Series(mo.time_s, {**mo.fields, "pos": pos, "quat": quat}))
    clean, dropped = clean_mocap(bad)
    assert len(clean.mocap) == len(mo) - 5
    assert dropped == {"at_import": {}, "here": {"dropout": 3, "non_finite": 1, "not_unit_quaternion": 1}, "total": 5}
    keep = np.ones(len(mo), bool)
    keep[[10, 11, 12, 20, 30]] = False
    np.testing.assert_array_equal(clean.mocap["pos"], mo["pos"][keep])
    # an MCAP log's metadata holds the importer's counts as JSON text
    imported = dataclasses.replace(f, metadata={**f.metadata, "invalid_mocap_reasons": None,
                                                "invalid_samples": '{"mocap": 4, "state": 0}'})
    assert clean_mocap(imported)[1] == {"at_import": {"unknown_reason": 4}, "here": {}, "total": 4}


@pytest.fixture(scope="module")
def dropout_flight(tmp_path_factory):
    """window/RRTstar/Traj_0 with 6 of its mocap rows replaced by drop-outs (all zero)."""
    def dropouts(lines, cols, rows):
        for i in rows[100:160:10]:
            f = lines[i].split()
            for c in ("x", "y", "z", "qw", "qx", "qy", "qz"):
                f[cols.index(c)] = "0"
            lines[i] = " ".join(f)
        return lines

    folder = tmp_path_factory.mktemp("camp") / "window" / "RRTstar" / "Traj_0"
    return copy_with_pom_meas(FLIGHTS / "window/RRTstar/Traj_0", folder, dropouts)


def test_calibrate_group_cv_on_real_flights(dropout_flight, tmp_path, capsys):
    """Two experiments, one flight each: the grouped CV is the headline and equals leave-one-out."""
    from flightsamp import cli

    sarrt = FLIGHTS / "window/SARRTstar/Traj_0"
    out = tmp_path / "ranges.json"
    assert cli.main(["calibrate", str(dropout_flight), str(sarrt), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    d = json.loads(out.read_text())
    assert list(d)[:4] == ["group_cv_coverage_min", "group_cv_mean_radius_over_rms_dev", "group_cv_flights_at_target",
                           "parametric_only_coverage"]
    gcv = d["group_cv"]
    assert set(gcv["groups"]) == {"window/RRTstar", "window/SARRTstar"}
    assert gcv["groups"]["window/RRTstar"]["train_flights"] == ["window/SARRTstar/Traj_0"]
    assert d["group_cv_coverage_min"] == min(v["coverage_min"] for v in gcv["groups"].values())
    assert d["parametric_only_coverage"] == min(d["parametric_coverage_on_time"].values())
    assert "leave-one-experiment-out: coverage min" in text and "window/SARRTstar" in text
    assert d["dropped_samples"]["total"] == 6
    assert d["dropped_samples"]["flights"]["window/RRTstar/Traj_0"]["at_import"] == {"dropout": 6}
    assert "mocap samples dropped (not poses): 6 in total" in text
    assert d["parametric_sources"] == "fitted"
    # one flight per group: leaving a group out is leaving that flight out (calibrate's default model)
    sens = [flight_sensitivity(clean_mocap(read_genom_flight(p))[0], LeeGains(), QuadrotorParams(), **source_model())
            for p in (dropout_flight, sarrt)]
    loo = leave_one_out_calibration({0.0: sens}, 0.95)
    for name, v in loo.items():
        assert gcv["flights"][name]["coverage"] == pytest.approx(v["coverage"])
    assert calibrate_ranges({0.0: sens}, 0.95).coverage == pytest.approx(d["coverage"])
    # a group-loo margin needs three experiments; a loo margin in the folds 3 training logs
    assert cli.main(["calibrate", str(dropout_flight), str(sarrt), "--margin", "group-loo", "--no-loo"]) == 2
    capsys.readouterr()
    rrt1, sarrt1 = FLIGHTS / "window/RRTstar/Traj_1", FLIGHTS / "window/SARRTstar/Traj_1"
    assert cli.main(["calibrate", str(dropout_flight), str(rrt1), str(sarrt), str(sarrt1), "--margin", "loo"]) == 0
    assert "leave-one-experiment-out: skipped (it needs 3 training logs in every fold" in capsys.readouterr().out


def _biased(biases_m):
    """One flight per experiment g/X, a steady deviation b on every axis, one unit source of constant sensitivity:
    the tube fitted on some experiments is the largest of their biases."""
    t = np.arange(40) * 0.05
    return [FlightSensitivity(f"e{i}/X/Traj_0", t, np.full((40, 3), b), np.zeros((40, 3)), np.ones((1, 40, 3)),
                              ("bias",)) for i, b in enumerate(biases_m)]


def test_group_margins_leave_one_and_two_experiments_out():
    # biases 1..5 cm: leaving the 5 cm experiment out, the others' tube (4 cm) needs 5/4; leaving 4 and 5 cm out, the
    # others' tube (3 cm) needs 5/3 for the 5 cm one, the largest scale of any pair
    flights = _biased([0.01, 0.02, 0.03, 0.04, 0.05])
    R._FITS.clear()
    assert R.group_loo_margin(flights, 0.95) == pytest.approx(5 / 4, abs=2e-3)
    assert R.group_loo_margin(flights, 0.95, leave=2) == pytest.approx(5 / 3, abs=2e-3)
    fit = R.fit_ranges(flights, 0.95, margin="group-l2o")
    assert fit.margin == pytest.approx(5 / 3, abs=2e-3)
    assert fit.ranges["bias"] == pytest.approx(0.05 * fit.margin, rel=1e-4)
    with pytest.raises(ValueError, match="at least 4 groups"):
        R.group_loo_margin(flights[:3], 0.95, leave=2)


def test_group_l2o_covers_a_held_out_experiment_that_group_loo_misses():
    # evenly spread biases: an unseen experiment just beyond the training spread is missed by the group-loo margin
    # (the largest step between neighbours) and held by group-l2o (two steps)
    train = _biased([0.01, 0.02, 0.03, 0.04, 0.05])
    new = _biased([0.0, 0.0, 0.0, 0.0, 0.0, 0.065])[-1]
    R._FITS.clear()
    loo = R.fit_ranges(train, 0.95, margin="group-loo")
    l2o = R.fit_ranges(train, 0.95, margin="group-l2o")
    assert new.coverage(loo.theta) < 0.95 <= new.coverage(l2o.theta)


def test_cli_margin_names_and_their_experiment_counts():
    import argparse

    from flightsamp.cli.calibrate import _margin, _margin_arg

    assert _margin_arg(" group-l2o ") == "group-l2o"
    with pytest.raises(argparse.ArgumentTypeError, match="group-l2o"):
        _margin_arg("group-l3o")
    assert _margin("group-l2o", 8, 4) == "group-l2o"
    with pytest.raises(ValueError, match="group-l2o needs logs of at least 4 experiments"):
        _margin("group-l2o", 8, 3)


@pytest.mark.parametrize("margin, ok, short, message", [
    ("loo", (3, None), (2, None), "--margin loo needs at least 3 logs, got 2"),
    ("group-loo", (8, 3), (8, 2), "--margin group-loo needs logs of at least 3 experiments (variant folders), got 2"),
    ("group-l2o", (8, 4), (8, 3), "--margin group-l2o needs logs of at least 4 experiments (variant folders), got 3"),
])
def test_cli_margin_minimum_counts_before_reading(margin, ok, short, message):
    """The fewest logs / experiments of each cross-validated margin: one line each (calibrate prints it, exit 2)."""
    from flightsamp.cli.calibrate import MARGIN_MINIMUM, _margin

    assert _margin(margin, *ok) == margin and _margin(1.5, 1, 1) == 1.5
    with pytest.raises(ValueError) as e:
        _margin(margin, *short)
    assert str(e.value) == message and "\n" not in message
    assert MARGIN_MINIMUM[margin][0] == (ok[0] if margin == "loo" else ok[1])


@pytest.mark.parametrize("margin, enough, short, why", [
    # a fold trains on every experiment but one: the loo margin needs 3 logs in it, the group margins one experiment more
    ("loo", {"a": 2, "b": 1, "c": 1, "d": 1}, {"a": 2, "b": 1, "c": 1}, "3 training logs in every fold for --margin loo"),
    ("group-loo", dict.fromkeys("abcd", 1), dict.fromkeys("abc", 5), "4 experiments or more for --margin group-loo"),
    ("group-l2o", dict.fromkeys("abcde", 1), dict.fromkeys("abcd", 5), "5 experiments or more for --margin group-l2o"),
])
def test_cli_grouped_cv_folds_need_one_experiment_more_than_the_margin(margin, enough, short, why):
    from flightsamp.cli.calibrate import _fold_shortfall, _margin

    assert _fold_shortfall(margin, enough) == "" and _fold_shortfall(1.0, {"a": 1, "b": 1}) == ""
    assert _fold_shortfall(margin, short) == why
    # the grouped CV's folds (one experiment fewer) pass the minimum that calibrate checks on all the logs
    train = {k: v for k, v in enough.items() if k != max(enough, key=enough.get)}
    assert _margin(margin, sum(train.values()), len(train)) == margin


def test_calibrate_group_cv_skip_lines_for_group_margins(dropout_flight, capsys):
    """Three experiments are enough for a group-loo fit but not for its grouped CV (2 training experiments a fold)."""
    from flightsamp import cli

    logs = [str(dropout_flight), str(FLIGHTS / "window/SARRTstar/Traj_0"), str(FLIGHTS / "rings2/Opti/Traj_0")]
    if not Path(logs[2]).is_dir():
        pytest.fail(f"the shared real flights are missing under {FLIGHTS}")
    capsys.readouterr()
    assert cli.main(["calibrate", *logs, "--margin", "group-loo"]) == 0
    assert "leave-one-experiment-out: skipped (it needs 4 experiments or more for --margin group-loo)" in capsys.readouterr().out
    assert cli.main(["calibrate", *logs, "--margin", "group-l2o"]) == 2
    err = capsys.readouterr().err
    assert err == "flightsamp calibrate: --margin group-l2o needs logs of at least 4 experiments (variant folders), got 3\n"
