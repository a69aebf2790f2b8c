"""A UDP fault-injection proxy: forwards datagrams between a client and a server and injects link faults.

    client  ──▶  proxy.port ─(up faults)──▶ server
    client  ◀── (down faults)─ proxy's server-side socket ◀── server

Put it between the bridge and the vehicle (the bridge sends to ``proxy.port``, the server is the vehicle's port), or
in a one-way stream such as the SIL vehicle's mocap datagrams (the vehicle sends to ``proxy.port``, the server is
the mocap listener). Faults (:class:`Faults`, one per direction, swapped atomically with :meth:`UdpFaultProxy.set`):
blackhole, delay, random loss, duplicates, reordering (a datagram held back and sent after the next one) and
freeze (every datagram replaced by the last one forwarded before the freeze: a frozen feed at its normal rate).
Randomness comes from the ``rng`` passed in (a seeded ``np.random.Generator``), split into one stream per direction
(``rng.spawn(2)``), one draw per decision: the k-th datagram of a direction meets the same fate in every run with
the same seed, however the two directions interleave.

A vehicle restart is not a proxy fault: the SIL vehicle reboots on MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN (as PX4 does).
"""

from __future__ import annotations

import heapq
import itertools
import logging
import os
import select
import socket
import threading
import time
from dataclasses import dataclass, field

import numpy as np

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Faults:
    """What happens to datagrams in one direction. Probabilities in [0, 1]; ``delay_s`` added to every datagram."""

    blackhole: bool = False
    delay_s: float = 0.0
    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    freeze: bool = False


NONE = Faults()


@dataclass
class DirectionStats:
    received: int = 0
    forwarded: int = 0
    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0
    frozen: int = 0


@dataclass
class _Direction:
    faults: Faults = NONE
    stats: DirectionStats = field(default_factory=DirectionStats)
    held: bytes | None = None
    last: bytes | None = None
    rng: np.random.Generator | None = None


class UdpFaultProxy:
    """Forward UDP between whoever sends to ``port`` (the client, learned) and ``server`` (host, port).

    ``up``/``down``: :class:`Faults` towards the server / towards the client. ``injected_at``: ``now()`` of the last
    :meth:`set`. Start with :meth:`start` (a thread) or use as a context manager; ``rt_priority`` > 0: the forwarding
    thread runs under SCHED_FIFO (where permitted), so that the proxy is not the link's weak point.

    ``now``: the proxy's clock, s (default ``time.perf_counter``; delays are due on it). In lockstep (a
    :class:`~flightsamp.bridge.clock.ManualClock`'s ``now``) run no thread: the lockstep calls :meth:`pump`, which
    forwards what waits and what is due at that clock time.
    """

    def __init__(self, server, bind=("127.0.0.1", 0), rng: np.random.Generator | None = None, rt_priority: int = 0,
                 now=time.perf_counter):
        self.server = tuple(server)
        up_rng, down_rng = (rng if rng is not None else np.random.default_rng(0)).spawn(2)
        self._client_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._client_side.bind(bind)
        self._server_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._server_side.bind((bind[0], 0))
        for s in (self._client_side, self._server_side):
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            s.setblocking(False)
        self.port = self._client_side.getsockname()[1]
        self.client = None
        self._dir = {"up": _Direction(rng=up_rng), "down": _Direction(rng=down_rng)}
        self._queue: list = []
        self._count = itertools.count()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = None
        self.injected_at: float | None = None
        self.rt_priority = rt_priority
        self._now = now

    # ---------------------------------------------------------------- control
    def set(self, up: Faults | None = None, down: Faults | None = None) -> float:
        """Replace the faults of one or both directions now; returns ``now()`` of the switch."""
        with self._lock:
            for name, f in (("up", up), ("down", down)):
                if f is not None:
                    self._dir[name].faults = f   # a freeze repeats what was forwarded last
            self.injected_at = self._now()
            return self.injected_at

    def clear(self) -> None:
        self.set(NONE, NONE)

    def stats(self, direction: str) -> DirectionStats:
        return self._dir[direction].stats

    def start(self) -> UdpFaultProxy:
        self._thread = threading.Thread(target=self._run, name="udp-fault-proxy", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        self._client_side.close()
        self._server_side.close()

    def __enter__(self) -> UdpFaultProxy:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def pump(self) -> None:
        """Without a thread (lockstep): read both sides and forward what is due at ``now()``."""
        self._read(self._client_side)
        self._read(self._server_side)
        self._flush(self._now())

    # ---------------------------------------------------------------- forwarding
    def _run(self) -> None:
        if self.rt_priority > 0:   # this thread only (Linux: the calling thread); refused: normal scheduling
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.rt_priority))
            except (OSError, AttributeError) as e:
                log.warning("fault proxy: SCHED_FIFO refused (%s)", e)
        socks = [self._client_side, self._server_side]
        while not self._stop.is_set():
            now = self._now()
            with self._lock:
                wait = min(0.02, max(0.0, self._queue[0][0] - now)) if self._queue else 0.02
            try:
                readable, _, _ = select.select(socks, [], [], wait)
            except (OSError, ValueError):
                return
            for s in readable:
                self._read(s)
            self._flush(self._now())

    def _read(self, sock) -> None:
        while True:
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if sock is self._client_side:
                self.client = addr
                self._inject("up", data)
            else:
                self._inject("down", data)

    def _inject(self, name: str, data: bytes) -> None:
        with self._lock:
            d = self._dir[name]
            f, st = d.faults, d.stats
            st.received += 1
            if f.blackhole:
                st.dropped += 1
                return
            if f.freeze and d.last is not None:
                data = d.last
                st.frozen += 1
            else:
                d.last = data
            if f.loss and d.rng.random() < f.loss:
                st.dropped += 1
                return
            out = [data]
            if f.duplicate and d.rng.random() < f.duplicate:
                out.append(data)
                st.duplicated += 1
            if f.reorder and d.held is None and d.rng.random() < f.reorder:
                d.held = data
                st.reordered += 1
                return
            if d.held is not None:
                out.append(d.held)
                d.held = None
            due = self._now() + f.delay_s
            for x in out:
                heapq.heappush(self._queue, (due, next(self._count), name, x))

    def _flush(self, now: float) -> None:
        while True:
            with self._lock:
                if not self._queue or self._queue[0][0] > now:
                    return
                _, _, name, data = heapq.heappop(self._queue)
            if name == "up":
                sock, to = self._server_side, self.server
            else:
                sock, to = self._client_side, self.client
            if to is None:
                continue
            try:
                sock.sendto(data, to)
                self._dir[name].stats.forwarded += 1
            except OSError:
                self._dir[name].stats.dropped += 1
