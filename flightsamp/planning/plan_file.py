"""Plan files: the versioned JSON a planner run writes and the validator, simulator and bridge read.

Format ``flightsamp-plan``, version 2 (version 1 files are read too), documented in ``docs/plans.md``. :func:`write_plan` writes a
:class:`~flightsamp.planning.base.PlanResult`; :func:`load_plan` returns a frozen :class:`Plan`. The file holds only
deterministic data (no wall times, no host names), with keys sorted and floats written as their shortest
round-trip repr, so the same mission, planner, options and seed give a byte-identical file.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from flightsamp.control.dfl import DFLGains
from flightsamp.control.lee import LeeGains
from flightsamp.dynamics.params import DiffDriveParams, QuadrotorParams, UncertainParameters
from flightsamp.layout import DIFF_DRIVE_DESIRED, QUADROTOR_DESIRED
from flightsamp.trajectory import DesiredTrajectory, hold_last

FORMAT = "flightsamp-plan"
VERSION = 2
SUPPORTED_VERSIONS = (1, 2)


class PlanFileError(ValueError):
    """A plan file that cannot be read: the message is one line."""


@dataclass(frozen=True)
class PlanSegment:
    """One kinospline of the plan: ``kinospline.steer(start, goal, limits)`` cut by ``cuts`` in order.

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

    def spline(self):
        """The kinospline (a Dubins path for a diff-drive plan), recomputed."""
        from flightsamp.steering import kinospline

        if self.system == "diff_drive":
            from flightsamp.steering import dubins

            path = dubins.shortest_path(self.start, self.goal, float(self.limits[0]), float(self.limits[1]))
            for length_m, _ in self.cuts:
                path = path.truncated(length_m)
            return path  # sampled as planned: path.sample(dt, velocity="exact")
        sp = kinospline.steer(self.start, self.goal, self.limits)
        for t_cut, zero_jerk in self.cuts:
            sp = sp.truncated(t_cut, zero_jerk=zero_jerk)
        return sp.truncated(self.duration)

    def samples(self, dt_s: float) -> np.ndarray:
        """The desired rows this segment contributes, recomputed from :meth:`spline` at ``dt_s`` (the goal sample of a
        terminal segment is the plan's last row, not included)."""
        sp = self.spline()
        smp = sp.sample(dt_s, velocity="exact").samples if self.system == "diff_drive" else sp.sample(dt_s).samples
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
        from flightsamp.sensitivity.closed_loop import diff_drive_dfl, quadrotor_lee

        if self.system == "diff_drive":
            return diff_drive_dfl(uncertainty=self.uncertainty, nominal=self.params, gains=self.gains, integrator=self.integrator,
                                  substeps=self.substeps)

        return quadrotor_lee(uncertainty=self.uncertainty, nominal=self.params, gains=self.gains, integrator=self.integrator,
                             substeps=self.substeps)


# ------------------------------------------------------------------------------------------------ write
def _f(x) -> float:
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"non-finite number {x} in a plan")
    return x


def _arr(a) -> list:
    return np.asarray(a, dtype=float).tolist()


