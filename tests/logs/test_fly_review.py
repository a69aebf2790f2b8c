"""A flight's own log reviews as the flight went: the plan's start on the log's clock (after the take-off leg), the
mission by path and content hash, so ``conformance`` and ``review`` judge each sample against its own tube."""

import hashlib
import json
from pathlib import Path

import pytest

from flightsamp import cli
from flightsamp.logs.flight import read_flight

MISSION = "missions/window.toml"


@pytest.fixture(scope="module")
def window_flight(tmp_path_factory):
    d = tmp_path_factory.mktemp("flown")
    plan, log, summary = d / "plan.json", d / "flight.mcap", d / "fly.json"
    assert cli.main(["plan", MISSION, "--planner", "sarrt", "--seed", "1", "--max-iterations", "600", "--integrator", "rk4",
                     "-o", str(plan)]) == 0
    assert cli.main(["fly", str(plan), "--mocap", "sil", "--log", str(log), "--json", str(summary)]) == 0
    return d, plan, log, json.loads(summary.read_text())


def test_the_logged_plan_starts_after_the_take_off_on_the_logs_clock(window_flight):
    _, _, log, _ = window_flight
    f = read_flight(log)
    t0 = f.desired.t0_s
    assert t0 > 1.0, t0                                     # the take-off leg comes first
    # the first setpoint of the plan proper is its first desired sample, at t0 on the log's clock
    sp = f.setpoints
    k = int(abs(sp.time_s - t0).argmin())
    assert abs(sp.time_s[k] - t0) < 0.011                   # a setpoint every 10 ms (position mode)
    assert abs(sp["pos"][k] - f.desired.samples[0, :3]).max() < 1e-6


def test_the_log_names_its_mission_by_path_and_content(window_flight):
    _, _, log, _ = window_flight
    meta = read_flight(log).metadata
    assert Path(meta["mission"]) == Path(MISSION).resolve() and meta["mission_name"] == "window"
    assert meta["mission_sha256"] == hashlib.sha256(Path(MISSION).read_bytes()).hexdigest()


def test_conformance_of_the_flight_agrees_with_the_bridges_monitor(window_flight, capsys):
    d, _, log, summary = window_flight
    assert summary["status"] == "COMPLETED" and summary["worst_tracking_over_allowed"] < 1.0
    out = d / "conf.json"
    assert cli.main(["conformance", str(log), "--integrator", "rk4", "--json", str(out)]) == 0
    c = json.loads(out.read_text())
    assert c["share_inside_all"] >= 0.95 and c["worst_ratio"] < 1.0, c
    rrd = d / "flight.rrd"
    assert cli.main(["review", str(log), "-o", str(rrd)]) == 0
    import rerun.chunk as rc

    chunks = list(rc.RrdReader(rrd).store().stream().to_chunks())
    static = {c.entity_path for c in chunks if c.is_static}
    assert {"/world/obstacles", "/world/plan/desired", "/world/plan/tube", "/world/flight/mocap_path", "/report"} <= static
    rows = sum(c.num_rows for c in chunks if not c.is_static and c.entity_path == "/error/x/deviation")
    assert rows == c["n_samples"]        # every mocap sample of the plan's span judged, as conformance did


def test_the_fly_log_has_the_foxglove_views(window_flight):
    """/state/pose and /tf follow /state one for one (world → base_link); /scene holds the arena, the plan and its
    tubes (docs/logs.md), read back with the mcap library's own protobuf decoder."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    proto = DecoderFactory()

    _, _, log, _ = window_flight
    counts, scene, first_state, first_pose = {}, None, None, None
    with open(log, "rb") as fh:
        for schema, channel, message in make_reader(fh).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.message_encoding == "protobuf":
                decoded = proto.decoder_for("protobuf", schema)(message.data)
            if channel.topic == "/scene":
                scene = decoded
            elif channel.topic == "/state" and first_state is None:
                first_state = json.loads(message.data)
            elif channel.topic == "/state/pose" and first_pose is None:
                first_pose = decoded
    assert counts["/state"] == counts["/state/pose"] == counts["/tf"] > 100
    p = first_pose.pose.position
    assert [p.x, p.y, p.z] == pytest.approx(first_state["pos"]) and first_pose.frame_id == "world"
    ids = {e.id for e in scene.entities}
    assert {"mission/obstacles", "plan/desired", "plan/tube"} <= ids
    obstacles = next(e for e in scene.entities if e.id == "mission/obstacles")
    tube = next(e for e in scene.entities if e.id == "plan/tube")
    assert len(obstacles.cubes) >= 3 and len(tube.spheres) > 10
    assert all(0.0 < s.size.x < 0.5 for s in tube.spheres)      # 2 r: centimetres, not metres
