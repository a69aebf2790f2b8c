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
- :class:`TrackingMonitor`: position error beyond k × tube radius (+ margin) on any axis during the plan; during the
  take-off leg (the kinospline from the ground to the plan's start, which has no tube) beyond ``takeoff_tracking_m``
  horizontally or outside the climb (:meth:`TrackingMonitor.update_takeoff`).
- :class:`VehicleMonitor`: what the vehicle says of itself — it left OFFBOARD (an RC override, a PX4 failsafe, a
  GCS), it disarmed, or it stopped hearing us (uplink lost while its telemetry still arrives). A vehicle that
  rebooted reports itself disarmed in its boot mode; the LinkMonitor names the restart from its boot time.

Fail closed: every comparison is written so that a NaN input (a tube radius, a position, a threshold) is a fault,
never a pass (``not err <= allowed`` rather than ``err > allowed``), and :class:`MonitorConfig` refuses non-finite
or non-positive thresholds.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, fields

import numpy as np

from flightsamp.bridge import px4

#: REQUEST_MESSAGE param1 for HEARTBEAT (message id 0).
_HEARTBEAT_ID = 0
#: PX4 main modes a pilot flies with the sticks: leaving OFFBOARD into one of them is an RC override.
PILOT_MODES = frozenset(int(m) for m in (px4.MainMode.MANUAL, px4.MainMode.ALTCTL, px4.MainMode.POSCTL,
                                         px4.MainMode.ACRO, px4.MainMode.STABILIZED))


@dataclass(frozen=True)
class MonitorConfig:
    """Thresholds of the monitors (s, m; counts). Non-finite or non-positive values are refused (``ValueError``):
    a NaN threshold would switch its monitor off (every comparison with NaN is false).

    The vehicle monitor: ``vehicle_poll_s``, how often the bridge asks for a HEARTBEAT while it flies (PX4 streams it
    at 1 Hz and refuses another rate); ``vehicle_confirm_s``, how soon after the arming ACK the vehicle must report
    OFFBOARD and armed (timed from the first request; None: 2 × ``link_stale_s``); ``vehicle_answer_s``, how long our
    requests may go unanswered (no COMMAND_ACK) while the vehicle is heard throughout (no gap in its telemetry longer
    than ``uplink_heard_s``, or two streaming periods of the bridge where that is longer) before the uplink counts as
    lost (None: ``link_stale_s``, the silence the link is allowed — so a setup that relaxes the one relaxes the other).
    :attr:`confirm_s` and :attr:`answer_s` are the values in force.
    ``takeoff_tracking_m``: the take-off leg's tracking bound on each axis (it has no tube).
    ``position_lag_m``: position mode only, added to the tracking allowance (k × tube + ``tracking_margin_m``): there
    PX4's own cascaded position controller flies the plan, with velocity and acceleration feedforward but no jerk
    feedforward, so it lags wherever the plan's acceleration changes (its thrust must tilt first). Measured with
    the PX4-like cascade of :mod:`flightsamp.sim.sitl.px4_control` (PX4 v1.15 default gains) on the window plan
    (``tools/bench/px4_lag.py``, docs/flying.md): worst error 0.23 m, 0.06 m beyond 3 × tube + 0.05 m; 0.2 m leaves
    room for loops slower than that model's. The tubes bound attitude mode's errors, where the plan's controller flies.
    """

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
    takeoff_tracking_m: float = 0.3
    position_lag_m: float = 0.2
    vehicle_poll_s: float = 0.01
    vehicle_confirm_s: float | None = None
    vehicle_answer_s: float | None = None
    uplink_heard_s: float = 0.02
    safe_action: str = "hold"   # or "land"

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None and f.name in ("vehicle_confirm_s", "vehicle_answer_s"):
                continue
            if f.name == "safe_action":
                if v not in ("hold", "land"):
                    raise ValueError(f"safe_action must be 'hold' or 'land', got {v!r}")
            elif f.type == "int":   # annotations are strings here (from __future__ import annotations)
                if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                    raise ValueError(f"monitor threshold {f.name} must be a whole number >= 1, got {v!r}")
            else:
                ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                if not ok or v < 0 or (v == 0 and f.name not in ("tracking_margin_m", "position_lag_m")):
                    raise ValueError(f"monitor threshold {f.name} must be a finite positive number, got {v!r}")

    @property
    def confirm_s(self) -> float:
        return self.vehicle_confirm_s if self.vehicle_confirm_s is not None else 2.0 * self.link_stale_s

    @property
    def answer_s(self) -> float:
        return self.vehicle_answer_s if self.vehicle_answer_s is not None else self.link_stale_s


#: Streams stamped with the vehicle's boot time (PX4's onboard link): one going back > 0.5 s is a restart.
BOOT_STAMPED = frozenset(("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "ODOMETRY", "ATTITUDE", "HIGHRES_IMU",
                          "POSITION_TARGET_LOCAL_NED", "ATTITUDE_TARGET"))


class LinkMonitor:
    name = "link"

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
        self._gap_unconfirmed = False
        self.fault: str | None = None
        self.fault_t: float | None = None

    def update(self, now: float, msg) -> None:
        self.last_rx = now
        t = msg.get_type()
        if t == "HEARTBEAT":
            self.last_heartbeat = now
        # every stream PX4 stamps with its boot time (ODOMETRY: attitude mode's state; HIGHRES_IMU in µs too)
        boot = msg.time_usec // 1000 if t in ("ODOMETRY", "HIGHRES_IMU") else getattr(msg, "time_boot_ms", None)
        if boot is not None and t in BOOT_STAMPED:
            if self.last_boot_ms is not None and boot + 500 < self.last_boot_ms:
                self._set(now, f"vehicle restarted (boot time {self.last_boot_ms} -> {boot} ms)")
            self.last_boot_ms = boot if self.last_boot_ms is None else max(boot, self.last_boot_ms) if boot + 500 >= self.last_boot_ms else boot
        seq = msg.get_seq()
        stamped = boot is not None and t in ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "ODOMETRY")
        if stamped:
            self._gap_unconfirmed = False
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
            if d > 1 and not stamped:
                # a jump in the sequence seen on a message without a boot time: a burst lost, or a vehicle that restarted
                # (its sequence starts again from 0); the next state message tells which
                self._gap_unconfirmed = True
        self.last_seq = seq
        self.seen.append(seq)

    def delay(self, now: float, delay_s: float) -> None:
        """A state sample arrived ``delay_s`` later than the fastest one (:class:`~flightsamp.bridge.clock.StampMap`)."""
        if not delay_s <= self.cfg.state_delay_s:   # NaN: a fault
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
        if n >= c.loss_count and not self._gap_unconfirmed:
            self._set(now, f"packet loss: {n} lost within {1000 * c.loss_window_s:.0f} ms")
        if len(self.anomalies) >= c.anomaly_count:
            self._set(now, f"link duplicates or reorders packets: {len(self.anomalies)} within {1000 * c.loss_window_s:.0f} ms")
        return self.fault


