"""The preflight gate: what PX4 users keep getting wrong, checked on the ground before the vehicle is asked to fly.

:class:`PreflightGate` watches the link while the bridge waits on the ground (:meth:`PreflightGate.observe` for every
message, :meth:`vision_sent` for each mocap frame forwarded, :meth:`setpoint_sent` for the stream before OFFBOARD)
and answers with one-line refusals, each naming the fix:

- **our setpoint stream** above ``setpoint_rate_hz`` (2 Hz) for at least ``setpoint_stream_s`` (1 s) before the OFFBOARD
  request (:meth:`setpoint_stream_refusal`): PX4's offboard docs' advice ("> 2 Hz for > 1 s") is the client's side of
  the firmware's offboard-signal check, which wants a setpoint within COM_OF_LOSS_T;
- **vision**: forwarded at 30–120 Hz, EKF2 fusing it — ESTIMATOR_STATUS's solution flags show a relative horizontal
  position and no constant-position mode (EKF2's ``get_ekf_soln_status``; without GPS nothing else aids it) — and
  LOCAL_POSITION_NED following the fed pose within ``vision_follow_m`` (with vision fused and no GPS the local frame
  is the mocap frame). A vision stream EKF2 ignores (EKF2_EV_CTRL 0, the wrong estimator type, timestamps it cannot
  map) is the commonest silent failure;
- **TIMESYNC**: a round trip under ``timesync_rtt_s`` (10 ms, what PX4's own filter accepts) among the requests sent;
- **pre-arm**: SYS_STATUS's MAV_SYS_STATUS_PREARM_CHECK health bit (PX4 sets it when arming in the present mode would
  pass, ``src/modules/mavlink/streams/SYS_STATUS.hpp``), with PX4's STATUSTEXT reasons shown. The bit speaks of the
  present mode: in a stick mode without RC, or in Land (where PX4 never arms), it is clear whatever OFFBOARD would
  say, so there it only warns (the arming in OFFBOARD then tells);
- **battery**: SYS_STATUS ``battery_remaining`` at least ``battery_min_pct`` (−1, unknown, passes);
- **stream rates**: each stream asked for with MAV_CMD_SET_MESSAGE_INTERVAL acknowledged and arriving at no less
  than ``rate_fraction`` of the rate asked (PX4's onboard link sends ODOMETRY at 30 Hz: a 250 Hz attitude loop must
  get more).

Times are bridge-clock seconds (arrival times). Nothing here sends anything: the bridge sends the requests.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from flightsamp.bridge import frames

MAV_SYS_STATUS_PREARM_CHECK = 0x10000000
MAV_SYS_STATUS_SENSOR_RC_RECEIVER = 0x10000
#: EKF2 solution status bits (ESTIMATOR_STATUS.flags).
EST_POS_HORIZ_REL, EST_CONST_POS_MODE = 8, 128


@dataclass(frozen=True)
class GateConfig:
    """Thresholds of the gate (SI units; rates Hz)."""

    setpoint_rate_hz: float = 2.0
    setpoint_stream_s: float = 1.0
    vision_rate_hz: tuple = (30.0, 120.0)
    vision_follow_m: float = 0.2
    observe_s: float = 1.0
    timesync_rtt_s: float = 0.010
    battery_min_pct: float = 30.0
    rate_fraction: float = 0.8


class PreflightGate:
    """Watches the link on the ground and judges it (module docstring)."""

    def __init__(self, config: GateConfig | None = None):
        self.cfg = config or GateConfig()
        self.active = True
        self.arrivals: dict[str, deque] = {}
        self.sys_status = None
        self.estimator_flags: int | None = None
        self.statustexts: list[tuple[float, int, str]] = []
        self.local_enu: deque = deque(maxlen=512)      # (t, pos ENU)
        self.vision_enu: deque = deque(maxlen=1024)    # (t, pos ENU)
        self.setpoint_times: deque = deque(maxlen=4096)
        self.timesync_rtts_s: list[float] = []
        self.requested: dict[str, tuple[float, int | None]] = {}

    # -------------------------------------------------------------- feeding
    def observe(self, now: float, m) -> None:
        """A message from the vehicle arrived at ``now``."""
        if not self.active:
            return
        t = m.get_type()
        self.arrivals.setdefault(t, deque(maxlen=2048)).append(now)
        if t == "SYS_STATUS":
            self.sys_status = m
        elif t == "ESTIMATOR_STATUS":
            self.estimator_flags = int(m.flags)
        elif t == "STATUSTEXT":
            text = m.text if isinstance(m.text, str) else m.text.decode(errors="replace")
            self.statustexts.append((now, int(m.severity), text.rstrip("\x00")))
        elif t == "LOCAL_POSITION_NED":
            p = frames.ned_to_enu(np.array([m.x, m.y, m.z], dtype=float))
            if np.all(np.isfinite(p)):
                self.local_enu.append((now, p))

    def vision_sent(self, now: float, pos_enu) -> None:
        if self.active:
            self.vision_enu.append((now, np.asarray(pos_enu, dtype=float)))

    def setpoint_sent(self, now: float) -> None:
        self.setpoint_times.append(now)

    def timesync_answer(self, rtt_s: float) -> None:
        """The round trip of one of our TIMESYNC requests (its answer arrived)."""
        if self.active:
            self.timesync_rtts_s.append(float(rtt_s))

    def requested_rate(self, name: str, rate_hz: float, ack: int | None) -> None:
        """We asked for ``name`` at ``rate_hz`` (SET_MESSAGE_INTERVAL) and the vehicle answered ``ack``."""
        self.requested[name] = (float(rate_hz), ack)

    # -------------------------------------------------------------- judging
    def rate_hz(self, name: str, now: float, window_s: float) -> float:
        """Arrivals of ``name`` per second over the last ``window_s``."""
        q = self.arrivals.get(name, ())
        return sum(1 for t in q if now - window_s < t <= now) / window_s

    def setpoint_stream_refusal(self, now: float) -> str | None:
        """Why our own setpoint stream is not yet what PX4 wants before the OFFBOARD request (None: it is)."""
        c = self.cfg
        gap_max = 1.0 / c.setpoint_rate_hz
        ts = list(self.setpoint_times)
        if not ts or now - ts[-1] > gap_max:
            return (f"our setpoint stream is not running (the last setpoint {'never' if not ts else f'{now - ts[-1]:.2f} s ago'}); "
                    "the bridge streams before asking for OFFBOARD — a companion this loaded cannot fly: free the CPU or use --rt-priority")
        start = ts[-1]
        for a, b in zip(reversed(ts[:-1]), reversed(ts[1:])):
            if b - a > gap_max:
                break
            start = a
        run = now - start
        if run + 1e-9 < c.setpoint_stream_s:
            return (f"our setpoint stream ran {run:.2f} s above {c.setpoint_rate_hz:g} Hz before the OFFBOARD request (needs "
                    f"{c.setpoint_stream_s:g} s, PX4's offboard advice); stream longer (FlyConfig.stream_before_offboard_s) or free the CPU")
        return None

    def _vision_refusals(self, now: float) -> list[str]:
        c = self.cfg
        out = []
        lo, hi = c.vision_rate_hz
        n = sum(1 for t, _ in self.vision_enu if now - c.observe_s < t <= now)
        rate = n / c.observe_s
        if not lo <= rate <= hi:
            out.append(f"vision forwarded at {rate:.0f} Hz, outside {lo:g}–{hi:g} Hz (EKF2 wants 30 Hz or more, and its "
                       "buffer overflows above ~120 Hz); set the mocap system's rate (or --mocap's) within it")
        f = self.estimator_flags
        if f is None:
            out.append("no ESTIMATOR_STATUS from the vehicle, so EKF2's vision fusion cannot be confirmed; enable the stream "
                       "(PX4: mavlink stream -s ESTIMATOR_STATUS, or a link mode that has it)")
        elif not f & EST_POS_HORIZ_REL or f & EST_CONST_POS_MODE:
            out.append(f"EKF2 does not fuse the vision (ESTIMATOR_STATUS flags 0x{f:x}: no relative horizontal position"
                       f"{', constant-position mode' if f & EST_CONST_POS_MODE else ''}); check EKF2_EV_CTRL (15), the message "
                       "(--vision-message odometry, estimator VISION) and EKF2_EV_DELAY, then reboot PX4")
        worst = self._follow_error_m(now)
        if worst is None:
            out.append("no LOCAL_POSITION_NED with vision frames to compare it with; the vehicle must stream its local position")
        elif worst > c.vision_follow_m:
            out.append(f"LOCAL_POSITION_NED is {worst:.2f} m from the pose we feed (limit {c.vision_follow_m:g} m): EKF2 is not "
                       "following the mocap (frame, EKF2_EV_CTRL or a stale fusion); fix the mocap frame or EKF2's vision setup "
                       "and reboot PX4")
        return out

    def _follow_error_m(self, now: float) -> float | None:
        """The largest distance, over the observation window, between a LOCAL_POSITION_NED sample and the vision pose
        forwarded closest in time to it (within 0.1 s); None when nothing could be paired."""
        vis = [(t, p) for t, p in self.vision_enu if now - self.cfg.observe_s - 0.1 <= t <= now]
        if not vis:
            return None
        vt = np.array([t for t, _ in vis])
        worst = None
        for t, p in self.local_enu:
            if now - self.cfg.observe_s < t <= now:
                k = int(np.argmin(np.abs(vt - t)))
                if abs(vt[k] - t) <= 0.1:
                    e = float(np.linalg.norm(p - vis[k][1]))
                    worst = e if worst is None else max(worst, e)
        return worst

    def _reasons_text(self) -> str:
        bad = [text for _, sev, text in self.statustexts if sev <= 4 or "fail" in text.lower() or "denied" in text.lower()]
        return "; PX4 says: " + " | ".join(dict.fromkeys(bad[-4:])) if bad else ""

    def vehicle_refusals(self, now: float, *, vision: bool, mode_tells: bool = True, warn=None) -> list[str]:
        """Everything the observation shows wrong (empty: the vehicle may be asked to fly). ``mode_tells``: the
        vehicle's present mode is one whose pre-arm bit says something about arming in OFFBOARD (not a stick mode,
        not Land); otherwise a clear bit is passed to ``warn(text)``."""
        c = self.cfg
        out = []
        s = self.sys_status
        if s is None:
            out.append("no SYS_STATUS from the vehicle, so its pre-arm state is unknown; check the link (PX4 sends it at 5 Hz)")
        else:
            if not s.onboard_control_sensors_health & MAV_SYS_STATUS_PREARM_CHECK:
                why = ("PX4 reports its pre-arm checks failing" + (self._reasons_text() or
                       " (no reason received; QGroundControl's Arming Check report lists them)") + "; fix them first")
                if mode_tells:
                    out.append(why)
                elif warn is not None:
                    warn(why + " (in its present mode; arming happens in OFFBOARD)")
            b = int(s.battery_remaining)
            if 0 <= b < c.battery_min_pct:
                out.append(f"battery at {b} % (below {c.battery_min_pct:g} %); charge or replace it")
        rtt = min(self.timesync_rtts_s) if self.timesync_rtts_s else None
        if rtt is None:
            out.append("no answer to our TIMESYNC requests: PX4 cannot map our vision timestamps; check the link "
                       "(and that the vehicle runs MAVLink timesync)")
        elif rtt > c.timesync_rtt_s:
            out.append(f"TIMESYNC round trip {1000 * rtt:.1f} ms at best (PX4 trusts under {1000 * c.timesync_rtt_s:.0f} ms); "
                       "use a faster link or free the companion's CPU")
        for name, (want, ack) in self.requested.items():
            got = self.rate_hz(name, now, c.observe_s)
            if ack not in (0, None) or got < c.rate_fraction * want:
                out.append(f"{name} arrives at {got:.0f} Hz, asked {want:.0f} Hz (SET_MESSAGE_INTERVAL answered {ack}); raise "
                           "the link's data rate (PX4: MAV_x_RATE, mavlink start -r) or ask less (--rate)")
        if vision:
            out += self._vision_refusals(now)
        return out

    @property
    def rc_present(self) -> bool | None:
        """Whether SYS_STATUS reports an RC receiver present (None: no SYS_STATUS yet)."""
        if self.sys_status is None:
            return None
        return bool(self.sys_status.onboard_control_sensors_present & MAV_SYS_STATUS_SENSOR_RC_RECEIVER)


def plan_speed_xy(desired_samples) -> float:
    """The largest horizontal speed (m/s) of a plan's desired samples (N, 11: pos, vel, acc, yaw, yaw rate; ENU)."""
    d = np.asarray(desired_samples, dtype=float)
    if d.size == 0:
        return 0.0
    v = float(np.max(np.hypot(d[:, 3], d[:, 4])))
    return v if math.isfinite(v) else math.inf


__all__ = ["GateConfig", "PreflightGate", "plan_speed_xy"]
