"""SAExtendedShortcut (thesis Algorithm 6.4, §6.2.4, appendix C).

Each iteration draws two times t₁ < t₂ inside one piece of the best trajectory (a piece joins two successive
``list_d`` states) and K states around each (line 4): positions uniform in the ball of radius δ
(``sampling="uniform"``) or Gaussian with standard deviation δ per axis (``"gaussian"``, the thesis's best:
K = 1, δ = 0.1 m in free space, δ = 0.01 m among obstacles) in the problem's state space (3-D for kinosplines, whose
velocities and accelerations are the trajectory's; 2-D for diff-drive poses, whose heading is the trajectory's).
Every pair (q₁, q₂) gives a shortcut q₁ → q₂, plainly checked (CollisionFree, lines 5–8); a collision-free one
becomes the piece start → q₁ → q₂ → piece end (lines 9–11; we keep the trajectory up to t₁ and from t₂ to the
end of its segment instead of re-steering from the piece start, which a single kinospline from rest cannot
follow). The K² candidates are solved in one parallel ODE call (lines 12–15) and the cheapest robust one below
the best replaces it (lines 16–18). With ``optimize_gains`` every candidate also gets gains drawn within
50–150 % of nominal.
"""

from __future__ import annotations

import numpy as np

from flightsamp.optimize.base import Candidate, LocalOptimizer
from flightsamp.optimize.shortcut import draw_times, locate, shortcut_piece


class SAExtendedShortcut(LocalOptimizer):
    """Parameters: ``k`` samples per state, ``delta`` ball radius / standard deviation (m), ``sampling``
    ("gaussian" or "uniform"), ``min_gap_s``; and :class:`LocalOptimizer`'s."""

    name = "extended_shortcut"

    def __init__(self, k: int = 1, delta: float = 0.1, sampling: str = "gaussian", min_gap_s: float = 0.1, **kw):
        super().__init__(**kw)
        if k < 1 or not delta > 0 or sampling not in ("gaussian", "uniform"):
            raise ValueError("extended_shortcut needs k >= 1, delta > 0 and sampling 'gaussian' or 'uniform'")
        self.k, self.delta, self.sampling, self.min_gap_s = int(k), float(delta), sampling, float(min_gap_s)

    def _around(self, state: np.ndarray) -> list[np.ndarray]:
        """SampleOnTraj: K states around ``state``, positions moved in the problem's state space
        (:meth:`Problem.moved_state <flightsamp.planning.base.Problem.moved_state>`: n = 3 for kinosplines, the
        planar altitude kept; n = 2 for poses, the heading kept)."""
        p = self.problem.problem
        n = p.space.n_position
        out = []
        for _ in range(self.k):
            if self.sampling == "gaussian":
                d = self.rng.normal(0.0, self.delta, n)
            else:
                d = self.rng.standard_normal(n)
                d *= self.delta * self.rng.random() ** (1 / n) / max(np.linalg.norm(d), 1e-12)
            out.append(p.moved_state(state, d))
        return out

    def _iterate(self) -> None:
        best = self.best.candidate
        if not self.optimize_trajectory:
            self.offer(self.evaluate([best.with_gains(self.draw_gains())]))
            return
        drawn = draw_times(self.rng, best, self.min_gap_s)
        if drawn is None:
            return
        kp, t1, t2 = drawn
        a, b = best.piece_bounds()[kp]
        segs = best.segments[a:b]
        i, l1 = locate(segs, t1)
        j, l2 = locate(segs, t2)
        Q1 = self._around(self.problem.problem.state_at(segs[i], l1))
        Q2 = self._around(self.problem.problem.state_at(segs[j], l2))
        cands = []
        for q1 in Q1:
            for q2 in Q2:
                new = shortcut_piece(self.problem, best, kp, t1, t2, q1=q1, q2=q2)
                if new is None:
                    continue
                # the jump at t1 from the trajectory to q1 is a steer too (part of the "start" piece)
                joined = self._join(best, kp, t1, q1, new)
                if joined is not None:
                    c = best.replace_piece(kp, joined)
                    cands.append(Candidate(c.segments, c.pieces, self.draw_gains()))
        if cands:
            self.offer(self.evaluate(cands))

    def _join(self, best, kp, t1, q1, new):
        """Insert a steer from the trajectory state at t₁ to the sampled q₁ (Steer(q_init, q₁) of line 9)."""
        p = self.problem.problem
        a, b = best.piece_bounds()[kp]
        i, l1 = locate(best.segments[a:b], t1)
        n_before = i + (1 if l1 > 1e-9 else 0)
        # from the end of the head's zero-jerk cut (shortcut_piece), so the link starts at jerk 0 where the path is
        q_on = np.ascontiguousarray(new[n_before - 1].end_state) if l1 > 1e-9 else p.state_at(best.segments[a + i], l1)
        link = p.steer(q_on, q1, truncate=False)
        if link is None or not self.problem.collision_free(link):
            return None
        return [*new[:n_before], link, *new[n_before:]]
