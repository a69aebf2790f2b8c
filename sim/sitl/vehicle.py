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
- Streams at the default rates of PX4 v1.15's onboard link (measured, :data:`DEFAULT_STREAMS`), each changeable
  with SET_MESSAGE_INTERVAL; ESTIMATOR_STATUS on request only. SYS_STATUS carries the pre-arm bit
  (MAV_SYS_STATUS_PREARM_CHECK: arming in the present mode would pass, as PX4's ``SYS_STATUS.hpp``), no RC receiver,
  the battery (``battery_pct``); STATUSTEXT "Ready for takeoff!" once the pre-arm checks first pass.
- ESTIMATOR_STATUS ``flags`` as EKF2's solution status: attitude, vertical velocity and position always; horizontal
  velocity and relative position while vision is fused horizontally (:meth:`SitlVehicle.vision_fusion`: EKF2_EV_CTRL
  has the horizontal-position bit and vision arrived within 0.5 s), else CONST_POS_MODE (no horizontal aiding: the vehicle has no GPS).
- PARAM_REQUEST_READ / PARAM_REQUEST_LIST / PARAM_SET for the parameters of :mod:`sim.sitl.params` (REAL32 / INT32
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

The state estimate sent is the true state (no EKF dynamics) in the vehicle's local frame, which is placed as EKF2 places
it (:attr:`VehicleConfig.local_origin_ned_m`): without vision, its origin is where the estimator booted, horizontally
at the vehicle and vertically ``local_origin_ned_m`` off the ground (PX4 v1.15.4 SITL: z = +0.98 m and +2.12 m NED
on the ground), plus a height error drawn at each boot (``ekf_height_error_m``, EKF2's height at arming was 0.05–0.3 m
off the truth run to run), so the estimate at rest reads ``local_origin_ned_m`` + (0, 0, −error). EKF2 fuses the vision
on an axis when EKF2_EV_CTRL enables it (bit 0: horizontal position and yaw; bit 1 with EKF2_HGT_REF 3, vision: height)
and vision samples arrive (:meth:`SitlVehicle.vision_fusion`, one predicate for the frame and ESTIMATOR_STATUS); when
fusion starts on an axis, that axis of the local frame resets onto the vision frame (no offset) and stays there.
Setpoints are read in the same local frame.

Time: a :class:`~flightsamp.bridge.clock.WallClock` (real time,
``speed`` > 1 faster) in :meth:`SitlVehicle.start` (a thread) or driven step by step (lockstep) with
:meth:`SitlVehicle.advance_to` and :meth:`SitlVehicle.poll`.
"""

from __future__ import annotations

import logging
import math
import socket
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from flightsamp.bridge import frames, px4
from flightsamp.bridge import params as mav_params
from flightsamp.bridge.arena import ArenaAlignment
from flightsamp.bridge.clock import WallClock
from flightsamp.bridge.link import Link, mavlink
from flightsamp.bridge.mocap import SIL_MOCAP, SIL_MOCAP_MAGIC, TimeSync
from flightsamp.bridge.transport import UdpTransport
from sim.sitl import params as px4_params
from sim.sitl.logserver import LogServer
from sim.sitl.plant import Plant, VehicleModel

log = logging.getLogger(__name__)

#: Default stream rates, Hz: PX4 v1.15.4 SITL's onboard link, measured (shared/FIELD_NOTES.md; GPS_RAW_INT and
#: GLOBAL_POSITION_INT left out: the SIL vehicle has no GPS).
DEFAULT_STREAMS = {
    "HEARTBEAT": 1.0, "ATTITUDE": 100.0, "ATTITUDE_QUATERNION": 50.0, "HIGHRES_IMU": 50.0, "LOCAL_POSITION_NED": 30.0,
    "ODOMETRY": 30.0, "TIMESYNC": 10.0, "POSITION_TARGET_LOCAL_NED": 10.0, "ATTITUDE_TARGET": 10.0,
    "EXTENDED_SYS_STATE": 5.0, "SYS_STATUS": 5.0,
}
#: Messages streamed only when asked for (SET_MESSAGE_INTERVAL).
ON_REQUEST_STREAMS = ("ESTIMATOR_STATUS", "HOME_POSITION")
#: Modes flown on sticks: PX4 refuses to arm in them without manual control input (``checks/modeCheck.cpp``).
STICK_MODES = frozenset(px4.custom_mode(m) for m in (px4.MainMode.MANUAL, px4.MainMode.ALTCTL, px4.MainMode.POSCTL,
                                                     px4.MainMode.STABILIZED, px4.MainMode.ACRO))
MAV_SYS_STATUS_PREARM_CHECK = 0x10000000
#: EKF2 solution status bits (ESTIMATOR_STATUS.flags, ESTIMATOR_STATUS_FLAGS).
EST_ATTITUDE, EST_VELOCITY_HORIZ, EST_VELOCITY_VERT, EST_POS_HORIZ_REL = 1, 2, 4, 8
EST_POS_VERT_ABS, EST_CONST_POS_MODE, EST_PRED_POS_HORIZ_REL = 32, 128, 256
#: Vision older than this is not fused (s).
VISION_TIMEOUT_S = 0.5
#: Parameters: name → (value, MAV_PARAM_TYPE: 9 REAL32, 6 INT32); metadata and sources in :mod:`sim.sitl.params`.
DEFAULT_PARAMS = px4_params.defaults()
#: PX4-like local origin for ``flightsamp sitl`` and the lockstep flights, NED m: the estimate on the ground before the
#: height error (PX4 v1.15.4 SITL measured z = +0.98 and +2.12 m; 1.5 m lies between).
PX4_LOCAL_ORIGIN_NED_M = (0.0, 0.0, 1.5)
#: EKF2's height error at arming, m (PX4 v1.15.4 SITL: 0.05–0.3 m off the truth run to run); drawn uniform, random sign.
PX4_EKF_HEIGHT_ERROR_M = (0.05, 0.3)


@dataclass
class VehicleConfig:
    """How the SIL vehicle behaves on the link.

    sysid : its system id (component 1 = autopilot).  bind : UDP address it listens on (port 0: any free one).
    remotes : addresses it sends to before a partner is latched (PX4 SITL sends to 14540).
    max_partners : how many senders of valid frames it latches as partners (PX4: 1); telemetry goes to them.
    speed : clock speed (1: real time).  battery_pct : SYS_STATUS battery_remaining, %.
    hover_thrust_from_model : MPC_THR_HOVER = the model's true hover thrust (else the configured value).
    max_stream_rate_hz : the fastest any stream is sent (PX4 caps a link's streams by its data rate, MAV_x_RATE; a
    SET_MESSAGE_INTERVAL asking more is acknowledged and sent at this rate).
    local_position_valid_after_s : time after (re)boot before EKF2's local position is valid (PX4 refuses OFFBOARD with
    position setpoints until then), s.
    mocap_target : (host, port) of the simulated mocap stream (None: off); mocap_rate_hz.
    land_speed_m_s : AUTO.LAND descent rate.  signing_key : 32 bytes (sign and require signatures).
    start_pos_enu, start_yaw_rad : initial pose (on the ground at z = 0), world (arena) ENU.
    local_origin_ned_m : None: the local frame is the world frame (the estimate is the truth); (x, y, z): EKF2-like,
        the estimate at the boot pose reads this (NED, m; PX4-like: :data:`PX4_LOCAL_ORIGIN_NED_M`), axes the world's.
    ekf_height_error_m : (lo, hi) magnitude range of the height error drawn at each boot (m; (0, 0): none; with
        ``local_origin_ned_m`` only); ``seed`` its generator's seed (numpy default_rng).
    local_yaw_rad : with ``local_origin_ned_m``, the world's rotation about z against the local frame's ENU axes
        (rad; ``fly --vehicle-at``'s YAW for this vehicle): p_local = R_z(yaw) p_world + t.
    log_dir : folder of ``.ulg`` files served over MAVLink's log protocol (:mod:`sim.sitl.logserver`; None: none).
    """

    sysid: int = 1
    bind: tuple = ("127.0.0.1", 0)
    remotes: tuple = ()
    max_partners: int = 1
    speed: float = 1.0
    battery_pct: int = 100
    hover_thrust_from_model: bool = True
    local_position_valid_after_s: float = 0.0
    max_stream_rate_hz: float = 500.0
    mocap_target: tuple | None = None
    mocap_rate_hz: float = 100.0
    land_speed_m_s: float = 0.7
    signing_key: bytes | None = None
    start_pos_enu: tuple = (0.0, 0.0, 0.0)
    start_yaw_rad: float = 0.0
    streams: dict = field(default_factory=lambda: dict(DEFAULT_STREAMS))
    params: dict = field(default_factory=lambda: dict(DEFAULT_PARAMS))
    log_dir: str | None = None
    local_origin_ned_m: tuple | None = None
    ekf_height_error_m: tuple = (0.0, 0.0)
    seed: int = 0
    local_yaw_rad: float = 0.0

    def __post_init__(self):
        if self.local_origin_ned_m is not None:
            o = tuple(float(c) for c in self.local_origin_ned_m)
            if len(o) != 3 or not all(math.isfinite(c) for c in o):
                raise ValueError(f"local_origin_ned_m must be 3 finite numbers (NED, m), got {self.local_origin_ned_m!r}")
            self.local_origin_ned_m = o
        lo, hi = (float(c) for c in self.ekf_height_error_m)
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo <= hi):
            raise ValueError(f"ekf_height_error_m must be (lo, hi) with 0 <= lo <= hi, got {self.ekf_height_error_m!r}")
        self.ekf_height_error_m = (lo, hi)
        if not math.isfinite(float(self.local_yaw_rad)):
            raise ValueError(f"local_yaw_rad must be finite, got {self.local_yaw_rad!r}")


class SitlVehicle:
    """The vehicle (see the module docstring). ``port`` is its UDP port; ``events`` a list of (t, text)."""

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
        self.sp_last_t = None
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
        h = self.plant.h
        try:
            while not self._stop.is_set():
                now = self.clock.now()
                self.advance_to(now)
                wait = (self.plant.t + h - self.clock.now()) / self.clock.speed
                self.poll(min(max(wait, 0.0), 0.002))
        except Exception:  # the thread must never die silently: record, then stop
            log.exception("SIL vehicle stopped")
            self.events.append((self.clock.now(), "vehicle crashed"))

    def poll(self, timeout_s: float = 0.0) -> int:
        """Handle every message waiting (within timeout_s); returns how many."""
        msgs = self.link.recv(timeout_s)
        for m in msgs:
            try:
                with self._lock:
                    self._handle(m)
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

    # ------------------------------------------------------------------ estimator frame
    def _boot_estimator(self) -> None:
        """Place the local frame as EKF2 does at boot (see the module docstring): ``height_error_m`` drawn, vision
        not yet fused."""
        self._vision_reset = (False, False)   # axes (horizontal, height) reset onto the vision frame since boot
        self.height_error_m = 0.0
        o = self.cfg.local_origin_ned_m
        self._ekf_frame = ArenaAlignment.identity()
        if o is not None:
            lo, hi = self.cfg.ekf_height_error_m
            if hi > 0.0:
                self.height_error_m = float(self._est_rng.uniform(lo, hi) * self._est_rng.choice((-1.0, 1.0)))
            est = (o[1], o[0], -o[2] + self.height_error_m)   # the estimate at the boot pose, local ENU
            self._ekf_frame = ArenaAlignment.from_vehicle_at(self.plant.x[0:3], float(self.cfg.local_yaw_rad), est)
        self._frame = self._ekf_frame

    def local_frame(self) -> ArenaAlignment:
        """The map world ENU → local ENU now (an :class:`~flightsamp.bridge.arena.ArenaAlignment`, world as the arena):
        the EKF2-like frame, with the axes that follow a fused vision frame reset onto it (horizontal fusion takes
        the yaw along: EKF2 fuses the vision yaw with EKF2_EV_CTRL 15)."""
        return self._frame

    def _update_frame(self) -> None:
        f = self._ekf_frame
        horizontal, height = self._vision_reset
        if (horizontal or height) and not f.is_identity:
            yaw, (tx, ty, tz) = f.yaw_rad, f.translation_m
            if horizontal:
                yaw, tx, ty = 0.0, 0.0, 0.0
            if height:
                tz = 0.0
            f = ArenaAlignment(yaw, (tx, ty, tz), f.source)
        self._frame = f

    def local_offset_enu(self) -> np.ndarray:
        """p_local − p_world (ENU, m) at the vehicle's position now."""
        x = self.plant.x[0:3]
        return np.array(self._frame.to_local(x)) - x

    # ------------------------------------------------------------------ physics and modes
    def _hold_here(self) -> np.ndarray:
        qd = np.zeros(11)
        qd[0:3] = self.plant.x[0:3]
        qd[9] = self.plant.yaw_rad
        return qd

    def _set_mode(self, cm: int, why: str) -> None:
        if cm != self.mode:
            self.events.append((self.plant.t, f"mode {px4.mode_name(self.mode)} -> {px4.mode_name(cm)} ({why})"))
        if cm in (px4.HOLD, px4.POSCTL) and cm != self.mode:
            self.hold_qd = self._hold_here()
        if cm == px4.LAND:
            self.hold_qd = self._hold_here()
        self.mode = cm

    def _physics(self) -> None:
        p = self.plant
        if not self.armed:
            p.rest()
            return
        if self.mode == px4.OFFBOARD and self.sp_kind == "attitude" and self.sp_att is not None:
            q, thr, rates = self.sp_att
            u = p.attitude_command(q, thr, rates)
        elif self.mode == px4.OFFBOARD and self.sp_kind == "position" and self.sp_qd is not None:
            u = p.position_command(self.sp_qd)
        elif self.mode == px4.LAND:
            qd = self.hold_qd.copy()
            qd[2] = max(p.x[2] - 0.3, -0.2)
            qd[5] = -self.cfg.land_speed_m_s
            u = p.position_command(qd)
            if p.on_ground:
                self._disarm("landed")
                return
        else:
            u = p.position_command(self.hold_qd)
        p.step(u)

    def _failsafes(self) -> None:
        if self.mode != px4.OFFBOARD or not self.armed:
            return
        loss_t = self.params["COM_OF_LOSS_T"][0]
        if self.sp_last_t is None or self.plant.t - self.sp_last_t > loss_t:
            act = int(self.params["COM_OBL_RC_ACT"][0])
            name = px4.OFFBOARD_LOSS_ACTIONS.get(act, "hold")
            self.events.append((self.plant.t, f"offboard lost: {name}"))
            if act == 4:
                self._set_mode(px4.LAND, "offboard lost")
            elif act == 7:
                self._disarm("offboard lost")
            else:
                self._set_mode(px4.HOLD, "offboard lost")

    def _disarm(self, why: str) -> None:
        if self.armed:
            self.events.append((self.plant.t, f"disarmed ({why})"))
        self.armed = False
        if self.mode in (px4.OFFBOARD, px4.LAND):
            self.mode = px4.POSCTL

    def hover_thrust(self) -> float:
        """The normalised thrust that holds the true body in a hover (f_max = k_f,n Σ u_max; the inner loop allocates
        with the nominal k_f), clipped to MPC_THR_HOVER's 0.1–0.8."""
        m = self.model
        h = m.body.m * m.body.g * (m.nominal.k_f / m.body.k_f) / m.f_max_n
        return px4_params.check("MPC_THR_HOVER", float(np.float32(min(max(h, 0.1), 0.8))))

    def _offboard_signal(self) -> bool:
        """PX4's offboard-signal check: a setpoint arrived less than COM_OF_LOSS_T ago."""
        return self.sp_last_t is not None and self.plant.t - self.sp_last_t < self.params["COM_OF_LOSS_T"][0]

    def offboard_refusal(self) -> str | None:
        """Why OFFBOARD is unavailable now (PX4's ``offboardCheck.cpp``), None if it is available: no setpoint within
        COM_OF_LOSS_T, or position setpoints while the local position is not (yet) valid."""
        if not self._offboard_signal():
            return "no setpoint within COM_OF_LOSS_T"
        if self.sp_kind == "position" and self.plant.t < self.local_position_valid_t:
            return "position setpoints and no valid local position"
        return None

    def arming_refusal(self, mode: int | None = None) -> str | None:
        """Why arming in ``mode`` (default: the present one) is refused (PX4's STATUSTEXT), None if it is allowed."""
        mode = self.mode if mode is None else mode
        if int(self.params["COM_RC_IN_MODE"][0]) != 4:       # no RC on this vehicle (checks/rcAndDataLinkCheck.cpp)
            return "Preflight Fail: No manual control input"
        if mode in STICK_MODES:                               # checks/modeCheck.cpp: the mode needs sticks
            return "Preflight Fail: No manual control input"
        if mode == px4.OFFBOARD and self.offboard_refusal() is not None:
            return "Preflight Fail: offboard control signal lost"
        return None

    def _statustext(self, text: str, severity: int = 6) -> None:
        self.statustexts.append((self.plant.t, text))
        self._send(mavlink.MAVLink_statustext_message(severity, text.encode()[:50]))

    def vision_fusion(self) -> tuple[bool, bool]:
        """The axes EKF2 fuses the vision on now, (horizontal position and yaw, height): an axis is fused when
        EKF2_EV_CTRL enables it (bit 0: horizontal position; bit 1 with EKF2_HGT_REF 3, vision: height) and a vision
        sample arrived within ``VISION_TIMEOUT_S``. The local frame's reset and ESTIMATOR_STATUS both follow it."""
        if self.vision_last_t is None or self.plant.t - self.vision_last_t > VISION_TIMEOUT_S:
            return (False, False)
        ev = int(self.params["EKF2_EV_CTRL"][0])
        return (bool(ev & 1), bool(ev & 2) and int(self.params["EKF2_HGT_REF"][0]) == 3)

    def ekf_fuses_vision(self) -> bool:
        """EKF2 fuses the vision's horizontal position (:meth:`vision_fusion`): what ESTIMATOR_STATUS reports."""
        return self.vision_fusion()[0]

    # ------------------------------------------------------------------ telemetry
    def _time_boot_ms(self) -> int:
        return int((self.plant.t - self.t_boot) * 1000) & 0xFFFFFFFF

    def _send(self, msg) -> None:
        self.link.send(msg)

    def _message(self, name: str):
        p = self.plant
        x = p.x
        t_ms = self._time_boot_ms()
        lf = self._frame
        pos, vel = frames.enu_to_ned(lf.to_local(x[0:3])), frames.enu_to_ned(lf.vec_to_local(x[3:6]))
        q = frames.quat_enu_flu_to_ned_frd(x[6:10] if lf.yaw_rad == 0.0 else lf.quat_to_local(x[6:10]))
        w = frames.flu_to_frd(x[10:13])
        if name == "HEARTBEAT":
            base = px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (px4.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
            return mavlink.MAVLink_heartbeat_message(px4.MAV_TYPE_QUADROTOR, px4.MAV_AUTOPILOT_PX4, base, self.mode,
                                                     px4.MAV_STATE_ACTIVE if self.armed else px4.MAV_STATE_STANDBY, 3)
        if name == "LOCAL_POSITION_NED":
            return mavlink.MAVLink_local_position_ned_message(t_ms, *map(float, pos), *map(float, vel))
        if name == "ATTITUDE_QUATERNION":
            return mavlink.MAVLink_attitude_quaternion_message(t_ms, *map(float, q), *map(float, w))
        if name == "ODOMETRY":
            nan21 = [float("nan")] * 21
            v_body = _rotate_inv(q, vel)
            return mavlink.MAVLink_odometry_message(int((p.t - self.t_boot) * 1e6), px4.MAV_FRAME_LOCAL_NED, 12,   # child: body FRD velocity
                                                    *map(float, pos), [float(v) for v in q],
                                                    *map(float, v_body), *map(float, w), nan21, nan21, 0, 1, 100)
        if name == "EXTENDED_SYS_STATE":
            landed = px4.MAV_LANDED_STATE_ON_GROUND if p.on_ground else (px4.MAV_LANDED_STATE_LANDING if self.mode == px4.LAND
                                                                          else px4.MAV_LANDED_STATE_IN_AIR)
            return mavlink.MAVLink_extended_sys_state_message(0, landed)
        if name == "SYS_STATUS":
            why = self.arming_refusal()
            can_arm = why is None
            if can_arm and not self.prearm_announced and not self.armed:
                self.prearm_announced = True
                self._statustext("Ready for takeoff!")
            if why != self._prearm_reason and not self.armed and why is not None:   # PX4 reports a failing check when it changes
                self._statustext(why, 4)
            self._prearm_reason = why
            sensors = 0x1 | 0x2 | 0x8 | 0x20 | 0x8000 | 0x200000   # gyro, accel, baro, vision position, motors, AHRS
            health = sensors | (MAV_SYS_STATUS_PREARM_CHECK if can_arm else 0)
            return mavlink.MAVLink_sys_status_message(sensors, sensors, health, 500, 16000, -1, int(self.cfg.battery_pct),
                                                      0, 0, 0, 0, 0, 0)
        if name == "ATTITUDE":
            roll, pitch, yaw = _euler_ned_frd(q)
            return mavlink.MAVLink_attitude_message(t_ms, roll, pitch, yaw, *map(float, w))
        if name == "HIGHRES_IMU":
            t_s, v_prev = self._imu_prev if self._imu_prev is not None else (p.t, vel)
            a_ned = (vel - v_prev) / (p.t - t_s) if p.t > t_s else np.zeros(3)
            self._imu_prev = (p.t, vel)
            f_frd = _rotate_inv(q, a_ned - np.array([0.0, 0.0, self.model.body.g]))   # specific force, body FRD
            alt = float(x[2])
            return mavlink.MAVLink_highres_imu_message(int((p.t - self.t_boot) * 1e6), *map(float, f_frd), *map(float, w),
                                                       0.2, 0.0, 0.4, 1013.25 - alt / 8.3, 0.0, alt, 25.0, 0x1FFF, 0)
        if name == "POSITION_TARGET_LOCAL_NED":
            qd = self.sp_qd if self.sp_kind == "position" and self.sp_qd is not None else self.hold_qd
            sp_pos, sp_vel, sp_acc = frames.enu_to_ned(qd[0:3]), frames.enu_to_ned(qd[3:6]), frames.enu_to_ned(qd[6:9])
            return mavlink.MAVLink_position_target_local_ned_message(t_ms, px4.MAV_FRAME_LOCAL_NED, px4.MASK_POS_VEL_ACC_YAW,
                                                                     *map(float, sp_pos), *map(float, sp_vel), *map(float, sp_acc),
                                                                     float(frames.yaw_enu_to_ned(qd[9])), 0.0)
        if name == "ATTITUDE_TARGET":
            if self.sp_kind == "attitude" and self.sp_att is not None:
                q_sp, thr = frames.quat_enu_flu_to_ned_frd(self.sp_att[0]), self.sp_att[1]
            else:
                q_sp, thr = q, float(self.params["MPC_THR_HOVER"][0]) if self.armed else 0.0
            return mavlink.MAVLink_attitude_target_message(t_ms, px4.ATT_IGNORE_RATES, [float(v) for v in q_sp], 0.0, 0.0, 0.0,
                                                           float(thr))
        if name == "ESTIMATOR_STATUS":
            flags = EST_ATTITUDE | EST_VELOCITY_VERT | EST_POS_VERT_ABS
            flags |= (EST_VELOCITY_HORIZ | EST_POS_HORIZ_REL | EST_PRED_POS_HORIZ_REL) if self.ekf_fuses_vision() else EST_CONST_POS_MODE
            return mavlink.MAVLink_estimator_status_message(int((p.t - self.t_boot) * 1e6), flags, 0.1, 0.1, 0.1, 0.0, 0.0,
                                                            0.0, 0.02, 0.02)
        if name == "TIMESYNC":
            return self.timesync.request()
        if name == "HOME_POSITION":
            h = frames.enu_to_ned(self._frame.to_local(self.home_enu))
            return mavlink.MAVLink_home_position_message(0, 0, 0, float(h[0]), float(h[1]), float(h[2]), [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)
        if name == "AUTOPILOT_VERSION":
            # MAV_PROTOCOL_CAPABILITY_*: mission float/int, param float, command int, param encode bytewise, set attitude
            # target, set position target local NED / global int, flight termination, MAVLink 2 (PX4's mavlink_main.cpp)
            caps = 0x1 | 0x2 | 0x4 | 0x8 | 0x10 | 0x40 | 0x80 | 0x100 | 0x800 | 0x2000
            return mavlink.MAVLink_autopilot_version_message(caps, 0x010F0000, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0x1234, [0] * 18)
        return None

    def _streams(self) -> None:
        t = self.plant.t
        for name, iv in self.intervals.items():
            if t + 1e-9 >= self._next[name]:
                self._next[name] = max(self._next[name] + iv, t)
                m = self._message(name)
                if m is not None:
                    self._send(m)

    def _mocap(self) -> None:
        if self._mocap_sock is None or self.mocap_frozen:
            return
        t = self.plant.t
        if t + 1e-9 < self._next_mocap:
            return
        self._next_mocap = max(self._next_mocap + 1.0 / self.cfg.mocap_rate_hz, t)
        self._mocap_seq += 1
        wall = time.monotonic()
        x = self.plant.x
        data = SIL_MOCAP.pack(SIL_MOCAP_MAGIC, self._mocap_seq & 0xFFFFFFFF, t, wall, *map(float, x[0:3]), *map(float, x[6:10]))
        self._mocap_sent[self._mocap_seq] = wall
        if len(self._mocap_sent) > 4096:
            for k in sorted(self._mocap_sent)[:2048]:
                del self._mocap_sent[k]
        try:
            self._mocap_sock.sendto(data, self.cfg.mocap_target)
        except OSError:
            pass

    # ------------------------------------------------------------------ incoming
    def _ack(self, cmd: int, result: int, msg) -> None:
        self._send(mavlink.MAVLink_command_ack_message(cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))

    def _handle(self, m) -> None:
        kind = m.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            if getattr(m, "target_system", self.cfg.sysid) not in (0, self.cfg.sysid):
                return
            self._command(m)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._position_target(m)
        elif kind == "SET_ATTITUDE_TARGET":
            self._attitude_target(m)
        elif kind == "TIMESYNC":
            ans = self.timesync.handle(m)
            if ans is not None:
                self._send(ans)
        elif kind in ("VISION_POSITION_ESTIMATE", "ODOMETRY"):
            self._vision(m)
        elif kind == "PARAM_REQUEST_READ":
            name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
            name = name.rstrip("\x00")
            if m.param_index >= 0 and not name:
                names = list(self.params)
                if m.param_index < len(names):
                    self._param_value(names[m.param_index])
            elif name in self.params:
                self._param_value(name)
        elif kind == "PARAM_REQUEST_LIST":
            for n in self.params:
                self._param_value(n)
        elif kind == "PARAM_SET":
            self._param_set(m)
        elif kind in ("LOG_REQUEST_LIST", "LOG_REQUEST_DATA", "LOG_REQUEST_END") and self.log_server is not None:
            if getattr(m, "target_system", self.cfg.sysid) in (0, self.cfg.sysid):
                for msg in self.log_server.handle(m, self.plant.t):
                    self._send(msg)

    def _param_set(self, m) -> None:
        """PARAM_SET (MAVLink parameter protocol): the new value in PARAM_VALUE, or the unchanged one if refused. The
        float field is read in the parameter's own type (bytewise for INT32), whatever ``param_type`` says, as PX4 does."""
        name = mav_params.param_name(m.param_id)
        if m.target_system != self.cfg.sysid or m.target_component not in (0, 1) or name not in self.params:
            self.params_refused += 1
            self.events.append((self.plant.t, f"PARAM_SET {name!r} from sysid {m.get_srcSystem()} to "
                                              f"{m.target_system}/{m.target_component} refused: not ours"))
            return
        try:
            v = px4_params.check(name, mav_params.decode(m.param_value, self.params[name][1]))
        except (px4_params.ParamError, mav_params.ParamError) as e:
            self.params_refused += 1
            self.events.append((self.plant.t, f"PARAM_SET refused: {e}"))
        else:
            self.params[name][0] = v
            self._update_frame()
        self._param_value(name)

    def _param_value(self, name: str) -> None:
        names = list(self.params)
        v, t = self.params[name]
        self._send(mavlink.MAVLink_param_value_message(name.encode(), mav_params.encode(v, t), t, len(names), names.index(name)))

    def _command(self, m) -> None:
        cmd = m.command
        self.command_log.append((cmd, int(self.plant.t * 1000)))
        p1, p2, p3 = m.param1, m.param2, m.param3
        if cmd == px4.MAV_CMD_COMPONENT_ARM_DISARM:
            if p1 >= 0.5:
                if not self.armed:
                    why = self.arming_refusal()
                    if why is not None:
                        self._statustext(why, 3)
                        self.events.append((self.plant.t, f"arming refused: {why}"))
                        return self._ack(cmd, px4.MAV_RESULT_DENIED, m)
                    self.armed = True
                    self.hold_qd = self._hold_here()
                    self.events.append((self.plant.t, "armed"))
            else:
                self._disarm("commanded")
            return self._ack(cmd, px4.MAV_RESULT_ACCEPTED, m)
        if cmd == px4.MAV_CMD_DO_SET_MODE:
            if not (int(p1) & px4.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
                return self._ack(cmd, px4.MAV_RESULT_DENIED, m)
            main, sub = int(p2), int(p3)
            if main == px4.MainMode.AUTO and sub == 0:
                sub = px4.AutoSubMode.LOITER
            cm = px4.custom_mode(main, sub if main == px4.MainMode.AUTO else 0)
            if cm == px4.OFFBOARD:
                why = self.offboard_refusal()
                if why is not None:
                    self.events.append((self.plant.t, f"OFFBOARD denied: {why}"))
                    return self._ack(cmd, px4.MAV_RESULT_DENIED, m)
            elif cm not in (px4.POSCTL, px4.HOLD, px4.LAND, px4.custom_mode(px4.MainMode.ALTCTL)):
                return self._ack(cmd, px4.MAV_RESULT_UNSUPPORTED, m)
            self._set_mode(cm, "commanded")
            return self._ack(cmd, px4.MAV_RESULT_ACCEPTED, m)
        if cmd == px4.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            if int(p1) != 1:
                return self._ack(cmd, px4.MAV_RESULT_UNSUPPORTED, m)
            self._ack(cmd, px4.MAV_RESULT_ACCEPTED, m)
            self.reboot()
            return None
        if cmd == px4.MAV_CMD_NAV_LAND:
            self._set_mode(px4.LAND, "commanded")
            return self._ack(cmd, px4.MAV_RESULT_ACCEPTED, m)
        if cmd == px4.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = _msg_name(int(p1))
            if name == "HEARTBEAT":   # PX4 keeps it at 1 Hz (MavlinkReceiver::set_message_interval refuses message 0)
                return self._ack(cmd, px4.MAV_RESULT_FAILED, m)
            if name is None or name not in DEFAULT_STREAMS and name not in ON_REQUEST_STREAMS:
                return self._ack(cmd, px4.MAV_RESULT_UNSUPPORTED if name is None else px4.MAV_RESULT_ACCEPTED, m)
            if p2 < 0:
                self.intervals.pop(name, None)
            elif p2 == 0:
                if name in DEFAULT_STREAMS:
                    self.intervals[name] = 1.0 / DEFAULT_STREAMS[name]
                else:
                    self.intervals.pop(name, None)
            else:
                self.intervals[name] = max(p2 * 1e-6, 1.0 / self.cfg.max_stream_rate_hz)
            self._next[name] = self.plant.t
            return self._ack(cmd, px4.MAV_RESULT_ACCEPTED, m)
        if cmd in (px4.MAV_CMD_REQUEST_MESSAGE, 520):
            name = "AUTOPILOT_VERSION" if cmd == 520 else _msg_name(int(p1))
            msg = self._message(name) if name else None
            if msg is None:
                return self._ack(cmd, px4.MAV_RESULT_UNSUPPORTED, m)
            self._ack(cmd, px4.MAV_RESULT_ACCEPTED, m)
            self._send(msg)
            return None
        return self._ack(cmd, px4.MAV_RESULT_UNSUPPORTED, m)

    def _setpoint_received(self) -> None:
        t = self.plant.t
        if self.sp_last_t is None or t - self.sp_last_t > 0.5:
            self.sp_first_t = t
        self.sp_last_t = t
        self.sp_count += 1

    def _position_target(self, m) -> None:
        mask = int(m.type_mask)
        vals = np.array([m.x, m.y, m.z, m.vx, m.vy, m.vz, m.afx, m.afy, m.afz, m.yaw, m.yaw_rate], dtype=float)
        if m.coordinate_frame not in (px4.MAV_FRAME_LOCAL_NED, px4.MAV_FRAME_BODY_NED) or mask & px4.FORCE_SET:
            self.sp_rejected += 1
            return
        use = lambda bits: (mask & bits) == 0  # noqa: E731
        x = self.plant.x
        lf = self._frame   # LOCAL_NED setpoints are in the local frame; the controller flies the world's
        pos_ned, vel_ned, acc_ned = vals[0:3], vals[3:6], vals[6:9]
        body = m.coordinate_frame == px4.MAV_FRAME_BODY_NED
        if body:   # offsets from the vehicle along its heading: straight into the world frame
            c, s = math.cos(-self.plant.yaw_rad + math.pi / 2), math.sin(-self.plant.yaw_rad + math.pi / 2)
            rot = lambda v: np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])  # noqa: E731
            pos_ned = frames.enu_to_ned(x[0:3]) + rot(pos_ned)
            vel_ned, acc_ned = rot(vel_ned), rot(acc_ned)
        world = (lambda v: np.asarray(v)) if body else lf.to_arena   # noqa: E731
        vec = (lambda v: np.asarray(v)) if body else lf.vec_to_arena   # noqa: E731
        qd = np.zeros(11)
        if use(px4.IGNORE_POSITION):
            qd[0:3] = world(frames.ned_to_enu(pos_ned))
        else:
            qd[0:3] = x[0:3]
        if use(px4.IGNORE_VELOCITY):
            qd[3:6] = vec(frames.ned_to_enu(vel_ned))
        if use(px4.IGNORE_ACCELERATION):
            qd[6:9] = vec(frames.ned_to_enu(acc_ned))
        prev_yaw = self.sp_qd[9] if self.sp_qd is not None else self.plant.yaw_rad
        yaw_in = float(frames.yaw_ned_to_enu(float(vals[9])))
        qd[9] = (yaw_in if body else lf.yaw_to_arena(yaw_in)) if use(px4.IGNORE_YAW) else prev_yaw
        if use(px4.IGNORE_YAW_RATE):
            qd[10] = float(frames.yaw_rate_ned_to_enu(vals[10]))
        if not np.all(np.isfinite(qd)):
            self.sp_rejected += 1
            return
        self.sp_kind, self.sp_qd = "position", qd
        self._setpoint_received()

    def _attitude_target(self, m) -> None:
        mask = int(m.type_mask)
        q = np.array(m.q, dtype=float)
        rates = np.array([m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate], dtype=float)
        thrust = float(m.thrust)
        if not (np.all(np.isfinite(q)) and 0.5 < np.linalg.norm(q) < 1.5 and math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
            self.sp_rejected += 1
            return
        if mask & px4.ATT_IGNORE_ATTITUDE:
            q_enu = self.plant.x[6:10].copy()
        else:
            q_enu = frames.quat_ned_frd_to_enu_flu(q)
            if self._frame.yaw_rad != 0.0:
                q_enu = np.array(self._frame.quat_to_arena(q_enu))
        r = None
        if (mask & px4.ATT_IGNORE_RATES) != px4.ATT_IGNORE_RATES and np.all(np.isfinite(rates)):
            r = frames.frd_to_flu(np.where([(mask & b) == 0 for b in (1, 2, 4)], rates, 0.0))
        self.sp_kind, self.sp_att = "attitude", (q_enu, thrust, r)
        self._setpoint_received()

    def _vision(self, m) -> None:
        t = self.plant.t
        if m.get_type() == "ODOMETRY":
            if m.estimator_type != px4.MAV_ESTIMATOR_TYPE_VISION and m.estimator_type != 3:
                return
            pos = np.array([m.x, m.y, m.z])
        else:
            pos = np.array([m.x, m.y, m.z])
        if not np.all(np.isfinite(pos)):
            return
        self.vision_count += 1
        self.vision_last_t = t
        fused = self.vision_fusion()
        reset = (self._vision_reset[0] or fused[0], self._vision_reset[1] or fused[1])
        if reset != self._vision_reset:   # fusion starts on an axis: EKF2 resets that axis onto the vision frame
            self._vision_reset = reset
            self._update_frame()
        self.vision_errors_m.append(float(np.linalg.norm(frames.ned_to_enu(pos) - self.plant.x[0:3])))
        off = self.timesync.offset_ns
        if off is not None:
            t_capture_vehicle = (m.time_usec * 1000 + off) * 1e-9   # companion time → vehicle time since boot (PX4's mapping)
            self.vision_latency_s.append(t - self.t_boot - t_capture_vehicle)


def _msg_name(msg_id: int) -> str | None:
    cls = mavlink.mavlink_map.get(msg_id)
    return cls.msgname if cls is not None else None


def _euler_ned_frd(q) -> tuple[float, float, float]:
    """(roll, pitch, yaw) rad of a scalar-first quaternion body FRD → NED (ZYX Euler angles, as ATTITUDE)."""
    w, x, y, z = (float(v) for v in q)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def _rotate_inv(q, v):
    """Rᵀ(q) v for a scalar-first quaternion."""
    from flightsamp.dynamics.quadrotor import matTvec, rotation_matrix

    return np.array(matTvec(rotation_matrix(tuple(q)), tuple(v)))
