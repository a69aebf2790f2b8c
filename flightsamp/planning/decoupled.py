"""The decoupled approach (§4.2): LazySARRT* for a robust near time-optimal plan, then SAShortcut
(:class:`flightsamp.optimize.shortcut.SAShortcut`, Algorithm 4.6) on the sensitivity cost (eq. 4.2)."""

from __future__ import annotations

import math

from flightsamp.optimize.base import OptimizeStop
from flightsamp.optimize.shortcut import SAShortcut, SensitivityProblem
from flightsamp.planning.base import Planner
from flightsamp.planning.costs import SensitivityCost


class Decoupled(Planner):
    """The decoupled approach (§4.2): LazySARRT* (duration) for a robust near time-optimal plan, then SAShortcut
    on the sensitivity cost. The stop condition applies to LazySARRT*; the shortcut has its own
    (``shortcut_iterations``, ``shortcut_time_limit_s``, ``shortcut_convergence``, ``patience``).

    Defaults: 1 % convergence over ``patience`` = 500 iterations, at most 3000 iterations, ``resteer`` = 0.5 (each end
    of a candidate re-steered from the start / to the goal with probability 0.5, see :class:`SAShortcut`);
    ``tools/bench/planners.py --only decoupled`` measures the result against the best-known robust cost."""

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
        sc = SAShortcut(resteer=o["resteer"])
        t_sc = o["shortcut_time_limit_s"]
        if stop.time_limit_s is not None:  # the whole run respects the time limit: the shortcut gets what is left
            left = max(stop.time_limit_s - self.elapsed(), 0.0)
            t_sc = left if t_sc is None else min(t_sc, left)
        if t_sc is not None and t_sc <= 0.0:
            self.stats.extra["shortcut_iterations"] = 0
            return list(first.segments), "decoupled: LazySARRT* used the whole time limit, no SAShortcut"
        conv = 0.01 if o["shortcut_convergence"] is None else o["shortcut_convergence"]
        sp = SensitivityProblem(self.problem, self.cost)
        res = sc.minimize(sp, sp.candidate(first.segments), rng,
                          OptimizeStop(o["shortcut_iterations"], t_sc, conv, int(o["patience"])), self.stats)
        self.timer.times.update({k: v for k, v in res.stats.phase_times_s.items()})
        return list(res.candidate.segments), f"decoupled: LazySARRT* then {res.nit} SAShortcut iterations"
