"""SAShortcut (Algorithm 4.6) and the decoupled approach (LazySARRT* then SAShortcut, §4.2).

SAShortcut improves a robust plan for the sensitivity cost (eq. 4.2). Each iteration draws two times
t₁ < t₂ uniformly on the current best trajectory (SampleOnTraj, line 4) and builds a candidate through q(t₁) and
q(t₂), continuous up to the jerk:

* head, the part before q(t₁): either the current trajectory up to t₁ (the segment holding t₁ truncated there with a
  zero-jerk cut, the shortcut then starting from that cut's end state), or one kinospline from the start to q(t₁)
  (Algorithm 4.6 line 7, Steer(q_init, q₁));
* the shortcut, a kinospline to q(t₂) (line 5);
* tail, the part after q(t₂): either a kinospline q(t₂) → the end of the segment holding t₂ followed by the remaining
  segments unchanged, or one kinospline q(t₂) → goal (line 8, Steer(q₂, q_goal)).

Each of head and tail is re-steered with probability ``resteer`` (default 0.5) and kept otherwise. Algorithm 4.6 as
written re-steers both (``resteer=1``); keeping them (``resteer=0``) is the classic shortcut of [GO07], which only
replaces the piece between the two states. The classic one is local: it must meet the current trajectory's velocity
and acceleration at both states and stalls on the window in a detour of the LazySARRT* path (mean cost 18 % above
the best known over 6 seeds); re-steering the ends lets a candidate leave it (1.9 %, measured in docs/plans.md), and
the mixture beats both pure forms (``resteer`` 1: 2.4 %, 0.25: 2.2 %, 0.5: 1.9 % against the best of each run).

The new pieces are checked plainly first (CollisionFree, line 6); then the whole candidate is tracked by the closed
loop from the root conditions (lines 10–12) and, if its cost is lower, robustly checked (line 14) before it replaces
the best. Robustness is therefore preserved: the output is robust whenever the input is.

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
    resteer : probability that the head (tail) of a candidate is one kinospline from the start to q(t₁) (from q(t₂) to
        the goal) instead of the current trajectory (module docstring); 0 is the classic shortcut, 1 Algorithm 4.6.
    """

    name = "sashortcut"

    def __init__(self, problem, cost=None, patience: int = 100, min_gap_s: float = 0.1, resteer: float = 0.5):
        self.problem = problem
        self.cost = cost or SensitivityCost()
        self.patience = int(patience)
        self.min_gap_s = float(min_gap_s)
        if not 0.0 <= resteer <= 1.0:
            raise ValueError(f"resteer must be a probability in [0, 1], got {resteer}")
        self.resteer = float(resteer)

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
            head_steer = tail_steer = False
            if self.resteer > 0.0:
                with self.timer("sampling"):
                    head_steer, tail_steer = (rng.random(2) < self.resteer).tolist()
            cand = self._candidate(best, t1, t2, head_steer, tail_steer)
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
        self.shortcut_time_s = time.perf_counter() - t_start  # not in stats.extra: plan files store its counts only
        return best, best_cost, self.stats

    def _candidate(self, segs, t1, t2, head_steer: bool = False, tail_steer: bool = False):
        """The candidate path through q(t₁) and q(t₂); None when a piece cannot be steered or is not collision-free.

        head: the path up to t₁ (``head_steer`` False: the segment holding t₁ cut there with a zero-jerk cut, the
        shortcut starting from that cut's end state) or one kinospline start → q(t₁) (True: Algorithm 4.6 line 7).
        tail: a kinospline q(t₂) → the end of the segment holding t₂ then the remaining segments (False), or one
        kinospline q(t₂) → goal (True: line 8). Every piece starts and ends at zero jerk or continues a zero-jerk cut,
        so the candidate is continuous up to the jerk."""
        p = self.problem
        i, l1 = _locate(segs, t1)
        j, l2 = _locate(segs, t2)
        last = j == len(segs) - 1
        if segs[j].duration - l2 < 1e-6:
            return None
        head = []
        if head_steer and (i > 0 or l1 > 1e-9):
            q1 = _state_at(segs[i], l1)
            with self.timer("steer"):
                first = p.steer(p.start, q1, truncate=False)
            if first is None:
                return None
            head = [first]
        else:
            # the path up to t1 ends with a zero-jerk cut and the shortcut starts from that cut's end (jerk-continuous)
            with self.timer("steer"):
                cut = cut_segment(segs[i], l1, p.dt_s) if l1 > 1e-9 else None
            q1 = _state_at(segs[i], l1) if cut is None else np.ascontiguousarray(cut.end_state)
            head = list(segs[:i]) + ([cut] if cut is not None else [])
        q2 = _state_at(segs[j], l2)
        tail_steer = tail_steer and not last
        end = p.goal if (last or tail_steer) else segs[j].end_state
        with self.timer("steer"):
            short = p.steer(q1, q2, truncate=False)
            rest = None if short is None else p.steer(q2, end, truncate=False, terminal=last or tail_steer)
        if rest is None or rest.terminal != (last or tail_steer):
            return None
        tail = [] if tail_steer else list(segs[j + 1 :])
        if not self.cost.needs_tubes:
            old = float(sum(s.duration for s in segs))
            new = float(sum(s.duration for s in head)) + short.duration + rest.duration + float(sum(s.duration for s in tail))
            if not new < old - 1e-9:
                return None
        new_pieces = ([head[0]] if head_steer and head else []) + [short, rest]
        with self.timer("collision"):
            ok = all(p.plain_check(s.desired).feasible for s in new_pieces)
        self.stats.checks += len(new_pieces)
        if not ok:
            return None
        return head + [short, rest] + tail


