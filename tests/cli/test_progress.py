"""Progress bars (flightsamp.progress): forced on with FLIGHTSAMP_PROGRESS=1 every long command draws a tqdm bar on
stderr while its stdout and its files are those of a run without bars (same seed); -q prints nothing on stderr; bars
stay off on a stderr that is not a terminal unless forced."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import pytest

from flightsamp import cli, progress
from flightsamp.cli import bench

ROOT = Path(__file__).resolve().parents[2]
FREE = str(ROOT / "missions" / "free_space.toml")
FLIGHTS = ROOT / "data" / "camp-flights" / "window"
LOGS = [str(FLIGHTS / "RRTstar" / "Traj_0"), str(FLIGHTS / "SARRTstar" / "Traj_0")]
#: the wall times printed in summaries (", 0.22 s ->", "(0.41 s)", "wall 1.2 s"): the only part of stdout that may differ
WALL = re.compile(r"\d+(\.\d+)? s\b")


@pytest.fixture(autouse=True)
def _library_default():
    yield
    progress.reset()


def _run(argv, monkeypatch, capsys, forced: bool) -> tuple[int, str, str]:
    if forced:
        monkeypatch.setenv(progress.ENV, "1")
    else:
        monkeypatch.delenv(progress.ENV, raising=False)
    capsys.readouterr()
    rc = cli.main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def _three_runs(monkeypatch, capsys, output: str, argv, keep) -> dict:
    """``{run: keep(path, stdout, stderr)}`` of ``cli.main(argv(path))`` not forced ("plain"), forced ("bars") and forced
    with -q ("quiet"), ``path`` the run's output file (``output`` with ``{}`` the run's name); each run must exit 0."""
    runs = {}
    for name, forced, extra in (("plain", False, []), ("bars", True, []), ("quiet", True, ["-q"])):
        path = Path(output.format(name))
        rc, out, err = _run([*argv(path), *extra], monkeypatch, capsys, forced)
        assert rc == 0, err
        runs[name] = keep(path, out, err)
    return runs


def _bar_lines(err: str, desc: str) -> list[str]:
    return [ln for ln in err.replace("\r", "\n").splitlines() if ln.startswith(desc) and "|" in ln]


def _same_stdout(a: str, b: str) -> None:
    assert WALL.sub("T", a) == WALL.sub("T", b)


def _json_without_walls(path: Path) -> dict:
    def strip(o):
        if isinstance(o, dict):
            return {k: strip(v) for k, v in o.items() if "wall" not in k and not k.endswith("time_s")}
        if isinstance(o, list):
            return [strip(v) for v in o]
        return o

    return strip(json.loads(path.read_text()))


def test_the_helper_is_off_quiet_or_without_a_terminal_and_on_when_forced(monkeypatch, capsys):
    monkeypatch.delenv(progress.ENV, raising=False)
    assert isinstance(progress.bar(3, "x"), progress.NullBar)          # library default: off
    progress.configure(quiet=False)
    assert not sys.stderr.isatty() and isinstance(progress.bar(3, "x"), progress.NullBar)  # not a terminal
    monkeypatch.setattr(sys, "stderr", type("Tty", (), {"isatty": lambda self: True, "write": lambda self, s: None,
                                                         "flush": lambda self: None})())
    on_a_terminal = progress.bar(3, "x")
    assert not isinstance(on_a_terminal, progress.NullBar)             # a terminal
    on_a_terminal.close()
    monkeypatch.setenv(progress.ENV, "0")
    assert isinstance(progress.bar(3, "x"), progress.NullBar)
    monkeypatch.undo()
    monkeypatch.setenv(progress.ENV, "1")
    progress.configure(quiet=True)
    assert isinstance(progress.bar(3, "x"), progress.NullBar)          # -q beats the variable
    progress.configure(quiet=False)
    with progress.bar(3, "forced", unit="u") as b:
        b.update(1)
        b.update_to(3)
    err = capsys.readouterr().err
    assert _bar_lines(err, "forced") and "3/3" in err.replace("\r", "\n")


@pytest.fixture(scope="module")
def plan_runs(tmp_path_factory):
    """``plan`` then ``validate`` of its plan, without and with bars (and with -q), in one folder per run."""
    mp = pytest.MonkeyPatch()
    runs = {}
    try:
        for name, forced, extra in (("plain", False, []), ("bars", True, []), ("quiet", True, ["-q"])):
            d = tmp_path_factory.mktemp(name)
            plan = d / "plan.json"
            mp.setenv(progress.ENV, "1") if forced else mp.delenv(progress.ENV, raising=False)
            runs[name] = {"plan_file": plan, "dir": d}
            for step, argv in (("plan", ["plan", FREE, "--planner", "sarrt", "--seed", "0", "--max-iterations", "50",
                                         "-o", str(plan), *extra]),
                               ("validate", ["validate", str(plan), "--rollouts", "6", "--seed", "1", "--executor", "serial",
                                             "--json", str(d / "v.json"), *extra])):
                import io
                from contextlib import redirect_stderr, redirect_stdout

                out, err = io.StringIO(), io.StringIO()
                with redirect_stdout(out), redirect_stderr(err):
                    rc = cli.main(argv)
                runs[name][step] = (rc, out.getvalue().replace(str(d), "D"), err.getvalue())
    finally:
        mp.undo()
        progress.reset()
    return runs


def test_plan_draws_its_iterations_and_writes_the_same_plan(plan_runs):
    plain, bars = plan_runs["plain"], plan_runs["bars"]
    assert plain["plan"][0] == bars["plan"][0] == 0
    assert plain["plan"][2] == "" and _bar_lines(bars["plan"][2], "sarrt")
    assert "it/s" in bars["plan"][2] or "s/it" in bars["plan"][2]
    _same_stdout(plain["plan"][1], bars["plan"][1])
    assert plain["plan_file"].read_bytes() == bars["plan_file"].read_bytes()


def test_validate_draws_its_rollouts_and_reports_the_same(plan_runs):
    plain, bars = plan_runs["plain"], plan_runs["bars"]
    assert plain["validate"][0] == bars["validate"][0] == 0
    lines = _bar_lines(bars["validate"][2], "Monte Carlo")
    assert lines and any("6/6" in ln for ln in lines) and plain["validate"][2] == ""
    _same_stdout(plain["validate"][1], bars["validate"][1])
    assert _json_without_walls(plain["dir"] / "v.json") == _json_without_walls(bars["dir"] / "v.json")


def test_quiet_prints_nothing_on_stderr_even_when_forced(plan_runs):
    q = plan_runs["quiet"]
    assert q["plan"][0] == 0 and q["validate"][0] == 0
    assert q["plan"][2] == "" and q["validate"][2] == ""
    assert q["plan_file"].read_bytes() == plan_runs["plain"]["plan_file"].read_bytes()


def test_calibrate_draws_its_flights(tmp_path, monkeypatch, capsys):
    if not all(Path(p).is_dir() for p in LOGS):
        pytest.fail(f"the shared real flights are missing under {FLIGHTS}")
    outs = {}
    for forced in (False, True):
        js = tmp_path / f"r{int(forced)}.json"
        rc, out, err = _run(["calibrate", *LOGS, "--no-loo", "--json", str(js)], monkeypatch, capsys, forced)
        assert rc == 0
        outs[forced] = (out.replace(str(js), "J"), err, js.read_bytes())
    assert outs[False][1] == "" and any("2/2" in ln for ln in _bar_lines(outs[True][1], "calibrate"))
    assert outs[False][0] == outs[True][0] and outs[False][2] == outs[True][2]
    rc, out, err = _run(["calibrate", *LOGS, "--no-loo", "-q"], monkeypatch, capsys, True)
    assert rc == 0 and err == ""


def test_eval_model_draws_its_fresh_trajectories(monkeypatch, capsys):
    runs = {forced: _run(["eval-model", "--fresh", "4", "--seed", "2"], monkeypatch, capsys, forced) for forced in (False, True)}
    assert runs[False][0] == runs[True][0] == 0
    assert runs[False][2] == "" and any("4/4" in ln for ln in _bar_lines(runs[True][2], "dataset test"))
    assert runs[False][1] == runs[True][1]


def test_dataset_draws_its_splits_and_writes_the_same_arrays(tmp_path, monkeypatch, capsys):
    import numpy as np

    arrays, outs = {}, {}
    for forced in (False, True):
        d = tmp_path / f"d{int(forced)}"
        rc, out, err = _run(["dataset", str(d), "--train", "3", "--val", "2", "--test", "0", "--serial", "--chunk-size", "2"],
                            monkeypatch, capsys, forced)
        assert rc == 0
        assert (err == "") if not forced else (_bar_lines(err, "dataset train") and _bar_lines(err, "dataset val"))
        outs[forced] = out.replace(str(d), "D")
        with np.load(d / "train.npz") as z:
            arrays[forced] = {k: z[k].copy() for k in z.files if k != "meta"}
    _same_stdout(outs[False], outs[True])
    assert arrays[False].keys() == arrays[True].keys() and "r_q" in arrays[True]
    for k in arrays[False]:
        np.testing.assert_array_equal(arrays[False][k], arrays[True][k])


def test_bench_draws_one_bar_over_the_benchmarks(tmp_path, monkeypatch, capsys):
    scripts = tmp_path / "bench"
    scripts.mkdir()
    for name, value in (("alpha", 1.5), ("beta", 2)):   # two tiny benchmarks: a table line and their JSON
        (scripts / f"{name}.py").write_text(
            "import json, sys\n"
            f"print('| {name} | {value} |')\n"
            f"json.dump({{'{name}_metric': {value}}}, open(sys.argv[sys.argv.index('--json') + 1], 'w'))\n")
    monkeypatch.setattr(bench, "BENCH_DIR", scripts)
    reports = {}
    for forced in (False, True):
        rep = tmp_path / f"r{int(forced)}.md"
        rc, out, err = _run(["bench", "all", "-o", str(rep)], monkeypatch, capsys, forced)
        assert rc == 0, err
        out = re.sub(r"--json \S+", "--json TMP", out.replace(str(rep), "R"))   # a temporary folder per run
        reports[forced] = (out, err, rep.read_text().split("\n", 3)[3])  # past the dated header
    assert reports[False][1] == "" and any("2/2" in ln for ln in _bar_lines(reports[True][1], "bench"))
    _same_stdout(reports[False][0], reports[True][0])
    assert WALL.sub("T", reports[False][2]) == WALL.sub("T", reports[True][2]) and "alpha_metric" in reports[True][2]


def test_the_process_pool_counts_finished_rollouts_and_reports_what_serial_reports(plan_runs):
    """Chunks of 2 rollouts on 2 processes: the bar counts every finished chunk; the report is the serial one's."""
    import io
    from contextlib import redirect_stderr, redirect_stdout

    d = plan_runs["bars"]["dir"]
    mp = pytest.MonkeyPatch()
    mp.setenv(progress.ENV, "1")
    out, err = io.StringIO(), io.StringIO()
    try:
        with redirect_stdout(out), redirect_stderr(err):
            rc = cli.main(["validate", str(plan_runs["bars"]["plan_file"]), "--rollouts", "6", "--seed", "1", "--executor", "process",
                           "--workers", "2", "--chunk-size", "2", "--json", str(d / "p.json")])
    finally:
        mp.undo()
        progress.reset()
    assert rc == 0
    assert any("6/6" in ln for ln in _bar_lines(err.getvalue(), "Monte Carlo"))
    ser, par = _json_without_walls(d / "v.json"), _json_without_walls(d / "p.json")
    for k in ("executor", "workers", "chunk_size", "rollouts_file"):
        ser.pop(k, None), par.pop(k, None)
    assert ser == par


