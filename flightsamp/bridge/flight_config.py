"""What a flight of the bridge is configured with and what it returns: :class:`FlyConfig` (options, SI units),
:class:`FlightStatus` and :class:`FlightResult`, and the setpoint and state-stream rates the options default to.

:class:`~flightsamp.bridge.fly.Bridge` (:func:`~flightsamp.bridge.fly.fly`) flies a plan with these; the lockstep SIL
flights (:mod:`flightsamp.sim.sitl.lockstep`) and the replays build the same objects.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

from flightsamp.bridge.monitors import MonitorConfig
from flightsamp.bridge.preflight import GateConfig

#: Setpoint rate of position mode, Hz. PX4 needs the offboard stream above 2 Hz (PX4 offboard docs; FIELD_NOTES
#: "PX4 offboard over MAVLink", :attr:`~flightsamp.bridge.preflight.GateConfig.setpoint_rate_hz`) and evaluates it in
#: its position controller, which runs at the estimator's rate; 100 Hz is above PX4's own LOCAL_POSITION_NED rate on the
#: onboard link (30 Hz, FIELD_NOTES "PX4 v1.15.4 SITL, measured"), so the reference moves on in steps of ≤ 10 ms.
POSITION_RATE_HZ = 100.0
#: Setpoint rate of attitude mode, Hz: the bridge closes the Lee outer loop itself and sends SET_ATTITUDE_TARGET at the
#: rate PX4's multicopter attitude controller runs at (≈ 250 Hz, as :mod:`flightsamp.sim.sitl.px4_control` reproduces).
ATTITUDE_RATE_HZ = 250.0
#: Position mode's state stream (LOCAL_POSITION_NED and ATTITUDE_QUATERNION) asked for, Hz: the setpoint rate.
TELEMETRY_RATE_HZ = POSITION_RATE_HZ


class FlightStatus(enum.Enum):
    COMPLETED = "plan flown"
    FAULT = "a monitor stopped the flight; safe action sent"
    HANDSHAKE_FAILED = "no PX4 autopilot answered as expected"
    PREFLIGHT_FAILED = "preflight checks failed"
    INTERRUPTED = "interrupted (hold, then land)"


@dataclass(frozen=True)
class SessionConfig:
    """Options a flight (:class:`FlyConfig`) and a replay (:class:`~flightsamp.bridge.replay.ReplayConfig`) share
    (SI units): the handshake's and each command's timeouts and retries
    (:class:`~flightsamp.bridge.session.FlightSession`), the OFFBOARD request (``stream_before_offboard_s``,
    ``offboard_attempts``), the landing's timeout, the state stream's rate and the monitors."""

    stream_before_offboard_s: float = 1.0
    offboard_attempts: int = 3
    handshake_timeout_s: float = 5.0
    command_timeout_s: float = 0.5
    command_retries: int = 5
    land_timeout_s: float = 15.0
    telemetry_rate_hz: float = TELEMETRY_RATE_HZ
    monitors: MonitorConfig = field(default_factory=MonitorConfig)

    def __post_init__(self):
        if self.offboard_attempts < 1:
            raise ValueError(f"offboard_attempts must be at least 1, got {self.offboard_attempts}")


@dataclass(frozen=True)
class FlyConfig(SessionConfig):
    """Options of a flight (SI units). ``rate_hz`` None: :data:`POSITION_RATE_HZ` (100 Hz) in position mode,
    :data:`ATTITUDE_RATE_HZ` (250 Hz) in attitude mode. ``telemetry_rate_hz``: position mode's state stream.

    ``offboard_attempts``: OFFBOARD requests before giving up; after a refusal the first setpoint is streamed for
    another ``stream_before_offboard_s`` and the switch asked again (the vehicle is still disarmed on the ground: PX4
    refuses until its offboard-signal check has seen the stream long enough, which a slow link or a loaded companion
    computer can delay past the first request).

    ``rt_priority`` > 0: run the flight (the streaming loop and the mocap thread, which inherits it) under
    SCHED_FIFO at that priority, as PX4 runs its own tasks; needs CAP_SYS_NICE (refused: a warning event, normal
    scheduling). On a machine shared with other work this is what keeps the setpoint period within 1 ms
    (``tools/bench/bridge.py``). ``gil_switch_s``: the interpreter's thread switch interval during the flight
    (``sys.setswitchinterval``, restored after), the longest a deadline waits for the GIL.

    ``max_tilt_rad``: attitude mode's thrust-vector tilt limit (PX4's MPC_TILTMAX_AIR default, 45°), below the
    setpoint validator's 50° (:class:`~flightsamp.bridge.setpoints.SetpointLimits`), which stays the last line.

    ``vehicle_at``: where the vehicle stands in the arena, (x, y, z[, yaw]) ENU m and rad (``fly --vehicle-at``):
    the arena is aligned with the vehicle's local frame so that its position estimate at the handshake is that point,
    the arena rotated by yaw about z against the local frame's ENU axes
    (:meth:`~flightsamp.bridge.arena.ArenaAlignment.from_vehicle_at`). None: the local frame is the arena (the mocap
    frame when a mocap source is forwarded as vision and fused by EKF2). ``vision_settle_s``: with a mocap source,
    how long the vision stream runs before the pose the alignment and preflight use is read (EKF2 resets its local
    frame onto the vision frame when it starts fusing it).
    ``px4_params``: (NAME, value) pairs set over MAVLink before arming (``fly --px4-param``), each checked to have taken;
    ``gate``: the preflight gate's thresholds (:mod:`flightsamp.bridge.preflight`).
    """

    mode: str = "position"
    rate_hz: float | None = None
    max_start_offset_m: float = 0.5
    takeoff: bool = True
    hold_after_s: float = 1.0
    end_action: str = "land"
    use_yaw_rate: bool = True
    rt_priority: int = 0
    gil_switch_s: float = 0.0005
    max_tilt_rad: float = math.radians(45.0)
    vehicle_at: tuple | None = None
    vision_settle_s: float = 0.2
    px4_params: tuple = ()
    gate: GateConfig = field(default_factory=GateConfig)

    def __post_init__(self):
        super().__post_init__()
        if self.vehicle_at is not None:
            v = tuple(float(c) for c in self.vehicle_at)
            if len(v) not in (3, 4) or not all(math.isfinite(c) for c in v):
                raise ValueError(f"vehicle_at must be x,y,z[,yaw] (finite; m, rad), got {self.vehicle_at!r}")
            object.__setattr__(self, "vehicle_at", v if len(v) == 4 else (*v, 0.0))
        if self.mode not in ("position", "attitude"):
            raise ValueError(f"mode must be 'position' or 'attitude', got {self.mode!r}")
        if self.end_action not in ("land", "hold"):
            raise ValueError(f"end_action must be 'land' or 'hold', got {self.end_action!r}")

    @property
    def period_s(self) -> float:
        return 1.0 / (self.rate_hz or (POSITION_RATE_HZ if self.mode == "position" else ATTITUDE_RATE_HZ))


@dataclass
class FlightResult:
    """What happened. ``flown_t``/``flown_pos``: plan time (s) and ENU position (m) of every telemetry sample during the
    plan; ``send_times_s``: bridge-clock time of every setpoint sent; ``fault_t``: bridge-clock time the fault was
    detected; ``plan_start_s``: bridge-clock time at plan time 0; ``safe_action_ack``: the vehicle's COMMAND_ACK result
    of the safe action's mode switch (None: none arrived); ``ticks_skipped``: streaming deadlines missed and skipped
    (overruns); ``telemetry_rejected``: telemetry messages ignored as absurd (non-finite, wrong frame);
    ``tilt_limited``: attitude setpoints whose thrust vector was tilt-limited; ``state_delay_max_s``: the latest a state
    sample arrived during the plan (beyond the fastest one, :class:`~flightsamp.bridge.clock.StampMap`), s;
    ``fault_monitor``: the monitor that stopped the flight ("link", "mocap", "tracking", "vehicle"); ``vehicle_answer_max_s``:
    the longest one of the vehicle monitor's HEARTBEAT requests waited for its COMMAND_ACK while flying, s;
    ``takeoff_worst_m``: the largest deviation on the take-off leg as its monitor judges it (horizontal error, or height
    outside the climb), m."""

    status: FlightStatus
    message: str = ""
    fault: str | None = None
    fault_t: float | None = None
    plan_start_s: float | None = None
    send_times_s: list = field(default_factory=list)
    flown_t: list = field(default_factory=list)
    flown_pos: list = field(default_factory=list)
    setpoints_sent: int = 0
    setpoints_invalid: int = 0
    vision_sent: int = 0
    worst_tube_ratio: float = 0.0
    safe_action_ack: int | None = None
    telemetry_rejected: int = 0
    ticks_skipped: int = 0
    tilt_limited: int = 0
    state_delay_max_s: float = 0.0
    fault_monitor: str | None = None
    vehicle_answer_max_s: float = 0.0
    takeoff_worst_m: float = 0.0
    events: list = field(default_factory=list)
    link_stats: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status is FlightStatus.COMPLETED
