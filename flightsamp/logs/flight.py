"""A flight as arrays (:class:`Flight`), written to and read from the MCAP layout.

Every stream is a :class:`Series`: times ``time_s`` (s, relative to the flight's origin ``epoch_ns``) and
named arrays with one row per time. Frames: world ENU, body FLU, quaternions scalar-first body → world.

>>> f = read_flight("FLIGHT.mcap")                         # doctest: +SKIP
>>> f.mocap.time_s, f.mocap["pos"], f.state.q, f.desired   # doctest: +SKIP

Streams (``None`` when the log has none):

======================  =========================================================================
``desired``             :class:`~flightsamp.trajectory.DesiredTrajectory` (QUADROTOR_DESIRED), t0_s relative
``reference``           the desired states as logged (irregular times): pos, vel, acc, yaw, yaw_rate
``mocap``               pos (n, 3) m, quat (n, 4)
``state``               pos, vel, quat, omega (body); ``.q`` gives (n, 13) in QUADROTOR_STATE
``controller``          e_pos, e_vel, e_rot, e_omega, force_body, torque_body (+ pos_d, vel_d, acc_d, rpy_d)
``motors``              u (n, 4) model input (thrust = k_f u), cmd_hz, meas_hz (NaN: no new value), battery_v
``imu``                 gyro (n, 3) rad/s, accel (n, 3) m/s² (body, specific force)
``setpoints``           pos, vel, acc, yaw, yaw_rate sent by the bridge
======================  =========================================================================
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flightsamp.control.rotations import QUAT_NORM_TOLERANCE
from flightsamp.layout import QUADROTOR_DESIRED, QUADROTOR_STATE
from flightsamp.trajectory import DesiredTrajectory

#: JSON topic → (Flight attribute, fields written to MCAP in schema order).
SERIES_TOPICS = {
    "/desired": ("reference", ("pos", "vel", "acc", "yaw", "yaw_rate")),
    "/setpoint": ("setpoints", ("pos", "vel", "acc", "yaw", "yaw_rate")),
    "/state": ("state", ("pos", "vel", "quat", "omega")),
    "/controller": ("controller", ("e_pos", "e_vel", "e_rot", "e_omega", "force_body", "torque_body", "pos_d", "vel_d", "acc_d", "rpy_d")),
    "/motors": ("motors", ("u", "cmd_hz", "meas_hz", "battery_v")),
    "/imu": ("imu", ("gyro", "accel")),
}


@dataclass(frozen=True)
class Series:
    """Time-stamped named arrays: ``time_s`` (n,) and ``fields[name]`` (n, …)."""

    time_s: np.ndarray
    fields: dict[str, np.ndarray]

    def __post_init__(self) -> None:
        t = np.asarray(self.time_s, dtype=float)
        object.__setattr__(self, "time_s", t)
        for k, v in self.fields.items():
            if len(v) != len(t):
                raise ValueError(f"series field {k!r} has {len(v)} rows for {len(t)} times")

    def __getitem__(self, name: str) -> np.ndarray:
        return self.fields[name]

    def __contains__(self, name: str) -> bool:
        return name in self.fields

    def __len__(self) -> int:
        return len(self.time_s)

    @property
    def q(self) -> np.ndarray:
        """(n, 13) states in QUADROTOR_STATE (for a ``state`` series)."""
        out = np.empty((len(self), QUADROTOR_STATE.size))
        for name in ("pos", "vel", "quat", "omega"):
            out[:, QUADROTOR_STATE[name]] = self.fields[name]
        return out

    def between(self, t0: float, t1: float) -> Series:
        """The rows with t0 ≤ t ≤ t1."""
        m = (self.time_s >= t0) & (self.time_s <= t1)
        return Series(self.time_s[m], {k: v[m] for k, v in self.fields.items()})


@dataclass(frozen=True)
class Flight:
    """One flight's streams (see the module docstring), plan and metadata.

    Attributes
    ----------
    name : str
    epoch_ns : int   time origin, ns (Unix epoch for real flights); every ``time_s`` counts from it.
    plan : dict or None   plan arrays ``q_n``, ``r_q``, ``u_n``, ``r_u`` (N, ·) on the desired grid, and
        ``gains``, ``uncertainty``, ``u_min``, ``u_max``, ``mission_path`` when known.
    events : list of (time_s, level, message)
    metadata : dict of str
    integrity : :class:`~flightsamp.logs.mcap_reader.LogIntegrity` of the MCAP log read (None: not read from one);
        ``integrity.partial`` says that part of the recording is missing, ``integrity.summary()`` what.
    """

    name: str
    epoch_ns: int
    desired: DesiredTrajectory | None = None
    reference: Series | None = None
    mocap: Series | None = None
    state: Series | None = None
    controller: Series | None = None
    motors: Series | None = None
    imu: Series | None = None
    setpoints: Series | None = None
    plan: dict | None = None
    events: list = field(default_factory=list)
    metadata: dict = field(default_factory=dict)
    integrity: object = None

    @property
    def time_span_s(self) -> tuple[float, float]:
        """(first, last) time over every stream, s."""
        ts = [s.time_s for s in (self.reference, self.mocap, self.state, self.controller, self.motors, self.imu, self.setpoints)
              if s is not None and len(s)]
        if self.desired is not None:
            ts.append(self.desired.time_s)
        if not ts:
            return (0.0, 0.0)
        return (min(float(t.min()) for t in ts), max(float(t.max()) for t in ts))


def valid_pose_mask(pos, quat_wxyz) -> np.ndarray:
    """(n,) bool: the rows of ``pos`` (n, 3) m and ``quat_wxyz`` (n, 4) that are poses: every value finite and the
    quaternion's norm within :data:`QUAT_NORM_TOLERANCE` of 1. A drop-out (zero quaternion) or a NaN row is not."""
    p = np.asarray(pos, dtype=float).reshape(-1, 3)
    q = np.asarray(quat_wxyz, dtype=float).reshape(-1, 4)
    finite = np.isfinite(p).all(axis=1) & np.isfinite(q).all(axis=1)
    with np.errstate(invalid="ignore", over="ignore"):
        unit = np.abs(np.sqrt(np.sum(np.where(np.isfinite(q), q, 0.0) ** 2, axis=1)) - 1.0) <= QUAT_NORM_TOLERANCE
    return finite & unit


