"""Benchmark of the MCAP layer and the review (issue 10), JSON out.

    python tools/bench/log_writer.py --json OUT.json [--quick] [--live-only]

Prints the table of the live path's absolute rate first (``live_absolute``, below), then writes every key as JSON.

Keys (every number measured in this run):
- ``live_absolute``: the live path's absolute rate against issue 21's target (``target_msgs_per_s``, 200 000 input
  messages/s) and same-run baselines over the very records it wrote (:func:`live_absolute`): ``live_msgs_per_s`` /
  ``live_msgs_per_cpu_s`` (input messages per wall / CPU s), ``live_records_per_*`` (records written, ``/state``
  views included), ``sdk_log_records_per_*`` (foxglove-sdk's ``BaseChannel.log`` of the pre-encoded records, the call
  the writer ends in), ``sdk_channel_log_records_per_*`` (the SDK's documented ``Channel.log(data, log_time=t)`` of the
  same records, which calls ``BaseChannel.log`` after its Python checks),
  ``mcap_add_message_records_per_*`` (mcap's Python ``Writer.add_message``), ``python_loop_records_per_*`` (a
  pure-Python loop), ``fraction_of_sdk_cpu`` / ``_wall`` (the writer's rate ÷ the SDK call's), ``target_met_wall`` /
  ``target_met_cpu``, ``sdk_ceiling_msgs_per_cpu_s`` (input messages per CPU s if the writer cost only the SDK call).
  ``--live-only`` measures this section alone.
- ``mcap_msgs_per_s``: sustained rate of the bridge's live path with the crash-safe flusher on (chunks closed every
  ≤ 0.25 s): :class:`flightsamp.bridge.logqueue.QueuedLog` (what the streaming loop calls) draining into
  ``LogWriter``, over ``mcap_live_messages`` messages (≥ 2 s) of the channel mix of a flight at 100 Hz: ``/setpoint``,
  ``/state``, ``/vision`` (JSON dicts), ``/mocap/pose`` (Foxglove PoseInFrame, :class:`PoseSample`) and ``/desired``
  every 5th tick. Encoding is inside the timing, building the dicts is not. Median of 3 runs, messages / wall s;
  ``mcap_msgs_per_cpu_s`` the same over the process CPU time (all threads; robust to other load on the machine).
- ``mcap_msgs_per_s_baseline``: the same mix through the path before (standard-library JSON, the protobuf class'
  serialiser, mcap's ``Writer.add_message`` one message at a time), same run; ``mcap_speedup`` the ratio.
- ``mcap_direct_msgs_per_s``: ``LogWriter.write(topic, message, t)`` one call per message (no queue), same mix.
- ``mcap_proto_msgs_per_s``: ``foxglove.PoseInFrame`` messages built with the generated class and serialised per call.
- ``mcap_raw_msgs_per_s``: ``LogWriter.write_bytes`` of pre-encoded messages (the writer alone, flusher on).
- ``mcap_bulk_msgs_per_s``: ``write_flight`` of a flight's arrays (column encoding, time merge), per message.
- ``review_10min_flight_s``: ``flightsamp review LOG.mcap -o OUT.rrd`` in-process on a synthetic 10-minute
  flight log (200 Hz reference, state, controller, motors; 120 Hz mocap; 1 kHz IMU): read the MCAP, recompute
  the tubes of the 120 000-sample reference, conformance, rerun recording. ``review_read_s``,
  ``review_tubes_s``, ``review_rrd_s`` split it; ``ten_min_log_messages``, ``ten_min_log_bytes``, ``rrd_bytes``.
  ``--quick`` measures it too (the 10-minute flight is the target); it only shortens the live runs.
"""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
import argparse  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from tools.bench._report import write_json  # noqa: E402


def _raw_rate(path: Path, n: int) -> float:
    from flightsamp.logs.mcap_writer import LogWriter, encode_json

    data = encode_json({"pos": [1.0, 2.0, 1.5], "vel": [0.1, 0.2, 0.0], "quat": [0.99, 0.01, 0.02, 0.1], "omega": [0.01, 0.02, 0.03]})
    t0 = 1_700_000_000_000_000_000
    with LogWriter(path, source="bench") as w:
        w.channel("/state")
        start = time.perf_counter()
        for k in range(n):
            w.write_bytes("/state", data, t0 + k * 1_000_000)
        wall = time.perf_counter() - start
    return n / wall


