"""LazySAMP: LazySARRT* (Algorithm 4.5) and LazySARRT (§6.2.3).

The tree grows as a vanilla RRT* / RRT (plain checks, no ODEs). Whenever a better solution appears, its edges
are tracked by the closed loop from the root, chaining S_F, and robustly checked (lines 6–13). At the first
non-robust edge Q_sol^i → Q_sol^{i+1}, RobustReconnect runs:

* every node keeps the set Q_collide of parents found non-robust for it; Q_sol^i joins Q_sol^{i+1}'s set;
* LazySARRT*: the whole subtree of Q_sol^{i+1} is disconnected and each node, breadth first, is reconnected by the
  vanilla optimal connection (best parent among its neighbours, excluding its Q_collide) followed by a rewire;
  a node with no parent left is deleted;
* LazySARRT: only Q_sol^{i+1} is detached and reconnected to its nearest valid neighbour, its subtree riding
  along; the children of a deleted node are reconnected the same way (far fewer reconnection attempts).

Then the next best solution is verified, and so on. Only the returned path is robust, not the tree.
"""

from __future__ import annotations

import math

import numpy as np

from flightsamp.planning.rrt import RRT
from flightsamp.planning.rrt_star import RRTStar
from flightsamp.planning.tree import path_to, subtree


class _LazyMixin:
    robust = True
    tube_costs = False

    def verify(self, goal_node):
        """Tubes of the path root → goal_node chained from the root conditions: (True, segments) or (False, bad child)."""
        p = self.problem
        cond = p.root_conditions
        nodes = path_to(goal_node)
        for child in nodes[1:]:
            with self.timer("tubes"):
                res = p.tubes(child.segment.desired, cond, store_sensitivity=self.cost.needs_tubes)
            self.stats.tube_calls += 1
            with self.timer("collision"):
                ok = p.robust_check(res).feasible
            self.stats.checks += 1
            if not ok:
                return False, child
            cond = res.final
        return True, [n.segment for n in nodes[1:]]

    def lazy_solution(self, goal_node):
        """Verify the best candidate solutions until one is robust; (segments, cost) or None."""
        g = goal_node
        while g is not None:
            if self.timed_out():
                return None
            ok, out = self.verify(g)
            if ok:
                return out, g.cost
            self.robust_reconnect(out)
            g = self.best_goal()
            if g is not None and g.cost >= self._best_cost - 1e-12:
                return None
        return None

    def detach(self, node) -> None:
        with self.timer("tree"):
            if node.parent is not None:
                node.parent.children.remove(node)
            node.parent = None
            for n in subtree(node):
                n.connected = False

    def find_parent(self, node, optimal: bool):
        """Best (optimal) or nearest valid parent of ``node`` among its neighbours: (parent, segment, cost) or None."""
        k = self.k_near(len(self.nodes))
        best = None
        c_min = math.inf
        near = self.nearest(node.state, k, self.parent_ok(node))
        if optimal:  # sorted by lower-bound cost: break at the first candidate that cannot beat c_min
            bounds = self._cost_bounds_to(near, node.state)
            order = np.argsort(bounds, kind="stable")
            near, bounds = [near[j] for j in order], bounds[order]
        for j, qn in enumerate(near):
            if self.timed_out():
                break
            if optimal and bounds[j] >= c_min:
                break
            seg = self.exact_steer(qn, node.id, node.state, node.is_goal)
            if seg is None:
                continue
            chk = self.check_edge(qn, seg)
            if chk.feasible and qn.cost + chk.cost < c_min:
                best, c_min = (qn, seg, chk.cost), qn.cost + chk.cost
                if not optimal:
                    break
        return best

    def attach(self, node, parent, seg, c) -> None:
        with self.timer("tree"):
            node.parent = parent
            parent.children.append(node)
            node.segment = seg
            node.edge_cost = c
            delta = parent.cost + c - node.cost
            for n in subtree(node):
                n.connected = True
                n.cost += delta

    def delete(self, node) -> None:
        node.alive = False
        node.connected = False
        self.stats.extra["deleted"] = self.stats.extra.get("deleted", 0) + 1


class LazySARRTStar(_LazyMixin, RRTStar):
    """LazySARRT* (Algorithm 4.5): vanilla RRT*, robust checks of improving solutions, optimal RobustReconnect."""

    name = "lazy_sarrt_star"

    def on_solution(self, goal_node):
        return self.lazy_solution(goal_node)

    def _solve(self, rng, stop):
        self._best_cost = math.inf
        # RRTStar._solve keeps best_cost locally; track it for lazy_solution through on_solution's return
        return super()._solve(rng, stop)

    def record_solution(self, cost, stop, previous):
        self._best_cost = cost
        return super().record_solution(cost, stop, previous)

    def robust_reconnect(self, child) -> None:
        self.stats.reconnects += 1
        child.collide.add(child.parent.id)
        nodes = subtree(child)
        with self.timer("tree"):
            child.parent.children.remove(child)
            for n in nodes:
                n.parent = None
                n.children = []
                n.connected = False
        for n in nodes:
            if self.timed_out():
                break  # the run ends: what is still detached stays out of the tree
            found = self.find_parent(n, optimal=True)
            if found is None:
                self.delete(n)
                continue
            parent, seg, c = found
            n.cost = 0.0
            self.attach(n, parent, seg, c)
            if not n.is_goal:
                self.rewire(n, self.nearest(n.state, self.k_near(len(self.nodes)), self.connected_ok()))


class LazySARRT(_LazyMixin, RRT):
    """LazySARRT (§6.2.3): vanilla RRT, robust check of the path at the goal, non-optimal RobustReconnect."""

    name = "lazy_sarrt"
    _best_cost = math.inf

    def on_goal(self, node):
        sol = self.lazy_solution(node)
        return None if sol is None else sol[0]

    def robust_reconnect(self, child) -> None:
        self.stats.reconnects += 1
        child.collide.add(child.parent.id)
        work = [child]
        while work and not self.timed_out():
            n = work.pop(0)
            self.detach(n)
            found = self.find_parent(n, optimal=False)
            if found is not None:
                self.attach(n, *found)
                continue
            self.delete(n)
            for c in list(n.children):
                with self.timer("tree"):
                    n.children.remove(c)
                    c.parent = None
                work.append(c)
