"""RandUP-RRT (Wu et al. 2022; the thesis's baseline of Table 6.1, §6.2.3).

An RRT whose nodes carry M particles: closed-loop states of the robot under M parameter vectors drawn once per
run uniformly in the box p_n ± δp. Extending a node propagates every particle along the desired edge (the
controller on p_n, as for the tubes) from its own state at the node, and the edge is kept when every particle is
collision-free, inside the bounds and unsaturated (:class:`~flightsamp.planning.edges.ParticleEdges`). No ε-padding
(as in the thesis): the particles' hull estimates the reachable set from inside, so the plan is robust only as far
as the particles cover it.
"""

from __future__ import annotations

from flightsamp.planning.edges import ParticleEdges
from flightsamp.planning.rrt import RRT


class RandUPRRT(RRT):
    """RRT with RandUP reachable-set particles (``n_particles`` = 20, no padding)."""

    name = "randup_rrt"
    robust = True
    tube_costs = False
    edge_validator = ParticleEdges

    @classmethod
    def default_options(cls) -> dict:
        return {**super().default_options(), "n_particles": 20}

    def _solve(self, rng, stop):
        m = int(self.options["n_particles"])
        if m < 1:
            raise ValueError("n_particles must be at least 1")
        self.validator.draw(self.problem.closed_loop, rng, m)
        return super()._solve(rng, stop)
