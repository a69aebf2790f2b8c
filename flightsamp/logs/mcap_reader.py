"""Reading flightsamp MCAP logs, complete or not: messages, metadata, ``info`` and what a damaged file lacks.

A log without summary or footer (a writer killed mid-flight) or with damaged chunks is read sequentially up to its
last readable record, resynchronising after a bad chunk; :class:`LogIntegrity` says what is missing (messages, time
spans, bytes).
"""

from __future__ import annotations

import logging
import struct
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import orjson

from flightsamp.logs.schemas import METADATA_NAME, PROTO_SCHEMAS, proto_class

log = logging.getLogger(__name__)


class LogError(ValueError):
    """A file that is not a readable MCAP log (message: one line, for the CLI)."""


#: Metadata record :func:`recover_log` writes into a file recovered from an unfinished or damaged log: what it lacks.
RECOVER_METADATA = "flightsamp_recover"


@dataclass(frozen=True)
class Damage:
    """A region of a log that could not be read.

    ``offset``: byte of the damaged record (or of the first byte that frames no record), ``length``: bytes skipped,
    ``reason``: one line. ``messages``: messages it held, from the message index records that follow a damaged chunk
    (None: unknown). ``start_ns``/``end_ns``: the damaged chunk's message time range, from its header (None: unknown).
    """

    offset: int
    length: int
    reason: str
    messages: int | None = None
    start_ns: int | None = None
    end_ns: int | None = None

    def to_dict(self) -> dict:
        return {"offset": self.offset, "length": self.length, "reason": self.reason, "messages": self.messages,
                "start_ns": self.start_ns, "end_ns": self.end_ns}


@dataclass
class LogContents:
    """Everything of a log read sequentially (:func:`_records`); :meth:`integrity` says what the reading lacks."""

    header_library: str = ""
    schemas: dict = field(default_factory=dict)          # id -> mcap Schema
    channels: dict = field(default_factory=dict)         # id -> mcap Channel
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    complete: bool = False                               # footer reached
    error: str = ""                                      # why reading stopped before the end of the file
    bytes_read: int = 0
    file_size: int = 0
    damage: list[Damage] = field(default_factory=list)   # regions skipped (bad chunks, broken record framing)
    unknown_channels: dict[int, int] = field(default_factory=dict)   # channel id -> messages no channel record defines
    undecodable: dict[str, int] = field(default_factory=dict)        # topic -> messages that do not decode by schema
    messages: int = 0                                    # messages yielded
    statistics: object = None                            # the summary's mcap Statistics record, when read
    tail_cut: int = 0                                    # bytes at the end that form no complete record

    def integrity(self) -> LogIntegrity:
        """What this reading lacks (call after iterating)."""
        stats = self.statistics
        bad = sum(self.undecodable.values())         # read, not usable
        lost: int | None
        if stats is not None:                        # a finished file's summary counts every message written
            lost = max(0, int(stats.message_count) - self.messages) + bad
        elif self.tail_cut or any(d.messages is None for d in self.damage):
            lost = None
        else:
            lost = sum(d.messages for d in self.damage) + sum(self.unknown_channels.values()) + bad
        prior = self.metadata.get(RECOVER_METADATA)
        if prior is not None and prior.get("partial") == "true" and lost is not None:   # what the recovered input lacked
            lost = lost + int(prior["messages_lost"]) if prior.get("messages_lost", "").isdigit() else None
        spans = [(d.start_ns, d.end_ns) for d in self.damage if d.start_ns is not None and d.end_ns is not None]
        t0 = self.metadata.get(METADATA_NAME, {}).get("t0_ns")
        return LogIntegrity(
            complete=self.complete, finished=self.complete or stats is not None, messages_read=self.messages, messages_lost=lost,
            time_lost_s=sum((b - a) * 1e-9 for a, b in spans) if spans and len(spans) == len(self.damage) else None,
            bytes_unreadable=sum(d.length for d in self.damage) + self.tail_cut, damage=tuple(self.damage),
            unknown_channels=dict(self.unknown_channels), undecodable=dict(self.undecodable), tail_cut_bytes=self.tail_cut,
            recovered=prior, t0_ns=int(t0) if t0 and t0.lstrip("-").isdigit() else None)


