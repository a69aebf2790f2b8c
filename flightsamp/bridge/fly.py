"""Flying a plan: handshake, preflight, the setpoint streaming loop, monitors and safe actions.

>>> result = fly(plan, link, FlyConfig(mode="position"), log=LogWriter("f.mcap", source="fly"))   # doctest: +SKIP

Sequence (:meth:`Bridge.run`): wait for the autopilot's HEARTBEAT (component 1, autopilot 12) and pin its
sysid/compid; ask for the streams the flight needs (SET_MESSAGE_INTERVAL); read the pose; preflight: the plan inside
the geofence and the setpoint limits at every sample, then the vehicle gate (PX4 parameters, stream rates, TIMESYNC,
pre-arm, battery, vision fusion), then the vehicle inside the geofence and the start within ``max_start_offset_m``
horizontally of it (the plan hash logged); build the approach (a kinospline from the vehicle at rest to the plan's start: the
take-off); stream the first setpoint for ``stream_before_offboard_s`` (PX4 refuses OFFBOARD otherwise); OFFBOARD; arm;
fly approach + plan at ``rate_hz`` on deadlines of the bridge clock; then hold ``hold_after_s`` and land (or hold).
Every timeout and deadline is bridge-clock time.
A monitor fault stops the plan and runs the safe action (hold: AUTO.LOITER, land: AUTO.LAND); when the vehicle itself
reports a mode the pilot flies (an RC override) or the safe action's mode, nothing is commanded (the bridge never takes
the vehicle back from its pilot). Ctrl-C: hold, then land.

From the arming ACK to the end of the streaming loop (the take-off leg included) the vehicle monitor
(:class:`~flightsamp.bridge.monitors.VehicleMonitor`) asks for a HEARTBEAT every ``vehicle_poll_s`` (10 ms) and faults
when the vehicle reports a mode other than OFFBOARD, reports itself disarmed, or stops answering while its telemetry
still arrives (uplink lost); the take-off leg is tracked against its kinospline (``takeoff_tracking_m``).

Setpoints: position mode sends SET_POSITION_TARGET_LOCAL_NED with position, velocity, acceleration, yaw and yaw rate
evaluated exactly from the kinosplines; attitude mode runs the Lee outer loop on the vehicle's ODOMETRY
(:mod:`flightsamp.bridge.attitude`) and sends SET_ATTITUDE_TARGET, its thrust vector tilt-limited to
``max_tilt_rad`` as PX4's own position controller limits it (MPC_TILTMAX_AIR). A setpoint that fails validation is
never sent: the last valid one is repeated and the failure counted.

Telemetry is judged at the time it was measured: the vehicle's stamps (``time_boot_ms``, ``time_usec``) are mapped
onto the bridge clock (:class:`~flightsamp.bridge.clock.StampMap`), so the flown path and the tracking monitor use
the pose where the vehicle was when it measured it, and in attitude mode a state that arrives more than
``state_delay_s`` late (a backlog, a slow link) is a fault rather than something to close a loop on. The state stream
is LOCAL_POSITION_NED + ATTITUDE_QUATERNION in position mode and ODOMETRY (at the outer loop's rate) in attitude mode.

How time passes is the ``step`` object's (:class:`WallSteps` by default: the bridge clock is the wall clock × speed and
the link is read as data arrives). :func:`flightsamp.sim.sitl.lockstep.fly_embedded` passes a lockstep one instead: the SIL
vehicle in this process on a :class:`~flightsamp.bridge.clock.ManualClock`, advanced one physics period at a time
while the bridge waits, and the mocap read in the same thread — the same flight code, deterministic.

The MAVLink side ``fly`` shares with ``replay`` (the autopilot's identity, COMMAND_LONG with retries, TIMESYNC answers,
the dispatch that counts only :class:`~flightsamp.bridge.telemetry.TelemetryError` as rejected telemetry) is
:class:`~flightsamp.bridge.session.FlightSession`, which :class:`Bridge` drives.
"""

from __future__ import annotations

import logging
import math
import sys
import threading
import time

import numpy as np

from flightsamp.bridge import params as px4_params
from flightsamp.bridge import px4, telemetry
from flightsamp.bridge.arena import ArenaAlignment
from flightsamp.bridge.attitude import attitude_command, hover_scaled_max_thrust_n, max_thrust_n
from flightsamp.bridge.clock import StampMap, WallClock
from flightsamp.bridge.flight_config import FlightResult, FlightStatus, FlyConfig
from flightsamp.bridge.link import mavlink
from flightsamp.bridge.monitors import PILOT_MODES, LinkMonitor, MocapMonitor, TrackingMonitor, VehicleMonitor
from flightsamp.bridge.preflight import PreflightGate, plan_speed_xy
from flightsamp.bridge.session import FlightSession, desired_record, gcs_heartbeat, state_record
from flightsamp.bridge.setpoints import SetpointError, SetpointLimits, attitude_target, position_target

log = logging.getLogger(__name__)

APPROACH_LIMITS = np.array([[1.0, 1.0, 5.0, 10.0]] * 3 + [[0.5, 0.25, 8.0, 16.0]])


