"""Damaged MCAP logs: chunk CRCs checked, reading resynchronised after a bad chunk, recover drops and marks the damage,
and the commands that judge or replay a log refuse a partial one (exit 1) unless told ``--allow-partial``.

Every damaged file is built here from an intact one: a byte flipped inside a chunk's records, a chunk's opcode or
length overwritten, a message's channel id changed, the file cut. Expected messages come from mcap's own reader of the
intact file, chunk by chunk.
"""

from __future__ import annotations

import argparse
import io
import json
import struct

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader, breakup_chunk

from flightsamp.cli import conformance, import_genom, import_ulog, log, replay, review
from flightsamp.logs.flight import Flight, Series, read_flight, write_flight
from flightsamp.logs.mcap_reader import RECOVER_METADATA, LogContents, LogError, _records, iter_messages, log_info
from flightsamp.logs.mcap_recover import recover_log
from flightsamp.trajectory import hover

T0 = 1_700_000_000_000_000_000
N = 1390                      # 13.9 s at 100 Hz, as the flight of the issue


def run(*argv):
    from flightsamp.cli.calibrate import add_calibrate_parser, run_calibrate

    p = argparse.ArgumentParser(prog="flightsamp")
    sub = p.add_subparsers(dest="command")
    for command in (log, import_genom, import_ulog, review, conformance, replay):
        command.add_parser(sub)
    add_calibrate_parser(sub)
    args = p.parse_args([str(a) for a in argv])
    return run_calibrate(args) if args.command == "calibrate" else args.func(args)


def _flight() -> Flight:
    """A 13.9 s hover at (0, 0, 1) with its plan tubes (5 cm), mocap and state 1-3 cm off the nominal."""
    dt = 0.01
    t = np.arange(N) * dt
    pos = np.column_stack([0.01 * np.sin(t), 0.02 * np.cos(0.5 * t), 1.0 + 0.03 * np.sin(2 * t)])
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (N, 1))
    q_n = np.zeros((N, 13))
    q_n[:, 2], q_n[:, 6] = 1.0, 1.0
    r_q = np.full((N, 13), 0.05)
    zeros = np.zeros((N, 3))
    return Flight(name="hover", epoch_ns=T0, desired=hover([0, 0, 1], N, dt), plan={"q_n": q_n, "r_q": r_q},
                  mocap=Series(t + 0.002, {"pos": pos, "quat": quat}),
                  state=Series(t, {"pos": pos, "vel": zeros, "quat": quat, "omega": zeros}))


@pytest.fixture(scope="module", params=["none", "zstd"])
def intact(request, tmp_path_factory):
    path = tmp_path_factory.mktemp("integrity") / f"flight-{request.param}.mcap"
    write_flight(_flight(), path, source="test", chunk_size=16384, compression=request.param)
    return path


def _chunks(path):
    """(chunk index, [(topic, log_time)] of its messages) in file order, read with mcap's own reader."""
    data = path.read_bytes()
    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
    out = []
    for ci in sorted(s.chunk_indexes, key=lambda c: c.chunk_start_offset):
        chunk = next(iter(StreamReader(io.BytesIO(data[ci.chunk_start_offset:ci.chunk_start_offset + ci.chunk_length]),
                                       skip_magic=True, emit_chunks=True).records))
        msgs = [(s.channels[r.channel_id].topic, r.log_time) for r in breakup_chunk(chunk, validate_crc=True) if isinstance(r, Message)]
        out.append((ci, msgs))
    return out


def _records_start(data: bytes, offset: int) -> int:
    clen = struct.unpack_from("<I", data, offset + 9 + 28)[0]
    return offset + 9 + 32 + clen + 8


def _read(path):
    """(topic, log_time) of every message read, and the reading's LogContents."""
    contents = LogContents()
    got = [(topic, t) for topic, t, _ in iter_messages(path, contents=contents)]
    return got, contents


