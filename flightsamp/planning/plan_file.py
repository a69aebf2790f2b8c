"""Plan files: the versioned JSON a planner run writes and the validator, simulator and bridge read.

Format ``flightsamp-plan``, version 3 (version 1 and 2 files are read too), documented in ``docs/plans.md``.
:func:`write_plan` writes a :class:`~flightsamp.planning.base.PlanResult`; :func:`load_plan` returns a frozen
:class:`Plan`. The file holds only deterministic data (no wall times, no host names), with keys sorted and floats written
as their shortest round-trip repr, so the same mission, planner, options and seed give a byte-identical file.

:func:`load_plan` checks the whole file against the format (JSON types, known keys, shapes, finite numbers, bounds), rebuilds
the samples from the segments and refuses a file where they disagree, and computes the plan's :func:`content_hash` over
what is flown or judged (segments, samples, nominal states, tubes, model and gains), the hash ``fly``, ``validate`` and
``review`` print and log; a version 3 file stores it and must match it.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from flightsamp.control.dfl import DFLGains
from flightsamp.control.lee import LeeGains
from flightsamp.dynamics.params import (
    DIFF_DRIVE_UNCERTAIN_SOURCES,
    QUADROTOR_UNCERTAIN_SOURCES,
    UNCERTAINTY_SETS,
    DiffDriveParams,
    QuadrotorParams,
    UncertainParameters,
)
from flightsamp.layout import DIFF_DRIVE_DESIRED, QUADROTOR_DESIRED
from flightsamp.systems import SYSTEM_NAMES, get_system
from flightsamp.trajectory import DesiredTrajectory, hold_last

FORMAT = "flightsamp-plan"
VERSION = 3
SUPPORTED_VERSIONS = (1, 2, 3)
#: The groups of a plan object its :func:`content_hash` covers (what is flown or judged).
HASHED_KEYS = ("format", "system", "model", "segments", "samples", "nominal", "tubes")
#: Prefix of the hashed text: names the hash definition (a new definition gets a new prefix and a new version).
HASH_DOMAIN = "flightsamp-plan-content-1\n"
#: Largest difference allowed between a sample of the file and the same sample rebuilt from the segments, in the
#: sample's own unit (m, m/s, m/s², rad, rad/s). The writer stores the rebuilt samples, so an unedited file agrees
#: to the last bit; 1e-6 leaves room for another libm's rounding and is far below anything a vehicle can fly.
SAMPLE_TOLERANCE = 1e-6
#: Bound on every position in a plan (samples, segment states, nominal states), m: the MAVLink local setpoints are
#: float32, whose resolution at 10 km is 1 mm (the same bound as mission files, ``docs/missions.md``).
MAX_COORD_M = 1e4
#: Bounds of ``model.dt_s`` (s), of the samples in a plan, of ``model.substeps``, of a segment's cuts, of the steering
#: limits, cut durations and cut lengths (SI), and of the nesting of the free-form groups (planner options, cost, stats).
MIN_DT_S, MAX_DT_S = 1e-4, 10.0
MAX_SAMPLES = 1_000_000
MAX_SUBSTEPS = 1000
MAX_CUTS = 64
MIN_LIMIT, MAX_LIMIT = 1e-6, 1e6
MAX_FREE_DEPTH = 32
INTEGRATORS = ("euler", "rk2", "rk3", "rk4")


class PlanFileError(ValueError):
    """A plan file that cannot be read: the message is one line."""


@dataclass(frozen=True)
class PlanSegment:
    """One edge of the plan: the system's steering with ``limits`` from start to goal, cut by ``cuts`` in order.

    start, goal : (4, 3) (value, rate, acceleration) of x, y, z, ψ;  limits : (4, 4);  duration : s;
    n_samples : samples it contributes (the goal sample included for the last one);  t0_s : time of its first sample;
    cuts : tuple of (duration s, zero_jerk) — ``Kinospline.truncated(duration, zero_jerk=…)`` applied in order (a
    version 1 file: one exact cut at ``duration``).
    system : ``"quadrotor"`` or ``"diff_drive"``. A diff-drive segment is a Dubins path: start, goal are poses (3,)
    (x m, y m, θ rad), ``limits`` is [ρ m, v_magn m/s], ``cuts`` is ((length m, False),) when it was truncated.
    """

    start: np.ndarray
    goal: np.ndarray
    limits: np.ndarray
    duration: float
    n_samples: int
    t0_s: float
    terminal: bool
    cuts: tuple = ()
    system: str = "quadrotor"

    def steering(self):
        """The plan system's steering with this segment's limits, untruncated (``System.segment_steering_factory``)."""
        return get_system(self.system).segment_steering_factory(self.limits)

    def spline(self):
        """The kinospline (a Dubins path for a diff-drive plan), recomputed: :meth:`Steering.rebuild
        <flightsamp.steering.base.Steering.rebuild>` of (start, goal, cuts, duration) with :meth:`steering`."""
        return self.steering().rebuild(self.start, self.goal, self.cuts, self.duration)

    def samples(self, dt_s: float) -> np.ndarray:
        """The desired rows this segment contributes, recomputed from :meth:`spline` at ``dt_s`` with the steering's
        sampling (``Steering.sample_edge``; the goal sample of a terminal segment is the plan's last row, not included)."""
        st = self.steering()
        smp = st.sample_edge(st.rebuild(self.start, self.goal, self.cuts, self.duration), dt_s).samples
        return hold_last(smp, self.n_samples - (1 if self.terminal else 0))


@dataclass(frozen=True)
class Plan:
    """A loaded plan file.

    Attributes
    ----------
    version : int;  mission_name, mission_path : str;  system : str ("quadrotor" or "diff_drive");  planner : str;  seed : int
    options : dict                planner options and the cost name.
    dt_s : float                  sample period, s.
    integrator : str; substeps : int   scheme of the tubes.
    params : QuadrotorParams or DiffDriveParams   nominal parameters (p_n filled in).
    uncertainty : UncertainParameters   p names, p_n, δp.
    gains : LeeGains or DFLGains
    segments : tuple of PlanSegment
    desired : DesiredTrajectory   (N, 11) samples QUADROTOR_DESIRED, t = k dt, world ENU (diff drive: (N, 6) DIFF_DRIVE_DESIRED).
    q_n : (N, 13);  u_n : (N, 4);  r_q : (N, 13);  r_u : (N, 4)   nominal states, inputs and tube radii (diff drive: (N, 3),
                                  (N, 2), (N, 3), (N, 2)).
    cost : dict;  stats : dict;  robust : bool
    content_hash : str            :func:`content_hash` of the file (16 hex digits): what fly, validate and review print.
    u_min, u_max : (4,) or (2,)   input limits (``model.input_limits``): (rad/s)² for rotors, rad/s for wheels.
    """

    version: int
    mission_name: str
    mission_path: str
    system: str
    planner: str
    seed: int
    options: dict
    dt_s: float
    integrator: str
    substeps: int
    params: QuadrotorParams
    uncertainty: UncertainParameters
    gains: LeeGains
    segments: tuple
    desired: DesiredTrajectory
    q_n: np.ndarray
    u_n: np.ndarray
    r_q: np.ndarray
    r_u: np.ndarray
    cost: dict
    stats: dict
    robust: bool
    content_hash: str = ""
    u_min: np.ndarray | None = None
    u_max: np.ndarray | None = None

    @property
    def time_s(self) -> np.ndarray:
        return self.desired.time_s

    @property
    def r_pos(self) -> np.ndarray:
        return self.r_q[:, 0:3]

    def samples_from_segments(self) -> np.ndarray:
        """The desired samples recomputed from the exact segments (N, n_d): equal to ``desired.samples`` for a file
        that was not edited (the round trip the plan format promises)."""
        return np.vstack([s.samples(self.dt_s) for s in self.segments] + [self.desired.samples[-1:]])

    def closed_loop(self):
        """The :class:`~flightsamp.sensitivity.closed_loop.ClosedLoop` the tubes were computed with."""
        return get_system(self.system).closed_loop(uncertainty=self.uncertainty, nominal=self.params, gains=self.gains,
                                                   integrator=self.integrator, substeps=self.substeps)


# ------------------------------------------------------------------------------------------------ write
def _f(x) -> float:
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"non-finite number {x} in a plan")
    return x


