"""Messages as the README documents them: ``-q/--quiet`` and ``-v/--verbose`` on every command (logging levels), and
"compiling … (first run only, ≈ N s)" before a first compile, not on later runs."""

from __future__ import annotations

import argparse
import logging
import os
import subprocess
import sys
from pathlib import Path

import pytest

from flightsamp.cli import _leaf_parsers, build_parser, configure_logging

ROOT = Path(__file__).resolve().parents[2]


def _commands():
    parser = build_parser()
    return [leaf for leaf in _leaf_parsers(parser) if leaf is not parser]


def test_every_command_takes_quiet_and_verbose():
    leaves = _commands()
    assert len(leaves) >= 18
    for leaf in leaves:
        for opt in ("-q", "--quiet", "-v", "--verbose"):
            assert opt in leaf._option_string_actions, f"{leaf.prog}: no {opt}"


@pytest.mark.parametrize(("argv", "level"), [
    (["-q", "tubes"], logging.WARNING), (["tubes", "--quiet"], logging.WARNING),
    (["-v", "tubes"], logging.DEBUG), (["mission", "check", "missions/window.toml", "-v"], logging.DEBUG),
    (["plan", "missions/window.toml", "-q"], logging.WARNING),     # plan's own -q (no summary) lowers the logging level too
    (["tubes"], logging.WARNING),                    # not a terminal (pytest's capture): warnings and errors only
])
def test_levels(argv, level):
    args = build_parser().parse_args(argv)
    assert configure_logging(args) == level
    assert logging.getLogger("flightsamp").level == level


def test_a_terminal_gets_info(monkeypatch):
    class Tty:
        def isatty(self):
            return True

        def write(self, s):
            pass

    monkeypatch.setattr(sys, "stderr", Tty())
    assert configure_logging(argparse.Namespace()) == logging.INFO
    assert configure_logging(argparse.Namespace(quiet=True)) == logging.WARNING


def _tubes(cache: Path, *extra):
    env = dict(os.environ, FLIGHTSAMP_CACHE_DIR=str(cache))
    return subprocess.run([sys.executable, "-m", "flightsamp.cli", "tubes", "--system", "diff_drive", "--samples", "10", *extra],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)


def test_compile_message_on_the_first_run_only(tmp_path):
    first = _tubes(tmp_path, "-v")
    assert first.returncode == 0, first.stderr
    lines = [line for line in first.stderr.splitlines() if "compiling" in line]
    assert len(lines) == 1 and "diff_drive_dfl sensitivity kernels" in lines[0] and "first run only, ≈" in lines[0], first.stderr
    assert "tubes of the built-in example" in first.stdout
    second = _tubes(tmp_path, "-v")
    assert second.returncode == 0 and "compiling" not in second.stderr, second.stderr
    quiet = _tubes(tmp_path / "fresh", "-q")
    assert quiet.returncode == 0 and quiet.stderr == "", quiet.stderr


@pytest.mark.parametrize(("flags", "forwarded"), [(["-q"], ["-q"]), (["-v"], ["-v"]), ([], [])])
def test_demo_passes_its_verbosity_to_every_step(flags, forwarded, tmp_path):
    from flightsamp.cli.demo import run_demo

    calls = []

    def fake_main(argv):
        calls.append(list(argv))
        return 1   # the plan step "fails": the demo stops there

    args = build_parser().parse_args(["demo", "--out", str(tmp_path / "demo"), *flags])
    assert run_demo(args, fake_main) == 1
    assert len(calls) == 1 and calls[0][: len(forwarded)] == forwarded and calls[0][len(forwarded)] == "plan"