def test_log_lines_go_above_a_drawn_bar(monkeypatch, capsys):
    """A log message while a bar is drawn is written on its own line (tqdm.write clears the bar first), and the
    handler writes plain lines when no bar is drawn."""
    import logging

    monkeypatch.setenv(progress.ENV, "1")
    progress.configure(quiet=False)
    cli.configure_logging(cli.build_parser().parse_args(["-v", "mission", "check", FREE]))
    log = logging.getLogger("flightsamp.test_progress")
    log.warning("before")
    with progress.bar(2, "drawn") as b:
        b.update(1)
        log.warning("during")
        b.update(1)
    err = capsys.readouterr().err
    lines = err.replace("\r", "\n").splitlines()
    assert "flightsamp: warning: before" in lines and "flightsamp: warning: during" in lines
    assert err.startswith("flightsamp: warning: before\n")


def test_calibrate_draws_its_cross_validation_folds_and_quiet_silences_them(tmp_path, monkeypatch, capsys):
    """Four flights of two experiments: leave-one-out draws 4 folds, leave-one-experiment-out 2; -q prints nothing."""
    logs = [str(FLIGHTS / v / t) for v in ("RRTstar", "SARRTstar") for t in ("Traj_0", "Traj_1")]
    if not all(Path(p).is_dir() for p in logs):
        pytest.fail(f"the shared real flights are missing under {FLIGHTS}")
    rc, out, err = _run(["calibrate", *logs, "--cv", "flight"], monkeypatch, capsys, True)
    assert rc == 0 and "leave-one-out coverage:" in out
    assert any("4/4" in ln for ln in _bar_lines(err, "calibrate: leave-one-out"))
    rc, out, err = _run(["calibrate", *logs, "--cv", "group"], monkeypatch, capsys, True)
    assert rc == 0 and "leave-one-experiment-out: coverage min" in out
    assert any("2/2" in ln for ln in _bar_lines(err, "calibrate: leave-one-experiment-out"))
    rc, out, err = _run(["calibrate", *logs, "--cv", "flight", "-q"], monkeypatch, capsys, True)
    assert rc == 0 and err == "" and "leave-one-out coverage:" in out


