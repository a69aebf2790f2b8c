"""``--ranges RANGES.json`` of conformance, review and validate is read by one helper
(:func:`flightsamp.cli._logs_common.load_ranges_arg`): a file that is missing, not JSON, or not a calibrate result of a
supported format and version is refused in one line naming the file, exit 2, before the command reads its input or
writes anything. The checks of each field of a calibrate result are in tests/calibration/test_ranges_cli.py."""

from __future__ import annotations

import json

import pytest

from flightsamp import cli
from flightsamp.calibration.model import RANGES_FORMAT, RANGES_VERSION
from flightsamp.cli._logs_common import load_ranges_arg

#: (name, the ranges file's text or None for no file, what the one error line says)
BAD_RANGES = [
    ("missing", None, "no such file"),
    ("corrupt", '{"format": "flightsamp-calibrated-ranges", "version": 2, "ranges": {', "not JSON"),
    ("format", json.dumps({"format": "flightsamp-plan", "version": RANGES_VERSION}), "format 'flightsamp-plan'"),
    ("version", json.dumps({"format": RANGES_FORMAT, "version": RANGES_VERSION + 1}),
     f"version {RANGES_VERSION + 1} is not supported"),
]


def _argv(command: str, tmp_path, ranges) -> tuple[list[str], list]:
    """The command line of ``command`` with ``--ranges ranges`` and an output file; the outputs it would write."""
    log = tmp_path / "flight.mcap"     # never read: --ranges is refused first
    plan = tmp_path / "plan.json"
    log.write_bytes(b"not read")
    plan.write_text("{}")
    out = {"conformance": tmp_path / "out.json", "review": tmp_path / "out.rrd", "validate": tmp_path / "report.json"}[command]
    argv = {"conformance": ["conformance", str(log), "--json", str(out)],
            "review": ["review", str(log), "-o", str(out)],
            "validate": ["validate", str(plan), "--executor", "serial", "--json", str(out)]}[command]
    return [*argv, "--ranges", str(ranges)], [out]


@pytest.mark.parametrize("name, text, says", BAD_RANGES, ids=[b[0] for b in BAD_RANGES])
@pytest.mark.parametrize("command", ["conformance", "review", "validate"])
def test_a_bad_ranges_file_is_one_line_exit_2_and_nothing_written(tmp_path, capsys, command, name, text, says):
    ranges = tmp_path / "ranges.json"
    if text is not None:
        ranges.write_text(text)
    argv, outputs = _argv(command, tmp_path, ranges)
    before = sorted(p.name for p in tmp_path.iterdir())
    capsys.readouterr()
    assert cli.main(argv) == 2
    cap = capsys.readouterr()
    assert cap.err.count("\n") == 1 and cap.err.startswith(f"flightsamp {command}: "), cap.err
    assert str(ranges) in cap.err and says in cap.err and "Traceback" not in cap.err, cap.err
    assert cap.out == ""
    assert not any(p.exists() for p in outputs)
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_a_ranges_file_gone_after_the_command_line_was_read_is_one_line(tmp_path, capsys):
    """The file that ``--ranges`` checked at parse time may vanish before it is read: the OS error, one line."""
    gone = tmp_path / "ranges.json"
    assert load_ranges_arg("review", gone) is None
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"flightsamp review: {gone}: "), err
    assert "No such file" in err, err
