"""Crash-safe MCAP writer of the flightsamp layout, and the message encoders of its live path.

>>> with LogWriter("flight.mcap", source="sitl") as log:          # doctest: +SKIP
...     log.write("/state", {"pos": [0, 0, 1], "vel": [0, 0, 0], "quat": [1, 0, 0, 0], "omega": [0, 0, 0]}, t_ns)
...     log.write("/events", log_message("armed"), t_ns)

Crash safety: a background thread closes the open chunk and flushes the file at least every
``flush_period_s`` (0.25 s by default), so after ``kill -9`` everything written more than that long ago
is on disk as complete chunks. Such a file has no summary or footer; :mod:`flightsamp.logs.mcap_reader` reads it
sequentially up to the last complete record, and :func:`flightsamp.logs.mcap_recover.recover_log` rewrites it as a
finished file. The MCAP writer is foxglove-sdk's (``foxglove.open_mcap`` on a context of the log's own, one raw
``foxglove.Channel`` per topic, ``MCAPWriteOptions.compression_level`` for zstd): it writes a channel's schema and
channel records inside the chunk of its first message, so every complete chunk is self-describing; a topic gets its
channel record with its first message (a topic never written has none).
"""

from __future__ import annotations

import json
import math
import struct
import threading
import time
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import orjson

from flightsamp.logs.schemas import (
    JSON_SCHEMAS,
    LAYOUT_VERSION,
    METADATA_NAME,
    PROTO_SCHEMAS,
    TOPICS,
    json_schema_bytes,
    proto_class,
)

_orjson_dumps = orjson.dumps
_ORJSON_NUMPY = orjson.OPT_SERIALIZE_NUMPY