def _baseline_writer_class():
    """The writer before the fast path, for the same-run ratio: standard-library JSON, the protobuf class' serialiser and
    mcap's public ``Writer.add_message`` one message at a time (zstd at mcap's default level), the flightsamp channels
    and schemas; no ``write_batch``, so ``QueuedLog`` drains it message by message."""
    import threading

    from mcap.writer import CompressionType, Writer
    from mcap_protobuf.schema import build_file_descriptor_set

    from flightsamp.logs.schemas import PROTO_SCHEMAS, TOPICS, json_schema_bytes, proto_class

    class BaselineWriter:
        def __init__(self, path, **_):
            self._file = open(path, "wb")
            self._w = Writer(self._file, chunk_size=1 << 20, compression=CompressionType.ZSTD)
            self._w.start(profile="", library="baseline")
            self._channels: dict[str, int] = {}
            self._lock = threading.Lock()
            self.messages_written = 0

        def channel(self, topic):
            schema = TOPICS[topic].schema
            if schema in PROTO_SCHEMAS:
                sid = self._w.register_schema(schema, "protobuf", build_file_descriptor_set(proto_class(schema)).SerializeToString())
                cid = self._w.register_channel(topic, "protobuf", sid)
            else:
                cid = self._w.register_channel(topic, "json", self._w.register_schema(schema, "jsonschema", json_schema_bytes(schema)))
            self._channels[topic] = cid
            return cid

        def write(self, topic, message, log_time_ns=None):
            t = time.time_ns() if log_time_ns is None else int(log_time_ns)
            data = message.SerializeToString() if hasattr(message, "SerializeToString") else \
                json.dumps(message, separators=(",", ":"), allow_nan=False).encode()
            cid = self._channels.get(topic)
            if cid is None:
                cid = self.channel(topic)
            with self._lock:
                self._w.add_message(cid, t, data, t)
                self.messages_written += 1

        def flush(self):
            with self._lock:
                self._w.flush()

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self._w.finish()
            self._file.close()

    return BaselineWriter


def flight_mix(n: int, baseline: bool) -> list:
    """``n`` messages ``(topic, message, log_time_ns)`` of a 100 Hz flight as the bridge hands them to the log.

    Per tick: /setpoint, /state, /vision (dicts as the bridge builds them from its arrays), /mocap/pose (a
    :class:`PoseSample`, encoded when written; the baseline: the generated protobuf message) and /desired every 5th.
    """
    from flightsamp.logs.mcap_writer import PoseSample, pose_message

    rng = np.random.default_rng(0)
    out, k, t0 = [], 0, 1_700_000_000_000_000_000
    while len(out) < n:
        t = t0 + k * 10_000_000
        qd = rng.standard_normal(11)
        x = rng.standard_normal(13)
        sp = {"pos": qd[0:3].tolist(), "vel": qd[3:6].tolist(), "acc": qd[6:9].tolist(), "yaw": float(qd[9]),
              "yaw_rate": float(qd[10]), "type_mask": 3072}
        out.append(("/setpoint", sp, t))
        out.append(("/state", {"pos": x[0:3].tolist(), "vel": x[3:6].tolist(), "quat": x[6:10].tolist(), "omega": x[10:13].tolist()}, t + 1_000))
        pose = pose_message(t + 2_000, x[0:3], x[6:10]) if baseline else PoseSample(t + 2_000, x[0:3], x[6:10])
        out.append(("/mocap/pose", pose, t + 2_000))
        out.append(("/vision", {"pos": x[0:3].tolist(), "quat": x[6:10].tolist(), "message": "odometry"}, t + 3_000))
        if k % 5 == 0:
            out.append(("/desired", {k2: sp[k2] for k2 in ("pos", "vel", "acc", "yaw", "yaw_rate")}, t + 4_000))
        k += 1
    return out[:n]