def invalid_pose_reasons(pos, quat_wxyz) -> dict[str, int]:
    """How many rows :func:`valid_pose_mask` refuses, by reason (each row counted once, first reason that applies):
    ``dropout`` (position (0, 0, 0) m with quaternion (0, 0, 0, 0): the mocap lost the body), ``non_finite`` (a NaN or
    infinite value), ``not_unit_quaternion`` (finite, but the norm is not within :data:`QUAT_NORM_TOLERANCE` of 1)."""
    p = np.asarray(pos, dtype=float).reshape(-1, 3)
    q = np.asarray(quat_wxyz, dtype=float).reshape(-1, 4)
    bad = ~valid_pose_mask(p, q)
    finite = np.isfinite(p).all(axis=1) & np.isfinite(q).all(axis=1)
    dropout = bad & finite & np.all(p == 0.0, axis=1) & np.all(q == 0.0, axis=1)
    return {"dropout": int(dropout.sum()), "non_finite": int((bad & ~finite).sum()),
            "not_unit_quaternion": int((bad & finite & ~dropout).sum())}


# ---------------------------------------------------------------------------------------- writing
def plan_message(desired: DesiredTrajectory, plan: dict | None = None) -> dict:
    """The ``/plan`` JSON object of a desired trajectory and optional plan arrays."""
    plan = plan or {}
    msg = {"dt_s": desired.dt_s, "t0_s": desired.t0_s, "layout": desired.layout.name, "desired": desired.samples.tolist()}
    for k in ("q_n", "r_q", "u_n", "r_u", "u_min", "u_max", "gains", "uncertainty", "mission_path"):
        v = plan.get(k)
        msg[k] = v.tolist() if isinstance(v, np.ndarray) else v
    return msg