def _sanitize(obj):
    """NaN/inf → None, recursively (JSON has no NaN)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _sanitize(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_sanitize(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _sanitize(obj.tolist())
    if isinstance(obj, np.generic):
        return _sanitize(obj.item())
    return obj


def encode_json(obj) -> bytes:
    """Compact JSON bytes; NaN and inf become null, numpy arrays and scalars numbers.

    orjson (C; NaN → null natively) does the live path; what it
    refuses (non-contiguous arrays, non-string keys, integers beyond 64 bits) goes through :func:`_sanitize` and
    the standard library.
    """
    try:
        return _orjson_dumps(obj, option=_ORJSON_NUMPY)
    except TypeError:
        return json.dumps(_sanitize(obj), separators=(",", ":"), allow_nan=False).encode()


def _column_template(fields: dict[str, np.ndarray]) -> tuple[str, np.ndarray]:
    parts, cols = [], []
    for k, a in fields.items():
        a = np.asarray(a, dtype=float)
        if a.ndim == 1:
            parts.append(f'"{k}":%r')
            cols.append(a[:, None])
        else:
            parts.append(f'"{k}":[' + ",".join(["%r"] * a.shape[1]) + "]")
            cols.append(a)
    return "{" + ",".join(parts) + "}", np.hstack(cols)


def encode_json_columns(fields: dict[str, np.ndarray]) -> list[bytes]:
    """One compact JSON object per row of column arrays ((n,) → number, (n, k) → list); NaN → null."""
    tmpl, M = _column_template(fields)
    finite = np.isfinite(M).all(axis=1)
    null_tmpl = tmpl.replace("%r", "%s")
    out = []
    for ok, row in zip(finite.tolist(), M.tolist()):
        if ok:
            out.append((tmpl % tuple(row)).encode())
        else:
            out.append((null_tmpl % tuple(repr(v) if math.isfinite(v) else "null" for v in row)).encode())
    return out


def log_message(message: str, level: str = "INFO", name: str = "flightsamp", t_ns: int | None = None):
    """A ``foxglove.Log`` message (for ``/events``)."""
    Log = proto_class("foxglove.Log")
    m = Log(level=getattr(Log.Level, level.upper()), message=message, name=name)
    _stamp(m.timestamp, time.time_ns() if t_ns is None else t_ns)
    return m


def _stamp(ts, t_ns: int) -> None:
    ts.seconds, ts.nanos = divmod(int(t_ns), 1_000_000_000)


def pose_message(t_ns: int, pos, quat_wxyz, frame_id: str = "world"):
    """A ``foxglove.PoseInFrame`` (quaternion given scalar-first)."""
    m = proto_class("foxglove.PoseInFrame")(frame_id=frame_id)
    _stamp(m.timestamp, t_ns)
    p, q = m.pose.position, m.pose.orientation
    p.x, p.y, p.z = (float(v) for v in pos)
    q.w, q.x, q.y, q.z = (float(v) for v in quat_wxyz)
    return m


def transform_message(t_ns: int, pos, quat_wxyz, parent: str = "world", child: str = "base_link"):
    """A ``foxglove.FrameTransform`` parent → child (quaternion scalar-first)."""
    m = proto_class("foxglove.FrameTransform")(parent_frame_id=parent, child_frame_id=child)
    _stamp(m.timestamp, t_ns)
    m.translation.x, m.translation.y, m.translation.z = (float(v) for v in pos)
    m.rotation.w, m.rotation.x, m.rotation.y, m.rotation.z = (float(v) for v in quat_wxyz)
    return m


def _state_views(state: dict, t_ns: int) -> tuple[bytes, bytes] | None:
    """The Foxglove views of a ``/state`` message (``pos`` world ENU m, ``quat`` w x y z), encoded: the ``/state/pose``
    PoseInFrame in ``world`` (the bytes of :func:`pose_bytes`) and the ``/tf`` FrameTransform world → base_link (wire
    format that decodes to :func:`transform_message`'s, every double written), so Foxglove's 3D panel and rerun's MCAP
    importer show the vehicle; None when the pose is missing, not numbers or not finite. The stamp is encoded once and
    both messages' doubles packed in one call."""
    pos, quat = state.get("pos"), state.get("quat")
    if pos is None or quat is None or len(pos) != 3 or len(quat) != 4:
        return None
    if type(pos) is np.ndarray:
        pos = pos.tolist()
    if type(quat) is np.ndarray:
        quat = quat.tolist()
    # a NaN or an infinity makes the sum NaN or infinite (s - s not 0); a finite sum proves every term finite, an
    # infinite one from finite terms (overflow) is settled term by term
    try:
        px, py, pz = pos
        w, x, y, z = quat
        s = px + py + pz + w + x + y + z
        if s - s != 0.0 and not all(math.isfinite(v) for v in (px, py, pz, w, x, y, z)):
            return None
        fields = _POSE_TF_PACK(0x1A, 67, 0x0A, 27, 0x09, px, 0x11, py, 0x19, pz, 0x12, 36, 0x09, x, 0x11, y, 0x19, z, 0x21, w,
                               0x22, 27, 0x09, px, 0x11, py, 0x19, pz, 0x2A, 36, 0x09, x, 0x11, y, 0x19, z, 0x21, w)
    except (TypeError, struct.error):
        return None
    ts = _timestamp_field(t_ns)
    return ts + _WORLD + fields[:_POSE_TF_SPLIT], ts + _WORLD_BASE_LINK + fields[_POSE_TF_SPLIT:]


def _varint(v: int) -> bytes:
    v &= (1 << 64) - 1   # int64 two's complement, as protobuf encodes negative numbers
    out = bytearray()
    while v > 0x7F:
        out.append((v & 0x7F) | 0x80)
        v >>= 7
    out.append(v)
    return bytes(out)


#: foxglove.PoseInFrame field 3 (Pose): position (Vector3 x y z: fields 1-3) and orientation (Quaternion x y z w: 1-4),
#: every double written (tag, value), lengths 27 and 36; one pack per message.
_POSE_FIELD = struct.Struct("<BBBBBdBdBdBBBdBdBdBd")
#: foxglove.FrameTransform fields 4 (translation, Vector3 x y z) and 5 (rotation, Quaternion x y z w), every double
#: written, lengths 27 and 36; one pack per message.
_TF_FIELDS = struct.Struct("<BBBdBdBdBBBdBdBdBd")
_FRAME_FIELDS: dict[str, bytes] = {}
_TF_FRAMES: dict[tuple[str, str], bytes] = {}
_SECONDS_FIELD: dict[int, bytes] = {}


def _timestamp_field(t_ns: int) -> bytes:
    """Field 1 (``google.protobuf.Timestamp``) of a Foxglove message stamped ``t_ns`` (ns), tag, length and body."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    sec_field = _SECONDS_FIELD.get(sec)
    if sec_field is None:
        if len(_SECONDS_FIELD) > 64:
            _SECONDS_FIELD.clear()
        sec_field = _SECONDS_FIELD[sec] = b"\x08" + _varint(sec) if sec else b""
    # field 2 (nanos, 0 ≤ nsec < 10⁹: tag and 1-5 varint bytes; proto3 omits a zero)
    if nsec >= 0x10000000:
        ts = sec_field + bytes((0x10, (nsec & 0x7F) | 0x80, ((nsec >> 7) & 0x7F) | 0x80, ((nsec >> 14) & 0x7F) | 0x80,
                                ((nsec >> 21) & 0x7F) | 0x80, nsec >> 28))
    elif nsec >= 0x80:
        ts = sec_field + b"\x10" + _varint(nsec)
    else:
        ts = sec_field + bytes((0x10, nsec)) if nsec else sec_field
    return b"\x0a" + bytes((len(ts),)) + ts      # ≤ 11 + 6 bytes: a one-byte length


def _frame_field(frame_id: str) -> bytes:
    prefix = _FRAME_FIELDS.get(frame_id)
    if prefix is None:
        b = frame_id.encode()
        prefix = _FRAME_FIELDS[frame_id] = (b"\x12" + _varint(len(b)) + b) if b else b""
    return prefix


def _tf_frames(parent: str, child: str) -> bytes:
    """Fields 2 and 3 (``parent_frame_id``, ``child_frame_id``) of a ``foxglove.FrameTransform``, cached."""
    frames = _TF_FRAMES.get((parent, child))
    if frames is None:
        frames = _TF_FRAMES[(parent, child)] = b"".join(
            tag + _varint(len(b)) + b for tag, b in ((b"\x12", parent.encode()), (b"\x1a", child.encode())) if b)
    return frames


def pose_bytes(t_ns: int, pos, quat_wxyz, frame_id: str = "world") -> bytes:
    """``pose_message(t_ns, pos, quat_wxyz, frame_id).SerializeToString()`` without building the message (the live path).

    The protobuf wire format of ``foxglove.PoseInFrame``, written directly without the generated class. Every
    double is written even when 0 (the generated serialiser omits zeros; both decode to the same message).
    """
    if type(pos) is np.ndarray:
        pos = pos.tolist()
    if type(quat_wxyz) is np.ndarray:
        quat_wxyz = quat_wxyz.tolist()
    w, x, y, z = quat_wxyz
    return b"".join((_timestamp_field(t_ns), _FRAME_FIELDS.get(frame_id) or _frame_field(frame_id),
                     _POSE_FIELD.pack(0x1A, 67, 0x0A, 27, 0x09, pos[0], 0x11, pos[1], 0x19, pos[2],
                                      0x12, 36, 0x09, x, 0x11, y, 0x19, z, 0x21, w)))


#: a /state's two views in one pack: the PoseInFrame's pose field (:data:`_POSE_FIELD`, its first ``_POSE_TF_SPLIT``
#: bytes) then the FrameTransform's translation and rotation fields (:data:`_TF_FIELDS`)
_POSE_TF_SPLIT = _POSE_FIELD.size
_POSE_TF_PACK = struct.Struct(_POSE_FIELD.format + _TF_FIELDS.format.removeprefix("<")).pack
_WORLD = _frame_field("world")
_WORLD_BASE_LINK = _tf_frames("world", "base_link")


class PoseSample:
    """A pose for a ``foxglove.PoseInFrame`` topic, encoded (:func:`pose_bytes`) only when the log writes it: what a
    live thread queues instead of building the protobuf message. ``t_ns`` stamp (ns), ``pos`` (3, m), ``quat``
    (4, scalar-first)."""

    __slots__ = ("t_ns", "pos", "quat", "frame_id")

    def __init__(self, t_ns: int, pos, quat_wxyz, frame_id: str = "world"):
        self.t_ns, self.pos, self.quat, self.frame_id = int(t_ns), pos, quat_wxyz, frame_id

    def SerializeToString(self) -> bytes:  # noqa: N802 (the protobuf method name LogWriter.encode calls)
        return pose_bytes(self.t_ns, self.pos, self.quat, self.frame_id)


#: zstd level of our chunks (zstd's default is 3: more CPU per chunk for slightly smaller chunks; docs/logs.md,
#: Performance), foxglove-sdk's ``MCAPWriteOptions.compression_level``
ZSTD_LEVEL = 1


# ------------------------------------------------------------------------------------------- writing
class LogWriter:
    """Crash-safe MCAP writer of the flightsamp layout.

    Parameters
    ----------
    path : output file (overwritten).
    source : what produced the log (``"sitl"``, ``"fly"``, ``"import-genom"``…), metadata ``source``.
    metadata : more ``flightsamp`` metadata (values converted to strings; dicts and lists to JSON).
    t0_ns : the log's time origin, ns (metadata ``t0_ns``; relative times in ``/plan`` count from it).
    clock : ``"unix"`` (log_time is Unix epoch ns) or ``"sim"`` (simulation time).
    flush_period_s : the open chunk is closed and the file flushed at least this often, s (≤ 0: only on close).
    chunk_size : bytes of a chunk before it is closed regardless of time.
    compression : ``"zstd"``, ``"lz4"`` or ``"none"``.
    """

    def __init__(self, path, *, source: str = "", metadata: dict | None = None, t0_ns: int | None = None, clock: str = "unix",
                 flush_period_s: float = 0.25, chunk_size: int = 1 << 20, compression: str = "zstd"):
        import foxglove
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        import flightsamp

        comp = {"zstd": MCAPCompression.Zstd, "lz4": MCAPCompression.Lz4, "none": None}[compression]
        self.path = Path(path)
        # a context of its own: the channels of this log reach this file only (foxglove's global context would
        # send them to every open sink)
        self._context = foxglove.Context()
        self._w = foxglove.open_mcap(self.path, allow_overwrite=True, context=self._context,
                                     writer_options=MCAPWriteOptions(compression=comp, profile="", chunk_size=chunk_size,
                                                                     compression_level=ZSTD_LEVEL if comp is not None else 0))
        meta = {
            "layout_version": str(LAYOUT_VERSION),
            "flightsamp_version": flightsamp.__version__,
            "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "source": source,
            "clock": clock,
            "t0_ns": str(int(t0_ns) if t0_ns is not None else time.time_ns()),
        }
        for k, v in (metadata or {}).items():
            meta[k] = v if isinstance(v, str) else json.dumps(_sanitize(v))
        self._w.write_metadata(METADATA_NAME, meta)
        self._w.flush()                       # header and metadata on disk before the first message
        self.metadata = meta
        self._channels: dict = {}             # topic -> foxglove.Channel
        self._logs: dict = {}                 # topic -> its channel's ``base.log(data, log_time)`` (:meth:`_channel`)
        self._lock = threading.RLock()        # write_batch registers a new topic's channel while holding it
        self._dirty = False
        self._closed = False
        self.messages_written = 0
        self._stop = threading.Event()
        self._thread = None
        if flush_period_s > 0:
            self._period = float(flush_period_s)
            self._thread = threading.Thread(target=self._flusher, name="mcap-flush", daemon=True)
            self._thread.start()

    # -------------------------------------------------------------- channels
    def channel(self, topic: str, schema: str | None = None, json_schema: dict | None = None) -> int:
        """Register ``topic`` (layout topics know their schema; others need ``schema``, JSON ones ``json_schema``); returns
        foxglove's id of the channel (unique in the process). The file's channel ids are numbered 1, 2, … in the
        order of the topics' first messages."""
        return self._channel(topic, schema, json_schema).id()

    def _channel(self, topic: str, schema: str | None = None, json_schema: dict | None = None):
        """The ``foxglove.Channel`` of ``topic`` in this log's context, created on first use: protobuf topics with
        the ``protobuf`` schema of their FileDescriptorSet, JSON topics with a ``jsonschema`` schema."""
        ch = self._channels.get(topic)
        if ch is not None:
            return ch
        from foxglove import Channel, Schema

        if schema is None:
            if topic not in TOPICS:
                raise KeyError(f"topic {topic!r} is not in the log layout; give its schema")
            schema = TOPICS[topic].schema
        if schema in PROTO_SCHEMAS:
            from mcap_protobuf.schema import build_file_descriptor_set

            fds = build_file_descriptor_set(proto_class(schema))
            sch, encoding = Schema(name=schema, encoding="protobuf", data=fds.SerializeToString()), "protobuf"
        else:
            data = json_schema_bytes(schema) if schema in JSON_SCHEMAS else json.dumps(json_schema or {"type": "object"}).encode()
            sch, encoding = Schema(name=schema, encoding="jsonschema", data=data), "json"
        with self._lock:
            ch = self._channels.get(topic)
            if ch is None:
                ch = self._channels[topic] = Channel(topic, schema=sch, message_encoding=encoding, context=self._context)
                # foxglove-sdk's BaseChannel.log(data, log_time_ns), the Rust binding under the documented
                # Channel.log(msg, *, log_time=...): the same record, without Channel.log's per-message Python checks
                # of the channel's encoding and the message's type. ``Channel.base`` is an attribute the SDK's
                # documentation does not name; the SDK is pinned (pyproject.toml) and tests/logs/test_mcap_writer.py
                # (test_the_foxglove_sdk_call_the_writer_ends_in_...) fails, saying what to change, on an SDK without
                # it or whose call differs (docs/logs.md, Performance).
                self._logs[topic] = ch.base.log
        return ch

    def _log(self, topic: str):
        """``base.log(data, log_time)`` of ``topic``'s channel (bytes only: :class:`foxglove.Channel`'s ``log`` adds
        an encoding check and a type dispatch this writer does not need; see :meth:`_channel`), registering the
        channel on first use."""
        log = self._logs.get(topic)
        if log is None:
            self._channel(topic)
            log = self._logs[topic]
        return log

    # -------------------------------------------------------------- messages
    @staticmethod
    def encode(message) -> bytes:
        """The bytes of a message: a dict (or list) as JSON, a protobuf message serialised, bytes as they are."""
        if isinstance(message, dict):
            return encode_json(message)
        if isinstance(message, bytes):
            return message
        if hasattr(message, "SerializeToString"):
            return message.SerializeToString()
        return encode_json(message)

    def write(self, topic: str, message, log_time_ns: int | None = None) -> None:
        """Write one message: a dict (JSON topics), a protobuf message (Foxglove topics) or its encoded bytes. A
        ``/state`` dict also writes its Foxglove views, ``/state/pose`` and ``/tf`` (world → base_link)."""
        t = time.time_ns() if log_time_ns is None else int(log_time_ns)
        if topic == "/state" and type(message) is dict:
            self.write_batch(((topic, message, t),))
            return
        self.write_bytes(topic, self.encode(message), t)

    def write_bytes(self, topic: str, data: bytes, log_time_ns: int) -> None:
        self._add(((self._logs.get(topic) or self._log(topic), log_time_ns, data),))

    def write_batch(self, items) -> int:
        """Write ``(topic, message, log_time_ns)`` items in order (messages as :meth:`write` takes them) under one
        acquisition of the lock, each encoded and handed to its channel in turn; returns the count of messages written
        (a ``/state`` dict's views included). A message that does not encode raises once the ones before it are
        written."""
        logs, encode, dumps, opt = self._logs, self.encode, _orjson_dumps, _ORJSON_NUMPY
        n = 0
        with self._lock:
            if self._closed:
                raise ValueError("log is closed")
            try:
                for topic, message, t in items:      # publish time = log time, as foxglove writes it
                    log = logs.get(topic) or self._log(topic)
                    cls = type(message)
                    if cls is dict:
                        try:
                            log(dumps(message, option=opt), t)
                        except TypeError:
                            log(encode_json(message), t)
                        n += 1
                        if topic == "/state":
                            views = _state_views(message, t)
                            if views is not None:
                                (logs.get("/state/pose") or self._log("/state/pose"))(views[0], t)
                                (logs.get("/tf") or self._log("/tf"))(views[1], t)
                                n += 2
                    elif cls is PoseSample:
                        log(pose_bytes(message.t_ns, message.pos, message.quat, message.frame_id), t)
                        n += 1
                    else:
                        log(encode(message), t)
                        n += 1
            finally:
                if n:
                    self._dirty = True
                    self.messages_written += n
        return n

    def _add(self, batch) -> None:
        """Hand ``(channel log, log_time_ns, data)`` items to their channels under one acquisition of the lock (the
        bookkeeping of :meth:`write_bytes` and :meth:`write_many`; :meth:`write_batch` keeps its own, inline)."""
        if not batch:
            return
        with self._lock:
            if self._closed:
                raise ValueError("log is closed")
            for log, t, data in batch:                # publish time = log time, as foxglove writes it
                log(data, t)
            self._dirty = True
            self.messages_written += len(batch)

    def write_many(self, items: Iterable[tuple[str, int, bytes]], batch: int = 2048) -> int:
        """Write pre-encoded ``(topic, log_time_ns, data)`` items in order; returns the count."""
        n = 0
        pending: list = []
        logs = self._logs
        for topic, t, data in items:
            pending.append((logs.get(topic) or self._log(topic), int(t), data))
            n += 1
            if len(pending) >= batch:
                self._add(pending)
                pending = []
        self._add(pending)
        return n

    def add_metadata(self, name: str, data: dict) -> None:
        with self._lock:
            self._w.write_metadata(name, {k: v if isinstance(v, str) else json.dumps(_sanitize(v)) for k, v in data.items()})
            self._w.flush()

    def flush(self) -> None:
        """Close the open chunk and flush the file now."""
        with self._lock:
            if not self._closed and self._dirty:
                self._w.flush()
                self._dirty = False

    def _flusher(self) -> None:
        while not self._stop.wait(self._period / 2):
            self.flush()

    def close(self) -> None:
        if self._closed:
            return
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        with self._lock:
            self._w.close()
            self._closed = True
            for ch in self._channels.values():
                ch.close()

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_time_merged(writer: LogWriter, streams: list[tuple[str, np.ndarray, list[bytes]]]) -> dict[str, int]:
    """Write encoded streams ``(topic, log times ns (n,), n messages)`` merged in time order (stable: equal times keep
    the order of ``streams``, then of each stream's messages); returns ``{topic: message count}``. Channels not yet
    registered are registered on first use (layout topics); register others first."""
    counts: dict[str, int] = {}
    if not streams:
        return counts
    times = np.concatenate([s[1] for s in streams])
    which = np.concatenate([np.full(len(s[1]), i) for i, s in enumerate(streams)])
    index = np.concatenate([np.arange(len(s[1])) for s in streams])
    order = np.argsort(times, kind="stable")
    topics = [s[0] for s in streams]
    data = [s[2] for s in streams]
    writer.write_many((topics[i], t, data[i][j]) for t, i, j in zip(times[order].tolist(), which[order].tolist(), index[order].tolist()))
    for topic, t, _ in streams:
        counts[topic] = counts.get(topic, 0) + len(t)
    return counts