class MocapMonitor:
    name = "mocap"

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
        if self.fault is None and not np.all(np.isfinite(pose)):
            self.fault, self.fault_t = f"mocap pose not finite: {np.round(pose, 3).tolist()}", now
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
    """Position error against the plan's tube (plan time) and against the take-off leg (no tube: a fixed bound).

    A non-finite error or bound (a NaN tube radius or nominal state, a NaN position) is a fault, not a pass."""

    name = "tracking"

    def __init__(self, cfg: MonitorConfig, plan, mode: str = "attitude"):
        """``mode``: the flight's ("position": PX4's controller flies the plan, ``cfg.position_lag_m`` allowed more)."""
        self.cfg, self.plan = cfg, plan
        self.margin_m = cfg.tracking_margin_m + (cfg.position_lag_m if mode == "position" else 0.0)
        self.fault: str | None = None
        self.fault_t: float | None = None
        self.worst_ratio = 0.0
        self.takeoff_worst_m = 0.0

    def _judge(self, now: float, err, allowed, what: str) -> None:
        ratio = err / allowed
        worst = float(np.max(ratio)) if np.all(np.isfinite(ratio)) else math.inf
        self.worst_ratio = max(self.worst_ratio, worst)
        if not np.all(err <= allowed):          # NaN anywhere: a fault
            self.fault, self.fault_t = f"tracking error {np.round(err, 3).tolist()} m beyond {what}", now

    def update(self, now: float, plan_t: float, pos_enu) -> None:
        """A position (m, ENU) measured at plan time ``plan_t`` (s), judged against k × tube radius + margin."""
        tube = self.plan.tube_at(plan_t)
        if tube is None or self.fault is not None:
            return
        pn, r = tube
        err = np.abs(np.asarray(pos_enu, dtype=float) - pn)
        allowed = self.cfg.tracking_k * np.asarray(r, dtype=float) + self.margin_m
        if not (np.all(np.isfinite(pn)) and np.all(np.isfinite(allowed))):
            self.worst_ratio = math.inf
            self.fault, self.fault_t = (f"tracking: the plan's tube is not finite at plan t = {plan_t:.2f} s "
                                        f"(nominal {np.round(pn, 3).tolist()}, radius {np.round(r, 3).tolist()})"), now
            return
        self._judge(now, err, allowed, f"{self.cfg.tracking_k:g} x tube + {self.margin_m:g} m at plan t = {plan_t:.2f} s")

    def update_takeoff(self, now: float, leg_t: float, pos_enu, ref_enu, start_z_m: float) -> None:
        """A position (m, ENU) measured ``leg_t`` s into the take-off leg, against that leg's reference ``ref_enu``.

        Horizontally the error is bounded by ``takeoff_tracking_m``; vertically the vehicle may lag anywhere between
        the leg's start height ``start_z_m`` and the reference (PX4 spools up and ramps its climb after arming,
        MPC_SPOOLUP_TIME, MPC_TKO_RAMP_T), but not leave that span by more than the bound (a vehicle that never
        climbs meets the plan's tube at plan time 0). Plain floats: it runs on every state sample (250 Hz in
        attitude mode)."""
        if self.fault is not None:
            return
        x, y, z = float(pos_enu[0]), float(pos_enu[1]), float(pos_enu[2])
        rx, ry, rz = float(ref_enu[0]), float(ref_enu[1]), float(ref_enu[2])
        lo, hi = min(start_z_m, rz), max(start_z_m, rz)
        dev = max(abs(x - rx), abs(y - ry), lo - z, z - hi, 0.0)   # max() may drop a NaN: finiteness checked apart
        b = self.cfg.takeoff_tracking_m
        if not (math.isfinite(x + y + z + rx + ry + rz + start_z_m) and dev <= b):   # NaN, inf: a fault
            self.fault, self.fault_t = (f"tracking error {[round(x - rx, 3), round(y - ry, 3), round(z - rz, 3)]} m on the "
                                        f"take-off leg at t = {leg_t:.2f} s (beyond {b} m horizontally, or outside the climb)"), now
            return
        if dev > self.takeoff_worst_m:
            self.takeoff_worst_m = dev

    def check(self, now: float) -> str | None:
        return self.fault


