"""Inference of a trained :class:`~flightsamp.learning.models.TubeNet` without torch: NumPy (BLAS) + numba.

At the size of the shipped model (hidden 64, 100-sample edges) torch's per-call and per-step overhead is most of
the inference time (the arithmetic of 100 samples is ≈ 2.3 M multiply-adds). ``tools/bench/learning.py`` times both.
:class:`NumpyTubeNet` computes the same function from the exported weights:

One trajectory (the planners' edges):

1. input projections of all samples in one matrix product, gi = X W_ihᵀ + b_ih (T, G·H) (G = 3 gates for the GRU,
   4 for the LSTM, 1 for the RNN);
2. the recurrence in one compiled loop (numba): per sample the hidden projection W_hh h (matrix–vector product)
   and the fused gate update of PyTorch's cells (``torch.nn.GRU``: r = σ(·), z = σ(·),
   n = tanh(gi_n + r ⊙ (W_hn h + b_hn)), h' = (1 − z) ⊙ n + z ⊙ h; ``torch.nn.LSTM``: i, f, g, o; ``torch.nn.RNN``:
   tanh);
3. the 3-layer MLP head on all samples at once (three matrix products).

A batch (B, T) of GRU trajectories goes step by step so that a step's data stays in cache: one matrix product
[h_t, x_t, 1] M (B × (3H + W)) gives the gates' hidden and input projections with their biases and the head's first
layer of h_t, one compiled float32 kernel (below) computes the gates and the input projection of n, and the head's
other two layers run every ≈ 2048 new states. The whole loop is compiled, ``sgemm_`` called from numba: SciPy's
BLAS (``scipy.linalg.cython_blas``) with ``blas="numpy"``, the default and what the backend uses, so that inference
never imports torch; torch's MKL with ``blas="torch"``; step by step in Python where neither is found. Batches of
fewer than ``batch_min`` trajectories go one by one; other kinds (baselines) use steps 1–3 with one BLAS product per step.

Weights and activations are float32 (as torch's). On the single-trajectory path σ and tanh are evaluated in float64
from an exponential written as straight-line arithmetic (e^y = (Taylor₅(y / 2¹⁰))^(2¹⁰), relative error < 1e-9 for
|y| ≤ 30, arguments clamped there: the clamp changes σ and tanh by < 1e-13) so the compiler vectorises it — numba has
no vector math library here, so a scalar tanh would be a call per element; the batched GRU kernel evaluates them in float32 with
a range-reduced exponential and keeps 1 − z to its digits (below). The outputs equal torch's to < 1e-5
(``tests/learning/test_inference.py`` checks ≤ 1e-5 on scaled outputs and hidden states, and that the
batched kernel is no further from the float64 model than torch). BLAS runs on the threads the process allows.
"""

from __future__ import annotations

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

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
# Over a batch the recurrence is one matrix product per step and the gates are B·H independent evaluations, so the
# gate kernel must run at vector speed: it is float32 (8 lanes per 256-bit vector), and σ, tanh come from
# e^(−a) by range reduction: a = k ln 2 − r, |r| ≤ ln 2 / 2, e^(−a) = e^r / 2^k with e^r − 1 = q from a degree-6
# minimax polynomial (relative error < 4e-9 with its float32 coefficients, 1/16 ulp) and 2^k built from its bits
# (k ≤ 29): σ and tanh are one quotient each, σ(x) = 2^k / (2^k + e^r) (x ≥ 0; e^r / (2^k + e^r) below 0),
# tanh|x| = (2^k − 1 − q) / (2^k + 1 + q), which keeps its digits near 0 (errors ≈ 1 ulp of float32, as torch's).
# The update is written h' = h + (1 − z) ⊙ (n − h) with 1 − z = σ(−pre_z) evaluated directly: z is near 1 on the
# units that hold their state, and z rounded to float32 there (what torch does) loses the digits of 1 − z —
# computed that way the float32 kernel drifts from the float64 model by 4x torch's own error over 300 steps; as
# written it stays within torch's (64 trajectories of 300 steps: hidden states 1.8e-6 from the float64 model, torch
# 2.4e-6). The fast-math flags exclude reassociation, which would undo the split of ln 2 and the cancellation-free
# numerators, and approximate reciprocals (a division is one instruction; reciprocal + Newton step are four).
_GATE_FLAGS = {"nnan", "ninf", "nsz", "contract"}
_LOG2E, _HALF, _ONE, _TWO, _ZERO = _F32(1.4426950408889634), _F32(0.5), _F32(1.0), _F32(2.0), _F32(0.0)
_LN2_HI, _LN2_LO = _F32(0.693359375), _F32(-2.1219444005469057e-4)  # ln 2 = hi + lo, k·hi exact for k < 2¹⁵
# e^r − 1 ≈ r (1 + r (c2 + r (c3 + r (c4 + r (c5 + r c6))))) on |r| ≤ ln 2 / 2 (Lawson-iterated least squares)
_C2, _C3, _C4, _C5, _C6 = (_F32(c) for c in (0.4999999403953552, 0.1666652113199234, 0.04166838899254799,
                                             0.008368710055947304, 0.0013814616249874234))