#: the flight's phases as ``fly`` prints them (flightsamp.bridge.fly.Bridge._phase), in the order they happen
PHASES = ("fly: connect:", "fly: offboard:", "fly: arm", "fly: take-off:", "fly: plan t 0.0/", "fly: landing")


def test_fly_prints_its_phases_live_in_order_when_forced_and_not_when_quiet(plan_runs, monkeypatch, capsys):
    """The lockstep flight of the plan written by ``plan``: forced on, stderr has one line per phase as it starts
    (connect, offboard, arm, take-off, plan t/T every second of plan time, landing), before the summary on stdout;
    without a terminal and not forced, and with -q, no phase line."""
    plan = str(plan_runs["plain"]["plan_file"])
    rc, out, err = _run(["fly", plan], monkeypatch, capsys, True)
    assert rc == 0 and out.startswith("flightsamp fly: COMPLETED")
    lines = [ln.removeprefix("flightsamp: ") for ln in err.splitlines()]
    at = [next(i for i, ln in enumerate(lines) if ln.startswith(p)) for p in PHASES]
    assert at == sorted(at), lines
    ticks = [ln.split()[3].split("/") for ln in lines if ln.startswith("fly: plan t ")]   # "fly: plan t 1.0/3.7 s"
    t, dur = [float(a) for a, _ in ticks], {float(b) for _, b in ticks}
    assert len(dur) == 1 and t[0] == 0.0 and len(t) >= 2        # one plan duration T, the first line at the plan's start
    assert all(0.95 <= b - a <= 1.05 for a, b in zip(t, t[1:])) and dur.pop() - 1.05 <= t[-1]   # every second to T
    rc, out, err = _run(["fly", plan], monkeypatch, capsys, False)
    assert rc == 0 and "fly: " not in err
    rc, out, err = _run(["fly", plan, "-q"], monkeypatch, capsys, True)
    assert rc == 0 and err == ""


