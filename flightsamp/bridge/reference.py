"""The plan as a function of time: exact kinospline evaluation, nominal states and tubes.

:class:`FlightPlan` holds what the bridge needs from a plan file (:func:`flightsamp.planning.plan_file.load_plan`)
or from kinosplines built in code: the segments (each evaluated exactly at any time, not interpolated between
samples), the sampled desired trajectory, the nominal states q_n and tube radii r_q on the sample grid, the
controller gains and the nominal parameters the tubes were computed for, the input limits and the geofence.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field

import numpy as np

from flightsamp.control.lee import LeeGains
from flightsamp.dynamics.params import QuadrotorParams
from flightsamp.layout import QUADROTOR_DESIRED
from flightsamp.trajectory import DesiredTrajectory


@dataclass(frozen=True)
class FlightPlan:
    """A plan ready to fly.

    Attributes
    ----------
    splines : tuple of kinosplines (``.duration``, ``.evaluate(t)`` → (n, 4 axes, ≥3 derivatives)), in order.
    t0_s : (S,) start time of each spline, s (plan time, 0 at the first sample).
    desired : DesiredTrajectory   the sampled desired states (QUADROTOR_DESIRED, world ENU).
    q_n, r_q : (N, 13) or None     nominal states and tube radii on the sample grid.
    gains : LeeGains;  params : QuadrotorParams (p_n)
    u_min, u_max : (4,) input limits, (rad/s)².
    bounds_min_m, bounds_max_m : (3,) or None   geofence (mission bounds), world ENU.
    name : str   the mission's name.
    mission_path : str   the mission file the plan was made for ("" when unknown or built in code).
    mission : Mission or None   that file as loaded (its arena for the log's scene).
    mission_sha256 : str   SHA-256 (hex) of the mission file's bytes as read when the plan was loaded ("" when no file).
    content_hash : str   the plan file's content hash (:func:`flightsamp.planning.plan_file.content_hash`), "" when the
                         plan was built in code.
    """

    splines: tuple
    t0_s: np.ndarray
    desired: DesiredTrajectory
    q_n: np.ndarray | None = None
    r_q: np.ndarray | None = None
    gains: LeeGains = field(default_factory=LeeGains)
    params: QuadrotorParams = field(default_factory=QuadrotorParams)
    u_min: np.ndarray = field(default_factory=lambda: np.zeros(4))
    u_max: np.ndarray = field(default_factory=lambda: np.full(4, 10000.0))
    bounds_min_m: np.ndarray | None = None
    bounds_max_m: np.ndarray | None = None
    name: str = "plan"
    content_hash: str = ""
    mission_path: str = ""
    mission: object = None
    mission_sha256: str = ""

    @property
    def duration_s(self) -> float:
        return float(self.t0_s[-1] + self.splines[-1].duration) if self.splines else self.desired.duration_s

    def reference(self, t: float) -> np.ndarray:
        """The desired state (11, QUADROTOR_DESIRED) at plan time ``t``, exact; before 0 the start, after the end the
        last position at rest."""
        if not self.splines:
            return self.desired.samples[min(max(int(round(t / self.desired.dt_s)), 0), len(self.desired) - 1)].copy()
        if t <= 0.0:
            j, tau = 0, 0.0
        else:
            j = int(np.searchsorted(self.t0_s, t, side="right")) - 1
            tau = t - self.t0_s[j]
            if tau >= self.splines[j].duration:
                if j == len(self.splines) - 1:
                    e = self.splines[j].evaluate(np.array([self.splines[j].duration]))[0]
                    q = np.zeros(QUADROTOR_DESIRED.size)
                    q[0:3] = e[:3, 0]
                    q[9] = e[3, 0]
                    return q
                tau = self.splines[j].duration
        e = self.splines[j].evaluate(np.array([tau]))[0]
        return np.array([*e[:3, 0], *e[:3, 1], *e[:3, 2], e[3, 0], e[3, 1]])

    def tube_at(self, t: float) -> tuple[np.ndarray, np.ndarray] | None:
        """(nominal position (3,), position radius (3,)) at plan time t (linear interpolation; held after the end)."""
        if self.q_n is None or self.r_q is None:
            return None
        ts = self.desired.time_s
        pos = np.array([np.interp(t, ts, self.q_n[:, i]) for i in range(3)])
        r = np.array([np.interp(t, ts, self.r_q[:, i]) for i in range(3)])
        return pos, r

    def hash(self) -> str:
        """The plan's hash (printed by preflight, logged as ``plan_hash``): the plan file's content hash, the one
        ``flightsamp validate`` and ``review`` print; for a plan built in code, a hash of its samples, tubes and gains."""
        if self.content_hash:
            return self.content_hash
        h = hashlib.sha256(np.ascontiguousarray(self.desired.samples).tobytes())
        for a in (self.q_n, self.r_q):
            if a is not None:
                h.update(np.ascontiguousarray(a).tobytes())
        h.update(json.dumps(self.gains.vector().tolist()).encode())
        return h.hexdigest()[:16]

    # -------------------------------------------------------------- constructors
    @classmethod
    def from_plan(cls, plan, mission=None, mission_path: str = "", mission_sha256: str = "") -> FlightPlan:
        """From a loaded plan file (:class:`~flightsamp.planning.plan_file.Plan`); ``mission`` adds the geofence;
        ``mission_path``: where its file was found (default: the plan's own reference); ``mission_sha256``: the hash
        of that file's bytes."""
        splines = tuple(s.spline() for s in plan.segments)
        t0 = np.array([s.t0_s for s in plan.segments], dtype=float)
        bmin = bmax = None
        if mission is not None:
            bmin, bmax = np.asarray(mission.world.bounds_min_m, float), np.asarray(mission.world.bounds_max_m, float)
        u_min, u_max = getattr(plan, "u_min", None), getattr(plan, "u_max", None)
        u_min = np.zeros(4) if u_min is None else np.asarray(u_min, float)
        u_max = np.full(4, 1e4) if u_max is None else np.asarray(u_max, float)
        return cls(splines, t0, plan.desired, np.asarray(plan.q_n), np.asarray(plan.r_q), plan.gains, plan.params, u_min=u_min, u_max=u_max,
                   bounds_min_m=bmin, bounds_max_m=bmax, name=plan.mission_name, content_hash=getattr(plan, "content_hash", ""),
                   mission_path=mission_path or getattr(plan, "mission_path", "") or "", mission=mission,
                   mission_sha256=mission_sha256)

    @classmethod
    def from_splines(cls, splines, dt_s: float, *, params: QuadrotorParams | None = None, gains: LeeGains | None = None,
                     uncertainty=None, with_tubes: bool = True, **kw) -> FlightPlan:
        """From kinosplines flown one after the other, sampled every ``dt_s``; tubes from the core engine (RK4)."""
        params = params or QuadrotorParams()
        gains = gains or LeeGains()
        splines = tuple(splines)
        t0 = np.cumsum([0.0] + [s.duration for s in splines[:-1]])
        total = float(t0[-1] + splines[-1].duration)
        n = int(np.floor(total / dt_s + 1e-9)) + 1
        tmp = cls(splines, t0, DesiredTrajectory(np.zeros((1, QUADROTOR_DESIRED.size)), dt_s))
        samples = np.array([tmp.reference(k * dt_s) for k in range(n)])
        desired = DesiredTrajectory(samples, dt_s)
        q_n = r_q = None
        if with_tubes:
            from flightsamp.dynamics.params import chapter6_uncertainty
            from flightsamp.systems.quadrotor import quadrotor_lee

            cl = quadrotor_lee(uncertainty or chapter6_uncertainty(params), params, gains, integrator="rk4", substeps=2)
            res = cl.tubes(desired)
            q_n, r_q = res.q_n, res.r_q
        return cls(splines, t0, desired, q_n, r_q, gains, params, **kw)


def load_flight_plan(path, mission=None) -> FlightPlan:
    """A plan file as a :class:`FlightPlan`; the mission (its bounds: the geofence) is loaded from the plan's path when
    ``mission`` is None and the file exists. The mission file is read once: the bytes parsed are the bytes hashed
    (:attr:`FlightPlan.mission_sha256`)."""
    from pathlib import Path

    from flightsamp.planning.plan_file import load_plan
    from flightsamp.worlds.mission import loadb_mission, read_mission_bytes

    plan = load_plan(path)
    found, sha = "", ""
    if plan.mission_path and Path(plan.mission_path).is_file():
        found = str(Path(plan.mission_path).resolve())
        data = read_mission_bytes(found)
        sha = hashlib.sha256(data).hexdigest()
        if mission is None:
            mission = loadb_mission(data, source=found, base_dir=Path(found).parent, check_collisions=False)
    return FlightPlan.from_plan(plan, mission, mission_path=found, mission_sha256=sha)
