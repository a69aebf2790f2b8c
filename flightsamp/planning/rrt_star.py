"""RRT* (Karaman & Frazzoli 2011) with kinospline steering: the vanilla baseline of Tables 4.2 and 6.2.

Each iteration extends the nearest node towards a sample (edge truncated at the maximum local duration), then
connects the new node to the best parent among its k = ⌈k_RRG log n⌉ nearest neighbours (k_RRG = e (1 + 1/d)),
and rewires those neighbours through it when that lowers their cost. Connection and rewiring edges must reach
their end state exactly within the maximum local duration. The run stops on its budget or when two consecutive
improving solutions differ by less than the cost-convergence threshold.

:class:`~flightsamp.planning.sarrt.SARRTStar` is the same loop with robust checks (Algorithms 4.1–4.3); here the
hook :meth:`RRTStar.rewire_subtree` lets it re-solve and re-check every child of a rewired node.
"""

from __future__ import annotations

import math

from flightsamp.planning.tree import TreePlanner


class RRTStar(TreePlanner):
    """Vanilla RRT* (plain collision checks, duration cost by default)."""

    name = "rrt_star"
    optimal = True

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
        ok, cond, payload, tubes, c = self.check_edge(nearest, seg)
        if not ok:
            return None
        is_goal = seg.terminal
        state = self.problem.goal.copy() if is_goal else seg.end_state
        k = self.k_near(len(self.nodes))
        near = self.nearest(state, k, self.parent_ok())
        best = (nearest, seg, c, cond, payload, tubes)
        c_min = nearest.cost + c
        for qn in near:
            if qn is nearest:
                continue
            if not self.cost.needs_tubes and qn.cost + self.problem.duration_lower_bound(qn.state, state) >= c_min:
                continue
            s2 = self.steer(qn.state, state, truncate=False, exact=True, terminal=is_goal)
            if s2 is None:
                continue
            if not self.cost.needs_tubes and qn.cost + self.cost.edge(s2) >= c_min:
                continue
            ok2, cond2, payload2, tubes2, c2 = self.check_edge(qn, s2)
            if ok2 and qn.cost + c2 < c_min:
                c_min = qn.cost + c2
                best = (qn, s2, c2, cond2, payload2, tubes2)
        parent, seg, c, cond, payload, tubes = best
        new = self.add_node(parent, state, seg, c, cond, payload, tubes, is_goal)
        if not is_goal:
            self.rewire(new, self.nearest(state, k, self.connected_ok()))
        return new

    def rewire(self, new, near) -> None:
        seen = set()
        for qn in near:
            if qn is new.parent or qn is new or qn.id in seen or not qn.alive or not qn.connected or new.id in qn.collide:
                continue
            seen.add(qn.id)
            if not self.cost.needs_tubes and new.cost + self.problem.duration_lower_bound(new.state, qn.state) >= qn.cost - 1e-12:
                continue
            s3 = self.steer(new.state, qn.state, truncate=False, exact=True, terminal=qn.is_goal)
            if s3 is None:
                continue
            if not self.cost.needs_tubes and new.cost + self.cost.edge(s3) >= qn.cost - 1e-12:
                continue
            ok, cond, payload, tubes, c = self.check_edge(new, s3)
            if not ok or new.cost + c >= qn.cost - 1e-12:
                continue
            staged = self.rewire_subtree(qn, new, s3, c, cond, tubes)
            if staged is None:
                self.stats.extra["rewires_rejected"] = self.stats.extra.get("rewires_rejected", 0) + 1
                continue
            if payload is not None:
                qn.payload = payload
            self.commit_rewire(qn, new, s3, staged)

    def rewire_subtree(self, qn, new, seg, c, cond, tubes):
        return self.stage_subtree(qn, new, seg, c, cond, tubes)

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
        self.finish_stats()
        if best_segments is None:
            return None, f"{self.name}: no path to the goal in {self.stats.iterations} iterations ({self.stats.nodes} nodes)"
        return best_segments, f"{self.name}: {self.stats.solutions} improving solutions in {self.stats.iterations} iterations"

    def on_solution(self, goal_node):
        """(segments, cost) of the solution through ``goal_node`` (None: not a solution)."""
        return self.path_segments(goal_node), goal_node.cost
