"""Knot parametrisation of a candidate for the optimisers that move states (SASTOMP, COBYLA).

The knots of piece k are the junctions between its segments (its two ends, ``list_d`` states, are fixed).
:func:`rebuild` moves the knot positions by ``offsets`` (n_knots, 3) and re-steers knot to knot with exact
kinosplines (velocities and accelerations of the knots kept); None when a steer fails.
"""

from __future__ import annotations

import numpy as np

from flightsamp.optimize.base import Candidate


def knot_states(cand: Candidate) -> list[list[np.ndarray]]:
    """Per piece, the interior knot states (4, 3)."""
    return [[s.end_state.copy() for s in cand.segments[a : b - 1]] for a, b in cand.piece_bounds()]


def n_knots(cand: Candidate) -> int:
    return sum(n - 1 for n in cand.pieces)


def rebuild(aprob, cand: Candidate, offsets: np.ndarray, gains=None) -> Candidate | None:
    """The candidate with knot positions moved by ``offsets`` (n_knots, 3) (planar altitude kept)."""
    p = aprob.problem
    offsets = np.asarray(offsets, dtype=float).reshape(-1, 3)
    segs, pieces, i = [], [], 0
    n_pieces = len(cand.pieces)
    for k, ((a, b), knots) in enumerate(zip(cand.piece_bounds(), knot_states(cand))):
        if not knots or not np.any(offsets[i : i + len(knots)]):
            segs += cand.segments[a:b]
            pieces.append(b - a)
            i += len(knots)
            continue
        start = cand.segments[a].start
        end = p.goal if k == n_pieces - 1 else cand.segments[b - 1].end_state
        chain = [start]
        for s in knots:
            q = s.copy()
            q[:3, 0] += offsets[i]
            i += 1
            chain.append(p.project(q))
        chain.append(end)
        new = []
        for m in range(len(chain) - 1):
            terminal = k == n_pieces - 1 and m == len(chain) - 2
            seg = p.steer(chain[m], chain[m + 1], truncate=False, terminal=terminal)
            if seg is None:
                return None
            new.append(seg)
        segs += new
        pieces.append(len(new))
    return Candidate(tuple(segs), tuple(pieces), cand.gains if gains is None else gains)


def plain_ok(aprob, cand: Candidate, reference: Candidate) -> bool:
    """CollisionFree on the segments that differ from ``reference``."""
    old = {id(s) for s in reference.segments}
    return all(aprob.collision_free(s) for s in cand.segments if id(s) not in old)
