"""The thesis's real flights: Genom3 flight folders (LAAS maneuver, nhfc, pom, rotorcraft logs) as a :class:`Flight`.

Layout, columns and conventions: ``shared/data/camp-flights/README.md`` (§2 reading, §3 frames, §4 columns).

>>> flight = read_genom_flight("shared/data/camp-flights/window/RRTstar/Traj_0")   # doctest: +SKIP
>>> flight.desired            # DesiredTrajectory at 5 ms, t0_s = 0 at the first reference sample
>>> flight.mocap["pos"]       # (n, 3) OptiTrack positions, sorted by time
>>> flight.state.q            # (n, 13) pom estimate in QUADROTOR_STATE (ω in body)
>>> flight.controller["force_body"], flight.motors["u"]

Conversions (README §3):

- World: the OptiTrack arena frame is right-handed and Z-up; it is taken as flightsamp's world frame as it is
  (x, y, z unchanged; its heading relative to east is unknown and irrelevant indoors). Body: FLU, as logged.
- Quaternions: logged (qw, qx, qy, qz) body → world, as ours; the sign is normalised to qw ≥ 0.
- pom attitude: ZYX roll, pitch, yaw → quaternion; pom angular velocity (world frame) → body: ω_B = Rᵀ w.
- Times: Unix epoch in the logs; every ``time_s`` counts from the first reference sample (``epoch_ns``).
  ``trajectory.log`` (rings2) has relative times: t = ts − 0.005 s (README §4.1).
- Desired trajectory: ``trajectory.log`` where present (exact 5 ms grid); otherwise ``man.log`` linearly
  resampled on a 5 ms grid (it has jitter and gaps). The logged yaw rate is 0 (not written), so
  ``yaw_rate`` is the time derivative of the unwrapped reference yaw.
- Rotor input: u_i = cmd_v_i² with cmd_v in Hz (rev/s): the thrust of rotor i is k_f u_i with the data's
  k_f = 5.9e-4 N/Hz² (README §3, checked against nhfc's thrust), which is flightsamp's nominal k_f.
- pom_meas rows are sorted by ``ts + delay``; ``mid == 1`` rows are the mocap, ``mid == 0`` the IMU; both
  are sorted by ``ts``. A blank line (dropped records) is skipped and counted in ``metadata["gaps"]``.
- Invalid samples are not poses and are dropped, counted in ``metadata["invalid_samples"]`` (``mocap``, ``state``):
  mocap drop-outs (position (0, 0, 0) with quaternion (0, 0, 0, 0), shared camp-flights README §10), any mocap
  record with a non-finite field or a quaternion that is not unit (:func:`~flightsamp.logs.flight.valid_pose_mask`),
  and pom rows with a non-finite time, position or attitude; ``metadata["invalid_mocap_reasons"]`` splits the mocap
  count by reason (:func:`~flightsamp.logs.flight.invalid_pose_reasons`, plus ``non_finite_time``).
"""

from __future__ import annotations

import logging
import lzma
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightsamp.layout import QUADROTOR_DESIRED
from flightsamp.logs.flight import Flight, Series, invalid_pose_reasons, valid_pose_mask, write_flight
from flightsamp.trajectory import DesiredTrajectory

log = logging.getLogger(__name__)

#: Log files of a flight folder (``.log`` or ``.log.xz``); ``trajectory`` is optional.
GENOM_LOGS = ("man", "nhfc", "pom", "pom_meas", "rc", "trajectory")
REQUIRED_LOGS = ("man", "nhfc", "pom", "pom_meas", "rc")
DESIRED_DT_S = 0.005
_DASH = re.compile(r"(?<!\S)-(?!\S)")


class GenomError(ValueError):
    """A folder or file that is not a readable Genom3 flight (one-line message)."""


