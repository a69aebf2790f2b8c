"""SARRT and SARRT*: sensitivity-aware RRT / RRT* (thesis §4.1.2, Algorithms 4.1–4.3).

Every candidate edge is tracked by the closed loop from its parent's conditions S₀ = S_F(parent) (SolveODEs),
giving the nominal states and inputs and the tubes r_q, r_u, and kept only when it is robustly feasible
(IsRobust: u_n ± r_u within the input limits, the position tube inside the bounds and clear of obstacles). The
new node stores the edge's S_F. A rewire of SARRT* changes the conditions of the whole subtree, so every
descendant edge is re-solved and re-checked (Alg. 4.3 line 11); a rewire that would make a descendant
non-robust is refused (the tree stays robust and keeps its nodes).
"""

from __future__ import annotations

from flightsamp.planning.edges import RobustEdges
from flightsamp.planning.rrt import RRT
from flightsamp.planning.rrt_star import RRTStar


class SARRT(RRT):
    """Sensitivity-aware RRT: robust checks with tubes chained through S_F (Table 6.1)."""

    name = "sarrt"
    robust = True
    edge_validator = RobustEdges


class SARRTStar(RRTStar):
    """Sensitivity-aware RRT* (Algorithm 4.1): robust extension, optimal connection and rewiring."""

    name = "sarrt_star"
    robust = True
    edge_validator = RobustEdges
