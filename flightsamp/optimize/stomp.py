"""SASTOMP: sensitivity-aware STOMP (thesis Algorithm 6.3, §6.1.2.2; Kalakrishnan et al. 2011).

Discretisation: the interior knots of every piece (the junctions of its kinospline segments; the ``list_d``
states stay fixed), per position axis — instead of the thesis's dt samples, so that every candidate stays a chain
of kinosplines that a plan file reproduces. Per axis and per piece, A is the second finite-difference matrix of
the knots with fixed ends, R⁻¹ = (AᵀA)⁻¹ and M = R⁻¹ with each column scaled to a maximum of 1/n (lines 2–4).
Each iteration draws K noisy trajectories with noise ε ~ N(0, σ² R⁻¹/max R⁻¹) per axis (line 6); the cost of a
rollout is eq. 6.1 at its last step plus 1.0 when it is infeasible (robust check: saturation or collision with
tubes), 0 elsewhere, so the cost-to-go of every knot is that sum and the probabilities are
P_k = exp(−h (S_k − min S)/(max S − min S)) normalised (lines 8–9); δq = M Σ_k P_k ε_k (lines 10–11). The updated
trajectory replaces the best only when it is cheaper and robust (the robust-preserving variant), otherwise the
best is kept and the next iteration samples again. With ``optimize_gains`` every rollout also gets gains drawn
within 50–150 % of nominal and the update keeps the gains of the lowest-cost feasible rollout.
"""

from __future__ import annotations

import numpy as np

from flightsamp.optimize.base import LocalOptimizer
from flightsamp.optimize.knots import knot_states, n_knots, plain_ok, rebuild


def smoothing(n: int) -> tuple[np.ndarray, np.ndarray]:
    """(R⁻¹ normalised to max 1, M) for n interior knots with fixed ends."""
    A = np.zeros((n + 1, n))
    for i in range(n + 1):
        if i < n:
            A[i, i] = 1.0
        if i > 0:
            A[i, i - 1] = -1.0
    A2 = np.diff(np.vstack([np.zeros(n), A, np.zeros(n)]), axis=0)  # second differences with zero ends
    R_inv = np.linalg.inv(A2.T @ A2)
    M = R_inv / (R_inv.max(axis=0, keepdims=True) * n)
    return R_inv / R_inv.max(), M


class SASTOMP(LocalOptimizer):
    """Parameters: ``rollouts`` K (10), ``sigma`` noise, m (0.2), ``h`` sensitivity of the probabilities (10);
    and :class:`LocalOptimizer`'s."""

    name = "stomp"

    def __init__(self, rollouts: int = 10, sigma: float = 0.2, h: float = 10.0, **kw):
        super().__init__(**kw)
        if rollouts < 2 or not sigma > 0:
            raise ValueError("stomp needs rollouts >= 2 and sigma > 0")
        self.K, self.sigma, self.h = int(rollouts), float(sigma), float(h)

    def _setup(self) -> None:
        self._blocks = []  # per piece: (first knot, n, chol(R_inv), M)
        i = 0
        for knots in knot_states(self.best.candidate):
            n = len(knots)
            if n:
                R, M = smoothing(n)
                self._blocks.append((i, n, np.linalg.cholesky(R + 1e-12 * np.eye(n)), M))
            i += n

    def _noise(self, nk: int) -> np.ndarray:
        eps = np.zeros((nk, 3))
        for i, n, L, _ in self._blocks:
            eps[i : i + n] = self.sigma * (L @ self.rng.standard_normal((n, 3)))
        return eps

    def _iterate(self) -> None:
        best = self.best.candidate
        nk = n_knots(best)
        if nk == 0 or not self.optimize_trajectory:
            if self.optimize_gains:
                self.offer(self.evaluate([best.with_gains(self.draw_gains())]))
            return
        if not self._blocks or sum(n for _, n, _, _ in self._blocks) != nk:
            self._setup()
        eps, cands = [], []
        for _ in range(self.K):
            e = self._noise(nk)
            c = rebuild(self.problem, best, e, self.draw_gains())
            if c is not None:
                eps.append(e)
                cands.append(c)
        if len(cands) < 2:
            return
        evs = self.evaluate(cands)
        S = np.empty(len(evs))
        for k, ev in enumerate(evs):
            self.nrobust += 1
            feasible = plain_ok(self.problem, ev.candidate, best) and self.problem.is_robust(ev)
            S[k] = ev.cost + (0.0 if feasible else 1.0)
        span = S.max() - S.min()
        P = np.exp(-self.h * (S - S.min()) / span) if span > 0 else np.ones_like(S)
        P /= P.sum()
        dq = np.einsum("k,kij->ij", P, np.stack(eps))
        for i, n, _, M in self._blocks:
            dq[i : i + n] = M @ dq[i : i + n]  # line 11
        gains = evs[int(np.argmin(S))].candidate.gains
        upd = rebuild(self.problem, best, dq, gains)
        if upd is None or not plain_ok(self.problem, upd, best):
            return
        self.offer(self.evaluate([upd]))
