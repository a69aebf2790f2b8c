"""The NumPy/numba inference path computes the torch model's function (≤ 1e-5), for every kind, single and batched."""

import copy

import numba
import numpy as np
import pytest
import torch

from flightsamp.learning.backend import LearnedTubeBackend
from flightsamp.learning.dataset import DatasetConfig, generate_split
from flightsamp.learning.inference import _GATE_FLAGS, NumpyTubeNet, _exp, _expm32, _sigmoid32, _tanh32
from flightsamp.learning.models import TubeNet
from flightsamp.trajectory import DesiredTrajectory

TOL = 1e-5  # on standard-scaled outputs and hidden states (torch's own float32 error vs float64 is ≈ 1e-5 on these inputs)


@pytest.fixture(scope="module")
def shipped():
    return LearnedTubeBackend.load(engine="torch")


@pytest.fixture(scope="module")
def scaled_inputs(shipped):
    ds = generate_split(DatasetConfig(), "test", 6, seed=31)
    return shipped.scaling.inputs(ds.desired)  # (6, 300, 7) float32, what the network sees


def _torch(model, x, h0):
    with torch.inference_mode():
        y, h = model(torch.from_numpy(x), None if h0 is None else torch.from_numpy(h0))
    return y.numpy(), h.numpy()


def test_exponential_is_accurate_where_the_activations_use_it():
    y = np.linspace(-30.0, 30.0, 20001)
    got = np.array([_exp(v) for v in y])
    np.testing.assert_allclose(got, np.exp(y), rtol=1e-9)


@numba.njit(fastmath=_GATE_FLAGS, error_model="numpy")
def _gate_functions(x):  # compiled as in the gate kernel: the same flags, vectorised over x
    s, t, p, q = np.empty_like(x), np.empty_like(x), np.empty_like(x), np.empty_like(x)
    for i in range(x.shape[0]):
        s[i] = _sigmoid32(x[i])
        t[i] = _tanh32(x[i])
        p[i], q[i] = _expm32(min(abs(x[i]), np.float32(20.0)))
    return s, t, p, q


def test_float32_activations_of_the_batched_gates_are_accurate():
    x = np.concatenate((np.linspace(-25.0, 25.0, 400001), np.geomspace(1e-8, 1e-2, 300), -np.geomspace(1e-8, 1e-2, 300)))
    x = x.astype(np.float32)
    xd = x.astype(np.float64)
    s, t, p, q = _gate_functions(x)
    a = np.minimum(np.abs(xd), 20.0)
    assert np.array_equal(p, 2.0 ** np.round(np.log2(p)))  # exact powers of two, built from their bits
    np.testing.assert_allclose((1.0 + q.astype(np.float64)) / p, np.exp(-a), rtol=1e-7)  # e^(−a) = (1 + q) / 2^k
    eps = np.finfo(np.float32).eps
    sig = 1.0 / (1.0 + np.exp(-xd))
    assert np.abs(s - sig).max() <= 1.5 * eps  # ≈ 1 ulp of values up to 1, as torch's float32 sigmoid (0.75 ulp on this grid)
    # σ(−x) keeps its relative digits where it is small (1 − z of a gate near 1: what the kernel computes it for)
    small = (xd < -1.0) & (xd > -20.0)
    assert (np.abs(s[small] - sig[small]) / sig[small]).max() <= 3 * eps  # 1.4 ulp on this grid
    assert np.abs(t - np.tanh(xd)).max() <= 1.5 * eps  # 0.9 ulp on this grid
    tiny = (np.abs(xd) < 1e-2) & (xd != 0)  # tanh keeps its digits near 0
    assert (np.abs(t[tiny] - np.tanh(xd[tiny])) / np.abs(np.tanh(xd[tiny]))).max() <= 3 * eps  # 1.0 ulp on this grid
    assert np.all(np.sign(t) == np.sign(xd)) and np.all((s > 0) & (s <= 1))


@pytest.mark.parametrize("blas", ["numpy", "torch"])
def test_shipped_gru_equals_torch_single_batched_and_chained(shipped, scaled_inputs, blas):
    f = NumpyTubeNet(shipped.model, blas=blas, batch_min=1)  # the batched kernels even for 6 trajectories
    x = scaled_inputs
    y_t, h_t = _torch(shipped.model, x, None)
    y, h = f(x)
    assert y.shape == y_t.shape and h.shape == h_t.shape
    np.testing.assert_allclose(y, y_t, atol=TOL)
    np.testing.assert_allclose(h, h_t, atol=TOL)
    y1, h1 = NumpyTubeNet(shipped.model, blas=blas, batch_min=len(x) + 1)(x)  # one by one
    np.testing.assert_allclose(y1, y_t, atol=TOL)
    np.testing.assert_allclose(h1, h_t, atol=TOL)
    # one trajectory at a time, chained over tree edges of several lengths from the previous edge's h_F
    hh = None
    parts = []
    for a, b in ((0, 1), (1, 40), (40, 137), (137, 300)):
        yy, hh = f(x[2, a:b], hh)
        parts.append(yy)
    np.testing.assert_allclose(np.concatenate(parts), y_t[2], atol=TOL)
    np.testing.assert_allclose(hh, h_t[2], atol=TOL)
    # and torch's own float32 rounding is of the same size: both are within 2e-5 of the float64 model
    y64, _ = _torch(copy.deepcopy(shipped.model).double(), x.astype(np.float64), None)
    assert np.abs(y - y64).max() <= 2e-5 and np.abs(y_t - y64).max() <= 2e-5


