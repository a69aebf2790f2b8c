"""Sequence models of the tubes (thesis §5.2.2, Fig. 5.2; baselines of §5.3).

:class:`TubeNet` = a one-layer recurrent cell (``gru`` — the proposed model —, ``lstm`` or ``rnn``) or, for the
``mlp`` baseline, a single linear encoder applied to each sample alone, followed by a 3-layer MLP head (ReLU after
the first two layers). Inputs are the scaled desired features q_in^k ([v_d, a_d, ψ̇_d] ∈ ℝ⁷ for the quadrotor,
[v_d] ∈ ℝ² for the diff drive); outputs are the standard-scaled [r_q, r_u, u] (3 + 4 + 4 or 2 + 2 + 2).

The hidden state h (for the LSTM the pair (h, c), stacked as one vector of 2H) is what a tree node stores
(§6.1.1): ``forward(x, h0)`` returns the predictions and h_F, and chaining segments through h_F is the same
computation as one pass over the concatenated sequence.
"""

from __future__ import annotations

import torch
from torch import nn

KINDS = ("gru", "lstm", "rnn", "mlp")


class TubeNet(nn.Module):
    """Recurrent cell + 3-layer MLP head.

    Parameters
    ----------
    kind : "gru" | "lstm" | "rnn" | "mlp"
    n_in : int      input features (7 quadrotor, 2 diff drive).
    n_out : int     outputs (11 quadrotor, 6 diff drive).
    hidden : int    hidden state size H (the thesis: 512 quadrotor, 128 diff drive).
    head : int      width of the MLP head's hidden layers (default H).
    """

    def __init__(self, kind: str, n_in: int, n_out: int, hidden: int = 128, head: int | None = None):
        super().__init__()
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
        self.kind, self.n_in, self.n_out, self.hidden = kind, int(n_in), int(n_out), int(hidden)
        self.head_width = int(head or hidden)
        if kind == "gru":
            self.cell = nn.GRU(n_in, hidden, num_layers=1, batch_first=True)
        elif kind == "lstm":
            self.cell = nn.LSTM(n_in, hidden, num_layers=1, batch_first=True)
        elif kind == "rnn":
            self.cell = nn.RNN(n_in, hidden, num_layers=1, batch_first=True, nonlinearity="tanh")
        else:
            self.cell = nn.Linear(n_in, hidden)
        w = self.head_width
        self.head = nn.Sequential(nn.Linear(hidden, w), nn.ReLU(), nn.Linear(w, w), nn.ReLU(), nn.Linear(w, n_out))

    @property
    def state_size(self) -> int:
        """Length of the stored hidden state (2H for the LSTM, 0 for the MLP)."""
        return {"lstm": 2 * self.hidden, "mlp": 0}.get(self.kind, self.hidden)

    def initial_state(self, batch: int = 1) -> torch.Tensor:
        """Zero hidden state (B, state_size): the hovering root of the dataset."""
        return torch.zeros(batch, self.state_size)

    def forward(self, x: torch.Tensor, h0: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """x (B, T, n_in) scaled inputs, h0 (B, state_size) or None → (y (B, T, n_out) scaled, h_F (B, state_size))."""
        B = x.shape[0]
        if self.kind == "mlp":
            return self.head(torch.relu(self.cell(x))), x.new_zeros(B, 0)
        if h0 is None:
            h0 = x.new_zeros(B, self.state_size)
        if self.kind == "lstm":
            H = self.hidden
            seq, (h, c) = self.cell(x, (h0[:, :H].unsqueeze(0).contiguous(), h0[:, H:].unsqueeze(0).contiguous()))
            hf = torch.cat([h[0], c[0]], dim=1)
        else:
            seq, h = self.cell(x, h0.unsqueeze(0).contiguous())
            hf = h[0]
        return self.head(seq), hf

    def config(self) -> dict:
        return {"kind": self.kind, "n_in": self.n_in, "n_out": self.n_out, "hidden": self.hidden, "head": self.head_width}

    @classmethod
    def from_config(cls, cfg: dict) -> TubeNet:
        return cls(cfg["kind"], cfg["n_in"], cfg["n_out"], cfg["hidden"], cfg.get("head"))


def n_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


__all__ = ["KINDS", "TubeNet", "n_parameters"]