def _mix_rate(path: Path, items: list, baseline: bool, queued: bool) -> tuple[float, float]:
    """(messages per wall s, messages per process CPU s) of ``items`` through QueuedLog (or direct ``write``)."""
    from flightsamp.bridge.logqueue import QueuedLog
    from flightsamp.logs.mcap_writer import LogWriter

    cls = _baseline_writer_class() if baseline else LogWriter
    with cls(path, source="bench") as w:
        c0, start = time.process_time(), time.perf_counter()
        if queued:
            q = QueuedLog(w)
            for topic, msg, t in items:
                q.write(topic, msg, t)
            q.close(timeout_s=600.0)
        else:
            for topic, msg, t in items:
                w.write(topic, msg, t)
        w.flush()
        wall, cpu = time.perf_counter() - start, time.process_time() - c0
        # our writer adds each /state's Foxglove views (/state/pose, /tf): the rate counts the input messages, so their
        # cost is in it
        views = 0 if baseline else 2 * sum(1 for topic, _, _ in items if topic == "/state")
        assert w.messages_written == len(items) + views
    return len(items) / wall, len(items) / cpu


def _median_rate(path: Path, items: list, baseline: bool, queued: bool, repeats: int = 3) -> tuple[float, float]:
    runs = [_mix_rate(path, items, baseline, queued) for _ in range(repeats)]
    return float(np.median([r[0] for r in runs])), float(np.median([r[1] for r in runs]))


#: issue 21's promise for the live path, input messages per second
TARGET_MSGS_PER_S = 200_000


