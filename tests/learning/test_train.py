"""Training (§5.3.2): a tiny dataset and a few steps lower the loss, for every architecture; checkpoints."""

import numpy as np
import pytest
import torch

from flightsamp.learning.dataset import DatasetConfig, Scaling, generate_split, targets
from flightsamp.learning.metrics import norm_mae
from flightsamp.learning.models import TubeNet
from flightsamp.learning.train import Checkpoint, TrainConfig, evaluate, train

SMALL = DatasetConfig(d_max=2.0)


@pytest.fixture(scope="module")
def tiny():
    return generate_split(SMALL, "train", 24, seed=0), generate_split(SMALL, "val", 8, seed=0)


def _val_mse(model, sc, ds):
    x = torch.from_numpy(sc.inputs(ds.desired))
    y = torch.from_numpy(sc.scale_targets(targets(ds)))
    with torch.no_grad():
        return float(torch.mean((model(x)[0] - y) ** 2))


@pytest.mark.parametrize("kind", ["gru", "lstm", "rnn", "mlp"])
def test_a_few_steps_lower_the_loss(tiny, kind):
    tr, va = tiny
    torch.manual_seed(0)
    sc = Scaling.fit(tr)
    init = TubeNet(kind, 7, 11, 16)
    before = _val_mse(init, sc, va)
    ck = train(tr, va, TrainConfig(kind=kind, hidden=16, epochs=30, batch_size=8, lr=3e-3, seed=0))
    after = ck.info["best_val_loss"]
    assert ck.curves[-1]["train_loss"] < ck.curves[0]["train_loss"]
    assert after < 0.8 * before, (before, after)
    assert ck.info["epochs_run"] == 30 and ck.info["steps"] == 90


def test_best_validation_checkpoint_and_round_trip(tiny, tmp_path):
    tr, va = tiny
    ck = train(tr, va, TrainConfig(kind="gru", hidden=8, epochs=4, batch_size=8, tbptt=10, seed=1))
    best = min(c["val_loss"] for c in ck.curves)
    assert ck.info["best_val_loss"] == best
    assert _val_mse(ck.model, ck.scaling, va) == pytest.approx(best, rel=1e-4)
    p = ck.save(tmp_path / "m.pt")
    back = Checkpoint.load(p)
    m1, m2 = evaluate(ck.model, ck.scaling, va), evaluate(back.model, back.scaling, va)
    assert m1 == m2 and back.signature == ck.signature and back.dt_s == 0.05


def test_training_is_reproducible(tiny):
    tr, va = tiny
    a = train(tr, va, TrainConfig(kind="gru", hidden=8, epochs=2, batch_size=8, seed=5))
    b = train(tr, va, TrainConfig(kind="gru", hidden=8, epochs=2, batch_size=8, seed=5))
    assert [c["val_loss"] for c in a.curves] == [c["val_loss"] for c in b.curves]


def test_training_device_cpu_is_the_default_and_a_missing_device_is_a_clear_error(tiny, tmp_path, capsys):
    from flightsamp.cli import main

    tr, va = tiny
    cfg = dict(kind="gru", hidden=8, epochs=2, batch_size=8, tbptt=10, seed=5)
    a = train(tr, va, TrainConfig(**cfg))
    b = train(tr, va, TrainConfig(device="cpu", **cfg))
    assert [c["val_loss"] for c in a.curves] == [c["val_loss"] for c in b.curves]
    assert all(v.device.type == "cpu" for v in b.model.state_dict().values()) and b.train_config["device"] == "cpu"
    with pytest.raises(ValueError, match="training device 'cuda:99' is not available"):
        train(tr, va, TrainConfig(device="cuda:99", **cfg))
    tr.save(tmp_path / "train.npz")
    va.save(tmp_path / "val.npz")
    assert main(["train", str(tmp_path), "-o", str(tmp_path / "m.pt"), "--hidden", "8", "--epochs", "1", "--device", "cuda:99", "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cuda:99" in err[0] and not (tmp_path / "m.pt").exists()


def test_train_command_takes_the_head_width(tiny, tmp_path):
    from flightsamp.cli import main

    tr, va = tiny
    tr.save(tmp_path / "train.npz")
    va.save(tmp_path / "val.npz")
    out = tmp_path / "m.pt"
    args = ["train", str(tmp_path), "-o", str(out), "--hidden", "8", "--head", "4", "--epochs", "1", "--batch-size", "8", "-q"]
    assert main(args) == 0
    m = Checkpoint.load(out).model
    assert m.config()["hidden"] == 8 and m.config()["head"] == 4
    assert [layer.out_features for layer in m.head if hasattr(layer, "out_features")] == [4, 4, 11]


def test_norm_mae_eq_5_2():
    t = np.array([[[3.0, 4.0]], [[0.0, 1.0]]])
    p = np.array([[[0.0, 5.0]], [[0.0, 3.0]]])
    assert norm_mae(t, p) == pytest.approx(1.0)  # |5-5| and |1-3| averaged
