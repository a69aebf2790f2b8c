"""The SIL vehicle's configuration (:class:`VehicleConfig`) and PX4's defaults it starts from: the onboard link's
stream rates, the parameters (:mod:`flightsamp.sim.sitl.params`), the PX4-like local origin and EKF2 height error."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from flightsamp.sim.sitl import params as px4_params

#: Default stream rates, Hz: PX4 v1.15.4 SITL's onboard link, measured (shared/FIELD_NOTES.md; GPS_RAW_INT and
#: GLOBAL_POSITION_INT left out: the SIL vehicle has no GPS).
DEFAULT_STREAMS = {
    "HEARTBEAT": 1.0, "ATTITUDE": 100.0, "ATTITUDE_QUATERNION": 50.0, "HIGHRES_IMU": 50.0, "LOCAL_POSITION_NED": 30.0,
    "ODOMETRY": 30.0, "TIMESYNC": 10.0, "POSITION_TARGET_LOCAL_NED": 10.0, "ATTITUDE_TARGET": 10.0,
    "EXTENDED_SYS_STATE": 5.0, "SYS_STATUS": 5.0,
}
#: Messages streamed only when asked for (SET_MESSAGE_INTERVAL).
ON_REQUEST_STREAMS = ("ESTIMATOR_STATUS", "HOME_POSITION")
#: Parameters: name → (value, MAV_PARAM_TYPE: 9 REAL32, 6 INT32); metadata and sources in :mod:`flightsamp.sim.sitl.params`.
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
    log_dir : folder of ``.ulg`` files served over MAVLink's log protocol (:mod:`flightsamp.sim.sitl.logserver`; None: none).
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
