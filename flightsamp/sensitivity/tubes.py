"""Tube radii and sensitivity costs (thesis eq. 3.7-3.8, 4.1, 4.2, 6.1).

Pure functions over arrays; the kernels of :mod:`flightsamp.sensitivity.closed_loop` already return the
radii, these functions serve the planners and optimisers and are the reference the tests check against.
"""

from __future__ import annotations

import numpy as np


def kernel_matrix(Pi: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """K_Π = Π W Πᵀ with W = diag(δp²) (eq. 3.7).

    Parameters
    ----------
    Pi : (..., n, n_p) sensitivity.  delta : (n_p,) δp.

    Returns
    -------
    (..., n, n)
    """
    Pw = Pi * np.asarray(delta)
    return Pw @ np.swapaxes(Pw, -1, -2)


def radii(Pi: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """r_i = √(n_iᵀ K_Π n_i) (eq. 3.8), the worst-case deviation of each component over the ellipsoid
    Δpᵀ W⁻¹ Δp ≤ 1 to first order; shape (..., n)."""
    return np.sqrt(np.sum((Pi * np.asarray(delta)) ** 2, axis=-1))


def sensitivity_norm(Pi: np.ndarray, delta: np.ndarray, p: float = 8.0, indices=None) -> np.ndarray:
    """Smooth maximum of the eigenvalues λ_i of K_Π (eq. 4.1): (Σ λ_i^p)^(1/p).

    Parameters
    ----------
    Pi : (..., n, n_p).  delta : (n_p,).
    p : p-norm exponent (8 as the thesis's code).
    indices : state components whose block of K_Π is used (default: all; use the position
        components for a metric in metres², as the planners do).

    Returns
    -------
    (...,) in squared state units.
    """
    P = Pi if indices is None else Pi[..., list(indices), :]
    lam = np.clip(np.linalg.eigvalsh(kernel_matrix(P, delta)), 0.0, None)
    lmax = lam.max(axis=-1, keepdims=True)
    safe = np.where(lmax > 0, lmax, 1.0)
    return (safe[..., 0] * np.sum((lam / safe) ** p, axis=-1) ** (1.0 / p)) * (lmax[..., 0] > 0)


def integral_cost(lambda_max: np.ndarray, dt_s: float) -> float:
    """c(q_d) = ∫ λ_max(τ) dτ (eq. 4.2), rectangle rule on the sample grid (each sample covers one dt,
    so the cost of concatenated segments is the sum of their costs)."""
    return float(np.sum(lambda_max) * dt_s)


def radii_pnorm(r: np.ndarray, p: float = 8.0) -> np.ndarray:
    """p-norm of radii of interest along the last axis (λ_k of eq. 6.1)."""
    r = np.abs(np.asarray(r, dtype=float))
    m = r.max(axis=-1, keepdims=True)
    safe = np.where(m > 0, m, 1.0)
    return (safe[..., 0] * np.sum((r / safe) ** p, axis=-1) ** (1.0 / p)) * (m[..., 0] > 0)


def accuracy_cost(r_at_targets: np.ndarray, w1: float = 1.0, w2: float = 1.0, p: float = 8.0) -> float:
    """c = w₁ E[L] + w₂ V[L] with L = [λ_0 … λ_n] the p-norms of the radii of interest at the
    ``list_d`` states (eq. 6.1).

    Parameters
    ----------
    r_at_targets : (n_targets, n_interest) radii of interest (e.g. position, orientation and angular
        velocity components, §6.2.4) at each target state.
    """
    L = radii_pnorm(np.atleast_2d(r_at_targets), p)
    return float(w1 * np.mean(L) + w2 * np.var(L))
