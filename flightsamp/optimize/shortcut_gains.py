"""SAShortcut on the accuracy cost, with controller gains (thesis §6.1.2.2 "Shortcut", §6.2.4).

Each iteration draws two times t₁ < t₂ inside one piece of the current best trajectory (a piece joins two
successive ``list_d`` states, which a shortcut must not skip) and builds the candidate: the piece up to t₁ (the
segment holding t₁ truncated there with a zero-jerk cut), a kinospline from that cut's end state to q(t₂), a
kinospline q(t₂) → the end of the segment holding t₂, the rest unchanged (continuous up to the jerk).
With ``optimize_gains`` the candidate also gets gains drawn uniformly within
50–150 % of the nominal ones (§6.2.4); with ``optimize_trajectory=False`` only the gains are drawn. The new pieces
are plainly checked (CollisionFree), the whole candidate is tracked from the root conditions (SolveODEs) and, if
cheaper, robustly checked before it replaces the best. ``batch`` candidates are drawn per iteration and solved
in one parallel call (``batch=1`` is the thesis's algorithm).

Gain moves (``gain_moves``): ``"uniform"`` is the thesis's rule, fresh uniform gains with every candidate; a
trajectory shortcut is then kept only if the random gains drawn with it do not undo its gain, and the 12 gains are a
pure random search. ``"mixed"`` (default) makes each candidate, with equal probability, the thesis's move, a shortcut
with the best gains, or the best trajectory with a local gain step
(:meth:`~flightsamp.optimize.base.LocalOptimizer.step_gains`, σ = 0.1 on about 30 % of the gains, clipped to the
range): the same search space and acceptance rule, with moves that can descend (docs/optimize.md compares the two).
"""

from __future__ import annotations

from flightsamp.optimize.base import Candidate, LocalOptimizer
from flightsamp.optimize.shortcut import draw_times, shortcut_piece


class SAShortcutGains(LocalOptimizer):
    """Robust shortcut of trajectory and/or gains on the accuracy cost.

    Parameters
    ----------
    batch : candidates per iteration, solved in one parallel ODE call.
    min_gap_s : shortest t₂ − t₁, s.
    (and :class:`LocalOptimizer`'s optimize_trajectory, optimize_gains, gain_range, callback)
    """

    name = "shortcut"

    GAIN_MOVES = ("mixed", "uniform")

    def __init__(self, batch: int = 1, min_gap_s: float = 0.1, gain_moves: str = "mixed", **kw):
        super().__init__(**kw)
        if batch < 1:
            raise ValueError("batch must be >= 1")
        if gain_moves not in self.GAIN_MOVES:
            raise ValueError(f"gain_moves must be one of {self.GAIN_MOVES}, got {gain_moves!r}")
        self.batch = int(batch)
        self.min_gap_s = float(min_gap_s)
        self.gain_moves = gain_moves

    def _iterate(self) -> None:
        best = self.best.candidate
        cands = []
        for _ in range(self.batch):
            if self.gain_moves == "uniform" or not self.optimize_gains:
                move = 0
            else:  # gains only: no "best gains" move (it would repeat the best)
                move = int(self.rng.integers(3)) if self.optimize_trajectory else 2 * int(self.rng.integers(2))
            if move == 2:  # the best trajectory, a local gain step
                cands.append(best.with_gains(self.step_gains()))
                continue
            gains = self.draw_gains() if move == 0 else best.gains
            if not self.optimize_trajectory:
                cands.append(best.with_gains(gains))
                continue
            drawn = draw_times(self.rng, best, self.min_gap_s)
            if drawn is None:
                continue
            k, t1, t2 = drawn
            segs = shortcut_piece(self.problem, best, k, t1, t2)
            if segs is not None:
                cands.append(Candidate(best.replace_piece(k, segs).segments, best.replace_piece(k, segs).pieces, gains))
        if cands:
            self.offer(self.evaluate(cands))
