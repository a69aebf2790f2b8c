"""The calibration report's two ratios, its capped margins and its duplicate flights.

``mean_radius_over_rms_dev`` divides the mean radius by the RMS deviation from the tubes' centre,
``mean_radius_over_nominal_rms_dev`` by the RMS deviation of the same samples from the nominal closed loop: equal with
the nominal centre, apart when a fit moves the centre. A cross-validated margin that no scale up to the cap brings to
the target is reported as capped. Flights whose mocap records repeat an earlier flight's are dropped."""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from group_flights import grouped_flights

from flightsamp.calibration.crossval import group_cross_validation
from flightsamp.calibration.flights import drop_duplicate_flights, flight_group, mocap_digest
from flightsamp.calibration.ranges import MARGIN_CAP, fit_ranges, leave_one_out_calibration
from flightsamp.logs.genom import read_genom_flight

FLIGHTS = Path(__file__).resolve().parents[2] / "data" / "camp-flights"


def _flights(seed=0, **kw):
    return grouped_flights(seed, ref_speed=True, **kw)


def _phase_ratios(phases):
    return {p: (v["mean_radius_over_rms_dev"], v["mean_radius_over_nominal_rms_dev"]) for p, v in phases.items()}


def test_with_the_nominal_centre_both_ratios_are_equal_everywhere():
    flights = _flights(seed=1)
    cv = group_cross_validation({0.0: flights}, 0.9, margin="group-loo")
    assert cv.mean_radius_over_nominal_rms_dev == cv.mean_radius_over_rms_dev
    assert cv.nominal_rms_deviation_m == cv.rms_deviation_m
    for v in [*cv.groups.values(), *cv.flights.values()]:
        assert v["mean_radius_over_nominal_rms_dev"] == v["mean_radius_over_rms_dev"]
    assert set(cv.phases) == {"hover", "transit", "fast_transit"}
    for p in (cv.phases, *(v["phases"] for v in cv.flights.values())):
        assert all(a == b for a, b in _phase_ratios(p).values())
    d = fit_ranges(flights, 0.9).as_dict()
    assert d["mean_radius_over_nominal_rms_dev"] == d["mean_radius_over_rms_dev"]
    for v in leave_one_out_calibration({0.0: flights}, 0.9).values():
        assert v["mean_radius_over_nominal_rms_dev"] == v["mean_radius_over_rms_dev"]


def test_with_a_fitted_centre_the_nominal_ratio_is_mean_radius_over_the_rms_from_the_nominal():
    """A bias common to every flight: the fitted centre takes it, so the deviations from the centre are smaller than
    those from the nominal and the centre's ratio is the larger one; the nominal one is computed here by hand."""
    target = 0.9
    flights = _flights(seed=2, common_bias_m=(0.05, -0.04, 0.03), centre=True)
    cv = group_cross_validation({0.0: flights}, target, margin=1.0)
    by_name = {f.name: f for f in flights}
    radii, nom2, cen2 = [], [], []
    for v in cv.groups.values():
        fit = fit_ranges([by_name[n] for n in v["train_flights"]], target)   # the fold's fit (one delay, margin 1)
        assert fit.centre and v["centre"] == pytest.approx(fit.centre)
        r = np.concatenate([fit.held_out(by_name[n]).radii(fit.theta).ravel() for n in v["flights"]])
        e = np.concatenate([(by_name[n].dev_m ** 2).ravel() for n in v["flights"]])   # from the nominal
        c = np.concatenate([(fit.held_out(by_name[n]).dev_m ** 2).ravel() for n in v["flights"]])
        assert v["mean_radius_over_nominal_rms_dev"] == pytest.approx(r.mean() / np.sqrt(e.mean()))
        assert v["mean_radius_over_rms_dev"] == pytest.approx(r.mean() / np.sqrt(c.mean()))
        assert v["mean_radius_over_nominal_rms_dev"] < v["mean_radius_over_rms_dev"]
        radii.append(r)
        nom2.append(e)
        cen2.append(c)
    radii, nom2, cen2 = map(np.concatenate, (radii, nom2, cen2))
    assert cv.nominal_rms_deviation_m == pytest.approx(np.sqrt(nom2.mean()))
    assert cv.mean_radius_over_nominal_rms_dev == pytest.approx(radii.mean() / np.sqrt(nom2.mean()))
    assert cv.mean_radius_over_rms_dev == pytest.approx(radii.mean() / np.sqrt(cen2.mean()))
    assert cv.mean_radius_over_nominal_rms_dev < cv.mean_radius_over_rms_dev
    assert all(a > b for a, b in _phase_ratios(cv.phases).values())
    d = cv.as_dict()
    assert d["mean_radius_over_nominal_rms_dev"] == cv.mean_radius_over_nominal_rms_dev
    json.dumps(d)