_AMAX = _F32(20.0)  # σ(−20) = 2e-9 and 1 − tanh(10) = 4e-9: the clamp changes σ and tanh by < 1/30 ulp


@intrinsic
def _pow2(typingctx, k):
    """2^k as float32 for an int32 k in [−126, 127], from its bits ((k + 127) << 23); vectorises."""
    if k != types.int32:
        return None

    def codegen(context, builder, sig, args):
        i32 = ir.IntType(32)
        e = builder.shl(builder.add(args[0], ir.Constant(i32, 127)), ir.Constant(i32, 23))
        return builder.bitcast(e, ir.FloatType())

    return types.float32(types.int32), codegen


@numba.njit(inline="always", fastmath=_GATE_FLAGS, error_model="numpy", cache=True)
def _expm32(a):
    """e^(−a) = (1 + q) / p for 0 ≤ a ≤ 20 (float32; callers clamp): returns (p = 2^k, q = e^r − 1)."""
    k = np.int32(a * _LOG2E + _HALF)
    kf = _F32(k)
    r = (kf * _LN2_HI - a) + kf * _LN2_LO  # k (ln 2)_hi + k (ln 2)_lo − a
    q = r * (_ONE + r * (_C2 + r * (_C3 + r * (_C4 + r * (_C5 + r * _C6)))))
    return _pow2(k), q


@numba.njit(inline="always", fastmath=_GATE_FLAGS, error_model="numpy", cache=True)
def _sigmoid32(x):
    p, q = _expm32(min(abs(x), _AMAX))
    e = _ONE + q
    return (p if x >= _ZERO else e) / (p + e)


@numba.njit(inline="always", fastmath=_GATE_FLAGS, error_model="numpy", cache=True)
def _tanh32(x):
    p, q = _expm32(min(_TWO * abs(x), _AMAX))
    t = ((p - _ONE) - q) / ((p + _ONE) + q)
    return t if x >= _ZERO else -t


@numba.njit(fastmath=_GATE_FLAGS, error_model="numpy", cache=True)
def _gru_gates32(g, gi, zin, zout, a1):
    """One GRU step of a batch from its products g (B, 3H + W) = [h, x, 1] M (columns: pre_r, pre_z, W_hn h + b_hn,
    head layer 1 of h) and gi (B, H) = W_in x + b_in: the new state into zout[:, :H] (zin, zout (B, K) rows
    [h, x, 1]), ReLU(head layer 1) into a1 (B, W)."""
    B, H = gi.shape
    for b in range(B):  # one view per operand: unit-stride loads the vectoriser sees (no gathers)
        gr, gz, gn, ga, gib = g[b, :H], g[b, H : 2 * H], g[b, 2 * H : 3 * H], g[b, 3 * H :], gi[b]
        hi, ho, ab = zin[b, :H], zout[b, :H], a1[b]
        for j in range(H):
            r = _sigmoid32(gr[j])
            w = _sigmoid32(-gz[j])  # 1 − z with its digits (see above)
            n = _tanh32(gib[j] + r * gn[j])
            h = hi[j]
            ho[j] = h + w * (n - h)
        for j in range(ab.shape[0]):
            ab[j] = max(ga[j], _ZERO)


@numba.njit(error_model="numpy", cache=True)
def _sgemm(f, ch, dims, sc, a, lda, b, ldb, c, ldc, m, n, k):
    """Row-major c (m, n) = a (m, k) b (k, n) through the Fortran ``sgemm_`` ``f`` (column-major: cᵀ = bᵀ aᵀ);
    a, b, c are float32 arrays (views) whose first elements are the matrices', ld* the row strides (elements)."""
    dims[0], dims[1], dims[2], dims[3], dims[4], dims[5] = n, m, k, ldb, lda, ldc
    f(ch.ctypes, ch.ctypes, dims[0:].ctypes, dims[1:].ctypes, dims[2:].ctypes, sc.ctypes, b.ctypes, dims[3:].ctypes,
      a.ctypes, dims[4:].ctypes, sc[1:].ctypes, c.ctypes, dims[5:].ctypes)


