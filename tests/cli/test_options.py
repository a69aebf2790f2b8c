"""Every option of every command is checked when the command line is parsed (issue 19): a bad value is one line on
stderr and exit 2, a good one is finite and in range; outputs are checked before the work starts.

Parse level, in-process (the parser of ``flightsamp.cli``, no command is run): property tests over option values
with hypothesis. The listed end-to-end cases are in ``test_options_e2e.py``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import math
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flightsamp import cli
from flightsamp.cli import tubes as cli_tubes


def _commands(parser, path=()):
    """(command words, sub-parser) of every leaf command of ``parser``."""
    leaves = []
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            for name, sp in a.choices.items():
                leaves += _commands(sp, (*path, name))
    return leaves or [(path, parser)]


PARSER = cli.build_parser()
COMMANDS = dict(_commands(PARSER))
#: free-text values that a command checks itself at its start (one line, exit 2), not when parsing
FREE_TEXT = {("mission", "check", "files"), ("bench", "names")}
#: bounded by PX4's parameter metadata (COM_OF_LOSS_T 0-60 s) when the command starts, not when parsing
ELSEWHERE = {("sitl", "--com-of-loss-t")}   # checked when sitl starts (flightsamp.sim.sitl.params), see tests/sim/sitl/test_sitl_params.py


def _options():
    """(command words, option string or positional dest) of every action that takes a value."""
    out = []
    for path, sp in COMMANDS.items():
        for a in sp._actions:
            if isinstance(a, argparse._HelpAction) or a.nargs == 0:
                continue
            out.append((path, max(a.option_strings, key=len) if a.option_strings else a.dest, a))
    return out


OPTIONS = _options()


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("opts")
    (d / "in.json").write_text("{}")
    (d / "in.toml").write_text("")
    (d / "indir").mkdir()
    (d / "afile").write_text("x")
    return d


def _spec(path: tuple, files: Path) -> tuple[dict, dict]:
    """({positional dest: value}, {option: value}) of a command line of ``path`` with its positionals and required
    options (existing inputs, writable outputs)."""
    f, out = str(files / "in.json"), str(files / "out" / "o.bin")
    return {
        ("mission", "check"): ({"files": str(files / "in.toml")}, {}),
        ("plan",): ({"mission": str(files / "in.toml")}, {}),
        ("validate",): ({"plan": f}, {}),
        ("fly",): ({"plan": f}, {}),
        ("log", "info"): ({"file": f}, {}),
        ("log", "recover"): ({"file": f}, {"--output": out}),
        ("import-genom",): ({"folder": str(files / "indir")}, {"--output": out}),
        ("import-ulog",): ({"file": f}, {"--output": out}),
        ("review",): ({"input": f}, {"--output": out}),
        ("conformance",): ({"log": f}, {}),
        ("replay",): ({"log": f}, {}),
        ("calibrate",): ({"logs": f}, {}),
        ("dataset",): ({"out": str(files / "ds")}, {}),
        ("train",): ({"data": str(files / "indir")}, {"--output": out}),
    }.get(path, ({}, {}))


def _argv(path: tuple, files: Path, override: dict | None = None) -> list[str]:
    """The command line of ``path`` (:func:`_spec`) with ``override`` ({dest or option: value}) replacing or adding
    values; options as ``--opt=value``, positionals after ``--`` (so a value may start with a dash)."""
    pos, opts = _spec(path, files)
    pos, opts = dict(pos), dict(opts)
    for k, v in (override or {}).items():
        (opts if k.startswith("-") else pos)[k] = v
    order = [a.dest for a in COMMANDS[path]._actions if not a.option_strings and a.nargs != 0]
    positionals = [pos[d] for d in order if d in pos]
    return [*path, *(f"{k}={v}" for k, v in opts.items()), *(["--", *positionals] if positionals else [])]


def _parse(argv):
    """(Namespace or None, exit code or None, stderr) of parsing ``argv``; any other exception propagates."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            return PARSER.parse_args(argv), None, err.getvalue()
        except SystemExit as e:
            return None, e.code, err.getvalue()