@dataclass(frozen=True)
class GenomTable:
    """One Genom3 log: ``columns`` (header names; unnamed extra fields are ``f<index>``), ``data`` (rows, cols) floats
    (``-`` read as NaN), ``gaps`` (blank lines = dropped records), ``preamble`` (the ``#`` lines)."""

    path: Path
    columns: tuple[str, ...]
    data: np.ndarray
    gaps: int
    preamble: tuple[str, ...]

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.data[:, self.columns.index(name)]
        except ValueError:
            raise KeyError(f"{self.path.name} has no column {name!r}") from None

    def cols(self, *names: str) -> np.ndarray:
        return np.column_stack([self[n] for n in names])

    def __len__(self) -> int:
        return self.data.shape[0]


def find_log(folder: Path, name: str) -> Path | None:
    for suffix in (".log", ".log.xz"):
        p = folder / f"{name}{suffix}"
        if p.is_file():
            return p
    return None


def read_genom_table(path) -> GenomTable:
    """Read one Genom3 text log (plain or xz): skip ``#`` lines, header first, blank lines are gaps."""
    path = Path(path)
    try:
        opener = lzma.open if path.suffix == ".xz" else open
        with opener(path, "rt") as f:
            text = f.read()
    except (OSError, lzma.LZMAError, UnicodeDecodeError) as e:
        raise GenomError(f"{path}: cannot read ({e})") from None
    lines = text.splitlines()
    preamble = tuple(line for line in lines if line.startswith("#"))
    body = [line for line in lines if not line.startswith("#")]
    gaps = sum(1 for line in body if not line.strip())
    body = [line for line in body if line.strip()]
    if not body:
        raise GenomError(f"{path}: no header")
    header = body[0].split()
    rows = body[1:]
    if not rows:
        return GenomTable(path, tuple(header), np.zeros((0, len(header))), gaps, preamble)
    ncol = len(rows[0].split())
    joined = _DASH.sub("nan", " ".join(rows))
    try:
        flat = np.array(joined.split(), dtype=np.float64)
    except ValueError as e:
        raise GenomError(f"{path}: non-numeric field ({e})") from None
    if flat.size != ncol * len(rows):
        raise GenomError(f"{path}: rows have different numbers of fields")
    columns = tuple(header) + tuple(f"f{i}" for i in range(len(header), ncol))
    return GenomTable(path, columns[:ncol], flat.reshape(len(rows), ncol), gaps, preamble)


