"""Inference of a trained :class:`~flightsamp.learning.models.TubeNet` without torch: NumPy (BLAS) + numba.

At the size of the shipped model (hidden 64, 100-sample edges) torch's per-call and per-step overhead is most of
the inference time (≈ 2 ms for 100 samples, of which the arithmetic, ≈ 2.3 M multiply-adds, is a few per cent).
:class:`NumpyTubeNet` computes the same function from the exported weights:

1. input projections of all samples in one matrix product, gi = X W_ihᵀ + b_ih (T, G·H) (G = 3 gates for the GRU,
   4 for the LSTM, 1 for the RNN);
2. the recurrence in one compiled loop (numba): per sample, the hidden projection W_hh h (a matrix–vector product
   for one trajectory; one BLAS matrix product over the batch for several) and the fused gate update of PyTorch's
   cells (``torch.nn.GRU``: r = σ(·), z = σ(·), n = tanh(gi_n + r ⊙ (W_hn h + b_hn)), h' = (1 − z) ⊙ n + z ⊙ h;
   ``torch.nn.LSTM``: i, f, g, o; ``torch.nn.RNN``: tanh);
3. the 3-layer MLP head on all samples at once (three matrix products).

Weights and activations are float32 (as torch's); σ and tanh are evaluated in float64 from an exponential written
as straight-line arithmetic (e^y = (Taylor₅(y / 2¹⁰))^(2¹⁰), relative error < 1e-9 for |y| ≤ 30, arguments clamped
there: the clamp changes σ and tanh by < 1e-13) so the compiler vectorises it — numba has no vector math library
here and a scalar tanh costs ≈ 35 ns. The outputs equal torch's to ≈ 1e-6 (``tests/learning/test_inference.py``
checks ≤ 1e-5 on scaled outputs and hidden states). BLAS runs on the threads the process allows.
"""

from __future__ import annotations

import numba
import numpy as np

_F32 = np.float32


@numba.njit(inline="always", error_model="numpy", cache=True)
def _exp(y: float) -> float:
    """e^y for |y| ≤ 30 (callers clamp): degree-5 Taylor of e^(y/1024), squared ten times."""
    r = y * (1.0 / 1024.0)
    p = 1.0 + r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0)))))
    p = p * p  # ten squarings, written out so that the compiler vectorises the callers' loops
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    return p


@numba.njit(inline="always", error_model="numpy", cache=True)
def _sigmoid(x: float) -> float:
    x = min(max(x, -30.0), 30.0)
    return 1.0 / (1.0 + _exp(-x))


@numba.njit(inline="always", error_model="numpy", cache=True)
def _tanh(x: float) -> float:
    x = min(max(x, -15.0), 15.0)
    return 1.0 - 2.0 / (_exp(2.0 * x) + 1.0)


# ----------------------------------------------------------------------------------------------- gate updates
# One step of the cell for rows b: gi (B, G·H) input projections (with b_ih), gh (B, G·H) hidden projections W_hh h
# (without b_hh), h (B, H) the previous hidden state (read only), out (B, H) the new one; the LSTM's cell state c is
# updated in place.
@numba.njit(fastmath=True, error_model="numpy", cache=True)
def _gru_gates(gi, gh, b_hh, h, out):
    B, H = h.shape
    for b in range(B):
        for j in range(H):
            r = _sigmoid(np.float64(gi[b, j]) + (gh[b, j] + b_hh[j]))
            z = _sigmoid(np.float64(gi[b, H + j]) + (gh[b, H + j] + b_hh[H + j]))
            n = _tanh(np.float64(gi[b, 2 * H + j]) + r * (gh[b, 2 * H + j] + b_hh[2 * H + j]))
            out[b, j] = (1.0 - z) * n + z * h[b, j]