def _arr(a) -> list:
    return np.asarray(a, dtype=float).tolist()


def plan_to_dict(result, problem, *, seed: int, mission_path: str | None = None) -> dict:
    """The JSON object of a solved :class:`PlanResult` (a quadrotor or a differential-drive plan), with its
    ``content_hash``; raises ValueError when the object would not be a valid plan file (a non-finite number, no
    mission path…)."""
    if not result.solved:
        raise ValueError("only a solved plan can be written")
    cl = problem.closed_loop
    m = problem.mission
    d = result.desired
    tb = result.tubes
    dd = m.system_info.planar  # the planar sections: Dubins cuts (lengths), DFL gains, no yaw
    segs = []
    t0 = 0.0
    k0 = 0
    for s in result.segments:
        cuts = ([{"length_m": _f(t)} for t, _ in s.cuts] if dd else
                [{"duration_s": _f(t), "zero_jerk": bool(z)} for t, z in s.cuts])
        segs.append({
            "start": _arr(s.start), "goal": _arr(s.goal), "limits": _arr(s.limits), "duration_s": _f(s.duration),
            "n_samples": int(s.n_samples), "first_sample": k0, "t0_s": _f(t0), "terminal": bool(s.terminal), "cuts": cuts,
        })
        k0 += s.n_samples
        t0 = k0 * d.dt_s
    nominal = {f.name: _f(getattr(cl.nominal, f.name)) for f in fields(cl.nominal)}
    gains = ({n: _f(getattr(cl.gains, n)) for n in ("k_p", "k_v", "k_i")} if dd else
             {n: _arr(getattr(cl.gains, n)) for n in LeeGains.NAMES})
    samples = {"frame": "world ENU (plane)" if dd else "world ENU", "t_s": _arr(d.time_s),
               "pos_m": _arr(d["pos"]), "vel_m_s": _arr(d["vel"]), "acc_m_s2": _arr(d["acc"])}
    if not dd:
        L = QUADROTOR_DESIRED
        samples.update(yaw_rad=_arr(d.samples[:, L["yaw"]][:, 0]), yaw_rate_rad_s=_arr(d.samples[:, L["yaw_rate"]][:, 0]))
    obj = {
        "format": FORMAT,
        "version": VERSION,
        "mission": {"name": m.name, "path": mission_path if mission_path is not None else problem.mission_path},
        "system": m.system,
        "planner": {"name": result.planner, "seed": int(seed), "options": _jsonable(result.options),
                    "objective": result.cost.get("objective_name")},
        "model": {
            "integrator": cl.integrator, "substeps": int(cl.substeps), "dt_s": _f(problem.dt_s),
            "nominal_parameters": nominal,
            "uncertainty": _uncertainty_obj(cl.uncertainty),
            "gains": gains,
            "input_limits": {"u_min": _arr(m.input_limits.u_min), "u_max": _arr(m.input_limits.u_max)},
        },
        "segments": segs,
        "samples": samples,
        "nominal": {"q_n": _arr(tb.q_n), "u_n": _arr(tb.u_n)},
        "tubes": {"r_q": _arr(tb.r_q), "r_u": _arr(tb.r_u)},
        "robust": bool(result.robust),
        "cost": {k: (v if isinstance(v, str) else (_arr(v) if isinstance(v, list) else _f(v))) for k, v in result.cost.items()},
        "stats": _jsonable(result.stats.counts()),
        "content_hash": "0" * 16,
    }
    try:
        obj["content_hash"] = content_hash(normalize_plan(obj))
    except PlanFileError as e:
        raise ValueError(f"the plan cannot be written: {e}") from None
    return obj