def _damaged(intact, tmp_path, k: int, how: str):
    """A copy of ``intact`` with chunk ``k`` damaged ``how``; returns (path, expected messages, lost messages)."""
    chunks = _chunks(intact)
    data = bytearray(intact.read_bytes())
    ci, lost = chunks[k]
    o = ci.chunk_start_offset
    if how == "flip":                               # one byte inside the chunk's (compressed) records
        q = _records_start(data, o)
        data[q + (o + ci.chunk_length - q) // 2] ^= 0x10
    elif how == "opcode":
        data[o] = 0x66
    elif how == "length":
        data[o + 1:o + 9] = struct.pack("<Q", 1 << 40)
    out = tmp_path / f"{how}.mcap"
    out.write_bytes(bytes(data))
    expected = [m for i, (_, msgs) in enumerate(chunks) if i != k for m in msgs]
    return out, expected, lost


@pytest.mark.parametrize("how", ["flip", "opcode", "length"])
def test_reading_skips_the_damaged_chunk_and_goes_on(intact, tmp_path, how):
    chunks = _chunks(intact)
    total = sum(len(m) for _, m in chunks)
    assert len(chunks) > 20 and total == 4 * N + 1          # /state, /state/pose, /tf, /mocap/pose; /plan
    bad, expected, lost = _damaged(intact, tmp_path, 3, how)
    got, contents = _read(bad)
    assert got == expected and len(got) == total - len(lost)
    integ = contents.integrity()
    assert integ.partial and integ.complete and integ.messages_lost == len(lost) and len(integ.damage) == 1
    d = integ.damage[0]
    assert d.offset == chunks[3][0].chunk_start_offset
    if how == "flip":
        assert d.messages == len(lost) and d.start_ns == chunks[3][0].message_start_time
        assert "CRC mismatch" in d.reason or "decompress" in d.reason
    else:
        assert "framing" in d.reason and d.offset + d.length == chunks[4][0].chunk_start_offset
    assert f"{len(lost)} of {total} messages lost" in integ.summary()
    info = log_info(bad)
    assert info["partial"] and info["messages"] == total - len(lost)
    if how == "flip":
        import zstandard
        from mcap.stream_reader import CRCValidationError

        with open(bad, "rb") as f, pytest.raises((CRCValidationError, zstandard.ZstdError)):   # mcap's reader refuses it too
            for _ in make_reader(f, validate_crcs=True).iter_messages():
                pass


def test_recover_drops_and_marks_the_damaged_chunk(intact, tmp_path):
    bad, expected, lost = _damaged(intact, tmp_path, 5, "flip")
    fixed = tmp_path / "fixed.mcap"
    res = recover_log(bad, fixed)
    assert res["messages"] == len(expected) and res["integrity"]["messages_lost"] == len(lost)
    with open(fixed, "rb") as f:                           # mcap's reader accepts the output, CRCs checked
        r = make_reader(f, validate_crcs=True)
        got = [(ch.topic, m.log_time) for _, ch, m in r.iter_messages(log_time_order=False)]
        mark = {m.name: m.metadata for m in r.iter_metadata()}[RECOVER_METADATA]
    assert got == expected, "the damaged chunk's messages are dropped, not rewritten with fresh CRCs"
    assert mark["partial"] == "true" and mark["messages_lost"] == str(len(lost)) and "CRC" in mark["summary"] + mark["damage"]
    again, contents = _read(fixed)
    integ = contents.integrity()
    assert again == expected and integ.partial and integ.messages_lost == len(lost)
    assert "written by flightsamp log recover" in integ.summary()
    # the recovered file is still judged partial: the mark cannot be laundered by recovering it once more
    assert run("conformance", fixed) == 1
    twice = tmp_path / "twice.mcap"
    recover_log(fixed, twice)
    integ = _read(twice)[1].integrity()
    assert integ.messages_lost == len(lost) and integ.recovered["input"] == str(bad)
    # an intact log recovers unmarked
    recover_log(intact, tmp_path / "clean.mcap")
    assert not _read(tmp_path / "clean.mcap")[1].integrity().partial


def test_an_unfinished_file_counts_what_its_message_indexes_say(intact, tmp_path):
    chunks = _chunks(intact)
    bad, expected, lost = _damaged(intact, tmp_path, 2, "flip")
    last = chunks[-1][0]
    cut = tmp_path / "unfinished.mcap"                     # no summary, no footer: the writer was killed after a flush
    cut.write_bytes(bad.read_bytes()[:last.chunk_start_offset + last.chunk_length + last.message_index_length])
    got, contents = _read(cut)
    assert got == expected
    integ = contents.integrity()
    assert not integ.complete and integ.tail_cut_bytes == 0
    assert integ.messages_lost == len(lost) == integ.damage[0].messages
    # cut inside a chunk: the chunks before it, and the rest of the file is a cut tail
    j = len(chunks) - 4
    mid = tmp_path / "truncated.mcap"
    mid.write_bytes(intact.read_bytes()[:chunks[j][0].chunk_start_offset + chunks[j][0].chunk_length // 2])
    got, contents = _read(mid)
    assert got == [m for _, msgs in chunks[:j] for m in msgs]
    integ = contents.integrity()
    assert integ.partial and integ.tail_cut_bytes > 0 and integ.messages_lost is None and not integ.damage
    assert "unfinished" in integ.summary()


def test_commands_refuse_a_partial_log_unless_allowed(intact, tmp_path, capsys):
    bad, expected, lost = _damaged(intact, tmp_path, 4, "flip")
    total = len(expected) + len(lost)
    capsys.readouterr()
    for argv in (("conformance", bad), ("review", bad, "-o", tmp_path / "r.rrd"), ("replay", bad, "--speed", "max"),
                 ("calibrate", bad, "--json", tmp_path / "ranges.json")):
        assert run(*argv) == 1, argv
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "partial log" in err and f"{len(lost)} of {total} messages lost" in err, err
        assert "--allow-partial" in err
    assert not (tmp_path / "r.rrd").exists() and not (tmp_path / "ranges.json").exists()
    out = tmp_path / "c.json"
    assert run("conformance", bad, "--allow-partial", "--json", out) == 0
    captured = capsys.readouterr()
    assert "warning" in captured.err and "PARTIAL LOG" in captured.out
    d = json.loads(out.read_text())
    n_mocap = sum(1 for topic, _ in expected if topic == "/mocap/pose")
    assert d["log_integrity"]["partial"] and d["log_integrity"]["messages_lost"] == len(lost)
    assert d["n_samples"] == n_mocap - 1 < N               # the last pose (2 ms after the last desired sample) is outside
    assert run("conformance", intact, "--json", out) == 0   # an intact log as before
    assert not json.loads(out.read_text())["log_integrity"]["partial"]
    # a truncated log (cut inside a chunk) is partial too
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(intact.read_bytes()[: intact.stat().st_size // 2])
    assert run("conformance", cut) == 1
    assert "unfinished" in capsys.readouterr().err
    assert run("conformance", cut, "--allow-partial") == 0


def test_review_says_partial_only_of_a_partial_log(intact, tmp_path, monkeypatch):
    """The review's text names a partial log (with --allow-partial), not an intact one that records a plan hash."""
    import flightsamp.logs.review as rv

    texts = []
    monkeypatch.setattr(rv, "write_review", lambda inp, out, **kw: texts.append(inp.text) or {"bytes": 0, "columns": 0})
    hashed = tmp_path / "hashed.mcap"
    write_flight(_flight(), hashed, source="test", metadata={"plan_hash": "abc123"})
    bad, _, _ = _damaged(intact, tmp_path, 4, "flip")
    assert run("review", hashed, "-o", tmp_path / "a.rrd") == 0
    assert run("review", bad, "-o", tmp_path / "b.rrd", "--allow-partial") == 0
    assert "plan hash `abc123`" in texts[0] and "Partial log" not in texts[0]
    assert "Partial log" in texts[1]


def test_a_corrupted_channel_id_is_named(tmp_path, capsys):
    path = tmp_path / "plain.mcap"
    write_flight(_flight(), path, source="test", chunk_size=16384, compression="none")
    chunks = _chunks(path)
    ci, msgs = chunks[6]
    data = bytearray(path.read_bytes())
    p = _records_start(data, ci.chunk_start_offset)
    while data[p] != 0x05:                                # the chunk's first message record
        p += 9 + struct.unpack_from("<Q", data, p + 1)[0]
    data[p + 9:p + 11] = struct.pack("<H", 999)
    crc_kept = tmp_path / "channel-crc.mcap"
    crc_kept.write_bytes(bytes(data))
    data[ci.chunk_start_offset + 9 + 24:ci.chunk_start_offset + 9 + 28] = b"\0\0\0\0"   # CRC 0: "not computed"
    no_crc = tmp_path / "channel-nocrc.mcap"
    no_crc.write_bytes(bytes(data))
    total = sum(len(m) for _, m in chunks)

    got, contents = _read(crc_kept)                       # the chunk's CRC catches it: the chunk is skipped
    assert len(got) == total - len(msgs) and "CRC mismatch" in contents.integrity().damage[0].reason
    got, contents = _read(no_crc)                         # without a CRC: that one message is skipped and named
    integ = contents.integrity()
    assert len(got) == total - 1 and integ.unknown_channels == {999: 1} and integ.messages_lost == 1
    capsys.readouterr()
    assert run("review", no_crc, "-o", tmp_path / "r.rrd") == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "1 messages on channel id 999, which no channel record defines" in err, err
    assert read_flight(no_crc).integrity.partial


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """A 2 s flight in chunks of 4 kB (zstd), and its messages as mcap's reader gives them."""
    f = _flight()
    n = 200
    cut = lambda s: Series(s.time_s[:n], {k: v[:n] for k, v in s.fields.items()})   # noqa: E731
    flight = Flight(name="small", epoch_ns=T0, desired=hover([0, 0, 1], n, 0.01),
                    plan={"q_n": f.plan["q_n"][:n], "r_q": f.plan["r_q"][:n]}, mocap=cut(f.mocap), state=cut(f.state),
                    events=[(0.5, "INFO", "armed")])
    path = tmp_path_factory.mktemp("small") / "small.mcap"
    write_flight(flight, path, chunk_size=4096)
    with open(path, "rb") as fh:
        original = {(ch.topic, m.log_time, bytes(m.data)) for _, ch, m in make_reader(fh).iter_messages()}
    return path.read_bytes(), original


def test_damage_anywhere_is_never_read_as_data(small, tmp_path_factory):
    """Property: whatever bytes are overwritten or cut, reading raises nothing but LogError, yields only messages of the
    original, byte for byte, says the log is partial when it lost any, and recover writes a file mcap's reader
    accepts with its CRCs checked."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    data, original = small
    tmp = tmp_path_factory.mktemp("prop")

    @settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
    @given(st.integers(8, len(data) - 1), st.binary(min_size=1, max_size=8), st.booleans())
    def check(at, junk, truncate):
        b = bytearray(data)
        if truncate:
            b = b[:at]
        else:
            b[at:at + len(junk)] = junk
        path = tmp / "x.mcap"
        path.write_bytes(bytes(b))
        contents = LogContents()
        try:
            decoded = list(iter_messages(path, contents=contents))
        except LogError:                                 # the magic overwritten: "not an MCAP file"
            return
        raw_contents = LogContents()
        raw = [(raw_contents.channels[m.channel_id].topic, m.log_time, bytes(m.data)) for m in _records(path, raw_contents)]
        assert set(raw) <= original and len(decoded) <= len(raw)
        if len(raw) < len(original):
            assert contents.integrity().partial
        recover_log(path, tmp / "y.mcap")
        with open(tmp / "y.mcap", "rb") as fh:
            assert {(ch.topic, m.log_time, bytes(m.data)) for _, ch, m in make_reader(fh, validate_crcs=True).iter_messages()} == set(raw)

    check()


def test_a_damaged_footer_loses_nothing(intact, tmp_path):
    """The summary's statistics were read before the footer: every message is there, the log is whole."""
    data = bytearray(intact.read_bytes())
    data[-8 - 29] = 0x77                                   # the footer's opcode
    bad = tmp_path / "footer.mcap"
    bad.write_bytes(bytes(data))
    got, contents = _read(bad)
    assert got == [m for _, msgs in _chunks(intact) for m in msgs]
    integ = contents.integrity()
    assert not integ.complete and integ.finished and integ.messages_lost == 0 and not integ.partial
