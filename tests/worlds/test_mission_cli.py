"""``flightsamp mission check FILE``: exit codes and one-line errors, tested through an argparse parser."""

from __future__ import annotations

import argparse
import io

import pytest
from worlds_testdata import MINIMAL, SHIPPED

from flightsamp.cli.mission import EXIT_BAD_INPUT, EXIT_OK, add_mission_parser, run_mission

GOAL_IN_BLOCK = MINIMAL.replace("pos_m = [1.5, 0.0, 1.0]", "pos_m = [0.0, 0.0, 1.0]")


def run(argv):
    parser = argparse.ArgumentParser(prog="flightsamp")
    add_mission_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    out, err = io.StringIO(), io.StringIO()
    code = run_mission(args, out=out, err=err)
    return code, out.getvalue(), err.getvalue()


def test_shipped_missions_pass(capfd):
    code, out, err = run(["mission", "check", *map(str, SHIPPED)])
    assert code == EXIT_OK and err == ""
    assert out.count(": ok (") == len(SHIPPED)
    captured = capfd.readouterr()  # pybullet's banner does not leak onto the terminal
    assert "pybullet" not in captured.out + captured.err


@pytest.mark.parametrize(
    "text,needle",
    [
        ("not toml at all [", "(syntax)"),
        (MINIMAL.replace("version = 1", "version = 2"), "version: unsupported version 2"),
        (MINIMAL.replace("size_m = [0.4, 0.4, 2.0]", "size_m = [0.4, 0.4, -2.0]"), "world.obstacles[0].size_m[2]: must be > 0"),
        (GOAL_IN_BLOCK, "goal.pos_m: goal state collides with obstacle 'block'"),
    ],
)
def test_bad_file_exits_2_with_one_line(tmp_path, text, needle):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    code, out, err = run(["mission", "check", str(f)])
    assert code == EXIT_BAD_INPUT
    assert err.count("\n") == 1 and err.startswith(f"{f}: ") and needle in err
    assert "Traceback" not in err


def test_good_and_bad_files_together(tmp_path):
    good, bad = tmp_path / "good.toml", tmp_path / "bad.toml"
    good.write_text(MINIMAL)
    bad.write_text(MINIMAL + "\nextra = 1\n")
    code, out, err = run(["mission", "check", "-q", str(good), str(bad)])
    assert code == EXIT_BAD_INPUT and out == "" and err.count("\n") == 1 and "goal.extra: unknown key" in err


def test_missing_file_and_no_collisions_flag(tmp_path):
    code, _, err = run(["mission", "check", str(tmp_path / "none.toml")])
    assert code == EXIT_BAD_INPUT and "no such file" in err
    f = tmp_path / "m.toml"
    f.write_text(MINIMAL.replace("pos_m = [1.5, 0.0, 1.0]", "pos_m = [0.0, 0.0, 1.0]"))
    assert run(["mission", "check", "--no-collisions", str(f)])[0] == EXIT_OK


def test_check_is_required():
    parser = argparse.ArgumentParser(prog="flightsamp")
    add_mission_parser(parser.add_subparsers(dest="command"))
    with pytest.raises(SystemExit):
        parser.parse_args(["mission"])