def test_a_centre_moved_away_lowers_only_the_centres_ratio():
    """The same flights measured from centres ever farther from them: the radius and the centre's RMS grow alike (that
    ratio falls toward 1), the RMS from the nominal does not move (that ratio grows with the tube)."""
    flights = _flights(seed=3, centre=True)
    ratios = []
    for off in (0.0, 5.0, 20.0):   # units of the centre sources: 0, 5, 20 cm on every axis
        moved = [dataclasses.replace(f.centred(np.full(3, off)), centre_sources=(), centre_unit=None, settled=())
                 for f in flights]
        d = fit_ranges(moved, 0.9).as_dict()
        ratios.append((d["mean_radius_over_rms_dev"], d["mean_radius_over_nominal_rms_dev"], d["nominal_rms_deviation_m"]))
    (c0, n0, rms0), (c1, n1, rms1), (c2, n2, rms2) = ratios
    assert c0 == n0
    assert rms0 == pytest.approx(rms1) and rms0 == pytest.approx(rms2)
    assert c0 > c1 > c2 > 1.0 and c2 < 0.6 * c0
    assert n0 < n1 < n2 and n2 > 3 * n0


def _capped_flights():
    """Groups a/X, a/Y, b/Z inside the parametric tubes (their fit's ranges are zero), b/W outside them: a fit that
    leaves b/W out can never cover it."""
    spread = {"a/X": 0.0005, "a/Y": 0.0005, "b/Z": 0.0005, "b/W": 0.02}
    return _flights(seed=4, spread=spread)


def test_a_margin_that_reaches_no_target_is_reported_capped(capsys):
    flights = _capped_flights()
    w = [f.name for f in flights if flight_group(f.name) == "b/W"]
    fit = fit_ranges(flights, 0.9, margin="group-loo")
    assert fit.margin == MARGIN_CAP and fit.margin_capped and list(fit.margin_capped_flights) == w
    assert fit.as_dict()["margin_capped"] is True
    assert fit_ranges(flights, 0.9, margin=2.0).as_dict()["margin_capped"] is False
    cv = group_cross_validation({0.0: flights}, 0.9, margin="group-loo")
    for g, v in cv.groups.items():   # every fold that trains on b/W has an inner fold that leaves it out
        assert v["margin_capped"] is (g != "b/W"), g
        assert v["margin_capped_flights"] == ([] if g == "b/W" else w)
        assert v["margin"] == (1.0 if g == "b/W" else MARGIN_CAP)
    from flightsamp.cli import calibrate

    args = argparse.Namespace(target_coverage=0.9, method="lp")
    report, rc = calibrate._group_cv(args, {0.0: flights}, flights, "group-loo", {"parametric_only_coverage": 0.0})
    assert rc is None
    out = capsys.readouterr().out
    capped = [ln for ln in out.splitlines() if ln.startswith("margin capped")]
    assert len(capped) == 3
    for g in ("a/X", "a/Y", "b/Z"):
        assert any(f"holding out {g}:" in ln and "b/W/Traj_0" in ln for ln in capped)
    assert report["group_cv"]["groups"]["a/X"]["margin_capped"] is True
    loo = leave_one_out_calibration({0.0: flights}, 0.9, margin=1.5)
    assert all(v["margin_capped"] is False for v in loo.values())


def test_duplicate_flights_are_found_by_their_mocap_records():
    base = read_genom_flight(FLIGHTS / "window/RRTstar/Traj_0")
    other = read_genom_flight(FLIGHTS / "window/SARRTstar/Traj_0")
    twin = dataclasses.replace(base, name="window/RRTstar/Traj_7")
    assert mocap_digest(twin) == mocap_digest(base) != mocap_digest(other)
    kept, dropped = drop_duplicate_flights([base, other, twin])
    assert [f.name for f in kept] == [base.name, other.name] and dropped == {twin.name: base.name}
    mo = base.mocap
    nudged = dataclasses.replace(base, name="x/y/z", mocap=type(mo)(mo.time_s, {**mo.fields, "pos": mo["pos"] + 1e-9}))
    assert drop_duplicate_flights([base, nudged])[1] == {}


def test_calibrate_and_the_bench_drop_a_copied_flight(tmp_path, capsys):
    from flightsamp import cli
    from tools.bench.calibration import read_flights

    root = tmp_path / "camp"
    for rel in ("window/RRTstar/Traj_0", "window/SARRTstar/Traj_0"):
        shutil.copytree(FLIGHTS / rel, root / rel)
    shutil.copytree(FLIGHTS / "window/RRTstar/Traj_0", root / "window/RRTstar/Traj_1")   # the same flight again
    out = tmp_path / "ranges.json"
    logs = [str(root / r) for r in ("window/RRTstar/Traj_0", "window/RRTstar/Traj_1", "window/SARRTstar/Traj_0")]
    assert cli.main(["calibrate", *logs, "--cv", "none", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    line = [ln for ln in text.splitlines() if ln.startswith("duplicate flights dropped")]
    assert line == ["duplicate flights dropped (mocap records identical to an earlier flight's): window/RRTstar/Traj_1 "
                    "(= window/RRTstar/Traj_0)"]
    d = json.loads(out.read_text())
    assert d["duplicate_flights"] == {"window/RRTstar/Traj_1": "window/RRTstar/Traj_0"}
    assert set(d["coverage"]) == {"window/RRTstar/Traj_0", "window/SARRTstar/Traj_0"}
    assert set(d["dropped_samples"]["flights"]) == set(d["coverage"])
    read = read_flights(root)
    assert [f.name for f in read.flights] == ["window/RRTstar/Traj_0", "window/SARRTstar/Traj_0"]
    assert read.duplicates == {"window/RRTstar/Traj_1": "window/RRTstar/Traj_0"} and set(read.dropped) == {f.name for f in read.flights}