class _Whole:
    """Stand-in segment for the cost of a whole trajectory (only dt is read)."""

    def __init__(self, dt):
        self.desired = type("D", (), {"dt_s": dt})()


class Decoupled(Planner):
    """The decoupled approach (§4.2): LazySARRT* (duration) for a robust near time-optimal plan, then SAShortcut
    on the sensitivity cost. The stop condition applies to LazySARRT*; the shortcut has its own
    (``shortcut_iterations``, ``shortcut_time_limit_s``, ``shortcut_convergence``, ``patience``).

    Defaults: 1 % convergence over ``patience`` = 500 iterations, at most 3000 iterations, ``resteer`` = 0.5 (each end
    of a candidate re-steered from the start / to the goal with probability 0.5, see :class:`SAShortcut`). Measured on
    the window (6 seeds, RK4 tubes, ``tools/bench/planners.py --only decoupled``): the mean sensitivity cost is 2.1 %
    above the best-known robust cost (≈ 6.7 s CPU per plan); with the classic shortcut (``resteer`` 0) it was 18 %
    (seed 3 stalled at +52 % in a detour of the LazySARRT* path)."""

    name = "decoupled"
    robust = True
    optimal = True

    @classmethod
    def default_options(cls) -> dict:
        return {"goal_bias": None, "k_nearest": None, "goal_connection": True, "steer_cache": 20000, "shortcut_iterations": 3000,
                "shortcut_time_limit_s": 60.0, "shortcut_convergence": 0.01, "patience": 500, "resteer": 0.5}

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
        self.lazy_time_s = first.stats.wall_time_s  # times stay out of stats.extra (plan files: same seed, same bytes)
        self.stats.extra["lazy_duration_s"] = first.cost.get("duration_s", math.nan) if first.solved else None
        self.stats.extra["lazy_sensitivity_m2s"] = first.cost.get("sensitivity_m2s", math.nan) if first.solved else None
        if not first.solved:
            return None, f"decoupled: LazySARRT* found no robust path ({first.message})"
        sc = SAShortcut(self.problem, self.cost, patience=o["patience"], resteer=o["resteer"])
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
