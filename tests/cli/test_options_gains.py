"""``conformance --gains`` is never ignored (issue 19): on a log that carries its plan's tubes, ``--gains`` recomputes
the tubes with those gains (as ``--delta-p`` does) instead of silently judging against the log's tubes; with
``--plan`` (whose tubes have their own gains) it is refused, one line, exit 2."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import pytest

from flightsamp import cli

ROOT = Path(__file__).resolve().parents[2]
FLIGHT = Path(os.environ.get("FLIGHTSAMP_CAMP_FLIGHTS", ROOT / "data" / "camp-flights")) / "window/SARRTstar/Traj_1"


@pytest.fixture(scope="module")
def log_with_plan_tubes(tmp_path_factory):
    """A real window flight written as an MCAP log whose /plan carries tubes (those of the thesis's gains, chapter-6 δp)."""
    from flightsamp.logs.conformance import flight_tubes, parse_delta_p
    from flightsamp.logs.flight import write_flight
    from flightsamp.logs.genom import read_genom_flight

    if not FLIGHT.is_dir():
        pytest.fail(f"the shared real flights are missing under {FLIGHT.parent}")
    flight = read_genom_flight(FLIGHT)
    res = flight_tubes(flight, uncertainty=parse_delta_p("chapter6"))
    flight = dataclasses.replace(flight, plan={"q_n": res.q_n, "r_q": res.r_q})
    path = tmp_path_factory.mktemp("gains") / "flight.mcap"
    write_flight(flight, path, source="test")
    return path


def test_gains_recompute_the_tubes_of_a_log_that_carries_its_plan(log_with_plan_tubes, tmp_path, capsys):
    own, soft = tmp_path / "own.json", tmp_path / "soft.json"
    assert cli.main(["conformance", str(log_with_plan_tubes), "--json", str(own)]) == 0
    assert json.loads(own.read_text())["tube_source"] == "the log's plan"
    gains = '{"k_x": [5, 5, 6], "k_v": [3, 3, 4]}'   # a quarter of the thesis's position gains: wider tubes
    assert cli.main(["conformance", str(log_with_plan_tubes), "--gains", gains, "--json", str(soft)]) == 0
    d = json.loads(soft.read_text())
    assert d["tube_source"] == "recomputed"
    assert d["settings"]["gains"]["k_x"] == [5.0, 5.0, 6.0] and d["settings"]["gains"]["k_R"] == [4.6, 4.6, 0.8]


@pytest.mark.parametrize("extra", [["--gains", '{"k_x": [5, 5, 6]}'], ["--delta-p", "m=7%"]])
def test_gains_or_delta_p_with_a_plan_are_refused(log_with_plan_tubes, tmp_path, capsys, extra):
    plan = tmp_path / "plan.json"
    plan.write_text("{}")
    capsys.readouterr()
    assert cli.main(["conformance", str(log_with_plan_tubes), "--plan", str(plan), *extra]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--plan" in err and extra[0] in err, err
