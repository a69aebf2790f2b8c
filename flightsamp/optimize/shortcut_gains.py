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

Gain moves (``gain_moves``): ``"uniform"`` is the thesis's rule, fresh uniform gains with every candidate. A
trajectory shortcut is then kept only if the random gains drawn with it happen not to undo its gain, and the 12 gains
are a pure random search: on the ring mission, 5 of 13 486 candidates were accepted in 90 s. ``"mixed"`` (default)
makes each candidate, with equal probability, the thesis's move, a shortcut with the best gains, or the best
trajectory with a local gain step (:meth:`~flightsamp.optimize.base.LocalOptimizer.step_gains`, σ = 0.1 on about
30 % of the gains, clipped to the range): the same search space and acceptance rule, with moves that can descend
(ring mission seed 0, 90 s each, the tip cost at the list_d samples as it was then: uniform 5 accepted, cost
0.064 → 0.034; mixed 837 accepted, → 0.020).
"""

from __future__ import annotations

import numpy as np

from flightsamp.optimize.base import Candidate, LocalOptimizer
from flightsamp.planning.base import cut_segment


def locate(segments, t: float):
    """(index, local time) of time ``t`` along a chain of segments."""
    acc = 0.0
    for i, s in enumerate(segments):
        if t < acc + s.duration or i == len(segments) - 1:
            return i, min(max(t - acc, 0.0), s.duration)
        acc += s.duration
    raise ValueError("empty chain")


def state_at(seg, t_local: float) -> np.ndarray:
    """Kinospline state (4, 3) of a segment at local time ``t_local``."""
    return np.ascontiguousarray(seg.spline.state(t_local)[:, :3])


def piece_end(problem, cand: Candidate, k: int) -> np.ndarray:
    """The ``list_d`` state piece ``k`` ends at (the goal for the last piece)."""
    if k == len(cand.pieces) - 1:
        return problem.problem.goal
    a, b = cand.piece_bounds()[k]
    return cand.segments[b - 1].end_state


def truncate_segment(seg, t_local: float, dt: float, zero_jerk: bool = False):
    """The segment cut at ``t_local`` (not terminal): the exact restriction, or with ``zero_jerk`` the zero-jerk cut
    (:func:`~flightsamp.planning.base.cut_segment`), whose end state a jerk-continuous shortcut starts from."""
    return cut_segment(seg, t_local, dt, zero_jerk=zero_jerk)


def shortcut_piece(aprob, cand: Candidate, k: int, t1: float, t2: float, q1=None, q2=None, check=True):
    """The segments of piece ``k`` with a shortcut from local time t₁ to t₂ (states q₁, q₂ if given: the extended
    shortcut's samples off the trajectory); None when steering or the plain check fails."""
    p = aprob.problem
    a, b = cand.piece_bounds()[k]
    segs = cand.segments[a:b]
    last_piece = k == len(cand.pieces) - 1
    i, l1 = locate(segs, t1)
    j, l2 = locate(segs, t2)
    # the head ends with a zero-jerk cut and the shortcut starts from its end state, so the path is continuous up to
    # the jerk; a given q₁ (extended shortcut) is joined to the head's end state by its own link (``_join``)
    head = truncate_segment(segs[i], l1, p.dt_s, zero_jerk=True) if l1 > 1e-9 else None
    if q1 is None:
        q1 = state_at(segs[i], l1) if head is None else np.ascontiguousarray(head.end_state)
    q2 = state_at(segs[j], l2) if q2 is None else q2
    if segs[j].duration - l2 < 1e-6:
        return None
    terminal = last_piece and j == len(segs) - 1
    end = p.goal if terminal else segs[j].end_state
    short = p.steer(q1, q2, truncate=False)
    rest = None if short is None else p.steer(q2, end, truncate=False, terminal=terminal)
    if rest is None:
        return None
    if check and not (aprob.collision_free(short) and aprob.collision_free(rest)):
        return None
    out = list(segs[:i])
    if head is not None:
        out.append(head)
    out += [short, rest]
    out += list(segs[j + 1 :])
    return out


def piece_durations(cand: Candidate) -> np.ndarray:
    return np.array([sum(s.duration for s in cand.segments[a:b]) for a, b in cand.piece_bounds()])


def draw_times(rng: np.random.Generator, cand: Candidate, min_gap_s: float):
    """(piece, t₁, t₂): a piece drawn with probability ∝ its duration, two sorted uniform times in it."""
    d = piece_durations(cand)
    k = int(rng.choice(len(d), p=d / d.sum()))
    t1, t2 = np.sort(rng.uniform(0.0, d[k], 2))
    if t2 - t1 < min_gap_s:
        return None
    return k, float(t1), float(t2)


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