def read_genom_tables(folder) -> dict[str, GenomTable]:
    """Every log of a flight folder by name (``man``, ``nhfc``, ``pom``, ``pom_meas``, ``rc``, ``trajectory``)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise GenomError(f"{folder}: not a folder")
    out = {}
    for name in GENOM_LOGS:
        p = find_log(folder, name)
        if p is None:
            if name in REQUIRED_LOGS:
                raise GenomError(f"{folder}: missing {name}.log(.xz)")
            continue
        out[name] = read_genom_table(p)
    return out


# ------------------------------------------------------------------------------------ conversions
def _quat_sign(q: np.ndarray) -> np.ndarray:
    return np.where(q[:, :1] < 0, -q, q)


def _rpy_to_quat_matrix(rpy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    from scipy.spatial.transform import Rotation

    r = Rotation.from_euler("ZYX", rpy[:, ::-1])  # intrinsic Z-Y-X: R = Rz(yaw) Ry(pitch) Rx(roll)
    return _quat_sign(r.as_quat(scalar_first=True)), r.as_matrix()


def _sorted(t: np.ndarray, *arrays):
    o = np.argsort(t, kind="stable")
    return (t[o], *(a[o] for a in arrays))


def desired_from_tables(tables: dict[str, GenomTable], epoch_s: float) -> tuple[DesiredTrajectory, str]:
    """The desired trajectory on a 5 ms grid from t = 0 (the first man.log sample), and its source."""
    if "trajectory" in tables and len(tables["trajectory"]):
        tr = tables["trajectory"]
        t = tr["ts"] - DESIRED_DT_S
        src, pos, vel, acc, yaw = "trajectory.log", tr.cols("x", "y", "z"), tr.cols("vx", "vy", "vz"), tr.cols("ax", "ay", "az"), tr["yaw"]
        if not np.allclose(np.diff(t), DESIRED_DT_S, atol=1e-6):
            raise GenomError(f"{tr.path}: trajectory.log is not on a 5 ms grid")
        t0 = t[0]
    else:
        man = tables["man"]
        tm, pos_m, vel_m, acc_m, yaw_m = _sorted(man["ts"] - epoch_s, man.cols("x", "y", "z"), man.cols("vx", "vy", "vz"),
                                                 man.cols("ax", "ay", "az"), man["yaw"])
        t = np.arange(int(round(tm[-1] / DESIRED_DT_S)) + 1) * DESIRED_DT_S
        interp = lambda a: np.column_stack([np.interp(t, tm, a[:, i]) for i in range(a.shape[1])])  # noqa: E731
        src, pos, vel, acc = "man.log (resampled)", interp(pos_m), interp(vel_m), interp(acc_m)
        yaw = np.interp(t, tm, np.unwrap(yaw_m))
        t0 = 0.0
    yaw = np.unwrap(yaw)
    yaw_rate = np.gradient(yaw, DESIRED_DT_S) if len(yaw) > 1 else np.zeros_like(yaw)
    traj = DesiredTrajectory.from_fields(DESIRED_DT_S, QUADROTOR_DESIRED, t0_s=float(t0), pos=pos, vel=vel, acc=acc, yaw=yaw,
                                         yaw_rate=yaw_rate)
    return traj, src


def flight_from_tables(tables: dict[str, GenomTable], name: str = "") -> Flight:
    """Convert the logs of one flight (see :func:`read_genom_tables`) into a :class:`Flight`."""
    man, nhfc, pom, meas, rc = (tables[k] for k in REQUIRED_LOGS)
    if len(man) == 0:
        raise GenomError(f"{man.path}: no reference samples")
    epoch_s = float(np.min(man["ts"]))
    epoch_ns = int(round(epoch_s * 1e9))
    rel = lambda ts: ts - epoch_s  # noqa: E731
    desired, desired_src = desired_from_tables(tables, epoch_s)

    t, p, v, a, y = _sorted(rel(man["ts"]), man.cols("x", "y", "z"), man.cols("vx", "vy", "vz"), man.cols("ax", "ay", "az"), man["yaw"])
    reference = Series(t, {"pos": p, "vel": v, "acc": a, "yaw": y, "yaw_rate": man["wz"][np.argsort(man["ts"], kind="stable")]})

    mid = meas["mid"]
    mo = mid == 1
    n_mocap = int(mo.sum())
    reasons = invalid_pose_reasons(meas.cols("x", "y", "z")[mo], meas.cols("qw", "qx", "qy", "qz")[mo])
    mo &= valid_pose_mask(meas.cols("x", "y", "z"), meas.cols("qw", "qx", "qy", "qz"))
    reasons["non_finite_time"] = int((mo & ~np.isfinite(meas["ts"])).sum())
    mo &= np.isfinite(meas["ts"])
    t, p, q = _sorted(rel(meas["ts"][mo]), meas.cols("x", "y", "z")[mo], meas.cols("qw", "qx", "qy", "qz")[mo])
    mocap = Series(t, {"pos": p, "quat": _quat_sign(q), "delay_s": _sorted(rel(meas["ts"][mo]), meas["delay"][mo])[1]})
    invalid = {"mocap": n_mocap - int(mo.sum())}
    im = mid == 0
    t, g, acc = _sorted(rel(meas["ts"][im]), meas.cols("wx", "wy", "wz")[im], meas.cols("ax", "ay", "az")[im])
    imu = Series(t, {"gyro": g, "accel": acc})

    ok = np.isfinite(pom.cols("ts", "x", "y", "z", "roll", "pitch", "yaw")).all(axis=1)
    invalid["state"] = int((~ok).sum())
    t, pp, rpy, vv, ww = _sorted(rel(pom["ts"][ok]), pom.cols("x", "y", "z")[ok], pom.cols("roll", "pitch", "yaw")[ok],
                                 pom.cols("vx", "vy", "vz")[ok], pom.cols("wx", "wy", "wz")[ok])
    quat, R = _rpy_to_quat_matrix(rpy)
    omega_body = np.einsum("nji,nj->ni", R, ww)  # Rᵀ w
    state = Series(t, {"pos": pp, "vel": vv, "quat": quat, "omega": omega_body, "omega_world": ww})

    t, *cols = _sorted(rel(nhfc["ts"]), nhfc.cols("e_x", "e_y", "e_z"), nhfc.cols("e_vx", "e_vy", "e_vz"), nhfc.cols("e_rx", "e_ry", "e_rz"),
                       nhfc.cols("e_wx", "e_wy", "e_wz"), nhfc.cols("fx", "fy", "fz"), nhfc.cols("tx", "ty", "tz"),
                       nhfc.cols("xd", "yd", "zd"), nhfc.cols("vxd", "vyd", "vzd"), nhfc.cols("axd", "ayd", "azd"),
                       nhfc.cols("rolld", "pitchd", "yawd"))
    names = ("e_pos", "e_vel", "e_rot", "e_omega", "force_body", "torque_body", "pos_d", "vel_d", "acc_d", "rpy_d")
    controller = Series(t, dict(zip(names, cols)))

    t, cmd, mv, bat = _sorted(rel(rc["ts"]), rc.cols("cmd_v0", "cmd_v1", "cmd_v2", "cmd_v3"), rc.cols("meas_v0", "meas_v1", "meas_v2", "meas_v3"),
                              rc["bat"])
    motors = Series(t, {"u": cmd**2, "cmd_hz": cmd, "meas_hz": mv, "battery_v": bat})

    metadata = {
        "source_format": "genom3",
        "desired_source": desired_src,
        "epoch_utc": np.datetime_as_string(np.datetime64(epoch_ns, "ns"), unit="ms") + "Z",
        "rows": {k: len(tb) for k, tb in tables.items()},
        "gaps": {k: tb.gaps for k, tb in tables.items() if tb.gaps},
        "invalid_samples": invalid,
        "invalid_mocap_reasons": reasons,
        "frames": "arena OptiTrack frame (Z-up) taken as world ENU; body FLU; u = cmd_v^2 (Hz^2)",
    }
    return Flight(name=name, epoch_ns=epoch_ns, desired=desired, reference=reference, mocap=mocap, state=state,
                  controller=controller, motors=motors, imu=imu, metadata=metadata)


def flight_name(folder: Path) -> str:
    """``window/RRTstar/Traj_0`` style name: the last three parts of the folder path."""
    parts = Path(folder).resolve().parts
    return "/".join(parts[-3:])


def read_genom_flight(folder, name: str | None = None) -> Flight:
    """Read a Genom3 flight folder (the thesis's ``Traj_N``) into a :class:`Flight` (see the module docstring)."""
    folder = Path(folder)
    tables = read_genom_tables(folder)
    return flight_from_tables(tables, name or flight_name(folder))


def guess_mission(flight_name_: str) -> str | None:
    """The bundled mission of a camp-flights scenario (``missions/window.toml``, ``missions/ring_catching.toml``)."""
    from flightsamp.bundled import missions_dir

    root = missions_dir()
    if "window" in flight_name_:
        p = root / "window.toml"
    elif "ring" in flight_name_.lower():
        p = root / "ring_catching.toml"
    else:
        return None
    return str(p) if p.is_file() else None


def import_genom(folder, out_path, mission: str | None = None) -> dict:
    """``flightsamp import-genom``: a Genom3 folder → an MCAP log of the layout; returns a summary."""
    flight = read_genom_flight(folder)
    mission = mission or guess_mission(flight.name)
    scene = None
    meta = {}
    if mission:
        from flightsamp.logs.scene import mission_scene
        from flightsamp.worlds import load_mission

        m = load_mission(mission, check_collisions=False)
        scene = mission_scene(m, flight.epoch_ns)
        meta["mission"] = str(mission)
    counts = write_flight(flight, out_path, source="import-genom", metadata=meta, scene=scene)
    t0, t1 = flight.time_span_s
    return {"flight": flight.name, "output": str(out_path), "messages": counts, "time_span_s": [t0, t1],
            "desired_duration_s": flight.desired.duration_s, "desired_source": flight.metadata["desired_source"],
            "mission": mission, "invalid_samples": dict(flight.metadata["invalid_samples"])}
