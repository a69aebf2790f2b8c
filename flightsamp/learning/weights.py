"""Trained tube models without torch: the ``.npz`` weights format, and the check for the optional torch extra.

A :class:`TubeWeights` holds everything inference needs — the network config, its parameters as float32 NumPy
arrays under the names of ``TubeNet.state_dict()``, the :class:`~flightsamp.learning.dataset.Scaling`, the
closed-loop signature and dt the training data were annotated with, the dataset and training configs, the learning
curves and the training info (metrics, error margins) — that is, the content of a torch checkpoint
(:class:`~flightsamp.learning.train.Checkpoint`, ``.pt``) in a format NumPy reads alone. Planning, ``eval-model``
and every command other than ``train`` load models through it; torch (the ``flightsamp[learn]`` extra) is only
needed to train, to read a ``.pt`` checkpoint and for the ``engine="torch"`` inference path.

File format (``.npz``, a zip of ``.npy`` members, read with ``np.load(allow_pickle=False)``):

- ``meta``: a uint8 array, the UTF-8 text of one JSON object: ``format`` = ``"flightsamp-tube-weights"``, ``version``
  = 1, ``net`` (kind, n_in, n_out, hidden, head), ``scaling``, ``signature``, ``dt_s``, ``dataset_config``,
  ``train_config``, ``curves``, ``info`` and, for a converted checkpoint, ``source`` (the ``.pt`` file's name and
  sha256);
- ``param/NAME``: one float32 array per network parameter (``cell.weight_ih_l0``, ``head.0.bias``, …).

:meth:`TubeWeights.save` writes the members in a fixed order with a fixed timestamp and no compression, so the same
weights always give the same bytes (the shipped files' sha256 in their model cards can be re-derived). The
shipped ``.npz`` files are converted from the ``.pt`` checkpoints by ``tools/export_weights.py``.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flightsamp.learning import LEARN_EXTRA, TorchMissingError, require_torch
from flightsamp.learning.dataset import Scaling

WEIGHTS_FORMAT = "flightsamp-tube-weights"
WEIGHTS_VERSION = 1
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # the earliest a zip member can carry: fixed, so that the bytes are reproducible


def plain(d: dict) -> dict:
    """Metadata as plain JSON types (arrays as lists, other objects as text): what ``torch.load(weights_only=True)``
    and :meth:`TubeWeights.load` accept."""
    return json.loads(json.dumps(d, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))


@dataclass
class TubeModelMeta:
    """The metadata a trained tube model carries in both its files (the torch checkpoint ``.pt`` and the ``.npz``
    weights): the :class:`~flightsamp.learning.dataset.Scaling`, the closed-loop signature and dt (s) the training data
    were annotated with, the dataset and training configs, the learning curves and the training info."""

    scaling: Scaling
    signature: dict
    dt_s: float
    dataset_config: dict
    train_config: dict
    curves: list = field(default_factory=list)
    info: dict = field(default_factory=dict)

    def meta_json(self) -> dict:
        """These fields as the files store them: plain JSON types (:func:`plain`), the scaling as its dict."""
        return plain({"scaling": self.scaling.as_dict(), "signature": self.signature, "dt_s": float(self.dt_s),
                      "dataset_config": self.dataset_config, "train_config": self.train_config, "curves": self.curves,
                      "info": self.info})

    @staticmethod
    def meta_fields(d: dict) -> dict:
        """The constructor's keyword arguments for these fields, from a file's dict (:meth:`meta_json`; ``curves`` and
        ``info`` may be missing)."""
        return {"scaling": Scaling.from_dict(d["scaling"]), "signature": d["signature"], "dt_s": float(d["dt_s"]),
                "dataset_config": d["dataset_config"], "train_config": d["train_config"], "curves": d.get("curves", []),
                "info": d.get("info", {})}


@dataclass
class TubeWeights(TubeModelMeta):
    """A trained :class:`~flightsamp.learning.models.TubeNet` as NumPy arrays and its metadata (see the module
    docstring); ``net``: the network config; ``params`` maps the state_dict names to float32 arrays; ``source``: the
    ``.pt`` file a converted checkpoint came from (name, sha256)."""

    net: dict = field(kw_only=True)
    params: dict = field(kw_only=True)
    source: dict | None = field(default=None, kw_only=True)

    # the network's shape, as TubeNet names it
    @property
    def kind(self) -> str:
        return self.net["kind"]

    @property
    def n_in(self) -> int:
        return int(self.net["n_in"])

    @property
    def n_out(self) -> int:
        return int(self.net["n_out"])

    @property
    def hidden(self) -> int:
        return int(self.net["hidden"])

    @property
    def state_size(self) -> int:
        """Length of the stored hidden state (2H for the LSTM, 0 for the MLP), as ``TubeNet.state_size``."""
        return {"lstm": 2 * self.hidden, "mlp": 0}.get(self.kind, self.hidden)

    def config(self) -> dict:
        """The network config (kind, n_in, n_out, hidden, head), as ``TubeNet.config()``."""
        return dict(self.net)

    def state_dict(self) -> dict:
        """The parameters (float32 arrays) under their ``TubeNet.state_dict()`` names."""
        return dict(self.params)

    # ------------------------------------------------------------------ conversions
    @classmethod
    def from_checkpoint(cls, checkpoint, source: dict | None = None) -> TubeWeights:
        """The weights of a torch :class:`~flightsamp.learning.train.Checkpoint` (its tensors' float32 values)."""
        params = {k: np.ascontiguousarray(v.detach().cpu().numpy(), dtype=np.float32)
                  for k, v in checkpoint.model.state_dict().items()}
        fields = TubeModelMeta.meta_fields(checkpoint.meta_json())
        fields["scaling"] = checkpoint.scaling
        return cls(**fields, net=checkpoint.model.config(), params=params, source=source)

    def to_torch(self):
        """The ``TubeNet`` (eval mode) with these weights; needs torch."""
        torch = require_torch("the torch inference engine")
        from flightsamp.learning.models import TubeNet

        model = TubeNet.from_config(self.net)
        model.load_state_dict({k: torch.from_numpy(np.array(v, dtype=np.float32)) for k, v in self.params.items()})
        return model.eval()

    # ------------------------------------------------------------------ files
    def save(self, path) -> Path:
        """Write the ``.npz`` (reproducible bytes, see the module docstring)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {"format": WEIGHTS_FORMAT, "version": WEIGHTS_VERSION, "net": self.net, **self.meta_json(), "source": self.source}
        members = [("meta", np.frombuffer(json.dumps(plain(meta), sort_keys=True).encode(), dtype=np.uint8))]
        members += [(f"param/{k}", np.ascontiguousarray(v, dtype=np.float32)) for k, v in sorted(self.params.items())]
        with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_STORED) as zf:
            for name, arr in members:
                with zf.open(zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_DATE), "w") as f:
                    np.lib.format.write_array(f, arr, allow_pickle=False)
        return path

    @classmethod
    def load(cls, path) -> TubeWeights:
        """Read a ``.npz`` written by :meth:`save`; ValueError if it is not one."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(z["meta"].tobytes().decode("utf-8"))
                if not isinstance(meta, dict) or meta.get("format") != WEIGHTS_FORMAT:
                    raise ValueError(f"{path}: not a {WEIGHTS_FORMAT} file")
                params = {k[len("param/"):]: z[k] for k in z.files if k.startswith("param/")}
        except (KeyError, zipfile.BadZipFile, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise ValueError(f"{path}: not a {WEIGHTS_FORMAT} file ({e})") from None
        if meta.get("version") != WEIGHTS_VERSION:
            raise ValueError(f"{path}: {WEIGHTS_FORMAT} version {meta.get('version')}, this flightsamp reads {WEIGHTS_VERSION}")
        return cls(**cls.meta_fields(meta), net=meta["net"], params=params, source=meta.get("source"))


__all__ = ["LEARN_EXTRA", "TorchMissingError", "TubeModelMeta", "TubeWeights", "WEIGHTS_FORMAT", "plain", "require_torch"]
