"""Robust COBYLA (thesis §6.1.2.2; Powell 1994, through ``scipy.optimize.minimize(method="COBYLA")``).

Variables: offsets of the interior knot positions of every piece (m, see :mod:`flightsamp.optimize.knots`) and,
with ``optimize_gains``, the 12 gain factors (gain = factor × nominal, factors bounded to 50–150 % by
constraints). Objective: eq. 6.1 of the rebuilt candidate (10 × the initial cost when a steer fails).
Constraints (≥ 0): the input margin min(u_max − (u_n + r_u), (u_n − r_u) − u_min)/u_max (saturation, continuous)
and +1/−1 for the robust collision and bounds check. COBYLA is deterministic; it may end at an infeasible point,
so every evaluation that is cheaper than the best is robust-checked and the best robust one is returned.
One iteration = one evaluation of the objective.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

from flightsamp.control.lee import LeeGains
from flightsamp.optimize.base import LocalOptimizer
from flightsamp.optimize.knots import n_knots, plain_ok, rebuild


class _Stop(Exception):
    pass


class RobustCOBYLA(LocalOptimizer):
    """Parameters: ``rhobeg`` initial step (0.05: m for knots, fraction for gain factors), ``tol`` final step;
    and :class:`LocalOptimizer`'s."""

    name = "cobyla"

    def __init__(self, rhobeg: float = 0.05, tol: float = 1e-3, **kw):
        super().__init__(**kw)
        self.rhobeg, self.tol = float(rhobeg), float(tol)
        self._done = False

    def _setup(self) -> None:
        self._done = False
        self._cache = {}
        self._base = self.best.candidate
        self._nk = n_knots(self._base) if self.optimize_trajectory else 0
        self._k0 = self.problem.nominal_gains.vector()
        g0 = self._base.gains.vector() / self._k0
        self._x0 = np.concatenate([np.zeros(3 * self._nk), g0 if self.optimize_gains else []])
        lim = self.problem.problem.mission.input_limits
        self._umin = np.broadcast_to(np.asarray(lim.u_min, dtype=float), (4,))
        self._umax = np.broadcast_to(np.asarray(lim.u_max, dtype=float), (4,))

    def _finished(self) -> bool:
        return self._done

    def _eval(self, x):
        key = np.asarray(x, dtype=float).tobytes()
        if key in self._cache:
            return self._cache[key]
        if self.it > 1 and ((self.stop.max_iterations is not None and self.it >= self.stop.max_iterations)
                            or (self.stop.time_limit_s is not None and self.elapsed() >= self.stop.time_limit_s)):
            raise _Stop
        self.it += 1
        gains = LeeGains.from_vector(self._k0 * x[3 * self._nk :]) if self.optimize_gains else self._base.gains
        cand = rebuild(self.problem, self._base, x[: 3 * self._nk], gains) if self._nk else self._base.with_gains(gains)
        if cand is None or not plain_ok(self.problem, cand, self._base):
            out = (10.0 * self.initial_cost, -1.0, -1.0)
        else:
            (ev,) = self.evaluate([cand])
            t = ev.tubes
            margin = min(np.min(self._umax - (t.u_n + t.r_u)), np.min((t.u_n - t.r_u) - self._umin)) / float(self._umax.max())
            robust = self.problem.is_robust(ev)  # the constraint needs it for every point
            self.nrobust += 1
            if robust and ev.cost < self.best.cost:
                self.accept(ev)
            out = (ev.cost if np.isfinite(ev.cost) else 10.0 * self.initial_cost, float(margin) if np.isfinite(margin) else -1.0,
                   1.0 if robust else -1.0)
        self._cache[key] = out
        return out

    def _iterate(self) -> None:
        self.it -= 1  # the base loop counted one; evaluations count themselves
        cons = [{"type": "ineq", "fun": lambda x: self._eval(x)[1]}, {"type": "ineq", "fun": lambda x: self._eval(x)[2]}]
        if self.optimize_gains:
            lo, hi = self.gain_range
            n = 3 * self._nk
            cons.append({"type": "ineq", "fun": lambda x: np.concatenate([x[n:] - lo, hi - x[n:]])})
        maxfun = 10**6 if self.stop.max_iterations is None else max(self.stop.max_iterations, len(self._x0) + 2)
        try:
            minimize(lambda x: self._eval(x)[0], self._x0, method="COBYLA", constraints=cons,
                     options={"rhobeg": self.rhobeg, "tol": self.tol, "maxiter": maxfun})
        except _Stop:
            pass
        self._done = True