def test_a_optim_draws_its_gains_search_and_writes_the_same_plan(tmp_path, monkeypatch, capsys):
    """``plan --optimize-gains``: the local optimiser (trajectory and controller gains) draws its iterations with the
    best cost; bars change neither stdout nor the plan file; -q prints nothing on stderr."""
    argv = ["plan", FREE, "--planner", "sarrt", "--seed", "0", "--max-iterations", "50", "--optimize-gains",
            "--optimize-patience", "3", "--optimize-time-limit", "600"]
    runs = _three_runs(monkeypatch, capsys, f"{tmp_path}/{{}}.json", lambda plan: [*argv, "-o", str(plan)],
                       lambda plan, out, err: (out.replace(str(plan), "P"), err, plan.read_bytes()))
    desc = "optimize shortcut + gains: "   # a counter (the search stops on patience or time): "6it [00:00, …, cost 0.06]"
    lines = [ln for ln in runs["bars"][1].replace("\r", "\n").splitlines() if ln.startswith(desc)]
    assert any(re.match(re.escape(desc) + r"\d+it \[.*cost \d", ln) for ln in lines) and "optimize" not in runs["plain"][1]
    _same_stdout(runs["plain"][0], runs["bars"][0])
    assert runs["plain"][2] == runs["bars"][2] == runs["quiet"][2]
    assert runs["quiet"][1] == "" and runs["quiet"][0] == ""   # plan -q: no summary either