@dataclass(frozen=True)
class LogIntegrity:
    """What a reading of a log lacks (:meth:`LogContents.integrity`).

    A log is ``partial`` when something of the recording is known or likely to be missing: a damaged region was
    skipped (a chunk whose CRC or decompression fails, a record framing that does not hold), messages name a channel
    no record defines or do not decode, the file is not ``finished`` (neither its footer nor its summary's statistics
    were reached: the writer stopped, the end of the recording may be missing), or the file was written by
    :func:`recover_log` from such a log (its ``flightsamp_recover`` metadata). ``complete``: the footer was reached.
    ``messages_lost``: exact for a finished file (its summary's statistics), the message indexes' count for damaged
    chunks of an unfinished one, None when unknown. ``time_lost_s``: summed time spans of the damaged chunks (their
    headers), None when unknown.
    """

    complete: bool
    finished: bool
    messages_read: int
    messages_lost: int | None
    time_lost_s: float | None
    bytes_unreadable: int
    damage: tuple[Damage, ...] = ()
    unknown_channels: dict = field(default_factory=dict)
    undecodable: dict = field(default_factory=dict)
    tail_cut_bytes: int = 0
    recovered: dict | None = None
    t0_ns: int | None = None

    @property
    def partial(self) -> bool:
        return bool(not self.finished or self.damage or self.unknown_channels or self.undecodable or self.messages_lost
                    or (self.recovered is not None and self.recovered.get("partial") == "true"))

    def _t(self, t_ns: int) -> str:
        return f"t = {(t_ns - self.t0_ns) * 1e-9:.2f} s" if self.t0_ns is not None else f"{t_ns} ns"

    def summary(self) -> str:
        """One line: what is missing and why (empty for a whole log)."""
        if not self.partial:
            return ""
        parts = []
        if self.damage:
            first = self.damage[0]
            more = f" and {len(self.damage) - 1} more" if len(self.damage) > 1 else ""
            parts.append(f"{len(self.damage)} damaged region{'s' * (len(self.damage) > 1)} skipped ({first.reason}{more})")
            spans = [d for d in self.damage if d.start_ns is not None and d.end_ns is not None]
            if spans:
                parts.append("messages between " + ", ".join(f"{self._t(d.start_ns)} and {self._t(d.end_ns)}" for d in spans[:3])
                             + (" …" if len(spans) > 3 else "") + " lost")
        if self.unknown_channels:
            parts.append(", ".join(f"{n} messages on channel id {c}" for c, n in sorted(self.unknown_channels.items()))
                         + ", which no channel record defines")
        if self.undecodable:
            parts.append(", ".join(f"{n} {t} messages" for t, n in sorted(self.undecodable.items())) + " do not decode")
        if not self.finished:
            parts.append("unfinished (no footer" + (f"; the last {self.tail_cut_bytes} bytes form no complete record" if self.tail_cut_bytes
                                                    else "") + "): the end of the recording may be missing")
        if self.recovered is not None and self.recovered.get("partial") == "true":
            prior = (f"written by flightsamp log recover from {self.recovered.get('input', '?')}, which was partial: "
                     f"{self.recovered.get('summary', '')}")
            if not parts:
                return prior
            parts.append(prior)
        total = self.messages_read + self.messages_lost if self.messages_lost is not None else None
        count = (f"{self.messages_lost} of {total} messages lost" if self.messages_lost else
                 f"{self.messages_read} messages read, how many are lost is unknown" if self.messages_lost is None else
                 f"{self.messages_read} messages read")
        return f"{count}; " + "; ".join(parts)

    def to_dict(self) -> dict:
        return {"partial": self.partial, "complete": self.complete, "finished": self.finished, "messages_read": self.messages_read,
                "messages_lost": self.messages_lost, "time_lost_s": self.time_lost_s, "bytes_unreadable": self.bytes_unreadable,
                "damage": [d.to_dict() for d in self.damage], "unknown_channels": {str(k): v for k, v in self.unknown_channels.items()},
                "undecodable": dict(self.undecodable), "tail_cut_bytes": self.tail_cut_bytes, "recovered": self.recovered,
                "summary": self.summary()}