def plan_to_dict(result, problem, *, seed: int, mission_path: str | None = None) -> dict:
    """The JSON object of a solved :class:`PlanResult` (a quadrotor or a differential-drive plan)."""
    if not result.solved:
        raise ValueError("only a solved plan can be written")
    cl = problem.closed_loop
    m = problem.mission
    d = result.desired
    tb = result.tubes
    dd = m.system == "diff_drive"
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
    return {
        "format": FORMAT,
        "version": VERSION,
        "mission": {"name": m.name, "path": mission_path if mission_path is not None else problem.mission_path},
        "system": m.system,
        "planner": {"name": result.planner, "seed": int(seed), "options": _jsonable(result.options),
                    "objective": result.cost.get("objective_name")},
        "model": {
            "integrator": cl.integrator, "substeps": int(cl.substeps), "dt_s": _f(problem.dt_s),
            "nominal_parameters": nominal,
            "uncertainty": {"names": list(cl.uncertainty.names), "nominal": _arr(cl.uncertainty.nominal),
                            "delta": _arr(cl.uncertainty.delta)},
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
    }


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
    """Read a plan file; raises :class:`PlanFileError` (one line) when it is not a readable plan."""
    path = Path(path)
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise PlanFileError(f"{path}: cannot read a plan: {e}") from None
    try:
        return plan_from_dict(obj)
    except PlanFileError as e:
        raise PlanFileError(f"{path}: {e}") from None
    except (KeyError, TypeError, ValueError, IndexError) as e:
        raise PlanFileError(f"{path}: malformed plan: {type(e).__name__}: {e}") from None


def _cuts(g: dict, version: int, system: str = "quadrotor") -> tuple:
    """A segment's truncations ((duration s, zero_jerk), …): version 1 files cut exactly at ``duration_s``; a
    diff-drive segment's are ((length m, False), …)."""
    if version == 1:
        return ((float(g["duration_s"]), False),)
    cuts = g["cuts"]
    if not isinstance(cuts, list):
        raise PlanFileError("segments[].cuts: expected a list")
    if system == "diff_drive":
        return tuple((float(c["length_m"]), False) for c in cuts)
    out = []
    for c in cuts:
        z = c["zero_jerk"]
        if not isinstance(z, bool):
            raise PlanFileError(f"segments[].cuts[].zero_jerk: expected true or false, got {z!r}")
        out.append((float(c["duration_s"]), z))
    return tuple(out)


def plan_from_dict(obj: dict) -> Plan:
    if not isinstance(obj, dict) or obj.get("format") != FORMAT:
        raise PlanFileError(f"format: expected {FORMAT!r}")
    if obj.get("version") not in SUPPORTED_VERSIONS:
        raise PlanFileError(f"version: unsupported version {obj.get('version')!r} (this release reads {SUPPORTED_VERSIONS})")
    system = obj.get("system", "quadrotor")
    if system not in ("quadrotor", "diff_drive"):
        raise PlanFileError(f"system: expected 'quadrotor' or 'diff_drive', got {system!r}")
    dd = system == "diff_drive"
    if dd and obj["version"] < 2:
        raise PlanFileError("a diff-drive plan needs format version 2")
    mod = obj["model"]
    dt = float(mod["dt_s"])
    s = obj["samples"]
    pos, vel, acc = (np.asarray(s[k], dtype=float) for k in ("pos_m", "vel_m_s", "acc_m_s2"))
    if dd:
        desired = DesiredTrajectory.from_fields(dt, DIFF_DRIVE_DESIRED, pos=pos, vel=vel, acc=acc)
    else:
        yaw, yaw_rate = np.asarray(s["yaw_rad"], dtype=float), np.asarray(s["yaw_rate_rad_s"], dtype=float)
        desired = DesiredTrajectory.from_fields(dt, QUADROTOR_DESIRED, pos=pos, vel=vel, acc=acc, yaw=yaw, yaw_rate=yaw_rate)
    n = len(desired)
    arrays = {}
    n_q, n_u = (3, 2) if dd else (13, 4)
    for group, key, width in (("nominal", "q_n", n_q), ("nominal", "u_n", n_u), ("tubes", "r_q", n_q), ("tubes", "r_u", n_u)):
        a = np.asarray(obj[group][key], dtype=float)
        if a.shape != (n, width):
            raise PlanFileError(f"{group}.{key}: expected shape ({n}, {width}), got {a.shape}")
        a.setflags(write=False)
        arrays[key] = a
    unc = UncertainParameters(tuple(mod["uncertainty"]["names"]), np.asarray(mod["uncertainty"]["nominal"]),
                              np.asarray(mod["uncertainty"]["delta"]))
    segs = tuple(
        PlanSegment(np.asarray(g["start"], dtype=float), np.asarray(g["goal"], dtype=float), np.asarray(g["limits"], dtype=float),
                    float(g["duration_s"]), int(g["n_samples"]), float(g["t0_s"]), bool(g["terminal"]),
                    _cuts(g, int(obj["version"]), system), system)
        for g in obj["segments"]
    )
    if sum(g.n_samples for g in segs) != n:
        raise PlanFileError(f"segments: their samples add up to {sum(g.n_samples for g in segs)}, the plan has {n}")
    return Plan(
        version=int(obj["version"]), mission_name=obj["mission"]["name"], mission_path=obj["mission"]["path"], system=obj["system"],
        planner=obj["planner"]["name"], seed=int(obj["planner"]["seed"]), options=dict(obj["planner"]["options"]), dt_s=dt,
        integrator=mod["integrator"], substeps=int(mod["substeps"]),
        params=(DiffDriveParams if dd else QuadrotorParams)(**mod["nominal_parameters"]), uncertainty=unc,
        gains=(DFLGains(**{k: float(v) for k, v in mod["gains"].items()}) if dd else
               LeeGains(**{k: tuple(v) for k, v in mod["gains"].items()})), segments=segs, desired=desired,
        q_n=arrays["q_n"], u_n=arrays["u_n"], r_q=arrays["r_q"], r_u=arrays["r_u"], cost=dict(obj["cost"]),
        stats=dict(obj["stats"]), robust=bool(obj["robust"]),
    )
