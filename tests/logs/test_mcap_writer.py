"""The MCAP writer (:mod:`flightsamp.logs.mcap_writer`): every layout topic round trips with its schema and metadata,
NaN is written as null, the hand-written pose wire format, batched writes keep mcap's indexes and statistics, and the
foxglove-sdk call the writer ends in (``Channel.base.log``) does what the writer relies on."""

from __future__ import annotations

import numpy as np
import pytest

from flightsamp.logs import schemas
from flightsamp.logs.mcap_reader import LogContents, iter_messages
from flightsamp.logs.mcap_writer import LogWriter, encode_json_columns, log_message, pose_message, transform_message
from flightsamp.logs.scene import mission_scene
from flightsamp.worlds import load_mission

from .logs_testdata import ROOT, T0

JSON_EXAMPLES = {
    "/plan": {"dt_s": 0.05, "t0_s": 0.0, "layout": "quadrotor_desired", "desired": [[0.0] * 11] * 2, "q_n": None, "r_q": None,
              "u_n": None, "r_u": None, "u_min": [0, 0, 0, 0], "u_max": [1e4] * 4, "gains": {"k_x": [20, 20, 25]},
              "uncertainty": {"names": ["m"], "nominal": [1.113], "delta": [0.078]}, "mission_path": "missions/window.toml"},
    "/desired": {"pos": [1.0, 2.0, 3.0], "vel": [0.1, 0.2, 0.3], "acc": [0.0, 0.0, 0.0], "yaw": 0.5, "yaw_rate": 0.0},
    "/setpoint": {"pos": [1.0, 2.0, 3.0], "vel": [0.0, 0.0, 0.0], "acc": [0.0, 0.0, 0.0], "yaw": 0.0, "yaw_rate": 0.0, "type_mask": 2048},
    "/state": {"pos": [1.0, 2.0, 3.0], "vel": [0.0, 0.0, 0.0], "quat": [1.0, 0.0, 0.0, 0.0], "omega": [0.0, 0.0, 0.1]},
    "/controller": {"e_pos": [0.01, 0.0, 0.0], "e_vel": [0.0] * 3, "e_rot": [0.0] * 3, "e_omega": [0.0] * 3, "force_body": [0, 0, 11.4],
                    "torque_body": [0.0] * 3},
    "/motors": {"u": [4600.0] * 4, "cmd_hz": [68.0] * 4, "meas_hz": [67.0, None, None, 66.0], "battery_v": 15.5},
    "/imu": {"gyro": [0.0, 0.0, 0.0], "accel": [0.0, 0.0, 9.81]},
    "/vision": {"pos": [1.0, 2.0, 3.0], "quat": [1.0, 0.0, 0.0, 0.0], "message": "ODOMETRY"},
    "/montecarlo/summary": {"rollouts": 10, "seed": 0, "success_rate": 1.0},
}


def _proto_examples():
    mission = load_mission(ROOT / "missions" / "window.toml", check_collisions=False)
    return {
        "/state/pose": pose_message(T0, [1.0, 2.0, 3.0], [0.5, 0.5, 0.5, 0.5]),
        "/mocap/pose": pose_message(T0, [-1.0, 0.25, 1.5], [1.0, 0.0, 0.0, 0.0]),
        "/tf": transform_message(T0, [1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 1.0]),
        "/events": log_message("armed", "WARNING", t_ns=T0),
        "/scene": mission_scene(mission, T0),
    }


def test_every_layout_topic_round_trips(tmp_path):
    protos = _proto_examples()
    assert set(JSON_EXAMPLES) | set(protos) == set(schemas.TOPICS), "an example per layout topic"
    path = tmp_path / "all.mcap"
    with LogWriter(path, source="test", metadata={"mission": "window", "parameters": {"m": 1.113}}, t0_ns=T0) as w:
        for i, (topic, msg) in enumerate([*JSON_EXAMPLES.items(), *protos.items()]):
            w.write(topic, msg, T0 + i)
    contents = LogContents()
    got = {topic: (t, m) for topic, t, m in iter_messages(path, contents=contents)}
    assert contents.complete and not contents.error
    for topic, msg in JSON_EXAMPLES.items():
        assert got[topic][1] == msg
    for topic, msg in protos.items():
        assert got[topic][1] == msg, topic
        assert type(got[topic][1]).DESCRIPTOR.full_name == schemas.TOPICS[topic].schema
    assert [got[t][0] for t in [*JSON_EXAMPLES, *protos]] == [T0 + i for i in range(len(got))]
    md = contents.metadata["flightsamp"]
    assert md["layout_version"] == str(schemas.LAYOUT_VERSION) and md["source"] == "test" and md["t0_ns"] == str(T0)
    assert md["mission"] == "window" and md["parameters"] == '{"m": 1.113}'
    # schemas are stored with the file: JSON schemas as jsonschema, Foxglove ones as protobuf descriptor sets
    by_topic = {ch.topic: contents.schemas[ch.schema_id] for ch in contents.channels.values()}
    assert by_topic["/state"].encoding == "jsonschema" and b"VehicleState" in by_topic["/state"].data
    assert by_topic["/mocap/pose"].encoding == "protobuf" and by_topic["/mocap/pose"].name == "foxglove.PoseInFrame"


