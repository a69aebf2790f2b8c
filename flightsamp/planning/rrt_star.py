"""RRT* (Karaman & Frazzoli 2011) with kinospline steering: the vanilla baseline of Tables 4.2 and 6.2.

Each iteration extends the nearest node towards a sample (edge truncated at the maximum local duration), then
connects the new node to the best parent among its k = ⌈k_RRT* log n⌉ nearest neighbours (k_RRT* = e (1 + 1/d)),
and rewires those neighbours through it when that lowers their cost. Connection and rewiring edges must reach
their end state exactly (within ``max_connection_duration_s``). The run stops on its budget or when two consecutive
improving solutions differ by less than the cost-convergence threshold (5 %, §4.1.5).

What keeps an iteration cheap (steering dominates an iteration's cost; ``tools/bench/planners.py`` prints the times):

* **quasi-metric prefilter**: a candidate edge is steered only when the lower bound of its kinospline duration
  (:meth:`~flightsamp.planning.base.Problem.duration_lower_bounds`, per-axis velocity/acceleration limits) can still
  beat the best cost; candidate parents are **sorted by that lower-bound cost** and the loop **breaks** at the first
  one that cannot win (for the sensitivity cost, whose edge cost is ≥ 0, the bound is the parent's cost);
* **steering reuse**: exact steers are cached by node pair (``steer_cache`` entries), so RobustReconnect and later
  connections reuse what an earlier connection computed;
* **goal connection** (option ``goal_connection``, on by default): a new node whose lower-bound cost through the goal
  can beat the best solution tries one exact steer to the goal. Without it an improving solution needs a goal sample
  (5 %) whose nearest node also happens to reach the goal within 1 s, and the runs rarely produced the two improving
  solutions the convergence test needs.

:class:`~flightsamp.planning.sarrt.SARRTStar` is the same loop with robust checks (Algorithms 4.1–4.3); the hook
:meth:`RRTStar.rewire_subtree` lets it re-solve and re-check every child of a rewired node.
"""

from __future__ import annotations

import math

import numpy as np

from flightsamp.planning.tree import TreePlanner


class RRTStar(TreePlanner):
    """Vanilla RRT* (plain collision checks, duration cost by default)."""

    name = "rrt_star"
    optimal = True

    # ------------------------------------------------------------------ iteration
    def extend(self, rng, target=None, to_goal=False):
        """Extend, RobustOptimalConnection (Alg. 4.2) and RobustRewire (Alg. 4.3); returns the new node or None."""
        if target is None:
            target, to_goal = self.sample(rng)
        near1 = self.nearest(target, 1, self.parent_ok())
        if not near1:
            return None
        nearest = near1[0]
        seg = self.steer(nearest.state, target, truncate=True, terminal=to_goal)
        if seg is None:
            return None
        chk = self.check_edge(nearest, seg)
        if not chk.feasible:
            return None
        is_goal = seg.terminal
        state = self.problem.goal.copy() if is_goal else seg.end_state
        new_id = len(self.nodes)  # the id add_node gives the new node (nothing else adds nodes in between)
        k = self.k_near(len(self.nodes))
        near = [q for q in self.nearest(state, k, self.parent_ok()) if q is not nearest]
        best = (nearest, seg, chk)
        c_min = nearest.cost + chk.cost
        bounds = self._cost_bounds_to(near, state)
        for j in np.argsort(bounds, kind="stable"):
            if bounds[j] >= c_min:
                break  # sorted: no later candidate can beat c_min
            qn = near[j]
            s2 = self.exact_steer(qn, new_id, state, is_goal)
            if s2 is None:
                continue
            if not self.cost.needs_tubes and qn.cost + self.cost.edge(s2) >= c_min:
                continue
            chk2 = self.check_edge(qn, s2)
            if chk2.feasible and qn.cost + chk2.cost < c_min:
                c_min = qn.cost + chk2.cost
                best = (qn, s2, chk2)
        parent, seg, chk = best
        new = self.add_edge(parent, state, seg, chk, is_goal)
        if not is_goal:
            self.rewire(new, self.nearest(state, k, self.connected_ok()))
            if self.options["goal_connection"] and not self.timed_out():
                self.connect_goal(new)
        return new

    def rewire(self, new, near) -> None:
        seen = set()
        cands = []
        for qn in near:
            if qn is new.parent or qn is new or qn.id in seen or not qn.alive or not qn.connected or new.id in qn.collide:
                continue
            seen.add(qn.id)
            cands.append(qn)
        bounds = self._cost_bounds_from(new, cands)
        for qn, b in zip(cands, bounds):
            if b >= qn.cost - 1e-12:
                continue
            if self.timed_out():
                return
            s3 = self.exact_steer(new, qn.id, qn.state, qn.is_goal)
            if s3 is None:
                continue
            if not self.cost.needs_tubes and new.cost + self.cost.edge(s3) >= qn.cost - 1e-12:
                continue
            chk = self.check_edge(new, s3)
            if not chk.feasible or new.cost + chk.cost >= qn.cost - 1e-12:
                continue
            staged = self.rewire_subtree(qn, new, s3, chk)
            if staged is None:
                self.stats.extra["rewires_rejected"] = self.stats.extra.get("rewires_rejected", 0) + 1
                continue
            if chk.payload is not None:
                qn.payload = chk.payload
            self.commit_rewire(qn, new, s3, staged)

    def rewire_subtree(self, qn, new, seg, chk):
        return self.stage_subtree(qn, new, seg, chk)

    def _solve(self, rng, stop):
        self.init_tree()
        best_cost = math.inf
        best_segments = None
        while not self.out_of_budget(stop):
            self.stats.iterations += 1
            self.extend(rng)
            g = self.best_goal()
            if g is not None and g.cost < best_cost - 1e-12:
                sol = self.on_solution(g)
                if sol is None:
                    continue
                prev, best_cost, best_segments = best_cost, sol[1], sol[0]
                if self.record_solution(best_cost, stop, prev):
                    break
            elif self.stalled(stop):
                break
        self.finish_stats()
        if best_segments is None:
            return None, f"{self.name}: no path to the goal in {self.stats.iterations} iterations ({self.stats.nodes} nodes)"
        return best_segments, f"{self.name}: {self.stats.solutions} improving solutions in {self.stats.iterations} iterations"

    def on_solution(self, goal_node):
        """(segments, cost) of the solution through ``goal_node`` (None: not a solution)."""
        return self.path_segments(goal_node), goal_node.cost
