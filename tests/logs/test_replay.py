"""``flightsamp replay``: a SIL flight recorded by the bridge, replayed into the embedded SIL vehicle in lockstep.

The replayed setpoints and mocap poses are the recorded ones (count, times, values), two replays give the same session
bit for bit, and the replayed vehicle flies the recorded flight again.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from flightsamp.sim.sitl.lockstep import fly_embedded

from flightsamp.bridge.flight_config import FlightStatus, FlyConfig
from flightsamp.bridge.link import Link
from flightsamp.bridge.reference import FlightPlan
from flightsamp.bridge.replay import ReplayConfig, ReplayError, load_replay, replay_link
from flightsamp.cli import conformance, import_genom, import_ulog, log, replay, review
from flightsamp.cli.args import OneLineParser
from flightsamp.logs.flight import Flight, Series, write_flight
from flightsamp.logs.mcap_reader import LogContents, _records, iter_messages, log_info
from flightsamp.logs.mcap_writer import LogWriter
from flightsamp.steering.kinospline import steer

LIMITS = np.array([[5.0, 1.5, 15.0, 30.0]] * 3 + [[0.5, 0.25, 8.0, 16.0]])
SP_FIELDS = ("pos", "vel", "acc", "yaw", "yaw_rate")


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


def _axes(pos):
    return np.array([[p, 0.0, 0.0] for p in pos] + [[0.0, 0.0, 0.0]])


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A short SIL flight flown by the bridge (lockstep, :func:`flightsamp.sim.sitl.lockstep.fly_embedded`, the SIL mocap
    forwarded), logged: the same recording on every run."""
    plan = FlightPlan.from_splines([steer(_axes((0.0, 0.0, 0.6)), _axes((0.5, 0.3, 0.8)), LIMITS)], 0.05,
                                   bounds_min_m=np.array([-2.5, -2.0, 0.0]), bounds_max_m=np.array([2.5, 2.0, 2.5]), name="replay-short")
    path = tmp_path_factory.mktemp("replay") / "flight.mcap"
    with LogWriter(path, source="sitl") as log:
        res = fly_embedded(plan, FlyConfig(hold_after_s=0.3), mocap=True, log=log)
    assert res.status is FlightStatus.COMPLETED, res.events
    return path


def _messages(path, topics=None):
    contents = LogContents()
    out = []
    for m in _records(path, contents):
        topic = contents.channels[m.channel_id].topic
        if topics is None or topic in topics:
            out.append((topic, m.log_time, m.data))
    return out


def test_replay_sends_the_recorded_streams_deterministically_and_flies_the_flight_again(recorded, tmp_path):
    outs = [tmp_path / "replay1.mcap", tmp_path / "replay2.mcap"]
    for out in outs:
        assert run("replay", recorded, "--speed", "max", "-o", out, "--json", out.with_suffix(".json")) == 0
    summary = json.loads(outs[0].with_suffix(".json").read_text())
    assert summary["ok"] and summary["landed"] and summary["setpoints_invalid"] == 0

    # what was sent is what was recorded: count, times (in order) and values
    rec_sp = [(t, m) for _, t, m in iter_messages(recorded, topics=["/setpoint"])]
    rep_sp = [(t, m) for _, t, m in iter_messages(outs[0], topics=["/setpoint"])]
    assert len(rep_sp) == len(rec_sp) == summary["setpoints_sent"] > 100
    assert [t for t, _ in rep_sp] == [t for t, _ in rec_sp] and all(np.diff([t for t, _ in rep_sp]) > 0)
    assert all(a[k] == b[k] for (_, a), (_, b) in zip(rec_sp, rep_sp) for k in SP_FIELDS)
    assert {m["type_mask"] for _, m in rep_sp} == {m["type_mask"] for _, m in rec_sp}    # position mode: the same mask
    rec_mc = [(t, m.pose) for _, t, m in iter_messages(recorded, topics=["/mocap/pose"])]
    rep_mc = [(t, m.pose) for _, t, m in iter_messages(outs[0], topics=["/mocap/pose"])]
    assert len(rep_mc) == len(rec_mc) == summary["mocap_sent"] > 100
    assert [t for t, _ in rep_mc] == [t for t, _ in rec_mc] and [p for _, p in rep_mc] == [p for _, p in rec_mc]
    vision = [m for _, _, m in iter_messages(outs[0], topics=["/vision"])]
    assert [v["pos"] for v in vision] == [[p.position.x, p.position.y, p.position.z] for _, p in rec_mc]

    # deterministic: the second replay is the same session, message for message and byte for byte, telemetry included
    first, second = _messages(outs[0]), _messages(outs[1])
    assert first == second and sum(1 for m in first if m[0] == "/state") > 100

    # the replayed vehicle flies the recorded flight: its positions follow the recorded ones while the setpoints play
    def states(path):
        rows = [(t, m["pos"]) for _, t, m in iter_messages(path, topics=["/state"])]
        return np.array([t for t, _ in rows], dtype=np.int64), np.array([p for _, p in rows])

    (t_rec, p_rec), (t_rep, p_rep) = states(recorded), states(outs[0])
    sp_t = np.array([t for t, _ in rec_sp], dtype=np.int64)
    inside = (t_rep >= sp_t[0] + 500_000_000) & (t_rep <= sp_t[-1])   # once airborne, until the last setpoint
    p_ref = np.stack([np.interp(t_rep[inside] - sp_t[0], t_rec - sp_t[0], p_rec[:, i]) for i in range(3)], 1)
    assert inside.sum() > 100
    assert np.abs(p_rep[inside] - p_ref).max() < 0.05, np.abs(p_rep[inside] - p_ref).max(0)
    assert p_rep[inside][:, 2].max() > 0.7

    info = log_info(outs[0])
    md = info["metadata"]["flightsamp"]
    assert info["complete"] and md["source"] == "replay" and md["replay_of"] == str(recorded) and md["replay_mocap"] == "/mocap/pose"
    assert md["t0_ns"] == log_info(recorded)["metadata"]["flightsamp"]["t0_ns"]
    assert {c["topic"] for c in info["channels"]} >= {"/plan", "/setpoint", "/mocap/pose", "/vision", "/state", "/events"}