def _open(path):
    p = Path(path)
    if not p.is_file():
        raise LogError(f"{path}: no such file")
    f = open(p, "rb")
    if f.read(8) != _MAGIC:
        f.close()
        raise LogError(f"{path}: not an MCAP file")
    f.seek(0)
    return f


class RawMessage:
    """A message record as read: ``channel_id``, ``sequence``, ``log_time``, ``publish_time`` (ns), ``data`` (bytes)."""

    __slots__ = ("channel_id", "sequence", "log_time", "publish_time", "data")

    def __init__(self, channel_id: int, sequence: int, log_time: int, publish_time: int, data: bytes):
        self.channel_id, self.sequence, self.log_time, self.publish_time, self.data = channel_id, sequence, log_time, publish_time, data


_MAGIC = b"\x89MCAP0\r\n"
#: MCAP opcodes read here (the others — chunk indexes, summary offsets, attachments — are skipped).
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK, _OP_METADATA = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x0C
_OP_MESSAGE_INDEX, _OP_STATISTICS, _OP_DATA_END = 0x07, 0x0B, 0x0F
#: Opcodes of the MCAP specification; 0x80-0xFF are private records (skipped), the others frame no record.
_KNOWN_OPS = frozenset(range(0x01, 0x10)) | frozenset(range(0x80, 0x100))
_RECORD_HEAD = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<HIQQ")
_CHUNK_HEAD = struct.Struct("<QQQII")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_COMPRESSIONS = (b"", b"zstd", b"lz4")


class _Damaged(Exception):
    pass


def _chunk_layout(buf, pos: int, size: int):
    """``(start_ns, end_ns, uncompressed_size, crc, compression, records_offset, records_length)`` of a chunk record at
    ``pos`` whose header is consistent with its length, or None."""
    if pos + 9 + 40 > size:
        return None
    op, length = _RECORD_HEAD.unpack_from(buf, pos)
    if op != _OP_CHUNK or length < 40 or pos + 9 + length > size:
        return None
    start, end, usize, crc, clen = _CHUNK_HEAD.unpack_from(buf, pos + 9)
    if clen > 4:
        return None
    q = pos + 9 + _CHUNK_HEAD.size
    kind = bytes(buf[q:q + clen])
    if kind not in _COMPRESSIONS:
        return None
    (rlen,) = _U64.unpack_from(buf, q + clen)
    if rlen != length - 40 - clen:
        return None
    return start, end, usize, crc, kind.decode(), q + clen + 8, rlen


def _plausible(buf, p: int, op: int, size: int) -> bool:
    """Whether a record of opcode ``op`` plausibly starts at ``p`` (resynchronisation after a damaged region)."""
    if p + 9 > size:
        return False
    _, length = _RECORD_HEAD.unpack_from(buf, p)
    if p + 9 + length > size:
        return False
    if op == _OP_CHUNK:
        return _chunk_layout(buf, p, size) is not None
    if op == _OP_METADATA:
        if length < 8:
            return False
        (n,) = _U32.unpack_from(buf, p + 9)
        if 8 + n > length:
            return False
        try:
            bytes(buf[p + 13:p + 13 + n]).decode()
        except UnicodeDecodeError:
            return False
        (m,) = _U32.unpack_from(buf, p + 13 + n)
        return 8 + n + m == length
    if op == _OP_DATA_END:
        q = p + 13
        return length == 4 and (q == size or (q + 9 <= size and buf[q] in _KNOWN_OPS
                                              and q + 9 + _RECORD_HEAD.unpack_from(buf, q)[1] <= size))
    if op == _OP_FOOTER:
        return length == 20 and p + 29 + 8 == size and bytes(buf[size - 8:size]) == _MAGIC
    return False