def _non_finite(v) -> bool:
    if isinstance(v, float):
        return not math.isfinite(v)
    if isinstance(v, (list, tuple)):
        return any(_non_finite(x) for x in v)
    if isinstance(v, dict):
        return any(_non_finite(x) for x in v.values())
    if hasattr(v, "vector"):   # LeeGains
        return any(not math.isfinite(x) for x in v.vector())
    return False


#: (command, option) → what a parsed value must satisfy
RANGES = {
    (("fly",), "--speed"): lambda v: 0 < v <= 100,
    (("sitl",), "--speed"): lambda v: 0 < v <= 100,
    (("fly",), "--rate"): lambda v: v is None or 2 < v <= 1000,
    (("fly",), "--tube-k"): lambda v: 0 < v <= 100,
    (("fly",), "--stale-ms"): lambda v: 0 < v <= 10000,
    (("fly",), "--late-ms"): lambda v: 0 < v <= 10000,
    (("fly",), "--sysid"): lambda v: isinstance(v, int) and 1 <= v <= 255,
    (("replay",), "--sysid"): lambda v: isinstance(v, int) and 1 <= v <= 255,
    (("sitl",), "--port"): lambda v: isinstance(v, int) and 0 <= v <= 65535,
    (("sitl",), "--start"): lambda v: isinstance(v, tuple) and len(v) == 3,
    (("sitl",), "--com-obl-rc-act"): lambda v: v is None or 0 <= v <= 7,
    (("validate",), "--min-success"): lambda v: v is None or 0 <= v <= 1,
    (("validate",), "--mocap-pos-sigma-m"): lambda v: v >= 0,
    (("validate",), "--mocap-att-sigma-rad"): lambda v: v >= 0,
    (("validate",), "--mocap-latency-s"): lambda v: v >= 0,
    (("validate",), "--motor-tau-s"): lambda v: v >= 0,
    (("validate",), "--rate-hz"): lambda v: 0 < v <= 1e5,
    (("validate",), "--rollouts"): lambda v: v >= 1,
    (("validate",), "--max-rollouts"): lambda v: v >= 1,
    (("validate",), "--until-ci-lower"): lambda v: v is None or 0 < v < 1,
    (("validate",), "--ci-level"): lambda v: 0.5 < v < 1,
    (("calibrate",), "--target-coverage"): lambda v: 0 < v < 1,
    (("tubes",), "--samples"): lambda v: 2 <= v <= 100_000,
    (("tubes",), "--dt"): lambda v: 1e-4 <= v <= 1,
    (("tubes",), "--substeps"): lambda v: 1 <= v <= 1000,
    (("validate",), "--hold-s"): lambda v: v is None or 0 <= v <= 3600,
    (("validate",), "--controller-rate-hz"): lambda v: 0 < v <= 1e5,
    (("import-ulog",), "--plan-start"): lambda v: v is None or v >= 0,
    (("log", "fetch"), "--id"): lambda v: v is None or (isinstance(v, int) and 0 <= v <= 65535),
    (("log", "fetch"), "--timeout"): lambda v: 0.1 <= v <= 86400,
    (("log", "fetch"), "--sysid"): lambda v: isinstance(v, int) and 1 <= v <= 255,
}

def _file(v) -> bool:
    return v is None or (Path(v).exists() and not Path(v).is_dir())


def _exists(v) -> bool:
    return v is None or all(Path(x).exists() for x in (v if isinstance(v, list) else [v]))


def _nearest_existing(p: Path) -> Path:
    p = p.absolute()
    while not p.exists() and p.parent != p:
        p = p.parent
    return p


def _output(v) -> bool:
    return v is None or (not Path(v).is_dir() and _nearest_existing(Path(v).parent).is_dir())


def _output_dir(v) -> bool:
    return (Path(v).is_dir() or not Path(v).exists()) and _nearest_existing(Path(v)).is_dir()


def _url(v) -> bool:
    from flightsamp.bridge.link import Link, LinkError

    try:
        return v is None or bool(Link.parse_url(v))
    except LinkError:
        return False