def test_tubes_draws_its_monte_carlo_chunks_and_reports_the_same(tmp_path, monkeypatch, capsys):
    """``tubes --rollouts 17``: chunks of 8, 8 and 1 rollouts (the last one the single-trajectory kernel path) under a
    bar "17/17"; stdout and the JSON summary are those of the run without bars; -q prints nothing on stderr."""
    from flightsamp.cli import tubes

    assert 2 * tubes.MC_CHUNK < 17 <= 3 * tubes.MC_CHUNK
    runs = _three_runs(monkeypatch, capsys, f"{tmp_path}/{{}}.json",
                       lambda js: ["tubes", "--rollouts", "17", "--seed", "4", "--samples", "40", "--json", str(js)],
                       lambda js, out, err: (out.replace(str(js), "J"), err, json.loads(js.read_text())))
    assert runs["plain"][1] == "" and runs["quiet"][1] == ""
    assert any("17/17" in ln for ln in _bar_lines(runs["bars"][1], "tubes: Monte Carlo"))
    assert runs["plain"][0] == runs["bars"][0] == runs["quiet"][0] and "Monte Carlo (seed 4, 17 rollouts" in runs["bars"][0]
    assert runs["plain"][2] == runs["bars"][2] == runs["quiet"][2] and runs["bars"][2]["monte_carlo"]["rollouts"] == 17


@pytest.mark.parametrize("system", ["quadrotor", "diff_drive"])
def test_tubes_monte_carlo_chunks_are_bit_identical_to_one_simulate_call(system):
    """The chunked rollouts (8 + 8 + 1) give exactly the positions of one ``simulate`` over all parameter draws."""
    import argparse

    import numpy as np

    from flightsamp.cli import tubes

    args = argparse.Namespace(system=system, uncertainty="chapter6", integrator="rk4", substeps=1, samples=30, dt=0.05)
    cl, traj = tubes._closed_loop(args)
    P = cl.uncertainty.sample_ellipsoid(np.random.default_rng(5), 2 * tubes.MC_CHUNK + 1)
    pos = cl.system.state_layout["pos"]
    whole = cl.simulate(traj, P).q[..., pos]
    chunked = tubes._monte_carlo_positions(cl, traj, P, pos)
    assert chunked.shape == whole.shape == (len(P), len(traj), pos.stop - pos.start)
    np.testing.assert_array_equal(chunked, whole)
    assert np.ptp(whole[:, -1], axis=0).max() > 0     # the rollouts differ: the test compares distinct trajectories


