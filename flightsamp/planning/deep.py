"""DeepSAMP: DeepSARRT and DeepSARRT*, tree planners whose tubes come from a learned model (thesis §6.1.1, Alg. 6.2).

The tubes of an edge come from a :class:`~flightsamp.sensitivity.tube_backends.TubeBackend` (the GRU of chapter 5,
:class:`~flightsamp.sensitivity.tube_backends.LearnedTubes`, or the exact engine,
:class:`~flightsamp.sensitivity.tube_backends.ExactTubes`, for comparisons); the edges are checked by
:class:`~flightsamp.planning.edges.LearnedTubeEdges` on that backend. Inference is NumPy: planning never imports torch.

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

from flightsamp.planning.base import concatenate
from flightsamp.planning.edges import LearnedTubeEdges
from flightsamp.planning.rrt import RRT
from flightsamp.planning.rrt_star import RRTStar
from flightsamp.planning.tree import path_to, subtree


class _DeepChecks:
    """Algorithm 6.2's decoupled robust check for any tree planner (mixed into RRT and RRT*)."""

    robust = True
    tube_costs = False  # the learned model gives no Π: sensitivity costs are not available
    edge_validator = LearnedTubeEdges

    @classmethod
    def default_options(cls) -> dict:
        return {**super().default_options(), "model": None, "backend": "learned", "inflate": True, "verify": True}

    # ------------------------------------------------------------------ exact verification of a path to the goal
    def exact_verify(self, goal_node) -> bool:
        """Exact tubes of the root → ``goal_node`` path; on failure prune the first failing edge's subtree (False)."""
        if not self.options["verify"] or self.validator.backend.exact:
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


class DeepSARRT(_DeepChecks, RRT):
    """DeepSARRT (Algorithm 6.2): RRT with learned tubes, the hidden state in the nodes (Table 6.1)."""

    name = "deep_sarrt"


class DeepSARRTStar(_DeepChecks, RRTStar):
    """DeepSARRT*: RRT* with learned tubes for extension, connection and rewiring (Table 6.2)."""

    name = "deep_sarrt_star"


__all__ = ["DeepSARRT", "DeepSARRTStar"]
