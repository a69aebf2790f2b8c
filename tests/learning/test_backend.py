"""The learned tube backend: chaining hidden states = one pass, the shipped model meets its card, mismatches fail."""

import dataclasses

import numpy as np
import pytest
import torch

from flightsamp.control.lee import LeeGains
from flightsamp.dynamics.params import QuadrotorParams, chapter6_uncertainty
from flightsamp.learning.backend import SHIPPED_CARD, SHIPPED_CHECKPOINT, SHIPPED_MODEL, LearnedTubeBackend, ModelMismatchError, file_sha256
from flightsamp.learning.card import load_card
from flightsamp.learning.dataset import DatasetConfig, Scaling, generate_split
from flightsamp.learning.models import TubeNet
from flightsamp.learning.train import Checkpoint
from flightsamp.systems.quadrotor import quadrotor_lee
from flightsamp.trajectory import DesiredTrajectory


@pytest.fixture(scope="module")
def shipped():
    return LearnedTubeBackend.load()


@pytest.fixture(scope="module")
def fresh_test():
    # 40 trajectories generated the card's way (d_l = 2 s, 15 s each) with a seed the card's test set did not use
    return generate_split(DatasetConfig(), "test", 40, seed=2024)


@pytest.mark.parametrize("kind", ["gru", "lstm", "rnn"])
def test_chaining_hidden_states_equals_one_pass(kind, fresh_test):
    torch.manual_seed(1)
    sc = Scaling.fit(fresh_test)
    ck = Checkpoint(model=TubeNet(kind, 7, 11, 24).eval(), scaling=sc, signature=fresh_test.meta["closed_loop"], dt_s=0.05,
                    dataset_config=fresh_test.meta["config"], train_config={})
    be = LearnedTubeBackend(ck)
    d = fresh_test.desired[3].astype(np.float64)
    whole = be.predict(DesiredTrajectory(d, 0.05))
    h = be.initial_state()
    parts = []
    for a, b in ((0, 17), (17, 20), (20, 101), (101, 300)):  # tree edges of various lengths
        p = be.predict(DesiredTrajectory(d[a:b], 0.05), h)
        parts.append(p)
        h = p.final
    for f in ("r_q", "r_u", "u"):
        chained = np.concatenate([getattr(p, f) for p in parts])
        np.testing.assert_allclose(chained, getattr(whole, f), rtol=2e-5, atol=1e-6 * np.abs(getattr(whole, f)).max())
    np.testing.assert_allclose(h, whole.final, atol=2e-6)
    assert h.shape == (48 if kind == "lstm" else 24,)


def test_shipped_model_meets_its_card(shipped, fresh_test):
    card = load_card(SHIPPED_CARD)
    # the card's checkpoint (.pt) and the torch-free weights converted from it (.npz, what is loaded by default)
    assert SHIPPED_CHECKPOINT.stat().st_size <= 5 * 2**20 and card["model"]["bytes"] == SHIPPED_CHECKPOINT.stat().st_size
    assert card["model"]["sha256"] == file_sha256(SHIPPED_CHECKPOINT)
    assert shipped.path == SHIPPED_MODEL and card["weights"]["sha256"] == file_sha256(SHIPPED_MODEL)
    m = shipped.evaluate(fresh_test)
    ref = card["metrics"]["test"]
    # a 40-trajectory draw of the card's 1000-trajectory test distribution: within 50 % of the card, and the target
    assert m["mae_rq_m"] <= 1.5 * ref["mae_rq_m"] and m["mae_rq_m"] <= 1.1e-3, (m, ref)
    assert m["mae_u"] <= 1.5 * ref["mae_u"] and m["mae_ru"] <= 1.5 * ref["mae_ru"], (m, ref)
    # and it is far better than predicting the training mean everywhere
    mean_rq = np.linalg.norm(shipped.scaling.out_mean[:3])
    assert m["mae_rq_m"] < 0.2 * np.mean(np.abs(np.linalg.norm(fresh_test.r_q, axis=-1) - mean_rq))