def test_json_never_contains_nan(tmp_path):
    path = tmp_path / "nan.mcap"
    with LogWriter(path, flush_period_s=0) as w:
        w.write("/motors", {"u": [1.0, float("nan"), 2.0, 3.0], "cmd_hz": np.array([1.0, 2.0, 3.0, np.inf])}, T0)
    (_, _, m), = list(iter_messages(path))
    assert m == {"u": [1.0, None, 2.0, 3.0], "cmd_hz": [1.0, 2.0, 3.0, None]}
    rows = encode_json_columns({"u": np.array([[1.0, np.nan], [0.5, 2.0]]), "v": np.array([3.0, 4.0])})
    assert rows == [b'{"u":[1.0,null],"v":3.0}', b'{"u":[0.5,2.0],"v":4.0}']


def test_pose_bytes_decodes_to_the_generated_message():
    """The live path's hand-written PoseInFrame wire format decodes to the message the generated class builds."""
    from flightsamp.logs.mcap_writer import PoseSample, pose_bytes

    cls = schemas.proto_class("foxglove.PoseInFrame")
    rng = np.random.default_rng(3)
    cases = [(T0 + 123_456_789, rng.standard_normal(3), rng.standard_normal(4)), (0, np.zeros(3), [1.0, 0.0, 0.0, 0.0]),
             (5, [0.0, -0.0, 1e300], [0.0, 0.0, 0.0, 1.0]), (-1_500_000_000, [1.0, 2.0, 3.0], [1.0, 0.0, 0.0, 0.0]),
             (T0 + 127, [1.0, 2.0, 3.0], [1.0, 0.0, 0.0, 0.0]), (T0 + 128, [1.0, 2.0, 3.0], [1.0, 0.0, 0.0, 0.0])]
    for t, p, q in cases:
        for frame in ("world", "", "mocap/arena"):
            assert cls.FromString(pose_bytes(t, p, q, frame)) == pose_message(t, p, q, frame)
        assert PoseSample(t, p, q).SerializeToString() == pose_bytes(t, p, q)



def test_state_views_decode_to_the_generated_messages(tmp_path):
    """The /state views (PoseInFrame in world, FrameTransform world → base_link, from one hand-written pack) decode to
    the messages the generated classes build; a /state whose pose is not finite (NaN, inf, or only an overflowing sum
    of finite terms) or not numbers writes its JSON but no views."""
    from flightsamp.logs.mcap_writer import _state_views

    tf_cls, pose_cls = schemas.proto_class("foxglove.FrameTransform"), schemas.proto_class("foxglove.PoseInFrame")
    rng = np.random.default_rng(4)
    cases = [(T0 + 123_456_789, rng.standard_normal(3).tolist(), rng.standard_normal(4).tolist()),
             (0, [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]), (5, [0.0, -0.0, 1e300], [0.0, 0.0, 0.0, 1.0]),
             (-1_500_000_000, [1.0, 2.0, 3.0], [1.0, 0.0, 0.0, 0.0]), (T0 + 127, [1.0, 2.0, 3.0], [1.0, 0.0, 0.0, 0.0]),
             (T0 + 128, [1, 2, 3], [1, 0, 0, 0]), (T0 + 16_384, [1.0, 2.0, 3.0], [1.0, 0.0, 0.0, 0.0]),
             (T0 + 2_097_152, [1.0, 2.0, 3.0], [1.0, 0.0, 0.0, 0.0]), (T0 + 999_999_999, [1.0, 2.0, 3.0], [1.0, 0.0, 0.0, 0.0])]
    for t, p, q in cases:
        for pos, quat in ((p, q), (np.array(p), np.array(q))):
            pose, tf = _state_views({"pos": pos, "quat": quat}, t)
            assert pose_cls.FromString(pose) == pose_message(t, p, q)
            assert tf_cls.FromString(tf) == transform_message(t, p, q)

    cases = [c for c in cases if c[0] >= 0]       # the views are stamped with the log time (unsigned)
    states = [{"pos": p, "vel": [0.0] * 3, "quat": q, "omega": [0.0] * 3} for _, p, q in cases]
    bad = [{"pos": [np.nan, 0.0, 0.0], "quat": [1.0, 0.0, 0.0, 0.0]}, {"pos": [0.0, 0.0, 0.0], "quat": [1.0, 0.0, np.inf, 0.0]},
           {"pos": [1.7e308, 1.7e308, 0.0], "quat": [1.0, 0.0, -np.inf, 0.0]},
           {"pos": [None, 0.0, 0.0], "quat": [1.0, 0.0, 0.0, 0.0]}, {"pos": [0.0, 0.0], "quat": [1.0, 0.0, 0.0, 0.0]},
           {"quat": [1.0, 0.0, 0.0, 0.0]}]
    big = {"pos": [1.7e308, 1.7e308, -1.7e308], "quat": [1.0, 0.0, 0.0, 0.0]}   # finite terms, infinite sum: views kept
    path = tmp_path / "views.mcap"
    with LogWriter(path, source="test", flush_period_s=0) as w:
        w.write_batch([("/state", st, t) for st, (t, _, _) in zip(states, cases)] + [("/state", st, T0) for st in bad]
                      + [("/state", big, T0 + 1)])
    got: dict = {}
    for topic, t, msg in iter_messages(path):
        got.setdefault(topic, []).append((t, msg))
    assert len(got["/state"]) == len(cases) + len(bad) + 1
    assert [t for t, _ in got["/state/pose"]] == [t for t, _, _ in cases] + [T0 + 1]
    for (t, p, q), (_, pose), (_, tf) in zip([*cases, (T0 + 1, big["pos"], big["quat"])], got["/state/pose"], got["/tf"]):
        assert pose_cls.FromString(pose.SerializeToString()) == pose_message(t, p, q)
        assert tf_cls.FromString(tf.SerializeToString()) == transform_message(t, p, q)


