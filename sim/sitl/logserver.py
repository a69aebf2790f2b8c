"""The vehicle side of MAVLink's log protocol (the LOG_* messages of common.xml, ids 117-122, that PX4's
``mavlink_log_handler`` serves and QGroundControl's log download uses), for the SIL vehicle.

A log directory's ``.ulg`` files, sorted by name (PX4 names them by date and time), are logs ``0 .. n-1``:

- ``LOG_REQUEST_LIST(start, end)`` → one ``LOG_ENTRY(id, num_logs, last_log_num, time_utc, size)`` per log in the range
  (``end = 0xFFFF``: to the last); with no log, one entry with ``num_logs = 0`` (as PX4 answers).
- ``LOG_REQUEST_DATA(id, ofs, count)`` → ``LOG_DATA(id, ofs, count, data[90])`` from ``ofs`` on, 90 bytes each (the last
  one shorter, ``count`` its length), until ``count`` bytes (``0xFFFFFFFF``: to the end of the file) were sent, paced at
  ``bytes_per_s`` of vehicle time (PX4 paces them by the link's rate); a request at or beyond the end of the file gets
  one ``LOG_DATA`` with ``count = 0``. A new request replaces the transfer in progress.
- ``LOG_REQUEST_END`` stops the transfer. ``LOG_ERASE`` is not served (the files are the test's).
"""

from __future__ import annotations

import math
from pathlib import Path

from flightsamp.bridge.link import mavlink

LOG_DATA_BYTES = 90
ALL = 0xFFFFFFFF


class LogServer:
    """Serve the ``.ulg`` files of ``log_dir`` (see the module docstring). ``handle(msg, t)`` answers a LOG_* request;
    ``due(t)`` gives the LOG_DATA messages whose time has come (vehicle time ``t``, s)."""

    def __init__(self, log_dir, bytes_per_s: float = 1_000_000.0):
        self.dir = Path(log_dir)
        self.bytes_per_s = float(bytes_per_s)
        self._xfer = None   # [id, data bytes, next offset, end offset, vehicle time of the next packet]
        self.requests: list[tuple[int, int, int]] = []   # (id, ofs, count) of every LOG_REQUEST_DATA, for tests

    def logs(self) -> list[Path]:
        return sorted(p for p in self.dir.glob("*.ulg") if p.is_file()) if self.dir.is_dir() else []

    def handle(self, m, t: float) -> list:
        kind = m.get_type()
        if kind == "LOG_REQUEST_LIST":
            logs = self.logs()
            if not logs:
                return [mavlink.MAVLink_log_entry_message(0, 0, 0, 0, 0)]
            last = len(logs) - 1
            lo, hi = int(m.start), min(int(m.end), last)
            return [mavlink.MAVLink_log_entry_message(i, len(logs), last, int(logs[i].stat().st_mtime), logs[i].stat().st_size)
                    for i in range(lo, hi + 1)]
        if kind == "LOG_REQUEST_DATA":
            self.requests.append((int(m.id), int(m.ofs), int(m.count)))
            logs = self.logs()
            if not 0 <= m.id < len(logs):
                self._xfer = None
                return []
            data = logs[m.id].read_bytes()
            ofs = int(m.ofs)
            if ofs >= len(data):
                self._xfer = None
                return [mavlink.MAVLink_log_data_message(m.id, ofs, 0, [0] * LOG_DATA_BYTES)]
            end = len(data) if m.count == ALL else min(len(data), ofs + int(m.count))
            self._xfer = [int(m.id), data, ofs, end, t]
            return []
        if kind == "LOG_REQUEST_END":
            self._xfer = None
        return []

    def due(self, t: float) -> list:
        x = self._xfer
        if x is None:
            return []
        out = []
        period = LOG_DATA_BYTES / self.bytes_per_s
        while x[2] < x[3] and x[4] <= t + 1e-12:
            n = min(LOG_DATA_BYTES, x[3] - x[2])
            chunk = x[1][x[2]:x[2] + n]
            out.append(mavlink.MAVLink_log_data_message(x[0], x[2], n, list(chunk) + [0] * (LOG_DATA_BYTES - n)))
            x[2] += n
            x[4] += period
        if x[2] >= x[3]:
            self._xfer = None
        return out

    @staticmethod
    def packets(size: int) -> int:
        return math.ceil(size / LOG_DATA_BYTES)
