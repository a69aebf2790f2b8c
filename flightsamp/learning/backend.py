"""The learned tube backend: a trained :class:`~flightsamp.learning.models.TubeNet` as a drop-in for the exact
engine's tubes in a tree planner (thesis §6.1.1).

``LearnedTubeBackend.load(path, closed_loop=cl, dt_s=dt)`` loads a model (default: the shipped Chapter-6
quadrotor model, :data:`SHIPPED_MODEL`) and refuses, with :class:`ModelMismatchError`, a closed loop whose system,
uncertain parameters (names, p_n, δp), gains, nominal parameters, integration scheme or dt differ from the ones
its training data were annotated with — the network is only valid for those (§6.2.2).

Models are ``.npz`` weights (:class:`~flightsamp.learning.weights.TubeWeights`, read by NumPy: the shipped models
and what ``flightsamp train -o MODEL.npz`` writes) or torch checkpoints (``.pt``, which need torch, the
``flightsamp[learn]`` extra). This module and the default NumPy/numba engine never import torch.

``predict(desired, h0)`` returns the predicted r_q (position radii), r_u, u along the desired samples and the
final hidden state h_F. A tree node stores h_F (a NumPy vector) as its conditions; predicting an edge from its
parent's h_F is the same computation as one pass over the concatenated desired trajectory from the root.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np

from flightsamp.learning.dataset import Scaling, TubeDataset, closed_loop_signature
from flightsamp.learning.metrics import tube_metrics
from flightsamp.learning.weights import TubeWeights, require_torch
from flightsamp.trajectory import DesiredTrajectory

#: The shipped models (torch-free ``.npz`` weights converted from the ``.pt`` checkpoints beside them by
#: ``tools/export_weights.py``; wheels ship the ``.npz`` only) and their cards. Chapter-6 quadrotor: Lee gains of
#: §6.2.1, dt = 0.05 s, Euler annotation.
MODELS_DIR = Path(__file__).resolve().parent / "models"
SHIPPED_MODEL = MODELS_DIR / "gru_quadrotor_ch6.npz"
SHIPPED_CHECKPOINT = MODELS_DIR / "gru_quadrotor_ch6.pt"
SHIPPED_CARD = MODELS_DIR / "gru_quadrotor_ch6.card.json"
#: The shipped differential-drive model (§5.5: p = [r, d], δp 3 %, DFL gains [1.5, 8.0, 0.2], dt = 0.05 s) and its card.
SHIPPED_DD_MODEL = MODELS_DIR / "gru_diff_drive.npz"
SHIPPED_DD_CHECKPOINT = MODELS_DIR / "gru_diff_drive.pt"
SHIPPED_DD_CARD = MODELS_DIR / "gru_diff_drive.card.json"


class ModelMismatchError(ValueError):
    """The closed loop (or dt) a learned model is asked to serve differs from the one it was trained for."""


@dataclass(frozen=True)
class LearnedTubes:
    """Predictions along N desired samples.

    Attributes
    ----------
    r_q : (N, n_pos)  position tube radii, m (network outputs clipped at 0).
    r_u : (N, n_u)    input tube radii (clipped at 0) (quadrotor: squared rotor speeds, (rad/s)²).
    u : (N, n_u)      nominal inputs (same units).
    final : (state_size,)  hidden state h_F after the last sample (float32): the S_F of a learned tree node.
    """

    r_q: np.ndarray
    r_u: np.ndarray
    u: np.ndarray
    final: np.ndarray


def _diff(a, b, path="") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{path}{k}: {'missing in the model' if k not in a else 'missing in the mission'}")
            else:
                out.extend(_diff(a[k], b[k], f"{path}{k}."))
        return out
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        if len(a) != len(b):
            return [f"{path[:-1]}: model {list(a)} vs mission {list(b)}"]
        if all(isinstance(x, (int, float)) for x in (*a, *b)):
            return [] if np.allclose(a, b, rtol=1e-9, atol=1e-12) else [f"{path[:-1]}: model {list(a)} vs mission {list(b)}"]
        return [] if list(a) == list(b) else [f"{path[:-1]}: model {list(a)} vs mission {list(b)}"]
    if isinstance(a, float) or isinstance(b, float):
        try:
            return [] if np.isclose(float(a), float(b), rtol=1e-9, atol=1e-12) else [f"{path[:-1]}: model {a} vs mission {b}"]
        except (TypeError, ValueError):
            pass
    return [] if a == b else [f"{path[:-1]}: model {a!r} vs mission {b!r}"]


class LearnedTubeBackend:
    """A trained tube model ready for inference, no gradients.

    ``checkpoint``: :class:`~flightsamp.learning.weights.TubeWeights` or a torch
    :class:`~flightsamp.learning.train.Checkpoint` (both give ``scaling``, ``signature``, ``dt_s``, ``info``,
    ``dataset_config``). ``engine``: ``"numpy"`` (default) runs :class:`~flightsamp.learning.inference.NumpyTubeNet`
    — the same function on the float32 weights, NumPy's BLAS and a compiled recurrence, without torch's per-call
    overhead (``tools/bench/learning.py`` times both), and equal to it within torch's own float32 rounding; the same
    weights give the same bits whether they came from the ``.npz`` or the
    ``.pt`` —; ``"torch"`` runs the ``TubeNet`` (needs torch; at most ``threads``
    threads). ``model`` is the ``TubeNet`` when there is one (torch engine, or a torch checkpoint), else the weights.
    """

    def __init__(self, checkpoint, path: Path | None = None, threads: int = 1, engine: str = "numpy"):
        if engine not in ("numpy", "torch"):
            raise ValueError(f"engine must be 'numpy' or 'torch', got {engine!r}")
        self.checkpoint = checkpoint
        self.engine = engine
        if isinstance(checkpoint, TubeWeights):
            self.weights = checkpoint
            self.model = checkpoint.to_torch() if engine == "torch" else checkpoint
        else:
            self.model = checkpoint.model.eval()
            self.weights = TubeWeights.from_checkpoint(checkpoint)
        self.scaling: Scaling = checkpoint.scaling
        self.path = Path(path) if path is not None else None
        self.dt_s = checkpoint.dt_s
        from flightsamp.learning.dataset import feature_slices

        cols = np.concatenate([np.arange(s.start, s.stop) for s in feature_slices(self.scaling.system)])
        self._cols_np = cols
        self._in_bound_np = np.asarray(self.scaling.in_bound, dtype=np.float32)
        self._mean = self.scaling.out_mean
        self._std = self.scaling.out_std
        self.fast = None
        if engine == "numpy":
            from flightsamp.learning.inference import NumpyTubeNet

            self.fast = NumpyTubeNet(self.weights)
        else:
            torch = require_torch("the torch inference engine")
            if threads:
                torch.set_num_threads(max(1, min(int(threads), 2)))
            self._in_bound = torch.tensor(self.scaling.in_bound, dtype=torch.float32)
            self._cols = torch.from_numpy(cols)

    # ------------------------------------------------------------------ loading
    @classmethod
    def load(cls, path=None, *, closed_loop=None, dt_s: float | None = None, threads: int = 1,
             engine: str = "numpy") -> LearnedTubeBackend:
        """Load ``path`` (``.npz`` weights or a ``.pt`` checkpoint; default :data:`SHIPPED_MODEL`); with
        ``closed_loop``/``dt_s``, check they are the model's. A ``.pt`` without torch: :class:`TorchMissingError`."""
        path = Path(path) if path is not None else SHIPPED_MODEL
        if not path.exists():
            raise FileNotFoundError(f"no tube model at {path}")
        if path.suffix == ".npz":
            ck = TubeWeights.load(path)
        else:
            require_torch(f"the torch checkpoint {path.name}")
            from flightsamp.learning.train import Checkpoint

            ck = Checkpoint.load(path)
        b = cls(ck, path, threads, engine)
        if closed_loop is not None or dt_s is not None:
            b.check_compatible(closed_loop, dt_s)
        return b

    def check_compatible(self, closed_loop=None, dt_s: float | None = None) -> None:
        """Raise :class:`ModelMismatchError` listing every difference from the model's training configuration."""
        problems = []
        if closed_loop is not None:
            problems += _diff(self.checkpoint.signature, closed_loop_signature(closed_loop))
        if dt_s is not None and not np.isclose(dt_s, self.dt_s, rtol=1e-12, atol=0):
            problems.append(f"dt_s: model {self.dt_s} vs mission {dt_s}")
        if problems:
            name = self.path.name if self.path else "the tube model"
            raise ModelMismatchError(f"{name} was trained for another closed loop; it is only valid for what it was trained on "
                                     f"(§6.2.2): " + "; ".join(problems))

    @property
    def state_size(self) -> int:
        return self.weights.state_size

    def initial_state(self) -> np.ndarray:
        """h₀ of a tree root on a hovering start (the dataset's initial state): zeros."""
        return np.zeros(self.state_size, dtype=np.float32)

    # ------------------------------------------------------------------ inference
    def _samples(self, desired) -> np.ndarray:
        if isinstance(desired, DesiredTrajectory):
            # np.isclose(dt, self.dt_s, rtol=1e-12, atol=0) on two floats, without its array machinery
            if not abs(desired.dt_s - self.dt_s) <= 1e-12 * abs(self.dt_s):
                raise ModelMismatchError(f"desired trajectory at dt {desired.dt_s} s; the model was trained at {self.dt_s} s")
            return desired.samples
        return np.asarray(desired)

    def _unscale(self, y: np.ndarray):
        y = y.astype(np.float64) * self._std + self._mean
        a, b = self.scaling.n_pos, self.scaling.n_pos + self.scaling.n_u
        return np.maximum(y[..., :a], 0.0), np.maximum(y[..., a:b], 0.0), y[..., b:]  # radii are >= 0

    def predict(self, desired, h0: np.ndarray | None = None) -> LearnedTubes:
        """Tubes and inputs along ``desired`` (DesiredTrajectory or samples (N, n_d)) from hidden state ``h0``."""
        smp = self._samples(desired)
        if self.fast is not None:
            x = np.asarray(smp[:, self._cols_np], dtype=np.float32) / self._in_bound_np
            h = None if h0 is None or self.state_size == 0 else np.asarray(h0, dtype=np.float32).reshape(-1)
            y, hf = self.fast(x, h)
            r_q, r_u, u = self._unscale(y)
            return LearnedTubes(r_q, r_u, u, np.array(hf, dtype=np.float32))
        import torch

        with torch.inference_mode():
            x = torch.from_numpy(np.ascontiguousarray(smp, dtype=np.float32))[:, self._cols].div_(self._in_bound)
            h = None if h0 is None or self.state_size == 0 else torch.from_numpy(np.asarray(h0, dtype=np.float32)).reshape(1, -1)
            y, hf = self.model(x.unsqueeze(0), h)
        r_q, r_u, u = self._unscale(y[0].numpy())
        return LearnedTubes(r_q, r_u, u, hf[0].numpy().copy())

    def predict_batch(self, desired: list, h0: list | None = None) -> list[LearnedTubes]:
        """:meth:`predict` for several trajectories in one call (grouped by length)."""
        smps = [self._samples(d) for d in desired]
        h0 = [None] * len(smps) if h0 is None else h0
        out: list = [None] * len(smps)
        groups: dict = {}
        for i, s in enumerate(smps):
            groups.setdefault(len(s), []).append(i)
        for idx in groups.values():
            if self.fast is not None:
                smp = np.stack([smps[i] for i in idx])
                h = None  # every state h0: zeros, which the network starts from without a copy
                if self.state_size and any(h0[i] is not None for i in idx):
                    h = np.stack([np.zeros(self.state_size, np.float32) if h0[i] is None else
                                  np.asarray(h0[i], np.float32).reshape(-1) for i in idx])
                y, hf = self.fast.forward_samples(smp, self._cols_np, self._in_bound_np, h)  # predict's scaling
                hf = np.array(hf, dtype=np.float32)  # a fresh array: the items' final states are its rows
                sc = self.scaling
                r_q, r_u, u = _unscale_batch(y, self._std, self._mean, sc.n_pos, sc.n_u)
                for j, i in enumerate(idx):
                    out[i] = LearnedTubes(r_q[j], r_u[j], u[j], hf[j])
                continue
            import torch

            with torch.inference_mode():
                x = torch.from_numpy(np.stack([smps[i] for i in idx]).astype(np.float32))[:, :, self._cols].div_(self._in_bound)
                if self.state_size:
                    h = torch.from_numpy(np.stack([np.zeros(self.state_size, np.float32) if h0[i] is None else
                                                   np.asarray(h0[i], np.float32) for i in idx]))
                else:
                    h = None
                y, hf = self.model(x, h)
            r_q, r_u, u = self._unscale(y.numpy())
            for j, i in enumerate(idx):
                out[i] = LearnedTubes(r_q[j], r_u[j], u[j], hf[j].numpy().copy())
        return out

    @property
    def margins(self) -> dict | None:
        """Error margins measured on validation data (:meth:`error_margins`), stored with the model; None if absent."""
        return self.checkpoint.info.get("margins")

    def error_margins(self, ds: TubeDataset, quantile: float = 0.999, batch: int = 256) -> dict:
        """Per-output inflation margins from the model's errors on a split (every trajectory from hover).

        ``r_q`` (n_pos,), m: the ``quantile`` over samples of (r_q − r̂_q)⁺ per axis — how much the predicted position
        radius falls short of the exact one. ``u_r_u`` (n_u,): the ``quantile`` of (|u − û| + r_u − r̂_u)⁺ per input —
        how far the exact input tube u ± r_u reaches beyond the predicted û ± r̂_u on either side. Adding them to r̂_q
        and r̂_u (:class:`~flightsamp.planning.deep.LearnedTubes`) makes a predicted check as strict as the exact one
        on all but a fraction (1 − quantile) of the samples; the exact re-check of a plan handles the rest. ``max`` holds
        the largest errors, for reference.
        """
        if not 0.0 < quantile <= 1.0:
            raise ValueError("quantile must be in (0, 1]")
        problems = _diff(self.checkpoint.signature, ds.meta.get("closed_loop", {}))
        if problems:
            raise ModelMismatchError("dataset annotated with another closed loop than the model's: " + "; ".join(problems))
        preds = []
        for i in range(0, len(ds), batch):
            preds.extend(self.predict_batch(list(ds.desired[i : i + batch])))
        rq = np.stack([p.r_q for p in preds])
        ru = np.stack([p.r_u for p in preds])
        u = np.stack([p.u for p in preds])
        e_q = np.maximum(ds.r_q - rq, 0.0).reshape(-1, rq.shape[-1])
        e_u = np.maximum(np.abs(ds.u - u) + ds.r_u - ru, 0.0).reshape(-1, u.shape[-1])
        return {"quantile": float(quantile), "split": ds.meta.get("split"), "n_trajectories": len(ds),
                "r_q": np.quantile(e_q, quantile, axis=0).tolist(), "u_r_u": np.quantile(e_u, quantile, axis=0).tolist(),
                "max": {"r_q": e_q.max(axis=0).tolist(), "u_r_u": e_u.max(axis=0).tolist()}}

    def evaluate(self, ds: TubeDataset, batch: int = 256) -> dict:
        """Eq. 5.2 metrics on a dataset split, every trajectory from the hovering state."""
        problems = _diff(self.checkpoint.signature, ds.meta.get("closed_loop", {}))
        if problems:
            raise ModelMismatchError("dataset annotated with another closed loop than the model's: " + "; ".join(problems))
        preds = []
        for i in range(0, len(ds), batch):
            preds.extend(self.predict_batch(list(ds.desired[i : i + batch])))
        return tube_metrics(ds.r_q, ds.r_u, ds.u, np.stack([p.r_q for p in preds]), np.stack([p.r_u for p in preds]),
                            np.stack([p.u for p in preds]))