def _address(v) -> bool:
    if v is None:
        return True
    scheme, sep, rest = v.partition("://")
    if sep and scheme in ("inproc", "ucx"):
        return True
    host, _, port = (rest if sep else v).rpartition(":")
    return bool(host) and port.isdigit() and 0 < int(port) < 65536


def _delta_p(v) -> bool:
    import numpy as np

    from flightsamp.logs.conformance import parse_delta_p

    return v is None or bool(np.all(np.isfinite(parse_delta_p(v).delta)))


def _planner(v) -> bool:
    from flightsamp.planning.registry import PLANNERS

    return v is None or v in PLANNERS


for _cmd, _opt in [(("demo",), "--mission"), (("plan",), "mission"), (("log", "info"), "file"), (("log", "recover"), "file"),
                   (("import-genom",), "--mission"), (("review",), "--mission"), (("conformance",), "--plan"),
                   (("replay",), "log"), (("replay",), "--plan"),
                   (("import-ulog",), "file"), (("import-ulog",), "--plan"), (("replay",), "--signing-key"), (("validate",), "plan"),
                   (("fly",), "plan"), (("fly",), "--signing-key"), (("sitl",), "--signing-key"), (("sitl",), "--plan"),
                   (("eval-model",), "model"), (("conformance",), "--ranges"), (("review",), "--ranges"),
                   (("validate",), "--ranges")]:
    RANGES[(_cmd, _opt)] = _file
for _cmd, _opt in [(("import-genom",), "folder"), (("train",), "data")]:
    RANGES[(_cmd, _opt)] = lambda v: Path(v).is_dir()
for _cmd, _opt in [(("review",), "input"), (("conformance",), "log"), (("calibrate",), "logs"), (("eval-model",), "--data")]:
    RANGES[(_cmd, _opt)] = _exists
RANGES.update({
    (("demo",), "--out"): _output_dir, (("dataset",), "out"): _output_dir,
    (("fly",), "--connect"): _url, (("replay",), "--connect"): _url, (("log", "fetch"), "--connect"): _url,
    (("validate",), "--scheduler"): _address, (("dataset",), "--scheduler"): _address,
    (("review",), "--delta-p"): _delta_p, (("conformance",), "--delta-p"): _delta_p,
    (("demo",), "--planner"): _planner, (("plan",), "--planner"): _planner,
    (("conformance",), "--gains"): lambda v: v is None or hasattr(v, "vector"),
    (("replay",), "--speed"): lambda v: v is None or (isinstance(v, float) and v > 0),
    (("fly",), "--mocap"): lambda v: v is None or v.partition(":")[0] in (
        "sil", "none", "mock", "replay", "vicon", "optitrack", "qualisys", "vrpn", "nokov", "motionanalysis"),
    (("sitl",), "--remote"): lambda v: v is None or (isinstance(v, tuple) and 0 < v[1] < 65536),
    (("sitl",), "--mocap-to"): lambda v: v is None or (isinstance(v, tuple) and 0 < v[1] < 65536),
    (("calibrate",), "--margin"): lambda v: v in ("loo", "group-loo", "group-l2o") or (isinstance(v, float) and v >= 1),
    (("calibrate",), "--reference-delays"): lambda v: isinstance(v, tuple) and len(v) > 0 and min(v) >= 0,
    (("train",), "--device"): lambda v: v in ("cpu", "mps", "cuda") or (v.startswith("cuda:") and v[5:].isdigit()),
})
# every output file path: not a directory, the nearest existing folder above it a directory


VALUES = st.one_of(
    st.sampled_from(["nan", "NaN", "inf", "-inf", "1e309", "-1", "0", "-0", "1", "2", "3", "100", "255", "256", "999",
                     "65535", "65536", "99999", "1,2", "1,2,3", "nan,0,0", "0,0,inf", "1e38,0,0", "", " ", "max",
                     "{not json", '{"k_x": [1, 2, 3]}', "tcp://127.0.0.1:9", "tcp://h:99999", "udp://:14540",
                     "udpout://127.0.0.1:0", "127.0.0.1:14540", ":0", "a\nb", "x\x00y", "/", ".", "chapter6", "m=nan%"]),
    st.floats(allow_nan=True, allow_infinity=True).map(str),
    st.integers(min_value=-(10**12), max_value=10**12).map(str),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=4).map(lambda v: ",".join(map(str, v))),
    st.text(max_size=12),
)