#: The streams a mode does not close its loop on (attitude mode: LOCAL_POSITION_NED and ATTITUDE_QUATERNION), Hz:
#: enough for the log and the link monitor (PX4's own slow streams run at 10 Hz, FIELD_NOTES "PX4 v1.15.4 SITL").
SLOW_STREAM_RATE_HZ = 10.0
#: ODOMETRY in position mode (not read by the loop, logged and checked), Hz: PX4's onboard-link default (FIELD_NOTES).
ODOMETRY_DEFAULT_RATE_HZ = 30.0
#: ESTIMATOR_STATUS asked for with a mocap source (the gate reads EKF2's vision-fusion flags from it), Hz: PX4 streams
#: its slow status messages (SYS_STATUS, EXTENDED_SYS_STATE) at 5 Hz (FIELD_NOTES).
ESTIMATOR_STATUS_RATE_HZ = 5.0
#: Period of the pre-OFFBOARD setpoint stream, s (50 Hz): PX4 accepted OFFBOARD after 1 s of setpoints at 25 Hz and
#: MAVSDK streams at 20 Hz (FIELD_NOTES); 50 Hz keeps the stream far above PX4's 2 Hz while commands wait for answers.
PRE_OFFBOARD_PERIOD_S = 0.02
#: Period of our HEARTBEAT, s: every MAVLink system says it is alive at 1 Hz (PX4's data-link check, MAVLink docs).
GCS_HEARTBEAT_PERIOD_S = 1.0
#: Period of our TIMESYNC requests during the vehicle gate, s: 5 round trips a second for the gate's TIMESYNC check.
TIMESYNC_PERIOD_S = 0.2
#: plan time between two "plan t/T" phase lines, s (:meth:`Bridge._phase`)
PHASE_PLAN_PERIOD_S = 1.0


def next_phase_time(t_done_s: float) -> float:
    """The time of the next progress line after one printed at ``t_done_s`` (s): the next whole period, so a stall
    of several periods gives one line, not one per period missed."""
    return (math.floor(t_done_s / PHASE_PLAN_PERIOD_S + 1e-9) + 1) * PHASE_PLAN_PERIOD_S


def _leg_duration(approach) -> float:
    """The duration (s) of the take-off leg ``approach`` (a kinospline), 0 without one (None)."""
    return approach.duration if approach is not None else 0.0


#: Streams of PX4's onboard link the bridge switches off in the handshake (SET_MESSAGE_INTERVAL −1): nothing reads them.
UNUSED_STREAMS = (mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_HIGHRES_IMU,
                  mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET)


class WallSteps:
    """How time passes on a link to a vehicle that runs by itself (PX4, the SIL vehicle as a process): the bridge clock
    (wall time × speed) sleeps, the link is read as data arrives, the mocap runs in its own thread.

    The step interface (:class:`Bridge` uses nothing else to let time pass): ``wait(dt_s, pump)``: let up to ``dt_s``
    of clock time pass reading what arrives (``pump(timeout_wall_s)``); ``run_to(t, pump)``: return at clock time ``t``
    (``pump()`` handles what arrived meanwhile, where the step can); ``lockstep``: False (a lockstep step polls the
    mocap in the bridge's thread); ``monotonic_ns()``: the companion's clock (mocap capture times, TIMESYNC answers);
    ``time_ns()``: the log's clock (Unix epoch ns).
    """

    lockstep = False

    def __init__(self, clock):
        self.clock = clock

    def wait(self, dt_s: float, pump) -> None:
        pump(self.clock.wall_seconds(dt_s))

    def run_to(self, t: float, pump) -> None:
        self.clock.sleep_until(t)

    monotonic_ns = staticmethod(time.monotonic_ns)
    time_ns = staticmethod(time.time_ns)


