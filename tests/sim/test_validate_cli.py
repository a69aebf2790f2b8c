"""``flightsamp validate`` (flightsamp.cli.validate) on a plan object built here (the plan file loader is replaced)."""

import json
from types import SimpleNamespace

import pytest
from sim_plans import MISSIONS, window_problem

from flightsamp.cli import validate as cli
from flightsamp.cli.args import OneLineParser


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


def test_validate_defaults_to_the_process_pool():
    parser = OneLineParser(prog="flightsamp")
    cli.add_validate_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["validate", "PLAN.json"])
    assert args.executor == "process" and args.until_ci_lower is None and args.ci_level == 0.95
    assert parser.parse_args(["validate", "PLAN.json", "--executor", "dask"]).executor == "dask"


def test_validate_until_the_lower_bound_and_interval_in_text_and_json(tmp_path, monkeypatch, plan, capsys):
    monkeypatch.setattr(cli, "_load_plan", lambda path: plan)
    out = tmp_path / "r.json"
    rc = _run(["validate", "PLAN.json", "--rollouts", "8", "--seed", "1", "--executor", "serial", "--until-ci-lower", "0.9",
               "--max-rollouts", "64", "--json", str(out)])
    assert rc == cli.EXIT_OK
    rep = json.loads(out.read_text())
    assert rep["rollouts"] == 40 and rep["sequential"]["stopped"] == "reached" and rep["success_ci"]["lower"] >= 0.9
    assert rep["mission_path"].endswith("window.toml") and (tmp_path / rep["rollouts_file"]).is_file()
    cap = capsys.readouterr()
    assert "(40/40, 95 % CI 91.2–100.0 %)" in cap.out and "sequential: lower bound ≥ 0.9 reached after 5 batches of 8" in cap.out
    assert cap.err.count("lower bound") == 5   # one progress line a batch
    for bad in (["--until-ci-lower", "1"], ["--until-ci-lower", "0"], ["--ci-level", "0.3"], ["--max-rollouts", "0"]):
        assert _run(["validate", "PLAN.json", *bad]) == cli.EXIT_BAD_INPUT


def test_validate_warns_when_the_rollouts_leave_their_tubes_even_quiet(tmp_path, monkeypatch, plan, capsys):
    narrow = SimpleNamespace(**{**vars(plan), "r_q": 0.6 * plan.r_q})
    monkeypatch.setattr(cli, "_load_plan", lambda path: narrow)
    assert _run(["validate", "PLAN.json", "--rollouts", "8", "--seed", "2", "--executor", "serial", "-q"]) == cli.EXIT_OK
    cap = capsys.readouterr()
    assert cap.out == "" and "flightsamp validate: WARNING: rollouts leave their tubes" in cap.err
    monkeypatch.setattr(cli, "_load_plan", lambda path: plan)
    assert _run(["validate", "PLAN.json", "--rollouts", "8", "--seed", "2", "--executor", "serial", "-q"]) == cli.EXIT_OK
    assert "WARNING" not in capsys.readouterr().err
