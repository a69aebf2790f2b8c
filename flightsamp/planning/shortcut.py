"""SAShortcut (Algorithm 4.6) and the decoupled approach (LazySARRT* then SAShortcut, §4.2).

SAShortcut improves a robust plan for the sensitivity cost (eq. 4.2). Each iteration draws two times
t₁ < t₂ on the current best trajectory and builds a candidate: the trajectory up to t₁ (the segment holding t₁ is
truncated there with a zero-jerk cut), a kinospline from that cut's end state to q(t₂) (the shortcut), a kinospline
q(t₂) → the end of the segment holding t₂, then the remaining segments unchanged, so the candidate is continuous up
to the jerk. The two new pieces are checked plainly first (CollisionFree, line 6);
then the whole candidate is tracked by the closed loop from the root conditions (lines 10–12) and, if its cost
is lower, robustly checked (line 14) before it replaces the best. Robustness is therefore preserved: the output
is robust whenever the input is.

Stop: iterations, time, or no relative improvement of at least ``cost_convergence`` (1 %, §4.2.3) over
``patience`` consecutive iterations.
"""

from __future__ import annotations

import math
import time

import numpy as np

from flightsamp.planning.base import PhaseTimer, Planner, PlanStats, StopCondition, concatenate, cut_segment
from flightsamp.planning.costs import SensitivityCost


def _locate(segments, t: float):
    """(index, local time) of time ``t`` along the chain of segment durations."""
    acc = 0.0
    for i, s in enumerate(segments):
        if t < acc + s.duration or i == len(segments) - 1:
            return i, min(max(t - acc, 0.0), s.duration)
        acc += s.duration
    raise ValueError("empty path")


def _state_at(seg, t_local: float) -> np.ndarray:
    return np.ascontiguousarray(seg.spline.state(t_local)[:, :3])


class SAShortcut:
    """Robust sensitivity-aware shortcut of a robust plan.

    Parameters
    ----------
    problem : Problem
    cost : Cost (default: SensitivityCost, eq. 4.2)
    patience : iterations without an improvement of ``cost_convergence`` before stopping.
    min_gap_s : shortest t₂ − t₁ tried, s.
    """

    name = "sashortcut"

    def __init__(self, problem, cost=None, patience: int = 100, min_gap_s: float = 0.1):
        self.problem = problem
        self.cost = cost or SensitivityCost()
        self.patience = int(patience)
        self.min_gap_s = float(min_gap_s)

    def _evaluate(self, segments):
        p = self.problem
        with self.timer("tubes"):
            res = p.tubes(concatenate(segments), p.root_conditions, store_sensitivity=self.cost.needs_tubes)
        self.stats.tube_calls += 1
        with self.timer("cost"):
            if self.cost.needs_tubes:
                c = self.cost.edge(_Whole(p.dt_s), res)
            else:
                c = float(sum(s.duration for s in segments))
        return res, c

    def optimize(self, segments, rng: np.random.Generator, stop: StopCondition | None = None, stats: PlanStats | None = None):
        """(best segments, best cost, stats) starting from the robust chain ``segments``."""
        stop = stop or StopCondition(max_iterations=500, time_limit_s=60.0, cost_convergence=0.01)
        conv = 0.01 if stop.cost_convergence is None else stop.cost_convergence
        own = stats is None
        self.stats = PlanStats() if own else stats
        self.timer = PhaseTimer()
        t_start = time.perf_counter()
        p = self.problem
        best = list(segments)
        _, best_cost = self._evaluate(best)
        ref_cost, since = best_cost, 0
        it = 0
        while True:
            if stop.max_iterations is not None and it >= stop.max_iterations:
                break
            if stop.time_limit_s is not None and time.perf_counter() - t_start >= stop.time_limit_s:
                break
            if since >= self.patience:
                break
            it += 1
            since += 1
            total = sum(s.duration for s in best)
            with self.timer("sampling"):
                t1, t2 = np.sort(rng.uniform(0.0, total, 2))
            if t2 - t1 < self.min_gap_s:
                continue
            cand = self._candidate(best, t1, t2)
            if cand is None:
                continue
            res, c = self._evaluate(cand)
            if not c < best_cost:
                continue
            with self.timer("collision"):
                ok = p.robust_check(res).feasible
            self.stats.checks += 1
            if not ok:
                continue
            best, best_cost = cand, c
            self.stats.solutions += 1
            self.stats.cost_history.append((self.stats.iterations + it, time.perf_counter() - t_start, c))
            if ref_cost - c >= conv * abs(ref_cost):
                ref_cost, since = c, 0
        for k, v in self.timer.times.items():
            self.stats.phase_times_s[k] = self.stats.phase_times_s.get(k, 0.0) + v
        self.stats.extra["shortcut_iterations"] = it
        if own:
            self.stats.iterations = it
        self.stats.extra["shortcut_time_s"] = time.perf_counter() - t_start
        return best, best_cost, self.stats

    def _candidate(self, segs, t1, t2):
        p = self.problem
        i, l1 = _locate(segs, t1)
        j, l2 = _locate(segs, t2)
        # the path up to t1 ends with a zero-jerk cut and the shortcut starts from that cut's end (jerk-continuous)
        with self.timer("steer"):
            head = cut_segment(segs[i], l1, p.dt_s) if l1 > 1e-9 else None
        q1 = _state_at(segs[i], l1) if head is None else np.ascontiguousarray(head.end_state)
        q2 = _state_at(segs[j], l2)
        last = j == len(segs) - 1
        end = p.goal if last else segs[j].end_state
        if segs[j].duration - l2 < 1e-6:
            return None
        with self.timer("steer"):
            short = p.steer(q1, q2, truncate=False)
            rest = None if short is None else p.steer(q2, end, truncate=False, terminal=last)
        if rest is None or rest.terminal != last:
            return None
        if not self.cost.needs_tubes and not short.duration + rest.duration < (t2 - t1) + (segs[j].duration - l2) - 1e-9:
            return None
        with self.timer("collision"):
            ok = p.plain_check(short.desired).feasible and p.plain_check(rest.desired).feasible
        self.stats.checks += 2
        if not ok:
            return None
        out = list(segs[:i])
        if head is not None:
            out.append(head)
        out.append(short)
        out.append(rest)
        out.extend(segs[j + 1 :])
        return out


