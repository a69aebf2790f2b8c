"""Model cards: what a trained tube model is, how it was made, how good it is (JSON beside the checkpoint).

Fields: ``model`` (file, bytes, sha256, network config, parameters), ``valid_for`` (the closed-loop signature and
dt: loading it for anything else is an error), ``data`` (dataset config, sizes, seed, command), ``training``
(config, epochs, best epoch, time, command, curves file), ``metrics`` (eq. 5.2 on val and test, physical units),
``margins`` (per-output error margins on the val split, :meth:`LearnedTubeBackend.error_margins`; the DeepSARRT
planners inflate the learned tubes by them),
``versions`` (python, torch, numpy, flightsamp) and ``notes``.
"""

from __future__ import annotations

import json
import platform
from pathlib import Path

import numpy as np


def build_card(checkpoint, model_path, *, data_command: str = "", notes: str = "", curves_file: str = "") -> dict:
    import torch

    import flightsamp
    from flightsamp.learning.backend import file_sha256
    from flightsamp.learning.models import n_parameters

    model_path = Path(model_path)
    info = checkpoint.info
    return {
        "format": "flightsamp-model-card", "version": 1,
        "model": {"file": model_path.name, "bytes": model_path.stat().st_size, "sha256": file_sha256(model_path),
                  "network": checkpoint.model.config(), "n_parameters": n_parameters(checkpoint.model),
                  "outputs": ["r_q (position radii, m)", "r_u", "u"]},
        "valid_for": {"closed_loop": checkpoint.signature, "dt_s": checkpoint.dt_s},
        "data": {"config": checkpoint.dataset_config, "sizes": info.get("dataset_sizes", {}), "command": data_command},
        "training": {"config": checkpoint.train_config, "epochs_run": info.get("epochs_run"), "best_epoch": info.get("best_epoch"),
                     "steps": info.get("steps"), "train_time_s": info.get("train_time_s"), "threads": info.get("threads"),
                     "command": info.get("command", ""), "curves": curves_file,
                     "best_val_loss_scaled_mse": info.get("best_val_loss")},
        "metrics": {"val": info.get("metrics_val"), "test": info.get("metrics_test")},
        "margins": info.get("margins"),
        "versions": {"python": platform.python_version(), "torch": torch.__version__, "numpy": np.__version__,
                     "flightsamp": flightsamp.__version__},
        "notes": notes,
    }


def write_card(path, checkpoint, model_path, **kw) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(build_card(checkpoint, model_path, **kw), indent=2) + "\n")
    return path


def load_card(path) -> dict:
    card = json.loads(Path(path).read_text())
    if card.get("format") != "flightsamp-model-card":
        raise ValueError(f"{path}: not a flightsamp model card")
    return card


__all__ = ["build_card", "load_card", "write_card"]
