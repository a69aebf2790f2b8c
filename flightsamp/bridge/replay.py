"""Replaying a flight log: its setpoints and mocap poses sent again, on their recorded schedule, to a vehicle.

>>> streams = load_replay("flight.mcap")                                             # doctest: +SKIP
>>> res = replay_link(streams, Link.open("udp://:14540"), ReplayConfig(speed=1.0), log=LogWriter("replay.mcap", source="replay"))  # doctest: +SKIP
>>> from flightsamp.sim.sitl.replay import replay_embedded                            # doctest: +SKIP
>>> res = replay_embedded(streams, ReplayConfig(speed=None), log=LogWriter("replay.mcap", source="replay"))  # doctest: +SKIP

What is replayed (:func:`load_replay`):

- **setpoints**: ``/setpoint`` (what the bridge sent), else ``/desired`` (the reference: an imported real flight), as
  SET_POSITION_TARGET_LOCAL_NED through the bridge's own validation (:func:`~flightsamp.bridge.setpoints.masked_position_target`;
  a setpoint outside the limits is not sent and counted, as in a flight). NaN velocity, acceleration, yaw or yaw rate
  (PX4's position-only setpoints in an imported ULog) are absent fields: their type_mask ignore bits are set and 0.0 is
  sent in their place, never a NaN. Attitude-mode flights are replayed as position
  setpoints of the same desired states (their attitude targets depended on the state at the time and are not logged).
- **mocap**: ``/mocap/pose`` (raw poses at their capture time), else ``/vision`` (the poses the bridge forwarded),
  through :class:`~flightsamp.bridge.mocap.ReplaySource` and the bridge's
  :class:`~flightsamp.bridge.mocap.VisionForwarder` (NED/FRD conversion, ODOMETRY or VISION_POSITION_ESTIMATE) with
  the bridge's mocap monitor watching (stale or frozen streams are reported as events, the replay goes on). Records
  that are not poses (drop-outs with a zero quaternion, non-finite values) are left out and counted, never sent.

Sequence: handshake (the autopilot's HEARTBEAT, telemetry streams asked for as a flight does); with setpoints, the first
one streamed for ``stream_before_offboard_s``, OFFBOARD and arming; then every message at ``t_first + (t - t_first) /
speed`` in order (ties: setpoints first); then the end action (land and wait for the disarm, or hold). Only mocap: no
mode change, no arming.

Two vehicles:

- :func:`flightsamp.sim.sitl.replay.replay_embedded`: the SIL vehicle in this process in **lockstep** (:class:`~flightsamp.bridge.clock.ManualClock`,
  one physics period at a time; loopback UDP delivers during ``sendto``): the same log gives the same replayed log,
  message for message and bit for bit, telemetry included. ``speed`` paces it against the wall clock (None: as fast as
  the CPU goes).
- :func:`replay_link`: a vehicle over a MAVLink URL (PX4 SITL or real) on the wall clock × ``speed``.

The replayed session is logged (when ``log`` is given) on the **recording's time base**: a message sent for a recorded
one at ``t`` is logged at ``t`` (lockstep: exactly; over a link: at ``t_first`` + the clock time elapsed since the first
message × speed), telemetry likewise, so the replay and the recording overlay in ``flightsamp review``.

The handshake, commands and message dispatch are the flight's (:class:`~flightsamp.bridge.session.FlightSession`,
which :class:`Replayer` drives as :class:`~flightsamp.bridge.fly.Bridge` does).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from flightsamp.bridge import px4, telemetry
from flightsamp.bridge.flight_config import SessionConfig
from flightsamp.bridge.fly import next_phase_time
from flightsamp.bridge.link import mavlink
from flightsamp.bridge.mocap import ReplaySource, TimeSync, VisionForwarder
from flightsamp.bridge.monitors import MocapMonitor
from flightsamp.bridge.session import FlightSession, desired_record, state_record
from flightsamp.bridge.setpoints import SetpointError, SetpointLimits, masked_position_target
from flightsamp.control.rotations import pose_is_valid

log = logging.getLogger(__name__)

#: Event kinds on the replay timeline (ties at one time: setpoints first).
SETPOINT, MOCAP = 0, 1


class ReplayError(ValueError):
    """A log that cannot be replayed (one line, for the CLI)."""


@dataclass(frozen=True)
class ReplayStreams:
    """The streams of a log to replay.

    Attributes
    ----------
    path : str   the log.
    flight : Flight   the log read (:func:`flightsamp.logs.flight.read_flight`).
    setpoint_topic : ``"/setpoint"``, ``"/desired"`` or ``""`` (none replayed).
    setpoint_t_ns : (n,) int64 log times, ns.   setpoints : (n, 11) desired states ``[pos vel acc yaw yaw_rate]``, ENU.
    mocap_topic : ``"/mocap/pose"``, ``"/vision"`` or ``""``.
    mocap_t_ns : (m,) int64 log times, ns.      mocap : ReplaySource or None (pos (m, 3) m, quat (m, 4) scalar-first).
    mocap_invalid : poses of the log left out: not poses (drop-outs with a zero quaternion, non-finite values;
        :func:`flightsamp.logs.flight.valid_pose_mask`), never sent.
    """

    path: str
    flight: object
    setpoint_topic: str
    setpoint_t_ns: np.ndarray
    setpoints: np.ndarray
    mocap_topic: str
    mocap_t_ns: np.ndarray
    mocap: ReplaySource | None
    mocap_invalid: int = 0

    @property
    def t_first_ns(self) -> int:
        return int(min(a[0] for a in (self.setpoint_t_ns, self.mocap_t_ns) if len(a)))

    @property
    def duration_s(self) -> float:
        ends = [a[-1] for a in (self.setpoint_t_ns, self.mocap_t_ns) if len(a)]
        return (max(ends) - self.t_first_ns) * 1e-9

    def timeline(self) -> list[tuple[int, int, int]]:
        """``(log_time_ns, kind, index)`` of every message to send, in sending order."""
        ev = [(int(t), SETPOINT, i) for i, t in enumerate(self.setpoint_t_ns.tolist())]
        ev += [(int(t), MOCAP, i) for i, t in enumerate(self.mocap_t_ns.tolist())]
        ev.sort()
        return ev

    def start_pose(self) -> tuple[tuple[float, float, float], float]:
        """Where an embedded vehicle starts: on the ground under the first mocap pose (else the first setpoint), yaw."""
        if self.mocap is not None:
            p, q = self.mocap.pos[0], self.mocap.quat[0]
            yaw = math.atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))
        else:
            p, yaw = self.setpoints[0, 0:3], float(self.setpoints[0, 9])
        return (float(p[0]), float(p[1]), 0.0), float(yaw)


def _ns(flight, time_s: np.ndarray) -> np.ndarray:
    return flight.epoch_ns + np.round(np.asarray(time_s, dtype=float) * 1e9).astype(np.int64)


def _vision_series(path, epoch_ns: int):
    from flightsamp.logs.flight import Series
    from flightsamp.logs.mcap_reader import iter_messages

    t, p, q = [], [], []
    for _, t_ns, m in iter_messages(path, topics=["/vision"]):
        if isinstance(m, dict) and m.get("pos") is not None and m.get("quat") is not None:
            t.append(t_ns)
            p.append([np.nan if v is None else v for v in m["pos"]])
            q.append([np.nan if v is None else v for v in m["quat"]])
    if not t:
        return None
    return Series((np.array(t, dtype=np.int64) - epoch_ns) * 1e-9, {"pos": np.array(p, float), "quat": np.array(q, float)})


def load_replay(path, *, setpoints: str = "auto", mocap: str = "auto", start_s: float = 0.0, end_s: float | None = None) -> ReplayStreams:
    """Read the streams of ``path`` to replay.

    ``setpoints``: ``auto`` (``/setpoint``, else ``/desired``), ``setpoint``, ``desired`` or ``none``; ``mocap``: ``auto``
    (``/mocap/pose``, else ``/vision``), ``pose``, ``vision`` or ``none``. ``start_s``/``end_s``: the window, s from the
    first message of the chosen streams. Raises :class:`ReplayError` when nothing is left to replay.
    """
    from flightsamp.logs.flight import Series, read_flight, valid_pose_mask
    from flightsamp.logs.mcap_reader import LogError

    if setpoints not in ("auto", "setpoint", "desired", "none") or mocap not in ("auto", "pose", "vision", "none"):
        raise ReplayError(f"setpoints must be auto|setpoint|desired|none and mocap auto|pose|vision|none, got {setpoints!r}, {mocap!r}")
    if not (start_s >= 0 and (end_s is None or end_s > start_s)):
        raise ReplayError(f"the window must satisfy 0 <= start < end, got start {start_s}, end {end_s}")
    try:
        flight = read_flight(path)
    except LogError as e:
        raise ReplayError(str(e)) from None
    sp_topic, sp = "", None
    for topic, attr in (("/setpoint", "setpoints"), ("/desired", "reference")):
        s = getattr(flight, attr)
        if setpoints in ("auto", topic[1:]) and s is not None and len(s) and not sp_topic:
            sp_topic, sp = topic, s
    if setpoints not in ("auto", "none") and not sp_topic:
        raise ReplayError(f"{path}: no /{setpoints} messages")
    mc_topic, mc = "", None
    if mocap in ("auto", "pose") and flight.mocap is not None and len(flight.mocap):
        mc_topic, mc = "/mocap/pose", flight.mocap
    elif mocap in ("auto", "vision"):
        mc = _vision_series(path, flight.epoch_ns)
        mc_topic = "/vision" if mc is not None else ""
    if mocap not in ("auto", "none") and not mc_topic:
        raise ReplayError(f"{path}: no {'/mocap/pose' if mocap == 'pose' else '/vision'} messages")
    if not sp_topic and not mc_topic:
        raise ReplayError(f"{path}: nothing to replay (no /setpoint, /desired, /mocap/pose or /vision messages)")

    sp_t = _ns(flight, sp.time_s) if sp_topic else np.zeros(0, np.int64)
    mc_t = _ns(flight, mc.time_s) if mc_topic else np.zeros(0, np.int64)
    t_first = int(min(a[0] for a in (sp_t, mc_t) if len(a)))
    lo = t_first + int(round(start_s * 1e9))
    hi = t_first + int(round(end_s * 1e9)) if end_s is not None else np.iinfo(np.int64).max
    Q = np.zeros((0, 11))
    if sp_topic:
        keep = (sp_t >= lo) & (sp_t <= hi)
        n = int(keep.sum())
        Q = np.zeros((n, 11))
        for name, sl in (("pos", slice(0, 3)), ("vel", slice(3, 6)), ("acc", slice(6, 9)), ("yaw", 9), ("yaw_rate", 10)):
            if name in sp:
                Q[:, sl] = np.asarray(sp[name], float)[keep]
        sp_t = sp_t[keep]
        if not n:
            sp_topic = ""
    source = None
    n_invalid = 0
    if mc_topic:
        keep = (mc_t >= lo) & (mc_t <= hi)
        valid = valid_pose_mask(mc["pos"], mc["quat"])
        n_invalid = int((keep & ~valid).sum())
        keep &= valid
        mc_t = mc_t[keep]
        if len(mc_t):
            sub = Series(mc.time_s[keep], {"pos": np.asarray(mc["pos"], float)[keep], "quat": np.asarray(mc["quat"], float)[keep]})
            source = ReplaySource(replace(flight, mocap=sub))
        else:
            mc_topic = ""
    if not sp_topic and not mc_topic:
        raise ReplayError(f"{path}: no message to replay from {start_s} s" + (f" to {end_s} s" if end_s is not None else "")
                          + f" (the log has {(max(a[-1] for a in (sp_t, mc_t) if len(a)) - t_first) * 1e-9:.2f} s)")
    return ReplayStreams(str(path), flight, sp_topic, sp_t, Q, mc_topic, mc_t, source, n_invalid)


@dataclass(frozen=True)
class ReplayConfig(SessionConfig):
    """Options of a replay (SI units, clock seconds); the timeouts, retries, OFFBOARD request, state stream and
    monitors are a flight's (:class:`~flightsamp.bridge.flight_config.SessionConfig`).

    speed : replay speed (1: as recorded; None: as fast as possible, embedded vehicle only).
    vision_message : ``odometry`` or ``vision``.  end_action : ``land``, ``hold`` or ``none`` after the last message
    (only when setpoints are replayed).  limits : the setpoints' validation (default: no geofence, the bridge's speed
    and acceleration limits).  stream_before_offboard_s : first setpoint streamed before OFFBOARD.
    offboard_attempts : OFFBOARD requests before giving up, the stream kept up between them (as ``fly``).
    telemetry_rate_hz : LOCAL_POSITION_NED and ATTITUDE_QUATERNION asked for (as a flight does).
    """

    speed: float | None = 1.0
    vision_message: str = "odometry"
    end_action: str = "land"
    limits: SetpointLimits = field(default_factory=SetpointLimits)

    def __post_init__(self):
        super().__post_init__()
        if self.speed is not None and not (self.speed > 0 and math.isfinite(self.speed)):
            raise ValueError(f"replay speed must be positive, got {self.speed}")
        if self.end_action not in ("land", "hold", "none"):
            raise ValueError(f"end action must be land, hold or none, got {self.end_action!r}")
        if self.vision_message not in ("odometry", "vision"):
            raise ValueError(f"vision message must be odometry or vision, got {self.vision_message!r}")


@dataclass
class ReplayResult:
    """What the replay did. ``ok``: every message was sent on schedule and the vehicle accepted OFFBOARD and arming (when
    setpoints were replayed)."""

    ok: bool = False
    message: str = ""
    setpoints_sent: int = 0
    setpoints_invalid: int = 0
    mocap_sent: int = 0
    mocap_invalid: int = 0
    duration_s: float = 0.0
    vehicle: str = ""
    landed: bool | None = None
    mocap_fault: str | None = None
    events: list = field(default_factory=list)

    def summary(self) -> dict:
        return {"ok": self.ok, "message": self.message, "vehicle": self.vehicle, "setpoints_sent": self.setpoints_sent,
                "setpoints_invalid": self.setpoints_invalid, "mocap_sent": self.mocap_sent, "mocap_invalid": self.mocap_invalid,
                "duration_s": self.duration_s,
                "landed": self.landed, "mocap_fault": self.mocap_fault}


class Replayer(FlightSession):
    """One replay over ``link``.

    ``clock``: ``now()`` in s (clock time runs as log time; a speed is the clock's). ``step``: how time passes —
    ``run_to(tau, pump)`` lets clock time reach ``tau`` calling ``pump()`` to handle what arrived, ``sent()`` after each
    message sent, ``exact``: messages go out exactly at their clock time (lockstep), so they are logged at their recorded
    time. ``t_us``: the capture time of a replayed frame in the companion's clock, µs (None: CLOCK_MONOTONIC now; with
    a function, TIMESYNC answers use the same clock).
    """

    def __init__(self, streams: ReplayStreams, link, cfg: ReplayConfig, clock, step, log=None, t_us=None, vehicle=""):
        self.s, self.link, self.cfg, self.clock, self.step = streams, link, cfg, clock, step
        self.log = log
        self.t_us = t_us                       # capture time of a replayed frame in the companion's clock, µs
        self.res = ReplayResult(vehicle=vehicle)
        self._init_session()
        self.pos = self.vel = self.quat = self.omega = None
        self.timesync = TimeSync(now_ns=lambda: int(self.clock.now() * 1e9)) if t_us is not None else TimeSync()
        self.mocap_mon = MocapMonitor(cfg.monitors)
        self.forwarder = VisionForwarder(link, cfg.vision_message) if streams.mocap is not None else None
        self.tau0 = None                        # clock time of the first message
        self._stream_sp = None
        self._stream_last = -math.inf
        self._pre: list = []

    # ------------------------------------------------------------------ time bases
    def _log_ns(self, tau: float) -> int:
        """The recording's time of clock time ``tau`` (clock time runs as log time: the speed is in the clock)."""
        return max(0, self.s.t_first_ns + int(round((tau - self.tau0) * 1e9)))

    def _write(self, topic: str, message, tau: float) -> None:
        """Log at clock time ``tau``; before the first message (setup) held until its clock time is known."""
        if self.log is None:
            return
        if self.tau0 is None:
            self._pre.append((topic, message, tau))
        else:
            t = self._log_ns(tau)
            if hasattr(message, "timestamp"):
                from flightsamp.logs.mcap_writer import _stamp

                _stamp(message.timestamp, t)
            self.log.write(topic, message, t)

    def _start_timeline(self) -> None:
        self.tau0 = self.clock.now()
        pre, self._pre = self._pre, []
        for topic, message, tau in pre:
            self._write(topic, message, tau)
        f = self.s.flight
        if self.log is not None and f.desired is not None:   # the recording's plan: review and conformance work on the replay
            from flightsamp.logs.flight import plan_message

            self.log.write("/plan", plan_message(f.desired, f.plan), self.s.t_first_ns)

    def _phase(self, text: str) -> None:
        """Progress of the replay (``replay t t/T s`` every :data:`~flightsamp.bridge.fly.PHASE_PLAN_PERIOD_S` of log
        time, as ``fly``'s plan-time line): one INFO record of this module's logger (the CLI prints it live on
        stderr), not an event of the log."""
        log.info("%s", text)

    def _event(self, text: str, level: str = "INFO") -> None:
        now = self.clock.now()
        self.res.events.append((now, text))
        log.info("replay: %s", text)
        if self.log is not None:
            from flightsamp.logs.mcap_writer import log_message

            self._write("/events", log_message(text, level, name="replay", t_ns=0), now)

    # ------------------------------------------------------------------ link
    def send(self, msg) -> None:
        self.link.send(msg)
        self.step.sent()

    _send = send

    def pump(self) -> None:
        for m in self.link.recv(0.0):
            self._dispatch(m, self.clock.now())

    def _rejected(self, m, err) -> None:
        """An absurd message must not stop the replay (as in the bridge)."""
        log.debug("replay ignored %s: %s", m.get_type(), err)

    def _telemetry(self, t: str, m, now: float) -> None:
        if t == "LOCAL_POSITION_NED":
            self.pos, self.vel, _ = telemetry.local_position(m)  # a rejected message: TelemetryError, see _rejected
            self._record_state()
        elif t == "ATTITUDE_QUATERNION":
            self.quat, self.omega, _ = telemetry.attitude_quaternion(m)

    def _record_state(self) -> None:
        if self.log is not None and self.quat is not None:
            self._write("/state", state_record(self.pos, self.vel, self.quat, self.omega), self.clock.now())

    def wait_until(self, tau: float) -> None:
        """Let clock time run to ``tau`` with telemetry handled and the pre-OFFBOARD stream kept alive."""
        while True:
            nxt = min(tau, self._stream_last + 0.02) if self._stream_sp is not None else tau
            self.step.run_to(nxt, self.pump)
            if self._stream_sp is not None and self.clock.now() >= self._stream_last + 0.02 - 1e-9:
                self.send(self._stream_sp.message(self.link.mav, self._boot_ms(), *self.target))
                self._stream_last = self.clock.now()
            if self.clock.now() >= tau - 1e-9:
                return

    def _ack_wait(self, deadline: float) -> None:
        self.wait_until(min(self.clock.now() + 0.01, deadline))

    def _await(self, dt_s: float) -> None:
        self.wait_until(self.clock.now() + dt_s)

    # ------------------------------------------------------------------ phases
    def handshake(self) -> bool:
        if not self._await_autopilot(self.clock.now() + self.cfg.handshake_timeout_s):
            return False
        self._event(f"autopilot sysid {self.target[0]} compid {self.target[1]}, mode {px4.mode_name(self.heartbeat.custom_mode)}")
        for msg_id in (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION):
            self.command(px4.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / self.cfg.telemetry_rate_hz)
        return True

    def _setpoint(self, qd):
        """The position target of ``qd`` (11 desired-state values, arena ENU), or None when it fails validation (counted
        in ``res.setpoints_invalid``, the first five as WARNING events)."""
        try:
            return masked_position_target(qd, self.cfg.limits)
        except SetpointError as e:
            self.res.setpoints_invalid += 1
            if self.res.setpoints_invalid <= 5:
                self._event(f"setpoint not sent: {e}", "WARNING")
            return None

    def run(self) -> ReplayResult:
        s, c, r = self.s, self.cfg, self.res
        if not self.handshake():
            r.message = "no HEARTBEAT from a PX4 autopilot (component 1, autopilot 12)"
            return r
        if s.setpoint_topic and not self._offboard_and_arm():
            return r
        self._start_timeline()
        self._event(f"replaying {s.path}: {len(s.setpoint_t_ns)} setpoints ({s.setpoint_topic or 'none'}), "
                    f"{len(s.mocap_t_ns)} mocap poses ({s.mocap_topic or 'none'}), {s.duration_s:.2f} s of log")
        # the first setpoint stays streamed until the timeline's first setpoint is due (the mocap of a flight starts
        # before its setpoints: the bridge streamed the first setpoint, switched to OFFBOARD and armed meanwhile)
        t_first = s.t_first_ns
        n_sp = len(s.setpoint_t_ns)
        end_mode = {"land": px4.LAND, "hold": px4.HOLD}.get(c.end_action) if s.setpoint_topic else None
        t_phase = 0.0   # log time (s from the first message) of the next "replay t t/T" line
        for t_ns, kind, i in s.timeline():
            self.wait_until(self.tau0 + (t_ns - t_first) * 1e-9)
            t_done = self.clock.now() - self.tau0
            if t_done >= t_phase - 1e-9 and t_phase <= s.duration_s + 1e-9:
                self._phase(f"replay t {t_done:.1f}/{s.duration_s:.1f} s")
                t_phase = next_phase_time(t_done)
            t_log = t_ns if self.step.exact else self._log_ns(self.clock.now())
            if kind == SETPOINT:
                self._replay_setpoint(i, t_log, end_mode if i == n_sp - 1 else None)
            else:
                self._replay_mocap(i, t_log)
        r.duration_s = self.clock.now() - self.tau0
        self._end_action(end_mode)
        r.ok = True
        r.message = "replayed" + (f"; {r.setpoints_invalid} setpoints failed validation and were not sent" if r.setpoints_invalid else "")
        return r

    def _offboard_and_arm(self) -> bool:
        """Streams the log's first valid setpoint, switches to OFFBOARD and arms; False (``res.message`` says why, an
        ERROR event) when the setpoints fail validation or PX4 refuses."""
        s, r = self.s, self.res
        # the stream before OFFBOARD: the first valid of the first 50 (not counted: each is validated again, and
        # counted once, when its turn on the timeline comes)
        first = None
        for q in s.setpoints[:50]:
            try:
                first = masked_position_target(q, self.cfg.limits)
                break
            except SetpointError:
                continue
        if first is None:
            r.message = "the first setpoints of the log fail validation"
            return False
        self._stream_sp, self._stream_last = first, -math.inf
        why = self.offboard_and_arm(self.set_mode, lambda s: self.wait_until(self.clock.now() + s))
        if why is not None:
            r.message = why
            self._event(r.message, "ERROR")
            return False
        self._event("offboard and armed")
        return True

    def _replay_setpoint(self, i: int, t_log: int, end_mode) -> None:
        """Sends the log's setpoint ``i`` if it passes validation (logged at ``t_log``, ns); ``end_mode`` (the last
        setpoint's, None before it): the end action, set once without waiting for its acknowledgement."""
        r = self.res
        self._stream_sp = None
        qd = self.s.setpoints[i]
        sp = self._setpoint(qd)
        if sp is not None:
            self.send(sp.message(self.link.mav, self._boot_ms(), *self.target))
            r.setpoints_sent += 1
            if self.log is not None:
                self.log.write("/setpoint", desired_record(qd, sp.type_mask), t_log)
        if end_mode is not None:
            # as the bridge after its last setpoint: the end action now, sent once (acknowledged later), the mocap goes on
            self.set_mode(end_mode, wait=False)
            self._event(f"last setpoint sent: {self.cfg.end_action}")

    def _replay_mocap(self, i: int, t_log: int) -> None:
        """Forwards the log's mocap pose ``i`` (a drop-out or NaN is counted, never sent nor shown to the monitor),
        after the mocap monitor has seen it; logged at ``t_log`` (ns)."""
        r = self.res
        t_us = self.t_us() if self.t_us is not None else None
        f = self.s.mocap.frame_at(i, t_us)
        if not pose_is_valid(f.pos, f.quat):
            r.mocap_invalid += 1
            return
        moving = self.vel is not None and float(np.linalg.norm(self.vel)) > 0.2
        self.mocap_mon.update(self.clock.now(), f.pos, f.quat, moving)
        fault = self.mocap_mon.check(self.clock.now())
        if fault and r.mocap_fault is None:
            r.mocap_fault = fault
            self._event(f"mocap monitor: {fault} (replay goes on)", "WARNING")
        self.forwarder.send(f)                  # a pose (checked above): the forwarder sends it
        self.step.sent()
        r.mocap_sent += 1
        if self.log is not None:
            from flightsamp.logs.mcap_writer import PoseSample

            self.log.write("/mocap/pose", PoseSample(t_log, f.pos, f.quat), t_log)
            self.log.write("/vision", {"pos": f.pos.tolist(), "quat": f.quat.tolist(), "message": self.cfg.vision_message}, t_log)

    def _end_action(self, end_mode) -> None:
        """After the timeline: the end action acknowledged (retried until it is); for LAND, waits up to
        ``land_timeout_s`` for the vehicle to disarm (``res.landed``)."""
        c, r = self.cfg, self.res
        if end_mode is not None:
            ack = self.acks.get(px4.MAV_CMD_DO_SET_MODE)
            if ack != px4.MAV_RESULT_ACCEPTED:
                ack = self.set_mode(end_mode)          # retried until acknowledged
            self._event(f"{c.end_action} (COMMAND_ACK {ack})")
        if end_mode == px4.LAND:
            deadline = self.clock.now() + c.land_timeout_s
            r.landed = False
            while self.clock.now() < deadline:
                if self.heartbeat is not None and not self.heartbeat.base_mode & px4.MAV_MODE_FLAG_SAFETY_ARMED:
                    r.landed = True
                    self._event("landed and disarmed")
                    break
                self.wait_until(self.clock.now() + 0.05)
            if not r.landed:
                self._event("landing not confirmed within the timeout", "WARNING")