@pytest.mark.parametrize("path, opt, action", [
    pytest.param(p, o, a, id=f"{' '.join(p)} {o}",
                 marks=[pytest.mark.skip(reason="checked when sitl starts: tests/sim/sitl/test_sitl_params.py")] if (*p, o) in ELSEWHERE else [])
    for p, o, a in OPTIONS])
@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(value=VALUES)
def test_an_option_value_parses_finite_and_in_range_or_is_one_line_exit_2(files, path, opt, action, value):
    argv = _argv(path, files, {opt: value})
    args, code, err = _parse(argv)
    if args is None:
        assert code == 2, (argv, code, err)
        assert err.count("\n") == 1 and err.startswith(f"flightsamp {' '.join(path)}"), (argv, err)
        assert "Traceback" not in err
        return
    assert not any(_non_finite(v) for v in vars(args).values()), (argv, vars(args))
    dest = action.dest
    check = RANGES.get((path, opt), _output if (path, opt) in OUTPUTS else None)
    if check is not None:
        assert check(getattr(args, dest)), (argv, getattr(args, dest))


def test_every_option_that_takes_a_value_is_typed_or_has_choices():
    """No raw ``type=float``/``int`` (they accept nan, inf, negative and out-of-range values) and no untyped text."""
    loose = []
    for path, opt, a in OPTIONS:
        if (*path, opt) in FREE_TEXT | ELSEWHERE or a.choices:
            continue
        if a.type in (None, float, int, str):
            loose.append(f"{' '.join(path)} {opt}")
    assert not loose, f"options without a validator: {loose}"


# ------------------------------------------------------------------------------------------- output paths
OUTPUTS = [(("tubes",), "--json"), (("plan",), "--output"), (("plan",), "--stats"), (("validate",), "--json"),
           (("validate",), "--plot"), (("fly",), "--log"), (("fly",), "--json"), (("log", "recover"), "--output"),
           (("import-genom",), "--output"), (("import-ulog",), "--output"), (("import-ulog",), "--json"),
           (("log", "fetch"), "--output"), (("review",), "--output"), (("conformance",), "--json"),
           (("conformance",), "--plot"), (("replay",), "--output"), (("replay",), "--json"), (("calibrate",), "--json"),
           (("train",), "--output"), (("train",), "--curves"), (("train",), "--card"), (("eval-model",), "--json"),
           (("bench",), "--output")]


@pytest.mark.parametrize("path, opt", OUTPUTS, ids=[f"{' '.join(p)} {o}" for p, o in OUTPUTS])
@pytest.mark.parametrize("bad", ["under_a_file", "a_directory"])
def test_an_output_under_a_file_or_an_existing_directory_is_refused_when_parsing(files, path, opt, bad):
    target = files / "afile" / "x.png" if bad == "under_a_file" else files / "indir"
    args, code, err = _parse(_argv(path, files, {opt: str(target)}))
    assert args is None and code == 2 and err.count("\n") == 1 and opt in err, err


@pytest.mark.parametrize("path, opt", OUTPUTS, ids=[f"{' '.join(p)} {o}" for p, o in OUTPUTS])
def test_an_output_in_a_new_folder_is_accepted_and_the_folder_created_by_main(files, path, opt):
    target = files / "new" / path[-1] / opt.strip("-") / "x.png"
    args, code, err = _parse(_argv(path, files, {opt: str(target)}))
    assert args is not None, err
    from flightsamp.cli.args import make_output_folders

    make_output_folders(args)
    assert target.parent.is_dir() and not target.exists()


@pytest.mark.parametrize("argv", [["demo", "--out"], ["dataset"]])
def test_an_output_folder_that_is_a_file_is_refused(files, argv):
    args, code, err = _parse([*argv, str(files / "afile")])
    assert args is None and code == 2 and err.count("\n") == 1 and "not a directory" in err, err


