"""Tube backends: where a planner gets the tubes of one edge from its parent's conditions (thesis §6.1.1, Alg. 6.2).

A :class:`TubeBackend` works in the two steps of Algorithm 6.2: :meth:`TubeBackend.predict` (line 7: r_q, r_u, u and
the final conditions) and :meth:`TubeBackend.nominal` (line 9: the nominal states q_n of the closed loop, controller
on p_n). Both are bound to one :class:`~flightsamp.sensitivity.closed_loop.ClosedLoop` and NumPy only.

- :class:`ExactTubes` — the exact engine (:meth:`ClosedLoop.tubes`: one solve gives everything; the conditions are
  the :class:`~flightsamp.sensitivity.closed_loop.SensitivityConditions` S_F).
- :class:`LearnedTubes` — the GRU of chapter 5 (:class:`~flightsamp.learning.backend.LearnedTubeBackend`, NumPy
  inference); the conditions are :class:`DeepConditions` (hidden state h and nominal plant state); the nominal states
  come from a closed-loop simulation without sensitivities (inputs recomputed in closed loop, not the predicted ones).

Units: r_pos in m (world ENU position axes of the closed loop's state layout), r_u and u in the closed loop's input
units (rotor thrusts N for the quadrotor). :func:`make_backend` picks one by name (``"exact"`` or ``"learned"``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from flightsamp.sensitivity.closed_loop import SensitivityConditions
from flightsamp.trajectory import DesiredTrajectory


@dataclass(frozen=True)
class EdgeTubes:
    """Tubes of one edge: r_pos (N, n_pos) m, r_u (N, n_u), u (N, n_u) and the conditions at its end (``final``)."""

    r_pos: np.ndarray
    r_u: np.ndarray
    u: np.ndarray
    final: object
    q_n: np.ndarray | None = None  # set when the backend already has the nominal states (exact)


@dataclass(frozen=True)
class DeepConditions:
    """Conditions of a learned-tube node: GRU hidden state h (float32) and the nominal plant state q (n_q,)."""

    hidden: np.ndarray
    state: np.ndarray


class TubeBackend(ABC):
    """Tubes of one edge of a closed loop from its initial conditions (see the module docstring)."""

    name = "backend"
    exact = False  # whether the tubes are the exact engine's (a plan checked on them needs no exact re-check)

    @abstractmethod
    def root(self, root_conditions: SensitivityConditions, warm_up: DesiredTrajectory | None = None):
        """Conditions of a tree root whose exact conditions are ``root_conditions``; ``warm_up``: the desired trajectory
        from rest to the root state when the root is not at rest (§5.4.3), None otherwise."""

    @abstractmethod
    def predict(self, desired: DesiredTrajectory, cond) -> EdgeTubes:
        """Tubes, inputs and final conditions of ``desired`` from ``cond`` (Alg. 6.2 line 7)."""

    @abstractmethod
    def nominal(self, desired: DesiredTrajectory, cond, tubes: EdgeTubes) -> tuple[np.ndarray, object]:
        """(q_n (N, n_q), final conditions) of the nominal closed loop along ``desired`` (line 9)."""


class ExactTubes(TubeBackend):
    """The exact engine behind the interface (conditions S_F)."""

    name = "exact"
    exact = True

    def __init__(self, closed_loop):
        self.closed_loop = closed_loop

    def root(self, root_conditions, warm_up=None):
        return root_conditions

    def predict(self, desired, cond) -> EdgeTubes:
        res = self.closed_loop.tubes(desired, cond)
        return EdgeTubes(res.r_pos, res.r_u, res.u_n, res.final, res.q_n)

    def nominal(self, desired, cond, tubes):
        return tubes.q_n, tubes.final


class LearnedTubes(TubeBackend):
    """The learned model behind the interface: h in the nodes, nominal states by simulation (no sensitivities).

    Parameters
    ----------
    closed_loop, dt_s : the closed loop and time step (s) the model must match
                        (:class:`~flightsamp.learning.backend.ModelMismatchError` otherwise).
    model : model path (``.npz`` or ``.pt``) or None (the shipped model) or a loaded ``LearnedTubeBackend``.
    inflate : add the model's validation error margins to r_q and r_u (zero when the model stores none).
    """

    name = "learned"

    def __init__(self, closed_loop, dt_s: float, model=None, inflate: bool = True):
        from flightsamp.learning.backend import LearnedTubeBackend

        if isinstance(model, LearnedTubeBackend):
            model.check_compatible(closed_loop, dt_s)
            self.model = model
        else:
            self.model = LearnedTubeBackend.load(model, closed_loop=closed_loop, dt_s=dt_s)
        self.closed_loop = cl = closed_loop
        unc = cl.uncertainty
        self._p_nominal = np.concatenate([unc.nominal[: len(unc.parameter_names)], np.zeros(len(unc.initial_offset_names))])[None]
        self._zeros = (np.zeros((cl.n_q, cl.n_p)), np.zeros(cl.n_xi), np.zeros((cl.n_xi, cl.n_p)))
        m = self.model.margins if inflate else None
        n_pos, n_u = self.model.scaling.n_pos, self.model.scaling.n_u
        self.margin_r_q = np.asarray(m["r_q"], dtype=float) if m else np.zeros(n_pos)
        self.margin_r_u = np.asarray(m["u_r_u"], dtype=float) if m else np.zeros(n_u)

    def root(self, root_conditions, warm_up=None):
        h = self.model.initial_state()
        if warm_up is not None:
            h = self.model.predict(warm_up, h).final
        return DeepConditions(h, root_conditions.state.copy())

    def predict(self, desired, cond) -> EdgeTubes:
        p = self.model.predict(desired, cond.hidden)
        return EdgeTubes(p.r_q + self.margin_r_q, p.r_u + self.margin_r_u, p.u, p.final)

    def nominal(self, desired, cond, tubes):
        Pi, xi, Pi_xi = self._zeros
        sim = self.closed_loop.simulate(desired, self._p_nominal, SensitivityConditions(cond.state, xi, Pi, Pi_xi))
        return sim.q[0], DeepConditions(tubes.final, sim.q_final[0])


#: Backends by name (the DeepSARRT planners' ``backend`` option).
BACKENDS = {"learned": LearnedTubes, "exact": ExactTubes}


def make_backend(name: str, closed_loop, dt_s: float, model=None, inflate: bool = True) -> TubeBackend:
    """The backend ``name`` (``"learned"`` or ``"exact"``) for ``closed_loop`` at ``dt_s`` s."""
    if name == "learned":
        return LearnedTubes(closed_loop, dt_s, model, inflate)
    if name == "exact":
        return ExactTubes(closed_loop)
    raise ValueError(f"backend must be 'learned' or 'exact', got {name!r}")


__all__ = ["BACKENDS", "DeepConditions", "EdgeTubes", "ExactTubes", "LearnedTubes", "TubeBackend", "make_backend"]
