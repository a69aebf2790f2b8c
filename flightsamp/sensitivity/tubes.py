"""Tube radii and sensitivity costs (thesis eq. 3.7-3.8, 4.1, 4.2, 6.1), over the ellipsoid or the box.

Pure functions over arrays; the kernels of :mod:`flightsamp.sensitivity.closed_loop` already return the
radii, these functions serve the planners and optimisers and are the reference the tests check against.

The two uncertainty sets (``UncertainParameters.set``, ``[uncertainty] set`` of a mission), to first order in Δp
(δq ≈ Π Δp), with W = diag(δp²):

- ``"ellipsoid"``: Δpᵀ W⁻¹ Δp ≤ 1 (eq. 3.5). The largest |n_iᵀ δq| over it is r_i = √(Σ_j Π_ij² δp_j²) (eq. 3.8).
- ``"box"``: |Δp_j| ≤ δp_j for every j (each parameter anywhere in its own range). The largest |n_iᵀ δq| over it is
  r_i = Σ_j |Π_ij| δp_j, reached at the corner Δp_j = sign(Π_ij) δp_j.

Relations (Cauchy–Schwarz on the n_p terms |Π_ij| δp_j): r_ell ≤ r_box ≤ √n_p r_ell, component by component. The
box contains the ellipsoid with the same semi-axes δp (so r_box ≥ r_ell), and is contained in that ellipsoid scaled
by √n_p (so r_box ≤ √n_p r_ell); the ellipsoid tube of √n_p δp would bound the box too, loosely. Both are
first-order bounds: the true deviation adds O(|Δp|²).
"""

from __future__ import annotations

import numpy as np

#: Above this many uncertain parameters, :func:`sensitivity_norm` over the box bounds the worst case by Σ_i r_i²
#: instead of enumerating the 2^(n_p − 1) corner pairs.
MAX_CORNER_PARAMS = 12


def _check_set(kind: str) -> None:
    if kind not in ("ellipsoid", "box"):
        raise ValueError(f"uncertainty set must be 'ellipsoid' or 'box', got {kind!r}")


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


def radii(Pi: np.ndarray, delta: np.ndarray, set: str = "ellipsoid") -> np.ndarray:
    """The worst-case deviation of each component to first order, shape (..., n): over the ellipsoid
    Δpᵀ W⁻¹ Δp ≤ 1, r_i = √(n_iᵀ K_Π n_i) (eq. 3.8); over the box |Δp_j| ≤ δp_j, r_i = Σ_j |Π_ij| δp_j.

    Parameters
    ----------
    Pi : (..., n, n_p) sensitivity (Π, Θ, or any linear map of them).  delta : (n_p,) δp.
    set : "ellipsoid" or "box".
    """
    _check_set(set)
    S = Pi * np.asarray(delta)
    if set == "box":
        return np.sum(np.abs(S), axis=-1)
    return np.sqrt(np.sum(S**2, axis=-1))


def box_corners(n_p: int) -> np.ndarray:
    """The 2^(n_p − 1) sign vectors (n_p, 2^(n_p − 1)) with a first entry +1: one of each ± pair of box corners."""
    k = np.arange(2 ** max(n_p - 1, 0))
    bits = (k[None, :] >> np.arange(max(n_p - 1, 0))[:, None]) & 1
    return np.vstack([np.ones((1, len(k))), 1.0 - 2.0 * bits]) if n_p else np.zeros((0, 1))


def box_worst_case_sq(Pi: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """max over the box |Δp_j| ≤ δp_j of ‖Π Δp‖², shape (...,): the box's counterpart of λ_max(Π W Πᵀ), which is the
    same maximum over the ellipsoid. ‖Π Δp‖² is convex in Δp, so the maximum is at a corner; with more than
    :data:`MAX_CORNER_PARAMS` parameters the bound Σ_i r_i² (r_i the box radii, at most n times the maximum) is
    returned instead of the 2^(n_p − 1) corners."""
    S = Pi * np.asarray(delta)
    n_p = S.shape[-1]
    if n_p > MAX_CORNER_PARAMS:
        return np.sum(np.sum(np.abs(S), axis=-1) ** 2, axis=-1)
    return np.max(np.sum((S @ box_corners(n_p)) ** 2, axis=-2), axis=-1)


def sensitivity_norm(Pi: np.ndarray, delta: np.ndarray, p: float = 8.0, indices=None, set: str = "ellipsoid") -> np.ndarray:
    """Over the ellipsoid, the smooth maximum of the eigenvalues λ_i of K_Π (eq. 4.1): (Σ λ_i^p)^(1/p), λ_max being
    the largest ‖Π Δp‖² over the ellipsoid; over the box, that largest ‖Π Δp‖² over the box
    (:func:`box_worst_case_sq`, a maximum already, not smoothed).

    Parameters
    ----------
    Pi : (..., n, n_p).  delta : (n_p,).
    p : p-norm exponent (8 as the thesis's code; the ellipsoid only).
    indices : state components whose block of K_Π is used (default: all; use the position
        components for a metric in metres², as the planners do).
    set : "ellipsoid" or "box".

    Returns
    -------
    (...,) in squared state units.
    """
    _check_set(set)
    P = Pi if indices is None else Pi[..., list(indices), :]
    if set == "box":
        return box_worst_case_sq(P, delta)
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