class Bridge(FlightSession):
    """One flight of ``plan`` (:class:`~flightsamp.bridge.reference.FlightPlan`) over ``link``.

    ``mocap``: a mocap source forwarded as vision (``vision_message`` "odometry" or "vision"); ``log``: a
    :class:`~flightsamp.logs.mcap_writer.LogWriter`; ``clock``: the bridge's clock (WallClock(speed) to match a faster SIL);
    ``step``: how time passes (default :class:`WallSteps` on ``clock``; see the module docstring).
    """

    def __init__(self, plan, link, config: FlyConfig | None = None, *, clock=None, log=None, mocap=None, vision_message: str = "odometry",
                 step=None):
        self.plan, self.link = plan, link
        self.cfg = config or FlyConfig()
        self.clock = clock or WallClock()
        if step is None and math.isinf(getattr(self.clock, "speed", 1.0)):
            raise ValueError("a manual clock moves only in lockstep: pass its step (flightsamp.sim.sitl.lockstep)")
        self.step = step or WallSteps(self.clock)
        self.log = log
        self.mocap = mocap
        self.vision_message = vision_message
        self.limits = SetpointLimits(plan.bounds_min_m, plan.bounds_max_m)   # arena frame
        self.align = ArenaAlignment.identity()   # arena ↔ local: set at the handshake (until then telemetry stays local)
        self._aligned = False
        self._init_session()
        self.pos_enu = None
        self.vel_enu = None
        self.quat_enu = None
        self.omega_flu = None
        self.stamps = StampMap()
        self._state_msg = "ODOMETRY" if self.cfg.mode == "attitude" else "LOCAL_POSITION_NED"
        self.link_mon = LinkMonitor(self.cfg.monitors)
        self.mocap_mon = MocapMonitor(self.cfg.monitors)
        self.track_mon = TrackingMonitor(self.cfg.monitors, plan, self.cfg.mode)
        mav = getattr(link, "mav", None)   # our ids: a COMMAND_ACK to someone else is no answer to us
        self.vehicle_mon = VehicleMonitor(self.cfg.monitors, getattr(mav, "srcSystem", None), getattr(mav, "srcComponent", None),
                                         self.cfg.period_s)
        self._takeoff = None   # the take-off leg (kinospline; its ``duration`` s) while the streaming loop runs
        self._takeoff_z0 = 0.0  # its start height, m ENU
        from flightsamp.bridge.mocap import TimeSync

        self.timesync = TimeSync(now_ns=self.step.monotonic_ns)
        self.result = FlightResult(FlightStatus.COMPLETED)
        self._stop = threading.Event()
        self._mocap_thread = None
        self.forwarder = None
        self.f_max = max_thrust_n(plan.params, plan.u_max)   # attitude mode: replaced by PX4's hover thrust (vehicle_gate)
        self.gate = PreflightGate(self.cfg.gate)
        self.params: px4_params.ParamClient | None = None
        self.px4_values: dict = {}
        self._heartbeat_t = -math.inf
        self._last_valid = None
        self.interrupt = threading.Event()

    # ------------------------------------------------------------------ helpers
    def _event(self, text: str, level: str = "INFO") -> None:
        t = self.clock.now()
        self.result.events.append((t, text))
        log.info("bridge: %s", text)
        if self.log is not None:
            from flightsamp.logs.mcap_writer import log_message

            self.log.write("/events", log_message(text, level, name="bridge"))

    def _phase(self, text: str) -> None:
        """A phase of the flight (connect, offboard, arm, take-off, plan t/T, landing) as it starts: one INFO record of
        this module's logger (the CLI prints it live on stderr), not an event of the log."""
        log.info("fly: %s", text)

    def _pump(self, timeout_s: float = 0.0) -> None:
        """Read everything waiting and update the vehicle state and monitors."""
        if self._mocap_polled:
            self._poll_mocap()
        now = self.clock.now()
        if now - self._heartbeat_t >= GCS_HEARTBEAT_PERIOD_S:
            self._heartbeat_t = now
            self.link.send(gcs_heartbeat())
        for m in self.link.recv(timeout_s):
            now = self.clock.now()
            if self.heartbeat is not None:
                self.link_mon.update(now, m)
                self.vehicle_mon.update(now, m)
            self._dispatch(m, now)

    def _rejected(self, m, err) -> None:
        """A parseable but absurd message (fuzzing, a broken peer): counted, and the bridge goes on."""
        self.result.telemetry_rejected += 1
        log.debug("bridge ignored %s: %s", m.get_type(), err)

    def _wait(self, dt_s: float) -> None:
        """Let up to ``dt_s`` of clock time pass, handling what arrives (the step's way)."""
        self.step.wait(dt_s, self._pump)

    def _handle(self, m, now: float) -> None:
        self.gate.observe(now, m)
        super()._handle(m, now)

    def _telemetry(self, t: str, m, now: float) -> None:
        # one state source per mode (position: LOCAL_POSITION_NED + ATTITUDE_QUATERNION; attitude: ODOMETRY, the
        # whole state at the loop rate): a slower stream must not put an older sample under the loop. The others are
        # still parsed, so an absurd one is counted (telemetry_rejected).
        if t == "LOCAL_POSITION_NED":
            lp = telemetry.local_position(m, self.align)
            if t == self._state_msg:
                self.pos_enu, self.vel_enu = lp.pos_enu, lp.vel_enu
                self._state(now, lp.time_s)
        elif t == "ODOMETRY":
            od = telemetry.odometry(m, self.align)
            if t == self._state_msg:
                self.pos_enu, self.vel_enu, self.quat_enu, self.omega_flu = od.pos_enu, od.vel_enu, od.quat_enu, od.omega_flu
                self._state(now, od.time_s)
        elif t == "ATTITUDE_QUATERNION":
            att = telemetry.attitude_quaternion(m, self.align)
            if self._state_msg == "LOCAL_POSITION_NED":
                self.quat_enu, self.omega_flu = att.quat_enu, att.omega_flu
        elif t == "PARAM_VALUE":
            if self.params is not None:
                self.params.handle(m)

    def _timesync_seen(self, m) -> None:
        if m.tc1 != 0 and getattr(m, "target_system", 0) in (0, self.link.mav.srcSystem):   # an answer to our request
            rtt_ns = self.step.monotonic_ns() - m.ts1
            if rtt_ns >= 0:
                self.gate.timesync_answer(rtt_ns * 1e-9)

    def _state(self, now: float, stamp_s: float) -> None:
        """A state sample (the mode's state message) stamped ``stamp_s`` by the vehicle, arrived at ``now``."""
        measured = self.stamps.measured_at(stamp_s, now)
        if self._plan_t0 is not None and self.cfg.mode == "attitude":
            # judged where the bridge closes the loop on the state (attitude mode; in position mode PX4 closes it on
            # its own estimate), while the loop runs (before, the bridge plans the take-off and checks the plan between
            # reads, the vehicle on the ground)
            self.link_mon.delay(now, self.stamps.last_delay_s)
        if self.log is not None and self.quat_enu is not None and self._aligned:   # arena coordinates only
            self.log.write("/state", state_record(self.pos_enu, self.vel_enu, self.quat_enu, self.omega_flu))
        if self._plan_t0 is not None:
            pt = measured - self._plan_t0
            if 0.0 <= pt <= self.plan.duration_s:
                self.result.flown_t.append(pt)
                self.result.flown_pos.append(self.pos_enu.copy())
                self.result.state_delay_max_s = max(self.result.state_delay_max_s, self.stamps.last_delay_s)
                self.track_mon.update(now, pt, self.pos_enu)
            elif pt < 0.0 and self._takeoff is not None:
                leg = self._takeoff
                tau = pt + leg.duration
                if tau >= 0.0:
                    ref = leg.evaluate(np.array([tau]))[0][:3, 0]
                    self.track_mon.update_takeoff(now, tau, self.pos_enu, ref, self._takeoff_z0)

    _plan_t0 = None   # bridge-clock time of plan time 0 while the streaming loop runs, else None

    def _ack_wait(self, deadline: float) -> None:
        self._wait(0.01)
        self._stream_tick()

    def _await(self, dt_s: float) -> None:
        self._wait(dt_s)

    def set_interval(self, msg_id: int, rate_hz: float) -> int | None:
        """MAV_CMD_SET_MESSAGE_INTERVAL; its COMMAND_ACK result, recorded for the preflight gate's rate check."""
        res = self.command(px4.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / rate_hz)
        self.gate.requested_rate(mavlink.mavlink_map[msg_id].msgname, rate_hz, res)
        return res

    # ------------------------------------------------------------------ setpoints
    _pre_sp = None

    def _stream_tick(self) -> None:
        """While waiting for acks before the plan runs: keep the setpoint stream alive (≥ 2 Hz as PX4 needs)."""
        if self._pre_sp is not None and self.clock.now() - self._pre_sent > PRE_OFFBOARD_PERIOD_S:
            self.link.send(self._pre_sp.message(self.link.mav, self._boot_ms(), *self.target))
            self._pre_sent = self.clock.now()
            self.gate.setpoint_sent(self._pre_sent)

    def _setpoint(self, qd) -> object:
        try:
            if self.cfg.mode == "position":   # validated in the arena frame (geofence), sent in the local one
                sp = self.align.position_target(position_target(qd, self.limits, use_yaw_rate=self.cfg.use_yaw_rate))
            else:
                if self.pos_enu is None or self.quat_enu is None or self.vel_enu is None:
                    raise SetpointError("no state estimate yet")
                x = np.concatenate([self.pos_enu, self.vel_enu, self.quat_enu, self.omega_flu if self.omega_flu is not None else np.zeros(3)])
                cmd = attitude_command(x, qd, self.plan.params, self.plan.gains, self.f_max, self.cfg.max_tilt_rad)
                if cmd.tilt_limited:
                    self.result.tilt_limited += 1
                    if self.result.tilt_limited == 1:
                        self._event(f"attitude setpoint tilt-limited to {math.degrees(self.cfg.max_tilt_rad):.0f}° "
                                    "(the thrust vector asked for more)", "WARNING")
                quat = cmd.quat_enu if self.align.yaw_rad == 0.0 else self.align.quat_to_local(cmd.quat_enu)
                sp = attitude_target(quat, min(max(cmd.thrust, 0.0), 1.0), self.limits)
            self._last_valid = sp
            return sp
        except SetpointError as e:
            self.result.setpoints_invalid += 1
            if self.result.setpoints_invalid <= 5:
                self._event(f"setpoint not sent: {e}", "WARNING")
            return self._last_valid

    def _send_setpoint(self, sp, qd) -> None:
        if sp is None:
            return
        self.link.send(sp.message(self.link.mav, self._boot_ms(), *self.target))
        self.result.setpoints_sent += 1
        self.result.send_times_s.append(self.clock.now())
        if self.log is not None:
            self.log.write("/setpoint", desired_record(qd, sp.type_mask))

    # ------------------------------------------------------------------ phases
    def handshake(self) -> bool:
        deadline = self.clock.now() + self.cfg.handshake_timeout_s
        self.link.send(gcs_heartbeat())
        if not self._await_autopilot(deadline):
            return False
        self._event(f"autopilot sysid {self.target[0]} compid {self.target[1]} (PX4), mode {px4.mode_name(self.heartbeat.custom_mode)}")
        # the state stream at the telemetry rate (attitude mode: ODOMETRY at the outer loop's rate, which carries the
        # whole state; the other two slow, for the log and the link monitor)
        r = self.cfg.telemetry_rate_hz
        att = self.cfg.mode == "attitude"
        slow = SLOW_STREAM_RATE_HZ
        for msg_id, rate in ((mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, slow if att else r),
                             (mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, slow if att else r),
                             (mavlink.MAVLINK_MSG_ID_ODOMETRY, 1.0 / self.cfg.period_s if att else ODOMETRY_DEFAULT_RATE_HZ)):
            self.set_interval(msg_id, rate)
        # what PX4's onboard link streams and no part of the flight reads, off: the link's bandwidth and the bridge's
        # CPU go to the state stream (ATTITUDE alone is 100 Hz)
        for msg_id in UNUSED_STREAMS:
            self.command(px4.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, -1)
        if self.mocap is not None:
            # the vision stream first: EKF2 moves its local frame onto the vision frame when it starts fusing it, and
            # the alignment and preflight must read the pose after that
            self._start_mocap()
            t_settle = self.clock.now() + self.cfg.vision_settle_s
            while self.clock.now() < t_settle:   # a wait returns when something arrives: until the clock is there
                self._wait(t_settle - self.clock.now())
            self.pos_enu = self.quat_enu = None
        while (self.pos_enu is None or self.quat_enu is None) and self.clock.now() < deadline + 2.0:
            self._wait(0.05)
        if self.pos_enu is None or self.quat_enu is None:
            return False
        self._align_arena()
        return True

    def _align_arena(self) -> None:
        """Align the arena with the vehicle's local frame (:class:`~flightsamp.bridge.arena.ArenaAlignment`) from the
        pose just read (local ENU), map the state read so far into the arena, and record the map (event, log
        metadata ``arena_alignment``)."""
        c = self.cfg
        if c.vehicle_at is not None:
            x, y, z, yaw = c.vehicle_at
            a = ArenaAlignment.from_vehicle_at((x, y, z), yaw, self.pos_enu)
        else:
            a = ArenaAlignment.identity("mocap" if self.mocap is not None else "identity")
        if not a.is_identity:
            self.pos_enu, self.vel_enu = np.array(a.to_arena(self.pos_enu)), np.array(a.vec_to_arena(self.vel_enu))
            if self.quat_enu is not None and a.yaw_rad != 0.0:
                self.quat_enu = np.array(a.quat_to_arena(self.quat_enu))
        self.align, self._aligned = a, True
        t = a.translation_m
        self._event(f"arena aligned ({a.source}): p_local = Rz({a.yaw_rad:.4f} rad) p_arena + "
                    f"[{t[0]:.3f}, {t[1]:.3f}, {t[2]:.3f}] m (local ENU)")
        writer = getattr(self.log, "writer", self.log)
        if writer is not None and hasattr(writer, "add_metadata"):
            writer.add_metadata("arena_alignment", a.to_dict())

    def plan_check(self) -> str | None:
        """The plan's side of the preflight: every sample a valid setpoint (inside the geofence and the setpoint
        limits), its nominal states and tube radii finite. The first refusal, None when the plan may be flown."""
        d = self.plan.desired.samples
        for k in range(0, len(d)):
            try:
                position_target(d[k], self.limits)
            except SetpointError as e:
                return f"plan sample {k} (t = {k * self.plan.desired.dt_s:.2f} s): {e}"
        for name, a in (("nominal states q_n", self.plan.q_n), ("tube radii r_q", self.plan.r_q)):
            if a is not None and not np.all(np.isfinite(a)):
                return f"the plan's {name} are not all finite (the tracking monitor judges the flight against them)"
        return None

    def preflight(self) -> str | None:
        """Where the vehicle stands against the plan (after :meth:`plan_check` and :meth:`vehicle_gate`, whose reasons
        are the more precise: a vehicle whose EKF2 ignores the mocap also stands outside the arena): inside the
        geofence, the plan's start within ``max_start_offset_m`` horizontally (and vertically without take-off). The
        first refusal, None when the vehicle may fly (the plan hash goes to the events)."""
        d = self.plan.desired.samples
        where = self._where()
        lo, hi, mg = self.limits.bounds_min_m, self.limits.bounds_max_m, self.limits.margin_m
        below = lo is not None and not np.all(self.pos_enu >= np.asarray(lo) - mg)
        if below or (hi is not None and not np.all(self.pos_enu <= np.asarray(hi) + mg)):
            return f"the vehicle is outside the plan's geofence {np.asarray(lo).tolist()} .. {np.asarray(hi).tolist()} m ({where})"
        off = float(np.linalg.norm(d[0, 0:2] - self.pos_enu[0:2]))
        if off > self.cfg.max_start_offset_m:
            return f"the plan starts {off:.2f} m (horizontally) from the vehicle (limit {self.cfg.max_start_offset_m} m; {where})"
        if not self.cfg.takeoff and abs(d[0, 2] - self.pos_enu[2]) > self.cfg.max_start_offset_m:
            return f"the plan starts {abs(d[0, 2] - self.pos_enu[2]):.2f} m above or below the vehicle and take-off is off"
        self._event(f"preflight ok: plan {self.plan.name} hash {self.plan.hash()}, {len(d)} samples, {self.plan.duration_s:.2f} s")
        return None

    def _where(self) -> str:
        """Where the vehicle is in the arena and what to do when that is wrong (preflight's messages)."""
        p = "[" + ", ".join(f"{c:.2f}" for c in self.pos_enu) + "] m in the arena"
        if self.align.source == "vehicle-at":
            return f"it stands at {p} by --vehicle-at: move it there, or give where it stands with --vehicle-at X,Y,Z[,YAW]"
        if self.align.source == "mocap":
            return (f"its estimate puts it at {p} (the mocap frame): move it below the plan's start; if it is there, EKF2 does "
                    "not fuse the mocap (EKF2_EV_CTRL, EKF2_HGT_REF) and its local frame is not the arena")
        return (f"its local position estimate puts it at {p}: give where it stands with --vehicle-at X,Y,Z[,YAW] "
                "(PX4's local origin is not where it stands unless it fuses the mocap)")

    def vehicle_gate(self) -> str | None:
        """The vehicle's side of the preflight, on the ground before the OFFBOARD request: set ``px4_params`` (each
        checked to have taken), read the parameters the flight relies on and judge them
        (:func:`flightsamp.bridge.params.check`), then watch the link for ``gate.observe_s`` (mocap forwarded, TIMESYNC
        requests sent, ESTIMATOR_STATUS asked for with mocap) and judge it (:class:`PreflightGate`). In attitude mode
        the thrust scale becomes PX4's hover thrust (MPC_THR_HOVER ↔ the nominal weight). Returns the first refusal
        (the others are events), None when the vehicle may fly."""
        c = self.cfg
        self.params = px4_params.ParamClient(self.link.send, self._wait, self.clock.now, self.target, c.command_timeout_s,
                                             c.command_retries)
        try:
            for name, value in c.px4_params:
                pv = self.params.set(name, value)
                self._event(f"PX4 parameter {name} set to {pv.value:g}")
        except px4_params.ParamError as e:
            return f"--px4-param: {e}"
        values = {}
        for name in px4_params.CHECKED:
            try:
                values[name] = self.params.read(name).value
            except px4_params.ParamError as e:
                self._event(str(e), "WARNING")
        self.px4_values = values
        self._event("PX4 parameters: " + ", ".join(f"{k}={v:g}" for k, v in values.items()))
        vision = self.mocap is not None
        if vision:
            self.set_interval(mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS, ESTIMATOR_STATUS_RATE_HZ)
        t_end = self.clock.now() + c.gate.observe_s
        next_sync = self.clock.now()
        while self.clock.now() < t_end:
            if self.clock.now() >= next_sync:
                self.link.send(self.timesync.request())
                next_sync = self.clock.now() + TIMESYNC_PERIOD_S
            self._wait(0.01)
        ctx = px4_params.FlightContext(c.mode, vision, plan_speed_xy(self.plan.desired.samples), self.gate.rc_present)
        main = px4.decode_custom_mode(self.heartbeat.custom_mode)[0] if self.heartbeat is not None else None
        mode_tells = main not in PILOT_MODES and self.heartbeat is not None and self.heartbeat.custom_mode != px4.LAND
        refusals = px4_params.check(values, ctx).refusals + self.gate.vehicle_refusals(
            self.clock.now(), vision=vision, mode_tells=mode_tells, warn=lambda w: self._event(w, "WARNING"))
        for why in refusals[1:]:
            self._event(f"preflight: {why}", "ERROR")
        if refusals:
            more = f" (and {len(refusals) - 1} more in the events)" if len(refusals) > 1 else ""
            return refusals[0] + more
        if c.mode == "attitude":
            self.f_max = hover_scaled_max_thrust_n(self.plan.params, float(values["MPC_THR_HOVER"]))
            self._event(f"attitude thrust scaled by PX4's hover thrust MPC_THR_HOVER = {values['MPC_THR_HOVER']:.3f} "
                        f"(normalised 1 = {self.f_max:.2f} N)")
        self._event("vehicle gate ok: parameters, stream rates, TIMESYNC, pre-arm, battery" + (", vision fused" if vision else ""))
        self.gate.active = False   # judged: the streaming loop does not pay for the watching
        return None

    def _approach(self):
        from flightsamp.steering.kinospline import steer

        yaw = math.atan2(2 * (self.quat_enu[0] * self.quat_enu[3] + self.quat_enu[1] * self.quat_enu[2]),
                         1 - 2 * (self.quat_enu[2] ** 2 + self.quat_enu[3] ** 2))
        start = np.array([[self.pos_enu[i], 0.0, 0.0] for i in range(3)] + [[yaw, 0.0, 0.0]])
        q0 = self.plan.desired.samples[0]
        goal = np.array([[q0[i], q0[3 + i], q0[6 + i]] for i in range(3)] + [[q0[9], q0[10], 0.0]])
        if np.linalg.norm(start[:, 0] - goal[:, 0]) < 1e-3:
            return None
        return steer(start, goal, APPROACH_LIMITS)

    def _realtime(self):
        """Switch this thread to SCHED_FIFO (``rt_priority``); returns the policy and parameters to restore, or None."""
        import os

        prio = self.cfg.rt_priority
        if prio <= 0 or not hasattr(os, "sched_setscheduler"):
            return None
        old = (os.sched_getscheduler(0), os.sched_getparam(0))
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
        except OSError as e:
            self._event(f"SCHED_FIFO priority {prio} refused ({e}); normal scheduling", "WARNING")
            return None
        self._event(f"streaming under SCHED_FIFO priority {prio}")
        return old

    def run(self) -> FlightResult:
        import os

        restore = self._realtime()
        # the GIL: a thread that wakes for its deadline waits until the holder lets go, at the latest after the switch
        # interval (5 ms by default); with the mocap, log-drain and flush threads about, 0.5 ms bounds that wait
        switch = sys.getswitchinterval()
        sys.setswitchinterval(min(switch, self.cfg.gil_switch_s))
        sink = self.log
        if sink is not None:
            from flightsamp.bridge.logqueue import QueuedLog

            self.log = QueuedLog(sink, time_ns=self.step.time_ns)   # after _realtime: the drain thread shares the streaming priority
        try:
            return self._run()
        except KeyboardInterrupt:
            self._event("interrupted: hold, then land", "WARNING")
            self.set_mode(px4.HOLD)
            self._wait(0.5)
            self.set_mode(px4.LAND)
            self.result.status = FlightStatus.INTERRUPTED
            return self.result
        finally:
            self._stop.set()
            if self._mocap_thread is not None:
                self._mocap_thread.join(1.0)
            if sink is not None:
                self.log.close()
                self.log = sink
            sys.setswitchinterval(switch)
            if restore is not None:
                os.sched_setscheduler(0, restore[0], restore[1])
            s = self.link.stats
            self.result.link_stats = dict(vars(s))
            self.result.worst_tube_ratio = self.track_mon.worst_ratio
            self.result.takeoff_worst_m = self.track_mon.takeoff_worst_m
            self.result.vehicle_answer_max_s = self.vehicle_mon.answer_wait_max_s
            if self.forwarder is not None:
                self.result.vision_sent = self.forwarder.sent

    def _fail(self, status: FlightStatus, msg: str) -> FlightResult:
        self.result.status, self.result.message = status, msg
        self._event(msg, "ERROR")
        return self.result

    _mocap_polled = False   # lockstep: the mocap is read in _pump, in the bridge's thread

    def _start_mocap(self) -> None:
        if self.mocap is None:
            return
        from flightsamp.bridge.mocap import VisionForwarder

        step = self.step
        self.forwarder = VisionForwarder(self.link, self.vision_message, log_writer=self.log,
                                         monotonic_us=lambda: step.monotonic_ns() // 1000, time_ns=step.time_ns)
        if step.lockstep:
            self._mocap_polled = True
            return

        def loop():
            while not self._stop.is_set():
                f = self.mocap.next_frame(0.05)
                if f is not None:
                    self._mocap_frame(f)

        self._mocap_thread = threading.Thread(target=loop, name="mocap-forward", daemon=True)
        self._mocap_thread.start()

    def _poll_mocap(self) -> None:
        while (f := self.mocap.next_frame(0.0)) is not None:
            self._mocap_frame(f)

    def _mocap_frame(self, f) -> None:
        from flightsamp.logs.mcap_writer import PoseSample

        moving = self.vel_enu is not None and float(np.linalg.norm(self.vel_enu)) > 0.2
        self.mocap_mon.update(self.clock.now(), f.pos, f.quat, moving)
        self.forwarder.send(f)
        self.gate.vision_sent(self.clock.now(), f.pos)
        if self.log is not None:   # the raw pose at its capture time (what flightsamp replay feeds back)
            t_ns = self.step.time_ns() - (self.step.monotonic_ns() // 1000 - f.t_us) * 1000
            self.log.write("/mocap/pose", PoseSample(t_ns, f.pos, f.quat), t_ns)

    def _log_plan(self, t_app: float) -> None:
        """``/plan`` once the streaming loop starts: its ``t0_s`` is plan time 0 on the log's clock (s after the log's
        ``t0_ns``; the take-off leg of ``t_app`` s comes first), so a review compares each sample with its own time."""
        import dataclasses

        from flightsamp.logs.flight import plan_message

        sink = getattr(self.log, "writer", self.log)
        t0_ns = getattr(sink, "metadata", {}).get("t0_ns")
        start_ns = self.step.time_ns() + round(t_app * 1e9)
        t0_s = (start_ns - int(t0_ns)) * 1e-9 if t0_ns is not None else 0.0
        desired = dataclasses.replace(self.plan.desired, t0_s=float(t0_s))
        p = self.plan
        self.log.write("/plan", plan_message(desired, {"q_n": p.q_n, "r_q": p.r_q, "mission_path": p.mission_path or None,
                                                       "gains": {n: list(getattr(p.gains, n)) for n in p.gains.NAMES}}))
        self.log.write("/scene", self._scene(start_ns))

    def _scene(self, t_ns: int):
        """``/scene`` (foxglove.SceneUpdate, frame 'world'): the mission's obstacles and rings when the plan carries it, the
        desired path and the position tubes, so Foxglove's 3D panel shows the arena, the plan and the flown path."""
        from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

        from flightsamp.logs.scene import mission_scene, plan_scene

        su = SceneUpdate() if self.plan.mission is None else mission_scene(self.plan.mission, t_ns)
        return plan_scene(su, self.plan.desired.samples[:, :3], self.plan.q_n, self.plan.r_q, t_ns)

    def _run(self) -> FlightResult:
        c = self.cfg
        if (failed := self._connect_and_check()) is not None:
            return failed
        approach = self._approach() if c.takeoff else None
        reference = self._reference(approach)
        if (failed := self._offboard_and_arm(reference(0.0), approach)) is not None:
            return failed
        if (faulted := self._fly(reference, approach)) is not None:
            return faulted
        self._plan_t0 = self._takeoff = None
        self.vehicle_mon.release()
        self._event("plan flown")
        self._end()
        return self.result

    def _connect_and_check(self) -> FlightResult | None:
        """The handshake, then the checks: the plan first (no vehicle needed), then the vehicle's parameters and
        streams, then where it stands; the failed result, or None when all pass."""
        self._phase(f"connect: waiting for the autopilot (timeout {self.cfg.handshake_timeout_s:g} s)")
        if not self.handshake():
            return self._fail(FlightStatus.HANDSHAKE_FAILED, "no HEARTBEAT from a PX4 autopilot (component 1, autopilot 12) or no pose")
        for check in (self.plan_check, self.vehicle_gate, self.preflight):
            why = check()
            if why:
                return self._fail(FlightStatus.PREFLIGHT_FAILED, f"preflight: {why}")
        return None

    def _reference(self, approach):
        """The desired sample (the plan's layout) at flight time t (s from the streaming loop's start): the take-off
        approach for its ``duration`` s (when there is one), then the plan."""
        t_app = _leg_duration(approach)

        def reference(t):
            if approach is not None and t < t_app:
                e = approach.evaluate(np.array([max(t, 0.0)]))[0]
                return np.array([*e[:3, 0], *e[:3, 1], *e[:3, 2], e[3, 0], e[3, 1]])
            return self.plan.reference(t - t_app)

        return reference

    def _offboard_and_arm(self, qd_start, approach) -> FlightResult | None:
        """Streams before OFFBOARD, then switches and arms (PX4 refuses OFFBOARD without a running stream); the stream
        is a position setpoint at ``qd_start`` (the start of the take-off leg ``approach``, None without one) in either
        mode (the vehicle is on the ground, disarmed). The failed result, or None once armed."""
        c = self.cfg
        self._pre_sp = self.align.position_target(position_target(qd_start, self.limits))
        self._pre_sent = 0.0

        def stream_for(seconds: float) -> None:
            # the gate measures the stream from its first setpoint, stamped once sent: the first tick comes before the
            # deadline is set, so a slow first send (a loaded machine) cannot leave the run short of `seconds`
            self._stream_tick()
            t_end = self.clock.now() + seconds
            while self.clock.now() < t_end:
                self._stream_tick()
                self._wait(0.005)

        not_ready = []

        def ask_offboard(cm: int) -> int | None:
            # our side of PX4's offboard advice: the stream ran > 2 Hz for the last second before we ask
            why = self.gate.setpoint_stream_refusal(self.clock.now())
            if why:
                not_ready.append(why)
                return None
            return self.set_mode(cm)

        self._phase("offboard: streaming setpoints, then OFFBOARD")
        why = self.offboard_and_arm(ask_offboard, stream_for, before_arm=lambda: self._phase("arm"))
        if not_ready:   # our own stream was not ready for the last request: it was not sent
            return self._fail(FlightStatus.PREFLIGHT_FAILED, f"preflight: {not_ready[-1]}")
        if why is not None:
            return self._fail(FlightStatus.HANDSHAKE_FAILED, why)
        self.vehicle_mon.expect(self.clock.now(), px4.OFFBOARD)   # from the arming ACK on: OFFBOARD and armed
        self._event(f"offboard and armed; flying ({c.mode} mode at {1 / c.period_s:.0f} Hz, approach {_leg_duration(approach):.2f} s)")
        self._pre_sp = None
        return None

    def _fly(self, reference, approach) -> FlightResult | None:
        """The streaming loop on deadlines (``cfg.period_s``): the monitors, the vehicle's polls and one setpoint of
        ``reference`` per tick, through the take-off leg ``approach`` (None: none), the plan and ``hold_after_s``; the
        safe action's result when a monitor faults, else None."""
        c = self.cfg
        t_app = _leg_duration(approach)
        self._pump(0.0)          # what queued during the arming command is not late for the loop
        t0 = self.clock.now()
        self._plan_t0 = t0 + t_app
        self.result.plan_start_s = self._plan_t0
        if self.log is not None:
            self._log_plan(t_app)
        self._takeoff = approach
        self._takeoff_z0 = float(approach.evaluate(np.array([0.0]))[0][2, 0]) if approach is not None else 0.0
        self.link_mon.last_rx = t0
        dt = c.period_s
        t_stop = t_app + self.plan.duration_s + c.hold_after_s
        if approach is not None:
            self._phase(f"take-off: {t_app:.1f} s to the plan's start")
        t_phase = 0.0   # plan time of the next "plan t/T" line, s
        k = 0
        while True:
            t_k = t0 + k * dt
            self.step.run_to(t_k, self._pump)
            self._pump(0.0)
            if self.interrupt.is_set():
                raise KeyboardInterrupt
            now = self.clock.now()
            for mon in (self.link_mon, self.vehicle_mon, self.mocap_mon if self.mocap is not None else None, self.track_mon):
                if mon is not None and mon.check(now):
                    return self._safe_action(mon)
            if self.vehicle_mon.poll_due(now):
                self.link.send(self.vehicle_mon.request(self.link.mav, *self.target))
                self.vehicle_mon.polled(now)
            # the reference at the present, not at the deadline: a tick that runs late must not send the past
            t = now - t0
            if t > t_stop:
                break
            if t - t_app >= t_phase and t_phase <= self.plan.duration_s:
                self._phase(f"plan t {t - t_app:.1f}/{self.plan.duration_s:.1f} s")
                t_phase = next_phase_time(t - t_app)
            qd = reference(t)
            self._send_setpoint(self._setpoint(qd), qd)
            if self.log is not None and k % 5 == 0:
                self.log.write("/desired", desired_record(qd))
            k += 1
            # overrun (the CPU was taken from us): skip the deadlines already missed rather than catch up with a
            # burst; a loop that catches up tick by tick falls further behind the clock under a steady shortfall,
            # and the vehicle then flies the plan late
            behind = int((self.clock.now() - t0) / dt) - k
            if behind > 0:
                k += behind
                self.result.ticks_skipped += behind
        return None

    def _safe_action(self, mon) -> FlightResult:
        self._plan_t0 = self._takeoff = None
        self.vehicle_mon.release()
        self.result.status = FlightStatus.FAULT
        self.result.fault, self.result.fault_t = mon.fault, mon.fault_t
        self.result.fault_monitor = mon.name
        action = self.cfg.monitors.safe_action
        target = px4.LAND if action == "land" else px4.HOLD
        self._event(f"fault: {mon.fault}; safe action {action}", "ERROR")
        vm = self.vehicle_mon
        if mon is vm and vm.armed and (vm.pilot_has_control or vm.mode == target):
            # an RC override: the pilot flies it now, and a mode command would take it back; or the vehicle is
            # already where the safe action would put it (a PX4 failsafe or a GCS did it)
            why = "the pilot has control" if vm.pilot_has_control else "the vehicle is already there"
            self._event(f"safe action {action} not sent: {why} ({px4.mode_name(vm.mode)})", "WARNING")
            self.result.message = f"{mon.fault} -> {action} not sent ({why})"
            return self.result
        # retried until acknowledged (a lossy link may drop the first); over a dead link the vehicle's own
        # COM_OF_LOSS_T failsafe takes over once the setpoints stop
        self.result.safe_action_ack = self.set_mode(target)
        self._event(f"safe action {action}: COMMAND_ACK {self.result.safe_action_ack}")
        self.result.message = f"{mon.fault} -> {action}"
        return self.result

    def _end(self) -> None:
        if self.cfg.end_action == "hold":
            self.set_mode(px4.HOLD)
            return
        self._phase("landing")
        r = self.set_mode(px4.LAND)
        self._event(f"land (COMMAND_ACK {r})")
        deadline = self.clock.now() + self.cfg.land_timeout_s
        while self.clock.now() < deadline:
            self._wait(0.05)
            if self.heartbeat is not None and not self.heartbeat.base_mode & px4.MAV_MODE_FLAG_SAFETY_ARMED:
                self._event("landed and disarmed")
                return
        self._event("landing not confirmed within the timeout", "WARNING")


def fly(plan, link, config: FlyConfig | None = None, **kw) -> FlightResult:
    """Fly ``plan`` over ``link`` (see :class:`Bridge`)."""
    return Bridge(plan, link, config, **kw).run()
