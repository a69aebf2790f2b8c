"""The command line: the quick-start job, exit codes, JSON output."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from flightsamp import cli


def test_tubes_prints_tubes_and_monte_carlo(capsys):
    assert cli.main(["tubes", "--samples", "40", "--rollouts", "50", "--seed", "3"]) == 0
    out = capsys.readouterr().out
    assert "max position radius" in out and "Monte Carlo (seed 3, 50 rollouts" in out


def test_demo_runs_the_window_mission_end_to_end(tmp_path, capsys):
    import json

    out = tmp_path / "demo"
    assert cli.main(["demo", "--out", str(out), "--rollouts", "20", "--seed", "1", "--no-fly"]) == 0  # fly: tests/bridge
    text = capsys.readouterr().out
    assert "flightsamp demo finished" in text
    report = json.loads((out / "validation.json").read_text())
    assert report["rollouts"] == 20 and report["success_rate"] >= 0.9
    assert (out / "window_plan.json").stat().st_size > 0 and (out / "window.rrd").stat().st_size > 0
    assert (out / "validation.png").stat().st_size > 0


def test_json_summary_is_consistent(tmp_path, capsys):
    path = tmp_path / "s.json"
    assert cli.main(["tubes", "--samples", "60", "--rollouts", "40", "--json", str(path), "--json-stdout"]) == 0
    printed = json.loads(capsys.readouterr().out)
    written = json.loads(path.read_text())
    assert printed == written
    assert written["samples"] == 60 and written["system"] == "quadrotor_lee"
    assert 0.01 < written["max_position_radius_m"]["x"] < 0.2
    assert written["monte_carlo"]["position_samples_inside_1.05r"] >= 0.99
    # same seed, same numbers
    assert cli.main(["tubes", "--samples", "60", "--rollouts", "40", "--json-stdout"]) == 0
    assert json.loads(capsys.readouterr().out)["monte_carlo"] == written["monte_carlo"]


@pytest.mark.parametrize("argv", [["tubes", "--samples", "1"], ["tubes", "--dt", "-1"], ["tubes", "--rollouts", "-1"]])
def test_bad_arguments_exit_2(argv, capsys):
    assert cli.main(argv) == 2
    assert "flightsamp tubes:" in capsys.readouterr().err


def test_version_and_usage_errors_from_a_subprocess():
    r = subprocess.run([sys.executable, "-m", "flightsamp.cli", "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.startswith("flightsamp ")
    r = subprocess.run([sys.executable, "-m", "flightsamp.cli", "tubes", "--system", "boat"], capture_output=True, text=True)
    assert r.returncode == 2 and "invalid choice" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("connect", ["udp://:14540", "udpout://127.0.0.1:9"])
def test_fly_refuses_speed_with_connect_before_reading_the_plan(connect, tmp_path, capsys):
    """--speed paces the embedded SIL vehicle only: with --connect it is one line naming --speed, exit 2, before the
    plan file is read (it holds no plan) or a link opened."""
    plan = tmp_path / "plan.json"
    plan.write_text("{}")
    assert cli.main(["fly", str(plan), "--connect", connect, "--speed", "2"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("flightsamp fly: --speed"), err


def test_every_command_runs_through_the_function_its_parser_sets():
    """set_defaults(func=…) dispatch: every command of the parser, aliases and nested commands included, names its
    function; the top-level parser alone has none (main says: choose a command)."""
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert set(sub.choices) >= {"demo", "tubes", "mission", "plan", "validate", "fly", "sitl", "replay", "review", "bench"}
    for leaf in cli._leaf_parsers(parser):
        if leaf is not parser:
            assert callable(leaf.get_default("func")) or callable(_parent_func(parser, leaf)), leaf.prog
    assert parser.get_default("func") is None


def _parent_func(parser, leaf):
    sub = next(a for a in parser._actions if a.dest == "command")
    return next(p.get_default("func") for p in sub.choices.values() if leaf.prog.startswith(p.prog + " "))


@pytest.mark.parametrize("module, command", [
    ("log", "log"), ("import_genom", "import-genom"), ("import_ulog", "import-ulog"), ("review", "review"),
    ("conformance", "conformance"), ("replay", "replay"), ("dataset", "dataset"), ("train", "train"),
    ("eval_model", "eval-model"), ("fly", "fly"), ("sitl", "sitl")])
def test_a_command_module_adds_its_one_command_run_by_its_own_function(module, command):
    """One module per command: ``flightsamp.cli.MODULE.add_parser(sub)`` adds exactly COMMAND, whose ``func`` is
    that module's, and :func:`flightsamp.cli.commands` registers it."""
    import argparse
    import importlib

    mod = importlib.import_module(f"flightsamp.cli.{module}")
    sub = argparse.ArgumentParser().add_subparsers(dest="command")
    mod.add_parser(sub)
    assert list(sub.choices) == [command]
    func = sub.choices[command].get_default("func")
    assert callable(func) and getattr(func, "__wrapped__", func).__module__ == mod.__name__
    assert mod.add_parser in cli.commands()


def test_mission_check_is_wired(capsys):
    assert cli.main(["mission", "check", str(Path(__file__).parents[2] / "missions" / "free_space.toml")]) == 0
    assert "ok" in capsys.readouterr().out


def test_bench_report_collects_a_benchmark(tmp_path, capsys):
    report = tmp_path / "REPORT.md"
    assert cli.main(["bench", "feasibility", "-o", str(report)]) == 0   # the quickest benchmark with a target (≈ 6 s)
    text = report.read_text()
    assert "## feasibility" in text and "`robust_check_20_samples_ms`" in text and "≤ 0.2" in text
    assert cli.main(["bench", "no_such_bench", "-o", str(report)]) == 2
