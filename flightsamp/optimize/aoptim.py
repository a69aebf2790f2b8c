"""Robust and accuracy optimisation (thesis Algorithm 6.1, §6.1, §6.3.2).

1. :func:`plan_list_d` plans robustly between successive ``list_d`` states (lines 2–3). Piece k is planned from the
   sensitivity conditions S_F at the end of pieces 0 … k−1 (a :class:`ChainedProblem`), so the tubes of the
   concatenation from the root are exactly the tubes the pieces were checked with. The goal sample a planner
   appends to its last segment is dropped for every piece but the last: the next piece starts on that state.
2. :func:`aoptim` optimises the concatenation locally for eq. 6.1 at the ``list_d`` states (line 4) with a
   :class:`~flightsamp.optimize.base.LocalOptimizer`; every accepted candidate is robust.
3. :func:`to_plan_result` turns the result into a :class:`~flightsamp.planning.base.PlanResult` (and the problem
   whose closed loop carries the optimised gains) for ``write_plan``.

The thesis plans the pieces with DeepSARRT*; without learned tubes we use an exact-tube robust planner (SARRT by
default). Targets (which ``list_d`` states enter L): the rings when the mission has any (§6.3.2: "minimizing the
uncertainty at the location of the two rings"), otherwise every state after the start (whose radius is 0).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from flightsamp.optimize.base import AccuracyCost, AccuracyProblem, Candidate, OptimizeStop
from flightsamp.optimize.registry import optimizer_class
from flightsamp.planning.base import Problem, StopCondition, concatenate, finish_result
from flightsamp.sensitivity.closed_loop import DEFAULT_INTEGRATOR


@dataclasses.dataclass(eq=False)
class ChainedProblem(Problem):
    """A :class:`Problem` whose root conditions are given (S_F of the trajectory so far) instead of the start at rest."""

    initial: object = None

    @property
    def root_conditions(self):
        return self.initial if self.initial is not None else super().root_conditions


def base_problem(mission, *, integrator: str = DEFAULT_INTEGRATOR, substeps: int = 1, mission_path: str = "",
                 bounds_margin_m: float = 0.0, **overrides) -> Problem:
    """The planning problem of ``list_d[0] → list_d[-1]`` (one checker for every piece).

    ``bounds_margin_m`` widens the world bounds (a mission whose start lies on a bound, as ring_catching's
    x = −2.5 m, has no robust plan: any tube around the start leaves the bounds).
    """
    m = mission
    if bounds_margin_m:
        w = dataclasses.replace(m.world, bounds_min_m=tuple(np.asarray(m.world.bounds_min_m) - bounds_margin_m),
                                bounds_max_m=tuple(np.asarray(m.world.bounds_max_m) + bounds_margin_m))
        m = dataclasses.replace(m, world=w)
    two = dataclasses.replace(m, list_d=(m.list_d[0], m.list_d[-1]))
    return Problem.from_mission(two, integrator=integrator, substeps=substeps, mission_path=mission_path, **overrides)


@dataclasses.dataclass
class ListPlan:
    """Output of :func:`plan_list_d`: the robust concatenation (``candidate``), per-piece planner results, times."""

    candidate: Candidate | None
    results: list
    time_s: float
    message: str

    @property
    def solved(self) -> bool:
        return self.candidate is not None


def plan_list_d(problem: Problem, list_d, planner_cls, rng: np.random.Generator, stop: StopCondition, cost=None,
                options: dict | None = None, **piece_overrides) -> ListPlan:
    """Algorithm 6.1 lines 1–3: plan each ``list_d[k] → list_d[k+1]`` (Waypoints) robustly from the conditions reached
    so far. ``stop`` applies to each piece; ``piece_overrides`` set Problem attributes of the pieces."""
    t0 = time.perf_counter()
    states = [problem.space.state_of_waypoint(w) for w in list_d]
    segments, pieces, results = [], [], []
    cond = problem.root_conditions
    for k in range(len(states) - 1):
        last = k == len(states) - 2
        sub = ChainedProblem(**{f.name: getattr(problem, f.name) for f in dataclasses.fields(Problem)}, initial=cond)
        sub.start, sub.goal = states[k], states[k + 1]
        for key, v in piece_overrides.items():
            setattr(sub, key, v)
        res = planner_cls(sub, cost=cost, **(options or {})).solve(rng, stop)
        results.append(res)
        if not res.solved:
            return ListPlan(None, results, time.perf_counter() - t0,
                            f"piece {k} ({list_d[k].label} -> {list_d[k + 1].label}): {res.message}")
        segs = list(res.segments)
        if not last and segs[-1].terminal:
            segs[-1] = problem.without_goal_sample(segs[-1])
        segments += segs
        pieces.append(len(segs))
        cond = problem.closed_loop.tubes(concatenate(segments), problem.root_conditions).final
    cand = Candidate(tuple(segments), tuple(pieces), problem.closed_loop.gains)
    return ListPlan(cand, results, time.perf_counter() - t0, f"{len(pieces)} robust pieces by {planner_cls.name}")


def default_targets(mission) -> tuple:
    """Indices of the ``list_d`` states in L: the rings if any, else every state after the start."""
    rings = tuple(i for i, w in enumerate(mission.list_d) if w.ring is not None)
    return rings or tuple(range(1, len(mission.list_d)))


def default_cost(mission, targets=None) -> AccuracyCost:
    """Eq. 6.1 on the perch tip for a mission whose targets are rings (the ring task minimises "the uncertainty on the
    position of the perch end-effector", Fig. 6.9b, §6.3.2): at each ring the tip's worst-case error in the ring plane
    (nominal offset from the centre plus tube radius, lateral and vertical), the offset at a ring taken with the rings
    caught before it on the perch (their mass range, :attr:`~flightsamp.optimize.base.AccuracyCost.payloads`);
    otherwise on the position, attitude and angular-velocity radii (§6.2.4)."""
    targets = default_targets(mission) if targets is None else tuple(targets)
    perch = mission.robot.perch if mission.system_info.supports_perch else None
    rings = [mission.list_d[t].ring for t in targets]
    if perch is not None and rings and all(r is not None for r in rings):
        planes = tuple((tuple(mission.ring(r).center_m.tolist()), tuple(mission.ring(r).normal.tolist())) for r in rings)
        payloads = tuple(tuple(float(v) for v in mission.ring(r).mass_kg) for r in rings)
        return AccuracyCost(interest=("tip",), tip_body_m=tuple(float(v) for v in perch.tip_body_m), tip_targets=planes,
                            payloads=payloads)
    return AccuracyCost()


def accuracy_problem(problem: Problem, mission, cost: AccuracyCost | None = None, targets=None) -> AccuracyProblem:
    targets = default_targets(mission) if targets is None else tuple(targets)
    return AccuracyProblem(problem, problem.root_conditions, targets, cost or default_cost(mission, targets))


def aoptim(problem: Problem, mission, optimizer, start: Candidate, rng: np.random.Generator,
           stop: OptimizeStop | None = None, cost: AccuracyCost | None = None, targets=None):
    """Algorithm 6.1 line 4: (LocalResult, AccuracyProblem) of ``optimizer`` from the robust ``start``."""
    ap = accuracy_problem(problem, mission, cost, targets)
    return optimizer.minimize(ap, start, rng, stop), ap


def to_plan_result(problem: Problem, candidate: Candidate, name: str, message: str, stats, options: dict):
    """(PlanResult, problem with the candidate's gains) of an optimised candidate, for ``write_plan``."""
    from flightsamp.planning.costs import DurationCost

    p = dataclasses.replace(problem, closed_loop=problem.closed_loop.with_options(gains=candidate.gains))
    res = finish_result(p, name, list(candidate.segments), message, stats, DurationCost(), options)
    return res, p


def plan_and_optimize(mission, planner_cls, rng: np.random.Generator, stop: StopCondition, *, cost=None,
                      options: dict | None = None, optimize: str = "shortcut", optimize_gains: bool = False,
                      optimize_stop: OptimizeStop | None = None, integrator: str = DEFAULT_INTEGRATOR, mission_path: str = "",
                      bounds_margin_m: float = 0.0, **piece_overrides):
    """Algorithm 6.1 end to end: (PlanResult, problem for ``write_plan``, LocalResult or None).

    ``optimize``: an ``"accuracy"`` optimiser of :mod:`flightsamp.optimize.registry`; ``"none"`` only plans and
    concatenates. The problem (and its pybullet world) is the caller's to close.
    """
    problem = base_problem(mission, integrator=integrator, mission_path=mission_path, bounds_margin_m=bounds_margin_m)
    lp = plan_list_d(problem, mission.list_d, planner_cls, rng, stop, cost=cost, options=options, **piece_overrides)
    from flightsamp.planning.base import PlanStats

    stats = PlanStats()
    for r in lp.results:
        for k in ("iterations", "tube_calls", "checks", "solutions"):
            setattr(stats, k, getattr(stats, k) + getattr(r.stats, k))
    stats.extra["pieces"] = len(lp.results)
    stats.wall_time_s = lp.time_s
    if not lp.solved:
        return finish_result(problem, planner_cls.name, None, lp.message, stats, cost, options or {}), problem, None
    cand, local = lp.candidate, None
    ap = accuracy_problem(problem, mission)
    stats.extra["accuracy_cost_initial"] = ap.evaluate([cand])[0].cost
    name = planner_cls.name
    if optimize != "none":
        opt = optimizer_class(optimize, "accuracy")(optimize_gains=optimize_gains)
        local = opt.minimize(ap, cand, rng, optimize_stop)
        cand = local.candidate
        stats.extra.update({"optimizer": optimize, "optimize_gains": bool(optimize_gains),
                            "optimizer_iterations": int(local.nit), "optimizer_accepted": int(local.naccepted),
                            "accuracy_cost": float(local.fun)})
        name = f"{name}+{optimize}"
    msg = lp.message + ("" if local is None else f"; {local.message}")
    if local is not None and not local.success:  # e.g. no candidate robust with the caught rings on the perch
        return finish_result(problem, name, None, msg, stats, cost, options or {}), problem, local
    res, p = to_plan_result(problem, cand, name, msg, stats, {**(options or {}), "optimize": optimize,
                                                                "optimize_gains": bool(optimize_gains)})
    return res, p, local
