"""RandUP-RRT (Wu et al. 2022; the thesis's baseline of Table 6.1, §6.2.3).

An RRT whose nodes carry M particles: closed-loop states of the robot under M parameter vectors drawn once per
run uniformly in the box p_n ± δp. Extending a node propagates every particle along the desired edge (the
controller on p_n, as for the tubes) from its own state at the node, and the edge is kept when every particle is
collision-free, inside the bounds and unsaturated. No ε-padding (as in the thesis): the particles' hull
estimates the reachable set from inside, so the plan is robust only as far as the particles cover it.
"""

from __future__ import annotations

import numpy as np

from flightsamp.planning.rrt import RRT


class RandUPRRT(RRT):
    """RRT with RandUP reachable-set particles (``n_particles`` = 20, no padding)."""

    name = "randup_rrt"
    robust = True
    tube_costs = False
    check_mode = "particles"

    @classmethod
    def default_options(cls) -> dict:
        return {**super().default_options(), "n_particles": 20}

    def _solve(self, rng, stop):
        cl = self.problem.closed_loop
        m = int(self.options["n_particles"])
        if m < 1:
            raise ValueError("n_particles must be at least 1")
        self.particles = cl.uncertainty.sample_box(rng, m)
        self._pv = np.stack([cl.parameter_vector(cl.nominal.with_values(cl.uncertainty.names, p)) for p in self.particles])
        return super()._solve(rng, stop)

    def root_payload(self):
        s0 = self.problem.root_conditions.state
        return np.repeat(s0[None, :], len(self.particles), axis=0)

    def check_particles(self, parent, seg):
        p = self.problem
        cl = p.closed_loop
        m = len(self.particles)
        qd = seg.desired.samples[None]
        n = np.array([len(seg.desired)], dtype=np.int64)
        S0 = np.zeros((1, parent.payload.shape[1], 0))
        outs = []
        with self.timer("tubes"):
            # one rollout per particle from its own state (the single-trajectory kernel: no thread-pool launch per edge)
            for k in range(m):
                outs.append(cl._run(qd, n, seg.desired.dt_s, parent.payload[k : k + 1], S0, self._pv[k : k + 1], False, with_tangents=False))
        out = {key: np.concatenate([o[key] for o in outs]) for key in ("s_n", "u_n", "s_final")}
        self.stats.tube_calls += 1
        nq = cl.n_q
        q = out["s_n"][..., :nq].reshape(-1, nq)
        u = out["u_n"].reshape(-1, out["u_n"].shape[-1])
        with self.timer("collision"):
            ok = p.checker.check_inputs(u).feasible and p.checker.check_states(q).feasible
        self.stats.checks += 1
        return ok, (out["s_final"][:, :nq].copy() if ok else None)