def test_batched_writes_keep_indexes_statistics_and_order(tmp_path):
    """write / write_batch / write_many through the packed record path: mcap's own indexed reader finds every message
    by topic and time range, the summary statistics match, and small chunks split batches correctly."""
    from mcap.reader import make_reader

    from flightsamp.bridge.logqueue import QueuedLog
    from flightsamp.logs.mcap_writer import PoseSample

    path = tmp_path / "batch.mcap"
    n = 3000
    sent = []
    with LogWriter(path, source="test", chunk_size=2048) as w:   # many chunks: a batch crosses chunk boundaries
        q = QueuedLog(w, period_s=0.001)
        for k in range(n):
            t = T0 + k * 1_000_000
            state = {"pos": [k, 0.5, float("nan")], "vel": np.array([0.0, 1.0, 2.0]), "quat": [1, 0, 0, 0], "omega": [0, 0, 0]}
            q.write("/state", state, t)
            q.write("/mocap/pose", PoseSample(t, [k * 1e-3, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0]), t + 1)
            sent += [("/state", t), ("/mocap/pose", t + 1)]
        q.close()
        w.write_batch([("/setpoint", JSON_EXAMPLES["/setpoint"], T0 + n * 1_000_000)])
        w.write_many([("/events", T0 + n * 1_000_000 + 1, log_message("done", t_ns=T0).SerializeToString())])
        sent += [("/setpoint", T0 + n * 1_000_000), ("/events", T0 + n * 1_000_000 + 1)]
    got = [(topic, t) for topic, t, _ in iter_messages(path)]
    assert got == sent
    with open(path, "rb") as f:
        r = make_reader(f)
        s = r.get_summary()
        assert s.statistics.message_count == len(sent) and len(s.chunk_indexes) > 10
        assert s.statistics.message_start_time == T0 and s.statistics.message_end_time == sent[-1][1]
        counts = {s.channels[c].topic: v for c, v in s.statistics.channel_message_counts.items()}
        assert counts == {"/state": n, "/mocap/pose": n, "/setpoint": 1, "/events": 1}
        lo, hi = T0 + 1000 * 1_000_000, T0 + 1999 * 1_000_000
        ts = [m.log_time for _, _, m in r.iter_messages(topics=["/state"], starting_at=lo, ending_at=hi)]
        assert ts == [T0 + k * 1_000_000 for k in range(1000, 2000)]
    decoded = [m for topic, _, m in iter_messages(path, topics=["/state", "/mocap/pose"])]
    assert decoded[0]["pos"] == [0, 0.5, None] and decoded[0]["vel"] == [0.0, 1.0, 2.0]
    assert decoded[-1].pose.position.x == pytest.approx((n - 1) * 1e-3)


