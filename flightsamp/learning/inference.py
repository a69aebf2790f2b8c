"""Inference of a trained :class:`~flightsamp.learning.models.TubeNet` without torch: NumPy (BLAS) + numba.

At the size of the shipped model (hidden 64, 100-sample edges) torch's per-call and per-step overhead is most of
the inference time (≈ 2 ms for 100 samples, of which the arithmetic, ≈ 2.3 M multiply-adds, is a few per cent).
:class:`NumpyTubeNet` computes the same function from the exported weights:

One trajectory (the planners' edges):

1. input projections of all samples in one matrix product, gi = X W_ihᵀ + b_ih (T, G·H) (G = 3 gates for the GRU,
   4 for the LSTM, 1 for the RNN);
2. the recurrence in one compiled loop (numba): per sample the hidden projection W_hh h (matrix–vector product)
   and the fused gate update of PyTorch's cells (``torch.nn.GRU``: r = σ(·), z = σ(·),
   n = tanh(gi_n + r ⊙ (W_hn h + b_hn)), h' = (1 − z) ⊙ n + z ⊙ h; ``torch.nn.LSTM``: i, f, g, o; ``torch.nn.RNN``:
   tanh);
3. the 3-layer MLP head on all samples at once (three matrix products).

A batch (B, T) of GRU trajectories goes step by step so that a step's data stays in cache: one BLAS product
gh = H_t W_hhᵀ (B × 3H), one compiled kernel with the input projection fused into the gate update (range-reduced
exponential, below), then the head's three products every ≈ 4096 new states. Batches of fewer than ``batch_min``
trajectories go one by one; other kinds (baselines) use steps 1–3 with one BLAS product per step.

Weights and activations are float32 (as torch's); σ and tanh are evaluated in float64 from an exponential written
as straight-line arithmetic (e^y = (Taylor₅(y / 2¹⁰))^(2¹⁰), relative error < 1e-9 for |y| ≤ 30, arguments clamped
there: the clamp changes σ and tanh by < 1e-13) so the compiler vectorises it — numba has no vector math library
here and a scalar tanh costs ≈ 35 ns (the batched GRU kernel has its own, below). The outputs equal torch's to
< 1e-5 (8e-6 measured; ``tests/learning/test_inference.py`` checks ≤ 1e-5 on scaled outputs and hidden states).
BLAS runs on the threads the process allows.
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


# ------------------------------------------------------------------ kernels of the batched GRU path
# Over a batch the recurrence is one BLAS product per step and the gates are B·H independent evaluations, so the
# gate kernel must run at vector speed. e^(−a) by range reduction: a = k ln 2 − r, |r| ≤ ln 2 / 2,
# e^(−a) = e^r / 2^k with e^r − 1 = q from its degree-7 Taylor polynomial (truncation < 6e-9) and 2^k = 1 << k an
# exact integer (k ≤ 44): σ and tanh are then one quotient each, σ(x) = 2^k / (2^k + e^r) (x ≥ 0; e^r / (2^k + e^r)
# below 0), tanh|x| = (2^k − 1 − q) / (2^k + 1 + q), which keeps its digits near 0 (relative errors < 2e-8, far
# below float32's 6e-8; no selects or bit casts, which numba does not vectorise). Gate arithmetic in float64 from
# the float32 products: float32 activations (twice the vector lanes, ≈ 1.5x faster kernel) double the hidden-state
# error over 300 steps (2.8e-6 against torch's 1.4e-6 from the float64 model) and break the 1e-5 agreement with
# torch; a float32 input projection does not (measured: 0.8e-6). The fast-math
# flags exclude reassociation, which would undo the split of ln 2 and the cancellation-free numerators.
_NO_REASSOC = {"nnan", "ninf", "nsz", "arcp", "contract", "afn"}


@numba.njit(inline="always", fastmath=_NO_REASSOC, error_model="numpy", cache=True)
def _expm(a):
    """e^(−a) = (1 + q) / p for 0 ≤ a ≤ 30 (callers clamp): returns (p = 2^k, q = e^r − 1)."""
    k = np.int64(a * 1.4426950408889634 + 0.5)
    kf = np.float64(k)
    r = (kf * 0.693359375 - a) + kf * -2.1219444005469057e-4  # k (ln 2)_hi + k (ln 2)_lo − a
    q = r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))))
    return np.float64(np.int64(1) << k), q


@numba.njit(inline="always", fastmath=_NO_REASSOC, error_model="numpy", cache=True)
def _sigmoid_v(x):
    p, q = _expm(min(abs(x), 30.0))  # σ(±30) is 1 or 9e-14: the clamp changes σ by < 1e-13
    e = 1.0 + q
    return (p if x >= 0 else e) / (p + e)


@numba.njit(inline="always", fastmath=_NO_REASSOC, error_model="numpy", cache=True)
def _tanh_v(x):
    p, q = _expm(min(2.0 * abs(x), 30.0))
    t = ((p - 1.0) - q) / ((p + 1.0) + q)
    return t if x >= 0 else -t


@numba.njit(fastmath=_NO_REASSOC, error_model="numpy", cache=True)
def _gru_step_batch(x, W_ih_T, bias, gh, h, out):
    """One GRU step for a batch, input projection fused in: x (B, n_in), W_ih_T (n_in, 3H), bias (4H,) float64 =
    [b_ir + b_hr, b_iz + b_hz, b_in, b_hn], gh (B, 3H) = h W_hhᵀ (no bias), h (B, H) → out (B, H)."""
    B, H = h.shape
    n_in = x.shape[1]
    G = 3 * H
    pre = np.empty(G, np.float32)  # input projection in float32, as torch's (its rounding is not what matters)
    for b in range(B):
        for j in range(G):
            pre[j] = np.float32(bias[j])
        for k in range(n_in):
            xk = x[b, k]
            for j in range(G):
                pre[j] += xk * W_ih_T[k, j]
        for j in range(H):
            r = _sigmoid_v(np.float64(pre[j]) + gh[b, j])
            z = _sigmoid_v(np.float64(pre[H + j]) + gh[b, H + j])
            n = _tanh_v(np.float64(pre[2 * H + j]) + r * (gh[b, 2 * H + j] + bias[G + j]))
            out[b, j] = n + z * (h[b, j] - n)


@numba.njit(fastmath=_NO_REASSOC, error_model="numpy", cache=True)
def _bias_relu(a, b):
    """a ← max(a + b, 0) in place (a (N, M), b (M,))."""
    N, M = a.shape
    for i in range(N):
        for j in range(M):
            a[i, j] = max(a[i, j] + b[j], np.float32(0.0))


_KIND_ID = {"gru": 0, "lstm": 1, "rnn": 2}
_GATES = {"gru": 3, "lstm": 4, "rnn": 1}


class NumpyTubeNet:
    """The function of a :class:`~flightsamp.learning.models.TubeNet` (eval mode) on exported float32 weights.

    ``forward(x, h0)`` takes scaled inputs x (T, n_in) or (B, T, n_in) and h0 (state_size,) / (B, state_size) or
    None (zeros) and returns (y scaled outputs (…, T, n_out), h_F (…, state_size)), like ``TubeNet.forward``.
    """

    def __init__(self, model, blas: str = "numpy", batch_min: int = 12):
        """``blas``: whose matrix products ("numpy" or "torch", MKL on one thread); ``batch_min``: batches of fewer
        trajectories go one by one through the compiled single-trajectory loop (the batched path pays Python calls
        per step, ≈ 0.6 ms per 100 steps; the crossover measured here is at 8–16 trajectories)."""
        if batch_min < 1:
            raise ValueError(f"batch_min must be ≥ 1, got {batch_min}")
        self.batch_min = int(batch_min)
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
            if self.kind == "gru":
                H = self.hidden
                b_i, b_h = self.b_ih, self.b_hh
                b = (b_i.astype(np.float64), b_h.astype(np.float64))
                self._gru_bias = np.concatenate((b[0][: 2 * H] + b[1][: 2 * H], b[0][2 * H :], b[1][2 * H :]))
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
        if self.kind != "mlp" and 0 < len(x) < self.batch_min:
            h = self._h0(h0, len(x))
            res = [self._forward_single(xb, hb) for xb, hb in zip(x, h)]
            return (np.stack([r[0] for r in res]).reshape(x.shape[:2] + (self.n_out,)),
                    np.stack([r[1] for r in res]).reshape(len(x), self.state_size))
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
        if T == 0:  # no step: the state is h0 (the compiled loop reads hs[T − 1])
            return np.empty((0, self.n_out), _F32), self._h0(h0, None)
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
        if self.kind == "gru":
            return self._forward_batch_gru(x, h0)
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

    def _forward_batch_gru(self, x, h0):
        """The GRU over a batch, step by step with a step's data in cache: gh = h W_hhᵀ (BLAS), the fused gate
        kernel (input projection included); the head's products every few steps on their ≈ 4096 new states (few
        Python calls for small batches, activations within L2 for large ones)."""
        B, T, _ = x.shape
        H = self.hidden
        (W1, b1), (W2, b2), (W3, b3) = self.head
        mm = self._mm
        xt = np.ascontiguousarray(x.transpose(1, 0, 2))  # (T, B, n_in): the rows of step t are contiguous
        hs = np.empty((T + 1, B, H), _F32)
        hs[0] = self._h0(h0, B)
        gh = np.empty((B, 3 * H), _F32)
        chunk = max(1, 4096 // max(B, 1))  # steps per head evaluation
        a1 = np.empty((chunk * B, W1.shape[1]), _F32)
        a2 = np.empty((chunk * B, W2.shape[1]), _F32)
        y = np.empty((T, B, self.n_out), _F32)
        flat_h, flat_y = hs.reshape((T + 1) * B, H), y.reshape(T * B, self.n_out)
        for t0 in range(0, T, chunk):
            t1 = min(T, t0 + chunk)
            for t in range(t0, t1):
                mm(hs[t], self.W_hh_T, out=gh)
                _gru_step_batch(xt[t], self.W_ih_T, self._gru_bias, gh, hs[t], hs[t + 1])
            n = (t1 - t0) * B
            mm(flat_h[(t0 + 1) * B : (t1 + 1) * B], W1, out=a1[:n])
            _bias_relu(a1[:n], b1)
            mm(a1[:n], W2, out=a2[:n])
            _bias_relu(a2[:n], b2)
            mm(a2[:n], W3, out=flat_y[t0 * B : t1 * B])
        y += b3
        return np.ascontiguousarray(y.transpose(1, 0, 2)), hs[T].copy()

__all__ = ["NumpyTubeNet"]
