"""MCAP logging off the streaming thread: :class:`QueuedLog` stamps and queues, a thread encodes and writes.

The streaming loop must not wait for the log: :class:`~flightsamp.logs.mcap_writer.LogWriter` encodes JSON and, when
its flusher closes a chunk (zstd), holds its lock for a while; a streaming thread under SCHED_FIFO that waits for
that lock waits for a normal-priority thread (priority inversion). ``write`` here only stamps the log time and
appends to a deque (thread-safe, no lock taken); the drain thread writes every ``period_s``.
"""

from __future__ import annotations

import threading
import time
from collections import deque


class QueuedLog:
    """Same ``write(topic, message, log_time_ns=None)`` as the writer it wraps; ``close()`` drains (the writer stays open).
    ``time_ns``: the clock a message without a log time is stamped with (Unix epoch ns; a lockstep flight's is its own)."""

    def __init__(self, writer, period_s: float = 0.02, time_ns=time.time_ns):
        self.writer = writer
        self.time_ns = time_ns
        self.period_s = period_s
        self._q: deque = deque()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="log-drain", daemon=True)
        self._thread.start()

    def write(self, topic: str, message, log_time_ns: int | None = None) -> None:
        self._q.append((topic, message, self.time_ns() if log_time_ns is None else int(log_time_ns)))

    #: messages per ``write_batch`` call (encoded and written under one acquisition of the writer's lock); small enough
    #: that a backlog is written in pieces that stay in the CPU caches
    batch_size = 512

    def _drain(self) -> None:
        q = self._q
        write_batch = getattr(self.writer, "write_batch", None)
        while q:
            if write_batch is None:
                topic, message, t = q.popleft()
                self.writer.write(topic, message, t)
                continue
            pop = q.popleft
            batch = [pop() for _ in range(min(len(q), self.batch_size))]
            write_batch(batch)

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            self._drain()

    def close(self, timeout_s: float = 5.0) -> None:
        self._stop.set()
        self._thread.join(timeout_s)
        self._drain()