def test_the_file_passes_mcaps_crc_checks_with_the_documented_header_sequences_and_channels(tmp_path):
    """docs/logs.md, File: foxglove-sdk's header library string, sequence numbers 1, 2, … per channel, publish time =
    log time, channel ids from 1 in first-message order; each layout topic's channel has the layout's schema name and
    encodings; mcap's reader with CRC validation reads every message."""
    from mcap.reader import make_reader

    protos = _proto_examples()
    path = tmp_path / "crc.mcap"
    order = [*JSON_EXAMPLES.items(), *protos.items()]
    with LogWriter(path, source="test", chunk_size=4096, t0_ns=T0) as w:
        for k in range(3):
            for i, (topic, msg) in enumerate(order):
                w.write_bytes(topic, LogWriter.encode(msg), T0 + k * 1000 + i)
            w.flush()                                                   # several chunks, as the flusher makes them
    with open(path, "rb") as f:
        r = make_reader(f, validate_crcs=True)
        assert r.get_header().library.startswith("foxglove-sdk-python/")
        s = r.get_summary()
        assert [s.channels[c].topic for c in sorted(s.channels)] == [t for t, _ in order]
        assert sorted(s.channels) == list(range(1, len(order) + 1))
        for ch in s.channels.values():
            spec = schemas.TOPICS[ch.topic]
            sch = s.schemas[ch.schema_id]
            proto = spec.schema in schemas.PROTO_SCHEMAS
            assert sch.name == spec.schema
            assert (sch.encoding, ch.message_encoding) == (("protobuf", "protobuf") if proto else ("jsonschema", "json"))
        seqs: dict[str, list[int]] = {}
        for _, ch, m in r.iter_messages():
            assert m.publish_time == m.log_time
            seqs.setdefault(ch.topic, []).append(m.sequence)
    assert seqs == {t: [1, 2, 3] for t, _ in order}
    contents = LogContents()                                            # and our reader reads the same
    assert sum(1 for _ in iter_messages(path, contents=contents)) == 3 * len(order)
    assert contents.complete and not contents.error


def test_the_foxglove_sdk_call_the_writer_ends_in_writes_the_bytes_at_the_log_time(tmp_path):
    """LogWriter hands every record to ``foxglove.Channel(...).base.log(data, log_time_ns)``: foxglove-sdk's
    ``BaseChannel.log`` (its Rust binding), an attribute of ``Channel`` that the SDK's documentation does not name
    (documented: ``Channel.log(msg, *, log_time=...)``, which checks the encoding and the type in Python before calling
    it; docs/logs.md, Performance). What the writer relies on, pinned so that an SDK upgrade that drops or changes it
    fails here saying what to change: ``base.log`` exists, takes the bytes and the log time (ns) positionally, writes
    the bytes as given (empty ones too) with publish time = log time, and is what the writer caches per topic."""
    from importlib.metadata import version

    import foxglove
    from mcap.reader import make_reader

    fix = (f"foxglove-sdk {version('foxglove-sdk')} (pinned in pyproject.toml): LogWriter._channel caches "
           "Channel.base.log(data, log_time_ns) per topic; switch it to the documented Channel.log(data, log_time=t) "
           "(or the SDK's new raw call) and update docs/logs.md")
    path = tmp_path / "sdk.mcap"
    ctx = foxglove.Context()
    w = foxglove.open_mcap(path, allow_overwrite=True, context=ctx)
    ch = foxglove.Channel("/x", schema=foxglove.Schema(name="x", encoding="jsonschema", data=b"{}"), message_encoding="json",
                          context=ctx)
    log = getattr(getattr(ch, "base", None), "log", None)
    assert callable(log), f"foxglove.Channel has no base.log: {fix}"
    sent = [(b'{"a":1}', T0 + 5), (b"", T0 + 7), (bytes(range(256)), T0 + 7), (b"x" * 70_000, T0 + 1_000_000_000)]
    try:
        for data, t in sent:
            log(data, t)
    except TypeError as e:
        pytest.fail(f"Channel.base.log(data, log_time_ns) refused its arguments ({e}): {fix}")
    w.close()
    with open(path, "rb") as f:
        got = [(ch.topic, m.data, m.log_time, m.publish_time) for _, ch, m in make_reader(f).iter_messages(log_time_order=False)]
    assert got == [("/x", data, t, t) for data, t in sent], f"Channel.base.log wrote other records: {fix}"

    with LogWriter(tmp_path / "w.mcap", source="test", flush_period_s=0) as lw:
        lw.write("/events", log_message("x", t_ns=T0), T0)
        chan = lw._channels["/events"]
        assert lw._logs["/events"] == chan.base.log, f"LogWriter no longer writes through Channel.base.log: {fix}"