def _resync(buf, start: int, size: int) -> int | None:
    """The first offset ≥ ``start`` where a chunk, metadata, data-end or footer record plausibly starts, or None."""
    ops = (_OP_CHUNK, _OP_METADATA, _OP_DATA_END, _OP_FOOTER)
    nxt = {op: buf.find(bytes((op,)), start) for op in ops}
    while True:
        live = [(p, op) for op, p in nxt.items() if p >= 0]
        if not live:
            return None
        p, op = min(live)
        if _plausible(buf, p, op, size):
            return p
        nxt[op] = buf.find(bytes((op,)), p + 1)


def _records(path, contents: LogContents) -> Iterator:
    """Message records of a (possibly unfinished or damaged) MCAP file in file order.

    A sequential reader of the MCAP record framing (opcode, length, body): message records (top level or inside
    chunks) are unpacked with one ``struct.unpack_from`` each and yielded as :class:`RawMessage`; schemas, channels,
    metadata, the header and the summary's statistics are parsed with mcap's record classes. mcap's ``StreamReader``
    builds every record through its field-by-field stream (and parses the message indexes it then drops).

    Integrity: a chunk is used only when its records decompress and match the chunk's CRC (a CRC of 0, "not computed",
    is trusted) and parse whole; then its schemas and channels are registered and its messages yielded. A chunk that
    fails is skipped as a :class:`Damage` (its messages counted from the message index records after it), and reading
    goes on after it. A record whose framing does not hold (an unknown opcode, a length beyond the file) starts a
    damaged region that ends at the next plausible chunk, metadata, data-end or footer record (:func:`_resync`); with
    none left, the rest of the file is a cut tail (``contents.tail_cut``, ``contents.error``). Messages on a channel no
    record defines are counted in ``contents.unknown_channels`` and not yielded.
    """
    import mmap

    f = _open(path)
    contents.file_size = size = Path(path).stat().st_size
    if size <= 8:
        f.close()
        return
    buf = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    try:
        yield from _RecordScan(buf, size, contents).messages()
    finally:
        buf.close()
        f.close()


