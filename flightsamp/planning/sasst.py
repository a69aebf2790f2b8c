"""SASST*: sensitivity-aware SST* (thesis §4.1.3, Algorithm 4.4).

SST* whose single edge per iteration is tracked by the closed loop from the selected node's S_F and robustly
checked (lines 12–14); the default objective is the sensitivity integral (eq. 4.2). One ODE solve per
iteration instead of the tens of SARRT*.
"""

from __future__ import annotations

from flightsamp.planning.costs import SensitivityCost
from flightsamp.planning.edges import RobustEdges
from flightsamp.planning.sst import SSTStar


class SASSTStar(SSTStar):
    """Sensitivity-aware SST* (robust checks, sensitivity cost by default)."""

    name = "sasst_star"
    robust = True
    edge_validator = RobustEdges

    def __init__(self, problem, cost=None, **options):
        super().__init__(problem, cost if cost is not None else SensitivityCost(), **options)
