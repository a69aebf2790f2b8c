"""SST* (Li, Littlefield & Bekris 2016) with a steering method in place of random controls (thesis §4.1.3).

Each iteration selects, among the *active* nodes within δ_BN of a random state, the one with the best cost
(BestFirstSelection; the nearest active node when none is that close), samples a state within d_max of it,
steers there (edge truncated at the maximum local duration) and checks the edge once. The new node is kept only
if it beats the representative of its nearest witness within δ_s (a new witness is created when none is that
close); the beaten representative becomes inactive and is pruned, with its inactive childless ancestors. After
every N iterations δ_s and δ_BN shrink by ξ and N = (1 + log j) ξ^{−(d+1) j} N₀ (Algorithm 4.4, lines 19–21).

As RRT* here, a new node whose lower-bound cost through the goal beats the best solution also tries one exact edge to
the goal (option ``goal_connection``), propagated like any other edge (witness test, pruning): with goal samples alone
the goal is reached only from a node within one truncated 1 s edge of it, and SST* rarely found a solution on free space
in 4000 iterations.

Distances are Euclidean in the nearest-neighbour embedding [x, τ v] (m), not the kinospline quasi-metric, so the
radii are in metres. :class:`~flightsamp.planning.sasst.SASSTStar` is the robust variant.
"""

from __future__ import annotations

import math

from flightsamp.planning.tree import NearestNeighbors, TreePlanner


class SSTStar(TreePlanner):
    """Vanilla SST* (plain checks)."""

    name = "sst_star"
    optimal = True

    @classmethod
    def default_options(cls) -> dict:
        return {**super().default_options(), "delta_bn_m": 0.5, "delta_s_m": 0.25, "n0": 1000, "xi": 0.9, "d_max_m": 1.0}

    def _solve(self, rng, stop):
        o = self.options
        p = self.problem
        root = self.init_tree()
        self.active = {root.id}
        self.witnesses = NearestNeighbors(p.n_embedding)
        self.reps = []
        self._witness(root)
        d_bn, d_s, n0, xi = float(o["delta_bn_m"]), float(o["delta_s_m"]), int(o["n0"]), float(o["xi"])
        dim = p.state_dimension
        j, N, count = 0, n0, 0
        best_cost, best_segments = math.inf, None
        nodes = self.nodes
        sel_ok = lambda i: i in self.active and nodes[i].alive and not nodes[i].is_goal
        while not self.out_of_budget(stop):
            self.stats.iterations += 1
            count += 1
            x, to_goal = self.sample(rng)
            with self.timer("nn"):
                cand = self.nn.within(p.embed(x), d_bn, sel_ok)
                if cand:
                    selected = min((nodes[i] for i in cand), key=lambda n: (n.cost, n.id))
                else:
                    near = self.nn.nearest(p.embed(x), 1, sel_ok)
                    selected = nodes[near[0]] if near else root
            if not to_goal:
                with self.timer("sampling"):
                    x = p.sample_near(rng, selected.state, float(o["d_max_m"]))
            seg = self.steer(selected.state, x, truncate=True, terminal=to_goal)
            if seg is not None:
                new = self._propagate(selected, seg, d_s)
                if new is not None and not new.is_goal and o["goal_connection"]:
                    self._connect_goal(new, d_s)
            g = self.best_goal()
            if g is not None and g.cost < best_cost - 1e-12:
                prev, best_cost, best_segments = best_cost, g.cost, self.path_segments(g)
                if self.record_solution(best_cost, stop, prev):
                    break
            elif self.stalled(stop):
                break
            if count >= N:
                d_s *= xi
                d_bn *= xi
                j += 1
                N = int(math.ceil((1 + math.log(j)) * xi ** (-(dim + 1) * j) * n0))
                count = 0
        self.stats.extra["sst_rounds"] = j
        self.stats.extra["witnesses"] = len(self.reps)
        self.finish_stats()
        if best_segments is None:
            return None, f"{self.name}: no path to the goal in {self.stats.iterations} iterations ({self.stats.nodes} nodes)"
        return best_segments, f"{self.name}: {self.stats.solutions} improving solutions in {self.stats.iterations} iterations"

    def _witness(self, node) -> int:
        w = self.witnesses.add(self.problem.embed(node.state))
        self.reps.append(node)
        return w

    def _connect_goal(self, new, d_s) -> None:
        """One exact edge new → goal (within the maximum connection duration) when its lower-bound cost beats the best
        solution, propagated like any edge (witness test, pruning): as RRT*'s goal connection."""
        p = self.problem
        lb = p.duration_lower_bound(new.state, p.goal)
        if lb > p.max_connection_duration_s + 1e-9:
            return
        best = self.best_goal()
        if best is not None and new.cost + self.cost.duration_weight * lb >= best.cost - 1e-12:
            return
        self.stats.extra["goal_connections"] = self.stats.extra.get("goal_connections", 0) + 1
        seg = self.steer(new.state, p.goal, truncate=False, exact=True, terminal=True)
        if seg is not None and seg.terminal:
            self._propagate(new, seg, d_s)

    def _propagate(self, selected, seg, d_s):
        """Check and add the edge ``selected`` → end of ``seg`` if it beats its witness; the new node or None."""
        p = self.problem
        state = p.goal.copy() if seg.terminal else seg.end_state
        # IsNodeLocallyTheBest before the (expensive) check: a node that cannot win is not checked
        with self.timer("nn"):
            near = self.witnesses.within(p.embed(state), d_s, lambda i: True)
        w = near[0] if near else None
        rep = self.reps[w] if w is not None else None
        if rep is not None and rep.alive and selected.cost + self.lower_bound(seg) >= rep.cost:
            return None
        chk = self.check_edge(selected, seg)
        if not chk.feasible:
            return None
        if rep is not None and rep.alive and selected.cost + chk.cost >= rep.cost:
            return None
        new = self.add_edge(selected, state, seg, chk, seg.terminal)
        self.active.add(new.id)
        if w is None:
            self._witness(new)
        else:
            self.reps[w] = new
            if rep is not None and rep.alive:
                self._prune(rep)
        return new

    def lower_bound(self, seg) -> float:
        return self.cost.edge(seg) if not self.cost.needs_tubes else 0.0

    def _prune(self, node) -> None:
        """Make ``node`` inactive; remove it and its inactive childless ancestors (PruneDominatedNodes)."""
        self.active.discard(node.id)
        with self.timer("tree"):
            while node is not None and node.parent is not None and not node.children and node.id not in self.active:
                parent = node.parent
                parent.children.remove(node)
                node.alive = False
                node.parent = None
                node = parent
