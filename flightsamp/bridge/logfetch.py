"""Download a flight log from the vehicle over MAVLink's log protocol (``flightsamp log fetch``).

The LOG_* messages of MAVLink's common set (PX4 serves them from its log folder, ``mavlink_log_handler``):

1. ``LOG_REQUEST_LIST(start 0, end 0xFFFF)`` → one ``LOG_ENTRY(id, num_logs, last_log_num, time_utc, size)`` per log
   (:func:`list_logs`; asked again when an answer is missing);
2. ``LOG_REQUEST_DATA(id, ofs 0, count 0xFFFFFFFF)`` → ``LOG_DATA(id, ofs, count, data[90])`` packets, 90 bytes each;
   every packet is placed at its offset, so order does not matter; packets lost on the way leave holes, found when the
   range's last packet came or the stream went quiet (``idle_s``), and asked for again one range at a time (holes closer than
   :data:`MERGE_PACKETS` in one range; ``LOG_REQUEST_DATA(id, ofs, count)``) until the file is whole (:func:`fetch_log`);
   a round without any new byte counts against ``max_rounds``;
3. ``LOG_REQUEST_END`` ends the transfer (also on failure).

The file is written only when every byte arrived (to a temporary name, then renamed). Time: ``recv(timeout_s)`` gives
the messages that arrived (default ``link.recv``) and ``clock()`` the time in s (default ``time.monotonic``); a lockstep
test passes its own, which advance the simulated vehicle.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from flightsamp.bridge.link import mavlink

LOG_DATA_BYTES = 90
ALL = 0xFFFFFFFF
LIST_ALL_END = 0xFFFF
#: Holes closer than this many packets are asked for in one range (its packets already held come again as duplicates):
#: the vehicle serves one transfer at a time, so each range costs a round trip, and a lossy link leaves many small holes.
MERGE_PACKETS = 64


class LogFetchError(RuntimeError):
    """The vehicle did not give the log (no answer, no such log, the transfer stalled); one line."""


@dataclass(frozen=True)
class LogEntry:
    """One log on the vehicle: ``id``, ``size`` (bytes), ``time_utc`` (s since the Unix epoch, 0: unknown)."""

    id: int
    size: int
    time_utc: int


@dataclass
class FetchResult:
    """A finished download: ``path`` written, ``entry``, ``packets`` (LOG_DATA accepted), ``duplicates`` (packets of bytes
    already held), ``rerequests`` (LOG_REQUEST_DATA for missing ranges), ``rounds``, ``duration_s``."""

    path: str
    entry: LogEntry
    packets: int = 0
    duplicates: int = 0
    rerequests: int = 0
    rounds: int = 0
    duration_s: float = 0.0
    requests: list = field(default_factory=list)   # (ofs, count) of every LOG_REQUEST_DATA sent


class _Io:
    def __init__(self, link, target: tuple[int, int], recv, clock):
        self.link, self.target = link, target
        self.recv = recv or link.recv
        self.clock = clock or time.monotonic

    def send(self, msg) -> None:
        self.link.send(msg)


def find_autopilot(link, timeout_s: float = 5.0, recv=None, clock=None) -> tuple[int, int]:
    """(system id, component id) of the first autopilot HEARTBEAT (autopilot field not MAV_AUTOPILOT_INVALID). Our own
    HEARTBEAT (a ground station's) goes out every second meanwhile: PX4 sends to the first peer it hears from."""
    recv, clock = recv or link.recv, clock or time.monotonic
    t_end = clock() + timeout_s
    t_hb = -math.inf
    while clock() < t_end:
        if clock() - t_hb >= 1.0:
            t_hb = clock()
            link.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        for m in recv(0.1):
            if m.get_type() == "HEARTBEAT" and m.autopilot != mavlink.MAV_AUTOPILOT_INVALID:
                return m.get_srcSystem(), m.get_srcComponent()
    raise LogFetchError(f"no autopilot HEARTBEAT within {timeout_s:g} s")


def list_logs(link, target: tuple[int, int] = (1, 1), *, timeout_s: float = 3.0, attempts: int = 3, recv=None, clock=None) -> list[LogEntry]:
    """The vehicle's logs (LOG_REQUEST_LIST → LOG_ENTRY), by id; ``[]`` when it has none. The request is sent again
    (``attempts`` in all) while entries are missing after ``timeout_s``."""
    io = _Io(link, target, recv, clock)
    entries: dict[int, LogEntry] = {}
    expected = None
    for _ in range(attempts):
        io.send(mavlink.MAVLink_log_request_list_message(*target, 0, LIST_ALL_END))
        t_end = io.clock() + timeout_s
        while io.clock() < t_end:
            for m in io.recv(0.05):
                if m.get_type() != "LOG_ENTRY" or m.get_srcSystem() != target[0]:
                    continue
                expected = m.num_logs
                if m.num_logs > 0:
                    entries[m.id] = LogEntry(id=m.id, size=m.size, time_utc=m.time_utc)
            if expected is not None and len(entries) >= expected:
                return [entries[k] for k in sorted(entries)]
    if expected is None:
        raise LogFetchError(f"no LOG_ENTRY answer to LOG_REQUEST_LIST ({attempts} requests, {timeout_s:g} s each)")
    raise LogFetchError(f"the vehicle listed {expected} logs but only {len(entries)} entries arrived ({attempts} requests)")


def _missing(have: bytearray, size: int, merge: int = MERGE_PACKETS) -> list[tuple[int, int]]:
    """Byte ranges (ofs, count) to ask for again, from the per-packet flags ``have`` (packet k: bytes 90 k …): every
    missing packet, holes less than ``merge`` packets apart in one range."""
    runs, k, n = [], 0, len(have)
    while k < n:
        if have[k]:
            k += 1
            continue
        j = k
        while j < n and not have[j]:
            j += 1
        if runs and k - runs[-1][1] < merge:
            runs[-1][1] = j
        else:
            runs.append([k, j])
        k = j
    return [(a * LOG_DATA_BYTES, min(size, b * LOG_DATA_BYTES) - a * LOG_DATA_BYTES) for a, b in runs]


def fetch_log(link, entry: LogEntry, out_path, target: tuple[int, int] = (1, 1), *, idle_s: float = 0.5, max_rounds: int = 20,
              timeout_s: float = 600.0, recv=None, clock=None,
              on_bytes: Callable[[int, int], None] | None = None) -> FetchResult:
    """Download log ``entry`` to ``out_path`` (see the module docstring). Raises :class:`LogFetchError` when
    ``max_rounds`` rounds in a row bring no new byte, or after ``timeout_s``; nothing is written then.

    ``on_bytes(held, size)``, when given, is called after every LOG_DATA packet of new bytes with the bytes held so far
    and the log's size (both in bytes; ``held`` only grows and ends at ``size``), e.g. to draw a progress bar; it
    prints nothing itself."""
    io = _Io(link, target, recv, clock)
    size = int(entry.size)
    buf = bytearray(size)
    have = bytearray(math.ceil(size / LOG_DATA_BYTES))
    res = FetchResult(path=str(out_path), entry=entry)
    t_start = io.clock()
    held = [0]   # bytes received so far (duplicates not counted)

    def request(ofs: int, count: int) -> None:
        res.requests.append((ofs, count))
        io.send(mavlink.MAVLink_log_request_data_message(*target, entry.id, ofs, count))

    def receive(lo: int, count: int) -> int:
        """Take LOG_DATA of the range requested until its last packet came (the vehicle sends in order: what is missing
        then was lost) or the stream was quiet for idle_s; how many new packets."""
        new, t_last, end = 0, io.clock(), lo + count
        while io.clock() - t_last < idle_s:
            if io.clock() - t_start > timeout_s:
                raise LogFetchError(f"log {entry.id}: transfer not complete after {timeout_s:g} s "
                                    f"({sum(have)} of {len(have)} packets)")
            done = False
            for m in io.recv(0.02):
                if m.get_type() != "LOG_DATA" or m.id != entry.id or m.get_srcSystem() != target[0]:
                    continue
                t_last = io.clock()
                n = min(int(m.count), LOG_DATA_BYTES, max(0, size - int(m.ofs)))
                if n <= 0 or m.ofs % LOG_DATA_BYTES:
                    continue   # an empty answer (past the end) or an offset we never ask for
                done = done or m.ofs + n >= end
                k = m.ofs // LOG_DATA_BYTES
                if have[k]:
                    res.duplicates += 1
                    continue
                buf[m.ofs:m.ofs + n] = bytes(m.data[:n])
                have[k] = 1
                new += 1
                res.packets += 1
                held[0] += n
                if on_bytes is not None:
                    on_bytes(held[0], size)
            if done:
                break
        return new

    try:
        if size > 0:
            request(0, ALL)
            receive(0, size)
        stalled = 0
        while (gaps := _missing(have, size)):
            res.rounds += 1
            if stalled >= max_rounds:
                raise LogFetchError(f"log {entry.id}: {len(gaps)} ranges ({sum(c for _, c in gaps)} bytes) still missing after "
                                    f"{res.rounds - 1} rounds of re-requests")
            got = 0
            for ofs, count in gaps:
                request(ofs, count)
                res.rerequests += 1
                got += receive(ofs, count)
            stalled = 0 if got else stalled + 1
    finally:
        io.send(mavlink.MAVLink_log_request_end_message(*target))
    out = Path(out_path)
    tmp = out.with_name(out.name + ".part")
    tmp.write_bytes(bytes(buf))
    os.replace(tmp, out)
    res.duration_s = io.clock() - t_start
    return res
