"""Clocks of the bridge and the SIL vehicle: wall time (optionally faster) and a manual clock for lockstep tests.

Every clock reads seconds since its own origin. :meth:`WallClock.sleep_until` sleeps most of the wait and spins
the last ``spin_s`` (0.6 ms by default): plain ``time.sleep`` overshoots by 0.1–1 ms on Linux, which alone would
use the 1 ms budget of the streaming period error.
"""

from __future__ import annotations

import threading
import time


class WallClock:
    """Monotonic wall time × ``speed`` since creation (speed > 1: faster than real time)."""

    def __init__(self, speed: float = 1.0, spin_s: float = 0.0006):
        if not speed > 0:
            raise ValueError(f"clock speed must be positive, got {speed}")
        self.speed = float(speed)
        self.spin_s = spin_s
        self._t0 = time.perf_counter()

    def now(self) -> float:
        return (time.perf_counter() - self._t0) * self.speed

    def sleep_until(self, t: float, stop: threading.Event | None = None) -> None:
        """Return at clock time ``t`` (or at once when ``stop`` is set)."""
        target = self._t0 + t / self.speed
        while True:
            rem = target - time.perf_counter()
            if rem <= 0:
                return
            if rem <= self.spin_s:
                time.sleep(0)  # yields the GIL: a bare spin would hold it for the whole switch interval (5 ms)
            else:
                if stop is not None:
                    if stop.wait(rem - self.spin_s):
                        return
                else:
                    time.sleep(rem - self.spin_s)

    def wall_seconds(self, dt: float) -> float:
        """Wall seconds of a clock interval."""
        return dt / self.speed


class ManualClock:
    """A clock that moves only when told (lockstep): ``advance(dt)``; ``sleep_until`` jumps to the time."""

    speed = float("inf")

    def __init__(self, t0: float = 0.0):
        self._t = float(t0)
        self._lock = threading.Lock()

    def now(self) -> float:
        return self._t

    def advance(self, dt: float) -> float:
        with self._lock:
            self._t += float(dt)
            return self._t

    def sleep_until(self, t: float, stop=None) -> None:
        with self._lock:
            self._t = max(self._t, float(t))

    def wall_seconds(self, dt: float) -> float:
        return 0.0


class StampMap:
    """The vehicle's telemetry stamps (s since its boot) on the bridge clock, and how late each sample arrived.

    The offset (bridge − vehicle) is the smallest (arrival − stamp) seen: the sample that travelled fastest bounds the
    clock offset from above, and every other sample's delay is measured against it (a one-way delay estimate with no
    round trip, as NTP's minimum filter; a constant transport delay is folded into the offset and not counted). The
    vehicle's clock going back by more than ``reboot_s`` (a reboot) starts over. Clock drift (ppm between two
    crystals) accumulates into the delay at µs per second: negligible over a flight.
    """

    def __init__(self, reboot_s: float = 0.5):
        self.reboot_s = reboot_s
        self.offset_s: float | None = None
        self.last_stamp_s: float | None = None
        self.last_delay_s = 0.0

    def measured_at(self, stamp_s: float, now_s: float) -> float:
        """Bridge-clock time at which the sample stamped ``stamp_s`` (vehicle clock) was taken; updates the delay."""
        if self.last_stamp_s is not None and stamp_s + self.reboot_s < self.last_stamp_s:
            self.offset_s = None
        self.last_stamp_s = stamp_s
        d = now_s - stamp_s
        if self.offset_s is None or d < self.offset_s:
            self.offset_s = d
        self.last_delay_s = d - self.offset_s
        return stamp_s + self.offset_s