class _RecordScan:
    """One sequential pass of :func:`_records` over the bytes ``buf`` (``size`` bytes), filling ``contents``."""

    def __init__(self, buf, size: int, contents: LogContents):
        self.buf, self.size, self.contents = buf, size, contents
        self.decompressors: dict = {}
        self.lost_counts: list | None = None          # message index counts of the damaged chunk just skipped

    @staticmethod
    def parse(cls, body):
        from io import BytesIO

        from mcap.data_stream import ReadDataStream

        return cls.read(ReadDataStream(BytesIO(body)))

    def decompress(self, kind: str, data, usize: int) -> bytes:
        if kind == "":
            return bytes(data)
        if kind == "zstd":
            d = self.decompressors.get(kind)
            if d is None:
                import zstandard

                d = self.decompressors[kind] = zstandard.ZstdDecompressor()
            return d.decompress(data, max_output_size=usize)
        import lz4.frame

        return lz4.frame.decompress(data)

    def chunk_messages(self, kind: str, view, usize: int, crc: int) -> list:
        """The messages of a chunk's records on known channels, checked whole before any is used: its schemas and
        channels are registered, and messages on channels no record defines counted, only when the whole chunk parses."""
        import zlib

        from mcap.records import Channel, Schema

        contents = self.contents
        try:
            data = self.decompress(kind, view, usize)
        except Exception as err:  # zstd/lz4 errors on damaged data
            raise _Damaged(f"{kind} data do not decompress ({type(err).__name__})") from None
        if crc:
            got = zlib.crc32(data)
            if got != crc:
                raise _Damaged(f"CRC mismatch (records {got:08x}, chunk header {crc:08x})")
        elif len(data) != usize:
            raise _Damaged(f"{len(data)} bytes of records, the chunk header says {usize}")
        head, msg_head, parse = _RECORD_HEAD.unpack_from, _MESSAGE_HEAD.unpack_from, self.parse
        out = []
        append = out.append
        known = dict(contents.channels)         # this chunk's channels join these once the chunk has parsed whole
        schemas: dict = {}
        missing: dict[int, int] = {}
        p, n = 0, len(data)
        try:
            while p < n:
                if p + 9 > n:
                    raise _Damaged("a record inside the chunk is cut short")
                op, length = head(data, p)
                b, e = p + 9, p + 9 + length
                if e > n:
                    raise _Damaged("a record inside the chunk is cut short")
                if op == _OP_MESSAGE:
                    if length < 22:
                        raise _Damaged("a message record inside the chunk is too short")
                    cid, seq, lt, pt = msg_head(data, b)
                    if cid in known:
                        append(RawMessage(cid, seq, lt, pt, data[b + 22:e]))
                    else:
                        missing[cid] = missing.get(cid, 0) + 1
                elif op == _OP_CHANNEL:
                    rec = parse(Channel, data[b:e])
                    known[rec.id] = rec
                elif op == _OP_SCHEMA:
                    rec = parse(Schema, data[b:e])
                    schemas[rec.id] = rec
                p = e
        except _Damaged:
            raise
        except Exception as err:  # a schema or channel record that does not parse
            raise _Damaged(f"a schema or channel record does not parse ({type(err).__name__})") from None
        contents.schemas.update(schemas)
        contents.channels.update(known)
        unknown = contents.unknown_channels
        for cid, k in missing.items():
            unknown[cid] = unknown.get(cid, 0) + k
        return out

    def damaged(self, offset: int, length: int, reason: str, start=None, end=None, messages=None) -> None:
        ok_times = start is not None and end is not None and start <= end
        self.contents.damage.append(Damage(offset, length, reason, messages, start if ok_times else None, end if ok_times else None))

    def framing_broken(self, pos: int, what: str, tail: str) -> int | None:
        """A damaged region from ``pos`` to the next plausible record (returns its offset), or a cut tail (None)."""
        nxt = _resync(self.buf, pos + 1, self.size)
        if nxt is None:
            self.contents.tail_cut = self.size - pos
            self.contents.error = tail
            return None
        self.damaged(pos, nxt - pos, f"{what}: {nxt - pos} bytes skipped to the record at byte {nxt}")
        return nxt

    def close_lost_count(self) -> None:
        """The damaged chunk just skipped gets the message count of the message index records that followed it."""
        if self.lost_counts is not None:
            d = self.contents.damage[-1]
            self.contents.damage[-1] = Damage(d.offset, d.length, d.reason, sum(self.lost_counts) if self.lost_counts else None,
                                              d.start_ns, d.end_ns)
        self.lost_counts = None

    def parse_record(self, op: int, pos: int, body) -> None:
        """A schema, channel, metadata, header or statistics record outside a chunk into ``contents``."""
        from mcap.records import Channel, Header, Metadata, Schema, Statistics

        contents = self.contents
        try:
            if op == _OP_METADATA:
                rec = self.parse(Metadata, body)
                contents.metadata[rec.name] = dict(rec.metadata)
            elif op == _OP_HEADER:
                contents.header_library = self.parse(Header, body).library
            elif op == _OP_STATISTICS:
                contents.statistics = self.parse(Statistics, body)
            elif op == _OP_SCHEMA:
                rec = self.parse(Schema, body)
                contents.schemas[rec.id] = rec
            elif op == _OP_CHANNEL:
                rec = self.parse(Channel, body)
                contents.channels[rec.id] = rec
        except Exception as err:  # a record that does not parse: mcap raises struct, Unicode and its own errors
            self.damaged(pos, 9 + len(body), f"record 0x{op:02x} at byte {pos} does not parse ({type(err).__name__})")

    def chunk(self, pos: int, e: int) -> list | int | None:
        """The messages of the chunk record at ``pos`` (ending at ``e``): a list (empty when the chunk is damaged), or
        where reading goes on after an inconsistent chunk header (an offset, None: nowhere)."""
        lay = _chunk_layout(self.buf, pos, self.size)
        if lay is None:
            return self.framing_broken(pos, f"chunk at byte {pos} has an inconsistent header",
                                       f"chunk at byte {pos} cut short or inconsistent, no complete record after it")
        start, end, usize, crc, kind, q, rlen = lay
        try:
            msgs = self.chunk_messages(kind, self.buf[q:q + rlen], usize, crc)
        except _Damaged as err:
            self.damaged(pos, e - pos, f"chunk at byte {pos}: {err}", start, end)
            self.lost_counts = []
            return []
        self.contents.messages += len(msgs)
        return msgs

    def messages(self) -> Iterator:
        """The records from byte 8 in file order: messages yielded, the others into ``contents``."""
        buf, size, contents = self.buf, self.size, self.contents
        head, msg_head = _RECORD_HEAD.unpack_from, _MESSAGE_HEAD.unpack_from
        channels, unknown = contents.channels, contents.unknown_channels
        pos = 8
        while pos < size:
            if pos + 9 > size:
                contents.tail_cut = size - pos
                contents.error = f"record header cut short at byte {pos}"
                break
            op, length = head(buf, pos)
            b, e = pos + 9, pos + 9 + length
            if op not in _KNOWN_OPS or e > size:
                nxt = self.framing_broken(pos, f"record framing broken at byte {pos} (opcode 0x{op:02x}, length {length})",
                                          f"record at byte {pos} cut short ({size - b} of {length} bytes)" if op in _KNOWN_OPS
                                          else f"no record at byte {pos} (opcode 0x{op:02x}) nor after it")
                self.lost_counts = None
                if nxt is None:
                    break
                pos = contents.bytes_read = nxt
                continue
            if op == _OP_MESSAGE_INDEX:
                if self.lost_counts is not None and length >= 6:
                    self.lost_counts.append(_U32.unpack_from(buf, b + 2)[0] // 16)
            else:
                self.close_lost_count()
            if op == _OP_CHUNK:
                got = self.chunk(pos, e)
                if not isinstance(got, list):
                    if got is None:
                        break
                    pos = contents.bytes_read = got
                    continue
                yield from got
            elif op == _OP_MESSAGE:
                if length < 22:
                    self.damaged(pos, e - pos, f"message record at byte {pos} too short")
                else:
                    cid, seq, lt, pt = msg_head(buf, b)
                    if cid in channels:
                        contents.messages += 1
                        yield RawMessage(cid, seq, lt, pt, bytes(buf[b + 22:e]))
                    else:
                        unknown[cid] = unknown.get(cid, 0) + 1
            elif op in (_OP_SCHEMA, _OP_CHANNEL, _OP_METADATA, _OP_HEADER, _OP_STATISTICS):
                self.parse_record(op, pos, buf[b:e])
            elif op == _OP_FOOTER:
                contents.complete = True
            pos = e
            contents.bytes_read = pos
            if contents.complete:
                break
        self.close_lost_count()


class Decoder:
    """Decodes messages by schema: JSON → dict, Foxglove protobuf → message, anything else → bytes."""

    def __init__(self, contents: LogContents):
        self.contents = contents
        self._by_channel: dict[int, tuple[str, object]] = {}

    def topic(self, channel_id: int) -> str:
        return self.contents.channels[channel_id].topic

    def decode(self, msg):
        entry = self._by_channel.get(msg.channel_id)
        if entry is None:
            ch = self.contents.channels[msg.channel_id]
            schema = self.contents.schemas.get(ch.schema_id)
            name = schema.name if schema is not None else ""
            if ch.message_encoding == "json":
                fn = orjson.loads
            elif ch.message_encoding == "protobuf" and name in PROTO_SCHEMAS:
                fn = proto_class(name).FromString
            else:
                fn = bytes
            entry = (ch.topic, fn)
            self._by_channel[msg.channel_id] = entry
        return entry[1](msg.data)


def iter_messages(path, topics: Iterable[str] | None = None, contents: LogContents | None = None) -> Iterator[tuple[str, int, object]]:
    """``(topic, log_time_ns, decoded)`` of every message in file order; works on unfinished and damaged files.

    Pass ``contents`` (a :class:`LogContents`) to get the metadata, channels, completeness and
    :meth:`~LogContents.integrity` after iterating. Damaged chunks are skipped (see :func:`_records`); a message that
    does not decode by its schema is skipped and counted in ``contents.undecodable``.
    """
    contents = LogContents() if contents is None else contents
    dec = Decoder(contents)
    wanted = None if topics is None else set(topics)
    channels = contents.channels
    for msg in _records(path, contents):
        topic = channels[msg.channel_id].topic
        if wanted is None or topic in wanted:
            try:
                m = dec.decode(msg)
            except Exception:  # orjson, protobuf DecodeError: the record's bytes are not a message of its schema
                contents.undecodable[topic] = contents.undecodable.get(topic, 0) + 1
                continue
            yield topic, msg.log_time, m


def read_metadata(path) -> dict[str, dict[str, str]]:
    """Metadata records of a log (name → key → value)."""
    contents = LogContents()
    for _ in iter_messages(path, topics=(), contents=contents):
        pass
    return contents.metadata


def log_info(path) -> dict:
    """Channels (schema, encoding, message count, first/last time), metadata, time span, completeness, integrity."""
    contents = LogContents()
    stats: dict[int, list] = {}
    for msg in _records(path, contents):
        s = stats.get(msg.channel_id)
        if s is None:
            stats[msg.channel_id] = [1, msg.log_time, msg.log_time]
        else:
            s[0] += 1
            s[1] = min(s[1], msg.log_time)
            s[2] = max(s[2], msg.log_time)
    channels = []
    for cid, ch in sorted(contents.channels.items()):
        n, t0, t1 = stats.get(cid, [0, None, None])
        schema = contents.schemas.get(ch.schema_id)
        channels.append({"topic": ch.topic, "schema": schema.name if schema else "", "encoding": ch.message_encoding,
                         "messages": n, "start_ns": t0, "end_ns": t1})
    starts = [c["start_ns"] for c in channels if c["messages"]]
    ends = [c["end_ns"] for c in channels if c["messages"]]
    integrity = contents.integrity()
    return {
        "path": str(path),
        "complete": contents.complete,
        "partial": integrity.partial,
        "stopped_at": contents.error or None,
        "bytes": contents.file_size,
        "bytes_readable": contents.bytes_read,
        "library": contents.header_library,
        "messages": sum(c["messages"] for c in channels),
        "start_ns": min(starts) if starts else None,
        "end_ns": max(ends) if ends else None,
        "duration_s": (max(ends) - min(starts)) * 1e-9 if starts else 0.0,
        "channels": channels,
        "metadata": contents.metadata,
        "integrity": integrity.to_dict(),
    }


def format_info(info: dict) -> str:
    """The ``flightsamp log info`` text."""
    integ = info.get("integrity") or {}
    state = ("complete" if info["complete"] else "UNFINISHED (no footer; run flightsamp log recover)")
    if integ.get("damage") or integ.get("unknown_channels") or integ.get("undecodable"):
        state += ", DAMAGED"
    lines = [f"{info['path']}: {state}, {info['messages']} messages, {info['duration_s']:.3f} s, {info['bytes']} bytes"]
    if integ.get("partial"):
        lines.append(f"PARTIAL: {integ['summary']}")
    for d in integ.get("damage", []):
        lines.append(f"damaged: {d['reason']}" + ("" if d["messages"] is None else f" ({d['messages']} messages)"))
    if info["start_ns"] is not None:
        t0 = info["start_ns"]
        lines.append(f"time span: {t0} .. {info['end_ns']} ns ({time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime(t0 * 1e-9))} UTC if Unix time)")
    for name, md in info["metadata"].items():
        for k, v in md.items():
            lines.append(f"metadata {name}.{k} = {v if len(v) <= 100 else v[:97] + '...'}")
    w = max([len(c["topic"]) for c in info["channels"]] + [5])
    lines.append(f"{'topic':<{w}}  {'schema':<28} {'enc':<8} {'messages':>9} {'span s':>9} {'rate Hz':>9}")
    for c in info["channels"]:
        span = (c["end_ns"] - c["start_ns"]) * 1e-9 if c["messages"] else 0.0
        rate = (c["messages"] - 1) / span if span > 0 else 0.0
        lines.append(f"{c['topic']:<{w}}  {c['schema']:<28} {c['encoding']:<8} {c['messages']:>9} {span:>9.3f} {rate:>9.1f}")
    return "\n".join(lines)
