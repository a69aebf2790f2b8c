"""The bad command lines of issue 19, end to end (``python -m flightsamp.cli`` / ``python -m flightsamp.sim.sitl`` subprocesses):
exit 2, one line on stderr that names the option, no traceback, and nothing started (no vehicle, no Monte Carlo run,
no flight) before the refusal."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _free_port() -> int:
    """A TCP port nothing listens on (bound, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("e2e")
    (d / "plan.json").write_text('{"format": "not a plan"}')
    (d / "afile").write_text("x")
    return d


def _run(*argv, module="flightsamp.cli", timeout_s=25):
    return subprocess.run([sys.executable, "-m", module, *map(str, argv)], capture_output=True, text=True, cwd=ROOT,
                          timeout=timeout_s)


CASES = [
    (("fly", "{plan}", "--speed", "0"), "--speed"),
    (("fly", "{plan}", "--speed", "-1"), "--speed"),
    (("fly", "{plan}", "--speed", "nan"), "--speed"),
    (("fly", "{plan}", "--sysid", "999"), "--sysid"),
    (("fly", "{plan}", "--rate", "-5"), "--rate"),
    (("fly", "{plan}", "--rate", "0"), "--rate"),
    (("fly", "{plan}", "--tube-k", "nan"), "--tube-k"),
    (("fly", "{plan}", "--tube-k", "-1"), "--tube-k"),
    (("fly", "{plan}", "--json", "{afile}/x.json"), "--json"),
    (("sitl", "--port", "99999", "--duration", "0.5"), "--port"),
    (("sitl", "--plan", "{tmp}/missing.json", "--port", "0", "--duration", "0.5"), "--plan"),
    (("sitl", "--start", "1,2", "--port", "0", "--duration", "0.5"), "--start"),
    (("sitl", "--start", "nan,0,0", "--port", "0", "--duration", "0.5"), "--start"),
    (("sitl", "--speed", "0", "--port", "0", "--duration", "0.5"), "--speed"),
    (("validate", "{plan}", "--min-success", "nan"), "--min-success"),
    (("validate", "{plan}", "--mocap-pos-sigma-m", "-1"), "--mocap-pos-sigma-m"),
    (("validate", "{plan}", "--json", "{afile}/x.json"), "--json"),
    (("conformance", "{plan}", "--gains", "{{not json"), "--gains"),
]


@pytest.mark.parametrize("argv, option", CASES, ids=[" ".join(a) for a, _ in CASES])
def test_a_listed_bad_option_is_one_line_exit_2_before_any_work(files, argv, option):
    argv = [a.format(plan=files / "plan.json", afile=files / "afile", tmp=files) for a in argv]
    r = _run(*argv)
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert r.stderr.count("\n") == 1 and option in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert r.stdout == "", r.stdout   # nothing started: the SIL vehicle prints its port, a flight its result


def test_sim_sitl_refuses_a_bad_port_on_one_line():
    r = _run("--port", "99999", "--duration", "0.5", module="flightsamp.sim.sitl")
    assert r.returncode == 2 and r.stderr.startswith("python -m flightsamp.sim.sitl: argument --port:") and r.stderr.count("\n") == 1, r.stderr
    assert "Traceback" not in r.stderr and r.stdout == ""


def test_sitl_with_a_file_that_is_not_a_plan_is_one_line_exit_2_before_the_vehicle_starts(files):
    r = _run("sitl", "--plan", files / "plan.json", "--port", "0", "--duration", "0.5")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
    assert str(files / "plan.json") in r.stderr and r.stdout == ""


def test_an_unreachable_scheduler_is_refused_before_the_plan_is_even_read(files):
    """Nothing listens on the port: the connect is refused at once (exit 2), not Dask's 30 s timeout and a traceback;
    the plan file is not a plan, so an exit 2 naming the scheduler shows the check came first."""
    address = f"tcp://127.0.0.1:{_free_port()}"
    r = _run("validate", files / "plan.json", "--scheduler", address)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and f"scheduler {address} not reachable" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


def test_a_file_that_is_no_model_checkpoint_is_bad_input(files, capsys):
    from flightsamp import cli

    capsys.readouterr()
    assert cli.main(["eval-model", str(files / "plan.json")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a tube model checkpoint" in err, err


def test_an_unreachable_dataset_scheduler_is_refused_before_any_trajectory(files, capsys):
    from flightsamp import cli

    address = f"tcp://127.0.0.1:{_free_port()}"
    capsys.readouterr()
    assert cli.main(["dataset", str(files / "ds"), "--train", "2", "--val", "0", "--test", "0", "--scheduler", address]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"scheduler {address} not reachable" in err, err
    assert not (files / "ds" / "train.npz").exists()