def test_batched_equals_single(shipped, fresh_test):
    trajs = [DesiredTrajectory(fresh_test.desired[i, :n].astype(np.float64), 0.05) for i, n in ((0, 100), (1, 100), (2, 60))]
    batch = shipped.predict_batch(trajs)
    for t, b in zip(trajs, batch):
        s = shipped.predict(t)
        np.testing.assert_allclose(b.r_q, s.r_q, rtol=1e-5, atol=1e-7)  # float32: BLAS batch vs matrix-vector single
        np.testing.assert_allclose(b.final, s.final, atol=1e-6)


def test_batched_kernels_scale_and_unscale_like_predict(shipped, fresh_test):
    """A batch on the batched kernels (≥ batch_min trajectories, mixed lengths and hidden states): the backend's
    one-pass input scaling and unscaling give predict's bits on the same network outputs, and the predictions agree
    with one-by-one predict to float32 rounding."""
    n = shipped.fast.batch_min + 4
    trajs = [DesiredTrajectory(fresh_test.desired[i, : 40 + 30 * (i % 2)].astype(np.float64), 0.05) for i in range(n)]
    h_start = shipped.predict(DesiredTrajectory(fresh_test.desired[-1, :25].astype(np.float64), 0.05)).final
    h0 = [None if i % 3 else h_start for i in range(n)]  # some from a tree node's state, the others from the root
    batch = shipped.predict_batch(trajs, h0)
    for length in (40, 70):
        idx = [i for i in range(n) if len(trajs[i]) == length]
        x = np.stack([trajs[i].samples[:, shipped._cols_np].astype(np.float32) / shipped._in_bound_np for i in idx])
        h = np.stack([np.zeros(shipped.state_size, np.float32) if h0[i] is None else h0[i] for i in idx])
        y, hf = shipped.fast(x, h)
        r_q, r_u, u = shipped._unscale(y)
        for j, i in enumerate(idx):
            b = batch[i]
            assert np.array_equal(b.r_q, r_q[j]) and np.array_equal(b.r_u, r_u[j]) and np.array_equal(b.u, u[j])
            assert np.array_equal(b.final, hf[j]) and b.final.dtype == np.float32
            s = shipped.predict(trajs[i], h0[i])
            sc = shipped.scaling
            np.testing.assert_allclose(b.r_q, s.r_q, atol=2e-5 * sc.out_std[: sc.n_pos].max())
            np.testing.assert_allclose(b.u, s.u, atol=2e-5 * sc.out_std[sc.n_pos + sc.n_u :].max())
            np.testing.assert_allclose(b.final, s.final, atol=2e-6)


@pytest.mark.parametrize("change", ["mass", "delta", "gains", "rotor_coefficient", "integrator"])
def test_mismatched_closed_loop_is_a_clear_error(change):
    unc = chapter6_uncertainty()
    if change == "mass":
        cl = quadrotor_lee(uncertainty=dataclasses.replace(unc, nominal=unc.nominal * np.array([1.1, 1, 1, 1, 1, 1])),
                           integrator="euler")
    elif change == "delta":
        cl = quadrotor_lee(uncertainty=dataclasses.replace(unc, delta=unc.delta * 2), integrator="euler")
    elif change == "gains":
        cl = quadrotor_lee(gains=LeeGains(k_x=(10.0, 10.0, 25.0)), integrator="euler")
    elif change == "rotor_coefficient":
        cl = quadrotor_lee(nominal=QuadrotorParams(k_f=0.0006), integrator="euler")
    else:
        cl = quadrotor_lee(integrator="rk4")
    with pytest.raises(ModelMismatchError, match="only valid for what it was trained on"):
        LearnedTubeBackend.load(closed_loop=cl, dt_s=0.05)


def test_mismatched_dt_is_a_clear_error(shipped):
    with pytest.raises(ModelMismatchError, match="dt_s"):
        LearnedTubeBackend.load(closed_loop=quadrotor_lee(integrator="euler"), dt_s=0.02)
    with pytest.raises(ModelMismatchError, match="dt"):
        shipped.predict(DesiredTrajectory(np.zeros((5, 11)), 0.01))
    LearnedTubeBackend.load(closed_loop=quadrotor_lee(integrator="euler"), dt_s=0.05)  # the matching configuration loads
