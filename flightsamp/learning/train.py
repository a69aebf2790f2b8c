"""Training of the tube models (thesis §5.3.2).

Inputs min–max scaled by the steering limits, outputs standard-scaled on the training set
(:class:`~flightsamp.learning.dataset.Scaling`); MSE loss, Adam, batch 128, learning rate 1e-3 (1e-4 for the
RNN); the validation loss is evaluated after every epoch and the best-validation weights are kept. Training
stops after ``epochs`` or ``time_limit_s`` (checked between batches), whichever first. Randomness (weights
and batch order) comes from ``seed`` only; torch uses at most ``threads`` threads. ``device`` ("cpu", or "cuda" for
the thesis-scale runs, hidden 512 and 200 epochs, that a CPU cannot afford) is where the network trains; the data
stay in host memory and go over by batch, and the checkpoint always holds CPU weights.

A :class:`Checkpoint` holds what inference needs: network config and weights, scaling, the closed-loop
signature and dt the data were annotated with, the dataset config, and the learning curves. It is saved as a torch
file (``.pt``, :meth:`Checkpoint.save`) or, for inference without torch, as ``.npz`` weights
(:meth:`Checkpoint.save_npz`, :class:`~flightsamp.learning.weights.TubeWeights`). This module needs torch (the
``flightsamp[learn]`` extra).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from flightsamp.learning.dataset import Scaling, TubeDataset, targets
from flightsamp.learning.metrics import tube_metrics
from flightsamp.learning.models import TubeNet, n_parameters
from flightsamp.learning.weights import TubeModelMeta

log = logging.getLogger(__name__)

#: Default learning rates of §5.3.2.
LEARNING_RATES = {"gru": 1e-3, "lstm": 1e-3, "rnn": 1e-4, "mlp": 1e-3}
CHECKPOINT_FORMAT = "flightsamp-tube-model"


@dataclass
class TrainConfig:
    """Hyper-parameters (defaults: the thesis's, except ``hidden`` = 128 on this CPU-only setup)."""

    kind: str = "gru"
    hidden: int = 128
    head: int | None = None
    epochs: int = 200
    batch_size: int = 128
    lr: float | None = None  # None: LEARNING_RATES[kind]
    time_limit_s: float | None = None
    max_steps: int | None = None
    seed: int = 0
    threads: int = 1  # torch intra-op threads; one, since the small per-step matrices do not amortise thread sync
    tbptt: int | None = None  # truncated back-propagation: one optimiser step per chunk of this many samples, the
    # hidden state carried (detached) from chunk to chunk, so every chunk still starts from its true h (None: full)
    lr_decay_final: float = 1.0  # cosine decay of the lr to lr * this over the run's epochs (1: constant, as the thesis)
    device: str = "cpu"  # torch device the network trains on ("cuda", "cuda:1", …); the checkpoint is on the CPU


@dataclass
class Checkpoint(TubeModelMeta):
    """A trained model and everything needed to use it (see the module docstring): ``model`` and the metadata of
    :class:`~flightsamp.learning.weights.TubeModelMeta`."""

    model: TubeNet = field(kw_only=True)

    def save(self, path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        torch.save({
            "format": CHECKPOINT_FORMAT, "version": 1, "net": self.model.config(),
            "state_dict": {k: v.detach().clone() for k, v in self.model.state_dict().items()},
            **self.meta_json(),
        }, path)
        return path

    def save_npz(self, path, source: dict | None = None) -> Path:
        """The torch-free weights file (:class:`~flightsamp.learning.weights.TubeWeights`) of this checkpoint."""
        from flightsamp.learning.weights import TubeWeights

        return TubeWeights.from_checkpoint(self, source).save(path)

    @classmethod
    def load(cls, path) -> Checkpoint:
        d = torch.load(Path(path), map_location="cpu", weights_only=True)
        if not isinstance(d, dict) or d.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"{path}: not a {CHECKPOINT_FORMAT} file")
        model = TubeNet.from_config(d["net"])
        model.load_state_dict(d["state_dict"])
        model.eval()
        return cls(**cls.meta_fields(d), model=model)


def _tensors(ds: TubeDataset, sc: Scaling) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.from_numpy(sc.inputs(ds.desired)), torch.from_numpy(sc.scale_targets(targets(ds)))


@torch.no_grad()
def predict(model: TubeNet, x: torch.Tensor, batch: int = 512) -> np.ndarray:
    """Scaled outputs (n, T, n_out) of scaled inputs, from zero hidden states."""
    model.eval()
    return np.concatenate([model(x[i : i + batch])[0].numpy() for i in range(0, len(x), batch)])


def evaluate(model: TubeNet, scaling: Scaling, ds: TubeDataset) -> dict:
    """Eq. 5.2 metrics of ``model`` on a split (physical units), from the hovering state (zero hidden state)."""
    x = torch.from_numpy(scaling.inputs(ds.desired))
    r_q, r_u, u = scaling.unscale(predict(model, x))
    return tube_metrics(ds.r_q, ds.r_u, ds.u, r_q, r_u, u)


def train(train_ds: TubeDataset, val_ds: TubeDataset, cfg: TrainConfig, progress=None) -> Checkpoint:
    """Train a model on ``train_ds``, keep the best weights on ``val_ds``.

    progress : optional callable(dict) called after every epoch with epoch, step, train_loss, val_loss, best, time_s.
    """
    torch.set_num_threads(max(1, min(int(cfg.threads), 2)))
    torch.manual_seed(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    if train_ds.meta.get("closed_loop") != val_ds.meta.get("closed_loop"):
        raise ValueError("train and val splits come from different closed loops")
    sc = Scaling.fit(train_ds)
    xt, yt = _tensors(train_ds, sc)
    xv, yv = _tensors(val_ds, sc)
    try:
        dev = torch.device(cfg.device)
        torch.empty(0, device=dev)
    except (RuntimeError, AssertionError) as e:  # torch raises AssertionError for a CUDA device on a CPU-only build
        raise ValueError(f"training device {cfg.device!r} is not available here: {str(e).splitlines()[0]}") from None
    model = TubeNet(cfg.kind, xt.shape[2], yt.shape[2], cfg.hidden, cfg.head).to(dev)
    lr = cfg.lr if cfg.lr is not None else LEARNING_RATES[cfg.kind]
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    loss_fn = torch.nn.MSELoss()
    t0 = time.perf_counter()
    best, best_state, best_epoch = math.inf, None, -1
    curves, step, stop = [], 0, False

    def val_loss() -> float:
        model.eval()
        with torch.no_grad():
            tot = sum(loss_fn(model(xv[i : i + 512].to(dev))[0], yv[i : i + 512].to(dev)).item() * len(xv[i : i + 512])
                      for i in range(0, len(xv), 512))
        return tot / len(xv)

    for epoch in range(cfg.epochs):
        if cfg.lr_decay_final != 1.0:
            f = cfg.lr_decay_final + (1 - cfg.lr_decay_final) * 0.5 * (1 + math.cos(math.pi * epoch / max(1, cfg.epochs)))
            for g in opt.param_groups:
                g["lr"] = lr * f
        model.train()
        perm = torch.randperm(len(xt), generator=gen)
        tot, cnt = 0.0, 0
        for i in range(0, len(xt), cfg.batch_size):
            idx = perm[i : i + cfg.batch_size]
            xb, yb = xt[idx].to(dev), yt[idx].to(dev)
            T = xb.shape[1]
            chunk = cfg.tbptt or T
            h = None
            for a in range(0, T, chunk):
                opt.zero_grad()
                out, h = model(xb[:, a : a + chunk], h)
                loss = loss_fn(out, yb[:, a : a + chunk])
                loss.backward()
                opt.step()
                h = h.detach()
                tot += loss.item() * len(idx) * (min(T, a + chunk) - a) / T
            cnt += len(idx)
            step += 1
            if (cfg.max_steps is not None and step >= cfg.max_steps) or (
                cfg.time_limit_s is not None and time.perf_counter() - t0 >= cfg.time_limit_s
            ):
                stop = True
                break
        vl = val_loss()
        if vl < best:
            best, best_epoch = vl, epoch
            best_state = {k: v.detach().to("cpu", copy=True) for k, v in model.state_dict().items()}
        rec = {"epoch": epoch, "step": step, "train_loss": tot / max(cnt, 1), "val_loss": vl, "best_val_loss": best,
               "time_s": time.perf_counter() - t0, "lr": opt.param_groups[0]["lr"]}
        curves.append(rec)
        log.debug("epoch %d: train %.4g val %.4g", epoch, rec["train_loss"], vl)
        if progress is not None:
            progress(rec)
        if stop:
            break
    model.to("cpu")
    model.load_state_dict(best_state)
    model.eval()
    info = {"best_epoch": best_epoch, "best_val_loss": best, "epochs_run": len(curves), "steps": step,
            "train_time_s": time.perf_counter() - t0, "n_parameters": n_parameters(model), "lr": lr,
            "n_train": len(train_ds), "n_val": len(val_ds), "torch": str(torch.__version__), "threads": torch.get_num_threads()}
    tc = {k: getattr(cfg, k) for k in cfg.__dataclass_fields__}
    return Checkpoint(model=model, scaling=sc, signature=train_ds.meta["closed_loop"], dt_s=float(train_ds.meta["config"]["dt_s"]),
                      dataset_config=train_ds.meta["config"], train_config=tc, curves=curves, info=info)


__all__ = ["Checkpoint", "LEARNING_RATES", "TrainConfig", "evaluate", "predict", "train"]
