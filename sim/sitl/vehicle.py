"""A SIL vehicle that speaks MAVLink 2 over UDP like PX4 (the parts the bridge and MAVSDK use).

- HEARTBEAT 1 Hz: type quadrotor, autopilot 12 (PX4), PX4 custom modes, ``base_mode & 0x80`` armed; from (sysid, 1).
- Boots in Hold (AUTO.LOITER), as PX4 v1.15 without RC.
- COMMAND_LONG / COMMAND_INT with COMMAND_ACK: ARM_DISARM (400; refused as PX4's arming checks do, with their
  STATUSTEXT: without RC "Preflight Fail: No manual control input" unless COM_RC_IN_MODE = 4, and with it in a mode
  flown on sticks — Manual, Altitude, Position, Stabilized, Acro; in OFFBOARD without a recent setpoint), DO_SET_MODE
  (176; OFFBOARD denied unless a setpoint arrived within COM_OF_LOSS_T — PX4's offboard-signal check,
  ``HealthAndArmingChecks/checks/offboardCheck.cpp``: a *recent* setpoint, not a stream of some duration), NAV_LAND
  (21), SET_MESSAGE_INTERVAL (511; FAILED for HEARTBEAT, which PX4 keeps at 1 Hz), REQUEST_MESSAGE (512:
  AUTOPILOT_VERSION, HOME_POSITION, any streamed message); unknown commands UNSUPPORTED.
- SET_POSITION_TARGET_LOCAL_NED (frames LOCAL_NED, BODY_NED; PX4 type masks; force bit rejected) and
  SET_ATTITUDE_TARGET (quaternion, body rates, thrust 0..1).
- Streams at the default rates of PX4 v1.15's onboard link (measured, :data:`~flightsamp.sim.sitl.vehicle_config.DEFAULT_STREAMS`), each changeable
  with SET_MESSAGE_INTERVAL; ESTIMATOR_STATUS on request only. SYS_STATUS carries the pre-arm bit
  (MAV_SYS_STATUS_PREARM_CHECK: arming in the present mode would pass, as PX4's ``SYS_STATUS.hpp``), no RC receiver,
  the battery (``battery_pct``); STATUSTEXT "Ready for takeoff!" once the pre-arm checks first pass.
- ESTIMATOR_STATUS ``flags`` as EKF2's solution status: attitude, vertical velocity and position always; horizontal
  velocity and relative position while vision is fused horizontally (:meth:`SitlVehicle.vision_fusion`: EKF2_EV_CTRL
  has the horizontal-position bit and vision arrived within 0.5 s), else CONST_POS_MODE (no horizontal aiding: the vehicle has no GPS).
- PARAM_REQUEST_READ / PARAM_REQUEST_LIST / PARAM_SET for the parameters of :mod:`flightsamp.sim.sitl.params` (REAL32 / INT32
  as PX4, INT32 bytewise in the float field, a PARAM_SET read in the parameter's own type as PX4 reads it), bounded
  by PX4's metadata: a PARAM_SET outside it, not finite, or addressed to another system is refused, answered with the
  unchanged PARAM_VALUE and recorded in ``events``. MPC_THR_HOVER is the model's true hover thrust (what PX4's
  hover-thrust estimator learns) unless configured.
- The link (:class:`~flightsamp.bridge.link.Link` over :class:`~flightsamp.bridge.transport.UdpTransport`, the
  bridge's own endpoint): each datagram parsed on its own, the partner latched as PX4 does — the first sender of a
  *valid* frame (valid signature when a key is set), up to ``max_partners`` (PX4: 1), never evicted; before that
  it sends to ``remotes``. Garbage, unsigned frames when signing and frames from other addresses or system ids are
  counted (``link.stats``) and ignored: they never become a partner, and never command the vehicle.
- MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN (246, param1 = 1): acknowledged, then an instant reboot — disarmed on the ground at
  the start pose, Hold, default streams and parameters kept, boot time and sequence numbers from 0, partners
  forgotten (as a rebooted PX4 sends to its configured remotes until someone speaks).
- Offboard loss: no setpoint for COM_OF_LOSS_T s in OFFBOARD → COM_OBL_RC_ACT (0 position/5 hold: hold here,
  4 land, 7 disarm; others: hold) — the event is recorded in ``events``.
- TIMESYNC both ways (answers requests; its own requests estimate the companion's offset, as PX4) and vision input
  (VISION_POSITION_ESTIMATE, ODOMETRY with estimator VISION): counted, time-mapped, compared with the true pose.
- A simulated mocap stream (UDP datagrams :data:`flightsamp.bridge.mocap.SIL_MOCAP`) of the true pose.

The state estimate sent is the true state (no EKF dynamics) in the vehicle's local frame, which is placed as EKF2
places it (:attr:`~flightsamp.sim.sitl.vehicle_config.VehicleConfig.local_origin_ned_m`): without vision, its origin
is where the estimator booted, horizontally at the vehicle and vertically ``local_origin_ned_m`` off the ground (PX4
v1.15.4 SITL: z = +0.98 m and +2.12 m NED on the ground), plus a height error drawn at each boot
(``ekf_height_error_m``, EKF2's height at arming was 0.05–0.3 m off the truth run to run), so the estimate at rest
reads ``local_origin_ned_m`` + (0, 0, −error). EKF2 fuses the vision on an axis when EKF2_EV_CTRL enables it (bit 0:
horizontal position and yaw; bit 1 with EKF2_HGT_REF 3, vision: height) and vision samples arrive
(:meth:`SitlVehicle.vision_fusion`, one predicate for the frame and ESTIMATOR_STATUS); when fusion starts on an axis,
that axis of the local frame resets onto the vision frame (no offset) and stays there. Setpoints are read in the same
local frame.

Time: a :class:`~flightsamp.bridge.clock.WallClock` (real time,
``speed`` > 1 faster) in :meth:`SitlVehicle.start` (a thread) or driven step by step (lockstep) with
:meth:`SitlVehicle.advance_to` and :meth:`SitlVehicle.poll`. In real time a setpoint counts as received when the
vehicle reads it (PX4's MAVLink receiver stamps it on receipt), and the vehicle reads its socket before stepping
physics across a stall of its own loop (:meth:`SitlVehicle._run`); in lockstep at the physics period it is delivered.
"""

