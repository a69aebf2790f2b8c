"""Tree, nodes and nearest neighbours shared by the tree planners (§4.1).

A :class:`Node` carries its kinospline state, its incoming :class:`~flightsamp.planning.base.Segment`, its cost
from the root and, for robust planners, the sensitivity conditions S_F at the end of its incoming edge (§4.1):
the S₀ its outgoing edges start from. :class:`NearestNeighbors` is a scipy ``cKDTree`` over the embedding
[x, τ v] rebuilt in batches (new points wait in a small brute-force buffer until the next rebuild); removed nodes
stay in it and are filtered out by the caller's predicate.

:class:`TreePlanner` holds the edge machinery every tree planner uses: steer, check (by its
:class:`~flightsamp.planning.edges.EdgeValidator`: plain, robust, particles or learned tubes), edge cost, all timed
per phase.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from scipy.spatial import cKDTree

from flightsamp.planning.base import Planner, Segment
from flightsamp.planning.edges import EdgeCheck, EdgeValidator, PlainEdges


class Node:
    """A tree node.

    Attributes
    ----------
    id : int                index in the tree (and in the nearest-neighbour structure).
    state : ndarray (4, 3)  kinospline state.
    parent : Node or None;  children : list of Node.
    segment : Segment or None   incoming edge.
    edge_cost, cost : float     cost of the incoming edge; cost from the root.
    cond : SensitivityConditions or None   S_F of the incoming edge (robust planners; the root's S₀).
    payload : object        planner data (RandUP particles).
    is_goal : bool          the node is the goal (its edge ends with the goal sample; never a parent).
    alive, connected : bool removed nodes are dead; lazy reconnection detaches subtrees for a while.
    collide : set of int    ids of parents found non-robust for this node (LazySAMP's Q_collide).
    """

    __slots__ = ("id", "state", "parent", "children", "segment", "edge_cost", "cost", "cond", "payload", "is_goal", "alive",
                 "connected", "collide", "tubes")

    def __init__(self, id, state, parent=None, segment=None, edge_cost=0.0, cost=0.0, cond=None, payload=None, is_goal=False):
        self.id = id
        self.state = state
        self.parent = parent
        self.children = []
        self.segment = segment
        self.edge_cost = edge_cost
        self.cost = cost
        self.cond = cond
        self.payload = payload
        self.is_goal = is_goal
        self.alive = True
        self.connected = True
        self.collide = set()
        self.tubes = None

    def __repr__(self):
        return f"Node({self.id}, cost={self.cost:.4g}, goal={self.is_goal})"


class NearestNeighbors:
    """k-nearest and radius queries over points added one by one (cKDTree rebuilt in batches)."""

    def __init__(self, dim: int, capacity: int = 1024):
        self.points = np.empty((capacity, dim))
        self.n = 0
        self.n_kd = 0
        self.kd = None
        self.rebuilds = 0

    def add(self, x: np.ndarray) -> int:
        if self.n == len(self.points):
            self.points = np.vstack([self.points, np.empty_like(self.points)])
        self.points[self.n] = x
        self.n += 1
        if self.n - self.n_kd > max(128, self.n_kd // 8):
            self.kd = cKDTree(self.points[: self.n].copy())
            self.n_kd = self.n
            self.rebuilds += 1
        return self.n - 1

    def _candidates(self, x, kq):
        d_list, i_list = [], []
        if self.n_kd:
            d, i = self.kd.query(x, k=min(kq, self.n_kd))
            d_list.append(np.atleast_1d(d))
            i_list.append(np.atleast_1d(i))
        if self.n > self.n_kd:
            p = self.points[self.n_kd : self.n]
            d_list.append(np.sqrt(np.sum((p - x) ** 2, axis=1)))
            i_list.append(np.arange(self.n_kd, self.n))
        d = np.concatenate(d_list)
        i = np.concatenate(i_list)
        order = np.lexsort((i, d))  # ties broken by index: deterministic
        return d[order], i[order]

    def nearest(self, x: np.ndarray, k: int, accept) -> list[int]:
        """Up to ``k`` indices accepted by ``accept(i)``, nearest first."""
        kq = k + 8
        while True:
            d, idx = self._candidates(x, kq)
            out = [int(i) for i in idx if accept(int(i))][:k]
            if len(out) >= k or kq >= self.n_kd:
                return out
            kq *= 4

    def within(self, x: np.ndarray, r: float, accept) -> list[int]:
        """Accepted indices within distance ``r``, nearest first."""
        idx = []
        if self.n_kd:
            idx.extend(self.kd.query_ball_point(x, r))
        if self.n > self.n_kd:
            p = self.points[self.n_kd : self.n]
            idx.extend((np.flatnonzero(np.sum((p - x) ** 2, axis=1) <= r * r) + self.n_kd).tolist())
        idx = [int(i) for i in idx if accept(int(i))]
        d = np.sqrt(np.sum((self.points[idx] - x) ** 2, axis=1)) if idx else np.zeros(0)
        return [idx[j] for j in np.lexsort((np.array(idx), d))] if idx else []


def subtree(node: Node) -> list[Node]:
    """``node`` and its descendants, breadth first."""
    out, q = [], deque([node])
    while q:
        n = q.popleft()
        out.append(n)
        q.extend(n.children)
    return out


def path_to(node: Node) -> list[Node]:
    """Root … node."""
    out = []
    while node is not None:
        out.append(node)
        node = node.parent
    return out[::-1]


class TreePlanner(Planner):
    """Tree bookkeeping and the edge machinery of the tree planners.

    Options (all planners built on it): ``goal_bias`` (None: the problem's), ``k_nearest`` (None: k_RRT* log n for
    the optimal planners), ``steer_cache`` (exact steers kept by node pair, default 20000; 0 disables),
    ``goal_connection`` (try an exact edge to the goal from every promising new node, default True).

    The edges are checked by ``validator`` (an :class:`~flightsamp.planning.edges.EdgeValidator`; default: the class
    attribute ``edge_validator``'s :meth:`~flightsamp.planning.edges.EdgeValidator.for_planner`).
    """

    edge_validator: type[EdgeValidator] = PlainEdges

    def __init__(self, problem, cost=None, validator: EdgeValidator | None = None, **options):
        super().__init__(problem, cost, **options)
        self.validator = validator if validator is not None else self.edge_validator.for_planner(self)

    @classmethod
    def default_options(cls) -> dict:
        return {"goal_bias": None, "k_nearest": None, "steer_cache": 20000, "goal_connection": True}

    # ------------------------------------------------------------------ tree
    def init_tree(self) -> Node:
        p = self.problem
        self._steer_cache = {}
        self.nodes: list[Node] = []
        self.nn = NearestNeighbors(p.n_embedding)
        self.goal_nodes: list[Node] = []
        self.validator.start(self)
        root = Node(0, p.start.copy(), cond=self.validator.root_conditions(p), payload=self.validator.root_payload(p))
        self._add(root)
        return root

    def _add(self, node: Node) -> Node:
        node.id = len(self.nodes)
        self.nodes.append(node)
        with self.timer("nn"):
            self.nn.add(self.problem.embed(node.state))
        if node.is_goal:
            self.goal_nodes.append(node)
        return node

    def add_node(self, parent: Node, state, segment: Segment, edge_cost: float, cond, payload, tubes, is_goal: bool) -> Node:
        with self.timer("tree"):
            n = Node(-1, state, parent, segment, edge_cost, parent.cost + edge_cost, cond, payload, is_goal)
            n.tubes = tubes
            parent.children.append(n)
        return self._add(n)

    def parent_ok(self, node: Node | None = None):
        """Predicate on node ids: alive, connected, not a goal, not a known non-robust parent of ``node``."""
        nodes = self.nodes
        bad = node.collide if node is not None else ()
        return lambda i: (n := nodes[i]).alive and n.connected and not n.is_goal and i not in bad

    def connected_ok(self):
        """Predicate on node ids: alive and connected (goal nodes included: rewiring candidates)."""
        nodes = self.nodes
        return lambda i: (n := nodes[i]).alive and n.connected

    def k_near(self, n_nodes: int) -> int:
        k = self.options.get("k_nearest")
        if k:
            return int(k)
        d = self.problem.state_dimension
        return max(2, int(math.ceil(math.e * (1.0 + 1.0 / d) * math.log(max(n_nodes, 2)))))

    def _cost_bounds_to(self, parents, state) -> np.ndarray:
        """Lower bounds of cost(root → parent → state) for each parent (K,)."""
        c = np.array([q.cost for q in parents], dtype=float)
        k = self.cost.duration_weight
        if k == 0.0 or not parents:
            return c
        return c + k * self.problem.duration_lower_bounds(np.stack([q.state for q in parents]), state)

    def _cost_bounds_from(self, node, targets) -> np.ndarray:
        """Lower bounds of cost(root → node → target) for each target (K,)."""
        k = self.cost.duration_weight
        if k == 0.0 or not targets:
            return np.full(len(targets), node.cost)
        return node.cost + k * self.problem.duration_lower_bounds_from(node.state, np.stack([q.state for q in targets]))

    def nearest(self, state, k: int, accept) -> list[Node]:
        with self.timer("nn"):
            return [self.nodes[i] for i in self.nn.nearest(self.problem.embed(state), k, accept)]

    def sample(self, rng) -> tuple[np.ndarray, bool]:
        gb = self.options.get("goal_bias")
        gb = self.problem.goal_bias if gb is None else gb
        with self.timer("sampling"):
            if rng.random() < gb:
                return self.problem.goal.copy(), True
            return self.problem.sample_state(rng), False

    def best_goal(self) -> Node | None:
        best = None
        for g in self.goal_nodes:
            if g.alive and g.connected and (best is None or g.cost < best.cost):
                best = g
        return best

    # ------------------------------------------------------------------ edges
    def steer(self, start, goal, **kw) -> Segment | None:
        with self.timer("steer"):
            return self.problem.steer(start, goal, **kw)

    def exact_steer(self, parent: Node, child_id: int, child_state, terminal: bool) -> Segment | None:
        """The exact edge ``parent`` → node ``child_id`` (state ``child_state``), cached by node pair.

        A node's state never changes, so the edge between two nodes is computed once (the rewiring and the
        RobustReconnect of the lazy planners ask for the same pairs again). Option ``steer_cache`` bounds the entries
        (oldest dropped first); 0 disables the cache."""
        cap = int(self.options.get("steer_cache") or 0)
        if cap <= 0:
            return self.steer(parent.state, child_state, truncate=False, exact=True, terminal=terminal)
        cache = self.__dict__.setdefault("_steer_cache", {})
        key = (parent.id, child_id, bool(terminal))
        if key in cache:
            self.stats.extra["steer_cache_hits"] = self.stats.extra.get("steer_cache_hits", 0) + 1
            return cache[key]
        seg = self.steer(parent.state, child_state, truncate=False, exact=True, terminal=terminal)
        if len(cache) >= cap:
            del cache[next(iter(cache))]
        cache[key] = seg
        return seg

    def connect_goal(self, new: Node) -> Node | None:
        """Goal connection: one exact edge ``new`` → goal (within ``max_connection_duration_s``) when its lower-bound
        cost beats the best solution so far; the new goal node or None. Without it a solution needs a goal sample
        (5 %) whose nearest node happens to reach the goal within one truncated 1 s edge."""
        p = self.problem
        lb = p.duration_lower_bound(new.state, p.goal)
        if lb > p.max_connection_duration_s + 1e-9:
            return None
        best = self.best_goal()
        bound = new.cost + self.cost.duration_weight * lb
        if best is not None and bound >= best.cost - 1e-12:
            return None
        self.stats.extra["goal_connections"] = self.stats.extra.get("goal_connections", 0) + 1
        seg = self.steer(new.state, p.goal, truncate=False, exact=True, terminal=True)
        if seg is None or not seg.terminal:
            return None
        if best is not None and not self.cost.needs_tubes and new.cost + self.cost.edge(seg) >= best.cost - 1e-12:
            return None
        chk = self.check_edge(new, seg)
        if not chk.feasible or (best is not None and new.cost + chk.cost >= best.cost - 1e-12):
            return None
        return self.add_edge(new, p.goal.copy(), seg, chk, True)

    def check_edge(self, parent: Node, seg: Segment) -> EdgeCheck:
        """IsRobust / CollisionFree of one edge from ``parent`` by the planner's validator."""
        return self.validator.check(self, seg, parent.cond, parent.payload)

    def add_edge(self, parent: Node, state, seg: Segment, chk: EdgeCheck, is_goal: bool) -> Node:
        """:meth:`add_node` for an edge that passed ``chk``."""
        return self.add_node(parent, state, seg, chk.cost, chk.final, chk.payload, chk.tubes, is_goal)

    def path_segments(self, node: Node) -> list[Segment]:
        return [n.segment for n in path_to(node)[1:]]

    def finish_stats(self) -> None:
        self.stats.nodes = sum(1 for n in self.nodes if n.alive)
        self.stats.extra["nn_rebuilds"] = self.nn.rebuilds

    # ------------------------------------------------------------------ subtree updates after a rewire
    def stage_subtree(self, node: Node, new_parent: Node, seg: Segment, chk: EdgeCheck):
        """New (cost, cond, tubes, edge cost) for ``node`` under ``new_parent`` (edge ``seg`` that passed ``chk``) and
        every descendant. When the validator chains conditions (robust, learned tubes) or the cost needs tubes, every
        descendant edge is re-checked from its new conditions (§4.1.2: the robust planners re-solve the ODEs); None if
        a descendant no longer passes (or the time limit passed)."""
        staged = {node.id: (new_parent.cost + chk.cost, chk.final, chk.tubes, chk.cost)}
        if not self.validator.chains_conditions and not self.cost.needs_tubes:
            # costs shift; nothing else changes
            delta = staged[node.id][0] - node.cost
            for n in subtree(node)[1:]:
                staged[n.id] = (n.cost + delta, n.cond, n.tubes, n.edge_cost)
            return staged
        for n in subtree(node)[1:]:
            if self.timed_out():
                return None  # refuse the rewire rather than overrun the time limit
            pc = staged[n.parent.id]
            c = self.validator.check(self, n.segment, pc[1], n.payload)
            if not c.feasible:
                return None
            staged[n.id] = (pc[0] + c.cost, c.final, c.tubes, c.cost)
        return staged

    def commit_rewire(self, node: Node, new_parent: Node, seg: Segment, staged) -> None:
        with self.timer("tree"):
            if node.parent is not None:
                node.parent.children.remove(node)
            node.parent = new_parent
            new_parent.children.append(node)
            node.segment = seg
            for n in subtree(node):
                n.cost, n.cond, n.tubes, n.edge_cost = staged[n.id]
        self.stats.rewires += 1