def test_a_mocap_replay_source_must_exist_and_a_scheduler_needs_a_port(files):
    for argv, needle in ((["fly", str(files / "in.json"), "--mocap", "replay:missing.mcap"], "--mocap"),
                         (["fly", str(files / "in.json"), "--mocap", "kinect:host"], "--mocap"),
                         (["fly", str(files / "in.json"), "--connect", "udp://:99999"], "--connect"),
                         (["validate", str(files / "in.json"), "--scheduler", "tcp://host"], "--scheduler"),
                         (["dataset", str(files / "ds"), "--scheduler", "tcp://host:0"], "--scheduler"),
                         (["plan", str(files / "in.toml"), "--option", "step=NaN"], "--option"),
                         (["plan", str(files / "in.toml"), "--option", "step=1e400"], "--option"),
                         (["conformance", str(files / "in.json"), "--delta-p", "m=nan%"], "--delta-p"),
                         (["conformance", str(files / "in.json"), "--gains", '{"k_q": [1, 2, 3]}'], "--gains"),
                         (["calibrate", str(files / "in.json"), "--reference-delays", "0,nan"], "--reference-delays"),
                         (["calibrate", str(files / "in.json"), "--margin", "inf"], "--margin"),
                         (["train", str(files / "indir"), "-o", str(files / "m.pt"), "--device", "gpu0"], "--device")):
        args, code, err = _parse(argv)
        assert args is None and code == 2 and err.count("\n") == 1 and needle in err, (argv, err)
    args, _, err = _parse(["plan", str(files / "in.toml"), "--option", "step=0.5", "--option", "name=abc"])
    assert args is not None and dict(args.option) == {"step": 0.5, "name": "abc"}, err


# ------------------------------------------------------------------------------------------- the promise of main()
def test_a_bug_or_an_interrupt_inside_a_command_is_one_line_and_exit_1(monkeypatch, capsys):
    for exc, needle in ((ZeroDivisionError("division by zero\nsecond line"), "internal error: ZeroDivisionError: division by zero"),
                        (KeyboardInterrupt(), "interrupted")):
        def boom(args, exc=exc):
            raise exc

        monkeypatch.setattr(cli_tubes, "_cmd_tubes", boom)
        monkeypatch.delenv("FLIGHTSAMP_TRACEBACK", raising=False)
        capsys.readouterr()
        assert cli.main(["tubes"]) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("flightsamp tubes: ") and needle in err, err
    monkeypatch.setenv("FLIGHTSAMP_TRACEBACK", "1")
    monkeypatch.setattr(cli_tubes, "_cmd_tubes", lambda args: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        cli.main(["tubes"])


def test_usage_errors_help_and_version_return_their_code_in_process(capsys):
    assert cli.main(["fly"]) == 2 and capsys.readouterr().err.count("\n") == 1   # the plan is required
    assert cli.main(["--version"]) == 0 and cli.main(["tubes", "--help"]) == 0


@pytest.mark.parametrize("argv, needle", [
    (["validate", "{plan}", "--json", "{plan}"], "must differ from the input"),
    (["plan", "{mission}", "-o", "{mission}"], "must differ from the input"),
    (["fly", "{plan}", "--log", "{tmp}/o.mcap", "--json", "{tmp}/../{tmpname}/o.mcap"], "name the same file"),
    (["conformance", "{plan}", "--json", "{tmp}/c.json", "--plot", "{tmp}/c.json"], "--plot"),   # not a plot extension
])
def test_an_output_that_would_overwrite_an_input_or_another_output_is_refused_before_the_work(files, capsys, argv, needle):
    argv = [a.format(plan=files / "in.json", mission=files / "in.toml", tmp=files, tmpname=files.name) for a in argv]
    before = (files / "in.json").read_text(), (files / "in.toml").read_text()
    capsys.readouterr()
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err, err
    assert ((files / "in.json").read_text(), (files / "in.toml").read_text()) == before and not (files / "o.mcap").exists()
