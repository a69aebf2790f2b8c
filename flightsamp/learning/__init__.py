"""Learned tubes (thesis chapter 5): datasets, training (torch, the ``flightsamp[learn]`` extra) and inference
without torch (:mod:`flightsamp.learning.weights`, :mod:`flightsamp.learning.inference`).

This package's ``__init__`` imports nothing heavy: it holds the check for the optional torch extra, which the CLI
turns into a one-line error (exit 2).
"""

from __future__ import annotations

#: How to get torch: the optional dependencies of ``pyproject.toml``'s ``learn`` extra.
LEARN_EXTRA = 'pip install "flightsamp[learn]"'


class TorchMissingError(ImportError):
    """Something needs torch (the ``flightsamp[learn]`` extra), which is not installed."""


def require_torch(what: str):
    """``import torch`` for ``what`` (e.g. ``"flightsamp train"``), or :class:`TorchMissingError` with a one-line
    message naming the extra."""
    try:
        import torch
    except ImportError:
        raise TorchMissingError(f"{what} needs torch, which is not installed: {LEARN_EXTRA}") from None
    return torch


__all__ = ["LEARN_EXTRA", "TorchMissingError", "require_torch"]
