"""In-flight monitors: each looks at what the bridge receives and says when something is wrong.

A monitor has ``update(now_s, ...)`` calls and ``check(now_s) -> str | None`` (the fault, once detected; it stays
detected). Times are the bridge's clock, s. Thresholds are chosen so that each fault of the fault-injection tests
is seen within 100 ms on loopback (tests/bridge/test_faults.py measures it):

- :class:`LinkMonitor`: no message from the vehicle for ``stale_s`` (60 ms; the streams run at ≥ 100 Hz in
  flight), HEARTBEAT older than ``heartbeat_s``, ≥ ``loss_count`` sequence gaps within ``loss_window_s``
  (packet loss), ≥ ``anomaly_count`` duplicated or reordered packets within ``loss_window_s`` (a link that
  replays or takes two routes), a vehicle restart (its boot time going back), in attitude mode a state sample that
  arrives more than ``state_delay_s`` (100 ms) later than the fastest one did (its vehicle stamp against the bridge clock,
  :class:`~flightsamp.bridge.clock.StampMap`: a backlog in the bridge, a link that buffers — a loop closed on such
  a state is closed on the past). A packet that arrives late fills its gap: it counts as reordered, not lost.
- :class:`MocapMonitor`: no mocap frame for ``stale_s``, or the same pose ``frozen_frames`` times in a row while the
  vehicle's estimate says it moves.
- :class:`TrackingMonitor`: position error beyond k × tube radius (+ margin) on any axis.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MonitorConfig:
    link_stale_s: float = 0.06
    heartbeat_s: float = 1.5
    loss_window_s: float = 0.1
    loss_count: int = 2
    anomaly_count: int = 3
    state_delay_s: float = 0.1
    mocap_stale_s: float = 0.06
    mocap_frozen_frames: int = 5
    tracking_k: float = 3.0
    tracking_margin_m: float = 0.05
    safe_action: str = "hold"   # or "land"


class LinkMonitor:
    def __init__(self, cfg: MonitorConfig):
        self.cfg = cfg
        self.last_rx = None
        self.last_heartbeat = None
        self.last_seq = None
        self.gaps: deque = deque()        # (time, seq) of each sequence number not (yet) seen
        self.anomalies: deque = deque()   # time of each duplicate or reordered packet
        self.seen: deque = deque(maxlen=128)
        self.lost = 0
        self.duplicates = 0
        self.reordered = 0
        self.last_boot_ms = None
        self.fault: str | None = None
        self.fault_t: float | None = None

    def update(self, now: float, msg) -> None:
        self.last_rx = now
        t = msg.get_type()
        if t == "HEARTBEAT":
            self.last_heartbeat = now
        boot = msg.time_usec // 1000 if t == "ODOMETRY" else getattr(msg, "time_boot_ms", None)   # ODOMETRY: attitude mode's state
        if boot is not None and t in ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "ODOMETRY"):
            if self.last_boot_ms is not None and boot + 500 < self.last_boot_ms:
                self._set(now, f"vehicle restarted (boot time {self.last_boot_ms} -> {boot} ms)")
            self.last_boot_ms = boot if self.last_boot_ms is None else max(boot, self.last_boot_ms) if boot + 500 >= self.last_boot_ms else boot
        seq = msg.get_seq()
        if self.last_seq is not None:
            d = (seq - self.last_seq) & 0xFF
            if d == 0 or d > 128:                      # behind the newest: a late packet or a copy
                late = next((g for g in self.gaps if g[1] == seq), None)
                if late is not None:
                    self.gaps.remove(late)
                    self.lost -= 1
                    self.reordered += 1
                elif seq in self.seen:
                    self.duplicates += 1
                self.anomalies.append(now)
                return
            for k in range(1, d):
                self.lost += 1
                self.gaps.append((now, (self.last_seq + k) & 0xFF))
        self.last_seq = seq
        self.seen.append(seq)

    def delay(self, now: float, delay_s: float) -> None:
        """A state sample arrived ``delay_s`` later than the fastest one (:class:`~flightsamp.bridge.clock.StampMap`)."""
        if delay_s > self.cfg.state_delay_s:
            self._set(now, f"telemetry delayed: a state sample arrived {1000 * delay_s:.0f} ms late "
                           f"(limit {1000 * self.cfg.state_delay_s:.0f} ms)")

    def _set(self, now: float, why: str) -> None:
        if self.fault is None:
            self.fault, self.fault_t = why, now

    def check(self, now: float) -> str | None:
        c = self.cfg
        if self.last_rx is not None and now - self.last_rx > c.link_stale_s:
            self._set(now, f"link stale: nothing from the vehicle for {1000 * (now - self.last_rx):.0f} ms")
        if self.last_heartbeat is not None and now - self.last_heartbeat > c.heartbeat_s:
            self._set(now, f"heartbeat lost for {now - self.last_heartbeat:.2f} s")
        while self.gaps and now - self.gaps[0][0] > c.loss_window_s:
            self.gaps.popleft()
        while self.anomalies and now - self.anomalies[0] > c.loss_window_s:
            self.anomalies.popleft()
        n = len(self.gaps)
        if n >= c.loss_count:
            self._set(now, f"packet loss: {n} lost within {1000 * c.loss_window_s:.0f} ms")
        if len(self.anomalies) >= c.anomaly_count:
            self._set(now, f"link duplicates or reorders packets: {len(self.anomalies)} within {1000 * c.loss_window_s:.0f} ms")
        return self.fault


class MocapMonitor:
    def __init__(self, cfg: MonitorConfig):
        self.cfg = cfg
        self.last_t = None
        self.last_pose = None
        self.repeats = 0
        self.fault: str | None = None
        self.fault_t: float | None = None

    def update(self, now: float, pos, quat, moving: bool = True) -> None:
        """A frame arrived; ``moving``: the vehicle's own estimate says it moves (a still vehicle may repeat a pose)."""
        pose = np.concatenate([pos, quat])
        if moving and self.last_pose is not None and np.array_equal(pose, self.last_pose):
            self.repeats += 1
        else:
            self.repeats = 0
        self.last_t = now
        self.last_pose = pose

    def check(self, now: float) -> str | None:
        if self.fault is None and self.last_t is not None:
            if now - self.last_t > self.cfg.mocap_stale_s:
                self.fault, self.fault_t = f"mocap stale: no frame for {1000 * (now - self.last_t):.0f} ms", now
            elif self.repeats >= self.cfg.mocap_frozen_frames:
                self.fault, self.fault_t = f"mocap frozen: the same pose {self.repeats + 1} times", now
        return self.fault


class TrackingMonitor:
    def __init__(self, cfg: MonitorConfig, plan):
        self.cfg, self.plan = cfg, plan
        self.fault: str | None = None
        self.fault_t: float | None = None
        self.worst_ratio = 0.0

    def update(self, now: float, plan_t: float, pos_enu) -> None:
        tube = self.plan.tube_at(plan_t)
        if tube is None or self.fault is not None:
            return
        pn, r = tube
        err = np.abs(np.asarray(pos_enu) - pn)
        allowed = self.cfg.tracking_k * r + self.cfg.tracking_margin_m
        self.worst_ratio = max(self.worst_ratio, float(np.max(err / allowed)))
        if np.any(err > allowed):
            self.fault, self.fault_t = (f"tracking error {np.round(err, 3).tolist()} m beyond {self.cfg.tracking_k:g} x tube "
                                        f"+ {self.cfg.tracking_margin_m} m at plan t = {plan_t:.2f} s"), now

    def check(self, now: float) -> str | None:
        return self.fault