class _WallSteps:
    """Time for a vehicle over a link: the wall clock × speed."""

    exact = False

    def __init__(self, link, clock):
        self.link, self.clock = link, clock

    def sent(self) -> None:
        pass

    def run_to(self, tau: float, pump) -> None:
        while True:
            rem = self.clock.wall_seconds(tau - self.clock.now())
            if rem <= 0:
                pump()
                return
            if rem > 0.002:
                self.link.wait_readable(min(rem - 0.001, 0.005))
                pump()
            else:
                self.clock.sleep_until(tau)


def replay_link(streams: ReplayStreams, link, cfg: ReplayConfig | None = None, *, log=None, vehicle: str = "") -> ReplayResult:
    """Replay to a vehicle over ``link`` (:class:`~flightsamp.bridge.link.Link`) on the wall clock × ``cfg.speed``."""
    from flightsamp.bridge.clock import WallClock

    cfg = cfg or ReplayConfig()
    if cfg.speed is None:
        raise ValueError("a vehicle over a link runs in real time: give a speed (as fast as possible needs the embedded vehicle)")
    clock = WallClock(cfg.speed)
    return Replayer(streams, link, cfg, clock, _WallSteps(link, clock), log=log, vehicle=vehicle or "link").run()


def replay_log_metadata(streams: ReplayStreams, cfg: ReplayConfig, vehicle: str) -> dict:
    """``flightsamp`` metadata of a replayed session's log (the recording's clock and origin, what was replayed)."""
    md = streams.flight.metadata
    return {"replay_of": streams.path, "replay_of_plan_hash": md.get("plan_hash", ""), "replay_speed": "max" if cfg.speed is None else cfg.speed,
            "replay_vehicle": vehicle, "replay_setpoints": streams.setpoint_topic, "replay_mocap": streams.mocap_topic,
            "flight": f"{streams.flight.name} (replay)", "clock_of_recording": md.get("clock", "unix"),
            "wall_start_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