def _uncertainty_obj(unc: UncertainParameters) -> dict:
    """``model.uncertainty``: names, p_n, δp, and ``set`` only for the box. An ellipsoid plan (the default) then stays
    byte-identical, with the same hash, to one written before the key existed, and a reader that does not know the key
    refuses a box plan (unknown key) instead of reading its box tubes as ellipsoid tubes."""
    obj = {"names": list(unc.names), "nominal": _arr(unc.nominal), "delta": _arr(unc.delta)}
    if unc.set == "box":
        obj["set"] = "box"
    return obj


def _jsonable(o):
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating, float)):
        return _f(o)
    return o


def dumps_plan(obj: dict) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False) + "\n"


def write_plan(path, result, problem, *, seed: int, mission_path: str | None = None) -> Path:
    """Write ``result`` to ``path`` (parents created); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(dumps_plan(plan_to_dict(result, problem, seed=seed, mission_path=mission_path)), encoding="utf-8")
    return path


# ------------------------------------------------------------------------------------------------- load
def load_plan(path) -> Plan:
    """Read a plan file; raises :class:`PlanFileError` (one line) when it is not a readable plan.

    Every number must be a finite JSON number of the documented type and every key known for the file's version; the
    samples must be what the segments rebuild (within :data:`SAMPLE_TOLERANCE`) and a version 3 file's
    ``content_hash`` its content's (``docs/plans.md``, "What load_plan refuses")."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise PlanFileError(f"{path}: cannot read a plan: {e}") from None
    try:
        obj = json.loads(text)
    except RecursionError:
        raise PlanFileError(f"{path}: not a plan file: JSON nested too deeply") from None
    except ValueError as e:  # JSONDecodeError, and int()'s limit on the digits of an integer
        raise PlanFileError(f"{path}: not a plan file: {' '.join(str(e).split())}") from None
    try:
        return plan_from_dict(obj)
    except PlanFileError as e:
        raise PlanFileError(f"{path}: {e}") from None


