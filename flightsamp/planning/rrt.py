"""RRT (LaValle 1998) with kinospline steering: the vanilla baseline of Table 6.1.

Each iteration samples a state (the goal with probability ``goal_bias``), extends its nearest node towards it by
a kinospline truncated at the maximum local duration (1 s, §4.1.5.1) and keeps the edge when it passes the
plain check (the desired trajectory's flat states against obstacles and bounds). A new node within reach of the goal
also tries one exact edge to it (option ``goal_connection``, default on; off gives the thesis's OMPL RRT). The run
stops at the first edge into the goal. :class:`~flightsamp.planning.sarrt.SARRT` is the same loop with the robust check.
"""

from __future__ import annotations

from flightsamp.planning.tree import TreePlanner


class RRT(TreePlanner):
    """Vanilla RRT (plain collision checks, no tubes)."""

    name = "rrt"

    def extend(self, rng):
        """One RRT iteration; returns the new node or None."""
        target, to_goal = self.sample(rng)
        near = self.nearest(target, 1, self.parent_ok())
        if not near:
            return None
        parent = near[0]
        seg = self.steer(parent.state, target, truncate=True, terminal=to_goal)
        if seg is None:
            return None
        chk = self.check_edge(parent, seg)
        if not chk.feasible:
            return None
        node = self.add_edge(parent, seg.end_state if not seg.terminal else self.problem.goal.copy(), seg, chk, seg.terminal)
        if not node.is_goal and self.options["goal_connection"]:
            goal = self.connect_goal(node)
            if goal is not None:
                return goal
        return node

    def _solve(self, rng, stop):
        self.init_tree()
        while not self.out_of_budget(stop):
            self.stats.iterations += 1
            node = self.extend(rng)
            if node is not None and node.is_goal:
                sol = self.on_goal(node)
                if sol is not None:
                    self.record_solution(node.cost, stop, float("inf"))
                    self.finish_stats()
                    return sol, f"{self.name}: goal reached after {self.stats.iterations} iterations"
        self.finish_stats()
        return None, f"{self.name}: no path to the goal in {self.stats.iterations} iterations ({self.stats.nodes} nodes)"

    def on_goal(self, node):
        """Segments of the solution through goal node ``node`` (None: not a solution, keep growing)."""
        return self.path_segments(node)