def test_batched_gru_float32_kernel_stays_within_torchs_own_rounding(shipped, scaled_inputs):
    """The batched kernel computes in float32; written with 1 − z = σ(−pre_z) it is no further from the float64 model
    than torch's float32 GRU (with z rounded near 1 it drifted to 4x torch's error over 300 steps)."""
    x = scaled_inputs
    y_t, h_t = _torch(shipped.model, x, None)
    m64 = copy.deepcopy(shipped.model).double()
    y64, h64 = _torch(m64, x.astype(np.float64), None)
    ref_y, ref_h = np.abs(y_t - y64).max(), np.abs(h_t - h64).max()
    mkl = NumpyTubeNet(shipped.model, blas="torch", batch_min=1)
    scipy_blas = NumpyTubeNet(shipped.model, blas="numpy", batch_min=1)  # the default: compiled on SciPy's sgemm
    assert scipy_blas._sgemm_f is not None
    loop = NumpyTubeNet(shipped.model, blas="torch", batch_min=1)
    loop._sgemm_f = None  # the same kernels, one step per Python iteration (where no sgemm_ is found)
    for f in (mkl, scipy_blas, loop):
        y, h = f(x)
        assert np.abs(y - y64).max() <= 1.25 * ref_y and np.abs(h - h64).max() <= 1.25 * ref_h
    np.testing.assert_allclose(scipy_blas(x)[0], loop(x)[0], atol=1e-6)  # the compiled loop is the Python one
    if mkl._sgemm_f is not None:  # this torch has MKL: both loops agree to the products' rounding
        np.testing.assert_allclose(mkl(x)[0], loop(x)[0], atol=1e-6)


@pytest.mark.parametrize("kind", ["gru", "lstm", "rnn", "mlp"])
def test_every_kind_equals_torch_from_nonzero_hidden_states(kind, scaled_inputs):
    torch.manual_seed(3)
    m = TubeNet(kind, 7, 11, 32).eval()
    rng = np.random.default_rng(5)
    x = scaled_inputs[:, :120]
    h0 = rng.normal(0.0, 0.5, (len(x), m.state_size)).astype(np.float32) if m.state_size else None
    y_t, h_t = _torch(m, x, h0)
    f = NumpyTubeNet(m, batch_min=1)
    h0_before = None if h0 is None else h0.copy()
    for g in (f, NumpyTubeNet(m, batch_min=len(x) + 1)):  # batched kernels; one trajectory at a time
        y, h = g(x, h0)
        np.testing.assert_allclose(y, y_t, atol=TOL)
        np.testing.assert_allclose(h, h_t, atol=TOL)
    y1, h1 = f(x[4], None if h0 is None else h0[4])
    np.testing.assert_allclose(y1, y_t[4], atol=TOL)
    np.testing.assert_allclose(h1, h_t[4], atol=TOL)
    if h0 is not None:
        assert np.array_equal(h0, h0_before)  # the caller's hidden states are not updated in place


def test_backend_engines_agree_in_physical_units(shipped, scaled_inputs):
    fast = LearnedTubeBackend.load()
    assert fast.engine == "numpy" and shipped.engine == "torch"
    ds = generate_split(DatasetConfig(), "test", 3, seed=32)
    trajs = [DesiredTrajectory(d.astype(np.float64)[:n], 0.05) for d, n in zip(ds.desired, (100, 200, 300))]
    sc = shipped.scaling
    std = {"r_q": sc.out_std[: sc.n_pos], "r_u": sc.out_std[sc.n_pos : sc.n_pos + sc.n_u], "u": sc.out_std[sc.n_pos + sc.n_u :]}
    for a, b in zip(fast.predict_batch(trajs), [shipped.predict(t) for t in trajs]):
        for k in ("r_q", "r_u", "u"):
            np.testing.assert_allclose(getattr(a, k), getattr(b, k), atol=TOL * std[k].max())
        np.testing.assert_allclose(a.final, b.final, atol=TOL)
    with pytest.raises(ValueError, match="engine"):
        LearnedTubeBackend.load(engine="jax")


@pytest.mark.parametrize("batch", [0, 3, 20])  # empty; one by one; the batched kernels
def test_zero_length_sequences_keep_the_hidden_state(shipped, batch):
    f = NumpyTubeNet(shipped.model)
    h0 = np.random.default_rng(7).normal(0.0, 0.5, (batch, f.state_size)).astype(np.float32)
    y, h = f(np.zeros((batch, 0, f.n_in), np.float32), h0)
    assert y.shape == (batch, 0, f.n_out) and np.array_equal(h, h0)
    y, h = f(np.zeros((batch, 4, f.n_in), np.float32), h0)
    assert y.shape == (batch, 4, f.n_out) and h.shape == h0.shape and np.isfinite(y).all()