@numba.njit(fastmath=True, error_model="numpy", cache=True)
def _lstm_gates(gi, gh, b_hh, h, out, c):
    B, H = h.shape
    for b in range(B):
        for j in range(H):
            i = _sigmoid(np.float64(gi[b, j]) + (gh[b, j] + b_hh[j]))
            f = _sigmoid(np.float64(gi[b, H + j]) + (gh[b, H + j] + b_hh[H + j]))
            g = _tanh(np.float64(gi[b, 2 * H + j]) + (gh[b, 2 * H + j] + b_hh[2 * H + j]))
            o = _sigmoid(np.float64(gi[b, 3 * H + j]) + (gh[b, 3 * H + j] + b_hh[3 * H + j]))
            cv = np.float32(f * c[b, j] + i * g)
            c[b, j] = cv
            out[b, j] = o * _tanh(cv)


@numba.njit(fastmath=True, error_model="numpy", cache=True)
def _rnn_gates(gi, gh, b_hh, h, out):
    B, H = h.shape
    for b in range(B):
        for j in range(H):
            out[b, j] = _tanh(np.float64(gi[b, j]) + (gh[b, j] + b_hh[j]))


@numba.njit(fastmath=True, error_model="numpy", cache=True)
def _matvec(W, h, out):
    """out[0, j] = W[j] · h (W (G·H, H) row-major, float32; one trajectory)."""
    n, m = W.shape
    for j in range(n):
        s = np.float32(0.0)
        for k in range(m):
            s += W[j, k] * h[k]
        out[0, j] = s


@numba.njit(error_model="numpy", cache=True)
def _recur_single(kind, gi, W_hh, b_hh, h0, hs):
    """The recurrence of one trajectory: gi (T, G·H), h0 (S,) → hs (T, H) and the final state (S,)."""
    T = gi.shape[0]
    H = hs.shape[1]
    gh = np.empty((1, W_hh.shape[0]), np.float32)
    h = np.empty((1, H), np.float32)
    h[0, :] = h0[:H]
    c = np.empty((1, H), np.float32)
    if kind == 1:
        c[0, :] = h0[H:]
    for t in range(T):
        prev = h if t == 0 else hs[t - 1 : t]
        _matvec(W_hh, prev[0], gh)
        if kind == 0:
            _gru_gates(gi[t : t + 1], gh, b_hh, prev, hs[t : t + 1])
        elif kind == 1:
            _lstm_gates(gi[t : t + 1], gh, b_hh, prev, hs[t : t + 1], c)
        else:
            _rnn_gates(gi[t : t + 1], gh, b_hh, prev, hs[t : t + 1])
    if kind == 1:
        return np.concatenate((hs[T - 1], c[0]))
    return hs[T - 1].copy()


_KIND_ID = {"gru": 0, "lstm": 1, "rnn": 2}
_GATES = {"gru": 3, "lstm": 4, "rnn": 1}