@numba.njit(fastmath=_GATE_FLAGS, error_model="numpy", cache=True)
def _bias_relu_rows(a, b):
    """a ← max(a + b, 0) in place (a (N, M), b (M,))."""
    for i in range(a.shape[0]):
        ai = a[i]
        for j in range(ai.shape[0]):
            ai[j] = max(ai[j] + b[j], _ZERO)


@numba.njit(fastmath=_GATE_FLAGS, error_model="numpy", cache=True)
def _add_bias_to(y3, b3, y, t0, B):
    """y[b, t0 + i // B] = y3[i] + b3 for the rows i of y3 (step-major, batches of B)."""
    for i in range(y3.shape[0]):
        yi, src = y[i % B, t0 + i // B], y3[i]
        for j in range(src.shape[0]):
            yi[j] = src[j] + b3[j]


@numba.njit(error_model="numpy", cache=True)
def _gru_batch_mkl(f, Z, M, M_in, W2, b2, W3, b3, y, chunk):
    """The batched GRU with head, all steps in one compiled loop (BLAS through ``f``): Z (T + 1, B, K) rows
    [h, x_t, 1] with h0 in Z[0] and x filled in, M (K, 3H + W) and M_in (n_in + 1, H) the fused weights; states into
    Z[1:], y (B, T, n_out). Every ``chunk`` steps the head's layers 2 and 3 run on their new states."""
    T1, B, K = Z.shape
    T = T1 - 1
    N = M.shape[1]
    K_in, H = M_in.shape
    Wd, W2o, n_out = W2.shape[0], W2.shape[1], W3.shape[1]
    ch = np.array([78], np.uint8)  # 'N'
    dims = np.empty(6, np.int32)
    sc = np.array([1.0, 0.0], np.float32)
    g = np.empty((B, N), np.float32)
    gi = np.empty((B, H), np.float32)
    a1 = np.empty((chunk * B, Wd), np.float32)
    a2 = np.empty((chunk * B, W2o), np.float32)
    y3 = np.empty((chunk * B, n_out), np.float32)
    fill, s0 = 0, 0  # a1 holds head layer 1 of the states of steps s0 … s0 + fill − 1
    for t in range(T + 1):
        if t > 0 and fill == chunk:
            n = fill * B
            _sgemm(f, ch, dims, sc, a1, Wd, W2, W2o, a2, W2o, n, W2o, Wd)
            _bias_relu_rows(a2[:n], b2)
            _sgemm(f, ch, dims, sc, a2, W2o, W3, n_out, y3, n_out, n, n_out, W2o)
            _add_bias_to(y3[:n], b3, y, s0, B)
            s0, fill = s0 + fill, 0
        zt, rows = Z[t], a1[fill * B : (fill + 1) * B]
        if t < T:
            _sgemm(f, ch, dims, sc, zt, K, M, N, g, N, B, N, K)
            _sgemm(f, ch, dims, sc, zt[0, H:], K, M_in, H, gi, H, B, H, K_in)  # [x, 1] M_in
            _gru_gates32(g, gi, zt, Z[t + 1], rows)  # rows: ReLU(head layer 1) of h_t, the output of step t − 1
        else:  # the last state: head layer 1 only
            _sgemm(f, ch, dims, sc, zt, K, M[0, 3 * H :], N, g, N, B, Wd, K)
            for b in range(B):
                for j in range(Wd):
                    rows[b, j] = max(g[b, j], _ZERO)
        if t > 0:
            fill += 1
    n = fill * B
    _sgemm(f, ch, dims, sc, a1, Wd, W2, W2o, a2, W2o, n, W2o, Wd)
    _bias_relu_rows(a2[:n], b2)
    _sgemm(f, ch, dims, sc, a2, W2o, W3, n_out, y3, n_out, n, n_out, W2o)
    _add_bias_to(y3[:n], b3, y, s0, B)


@numba.njit(cache=True)
def scaled_inputs(s, cols, in_bound):
    """Network inputs of stacked desired samples s (B, T, n_d): float32(s[..., cols]) / in_bound (float32), in one
    pass (the bits of ``s[..., cols].astype(np.float32) / in_bound``)."""
    B, T, _ = s.shape
    x = np.empty((B, T, cols.shape[0]), np.float32)
    for b in range(B):
        for t in range(T):
            for k in range(cols.shape[0]):
                x[b, t, k] = np.float32(s[b, t, cols[k]]) / in_bound[k]
    return x


@numba.njit(cache=True)
def _fill_inputs(s, cols, in_bound, Z, H):
    """Z[t, b, H + k] = :func:`scaled_inputs` (s)[b, t, k] for the T steps of s (B, T, n_d)."""
    B, T, _ = s.shape
    for t in range(T):
        for b in range(B):
            for k in range(cols.shape[0]):
                Z[t, b, H + k] = np.float32(s[b, t, cols[k]]) / in_bound[k]


def _mkl_sgemm():
    """MKL's ``sgemm_`` from the loaded torch (the products torch.matmul runs, on torch's threads), or None."""
    try:
        import ctypes
        import os

        import torch

        lib = ctypes.CDLL(os.path.join(os.path.dirname(torch.__file__), "lib", "libtorch_cpu.so"))
        f = lib.sgemm_
    except (ImportError, OSError, AttributeError):
        return None
    f.restype = None
    f.argtypes = [ctypes.c_void_p] * 13
    return f


def _scipy_sgemm():
    """SciPy's BLAS ``sgemm`` (``scipy.linalg.cython_blas``, the Fortran calling convention of ``sgemm_``, LP64) as a
    ctypes function numba can call, or None where SciPy does not export it."""
    try:
        import ctypes

        from scipy.linalg import cython_blas

        capsule = cython_blas.__pyx_capi__["sgemm"]
        api = ctypes.pythonapi
        api.PyCapsule_GetName.restype, api.PyCapsule_GetName.argtypes = ctypes.c_char_p, [ctypes.py_object]
        api.PyCapsule_GetPointer.restype = ctypes.c_void_p
        api.PyCapsule_GetPointer.argtypes = [ctypes.py_object, ctypes.c_char_p]
        address = api.PyCapsule_GetPointer(capsule, api.PyCapsule_GetName(capsule))
    except (ImportError, AttributeError, KeyError, ValueError):
        return None
    return ctypes.CFUNCTYPE(None, *[ctypes.c_void_p] * 13)(address) if address else None


_KIND_ID = {"gru": 0, "lstm": 1, "rnn": 2}
_GATES = {"gru": 3, "lstm": 4, "rnn": 1}


class NumpyTubeNet:
    """The function of a :class:`~flightsamp.learning.models.TubeNet` (eval mode) on exported float32 weights.

    ``model``: a ``TubeNet`` or its :class:`~flightsamp.learning.weights.TubeWeights` (the same parameters give the
    same outputs, bit for bit); only ``blas="torch"`` imports torch.

    ``forward(x, h0)`` takes scaled inputs x (T, n_in) or (B, T, n_in) and h0 (state_size,) / (B, state_size) or
    None (zeros) and returns (y scaled outputs (…, T, n_out), h_F (…, state_size)), like ``TubeNet.forward``.
    """

    def __init__(self, model, blas: str = "numpy", batch_min: int | None = None):
        """``blas``: whose matrix products ("numpy": NumPy's, and SciPy's ``sgemm`` in the compiled batched loop; or
        "torch", MKL on one thread); ``batch_min``: batches of fewer
        trajectories go one by one through the compiled single-trajectory loop. Default: 2 for a GRU whose batched
        loop is compiled (it beats the single-trajectory loop from two trajectories on), else 12 (the batched
        path pays Python calls per step, so it only pays off for larger batches)."""
        if batch_min is not None and batch_min < 1:
            raise ValueError(f"batch_min must be ≥ 1, got {batch_min}")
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
        sd = {k: np.asarray(v.detach().cpu().numpy() if hasattr(v, "detach") else v, dtype=_F32)
              for k, v in model.state_dict().items()}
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
        self._sgemm_f = None
        if self.kind == "gru":
            self._M = self._fused_gru_weights()
            # the compiled batched loop calls sgemm_ itself: MKL's through torch, else SciPy's BLAS (None where neither
            # exports it: the loop stays in Python)
            self._sgemm_f = _mkl_sgemm() if blas == "torch" else _scipy_sgemm()
        self.batch_min = int(batch_min) if batch_min is not None else (2 if self._sgemm_f is not None else 12)

    def _fused_gru_weights(self) -> np.ndarray:
        """M (K, 3H + W), K = H + n_in + 1, with [h, x, 1] M = [pre_r, pre_z, W_hn h + b_hn, head layer 1 of h]
        (pre_r = W_ir x + W_hr h + b_ir + b_hr, likewise z): a batched step is one product and the gate kernel."""
        H, n_in = self.hidden, self.n_in
        W1, b1 = self.head[0]
        W_ih, W_hh = self.W_ih_T.T, self.W_hh
        b_i, b_h = self.b_ih.astype(np.float64), self.b_hh.astype(np.float64)
        M = np.zeros((H + n_in + 1, 3 * H + W1.shape[1]), _F32)
        M[:H, : 3 * H] = W_hh.T
        M[:H, 3 * H :] = W1
        M[H : H + n_in, : 2 * H] = W_ih[: 2 * H].T
        M[H + n_in, : 2 * H] = b_i[: 2 * H] + b_h[: 2 * H]
        M[H + n_in, 2 * H : 3 * H] = b_h[2 * H :]
        M[H + n_in, 3 * H :] = b1
        # [x, 1] M_in = W_in x + b_in, a product of its own: as columns of M it would be 8/9 zeros (the h rows)
        self._M_in = np.ascontiguousarray(np.vstack((W_ih[2 * H :].T, self.b_ih[None, 2 * H :])))
        return M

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

    def forward_samples(self, s: np.ndarray, cols: np.ndarray, in_bound: np.ndarray, h0: np.ndarray | None = None):
        """:meth:`forward` of the inputs float32(s[..., cols]) / in_bound — stacked desired samples s (B, T, n_d),
        float64, scaled as :class:`~flightsamp.learning.backend.LearnedTubeBackend` scales them (in_bound float32) —
        which the batched GRU writes straight into its step buffer."""
        if self.kind == "gru" and s.ndim == 3 and len(s) >= self.batch_min and s.shape[1] > 0:
            return self._forward_batch_gru(s, h0, raw=(cols, in_bound))
        return self.forward(scaled_inputs(s, cols, in_bound), h0)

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

    def _forward_batch_gru(self, x, h0, raw=None):
        """The GRU over a batch: per step one product [h_t, x_t, 1] M (the gates' hidden and input projections and the
        head's first layer of h_t at once) and the float32 gate kernel; the head's other two layers every few steps on
        their ≈ 2048 new states. With MKL (``blas="torch"``) all of it runs in one compiled loop, else step by step
        here. ``raw`` = (cols, in_bound): x are unscaled samples (:meth:`forward_samples`)."""
        B, T, _ = x.shape
        H, n_in = self.hidden, self.n_in
        if T == 0 or B == 0:  # no step (the state stays h0) or no trajectory
            return np.empty((B, T, self.n_out), _F32), self._h0(h0, B)
        Z = np.empty((T + 1, B, H + n_in + 1), _F32)  # rows [h_t, x_t, 1]
        Z[0, :, :H] = self._h0(h0, B)
        if raw is None:
            Z[:T, :, H : H + n_in] = x.transpose(1, 0, 2)
        else:
            _fill_inputs(x, raw[0], raw[1], Z, H)
        Z[T, :, H : H + n_in] = 0.0
        Z[:, :, H + n_in] = 1.0
        (_, _), (W2, b2), (W3, b3) = self.head
        chunk = max(1, 2048 // B)  # steps per evaluation of the head's last layers (their activations stay in L2)
        y = np.empty((B, T, self.n_out), _F32)
        if self._sgemm_f is not None:
            _gru_batch_mkl(self._sgemm_f, Z, self._M, self._M_in, W2, b2, W3, b3, y, chunk)
            return y, Z[T, :, :H].copy()
        mm, M = self._mm, self._M
        Wd = W2.shape[0]
        g = np.empty((B, M.shape[1]), _F32)
        gi = np.empty((B, H), _F32)
        a1 = np.empty((chunk * B, Wd), _F32)
        a2 = np.empty((chunk * B, W2.shape[1]), _F32)
        y3 = np.empty((chunk * B, self.n_out), _F32)
        fill, s0 = 0, 0  # a1 holds head layer 1 of the states of steps s0 … s0 + fill − 1
        for t in range(T + 2):
            if t > 0 and (fill == chunk or t == T + 1):
                n = fill * B
                mm(a1[:n], W2, out=a2[:n])
                _bias_relu_rows(a2[:n], b2)
                mm(a2[:n], W3, out=y3[:n])
                _add_bias_to(y3[:n], b3, y, s0, B)
                s0, fill = s0 + fill, 0
            if t == T + 1:
                break
            rows = a1[fill * B : (fill + 1) * B]
            mm(Z[t], M, out=g)
            if t < T:
                mm(Z[t, :, H:], self._M_in, out=gi)
                _gru_gates32(g, gi, Z[t], Z[t + 1], rows)  # rows: ReLU(head layer 1) of h_t
            else:  # the last state: its head layer 1 only
                np.maximum(g[:, 3 * H :], 0.0, out=rows)
            if t > 0:
                fill += 1
        return y, Z[T, :, :H].copy()


__all__ = ["NumpyTubeNet", "scaled_inputs"]