def plan_from_dict(obj) -> Plan:
    """A :class:`Plan` from the parsed JSON object of a plan file (every check of :func:`load_plan`)."""
    norm, arr = _normalize(obj)
    version, system = norm["version"], norm["system"]
    dd = get_system(system).planar
    mod = norm["model"]
    dt = mod["dt_s"]
    s = arr["samples"]
    if dd:
        desired = DesiredTrajectory.from_fields(dt, DIFF_DRIVE_DESIRED, pos=s["pos_m"], vel=s["vel_m_s"], acc=s["acc_m_s2"])
    else:
        desired = DesiredTrajectory.from_fields(dt, QUADROTOR_DESIRED, pos=s["pos_m"], vel=s["vel_m_s"], acc=s["acc_m_s2"],
                                                yaw=s["yaw_rad"], yaw_rate=s["yaw_rate_rad_s"])
    desired.samples.setflags(write=False)
    for a in arr["nominal"].values():
        a.setflags(write=False)
    un = mod["uncertainty"]
    try:
        unc = UncertainParameters(tuple(un["names"]), np.array(un["nominal"]), np.array(un["delta"]), un.get("set", "ellipsoid"))
    except ValueError as e:
        raise PlanFileError(f"model.uncertainty: {e}") from None
    try:
        params = (DiffDriveParams if dd else QuadrotorParams)(**mod["nominal_parameters"])
    except ValueError as e:
        raise PlanFileError(f"model.nominal_parameters: {e}") from None
    g = mod["gains"]
    try:
        gains = DFLGains(**g) if dd else LeeGains(**{k: tuple(v) for k, v in g.items()})
    except ValueError as e:
        raise PlanFileError(f"model.gains: {e}") from None
    segs = tuple(PlanSegment(np.array(sg["start"]), np.array(sg["goal"]), np.array(sg["limits"]), sg["duration_s"], sg["n_samples"],
                             sg["t0_s"], sg["terminal"],
                             tuple((c["length_m"], False) if dd else (c["duration_s"], c["zero_jerk"]) for c in sg["cuts"]), system)
                 for sg in norm["segments"])
    for sg in segs:
        for a in (sg.start, sg.goal, sg.limits):
            a.setflags(write=False)
    plan = Plan(
        version=version, mission_name=norm["mission"]["name"], mission_path=norm["mission"]["path"], system=system,
        planner=norm["planner"]["name"], seed=norm["planner"]["seed"], options=dict(norm["planner"]["options"]), dt_s=dt,
        integrator=mod["integrator"], substeps=mod["substeps"], params=params, uncertainty=unc, gains=gains, segments=segs,
        desired=desired, q_n=arr["nominal"]["q_n"], u_n=arr["nominal"]["u_n"], r_q=arr["nominal"]["r_q"], r_u=arr["nominal"]["r_u"],
        cost=dict(norm["cost"]), stats=dict(norm["stats"]), robust=norm["robust"], content_hash=content_hash(norm),
        u_min=np.array(mod["input_limits"]["u_min"]), u_max=np.array(mod["input_limits"]["u_max"]),
    )
    _check_segments_rebuild_samples(plan)
    if version >= 3 and norm["content_hash"] != plan.content_hash:
        raise PlanFileError(f"content_hash: the file says {norm['content_hash']}, its content hashes to {plan.content_hash}: "
                            "the plan was changed after it was written (plan it again)")
    return plan


