"""Scheduling jitter of this machine, measured in the run that needs it: the real-time tests
(``@pytest.mark.realtime``) derive their bounds from it instead of fixed numbers.

:func:`measure` times the bridge's own wait primitive (:meth:`flightsamp.bridge.clock.WallClock.sleep_until`) on a
grid of absolute deadlines ``period_s`` apart, as the streaming loop waits, and records how late each wake-up is (s);
:class:`JitterProbe` does the same in a thread while a real-time test runs, so the bound covers the load of that very
moment. Each wake-up also encodes a position setpoint and sends it on a UDP socket (the per-tick work of the
streaming loop), so the lateness is that of a tick's send.
"""

from __future__ import annotations

import socket
import threading
from dataclasses import dataclass

import numpy as np

from flightsamp.bridge.clock import WallClock


@dataclass(frozen=True)
class Jitter:
    """Lateness of wake-ups on absolute deadlines, s: ``late_s`` (every sample), quantiles and the worst."""

    period_s: float
    late_s: np.ndarray

    @property
    def p50(self) -> float:
        return float(np.quantile(self.late_s, 0.5))

    @property
    def p99(self) -> float:
        return float(np.quantile(self.late_s, 0.99))

    @property
    def max(self) -> float:
        return float(self.late_s.max())

    def quantile(self, q: float) -> float:
        return float(np.quantile(self.late_s, q))

    @property
    def stretch(self) -> float:
        """How much longer than nominal a periodic task takes here now (≥ 1): (period + p99 lateness) / period."""
        return (self.period_s + self.p99) / self.period_s

    def combined(self, other: Jitter) -> Jitter:
        return Jitter(self.period_s, np.concatenate([self.late_s, other.late_s]))

    def __str__(self) -> str:
        return (f"{len(self.late_s)} wake-ups every {1e3 * self.period_s:g} ms: late p50 {1e6 * self.p50:.0f} us, "
                f"p99 {1e6 * self.p99:.0f} us, max {1e6 * self.max:.0f} us")


class _Ticker:
    def __init__(self, period_s: float):
        from flightsamp.bridge.link import mavlink
        from flightsamp.bridge.setpoints import SetpointLimits, position_target

        self.period_s = period_s
        self.clock = WallClock()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sink.bind(("127.0.0.1", 0))
        self.mav = mavlink.MAVLink(None, srcSystem=254, srcComponent=191)
        self.limits = SetpointLimits(np.array([-3.0, -3.0, 0.0]), np.array([3.0, 3.0, 3.0]))
        self._target = position_target
        self.late: list[float] = []

    def tick(self, k: int, t0: float) -> None:
        t_k = t0 + k * self.period_s
        self.clock.sleep_until(t_k)
        qd = np.zeros(11)
        qd[2] = 1.0
        msg = self._target(qd, self.limits).message(self.mav, int(t_k * 1000), 1, 1)
        self.sock.sendto(msg.pack(self.mav), self.sink.getsockname())
        self.late.append(self.clock.now() - t_k)

    def close(self) -> None:
        self.sock.close()
        self.sink.close()


def measure(period_s: float = 0.004, n: int = 250) -> Jitter:
    """``n`` wake-ups every ``period_s`` now, in this thread."""
    t = _Ticker(period_s)
    try:
        t0 = t.clock.now() + period_s
        for k in range(n):
            t.tick(k, t0)
            _drain(t.sink)
        return Jitter(period_s, np.array(t.late))
    finally:
        t.close()


def _drain(sock) -> None:
    sock.setblocking(False)
    try:
        while True:
            sock.recv(512)
    except BlockingIOError:
        pass


class JitterProbe:
    """:func:`measure` in a thread until :meth:`stop` (the jitter while something else runs)."""

    def __init__(self, period_s: float = 0.004):
        self._t = _Ticker(period_s)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="jitter-probe", daemon=True)

    def __enter__(self) -> JitterProbe:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def _run(self) -> None:
        t0 = self._t.clock.now() + self._t.period_s
        k = 0
        while not self._stop.is_set():
            self._t.tick(k, t0)
            _drain(self._t.sink)
            k = max(k + 1, int((self._t.clock.now() - t0) / self._t.period_s) + 1)   # skip missed deadlines, as the loop does

    def stop(self) -> Jitter:
        if not self._stop.is_set():
            self._stop.set()
            self._thread.join(2.0)
            self._t.close()
        return Jitter(self._t.period_s, np.array(self._t.late or [0.0]))
