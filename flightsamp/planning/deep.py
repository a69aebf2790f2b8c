"""DeepSAMP: DeepSARRT and DeepSARRT*, tree planners whose tubes come from a learned model (thesis §6.1.1, Alg. 6.2).

Tube backends
-------------
A :class:`TubeBackend` gives a tree planner the tubes of one edge from its parent's conditions, in the two steps
of Algorithm 6.2: :meth:`TubeBackend.predict` (line 7: r_q, r_u, u and the final conditions) and
:meth:`TubeBackend.nominal` (line 9: the nominal states q_n of the closed loop, controller on p_n).

- :class:`LearnedTubes` — the GRU of chapter 5 (:class:`~flightsamp.learning.backend.LearnedTubeBackend`); the
  node conditions are :class:`DeepConditions` (hidden state h and nominal plant state); the nominal states come
  from a closed-loop simulation without sensitivities (inputs recomputed in closed loop, not the predicted ones).
- :class:`ExactTubes` — the exact engine (one solve gives everything; conditions are S_F), for comparisons.

Planners
--------
:class:`DeepSARRT` is RRT with the decoupled robust check of Algorithm 6.2: predict → IsControlRobust(u ± r_u)
→ SimulateExecution → IsStateRobust(q_n, r_q); the new node stores h_F. :class:`DeepSARRTStar` is RRT* with the
same check for extensions, connections and rewirings; a rewire re-predicts (and re-checks) every descendant edge
from the new hidden states, as SARRT* re-solves the ODEs (a rewire that breaks a descendant is refused).

Robustness of the output
------------------------
A prediction can be smaller than the exact tube. Two safeguards make the plan robust for certain:

- **inflation** (option ``inflate``, default True): the learned radii are enlarged by the model's error margins
  measured on validation data and stored with it
  (:meth:`~flightsamp.learning.backend.LearnedTubeBackend.error_margins`, per output: r_q per axis, and for the
  inputs the reach of the exact u ± r_u beyond the predicted one per rotor; quantile 0.999), so edges whose tubes
  graze an obstacle or a limit are refused early;
- **exact verification** (option ``verify``, default True): when a path reaches the goal (DeepSARRT) or improves
  the solution (DeepSARRT*), the exact engine computes its tubes from the root and checks them; if the path fails,
  the first failing edge and its subtree are pruned from the tree and planning goes on. The thesis's Algorithm 6.2
  predicts then checks on predictions only; here a plan is only returned when its exact tubes pass, so the returned
  ``robust`` flag is always True (stats ``exact_path_checks``, ``exact_path_rejections``, ``pruned_nodes``).

Options: ``model`` (``.npz`` weights, or a ``.pt`` checkpoint where torch is installed; default the shipped model, loaded
without torch), ``backend`` (``"learned"`` or ``"exact"``),
``inflate``, ``verify``.
The learned model is loaded for the problem's closed loop and dt, and refuses any other
(:class:`~flightsamp.learning.backend.ModelMismatchError`). A start that is not at rest is handled as the
thesis suggests (§5.4.3): the hidden state of the root is that of a kinospline from rest at the start position to
the start state. The returned plan's tubes and ``robust`` flag are recomputed by the exact engine from the root
(:func:`~flightsamp.planning.base.finish_result`), so a plan accepted on learned tubes is checked exactly.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from flightsamp.planning.base import concatenate
from flightsamp.planning.rrt import RRT
from flightsamp.planning.rrt_star import RRTStar
from flightsamp.planning.tree import path_to, subtree
from flightsamp.sensitivity.closed_loop import SensitivityConditions
from flightsamp.trajectory import DesiredTrajectory


@dataclass(frozen=True)
class EdgeTubes:
    """Tubes of one edge: r_pos (N, 3) m, r_u (N, 4), u (N, 4) and the conditions at its end (``final``)."""

    r_pos: np.ndarray
    r_u: np.ndarray
    u: np.ndarray
    final: object
    q_n: np.ndarray | None = None  # set when the backend already has the nominal states (exact)


@dataclass(frozen=True)
class DeepConditions:
    """Conditions of a DeepSAMP node: GRU hidden state h (float32) and the nominal plant state q (13,)."""

    hidden: np.ndarray
    state: np.ndarray


class TubeBackend(ABC):
    """Where a tree planner gets the tubes of an edge (see the module docstring)."""

    name = "backend"

    @abstractmethod
    def root(self, problem):
        """Conditions of the tree root."""

    @abstractmethod
    def predict(self, problem, desired: DesiredTrajectory, cond) -> EdgeTubes:
        """Tubes, inputs and final conditions of ``desired`` from ``cond`` (Alg. 6.2 line 7)."""

    @abstractmethod
    def nominal(self, problem, desired: DesiredTrajectory, cond, tubes: EdgeTubes) -> tuple[np.ndarray, object]:
        """(q_n (N, 13), final conditions) of the nominal closed loop along ``desired`` (line 9)."""


class ExactTubes(TubeBackend):
    """The exact engine behind the same interface (conditions S_F)."""

    name = "exact"

    def root(self, problem):
        return problem.root_conditions

    def predict(self, problem, desired, cond) -> EdgeTubes:
        res = problem.tubes(desired, cond)
        return EdgeTubes(res.r_pos, res.r_u, res.u_n, res.final, res.q_n)

    def nominal(self, problem, desired, cond, tubes):
        return tubes.q_n, tubes.final


class LearnedTubes(TubeBackend):
    """The learned model behind the interface: h in the nodes, nominal states by simulation (no sensitivities).

    Parameters
    ----------
    model : model path (``.npz`` or ``.pt``) or None (the shipped model) or a loaded ``LearnedTubeBackend``.
    problem : the planning problem whose closed loop and dt the model must match.
    inflate : add the model's validation error margins to r_q and r_u (zero when the model stores none).
    """

    name = "learned"

    def __init__(self, problem, model=None, inflate: bool = True):
        from flightsamp.learning.backend import LearnedTubeBackend

        if isinstance(model, LearnedTubeBackend):
            model.check_compatible(problem.closed_loop, problem.dt_s)
            self.model = model
        else:
            self.model = LearnedTubeBackend.load(model, closed_loop=problem.closed_loop, dt_s=problem.dt_s)
        cl = problem.closed_loop
        unc = cl.uncertainty
        self._p_nominal = np.concatenate([unc.nominal[: len(unc.parameter_names)], np.zeros(len(unc.initial_offset_names))])[None]
        self._zeros = (np.zeros((cl.n_q, cl.n_p)), np.zeros(cl.n_xi), np.zeros((cl.n_xi, cl.n_p)))
        m = self.model.margins if inflate else None
        n_pos, n_u = self.model.scaling.n_pos, self.model.scaling.n_u
        self.margin_r_q = np.asarray(m["r_q"], dtype=float) if m else np.zeros(n_pos)
        self.margin_r_u = np.asarray(m["u_r_u"], dtype=float) if m else np.zeros(n_u)

    def root(self, problem):
        from flightsamp.planning.base import build_segment

        s = problem.start
        h = self.model.initial_state()
        if np.any(np.abs(s[:, 1:]) > 1e-12):  # not at rest: warm h up on a kinospline from rest to the start (§5.4.3)
            rest = s.copy()
            rest[:, 1:] = 0.0
            from flightsamp.steering import kinospline

            sp = kinospline.steer(np.ascontiguousarray(rest), np.ascontiguousarray(s), problem.limits)
            seg = build_segment(rest, s, problem.limits, sp.duration, problem.dt_s, spline=sp)
            h = self.model.predict(seg.desired, h).final
        return DeepConditions(h, problem.root_conditions.state.copy())

    def predict(self, problem, desired, cond) -> EdgeTubes:
        p = self.model.predict(desired, cond.hidden)
        return EdgeTubes(p.r_q + self.margin_r_q, p.r_u + self.margin_r_u, p.u, p.final)

    def nominal(self, problem, desired, cond, tubes):
        Pi, xi, Pi_xi = self._zeros
        sim = problem.closed_loop.simulate(desired, self._p_nominal, SensitivityConditions(cond.state, xi, Pi, Pi_xi))
        return sim.q[0], DeepConditions(tubes.final, sim.q_final[0])


def make_backend(problem, backend: str = "learned", model=None, inflate: bool = True) -> TubeBackend:
    if backend == "learned":
        return LearnedTubes(problem, model, inflate)
    if backend == "exact":
        return ExactTubes()
    raise ValueError(f"backend must be 'learned' or 'exact', got {backend!r}")


class _DeepChecks:
    """Algorithm 6.2's decoupled robust check for any tree planner (mixed into RRT and RRT*)."""

    robust = True
    tube_costs = False  # the learned model gives no Π: sensitivity costs are not available
    check_mode = "deep"

    @classmethod
    def default_options(cls) -> dict:
        return {**super().default_options(), "model": None, "backend": "learned", "inflate": True, "verify": True}

    def init_tree(self):
        if not hasattr(self, "tube_backend"):
            self.tube_backend = make_backend(self.problem, self.options["backend"], self.options["model"],
                                             bool(self.options["inflate"]))
        root = super().init_tree()
        root.cond = self.tube_backend.root(self.problem)
        for k in ("predictions", "input_rejections", "state_rejections", "nominal_sims", "exact_path_checks",
                  "exact_path_rejections", "pruned_nodes"):
            self.stats.extra.setdefault(k, 0)
        return root

    # ------------------------------------------------------------------ exact verification of a path to the goal
    def exact_verify(self, goal_node) -> bool:
        """Exact tubes of the root → ``goal_node`` path; on failure prune the first failing edge's subtree (False)."""
        if not self.options["verify"] or isinstance(self.tube_backend, ExactTubes):
            return True
        p, ex = self.problem, self.stats.extra
        nodes = path_to(goal_node)[1:]
        with self.timer("tubes"):
            res = p.tubes(concatenate([n.segment for n in nodes]), p.root_conditions)
        self.stats.tube_calls += 1
        ex["exact_path_checks"] += 1
        with self.timer("collision"):
            if p.robust_check(res).feasible:
                return True
            ex["exact_path_rejections"] += 1
            a, bad = 0, nodes[-1]
            for n in nodes:  # the first edge whose exact tubes fail (the prefix before it is exact and passes)
                b = a + len(n.segment.desired.samples)
                if not p.checker.check(res.q_n[a:b], res.r_pos[a:b], res.u_n[a:b], res.r_u[a:b]).feasible:
                    bad = n
                    break
                a = b
        with self.timer("tree"):
            if bad.parent is not None:
                bad.parent.children.remove(bad)
                bad.collide.add(bad.parent.id)
            for n in subtree(bad):
                n.alive = False
                n.connected = False
                ex["pruned_nodes"] += 1
        return False

    def on_goal(self, node):  # DeepSARRT: the first path to the goal that passes the exact check
        return super().on_goal(node) if self.exact_verify(node) else None

    def on_solution(self, goal_node):  # DeepSARRT*: every improving solution passes the exact check
        return super().on_solution(goal_node) if self.exact_verify(goal_node) else None

    def _deep_check(self, desired, cond):
        """(ok, final conditions, EdgeTubes or None)."""
        p, st, ex = self.problem, self.stats, self.stats.extra
        with self.timer("tubes"):
            tubes = self.tube_backend.predict(p, desired, cond)  # line 7
        ex["predictions"] += 1
        st.tube_calls += 1
        with self.timer("collision"):
            ok = p.checker.check_inputs(tubes.u, tubes.r_u).feasible  # line 8: IsControlRobust
        st.checks += 1
        if not ok:
            ex["input_rejections"] += 1
            return False, None, None
        with self.timer("tubes"):
            q_n, final = self.tube_backend.nominal(p, desired, cond, tubes)  # line 9: SimulateExecution
        ex["nominal_sims"] += 1
        with self.timer("collision"):
            ok = p.checker.check_states(q_n, tubes.r_pos).feasible  # line 10: IsStateRobust
        if not ok:
            ex["state_rejections"] += 1
            return False, None, None
        return True, final, tubes

    def check_edge(self, parent, seg):
        ok, final, tubes = self._deep_check(seg.desired, parent.cond)
        if not ok:
            return False, None, None, None, math.inf
        with self.timer("cost"):
            c = self.cost.edge(seg, None)
        return True, final, None, None, c

    def stage_subtree(self, node, new_parent, seg, edge_cost, cond, tubes):
        """Re-predict and re-check every descendant edge from the new hidden states (None if one fails)."""
        staged = {node.id: (new_parent.cost + edge_cost, cond, None, edge_cost)}
        for n in subtree(node)[1:]:
            pc = staged[n.parent.id]
            ok, final, _ = self._deep_check(n.segment.desired, pc[1])
            if not ok:
                return None
            staged[n.id] = (pc[0] + n.edge_cost, final, None, n.edge_cost)
        return staged


class DeepSARRT(_DeepChecks, RRT):
    """DeepSARRT (Algorithm 6.2): RRT with learned tubes, the hidden state in the nodes (Table 6.1)."""

    name = "deep_sarrt"


class DeepSARRTStar(_DeepChecks, RRTStar):
    """DeepSARRT*: RRT* with learned tubes for extension, connection and rewiring (Table 6.2)."""

    name = "deep_sarrt_star"


__all__ = ["DeepConditions", "DeepSARRT", "DeepSARRTStar", "EdgeTubes", "ExactTubes", "LearnedTubes", "TubeBackend", "make_backend"]
