"""``log info|recover``, ``import-genom``, ``review``, ``conformance``: exit codes, outputs, one-line errors."""

from __future__ import annotations

import json

import pytest

from flightsamp.cli import conformance, import_genom, import_ulog, log, replay, review
from flightsamp.cli.args import OneLineParser
from flightsamp.logs.mcap_reader import log_info

from .logs_testdata import CAMP

FLIGHT = CAMP / "window/SARRTstar/Traj_1"


def run(*argv):
    p = OneLineParser(prog="flightsamp")   # as flightsamp.cli builds it: option errors are one line, exit 2
    sub = p.add_subparsers(dest="command")
    for command in (log, import_genom, import_ulog, review, conformance, replay):
        command.add_parser(sub)
    try:
        args = p.parse_args([str(a) for a in argv])
    except SystemExit as e:
        return e.code
    return args.func(args)


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "flight.mcap"
    assert run("import-genom", FLIGHT, "-o", out) == 0
    return out


def test_import_info_recover(imported, tmp_path, capsys):
    info = log_info(imported)
    counts = {c["topic"]: c["messages"] for c in info["channels"]}
    assert counts["/desired"] == 837 and counts["/state"] == 878 and counts["/mocap/pose"] == 515 and counts["/scene"] == 1
    assert info["metadata"]["flightsamp"]["mission"].endswith("missions/window.toml")
    capsys.readouterr()
    assert run("log", "info", imported) == 0
    assert "/mocap/pose" in capsys.readouterr().out
    assert run("log", "info", imported, "--json") == 0
    assert json.loads(capsys.readouterr().out)["messages"] == info["messages"]
    fixed = tmp_path / "fixed.mcap"
    assert run("log", "recover", imported, "-o", fixed) == 0
    assert log_info(fixed)["messages"] == info["messages"]


def test_conformance_json_and_plot(imported, tmp_path, capsys):
    out, png = tmp_path / "c.json", tmp_path / "c.png"
    assert run("conformance", imported, "--json", out, "--plot", png) == 0
    d = json.loads(out.read_text())
    assert d["tube_source"] == "recomputed" and d["n_samples"] == 497 and set(d["share_inside"]) == {"x", "y", "z"}
    assert 0 < d["share_inside_all"] < 1 and d["settings"]["delta_p"]["m"] == pytest.approx(0.07 * 1.113)
    assert png.stat().st_size > 10_000
    assert run("conformance", FLIGHT, "--delta-p", "m=7%", "--start", "measured", "--json", out) == 0   # a Genom folder directly
    assert json.loads(out.read_text())["settings"]["start"] == "measured"


def test_review_writes_an_rrd(imported, tmp_path, capsys):
    out = tmp_path / "r.rrd"
    assert run("review", imported, "-o", out) == 0
    assert out.stat().st_size > 100_000
    mc = tmp_path / "mc.json"
    mc.write_text(json.dumps({"rollouts": 100, "seed": 0, "success_rate": 0.97, "tube_coverage": 0.95}))
    assert run("review", mc, "-o", tmp_path / "mc.rrd") == 0


@pytest.mark.parametrize("argv, needle", [
    (("log", "info", "missing.mcap"), "no such file"),
    (("conformance", "missing.mcap"), "no such file"),
    (("conformance", "{imported}", "--delta-p", "m=zz"), "not a number"),
    (("conformance", "{imported}", "--gains", "{{\"k_x\": [1, 2]}}"), "Lee gain"),
    (("import-genom", "{tmp}", "-o", "{tmp}/x.mcap"), "missing man.log"),
    (("review", "missing.mcap", "-o", "{tmp}/x.rrd"), "no such file"),
    (("log", "recover", "{imported}", "-o", "{imported}"), "must differ"),
])
def test_bad_input_is_one_line_and_exit_2(imported, tmp_path, capsys, argv, needle):
    argv = [a.format(imported=imported, tmp=tmp_path) for a in argv]
    capsys.readouterr()
    assert run(*argv) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1 and "Traceback" not in err


def test_unfinished_log_with_nothing_to_recover(tmp_path, capsys):
    from flightsamp.logs.mcap_writer import LogWriter

    p = tmp_path / "empty.mcap"
    w = LogWriter(p, flush_period_s=0)     # the writer flushes header and metadata when it opens the file
    w.flush()                # nothing written since: header and metadata only, as if killed before the first chunk
    assert run("log", "recover", p, "-o", tmp_path / "f.mcap") == 1
    w.close()


def test_plan_file_review_and_conformance(tmp_path, capsys):
    """A plan from ``flightsamp plan`` reviews, and a flight that follows its nominal exactly is inside its tubes."""
    import numpy as np

    from flightsamp.cli import main
    from flightsamp.logs.flight import Flight, Series, write_flight
    from flightsamp.planning.plan_file import load_plan

    from .logs_testdata import ROOT

    plan_path = tmp_path / "plan.json"
    assert main(["plan", str(ROOT / "missions" / "free_space.toml"), "--planner", "rrt", "--max-iterations", "200", "-o", str(plan_path), "-q"]) == 0
    assert run("review", plan_path, "-o", tmp_path / "plan.rrd") == 0
    plan = load_plan(plan_path)
    t = plan.desired.time_s
    mocap = Series(t, {"pos": plan.q_n[:, :3], "quat": plan.q_n[:, 6:10]})
    log = tmp_path / "flight.mcap"
    write_flight(Flight(name="follows-nominal", epoch_ns=0, desired=plan.desired, mocap=mocap), log)
    out = tmp_path / "c.json"
    assert run("conformance", log, "--plan", plan_path, "--json", out) == 0
    d = json.loads(out.read_text())
    assert d["share_inside_all"] == 1.0 and d["worst_ratio"] < 1e-6 and d["tube_source"].startswith("plan")
    shifted = Series(t, {"pos": plan.q_n[:, :3] + 2 * np.maximum(plan.r_q[:, :3], 1e-3), "quat": plan.q_n[:, 6:10]})
    write_flight(Flight(name="outside", epoch_ns=0, desired=plan.desired, mocap=shifted), log)
    assert run("conformance", log, "--plan", plan_path, "--json", out) == 0
    d = json.loads(out.read_text())
    assert d["share_inside_all"] == 0.0 and d["first_exit_time_s"] == 0.0