def test_replay_window_and_no_vehicle(recorded, tmp_path):
    full = load_replay(recorded)
    part = load_replay(recorded, start_s=0.5, end_s=1.0)
    assert part.t_first_ns >= full.t_first_ns + 500_000_000 and part.duration_s <= 0.5
    sel = (full.setpoint_t_ns >= full.t_first_ns + 500_000_000) & (full.setpoint_t_ns <= full.t_first_ns + 1_000_000_000)
    assert np.array_equal(part.setpoint_t_ns, full.setpoint_t_ns[sel]) and np.array_equal(part.setpoints, full.setpoints[sel])
    # nobody answers: no result (exit 1 on the CLI), nothing sent
    link = Link.open("udpout://127.0.0.1:9")
    res = replay_link(part, link, ReplayConfig(handshake_timeout_s=0.3))
    link.close()
    assert not res.ok and res.setpoints_sent == 0 and "HEARTBEAT" in res.message


def test_replay_falls_back_to_desired_and_vision_and_refuses_bad_input(tmp_path, recorded, capsys):
    # an imported-style flight: a reference (/desired) and mocap poses, no /setpoint
    t = np.arange(50) * 0.01
    pos = np.column_stack([0.1 * t, np.zeros(50), np.full(50, 1.0)])
    zeros = np.zeros((50, 3))
    flight = Flight(name="f", epoch_ns=1_700_000_000_000_000_000,
                    reference=Series(t, {"pos": pos, "vel": zeros, "acc": zeros, "yaw": np.zeros(50), "yaw_rate": np.zeros(50)}),
                    mocap=Series(t + 0.005, {"pos": pos, "quat": np.tile([1.0, 0, 0, 0], (50, 1))}))
    write_flight(flight, tmp_path / "imported.mcap")
    s = load_replay(tmp_path / "imported.mcap")
    assert s.setpoint_topic == "/desired" and s.mocap_topic == "/mocap/pose"
    assert np.allclose(s.setpoints[:, 0:3], pos) and len(s.mocap_t_ns) == 50
    assert [k for _, k, _ in s.timeline()][:2] == [0, 1]          # setpoint, then the pose 5 ms later
    # a bridge log without raw poses: the forwarded /vision poses
    with LogWriter(tmp_path / "vision.mcap") as w:
        for k in range(5):
            w.write("/vision", {"pos": [k, 0.0, 1.0], "quat": [1.0, 0.0, 0.0, 0.0], "message": "odometry"}, 10**18 + k * 10**7)
    s = load_replay(tmp_path / "vision.mcap")
    assert s.mocap_topic == "/vision" and not s.setpoint_topic and s.mocap.pos[:, 0].tolist() == [0, 1, 2, 3, 4]
    with pytest.raises(ReplayError, match="no /setpoint"):
        load_replay(tmp_path / "vision.mcap", setpoints="setpoint")
    with LogWriter(tmp_path / "empty.mcap") as w:
        w.write("/imu", {"gyro": [0, 0, 0], "accel": [0, 0, 9.81]}, 10**18)
    capsys.readouterr()
    for argv in (("replay", tmp_path / "empty.mcap"), ("replay", tmp_path / "missing.mcap"),
                 ("replay", recorded, "--speed", "fast"), ("replay", recorded, "--speed", "max", "--connect", "udp://:14550"),
                 ("replay", recorded, "-o", recorded), ("replay", recorded, "--start-offset", "1000")):
        assert run(*argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert err.startswith("flightsamp replay: ") and len(err.splitlines()) == 1, err


def test_replay_retries_offboard_while_streaming(recorded, monkeypatch):
    """The replay switches to OFFBOARD as the flight did (px4.request_offboard). PX4 (and the SIL vehicle) refuses
    OFFBOARD with position setpoints while EKF2's local position is not yet valid (offboardCheck.cpp; a recent
    setpoint is otherwise enough): with the estimate valid only after the first request, one attempt fails and three
    (streaming on between them) replay the flight."""
    import functools

    import flightsamp.sim.sitl.replay as sitl_replay
    from flightsamp.sim.sitl.replay import replay_embedded
    from flightsamp.sim.sitl.vehicle_config import VehicleConfig

    s = load_replay(recorded)
    monkeypatch.setattr(sitl_replay, "VehicleConfig", functools.partial(VehicleConfig, local_position_valid_after_s=float("inf")))
    once = replay_embedded(s, ReplayConfig(speed=None, stream_before_offboard_s=0.3, offboard_attempts=1))
    assert not once.ok and once.message == "OFFBOARD refused (COMMAND_ACK 2, 1 of 1 attempts)", once.message
    t_refused = next(t for t, e in once.events if e.startswith("OFFBOARD refused"))     # lockstep: the same time again
    monkeypatch.setattr(sitl_replay, "VehicleConfig", functools.partial(VehicleConfig, local_position_valid_after_s=t_refused + 0.1))
    again = replay_embedded(s, ReplayConfig(speed=None, stream_before_offboard_s=0.3, offboard_attempts=3))
    assert again.ok and again.setpoints_sent > 100, again.message
    retried = [e for _, e in again.events if e.startswith("OFFBOARD refused")]
    assert retried and "attempt 2 of 3" in retried[0], again.events
    with pytest.raises(ValueError, match="offboard_attempts"):
        ReplayConfig(offboard_attempts=0)


def test_replay_logs_its_progress_once_per_second_of_log_time(recorded, caplog):
    """``replay t t/T s``: one INFO line of the replay's logger per second of log time, from 0 to the end, as fly's
    plan-time line; not an event of the replay."""
    import logging

    from flightsamp.sim.sitl.replay import replay_embedded

    from flightsamp.bridge.fly import PHASE_PLAN_PERIOD_S

    s = load_replay(recorded)
    with caplog.at_level(logging.INFO, logger="flightsamp.bridge.replay"):
        res = replay_embedded(s, ReplayConfig(speed=None, end_action="hold"))
    assert res.ok, res.events
    lines = [r.getMessage() for r in caplog.records if r.name == "flightsamp.bridge.replay" and r.levelno == logging.INFO
             and r.getMessage().startswith("replay t ")]
    T = s.duration_s
    assert T > 2.0 and all(m.endswith(f"/{T:.1f} s") for m in lines), lines
    ticks = [float(m.split()[2].split("/")[0]) for m in lines]
    assert len(ticks) == int(T / PHASE_PLAN_PERIOD_S + 1e-9) + 1, lines        # t = 0, 1, 2, … ≤ T
    assert ticks[0] < 0.05 and ticks[-1] <= T + 0.05
    assert all(PHASE_PLAN_PERIOD_S - 0.05 <= b - a <= PHASE_PLAN_PERIOD_S + 0.05 for a, b in zip(ticks, ticks[1:])), ticks
    assert not any(text.startswith("replay t ") for _, text in res.events)


def test_a_setpoint_that_fails_validation_is_counted_once(recorded):
    """The first setpoints are validated twice (the stream before OFFBOARD is the first valid one, then the timeline):
    each one refused is counted once, and every valid one is sent."""
    from flightsamp.sim.sitl.replay import replay_embedded

    full = load_replay(recorded)
    t_sp = (full.setpoint_t_ns[0] - full.t_first_ns) * 1e-9   # the setpoints start after the mocap
    s = load_replay(recorded, start_s=t_sp, end_s=t_sp + 1.5)
    s.setpoints[:3, 0] = np.nan                    # no position: never sent
    res = replay_embedded(s, ReplayConfig(speed=None, end_action="hold"))
    assert res.ok, res.events
    assert res.setpoints_invalid == 3 and res.setpoints_sent == len(s.setpoint_t_ns) - 3 > 10