class VehicleMonitor:
    """The vehicle's own reports: its mode and arming state, and whether it still hears us.

    PX4 streams HEARTBEAT (``custom_mode``, ``base_mode`` & 0x80 armed) at 1 Hz and refuses SET_MESSAGE_INTERVAL for
    it (``MavlinkReceiver::set_message_interval`` returns an error for message 0), EXTENDED_SYS_STATE (5 Hz) carries
    the landed and VTOL states but neither mode nor arming, and ODOMETRY/ATTITUDE carry no mode. So while it flies
    the bridge asks: REQUEST_MESSAGE (512, param1 0 = HEARTBEAT) every ``vehicle_poll_s``, which PX4 answers with a
    COMMAND_ACK addressed to us and a HEARTBEAT at once (``MavlinkReceiver::handle_request_message_command``).

    - :meth:`expect` (at the arming ACK): from now on the vehicle must be in ``custom_mode`` (OFFBOARD) and armed.
      Its first report that says so confirms it; none within ``confirm_s`` of our first request, the vehicle heard
      throughout, is a fault (a HEARTBEAT that was already under way before the switch does not count against it;
      timed from the request, so a bridge that was busy between the arming ACK and its first tick is not mistaken
      for a silent vehicle).
    - After that, a HEARTBEAT that reports another mode ("vehicle left OFFBOARD": an RC override, a PX4 failsafe, a
      GCS) or disarmed ("vehicle disarmed"; a rebooted vehicle too) is a fault at once.
    - Uplink: each COMMAND_ACK to one of our requests proves the vehicle hears us. A request unanswered for
      ``answer_s`` while the vehicle was heard (its messages never more than the heard gap apart: the downlink
      works, the vehicle runs; after a gap the time counts from the vehicle's return) is a fault ("uplink lost").
      A silent vehicle is the link monitor's (link stale); one that stalled and then catches up (its streams resume
      a moment before it reads what queued for it) is neither.

    ``sysid``/``compid``: ours (a COMMAND_ACK addressed elsewhere is not an answer to us); None: any.
    ``tick_s``: the bridge's streaming period (it reads the link once a tick, so arrivals are that far apart).
    ``answer_wait_max_s``: the longest a request of ours waited for an answer while flying.
    """

    name = "vehicle"

    def __init__(self, cfg: MonitorConfig, sysid: int | None = None, compid: int | None = None, tick_s: float = 0.0):
        self.cfg = cfg
        self.heard_gap_s = max(cfg.uplink_heard_s, 2.0 * tick_s)
        self.sysid, self.compid = sysid, compid
        self.expected_mode: int | None = None
        self.expect_t: float | None = None
        self.confirmed = False
        self.mode: int | None = None           # the last reported custom_mode
        self.armed: bool | None = None
        self.report_t: float | None = None
        self.last_rx: float | None = None
        self.heard_since: float | None = None     # start of the current run of messages with no gap > heard_gap_s
        self.last_poll_t: float | None = None
        self.first_poll_t: float | None = None    # our first request since expect()
        self.pending_since: float | None = None   # send time of the oldest request not answered since the last answer
        self.requests = 0
        self.answers = 0
        self.answer_wait_max_s = 0.0
        self.fault: str | None = None
        self.fault_t: float | None = None

    # ---------------------------------------------------------------- inputs
    def expect(self, now: float, custom_mode: int = px4.OFFBOARD) -> None:
        """From ``now`` the vehicle must report ``custom_mode`` and armed."""
        self.expected_mode, self.expect_t, self.confirmed = int(custom_mode), now, False
        self.first_poll_t = None

    def release(self) -> None:
        """Stop expecting a mode (the flight ended or a safe action changes it); the last reports stay readable."""
        self.expected_mode = None
        self.pending_since = None

    def poll_due(self, now: float) -> bool:
        """Time to ask for a HEARTBEAT (only while expecting a mode)."""
        return self.expected_mode is not None and (self.last_poll_t is None or now - self.last_poll_t >= self.cfg.vehicle_poll_s - 1e-9)

    def request(self, mav, target_system: int, target_component: int):
        """The REQUEST_MESSAGE (HEARTBEAT) to send (a pymavlink message built with ``mav``)."""
        return mav.command_long_encode(target_system, target_component, px4.MAV_CMD_REQUEST_MESSAGE, 0,
                                       _HEARTBEAT_ID, 0, 0, 0, 0, 0, 0)

    def polled(self, now: float) -> None:
        """A request was sent at ``now``."""
        self.last_poll_t = now
        if self.first_poll_t is None:
            self.first_poll_t = now
        self.requests += 1
        if self.pending_since is None:
            self.pending_since = now

    def update(self, now: float, msg) -> None:
        """Any message from the vehicle (pinned to the autopilot), arrived at ``now``."""
        if self.last_rx is None or not now - self.last_rx <= self.heard_gap_s:
            self.heard_since = now
        self.last_rx = now
        t = msg.get_type()
        if t == "HEARTBEAT":
            if msg.get_srcComponent() != 1 or msg.autopilot != px4.MAV_AUTOPILOT_PX4:
                return
            self.mode = int(msg.custom_mode)
            self.armed = bool(msg.base_mode & px4.MAV_MODE_FLAG_SAFETY_ARMED)
            self.report_t = now
            self._judge(now)
        elif t == "COMMAND_ACK" and msg.command == px4.MAV_CMD_REQUEST_MESSAGE and self._to_us(msg):
            self.answers += 1
            if self.pending_since is not None:
                self.answer_wait_max_s = max(self.answer_wait_max_s, now - self.pending_since)
            self.pending_since = None

    def _to_us(self, msg) -> bool:
        ts, tc = getattr(msg, "target_system", 0), getattr(msg, "target_component", 0)
        return (self.sysid is None or ts in (0, self.sysid)) and (self.compid is None or tc in (0, self.compid))

    def _judge(self, now: float) -> None:
        if self.expected_mode is None or self.fault is not None:
            return
        ok = self.armed and self.mode == self.expected_mode
        if not self.confirmed:
            self.confirmed = bool(ok)   # a report that does not match yet may predate the switch
            return
        if not self.armed:
            self._set(now, f"vehicle disarmed (it reports {px4.mode_name(self.mode)}, disarmed)")
        elif self.mode != self.expected_mode:
            main, _ = px4.decode_custom_mode(self.mode)
            who = "the pilot's mode: an RC override" if main in PILOT_MODES else "a failsafe or a GCS"
            self._set(now, f"vehicle left {px4.mode_name(self.expected_mode)}: it reports {px4.mode_name(self.mode)} ({who})")

    def _set(self, now: float, why: str) -> None:
        if self.fault is None:
            self.fault, self.fault_t = why, now

    # ---------------------------------------------------------------- verdict
    def check(self, now: float) -> str | None:
        c = self.cfg
        if self.fault is not None or self.expected_mode is None:
            return self.fault
        if self.last_rx is None or not now - self.last_rx <= self.heard_gap_s:
            return self.fault      # the vehicle is silent now: the link monitor's to judge; these windows wait
        if not self.confirmed and self.first_poll_t is not None and not now - max(self.first_poll_t, self.heard_since) <= c.confirm_s:
            said = ("no report" if self.mode is None else
                    f"it reports {px4.mode_name(self.mode)}, {'armed' if self.armed else 'disarmed'}")
            self._set(now, f"vehicle did not report {px4.mode_name(self.expected_mode)} and armed within "
                           f"{1000 * c.confirm_s:.0f} ms ({said})")
        if self.pending_since is not None:
            waited = now - max(self.pending_since, self.heard_since)   # unanswered while the vehicle was heard
            if not waited <= c.answer_s:
                self._set(now, f"uplink lost: the vehicle answered none of our requests for {1000 * waited:.0f} ms "
                               "while its telemetry kept arriving")
        return self.fault

    @property
    def pilot_has_control(self) -> bool:
        """The vehicle reports a mode the pilot flies with the sticks (the bridge must not take it back)."""
        return self.mode is not None and px4.decode_custom_mode(self.mode)[0] in PILOT_MODES