@numba.njit(cache=True)
def _unscale_batch(y, std, mean, n_pos, n_u):
    """:meth:`LearnedTubeBackend._unscale` of y (B, T, n_out) float32 in one pass, to the same bits: y · std + mean in
    float64 (two roundings, no fused multiply-add), radii through np.maximum(·, 0) (NaN and −0 kept)."""
    B, T, n_out = y.shape
    a, c = n_pos, n_pos + n_u
    r_q = np.empty((B, T, a))
    r_u = np.empty((B, T, c - a))
    u = np.empty((B, T, n_out - c))
    for b in range(B):
        for t in range(T):
            for k in range(n_out):
                v = np.float64(y[b, t, k]) * std[k]
                v = v + mean[k]
                if k < c:
                    v = v if (v >= 0.0 or v != v) else 0.0
                    if k < a:
                        r_q[b, t, k] = v
                    else:
                        r_u[b, t, k - a] = v
                else:
                    u[b, t, k - c] = v
    return r_q, r_u, u


def file_sha256(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


__all__ = ["LearnedTubeBackend", "LearnedTubes", "ModelMismatchError", "SHIPPED_CARD", "SHIPPED_CHECKPOINT", "SHIPPED_DD_CARD",
           "SHIPPED_DD_CHECKPOINT", "SHIPPED_DD_MODEL", "SHIPPED_MODEL", "file_sha256"]