def content_hash(obj: dict) -> str:
    """The plan's content hash: the first 16 hex digits of the SHA-256 of :data:`HASH_DOMAIN` followed by the canonical
    JSON (sorted keys, no spaces, shortest round-trip floats) of the :data:`HASHED_KEYS` groups of ``obj``, a
    normalized plan object (:func:`normalize_plan`: numbers as float or int by the schema, version 1 segments with
    their implied cuts). What is flown or judged is hashed; the mission reference, planner, cost, stats, ``robust``
    and the format version are not."""
    content = {k: obj[k] for k in HASHED_KEYS}
    text = json.dumps(content, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    return hashlib.sha256((HASH_DOMAIN + text).encode("ascii")).hexdigest()[:16]


def normalize_plan(obj) -> dict:
    """The checked, normalized copy of a parsed plan object (types, keys, shapes, finiteness, bounds and the sample
    grid; not the segment rebuild nor the stored hash); raises :class:`PlanFileError`."""
    return _normalize(obj)[0]


def _check_segments_rebuild_samples(plan: Plan) -> None:
    """Refuse a plan whose segments (what ``fly`` flies) do not rebuild its samples (what ``validate`` judges and the
    tubes were computed on) within :data:`SAMPLE_TOLERANCE`, the goal row included (the terminal segment's end)."""
    dd = get_system(plan.system).planar
    file_rows = plan.desired.samples
    k = 0
    for i, sg in enumerate(plan.segments):
        try:
            sp = sg.spline()
            if sp.duration > sg.duration + SAMPLE_TOLERANCE:
                raise PlanFileError(f"segments[{i}]: its path lasts {sp.duration:.6g} s, duration_s says {sg.duration:.6g} s")
            rows = sg.samples(plan.dt_s)
            if sg.terminal:
                rows = np.vstack([rows, _end_row(sp, sg, dd)])
        except PlanFileError:
            raise
        except Exception as e:  # a kinospline/Dubins path the file's numbers cannot build
            raise PlanFileError(f"segments[{i}]: cannot rebuild the segment: {type(e).__name__}: {' '.join(str(e).split())}"[:300]) from None
        got = file_rows[k:k + len(rows)]
        if not np.all(np.isfinite(rows)):
            raise PlanFileError(f"segments[{i}]: rebuilds non-finite samples")
        err = np.abs(rows - got)
        if err.max(initial=0.0) > SAMPLE_TOLERANCE:
            r, c = np.unravel_index(int(np.argmax(err)), err.shape)
            pos = float(np.linalg.norm(rows[:, plan.desired.layout["pos"]] - got[:, plan.desired.layout["pos"]], axis=1).max())
            raise PlanFileError(f"segments[{i}]: rebuilds samples {k}..{k + len(rows) - 1} up to {pos:.3g} m away in position "
                                f"({err[r, c]:.3g} in {plan.desired.layout.components[c]} at sample {k + r}; tolerance "
                                f"{SAMPLE_TOLERANCE:g}): the segments (flown) and the samples (validated) disagree")
        k += len(rows)


def _end_row(sp, sg: PlanSegment, dd: bool) -> np.ndarray:
    """The desired row of a terminal segment's end (the plan's goal row)."""
    if dd:
        from flightsamp.planning.spaces import pose_to_desired

        return pose_to_desired(np.asarray(sp.end_state, dtype=float), float(sg.limits[1]))[None, :]
    e = sp.evaluate(np.array([sp.duration]))[0]
    return np.array([[*e[:3, 0], *e[:3, 1], *e[:3, 2], e[3, 0], e[3, 1]]])


# ---------------------------------------------------------------------------------------- the schema
def _where(path: str, key) -> str:
    return f"{path}[{key}]" if isinstance(key, int) else (f"{path}.{key}" if path else str(key))


def _describe(v) -> str:
    if isinstance(v, bool):
        return "a boolean"
    if v is None:
        return "null"
    if isinstance(v, str):
        return f"the string {v[:40]!r}"
    if isinstance(v, dict):
        return "an object"
    if isinstance(v, list):
        return f"an array of {len(v)}"
    if isinstance(v, int) and abs(v) >= 10**15:
        return f"a {len(str(abs(v)))}-digit integer"
    return f"{type(v).__name__} {v!r}"[:60]


def _obj(v, where: str, required, optional=()) -> dict:
    if not isinstance(v, dict):
        raise PlanFileError(f"{where or '(top level)'}: expected an object, got {_describe(v)}")
    for k in required:
        if k not in v:
            raise PlanFileError(f"{_where(where, k)}: missing")
    known = set(required) | set(optional)
    for k in v:
        if k not in known:
            raise PlanFileError(f"{_where(where, k)}: unknown key (known here: {', '.join(sorted(known))})")
    return v


def _num(v, where: str, *, lo=None, hi=None, positive=False) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise PlanFileError(f"{where}: expected a number, got {_describe(v)}")
    try:
        x = float(v)
    except OverflowError:
        raise PlanFileError(f"{where}: number out of range ({_describe(v)})") from None
    if not math.isfinite(x):
        raise PlanFileError(f"{where}: must be finite, got {x}")
    if positive and not x > 0:
        raise PlanFileError(f"{where}: must be > 0, got {x:g}")
    if lo is not None and x < lo:
        raise PlanFileError(f"{where}: must be >= {lo:g}, got {x:g}")
    if hi is not None and x > hi:
        raise PlanFileError(f"{where}: must be <= {hi:g}, got {x:g}")
    return x


def _int(v, where: str, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise PlanFileError(f"{where}: expected an integer, got {_describe(v)}")
    if not lo <= v <= hi:
        raise PlanFileError(f"{where}: must be an integer in [{lo}, {hi}], got {_describe(v) if abs(v) >= 10**15 else v}")
    return int(v)


def _str(v, where: str, choices=None) -> str:
    if not isinstance(v, str):
        raise PlanFileError(f"{where}: expected a string, got {_describe(v)}")
    if choices is not None and v not in choices:
        raise PlanFileError(f"{where}: must be one of {', '.join(repr(c) for c in choices)}, got {v[:40]!r}")
    return v


def _bool(v, where: str) -> bool:
    if not isinstance(v, bool):
        raise PlanFileError(f"{where}: expected true or false, got {_describe(v)}")
    return v


def _array(v, where: str, shape: tuple, *, lo=None, hi=None, positive=False) -> np.ndarray:
    """A nested JSON array of numbers of ``shape`` (None: any length) as a float ndarray; every element a finite
    number (booleans and strings refused), within [lo, hi] and > 0 when asked."""
    def walk(x, depth: int, at: str):
        if not isinstance(x, list):
            raise PlanFileError(f"{at}: expected an array{f' of {shape[depth]}' if shape[depth] is not None else ''}, got {_describe(x)}")
        if shape[depth] is not None and len(x) != shape[depth]:
            raise PlanFileError(f"{at}: expected {shape[depth]} elements, got {len(x)}")
        if depth + 1 < len(shape):
            for i, e in enumerate(x):
                walk(e, depth + 1, f"{at}[{i}]")
        else:
            for i, e in enumerate(x):
                if type(e) is not float:
                    _num(e, f"{at}[{i}]")  # a bool, a string, an integer too large for a float… is refused here

    walk(v, 0, where)
    a = np.array(v, dtype=float)
    if a.ndim != len(shape):  # an empty outer array
        a = a.reshape(tuple(0 if d is None else d for d in shape))
    bad = ~np.isfinite(a)
    if positive:
        bad |= ~(a > 0)
    if lo is not None:
        bad |= a < lo
    if hi is not None:
        bad |= a > hi
    if bad.any():
        idx = np.unravel_index(int(np.argmax(bad)), a.shape)
        x = float(a[idx])
        at = where + "".join(f"[{i}]" for i in idx)
        if not math.isfinite(x):
            raise PlanFileError(f"{at}: must be finite, got {x}")
        if positive and not x > 0:
            raise PlanFileError(f"{at}: must be > 0, got {x:g}")
        raise PlanFileError(f"{at}: must be within [{lo if lo is not None else '-inf'}, {hi if hi is not None else 'inf'}], got {x:g}")
    return a


def _free(v, where: str, depth: int = 0):
    """A free-form JSON value (planner options, cost, stats): objects, arrays, strings, booleans, null, integers of
    at most 64 bits and finite numbers, nested at most :data:`MAX_FREE_DEPTH` deep."""
    if depth > MAX_FREE_DEPTH:
        raise PlanFileError(f"{where}: nested deeper than {MAX_FREE_DEPTH} levels")
    if isinstance(v, dict):
        return {k: _free(x, _where(where, k), depth + 1) for k, x in v.items()}
    if isinstance(v, list):
        return [_free(x, _where(where, i), depth + 1) for i, x in enumerate(v)]
    if v is None or isinstance(v, bool | str):
        return v
    if isinstance(v, int):
        return _int(v, where, -(2**63), 2**64 - 1)
    return _num(v, where)


def _free_obj(v, where: str) -> dict:
    if not isinstance(v, dict):
        raise PlanFileError(f"{where}: expected an object, got {_describe(v)}")
    return _free(v, where)


def _normalize_model(m, dd: bool, n_u: int) -> tuple[dict, float]:
    """(the normalized ``model`` object, its sample step dt_s) of a plan; ``dd``: a planar (diff-drive) plan, ``n_u``
    inputs."""
    mo = _obj(m, "model", ("integrator", "substeps", "dt_s", "nominal_parameters", "uncertainty", "gains", "input_limits"))
    dt = _num(mo["dt_s"], "model.dt_s", lo=MIN_DT_S, hi=MAX_DT_S)
    pcls = DiffDriveParams if dd else QuadrotorParams
    pnames = tuple(f.name for f in fields(pcls))
    npar = _obj(mo["nominal_parameters"], "model.nominal_parameters", pnames)
    un = _obj(mo["uncertainty"], "model.uncertainty", ("names", "nominal", "delta"), ("set",))
    names = un["names"]
    allowed = DIFF_DRIVE_UNCERTAIN_SOURCES if dd else QUADROTOR_UNCERTAIN_SOURCES
    if not isinstance(names, list):
        raise PlanFileError(f"model.uncertainty.names: expected an array of names, got {_describe(names)}")
    for i, nm in enumerate(names):
        _str(nm, f"model.uncertainty.names[{i}]", allowed)
    n_p = len(names)
    if dd:
        gk = ("k_p", "k_v", "k_i")
        g = _obj(mo["gains"], "model.gains", gk)
        gains = {k: _num(g[k], f"model.gains.{k}", lo=0.0) for k in gk}
    else:
        g = _obj(mo["gains"], "model.gains", LeeGains.NAMES)
        gains = {k: _array(g[k], f"model.gains.{k}", (3,), positive=True).tolist() for k in LeeGains.NAMES}
    lim = _obj(mo["input_limits"], "model.input_limits", ("u_min", "u_max"))
    u_min = _array(lim["u_min"], "model.input_limits.u_min", (n_u,))
    u_max = _array(lim["u_max"], "model.input_limits.u_max", (n_u,))
    if not np.all(u_max > u_min):
        raise PlanFileError(f"model.input_limits.u_max: must be greater than u_min, got {u_max.tolist()} and {u_min.tolist()}")
    model = {
        "integrator": _str(mo["integrator"], "model.integrator", INTEGRATORS),
        "substeps": _int(mo["substeps"], "model.substeps", 1, MAX_SUBSTEPS), "dt_s": dt,
        "nominal_parameters": {k: _num(npar[k], f"model.nominal_parameters.{k}") for k in pnames},
        "uncertainty": {"names": list(names), "nominal": _array(un["nominal"], "model.uncertainty.nominal", (n_p,)).tolist(),
                        "delta": _array(un["delta"], "model.uncertainty.delta", (n_p,), lo=0.0).tolist()},
        "gains": gains,
        "input_limits": {"u_min": u_min.tolist(), "u_max": u_max.tolist()},
    }
    if "set" in un and _str(un["set"], "model.uncertainty.set", UNCERTAINTY_SETS) == "box":  # see _uncertainty_obj
        model["uncertainty"]["set"] = "box"
    return model, dt


def _normalize_samples(sm, dd: bool, dt: float) -> tuple[dict, dict]:
    """(the normalized ``samples`` object, its arrays) of a plan whose samples are ``dt`` s apart; ``dd``: planar."""
    sm = _obj(sm, "samples", ("frame", "t_s", "pos_m", "vel_m_s", "acc_m_s2") + (() if dd else ("yaw_rad", "yaw_rate_rad_s")))
    frame = "world ENU (plane)" if dd else "world ENU"
    _str(sm["frame"], "samples.frame", (frame,))
    t_s = _array(sm["t_s"], "samples.t_s", (None,))
    n = len(t_s)
    if not 1 <= n <= MAX_SAMPLES:
        raise PlanFileError(f"samples.t_s: a plan has 1 to {MAX_SAMPLES} samples, got {n}")
    dim = 2 if dd else 3
    samples = {"pos_m": _array(sm["pos_m"], "samples.pos_m", (n, dim), lo=-MAX_COORD_M, hi=MAX_COORD_M),
               "vel_m_s": _array(sm["vel_m_s"], "samples.vel_m_s", (n, dim)),
               "acc_m_s2": _array(sm["acc_m_s2"], "samples.acc_m_s2", (n, dim))}
    if not dd:
        samples["yaw_rad"] = _array(sm["yaw_rad"], "samples.yaw_rad", (n,))
        samples["yaw_rate_rad_s"] = _array(sm["yaw_rate_rad_s"], "samples.yaw_rate_rad_s", (n,))
    grid = np.arange(n) * dt
    off = np.abs(t_s - grid)
    if off.max() > SAMPLE_TOLERANCE:
        k = int(np.argmax(off))
        raise PlanFileError(f"samples.t_s[{k}]: sample {k} must be at k dt = {grid[k]:.6g} s, got {t_s[k]:.6g} s")
    return {"frame": frame, "t_s": t_s.tolist(), **{k: v.tolist() for k, v in samples.items()}}, samples


def _normalize_segments(segs, version: int, dd: bool, dt: float, n: int) -> list:
    """The normalized ``segments`` array of a plan of ``n`` samples ``dt`` s apart (format ``version``; ``dd``:
    planar): consecutive, covering every sample, only the last terminal."""
    if not isinstance(segs, list) or not segs:
        raise PlanFileError(f"segments: expected a non-empty array of segments, got {_describe(segs)}")
    seg_keys = ("start", "goal", "limits", "duration_s", "n_samples", "first_sample", "t0_s", "terminal") + (("cuts",) if version >= 2 else ())
    out = []
    k0 = 0
    for i, sg in enumerate(segs):
        at = f"segments[{i}]"
        sg = _obj(sg, at, seg_keys)
        state_shape, lim_shape = ((3,), (2,)) if dd else ((4, 3), (4, 4))
        start = _array(sg["start"], f"{at}.start", state_shape, lo=-MAX_COORD_M, hi=MAX_COORD_M)
        goal = _array(sg["goal"], f"{at}.goal", state_shape, lo=-MAX_COORD_M, hi=MAX_COORD_M)
        limits = _array(sg["limits"], f"{at}.limits", lim_shape, lo=MIN_LIMIT, hi=MAX_LIMIT)
        n_s = _int(sg["n_samples"], f"{at}.n_samples", 1, MAX_SAMPLES)
        dur = _num(sg["duration_s"], f"{at}.duration_s", positive=True, hi=(n_s + 1) * dt)
        first = _int(sg["first_sample"], f"{at}.first_sample", 0, MAX_SAMPLES)
        if first != k0:
            raise PlanFileError(f"{at}.first_sample: must be {k0} (the samples of the segments before it), got {first}")
        t0 = _num(sg["t0_s"], f"{at}.t0_s")
        if abs(t0 - first * dt) > SAMPLE_TOLERANCE:
            raise PlanFileError(f"{at}.t0_s: must be first_sample dt = {first * dt:.6g} s, got {t0:.6g} s")
        terminal = _bool(sg["terminal"], f"{at}.terminal")
        if terminal != (i == len(segs) - 1):
            raise PlanFileError(f"{at}.terminal: only the last segment is terminal (it holds the goal sample), got {terminal}")
        if version == 1:
            cuts = [{"duration_s": dur, "zero_jerk": False}]
        else:
            cl = sg["cuts"]
            if not isinstance(cl, list):
                raise PlanFileError(f"{at}.cuts: expected an array, got {_describe(cl)}")
            if len(cl) > MAX_CUTS:
                raise PlanFileError(f"{at}.cuts: at most {MAX_CUTS} cuts, got {len(cl)}")
            cuts = []
            for j, c in enumerate(cl):
                ca = f"{at}.cuts[{j}]"
                if dd:
                    c = _obj(c, ca, ("length_m",))
                    cuts.append({"length_m": _num(c["length_m"], f"{ca}.length_m", positive=True, hi=MAX_LIMIT)})
                else:
                    c = _obj(c, ca, ("duration_s", "zero_jerk"))
                    cuts.append({"duration_s": _num(c["duration_s"], f"{ca}.duration_s", positive=True, hi=MAX_LIMIT),
                                 "zero_jerk": _bool(c["zero_jerk"], f"{ca}.zero_jerk")})
        out.append({"start": start.tolist(), "goal": goal.tolist(), "limits": limits.tolist(), "duration_s": dur,
                                "n_samples": n_s, "first_sample": first, "t0_s": t0, "terminal": terminal, "cuts": cuts})
        k0 += n_s
    if k0 != n:
        raise PlanFileError(f"segments: their samples add up to {k0}, the plan has {n}")
    return out


def _normalize(obj) -> tuple[dict, dict]:
    """(the normalized plan object, its arrays): see :func:`normalize_plan`."""
    if not isinstance(obj, dict):
        raise PlanFileError(f"(top level): expected a plan object, got {_describe(obj)}")
    if obj.get("format") != FORMAT:
        raise PlanFileError(f"format: expected {FORMAT!r}, got {_describe(obj.get('format'))}")
    version = obj.get("version")
    if isinstance(version, bool) or not isinstance(version, int) or version not in SUPPORTED_VERSIONS:
        raise PlanFileError(f"version: unsupported version {_describe(version)} (this release reads {', '.join(map(str, SUPPORTED_VERSIONS))})")
    top = ("format", "version", "mission", "planner", "model", "segments", "samples", "nominal", "tubes", "robust", "cost", "stats")
    _obj(obj, "", top + (("system",) if version >= 2 else ()) + (("content_hash",) if version >= 3 else ()),
         ("system",) if version == 1 else ())
    system = _str(obj.get("system", "quadrotor"), "system", SYSTEM_NAMES)
    dd = get_system(system).planar
    if dd and version < 2:
        raise PlanFileError("system: a diff-drive plan needs format version 2 or later")
    out: dict = {"format": FORMAT, "version": version, "system": system}
    arr: dict = {}
    if version >= 3:
        h = _str(obj["content_hash"], "content_hash")
        if len(h) != 16 or any(c not in "0123456789abcdef" for c in h):
            raise PlanFileError(f"content_hash: expected 16 lowercase hex digits, got {h[:40]!r}")
        out["content_hash"] = h

    m = _obj(obj["mission"], "mission", ("name", "path"))
    out["mission"] = {"name": _str(m["name"], "mission.name"), "path": _str(m["path"], "mission.path")}
    if not out["mission"]["path"]:
        raise PlanFileError("mission.path: must name the mission file, got an empty string")

    p = _obj(obj["planner"], "planner", ("name", "seed", "options", "objective"))
    options = _free_obj(p["options"], "planner.options")
    objective = p["objective"] if p["objective"] is None else _str(p["objective"], "planner.objective")
    out["planner"] = {"name": _str(p["name"], "planner.name"), "seed": _int(p["seed"], "planner.seed", 0, 2**64 - 1),
                      "options": options, "objective": objective}

    n_q, n_u = (3, 2) if dd else (13, 4)
    out["model"], dt = _normalize_model(obj["model"], dd, n_u)

    out["samples"], arr["samples"] = _normalize_samples(obj["samples"], dd, dt)
    n = len(arr["samples"]["pos_m"])
    dim = 2 if dd else 3

    nom = _obj(obj["nominal"], "nominal", ("q_n", "u_n"))
    tub = _obj(obj["tubes"], "tubes", ("r_q", "r_u"))
    arr["nominal"] = {"q_n": _array(nom["q_n"], "nominal.q_n", (n, n_q)), "u_n": _array(nom["u_n"], "nominal.u_n", (n, n_u)),
                      "r_q": _array(tub["r_q"], "tubes.r_q", (n, n_q), lo=0.0), "r_u": _array(tub["r_u"], "tubes.r_u", (n, n_u), lo=0.0)}
    qpos = np.abs(arr["nominal"]["q_n"][:, :dim])
    if qpos.max() > MAX_COORD_M:
        raise PlanFileError(f"nominal.q_n: positions must be within ±{MAX_COORD_M:g} m, got {qpos.max():g}")
    out["nominal"] = {"q_n": arr["nominal"]["q_n"].tolist(), "u_n": arr["nominal"]["u_n"].tolist()}
    out["tubes"] = {"r_q": arr["nominal"]["r_q"].tolist(), "r_u": arr["nominal"]["r_u"].tolist()}

    out["segments"] = _normalize_segments(obj["segments"], version, dd, dt, n)

    out["robust"] = _bool(obj["robust"], "robust")
    out["cost"] = _free_obj(obj["cost"], "cost")
    out["stats"] = _free_obj(obj["stats"], "stats")
    return out, arr
