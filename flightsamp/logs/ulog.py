"""Import a PX4 flight log (ULog, ``.ulg``) into the flightsamp MCAP layout (``flightsamp import-ulog``).

The ULog is read with pyulog (PX4's own parser). PX4 logs uORB topics in its local frame, world NED and body FRD; every
vector and attitude is converted here to world ENU and body FLU (:mod:`flightsamp.bridge.frames`), so that the log reads
as our fly logs do and ``review``, ``conformance`` and ``calibrate`` take it. The log's world frame is PX4's
local frame (its origin where EKF2 put it) seen as ENU.

=====================================  ===============================  ==========================================
ULog topic (instance 0)                MCAP topic                       what
=====================================  ===============================  ==========================================
``trajectory_setpoint``                ``/setpoint``                    the setpoint the position controller was
                                                                        given (offboard: what the bridge sent);
                                                                        NaN (uncontrolled) → null
``vehicle_local_position_setpoint``    ``/desired``                     the position controller's reference
``vehicle_attitude_setpoint``          ``/px4/attitude_setpoint``       q_d (body FLU → world ENU), thrust_body
                                                                        (FLU, normalised), yaw_d (ENU)
``vehicle_local_position`` +           ``/state`` (+ ``/state/pose``,   estimate: pos, vel (world), quat, omega
``vehicle_attitude`` +                 ``/tf``)                         (body) at the local position's times
``vehicle_angular_velocity``
(else ``vehicle_odometry``)
``vehicle_visual_odometry``            ``/vision``                      the external pose EKF2 was given
``vehicle_local_position_groundtruth`` ``/mocap/pose``                  the simulator's truth, moved into the local
+ ``vehicle_attitude_groundtruth``                                      frame (``truth_offset_m``); without truth,
                                                                        ``/mocap/pose`` is the visual odometry
``actuator_motors``                    ``/motors``                      ``cmd_norm``: PX4's normalised motor
(``actuator_outputs``)                                                  commands 0..1 (``outputs``: raw outputs);
                                                                        ``u`` null (rotor speeds are not logged)
``battery_status``                     ``/motors`` ``battery_v``        V, held at the motor samples
``vehicle_status``                     ``/events``                      nav_state and arming changes
logged text messages, dropouts         ``/events``                      PX4's console messages with their level
=====================================  ===============================  ==========================================

Times: ULog timestamps are µs since the autopilot booted. With a GPS UTC time in the log (``vehicle_gps_position``
``time_utc_usec``) log times are Unix ns (``clock = unix``), otherwise boot time (``clock = px4_boot``). With a plan
(``--plan``) the log's time origin ``t0_ns`` is the plan's start, found where the logged ``trajectory_setpoint``
positions follow the plan's desired positions best (:func:`align_plan`) or given (``plan_start_s``, s of boot time).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flightsamp.bridge.frames import frd_to_flu, ned_to_enu, quat_ned_frd_to_enu_flu, yaw_ned_to_enu, yaw_rate_ned_to_enu

#: PX4 ``vehicle_status.nav_state`` values (PX4 v1.15 ``msg/VehicleStatus.msg``, NAVIGATION_STATE_*).
NAV_STATES = {0: "MANUAL", 1: "ALTCTL", 2: "POSCTL", 3: "AUTO_MISSION", 4: "AUTO_LOITER", 5: "AUTO_RTL", 6: "POSITION_SLOW",
              10: "ACRO", 12: "DESCEND", 13: "TERMINATION", 14: "OFFBOARD", 15: "STAB", 17: "AUTO_TAKEOFF", 18: "AUTO_LAND",
              19: "AUTO_FOLLOW_TARGET", 20: "AUTO_PRECLAND", 21: "ORBIT", 22: "AUTO_VTOL_TAKEOFF"}
#: PX4 ``vehicle_status.arming_state`` values (v1.15: ARMING_STATE_DISARMED 1, ARMING_STATE_ARMED 2).
ARMING_STATES = {1: "DISARMED", 2: "ARMED"}
ARMED = 2
#: pyulog's log levels (syslog names) → ``foxglove.Log`` levels.
LOG_LEVELS = {"EMERGENCY": "FATAL", "ALERT": "FATAL", "CRITICAL": "FATAL", "ERROR": "ERROR", "WARNING": "WARNING",
              "NOTICE": "INFO", "INFO": "INFO", "DEBUG": "DEBUG"}
#: ``vehicle_odometry`` / ``vehicle_visual_odometry`` frames (PX4 ``msg/VehicleOdometry.msg``).
POSE_FRAME_NED, POSE_FRAME_FRD = 1, 2
VELOCITY_FRAME_BODY_FRD = 3
#: Largest RMS distance (m) between the logged ``trajectory_setpoint`` positions and the plan's desired positions at
#: the best start time for the plan to count as flown: a flight of the bridge logs its own setpoints (float32), far
#: below this; a flight of another plan, or in another frame, is refused with the distance found.
PLAN_ALIGN_TOLERANCE_M = 0.3
#: Grid step of the plan start search, s (PX4 logs trajectory_setpoint at up to 50 Hz).
PLAN_ALIGN_STEP_S = 0.01

ATTITUDE_SETPOINT_TOPIC = "/px4/attitude_setpoint"
ATTITUDE_SETPOINT_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema", "title": "flightsamp.Px4AttitudeSetpoint", "type": "object",
    "properties": {
        "quat_d": {"type": "array", "items": {"type": ["number", "null"]}, "description": "scalar-first, body FLU -> world ENU"},
        "thrust_body": {"type": "array", "items": {"type": ["number", "null"]}, "description": "normalised -1..1, body FLU"},
        "yaw_d": {"type": ["number", "null"], "description": "rad, about world z up from x (ENU)"},
    },
    "required": ["quat_d", "thrust_body"],
}


class UlogError(ValueError):
    """A ULog that cannot be imported (unreadable, nothing to import, a plan it does not follow); one line."""


@dataclass(frozen=True)
class UlogImport:
    """What :func:`import_ulog` wrote.

    ``messages``: {MCAP topic: count}; ``ulog_topics``: {ULog topic used: samples}; ``missing``: the ULog topics of the
    table that the log lacks; ``measured_source``: the ULog topic behind ``/mocap/pose`` (None: none);
    ``truth_offset_m``: ENU offset added to the ground truth (estimate − truth at arming), m; ``plan_start_s``: boot
    time of the plan's first sample, s, and ``plan_alignment_rms_m`` the setpoints' RMS distance to the plan there.
    """

    output: str
    flight: str
    clock: str
    duration_s: float
    messages: dict = field(default_factory=dict)
    ulog_topics: dict = field(default_factory=dict)
    missing: tuple = ()
    measured_source: str | None = None
    truth_offset_m: tuple | None = None
    plan_start_s: float | None = None
    plan_alignment_rms_m: float | None = None
    dropouts: int = 0


@dataclass(frozen=True)
class PlanAlignment:
    """Where a plan sits in a ULog: ``start_s`` (boot time of its first sample, s), ``rms_m`` (RMS distance of the
    logged setpoints to its desired positions there, m)."""

    start_s: float
    rms_m: float


# ------------------------------------------------------------------------------------------------ reading
def load_ulog(path):
    """The parsed ULog (``pyulog.ULog``); :class:`UlogError` with one line when the file is not a readable ULog."""
    try:
        from pyulog import ULog
    except ImportError:   # pragma: no cover - a dependency
        raise UlogError("reading ULog files needs pyulog (pip install pyulog)") from None
    p = Path(path)
    try:
        with open(p, "rb") as f:
            magic = f.read(7)
    except OSError as e:
        raise UlogError(f"{path}: {e.strerror or e}") from None
    if magic != b"ULog\x01\x12\x35":
        raise UlogError(f"{path}: not a ULog file (no ULog header)")
    try:
        return ULog(str(p))
    except Exception as e:   # pyulog raises plain exceptions (struct errors, IndexError...) on damaged files
        raise UlogError(f"{path}: unreadable ULog: {type(e).__name__}: {' '.join(str(e).split())}") from None


def _ds(ulog, name: str) -> dict | None:
    """The field arrays of ULog topic ``name``, instance 0, sorted by time; None when absent or empty."""
    for d in ulog.data_list:
        if d.name == name and d.multi_id == 0 and len(d.data.get("timestamp", ())):
            order = np.argsort(d.data["timestamp"], kind="stable")
            return {k: np.asarray(v)[order] for k, v in d.data.items()}
    return None


def _cols(d: dict, keys) -> np.ndarray:
    """(n, len(keys)) float array of fields ``keys`` (a missing field is NaN)."""
    n = len(d["timestamp"])
    return np.stack([np.asarray(d[k], dtype=float) if k in d else np.full(n, np.nan) for k in keys], axis=-1)


def _field(d: dict, key: str) -> np.ndarray:
    """Field ``key`` as floats (NaN when this PX4 version's message lacks it)."""
    return np.asarray(d[key], dtype=float) if key in d else np.full(len(d["timestamp"]), np.nan)


def _vec(d: dict, prefix: str, n: int = 3) -> np.ndarray:
    return _cols(d, [f"{prefix}[{i}]" for i in range(n)])


def _quat_enu(q_ned_frd: np.ndarray) -> np.ndarray:
    """(n, 4) PX4 attitudes (body FRD → world NED, scalar-first) as body FLU → world ENU; a zero or non-finite
    quaternion stays NaN."""
    q = np.asarray(q_ned_frd, dtype=float)
    ok = np.isfinite(q).all(axis=1) & (np.linalg.norm(np.where(np.isfinite(q), q, 0.0), axis=1) > 1e-6)
    out = np.full(q.shape, np.nan)
    if ok.any():
        out[ok] = quat_ned_frd_to_enu_flu(q[ok])
    return out


def _hold(t_src: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``values`` sampled at ``t`` by their latest sample at or before each time (NaN before the first)."""
    idx = np.searchsorted(t_src, t, side="right") - 1
    out = np.asarray(values, dtype=float)[np.clip(idx, 0, None)].copy()
    out[idx < 0] = np.nan
    return out


def _rotate(q_wxyz: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vectors ``v`` (n, 3) rotated by unit quaternions (n, 4)."""
    w, u = q_wxyz[:, :1], q_wxyz[:, 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def _timebase(ulog) -> tuple[str, int]:
    """(clock, ns to add to boot-time ns): Unix time from the GPS's UTC time when the log has one, else boot time."""
    for name in ("vehicle_gps_position", "sensor_gps"):
        d = _ds(ulog, name)
        if d is not None and "time_utc_usec" in d:
            utc = np.asarray(d["time_utc_usec"], dtype=np.int64)
            ok = utc > 0
            if ok.any():
                diff = utc[ok] - np.asarray(d["timestamp"], dtype=np.int64)[ok]
                return "unix", int(np.median(diff)) * 1000
    return "px4_boot", 0


def align_plan(setpoint_t_s: np.ndarray, setpoint_pos: np.ndarray, desired, step_s: float = PLAN_ALIGN_STEP_S) -> PlanAlignment:
    """The start time of ``desired`` (a :class:`~flightsamp.trajectory.DesiredTrajectory`, world ENU) in a log whose
    setpoint positions are ``setpoint_pos`` (n, 3) ENU at ``setpoint_t_s`` (n,) s: the start on a ``step_s`` grid
    whose RMS distance between the setpoints (linearly interpolated) and the desired positions over the plan is
    smallest; the earliest such start on a tie (a plan that hovers matches all along its hover).

    Raises :class:`UlogError` when the setpoints span less time than the plan."""
    ok = np.isfinite(setpoint_pos).all(axis=1)
    t, p = np.asarray(setpoint_t_s, dtype=float)[ok], np.asarray(setpoint_pos, dtype=float)[ok]
    td = desired.time_s - desired.time_s[0]
    dur = float(td[-1])
    if len(t) < 2 or t[-1] - t[0] < dur:
        raise UlogError(f"the log's position setpoints span {0.0 if len(t) < 2 else t[-1] - t[0]:.2f} s, "
                        f"less than the plan's {dur:.2f} s")
    k = np.unique(np.linspace(0, len(td) - 1, min(len(td), 400)).round().astype(int))
    td, pd = td[k], desired.samples[k, 0:3]
    starts = np.arange(t[0], t[-1] - dur + 0.5 * step_s, step_s)
    best = (math.inf, float(starts[0]))
    for lo in range(0, len(starts), 512):   # bounded memory: 512 starts at a time
        s = starts[lo:lo + 512]
        tt = (s[:, None] + td[None, :]).ravel()
        d2 = sum((np.interp(tt, t, p[:, a]).reshape(len(s), -1) - pd[None, :, a]) ** 2 for a in range(3))
        rms = np.sqrt(d2.mean(axis=1))
        i = int(np.argmin(rms))
        if rms[i] < best[0] - 1e-9:
            best = (float(rms[i]), float(s[i]))
    return PlanAlignment(start_s=best[1], rms_m=best[0])


def _setpoint_rms(setpoint_t_s, setpoint_pos, desired, start_s: float) -> float:
    ok = np.isfinite(setpoint_pos).all(axis=1)
    t, p = setpoint_t_s[ok], setpoint_pos[ok]
    if len(t) < 2:
        return math.nan
    tt = start_s + desired.time_s - desired.time_s[0]
    d = np.stack([np.interp(tt, t, p[:, a]) for a in range(3)], axis=1) - desired.samples[:, 0:3]
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))


# ------------------------------------------------------------------------------------------------ import
def _boot_s(d) -> np.ndarray:
    """A ULog topic's sample times: boot time, s."""
    return np.asarray(d["timestamp"], dtype=np.int64) * 1e-6


def _log_ns(d, offset_ns: int) -> np.ndarray:
    """A ULog topic's sample times on the log's clock, ns (boot µs × 1000 + the time base's offset)."""
    return np.asarray(d["timestamp"], dtype=np.int64) * 1000 + offset_ns


def _setpoint_chunks(ds: dict, offset_ns: int):
    """(chunks of /setpoint, /desired and the attitude setpoint; trajectory_setpoint's boot times s and ENU positions m,
    or None and None) of the topics ``ds``."""
    from flightsamp.logs.mcap_writer import encode_json_columns

    chunks = []
    sp_t = sp_pos = None
    if (d := ds.get("trajectory_setpoint")) is not None:
        sp_pos = ned_to_enu(_vec(d, "position"))
        sp_t = _boot_s(d)
        cols = {"pos": sp_pos, "vel": ned_to_enu(_vec(d, "velocity")), "acc": ned_to_enu(_vec(d, "acceleration")),
                "yaw": yaw_ned_to_enu(_field(d, "yaw")), "yaw_rate": yaw_rate_ned_to_enu(_field(d, "yawspeed"))}
        chunks.append(("/setpoint", _log_ns(d, offset_ns), encode_json_columns(cols)))
    if (d := ds.get("vehicle_local_position_setpoint")) is not None:
        cols = {"pos": ned_to_enu(_cols(d, ("x", "y", "z"))), "vel": ned_to_enu(_cols(d, ("vx", "vy", "vz"))),
                "acc": ned_to_enu(_vec(d, "acceleration")), "yaw": yaw_ned_to_enu(_field(d, "yaw")),
                "yaw_rate": yaw_rate_ned_to_enu(_field(d, "yawspeed"))}
        chunks.append(("/desired", _log_ns(d, offset_ns), encode_json_columns(cols)))
    if (d := ds.get("vehicle_attitude_setpoint")) is not None:
        thrust = frd_to_flu(_vec(d, "thrust_body"))
        cols = {"quat_d": _quat_enu(_vec(d, "q_d", 4)), "thrust_body": thrust,
                "yaw_d": yaw_ned_to_enu(_field(d, "yaw_body"))}
        chunks.append((ATTITUDE_SETPOINT_TOPIC, _log_ns(d, offset_ns), encode_json_columns(cols)))
    return chunks, sp_t, sp_pos


def _state_estimate(ds: dict, offset_ns: int):
    """The state estimate (boot times s, pos ENU m, vel ENU m/s, quat FLU → ENU, ω FLU rad/s, log times ns), from
    vehicle_local_position + vehicle_attitude (+ vehicle_angular_velocity), else vehicle_odometry; None: neither."""
    if (d := ds.get("vehicle_local_position")) is not None and (a := ds.get("vehicle_attitude")) is not None:
        t = _boot_s(d)
        quat = _hold(_boot_s(a), _quat_enu(_vec(a, "q", 4)), t)
        omega = np.full((len(t), 3), np.nan)
        if (w := ds.get("vehicle_angular_velocity")) is not None:
            omega = _hold(_boot_s(w), frd_to_flu(_vec(w, "xyz")), t)
        keep = np.isfinite(quat).all(axis=1)   # rows before the first attitude have no pose
        pos, vel = ned_to_enu(_cols(d, ("x", "y", "z"))), ned_to_enu(_cols(d, ("vx", "vy", "vz")))
        return (t[keep], pos[keep], vel[keep], quat[keep], omega[keep], _log_ns(d, offset_ns)[keep])
    if (d := ds.get("vehicle_odometry")) is not None:
        q_frd = _vec(d, "q", 4)
        quat = _quat_enu(q_frd)
        vel_ned = _vec(d, "velocity")
        if "velocity_frame" in d:
            body = np.asarray(d["velocity_frame"]) == VELOCITY_FRAME_BODY_FRD
            if body.any():
                vel_ned[body] = _rotate(q_frd[body] / np.linalg.norm(q_frd[body], axis=1, keepdims=True), vel_ned[body])
        keep = np.isfinite(quat).all(axis=1)
        return (_boot_s(d)[keep], ned_to_enu(_vec(d, "position"))[keep], ned_to_enu(vel_ned)[keep], quat[keep],
                frd_to_flu(_vec(d, "angular_velocity"))[keep], _log_ns(d, offset_ns)[keep])
    return None


def _state_chunks(state) -> list:
    """/state, /state/pose and /tf of a state estimate (:func:`_state_estimate`; none without samples)."""
    from flightsamp.logs.mcap_writer import encode_json_columns, pose_message, transform_message

    if state is None or not len(state[0]):
        return []
    _, pos, vel, quat, omega, tn = state
    P, Q, T = pos.tolist(), quat.tolist(), tn.tolist()
    return [("/state", tn, encode_json_columns({"pos": pos, "vel": vel, "quat": quat, "omega": omega})),
            ("/state/pose", tn, [pose_message(ti, p, q).SerializeToString() for ti, p, q in zip(T, P, Q)]),
            ("/tf", tn, [transform_message(ti, p, q).SerializeToString() for ti, p, q in zip(T, P, Q)])]


def _measured_pose_chunks(ds: dict, state, offset_ns: int):
    """(chunks of /vision and /mocap/pose, the ULog topic behind /mocap/pose or None, the truth offset m or None).

    /mocap/pose is the ground truth where the log has it, shifted by the truth offset (estimate − truth, ENU m, at
    arming, else at the truth's first sample) when there is a state estimate; else the external vision pose."""
    from flightsamp.logs.mcap_writer import encode_json, pose_message

    chunks = []
    measured, truth_offset = None, None
    vision = None
    if (d := ds.get("vehicle_visual_odometry")) is not None:
        vp, vq = ned_to_enu(_vec(d, "position")), _quat_enu(_vec(d, "q", 4))
        vision = (_log_ns(d, offset_ns), vp, vq)
        msgs = [encode_json({"pos": p, "quat": q, "message": "vehicle_visual_odometry"}) for p, q in zip(vp.tolist(), vq.tolist())]
        chunks.append(("/vision", vision[0], msgs))
    status = ds.get("vehicle_status")
    if (g := ds.get("vehicle_local_position_groundtruth")) is not None and (ga := ds.get("vehicle_attitude_groundtruth")) is not None:
        tg = _boot_s(g)
        gp = ned_to_enu(_cols(g, ("x", "y", "z")))
        gq = _hold(_boot_s(ga), _quat_enu(_vec(ga, "q", 4)), tg)
        ok = np.isfinite(gq).all(axis=1) & np.isfinite(gp).all(axis=1)
        if ok.any():
            tg, gp, gq, tn = tg[ok], gp[ok], gq[ok], _log_ns(g, offset_ns)[ok]
            if state is not None and len(state[0]):
                t_ref = tg[0]   # the moment the truth is referred to the estimate: arming, else the truth's first sample
                if status is not None:
                    armed = np.flatnonzero(np.asarray(status["arming_state"]) == ARMED)
                    if len(armed):
                        t_ref = max(float(_boot_s(status)[armed[0]]), float(tg[0]))
                est = np.array([np.interp(t_ref, state[0], state[1][:, i]) for i in range(3)])
                tru = np.array([np.interp(t_ref, tg, gp[:, i]) for i in range(3)])
                truth_offset = tuple(float(v) for v in est - tru)
                gp = gp + np.asarray(truth_offset)
            chunks.append(("/mocap/pose", tn, [pose_message(ti, p, q).SerializeToString() for ti, p, q in
                                               zip(tn.tolist(), gp.tolist(), gq.tolist())]))
            measured = "vehicle_local_position_groundtruth"
    if measured is None and vision is not None:
        tn, vp, vq = vision
        chunks.append(("/mocap/pose", tn, [pose_message(ti, p, q).SerializeToString() for ti, p, q in zip(tn.tolist(), vp.tolist(), vq.tolist())]))
        measured = "vehicle_visual_odometry"
    return chunks, measured, truth_offset


def _motor_chunks(ds: dict, offset_ns: int) -> list:
    """/motors from actuator_motors (normalised commands), else actuator_outputs, with the battery voltage (V) held."""
    from flightsamp.logs.mcap_writer import encode_json_columns

    motors = ds.get("actuator_motors")
    outputs = ds.get("actuator_outputs")
    base = motors if motors is not None else outputs
    if base is None:
        return []
    tb = _boot_s(base)
    n = len(tb)
    cols = {"u": np.full((n, 4), np.nan)}
    if motors is not None:
        cols["cmd_norm"] = _vec(motors, "control", 4)
    else:
        cols["outputs"] = _vec(outputs, "output", 4)
    if (b := ds.get("battery_status")) is not None and "voltage_v" in b:
        cols["battery_v"] = _hold(_boot_s(b), _field(b, "voltage_v"), tb)
    return [("/motors", _log_ns(base, offset_ns), encode_json_columns(cols))]


def _event_chunks(ulog, status, offset_ns: int, dropouts: list) -> list:
    """/events: PX4's mode and arming changes (vehicle_status), its logged messages and the logger's dropouts, in time
    order (none: no chunk)."""
    from flightsamp.logs.mcap_writer import log_message

    events: list[tuple[int, str, str, str]] = []   # (t ns, level, text, name)
    if status is not None:
        prev_nav = prev_arm = None
        for tu, nav, arm in zip(np.asarray(status["timestamp"], dtype=np.int64).tolist(), np.asarray(status["nav_state"]).tolist(),
                                np.asarray(status["arming_state"]).tolist()):
            t_ev = tu * 1000 + offset_ns
            if nav != prev_nav:
                events.append((t_ev, "INFO", f"PX4 mode {NAV_STATES.get(nav, 'unknown')} (nav_state {nav})", "px4.vehicle_status"))
            if arm != prev_arm:
                events.append((t_ev, "INFO", f"PX4 {ARMING_STATES.get(arm, 'arming_state ' + str(arm))}", "px4.vehicle_status"))
            prev_nav, prev_arm = nav, arm
    for m in ulog.logged_messages:
        text = " ".join(str(m.message).replace("\x1b[0m", "").split())
        for esc in ("\x1b[32m", "\x1b[33m", "\x1b[31m", "\x1b[1m"):
            text = text.replace(esc, "")
        events.append((int(m.timestamp) * 1000 + offset_ns, LOG_LEVELS.get(m.log_level_str(), "INFO"), text, "px4.log"))
    for dr in dropouts:
        events.append((int(dr.timestamp) * 1000 + offset_ns, "WARNING", f"ULog dropout: {dr.duration} ms of data lost by the logger",
                       "px4.logger"))
    if not events:
        return []
    events.sort(key=lambda e: e[0])
    return [("/events", np.array([e[0] for e in events], dtype=np.int64),
             [log_message(txt, lvl, name=nm, t_ns=tn).SerializeToString() for tn, lvl, txt, nm in events])]


def _px4_metadata(ulog, path, used: dict, missing: tuple, measured, dropouts: list, truth_offset) -> dict:
    """The log's metadata of a ULog import: source, frames, topics used and missing, PX4's version and parameters."""
    meta = {"source_format": "ulog", "ulog": str(path), "frames": "PX4 local NED / body FRD -> world ENU / body FLU "
            "(world = PX4's local frame)", "ulog_topics": used, "ulog_missing": list(missing),
            "measured_source": measured or "", "dropouts": str(len(dropouts))}
    info = ulog.msg_info_dict
    for k in ("ver_sw", "ver_sw_release", "ver_hw", "sys_name", "sys_uuid"):
        if k in info:
            meta[f"px4_{k}"] = str(info[k])
    rel = info.get("ver_sw_release")
    if isinstance(rel, int) and rel > 0:   # 0xMMmmpp tt: major, minor, patch, release type
        meta["px4_version"] = f"v{(rel >> 24) & 0xFF}.{(rel >> 16) & 0xFF}.{(rel >> 8) & 0xFF}"
    meta["parameters"] = {k: (v if math.isfinite(float(v)) else None) for k, v in sorted(ulog.initial_parameters.items())}
    if truth_offset is not None:
        meta["truth_offset_m"] = list(truth_offset)
    return meta


def _place_plan(path, plan_path, plan_start_s, sp_t, sp_pos, chunks: list, meta: dict, offset_ns: int):
    """Load the plan ``plan_path``, place it on the logged setpoints (given ``plan_start_s``, else
    :func:`align_plan`), append its /plan chunk to ``chunks`` and its fields to ``meta``: (the alignment, the log's
    t0, ns). Raises :class:`UlogError`."""
    from flightsamp.logs.flight import plan_hash, plan_message
    from flightsamp.logs.mcap_writer import encode_json
    from flightsamp.planning.plan_file import PlanFileError, load_plan

    try:
        plan = load_plan(plan_path)
    except PlanFileError as e:
        raise UlogError(str(e).splitlines()[0]) from None
    if sp_t is None:
        raise UlogError(f"{path}: the log has no trajectory_setpoint to place the plan on")
    if plan_start_s is None:
        alignment = align_plan(sp_t, sp_pos, plan.desired)
        if not alignment.rms_m <= PLAN_ALIGN_TOLERANCE_M:
            raise UlogError(f"{path}: the logged setpoints do not follow the plan {plan_path} (RMS distance {alignment.rms_m:.2f} m "
                            f"at best, start {alignment.start_s:.2f} s; tolerance {PLAN_ALIGN_TOLERANCE_M} m): another plan, "
                            "or another frame; give --plan-start S to place it anyway")
    else:
        alignment = PlanAlignment(start_s=float(plan_start_s), rms_m=_setpoint_rms(sp_t, sp_pos, plan.desired, float(plan_start_s)))
    t0_ns = int(round((alignment.start_s - float(plan.desired.time_s[0])) * 1e9)) + offset_ns
    pm = plan_message(plan.desired, {"q_n": plan.q_n, "r_q": plan.r_q, "u_n": plan.u_n, "r_u": plan.r_u, "u_min": plan.u_min,
                                     "u_max": plan.u_max, "gains": {n: list(getattr(plan.gains, n)) for n in plan.gains.NAMES},
                                     "mission_path": plan.mission_path or None})
    chunks.append(("/plan", np.array([min(c[1][0] for c in chunks)], dtype=np.int64), [encode_json(pm)]))
    meta.update({"plan_hash": plan.content_hash or plan_hash(pm), "plan_file": str(plan_path),
                 "plan_start_s": repr(alignment.start_s), "plan_alignment_rms_m": repr(alignment.rms_m),
                 "plan_start": "given" if plan_start_s is not None else "aligned"})
    if plan.mission_path and Path(plan.mission_path).is_file():
        meta["mission"] = plan.mission_path
    return alignment, t0_ns


#: The ULog topics :func:`import_ulog` reads (``ulog_topics``/``ulog_missing`` of the summary).
IMPORTED_TOPICS = ("trajectory_setpoint", "vehicle_local_position_setpoint", "vehicle_attitude_setpoint", "vehicle_local_position",
                   "vehicle_attitude", "vehicle_angular_velocity", "vehicle_odometry", "vehicle_visual_odometry",
                   "vehicle_local_position_groundtruth", "vehicle_attitude_groundtruth", "actuator_motors", "actuator_outputs",
                   "battery_status", "vehicle_status")


def import_ulog(path, out_path, *, plan_path=None, plan_start_s: float | None = None, name: str | None = None) -> UlogImport:
    """``flightsamp import-ulog``: write the ULog ``path`` as an MCAP log of the layout at ``out_path`` (see the module
    docstring for what goes where). ``plan_path``: a plan file whose ``/plan`` is written and whose start sets the time
    origin (``plan_start_s``: its first sample's boot time, s; default :func:`align_plan`). Raises :class:`UlogError`."""
    from flightsamp.logs.mcap_writer import LogWriter, write_time_merged

    ulog = load_ulog(path)
    clock, offset_ns = _timebase(ulog)
    used: dict[str, int] = {}
    ds = {}
    for n in IMPORTED_TOPICS:
        d = _ds(ulog, n)
        if d is not None:
            ds[n] = d
            used[n] = len(d["timestamp"])
    missing = tuple(n for n in IMPORTED_TOPICS if n not in ds)

    chunks: list[tuple[str, np.ndarray, list[bytes]]] = []   # (topic, log times ns, encoded messages)
    sp_chunks, sp_t, sp_pos = _setpoint_chunks(ds, offset_ns)
    chunks += sp_chunks
    state = _state_estimate(ds, offset_ns)
    chunks += _state_chunks(state)
    pose_chunks, measured, truth_offset = _measured_pose_chunks(ds, state, offset_ns)
    chunks += pose_chunks
    chunks += _motor_chunks(ds, offset_ns)
    dropouts = list(getattr(ulog, "dropouts", []))
    chunks += _event_chunks(ulog, ds.get("vehicle_status"), offset_ns, dropouts)

    if not any(c[0] in ("/state", "/setpoint", "/mocap/pose") for c in chunks):
        raise UlogError(f"{path}: nothing to import: the log has none of trajectory_setpoint, vehicle_local_position with "
                        "vehicle_attitude, vehicle_odometry, vehicle_visual_odometry, ground truth")

    # plan and time origin
    meta = _px4_metadata(ulog, path, used, missing, measured, dropouts, truth_offset)
    t0_ns = int(ulog.start_timestamp) * 1000 + offset_ns
    alignment = None
    if plan_path is not None:
        alignment, t0_ns = _place_plan(path, plan_path, plan_start_s, sp_t, sp_pos, chunks, meta, offset_ns)

    flight = name or Path(path).stem
    meta["flight"] = flight
    with LogWriter(out_path, source="import-ulog", metadata=meta, t0_ns=t0_ns, clock=clock) as w:
        for topic, _, _ in chunks:
            if topic == ATTITUDE_SETPOINT_TOPIC:
                w.channel(topic, "flightsamp.Px4AttitudeSetpoint", ATTITUDE_SETPOINT_SCHEMA)
            else:
                w.channel(topic)
        counts = write_time_merged(w, chunks)
    span = (int(ulog.last_timestamp) - int(ulog.start_timestamp)) * 1e-6
    return UlogImport(output=str(out_path), flight=flight, clock=clock, duration_s=span, messages=counts, ulog_topics=used,
                      missing=missing, measured_source=measured, truth_offset_m=truth_offset,
                      plan_start_s=None if alignment is None else alignment.start_s,
                      plan_alignment_rms_m=None if alignment is None else alignment.rms_m, dropouts=len(dropouts))


def summary_json(res: UlogImport) -> str:
    """The import summary as JSON text (``import-ulog --json``)."""
    return json.dumps(res.__dict__, indent=2, default=list)