def _written_records(path: Path) -> list[tuple[str, int, bytes]]:
    """``(topic, log_time_ns, data)`` of every message record of ``path``, read back with mcap's own reader: the exact
    bytes the live path wrote (the bridge's messages and the ``/state`` views), for the baselines."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return [(ch.topic, m.log_time, m.data) for _, ch, m in make_reader(f).iter_messages(log_time_order=False)]


def _timed(fn) -> tuple[float, float]:
    """(wall s, process CPU s, all threads) of ``fn()``."""
    c0, s0 = time.process_time(), time.perf_counter()
    fn()
    return time.perf_counter() - s0, time.process_time() - c0


def _sdk_log_cost(path: Path, records: list, documented: bool = False) -> tuple[float, float]:
    """(wall s, CPU s) of foxglove-sdk's lowest-level write, ``BaseChannel.log(data, log_time)`` of pre-encoded bytes
    (``documented``: the documented ``Channel.log(data, log_time=t)`` that wraps it), over ``records`` in order: one
    channel per topic, the writer options of :class:`LogWriter` (zstd at its level, 1 MiB chunks), no lock, no flusher;
    the file is closed inside the timing (the last chunk's compression)."""
    import foxglove
    from foxglove.mcap import MCAPCompression, MCAPWriteOptions

    from flightsamp.logs.mcap_writer import ZSTD_LEVEL

    ctx = foxglove.Context()
    w = foxglove.open_mcap(path, allow_overwrite=True, context=ctx,
                           writer_options=MCAPWriteOptions(compression=MCAPCompression.Zstd, profile="", chunk_size=1 << 20,
                                                           compression_level=ZSTD_LEVEL))
    channels = {}
    for topic, _, _ in records:
        if topic not in channels:
            channels[topic] = foxglove.Channel(topic, schema=foxglove.Schema(name=topic, encoding="jsonschema", data=b"{}"),
                                               message_encoding="json", context=ctx)
    if documented:
        pairs = [(channels[topic].log, t, data) for topic, t, data in records]

        def run():
            for log, t, data in pairs:
                log(data, log_time=t)
            w.close()
    else:
        pairs = [(channels[topic].base.log, t, data) for topic, t, data in records]

        def run():
            for log, t, data in pairs:
                log(data, t)
            w.close()

    return _timed(run)


def _mcap_py_cost(path: Path, records: list) -> tuple[float, float]:
    """(wall s, CPU s) of mcap's (pure Python) ``Writer.add_message`` of the same pre-encoded records, zstd at mcap's
    default level, the file finished inside the timing."""
    from mcap.writer import CompressionType, Writer

    f = open(path, "wb")
    w = Writer(f, chunk_size=1 << 20, compression=CompressionType.ZSTD)
    w.start(profile="", library="bench")
    ids = {}
    for topic, _, _ in records:
        if topic not in ids:
            ids[topic] = w.register_channel(topic, "json", w.register_schema(topic, "jsonschema", b"{}"))
    rows = [(ids[topic], t, data) for topic, t, data in records]

    def run():
        add = w.add_message
        for cid, t, data in rows:
            add(cid, t, data, t)
        w.finish()
        f.close()

    return _timed(run)


def _python_loop_cost(records: list) -> tuple[float, float]:
    """(wall s, CPU s) of a pure-Python loop over the same records doing the least a writer must (unpack the tuple,
    one dict look-up by topic, append a 3-tuple): the machine's Python speed, for reading the other rates."""
    table = {topic: topic for topic, _, _ in records}
    out: list = []

    def run():
        append, get = out.append, table.get
        for topic, t, data in records:
            append((get(topic), t, data))

    return _timed(run)


def live_absolute(tmp: Path, n: int, repeats: int = 3) -> dict:
    """The absolute rate of the live path and its same-run baselines (median of ``repeats``, interleaved).

    Live: ``n`` messages of :func:`flight_mix` through ``QueuedLog`` into ``LogWriter`` (flusher on). Each ``/state``
    also writes ``/state/pose`` and ``/tf``, so the file holds more records than the bridge handed over: rates are
    given per input message (``*_msgs_*``, what the target counts) and per written record (``*_records_*``, what the
    baselines write). Baselines over the very records the live run wrote: foxglove-sdk's ``BaseChannel.log`` and its
    documented ``Channel.log``, mcap's ``Writer.add_message``, and a pure-Python loop. ``fraction_of_sdk_cpu`` = live records per CPU s ÷ the
    SDK's records per CPU s (1.0: the writer costs no more than the SDK call it ends in).
    """
    items = flight_mix(n, baseline=False)
    live, sdk, sdk_channel, mcap_py, loop = [], [], [], [], []
    records = None
    for r in range(repeats):
        live.append(_mix_cost(tmp / "abs_live.mcap", items))
        if records is None:
            records = _written_records(tmp / "abs_live.mcap")
        sdk.append(_sdk_log_cost(tmp / f"abs_sdk{r}.mcap", records))
        sdk_channel.append(_sdk_log_cost(tmp / f"abs_sdk_channel{r}.mcap", records, documented=True))
        mcap_py.append(_mcap_py_cost(tmp / f"abs_mcap{r}.mcap", records))
        loop.append(_python_loop_cost(records))
    m = len(records)
    med = lambda runs, i: float(np.median([x[i] for x in runs]))  # noqa: E731
    out = {"messages": n, "records": m, "repeats": repeats, "target_msgs_per_s": TARGET_MSGS_PER_S}
    out["live_msgs_per_s"] = round(n / med(live, 0))
    out["live_msgs_per_cpu_s"] = round(n / med(live, 1))
    out["live_records_per_s"] = round(m / med(live, 0))
    out["live_records_per_cpu_s"] = round(m / med(live, 1))
    for name, runs in (("sdk_log", sdk), ("sdk_channel_log", sdk_channel), ("mcap_add_message", mcap_py), ("python_loop", loop)):
        out[f"{name}_records_per_s"] = round(m / med(runs, 0))
        out[f"{name}_records_per_cpu_s"] = round(m / med(runs, 1))
    out["fraction_of_sdk_cpu"] = round(out["live_records_per_cpu_s"] / out["sdk_log_records_per_cpu_s"], 3)
    out["fraction_of_sdk_wall"] = round(out["live_records_per_s"] / out["sdk_log_records_per_s"], 3)
    out["target_met_wall"] = out["live_msgs_per_s"] >= TARGET_MSGS_PER_S
    out["target_met_cpu"] = out["live_msgs_per_cpu_s"] >= TARGET_MSGS_PER_S
    # the input-message rate the writer would reach if it cost exactly the SDK call: the ceiling of this design
    out["sdk_ceiling_msgs_per_cpu_s"] = round(out["sdk_log_records_per_cpu_s"] * n / m)
    return out


def _mix_cost(path: Path, items: list) -> tuple[float, float]:
    """(wall s, CPU s) of ``items`` through ``QueuedLog`` into ``LogWriter`` (flusher on), the file closed inside."""
    from flightsamp.bridge.logqueue import QueuedLog
    from flightsamp.logs.mcap_writer import LogWriter

    def run():
        with LogWriter(path, source="bench") as w:
            q = QueuedLog(w)
            for topic, msg, t in items:
                q.write(topic, msg, t)
            q.close(timeout_s=600.0)
        assert w.messages_written == len(items) + 2 * sum(1 for topic, _, _ in items if topic == "/state")

    return _timed(run)


def print_absolute(a: dict) -> None:
    """The table of :func:`live_absolute`."""
    rows = [("live: QueuedLog -> LogWriter, input messages", a["live_msgs_per_s"], a["live_msgs_per_cpu_s"]),
            ("live: the same, records written (with /state views)", a["live_records_per_s"], a["live_records_per_cpu_s"]),
            ("baseline: foxglove-sdk BaseChannel.log, pre-encoded", a["sdk_log_records_per_s"], a["sdk_log_records_per_cpu_s"]),
            ("baseline: foxglove-sdk Channel.log (documented), pre-encoded", a["sdk_channel_log_records_per_s"],
             a["sdk_channel_log_records_per_cpu_s"]),
            ("baseline: mcap Writer.add_message, pre-encoded", a["mcap_add_message_records_per_s"], a["mcap_add_message_records_per_cpu_s"]),
            ("baseline: pure-Python loop over the records", a["python_loop_records_per_s"], a["python_loop_records_per_cpu_s"])]
    print(f"{'path':<62} {'per wall s':>12} {'per CPU s':>12}")
    for name, wall, cpu in rows:
        print(f"{name:<62} {wall:>12,} {cpu:>12,}")
    print(f"{a['messages']:,} input messages, {a['records']:,} records, median of {a['repeats']}")
    print(f"target >= {a['target_msgs_per_s']:,} input msg/s: wall {'met' if a['target_met_wall'] else 'NOT met'}, "
          f"CPU {'met' if a['target_met_cpu'] else 'NOT met'}; writer / SDK call: {a['fraction_of_sdk_cpu']:.2f} (CPU), "
          f"{a['fraction_of_sdk_wall']:.2f} (wall); SDK-bound ceiling {a['sdk_ceiling_msgs_per_cpu_s']:,} input msg per CPU s")


def _proto_rate(path: Path, n: int) -> float:
    from flightsamp.logs.mcap_writer import LogWriter, pose_message

    t0 = 1_700_000_000_000_000_000
    with LogWriter(path, source="bench") as w:
        start = time.perf_counter()
        for k in range(n):
            t = t0 + k * 1_000_000
            w.write("/mocap/pose", pose_message(t, (1.0, 2.0, k * 1e-6), (1.0, 0.0, 0.0, 0.0)), t)
        wall = time.perf_counter() - start
    return n / wall


def synthetic_flight(duration_s: float):
    """A figure-eight flight with realistic rates, noise and tracking error (for timing only)."""
    from flightsamp.layout import QUADROTOR_DESIRED
    from flightsamp.logs.flight import Flight, Series
    from flightsamp.trajectory import DesiredTrajectory

    rng = np.random.default_rng(0)
    dt = 0.005
    t = np.arange(int(duration_s / dt)) * dt
    w = 2 * np.pi / 20.0
    pos = np.column_stack([1.5 * np.sin(w * t), 0.75 * np.sin(2 * w * t), 1.2 + 0.2 * np.sin(0.5 * w * t)])
    vel = np.gradient(pos, dt, axis=0)
    acc = np.gradient(vel, dt, axis=0)
    desired = DesiredTrajectory.from_fields(dt, QUADROTOR_DESIRED, pos=pos, vel=vel, acc=acc, yaw=np.zeros(len(t)), yaw_rate=np.zeros(len(t)))

    def series(rate_hz, fields):
        ts = np.arange(int(duration_s * rate_hz)) / rate_hz
        return Series(ts, {k: f(ts) for k, f in fields.items()})

    def p_at(ts):
        return np.column_stack([np.interp(ts, t, pos[:, i]) for i in range(3)]) + 0.02 * rng.standard_normal((len(ts), 3))

    quat = lambda ts: np.tile([1.0, 0.0, 0.0, 0.0], (len(ts), 1))  # noqa: E731
    v3 = lambda ts: 0.01 * rng.standard_normal((len(ts), 3))  # noqa: E731
    state = series(200, {"pos": p_at, "vel": v3, "quat": quat, "omega": v3})
    mocap = series(120, {"pos": p_at, "quat": quat})
    controller = series(200, {k: v3 for k in ("e_pos", "e_vel", "e_rot", "e_omega", "force_body", "torque_body")})
    motors = series(200, {"u": lambda ts: 4600 + 50 * rng.standard_normal((len(ts), 4)), "cmd_hz": lambda ts: np.full((len(ts), 4), 68.0)})
    imu = series(1000, {"gyro": v3, "accel": v3})
    return Flight(name="synthetic-10min", epoch_ns=1_700_000_000_000_000_000, desired=desired, mocap=mocap, state=state,
                  controller=controller, motors=motors, imu=imu)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", required=True, metavar="OUT.json")
    ap.add_argument("--quick", action="store_true", help="fewer live messages (the 10-minute review is measured either way)")
    ap.add_argument("--live-only", action="store_true", help="only the live path's absolute rate and its baselines")
    args = ap.parse_args()

    from flightsamp.cli import main as cli_main
    from flightsamp.logs.flight import write_flight
    from flightsamp.logs.mcap_reader import log_info

    out: dict = {}
    n_live = 300_000 if args.quick else 600_000
    n_base = n_live // 4
    duration = 600.0
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        out["live_absolute"] = live_absolute(tmp, n_live // 2)
        print_absolute(out["live_absolute"])
        if args.live_only:
            write_json(args.json, out, echo=False)
            return 0
        out["mcap_live_messages"] = n_live
        items, base_items = flight_mix(n_live, baseline=False), flight_mix(n_base, baseline=True)
        rate, rate_cpu = _median_rate(tmp / "live.mcap", items, baseline=False, queued=True)
        base, base_cpu = _median_rate(tmp / "base.mcap", base_items, baseline=True, queued=True)
        out["mcap_msgs_per_s"] = round(rate)
        out["mcap_msgs_per_cpu_s"] = round(rate_cpu)
        out["mcap_msgs_per_s_baseline"] = round(base)
        out["mcap_msgs_per_cpu_s_baseline"] = round(base_cpu)
        out["mcap_speedup"] = round(rate / base, 2)
        out["mcap_direct_msgs_per_s"] = round(_median_rate(tmp / "direct.mcap", items, baseline=False, queued=False, repeats=1)[0])
        out["mcap_proto_msgs_per_s"] = round(_proto_rate(tmp / "proto.mcap", n_live // 4))
        out["mcap_raw_msgs_per_s"] = round(_raw_rate(tmp / "raw.mcap", n_live))
        from flightsamp.logs.mcap_reader import log_info as _info

        assert _info(tmp / "live.mcap")["messages"] == n_live + 2 * sum(1 for topic, _, _ in items if topic == "/state")

        flight = synthetic_flight(duration)
        log_path = tmp / "ten_min.mcap"
        start = time.perf_counter()
        counts = write_flight(flight, log_path, source="bench")
        wall = time.perf_counter() - start
        n = sum(counts.values())
        out["mcap_bulk_msgs_per_s"] = round(n / wall)
        out["ten_min_log_messages"] = n
        out["ten_min_log_bytes"] = log_path.stat().st_size
        out["flight_duration_s"] = duration
        assert log_info(log_path)["messages"] == n

        # the tubes' kernels are compiled (or loaded from the cache) before timing
        from flightsamp.logs.conformance import flight_tubes
        from flightsamp.logs.flight import read_flight
        from flightsamp.logs.review import ReviewInput, tubes_dict, write_review

        flight_tubes(synthetic_flight(2.0))
        rrd = tmp / "review.rrd"
        start = time.perf_counter()
        rc = cli_main(["review", str(log_path), "-o", str(rrd)])
        out["review_10min_flight_s"] = round(time.perf_counter() - start, 3)
        assert rc == 0
        out["rrd_bytes"] = rrd.stat().st_size
        # the split (same work, again, stage by stage)
        t0 = time.perf_counter()
        f = read_flight(log_path)
        t1 = time.perf_counter()
        res = flight_tubes(f)
        t2 = time.perf_counter()
        write_review(ReviewInput(flight=f, tubes=tubes_dict(res), name=f.name), tmp / "split.rrd")
        t3 = time.perf_counter()
        out.update(review_read_s=round(t1 - t0, 3), review_tubes_s=round(t2 - t1, 3), review_rrd_s=round(t3 - t2, 3))
    write_json(args.json, out, echo=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