class _Whole:
    """Stand-in segment for the cost of a whole trajectory (only dt is read)."""

    def __init__(self, dt):
        self.desired = type("D", (), {"dt_s": dt})()


class Decoupled(Planner):
    """The decoupled approach (§4.2): LazySARRT* (duration) for a robust near time-optimal plan, then SAShortcut
    on the sensitivity cost. The stop condition applies to LazySARRT*; the shortcut has its own
    (``shortcut_iterations``, ``shortcut_time_limit_s``, ``shortcut_convergence``, ``patience``).

    Defaults: 1 % convergence over ``patience`` = 500 iterations, at most 3000 iterations. Measured on the window
    (6 seeds, RK4 tubes): the mean sensitivity cost is 13 % above the best-known robust cost with (600, 100), 7.7 % with
    (2000, 300) and 6.5 % with (3000, 500), for 2–4× the shortcut time (≈ 6 s CPU per plan)."""

    name = "decoupled"
    robust = True
    optimal = True

    @classmethod
    def default_options(cls) -> dict:
        return {"goal_bias": None, "k_nearest": None, "goal_connection": True, "steer_cache": 20000, "shortcut_iterations": 3000,
                "shortcut_time_limit_s": 60.0, "shortcut_convergence": 0.01, "patience": 500}

    def __init__(self, problem, cost=None, **options):
        super().__init__(problem, cost if cost is not None else SensitivityCost(), **options)

    def _solve(self, rng, stop):
        from flightsamp.planning.costs import DurationCost
        from flightsamp.planning.lazy import LazySARRTStar

        o = self.options
        lazy = LazySARRTStar(self.problem, DurationCost(), goal_bias=o["goal_bias"], k_nearest=o["k_nearest"],
                             goal_connection=o["goal_connection"], steer_cache=o["steer_cache"])
        first = lazy.solve(rng, stop)
        self.stats = first.stats
        self.stats.extra["lazy_time_s"] = first.stats.wall_time_s
        self.stats.extra["lazy_duration_s"] = first.cost.get("duration_s", math.nan) if first.solved else None
        self.stats.extra["lazy_sensitivity_m2s"] = first.cost.get("sensitivity_m2s", math.nan) if first.solved else None
        if not first.solved:
            return None, f"decoupled: LazySARRT* found no robust path ({first.message})"
        sc = SAShortcut(self.problem, self.cost, patience=o["patience"])
        t_sc = o["shortcut_time_limit_s"]
        if stop.time_limit_s is not None:  # the whole run respects the time limit: the shortcut gets what is left
            left = max(stop.time_limit_s - self.elapsed(), 0.0)
            t_sc = left if t_sc is None else min(t_sc, left)
        if t_sc is not None and t_sc <= 0.0:
            self.stats.extra["shortcut_iterations"] = 0
            return list(first.segments), "decoupled: LazySARRT* used the whole time limit, no SAShortcut"
        segs, c, st = sc.optimize(list(first.segments), rng,
                                  StopCondition(o["shortcut_iterations"], t_sc, o["shortcut_convergence"]), self.stats)
        self.timer.times.update({k: v for k, v in st.phase_times_s.items()})
        return segs, f"decoupled: LazySARRT* then {st.extra['shortcut_iterations']} SAShortcut iterations"
