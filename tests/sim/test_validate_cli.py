"""``flightsamp validate`` (sim.cli) on a plan object built here (the plan file loader is replaced)."""

import json
from types import SimpleNamespace

import pytest
from sim_plans import MISSIONS, window_problem

from flightsamp.cli_args import OneLineParser
from sim import cli


@pytest.fixture(scope="module")
def plan():
    pb = window_problem()
    return SimpleNamespace(desired=pb.desired, q_n=pb.q_n, r_q=pb.r_q, mission_path=str(MISSIONS / "window.toml"),
                           gains=pb.gains, uncertainty=pb.uncertainty, params=pb.nominal)


@pytest.fixture(autouse=True)
def plan_json(tmp_path, monkeypatch):
    """The command lines name PLAN.json: an existing file in the working folder (its loader is replaced)."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "PLAN.json").write_text("{}")


def _run(argv):
    parser = OneLineParser(prog="flightsamp")   # as flightsamp.cli builds it: option errors are one line, exit 2
    cli.add_validate_parser(parser.add_subparsers(dest="command"))
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:
        return e.code
    return args.func(args)


def test_validate_writes_the_report_and_the_plot(tmp_path, monkeypatch, plan, capsys):
    monkeypatch.setattr(cli, "_load_plan", lambda path: plan)
    out, png = tmp_path / "r.json", tmp_path / "r.png"
    rc = _run(["validate", "PLAN.json", "--rollouts", "8", "--seed", "3", "--executor", "serial", "--json", str(out), "--plot", str(png)])
    assert rc == cli.EXIT_OK
    rep = json.loads(out.read_text())
    for k in ("rollouts", "seed", "success_rate", "collision_rate", "saturation_rate", "tube_coverage", "worst_tube_ratio", "wall_s"):
        assert k in rep
    assert rep["rollouts"] == 8 and rep["seed"] == 3 and rep["success_rate"] == 1.0
    assert png.stat().st_size > 10_000
    assert "success 100.0 %" in capsys.readouterr().out
    # a goal tolerance no rollout meets: success 0 < --min-success 1
    assert _run(["validate", "PLAN.json", "--rollouts", "4", "--executor", "serial", "--min-success", "1", "--goal-tolerance-m", "1e-9",
                 "-q"]) == cli.EXIT_NO_RESULT
    assert _run(["validate", "PLAN.json", "--min-success", "1.01"]) == cli.EXIT_BAD_INPUT   # a share is in [0, 1]


def test_validate_rejects_bad_input(monkeypatch, plan, capsys):
    monkeypatch.setattr(cli, "_load_plan", lambda path: SimpleNamespace(**{**vars(plan), "mission_path": "nowhere.toml"}))
    assert _run(["validate", "PLAN.json", "--executor", "serial"]) == cli.EXIT_BAD_INPUT
    assert "no such file" in capsys.readouterr().err
    monkeypatch.setattr(cli, "_load_plan", lambda path: plan)
    assert _run(["validate", "PLAN.json", "--executor", "serial", "--rate-hz", "510"]) == cli.EXIT_BAD_INPUT
    assert _run(["validate", "PLAN.json", "--rollouts", "0"]) == cli.EXIT_BAD_INPUT