def _fetch_log_dir(tmp_path) -> Path:
    """Two vehicle logs: 60 000 random bytes (667 packets) and 1 001 bytes (a last packet of 11 bytes)."""
    import numpy as np

    d = tmp_path / "vehicle_logs"
    d.mkdir()
    rng = np.random.default_rng(11)
    (d / "2026-12-21_09_00_00.ulg").write_bytes(rng.integers(0, 256, size=60_000, dtype=np.uint8).tobytes())
    (d / "2026-12-21_09_10_00.ulg").write_bytes(rng.integers(0, 256, size=1001, dtype=np.uint8).tobytes())
    return d


def test_fetch_log_reports_the_bytes_held_after_every_new_packet_also_when_packets_are_lost(tmp_path):
    """``fetch_log(on_bytes=...)`` with 10 % of LOG_DATA lost (seeded): one call per new packet, the bytes held grow
    strictly and end at the log's size, the file is the vehicle's byte for byte."""
    import numpy as np
    from flightsamp.sim.sitl.vehicle_config import VehicleConfig
    from sitl_harness import Lockstep

    from flightsamp.bridge.logfetch import fetch_log, list_logs

    d = _fetch_log_dir(tmp_path)
    rng = np.random.default_rng(3)
    calls = []
    with Lockstep(VehicleConfig(log_dir=str(d))) as ls:
        recv, _ = ls.pump(drop=lambda m: m.get_type() == "LOG_DATA" and rng.random() < 0.1)
        target = (ls.vehicle.cfg.sysid, 1)
        entry = list_logs(ls.client, target, recv=recv, clock=ls.clock.now)[0]
        res = fetch_log(ls.client, entry, tmp_path / "got.ulg", target, recv=recv, clock=ls.clock.now,
                        on_bytes=lambda held, size: calls.append((held, size)))
    assert res.rerequests > 0 and len(calls) == res.packets == -(-60_000 // 90)
    held = [c[0] for c in calls]
    assert all(b > a for a, b in zip(held, held[1:])) and held[-1] == 60_000 and {c[1] for c in calls} == {60_000}
    assert (tmp_path / "got.ulg").read_bytes() == (d / "2026-12-21_09_00_00.ulg").read_bytes()


def test_log_fetch_draws_the_bytes_downloaded_and_quiet_silences_it(tmp_path, monkeypatch, capsys):
    """``log fetch`` from the SIL vehicle over UDP: forced on, a bar over the log's bytes ending at "1001/1001"; not
    forced and with -q nothing on stderr; the files and stdout (but the wall time) are the same in the three runs."""
    from flightsamp.sim.sitl.vehicle import SitlVehicle
    from flightsamp.sim.sitl.vehicle_config import VehicleConfig

    d = _fetch_log_dir(tmp_path)
    with SitlVehicle(config=VehicleConfig(log_dir=str(d), max_partners=8)) as v:
        url = f"udpout://127.0.0.1:{v.port}"
        runs = _three_runs(monkeypatch, capsys, f"{tmp_path}/{{}}.ulg",
                           lambda f: ["log", "fetch", "--connect", url, "--id", "1", "-o", str(f)],
                           lambda f, out, err: (re.sub(r"in \d+\.\d s", "in T s", out.replace(str(f), "F")), err, f.read_bytes()))
    assert runs["plain"][1] == "" and runs["quiet"][1] == ""
    assert any("1001/1001" in ln for ln in _bar_lines(runs["bars"][1], "log fetch 1"))
    assert runs["plain"][0] == runs["bars"][0] == runs["quiet"][0] and runs["plain"][0].startswith("log 1: 1001 bytes in T s")
    assert runs["plain"][2] == runs["bars"][2] == runs["quiet"][2] == (d / "2026-12-21_09_10_00.ulg").read_bytes()


def test_conformance_says_each_step_and_reports_the_same(tmp_path, monkeypatch, capsys):
    """``conformance`` of a real flight (tubes recomputed): forced on, one line per step (reading, recomputing the tubes
    on the flight's desired samples, the samples judged) on stderr; not forced and with -q none; stdout and the JSON are
    the same in the three runs."""
    if not Path(LOGS[0]).is_dir():
        pytest.fail(f"the shared real flights are missing under {FLIGHTS}")
    runs = _three_runs(monkeypatch, capsys, f"{tmp_path}/{{}}.json", lambda js: ["conformance", LOGS[0], "--json", str(js)],
                       lambda js, out, err: (out, err, js.read_bytes()))
    assert runs["plain"][1] == "" and runs["quiet"][1] == ""
    steps = [ln.removeprefix("flightsamp: ") for ln in runs["bars"][1].splitlines()]
    assert steps[0] == f"conformance: reading {LOGS[0]}"
    assert re.fullmatch(r"conformance: recomputing the tubes \(rk4, start desired\) on \d+ desired samples", steps[1])
    assert steps[2:] == ["conformance: mocap samples against recomputed tubes"]
    assert runs["plain"][0] == runs["bars"][0] == runs["quiet"][0] and "inside per axis" in runs["plain"][0]
    assert runs["plain"][2] == runs["bars"][2] == runs["quiet"][2]


def _rrd_rows(path: Path) -> dict:
    """Rows per (entity path, static) of a .rrd file, read with rerun's own reader."""
    import rerun.chunk as rc

    rows: dict = {}
    for chunk in rc.RrdReader(path).store().stream().to_chunks():
        key = (chunk.entity_path, chunk.is_static)
        rows[key] = rows.get(key, 0) + chunk.num_rows
    return rows


def test_review_draws_its_recording_sections_and_records_the_same(tmp_path, monkeypatch, capsys):
    """``review`` of a real flight: forced on, a line per input step and a bar over the recording's sections ("6/6":
    scene, desired, tubes, flight, input limits, report); not forced and with -q nothing on stderr; the recordings
    hold the same entities and rows (the .rrd bytes differ from run to run: rerun's ids and timestamps)."""
    from flightsamp.logs import review

    if not Path(LOGS[0]).is_dir():
        pytest.fail(f"the shared real flights are missing under {FLIGHTS}")
    runs = _three_runs(monkeypatch, capsys, f"{tmp_path}/{{}}.rrd", lambda rrd: ["review", LOGS[0], "-o", str(rrd)],
                       lambda rrd, out, err: (re.sub(r"\(\d+ bytes", "(N bytes", out.replace(str(rrd), "R")), err, _rrd_rows(rrd)))
    assert runs["plain"][1] == "" and runs["quiet"][1] == ""
    err = runs["bars"][1]
    assert f"flightsamp: review: reading {LOGS[0]}\n" in err and "flightsamp: review: mocap samples against recomputed tubes\n" in err
    assert any("6/6" in ln for ln in _bar_lines(err, "review: recording"))
    assert runs["plain"][0] == runs["bars"][0] == runs["quiet"][0] and runs["plain"][0].startswith("wrote R (N bytes, ")
    assert runs["plain"][2] == runs["bars"][2] == runs["quiet"][2] and (("/report", True) in runs["plain"][2])
    calls = []   # the library callback: one call per section, in the recording's order
    review.write_review(review.ReviewInput(text="# t", name="t"), tmp_path / "t.rrd", on_section=lambda *a: calls.append(a))
    assert calls == [(1, 1, "report")]