def plan_hash(msg: dict) -> str:
    return hashlib.sha256(json.dumps(msg, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:16]


def _times_ns(epoch_ns: int, time_s: np.ndarray) -> np.ndarray:
    return epoch_ns + np.round(np.asarray(time_s, dtype=float) * 1e9).astype(np.int64)


def write_flight(flight: Flight, path, *, source: str = "", metadata: dict | None = None, scene=None, chunk_size: int = 1 << 20,
                 compression: str = "zstd") -> dict:
    """Write a :class:`Flight` to an MCAP log of the layout, every topic merged in time order.

    ``scene`` is an optional ``foxglove.SceneUpdate`` (obstacles, rings) written once at the first time; ``chunk_size``
    (bytes) and ``compression`` as :class:`~flightsamp.logs.mcap_writer.LogWriter` takes them. Returns ``{topic: message count}``.
    """
    from flightsamp.logs.mcap_writer import (
        LogWriter,
        encode_json,
        encode_json_columns,
        log_message,
        pose_message,
        transform_message,
        write_time_merged,
    )

    chunks: list[tuple[str, np.ndarray, list[bytes]]] = []
    for topic, (attr, names) in SERIES_TOPICS.items():
        s = getattr(flight, attr)
        if s is None or not len(s):
            continue
        cols = {n: s[n] for n in names if n in s}
        chunks.append((topic, _times_ns(flight.epoch_ns, s.time_s), encode_json_columns(cols)))
    if flight.mocap is not None and len(flight.mocap):
        t = _times_ns(flight.epoch_ns, flight.mocap.time_s)
        chunks.append(("/mocap/pose", t, [pose_message(ti, p, q).SerializeToString()
                                           for ti, p, q in zip(t.tolist(), flight.mocap["pos"].tolist(), flight.mocap["quat"].tolist())]))
    if flight.state is not None and len(flight.state):
        t = _times_ns(flight.epoch_ns, flight.state.time_s)
        P, Q = flight.state["pos"].tolist(), flight.state["quat"].tolist()
        chunks.append(("/state/pose", t, [pose_message(ti, p, q).SerializeToString() for ti, p, q in zip(t.tolist(), P, Q)]))
        chunks.append(("/tf", t, [transform_message(ti, p, q).SerializeToString() for ti, p, q in zip(t.tolist(), P, Q)]))
    for t_s, level, text in flight.events:
        t = _times_ns(flight.epoch_ns, np.array([t_s]))
        chunks.append(("/events", t, [log_message(text, level, t_ns=int(t[0])).SerializeToString()]))
    meta = dict(flight.metadata)
    meta.update(metadata or {})
    meta.setdefault("flight", flight.name)
    t_first = flight.epoch_ns + int(round(flight.time_span_s[0] * 1e9))
    if flight.desired is not None:
        pm = plan_message(flight.desired, flight.plan)
        meta.setdefault("plan_hash", plan_hash(pm))
        chunks.append(("/plan", np.array([t_first], dtype=np.int64), [encode_json(pm)]))
    if scene is not None:
        chunks.append(("/scene", np.array([t_first], dtype=np.int64), [scene.SerializeToString()]))
    with LogWriter(path, source=source, metadata=meta, t0_ns=flight.epoch_ns, chunk_size=chunk_size, compression=compression) as w:
        for topic, _, _ in chunks:  # register channels in layout order, stable ids
            w.channel(topic)
        return write_time_merged(w, chunks)


# ---------------------------------------------------------------------------------------- reading
def _arr(rows: list, name: str) -> np.ndarray:
    """Rows of a JSON field as floats; ``null`` → NaN (numpy converts None to NaN for a float dtype)."""
    try:
        return np.array(rows, dtype=float)
    except (TypeError, ValueError):   # ragged rows or odd values: element by element
        return np.array([np.nan if v is None else v for v in rows], dtype=float) if rows and not isinstance(rows[0], list) else \
            np.array([[np.nan if x is None else x for x in r] for r in rows], dtype=float)


def read_flight(path, name: str | None = None) -> Flight:
    """Read an MCAP log of the layout (complete, unfinished or damaged) into a :class:`Flight`.

    Damaged chunks are skipped (:func:`~flightsamp.logs.mcap_reader.iter_messages`); ``Flight.integrity`` says what is
    missing. A layout topic whose message is not a JSON object is counted as undecodable there and skipped.
    """
    from flightsamp.logs.mcap_reader import LogContents, iter_messages

    contents = LogContents()
    rows: dict[str, tuple[list, dict[str, list]]] = {t: ([], {}) for t in SERIES_TOPICS}
    mocap_t, mocap_p, mocap_q = [], [], []
    events, plan_msg = [], None
    for topic, t_ns, m in iter_messages(path, contents=contents):
        if topic in rows:
            if type(m) is not dict:
                contents.undecodable[topic] = contents.undecodable.get(topic, 0) + 1
                continue
            ts, cols = rows[topic]
            ts.append(t_ns)
            for k, v in m.items():
                cols.setdefault(k, []).append(v)
        elif topic == "/mocap/pose":
            p, q = m.pose.position, m.pose.orientation
            mocap_t.append(t_ns)
            mocap_p.append((p.x, p.y, p.z))
            mocap_q.append((q.w, q.x, q.y, q.z))
        elif topic == "/plan" and plan_msg is None:
            plan_msg = m
        elif topic == "/events":
            events.append((t_ns, m.Level.Name(m.level), m.message))
    meta = contents.metadata.get("flightsamp", {})
    if "t0_ns" in meta:
        epoch = int(meta["t0_ns"])
    else:
        firsts = [r[0][0] for r in rows.values() if r[0]] + mocap_t[:1]
        epoch = min(firsts) if firsts else 0
    series = {}
    for topic, (attr, _) in SERIES_TOPICS.items():
        ts, cols = rows[topic]
        if ts:
            t = (np.array(ts, dtype=np.int64) - epoch) * 1e-9
            series[attr] = Series(t, {k: _arr(v, k) for k, v in cols.items()})
    if mocap_t:
        series["mocap"] = Series((np.array(mocap_t, dtype=np.int64) - epoch) * 1e-9,
                                 {"pos": np.array(mocap_p), "quat": np.array(mocap_q)})
    desired, plan = None, None
    if plan_msg is not None:
        desired = DesiredTrajectory(np.array(plan_msg["desired"], dtype=float), float(plan_msg["dt_s"]), QUADROTOR_DESIRED,
                                    float(plan_msg.get("t0_s", 0.0)))
        plan = {}
        for k in ("q_n", "r_q", "u_n", "r_u", "u_min", "u_max"):
            if plan_msg.get(k) is not None:
                plan[k] = np.array(plan_msg[k], dtype=float)
        for k in ("gains", "uncertainty", "mission_path"):
            if plan_msg.get(k) is not None:
                plan[k] = plan_msg[k]
    return Flight(
        name=name or meta.get("flight", Path(path).stem), epoch_ns=epoch, desired=desired, plan=plan or None,
        events=[((t - epoch) * 1e-9, lvl, msg) for t, lvl, msg in events], metadata=meta, integrity=contents.integrity(),
        **series,
    )
