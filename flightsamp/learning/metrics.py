"""Accuracy metrics of learned tubes (thesis §5.3.1, eq. 5.2). Pure numpy.

MAE_{r_q} = MAE(‖r_q‖, ‖r̂_q‖) over every sample of every sequence (m), and likewise MAE_u and MAE_{r_u}
(in (rad/s)² for the quadrotor, rad/s for the diff drive). Sequences of a split have equal lengths, so the mean
over all samples is the thesis's mean over sequences of per-sequence means.
"""

from __future__ import annotations

import numpy as np


def norm_mae(true: np.ndarray, pred: np.ndarray) -> float:
    """Mean absolute error between the Euclidean norms of ``true`` and ``pred`` (…, k), eq. 5.2."""
    t = np.linalg.norm(np.asarray(true, dtype=np.float64), axis=-1)
    p = np.linalg.norm(np.asarray(pred, dtype=np.float64), axis=-1)
    return float(np.mean(np.abs(t - p)))


def tube_metrics(r_q, r_u, u, r_q_hat, r_u_hat, u_hat) -> dict:
    """{"mae_rq_m", "mae_u", "mae_ru"} of eq. 5.2, plus the mean norms of the truth for relative errors."""
    return {
        "mae_rq_m": norm_mae(r_q, r_q_hat),
        "mae_u": norm_mae(u, u_hat),
        "mae_ru": norm_mae(r_u, r_u_hat),
        "mean_norm_rq_m": float(np.mean(np.linalg.norm(r_q, axis=-1))),
        "mean_norm_u": float(np.mean(np.linalg.norm(u, axis=-1))),
        "mean_norm_ru": float(np.mean(np.linalg.norm(r_u, axis=-1))),
    }


__all__ = ["norm_mae", "tube_metrics"]