from __future__ import annotations

import logging
import socket
import threading

import numpy as np
from flightsamp.sim.sitl import params as px4_params
from flightsamp.sim.sitl.estimator import Ekf2Estimator
from flightsamp.sim.sitl.logserver import LogServer
from flightsamp.sim.sitl.mavlink_io import MavlinkIO
from flightsamp.sim.sitl.plant import Plant, VehicleModel
from flightsamp.sim.sitl.px4_modes import Px4Commander
from flightsamp.sim.sitl.vehicle_config import VehicleConfig

from flightsamp.bridge import px4
from flightsamp.bridge.clock import WallClock
from flightsamp.bridge.link import Link
from flightsamp.bridge.mocap import TimeSync
from flightsamp.bridge.transport import UdpTransport

log = logging.getLogger(__name__)

#: The most vehicle time (s) the real-time loop steps between two reads of its socket when it is behind the clock.
CATCH_UP_S = 0.02


class SitlVehicle(Px4Commander, Ekf2Estimator, MavlinkIO):
    """The vehicle (see the module docstring). ``port`` is its UDP port; ``events`` a list of (t, text).

    Its parts: :class:`~flightsamp.sim.sitl.px4_modes.Px4Commander` (modes, arming, failsafes, commands),
    :class:`~flightsamp.sim.sitl.estimator.Ekf2Estimator` (local frame, vision fusion), :class:`~flightsamp.sim.sitl.mavlink_io.MavlinkIO`
    (telemetry, streams, mocap, incoming messages); configuration in :mod:`flightsamp.sim.sitl.vehicle_config`."""

    def __init__(self, model: VehicleModel | None = None, config: VehicleConfig | None = None, clock=None):
        self.model = model or VehicleModel()
        self.cfg = config or VehicleConfig()
        self.clock = clock or WallClock(self.cfg.speed)
        self.plant = Plant(self.model, self.cfg.start_pos_enu, self.cfg.start_yaw_rad)
        self.plant.t = self.clock.now()
        self.params = {k: [px4_params.check(k, v), int(t)] for k, (v, t) in self.cfg.params.items()}   # ParamError: refused
        if self.cfg.hover_thrust_from_model and "MPC_THR_HOVER" in self.params:
            self.params["MPC_THR_HOVER"][0] = self.hover_thrust()
        self.transport = UdpTransport(self.cfg.bind, remotes=self.cfg.remotes, max_partners=self.cfg.max_partners)
        self.link = Link(self.transport, sysid=self.cfg.sysid, compid=1, signing_key=self.cfg.signing_key, latch="first")
        self.port = self.transport.local_address[1]
        self.params_refused = 0
        self.intervals = {k: 1.0 / r for k, r in self.cfg.streams.items() if r > 0}
        self._next = {k: self.plant.t for k in self.intervals}
        self.armed = False
        self.mode = px4.HOLD
        self.prearm_announced = False
        self._prearm_reason = None
        self.local_position_valid_t = self.plant.t + self.cfg.local_position_valid_after_s
        self.statustexts: list[tuple[float, str]] = []
        self._imu_prev = None
        self.events: list[tuple[float, str]] = []
        self.home_enu = np.array(self.cfg.start_pos_enu, dtype=float)
        self.hold_qd = self._hold_here()
        self.sp_kind = None            # "position" | "attitude"
        self.sp_qd = None              # position setpoint as a desired state (ENU)
        self.sp_att = None             # (quat_enu_flu, thrust, rates_flu or None)
        self.sp_first_t = None
        self.sp_last_t = None          # vehicle time the last valid setpoint was received (see poll)
        self._rx_t = None              # receipt time of the message being handled (poll's stamp_on_receipt), else None
        self.sp_count = 0
        self.sp_rejected = 0
        self.t_boot = self.plant.t     # vehicle time of the last (re)boot: time_boot_ms, time_usec and TIMESYNC count from it
        self.timesync = TimeSync(now_ns=lambda: int((self.clock.now() - self.t_boot) * 1e9))
        self.vision_count = 0
        self.vision_last_t = None
        self.vision_errors_m: list[float] = []
        self.vision_latency_s: list[float] = []
        self._mocap_sent: dict[int, float] = {}
        self._mocap_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM) if self.cfg.mocap_target else None
        self._mocap_seq = 0
        self._next_mocap = self.plant.t
        self.mocap_frozen = False
        self.land_target_z = None
        self.command_log: list[tuple[int, int]] = []
        self._est_rng = np.random.default_rng(self.cfg.seed)
        self._boot_estimator()
        self._stop = threading.Event()
        self._thread = None
        self._lock = threading.RLock()
        self.log_server = LogServer(self.cfg.log_dir) if self.cfg.log_dir else None   # LOG_* requests (log fetch)

    # ------------------------------------------------------------------ running
    def start(self) -> SitlVehicle:
        self._thread = threading.Thread(target=self._run, name="sitl-vehicle", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        self.link.close()
        if self._mocap_sock is not None:
            self._mocap_sock.close()

    def __enter__(self) -> SitlVehicle:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _run(self) -> None:
        """The real-time loop (:meth:`start`'s thread): read what is waiting (waiting for input until the next physics
        period, not at all when behind the clock), then step physics up to the clock, at most :data:`CATCH_UP_S` of
        vehicle time between two reads.

        Every read stamps its setpoints on receipt (``poll(stamp_on_receipt=True)``: the clock time they were read, as
        PX4's MAVLink receiver thread stamps a setpoint when it takes it, whatever the rest of the autopilot is doing).
        After a stall of this loop (the host busy, the process descheduled) the setpoints that arrived meanwhile are
        therefore read before the physics steps across the gap and count as received at the end of the stall: a stall
        longer than COM_OF_LOSS_T with the stream going gives no offboard-loss failsafe, a stream that had stopped
        still does (its last setpoint is as old as it is)."""
        h = self.plant.h
        try:
            while not self._stop.is_set():
                wait = (self.plant.t + h - self.clock.now()) / self.clock.speed   # < 0 behind the clock: no wait
                self.poll(min(max(wait, 0.0), 0.002), stamp_on_receipt=True)
                self.advance_to(min(self.clock.now(), self.plant.t + CATCH_UP_S))
        except Exception:  # the thread must never die silently: record, then stop
            log.exception("SIL vehicle stopped")
            self.events.append((self.clock.now(), "vehicle crashed"))

    def poll(self, timeout_s: float = 0.0, *, stamp_on_receipt: bool = False) -> int:
        """Handle every message waiting (within timeout_s); returns how many.

        A setpoint counts as received at the physics time (``plant.t``: lockstep, where the caller delivers each message
        at the period it was sent), or with ``stamp_on_receipt`` at the clock time of this read (the real-time loop,
        :meth:`_run`; never before ``plant.t``)."""
        msgs = self.link.recv(timeout_s)
        rx_t = self.clock.now() if stamp_on_receipt else None
        for m in msgs:
            try:
                with self._lock:
                    self._rx_t = rx_t
                    try:
                        self._handle(m)
                    finally:
                        self._rx_t = None
            except Exception as e:  # a malformed but parseable message must not stop the vehicle
                log.debug("SIL vehicle ignored %s: %s", m.get_type(), e)
        return len(msgs)

    def advance_to(self, t: float) -> None:
        """Step physics, failsafes and streams up to time t."""
        h = self.plant.h
        with self._lock:
            while self.plant.t + h <= t + 1e-12:
                self._failsafes()
                self._physics()
                self._streams()
                self._mocap()
                if self.log_server is not None:
                    for msg in self.log_server.due(self.plant.t):
                        self._send(msg)

    def reboot(self) -> None:
        """Start over as a freshly booted vehicle (see the module docstring); the clock keeps running."""
        with self._lock:
            t = self.plant.t
            self.plant = Plant(self.model, self.cfg.start_pos_enu, self.cfg.start_yaw_rad)
            self.plant.t = t
            self.t_boot = t
            self.armed, self.mode = False, px4.HOLD
            self.prearm_announced = False
            self.local_position_valid_t = t + self.cfg.local_position_valid_after_s
            self.hold_qd = self._hold_here()
            self.sp_kind = self.sp_qd = self.sp_att = self.sp_first_t = self.sp_last_t = None
            self.land_target_z = None
            self.intervals = {k: 1.0 / r for k, r in self.cfg.streams.items() if r > 0}
            self._next = {k: t for k in self.intervals}
            self.timesync.offset_ns = None
            self.timesync.samples = 0
            self.link.mav.seq = 0
            self.link.unlatch()
            self._boot_estimator()
            self.events.append((t, "rebooted"))