class NumpyTubeNet:
    """The function of a :class:`~flightsamp.learning.models.TubeNet` (eval mode) on exported float32 weights.

    ``forward(x, h0)`` takes scaled inputs x (T, n_in) or (B, T, n_in) and h0 (state_size,) / (B, state_size) or
    None (zeros) and returns (y scaled outputs (…, T, n_out), h_F (…, state_size)), like ``TubeNet.forward``.
    """

    def __init__(self, model, blas: str = "numpy"):
        if blas == "torch":
            import torch

            def mm(a, b, out=None):
                if out is None:
                    out = np.empty((a.shape[0], b.shape[1]), _F32)
                torch.matmul(torch.from_numpy(a), torch.from_numpy(b), out=torch.from_numpy(out))
                return out
        elif blas == "numpy":
            def mm(a, b, out=None):
                return np.matmul(a, b, out=out)
        else:
            raise ValueError(f"blas must be 'numpy' or 'torch', got {blas!r}")
        self._mm, self.blas = mm, blas
        sd = {k: v.detach().cpu().numpy().astype(_F32) for k, v in model.state_dict().items()}
        self.kind, self.hidden, self.n_in, self.n_out = model.kind, model.hidden, model.n_in, model.n_out
        self.state_size = model.state_size
        c = np.ascontiguousarray
        if self.kind == "mlp":
            self.W_in_T, self.b_in = c(sd["cell.weight"].T), c(sd["cell.bias"])
        else:
            self.W_ih_T, self.b_ih = c(sd["cell.weight_ih_l0"].T), c(sd["cell.bias_ih_l0"])
            self.W_hh, self.b_hh = c(sd["cell.weight_hh_l0"]), c(sd["cell.bias_hh_l0"])
            self.W_hh_T = c(self.W_hh.T)
            self._kid = _KIND_ID[self.kind]
        self.head = [(c(sd[f"head.{i}.weight"].T), c(sd[f"head.{i}.bias"])) for i in (0, 2, 4)]

    def _head(self, hs: np.ndarray) -> np.ndarray:
        (W1, b1), (W2, b2), (W3, b3) = self.head
        mm = self._mm
        a = mm(hs, W1)
        a += b1
        np.maximum(a, 0.0, out=a)
        a2 = mm(a, W2)
        a2 += b2
        np.maximum(a2, 0.0, out=a2)
        y = mm(a2, W3)
        y += b3
        return y

    def forward(self, x: np.ndarray, h0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(x, dtype=_F32)
        if x.ndim == 2:
            y, hf = self._forward_single(x, h0)
            return y, hf
        if x.ndim != 3:
            raise ValueError(f"inputs must be (T, n_in) or (B, T, n_in), got shape {x.shape}")
        return self._forward_batch(x, h0)

    __call__ = forward

    def _h0(self, h0, batch: int | None):
        S = self.state_size
        if h0 is None:
            return np.zeros((S,) if batch is None else (batch, S), _F32)
        want = (S,) if batch is None else (batch, S)
        return np.array(h0, dtype=_F32, copy=True).reshape(want)  # a copy: the recurrence updates it in place

    def _forward_single(self, x, h0):
        T = x.shape[0]
        if self.kind == "mlp":
            e = self._mm(x, self.W_in_T)
            e += self.b_in
            np.maximum(e, 0.0, out=e)
            return self._head(e), np.zeros(0, _F32)
        gi = self._mm(x, self.W_ih_T)
        gi += self.b_ih
        hs = np.empty((T, self.hidden), _F32)
        hf = _recur_single(self._kid, gi, self.W_hh, self.b_hh, self._h0(h0, None), hs)
        return self._head(hs), hf

    def _forward_batch(self, x, h0):
        B, T, _ = x.shape
        H = self.hidden
        if self.kind == "mlp":
            e = self._mm(np.ascontiguousarray(x.reshape(B * T, -1)), self.W_in_T)
            e += self.b_in
            np.maximum(e, 0.0, out=e)
            return self._head(e).reshape(B, T, -1), np.zeros((B, 0), _F32)
        # time-major buffers: the rows of step t are contiguous for the BLAS product and the gate kernel
        xt = np.ascontiguousarray(x.transpose(1, 0, 2)).reshape(T * B, -1)
        gi = self._mm(xt, self.W_ih_T).reshape(T, B, -1)
        gi += self.b_ih
        s = self._h0(h0, B)
        h = np.ascontiguousarray(s[:, :H])
        cst = np.ascontiguousarray(s[:, H:]) if self.kind == "lstm" else None
        hs = np.empty((T, B, H), _F32)
        gh = np.empty((B, self.W_hh.shape[0]), _F32)
        for t in range(T):
            prev = h if t == 0 else hs[t - 1]
            self._mm(prev, self.W_hh_T, out=gh)
            if self.kind == "gru":
                _gru_gates(gi[t], gh, self.b_hh, prev, hs[t])
            elif self.kind == "lstm":
                _lstm_gates(gi[t], gh, self.b_hh, prev, hs[t], cst)
            else:
                _rnn_gates(gi[t], gh, self.b_hh, prev, hs[t])
        y = self._head(hs.reshape(T * B, H)).reshape(T, B, -1).transpose(1, 0, 2)
        hf = np.concatenate([hs[T - 1], cst], axis=1) if self.kind == "lstm" else hs[T - 1].copy()
        return np.ascontiguousarray(y), hf


__all__ = ["NumpyTubeNet"]
