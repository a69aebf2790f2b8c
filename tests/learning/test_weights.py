"""Torch-free models (issue 20): the shipped ``.npz`` weights are their ``.pt`` checkpoints bit for bit, inference and
planning never import torch, and what needs torch says so in one line naming the ``flightsamp[learn]`` extra."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flightsamp.layout import DIFF_DRIVE_DESIRED, QUADROTOR_DESIRED
from flightsamp.learning.backend import (
    SHIPPED_CARD,
    SHIPPED_CHECKPOINT,
    SHIPPED_DD_CARD,
    SHIPPED_DD_CHECKPOINT,
    SHIPPED_DD_MODEL,
    SHIPPED_MODEL,
    LearnedTubeBackend,
    file_sha256,
)
from flightsamp.learning.card import load_card
from flightsamp.learning.dataset import DatasetConfig, generate_split
from flightsamp.learning.weights import TubeWeights
from flightsamp.trajectory import DesiredTrajectory

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = [(SHIPPED_MODEL, SHIPPED_CHECKPOINT, SHIPPED_CARD, "quadrotor"), (SHIPPED_DD_MODEL, SHIPPED_DD_CHECKPOINT, SHIPPED_DD_CARD, "diff_drive")]


class _NoTorch:
    """A meta-path finder that fails every import of torch, as where the flightsamp[learn] extra is not installed."""

    def find_spec(self, name, path=None, target=None):
        if name == "torch" or name.startswith("torch."):
            raise ModuleNotFoundError(f"No module named {name!r}")
        return None


@pytest.fixture
def no_torch(monkeypatch):
    """`import torch` fails (torch out of sys.modules, which libraries such as SciPy inspect, and its import blocked)."""
    monkeypatch.delitem(sys.modules, "torch", raising=False)
    monkeypatch.setattr(sys, "meta_path", [_NoTorch(), *sys.meta_path])


def _trajectories(system: str) -> list[DesiredTrajectory]:
    ds = generate_split(DatasetConfig(system=system), "test", 12, seed=77)
    layout = DIFF_DRIVE_DESIRED if system == "diff_drive" else QUADROTOR_DESIRED
    return [DesiredTrajectory(d.astype(np.float64)[:n], 0.05, layout=layout) for d, n in zip(ds.desired, (100, 37, 300, 1) * 3)]


def _same(a, b) -> None:
    for k in ("r_q", "r_u", "u", "final"):
        x, y = getattr(a, k), getattr(b, k)
        assert x.dtype == y.dtype and np.array_equal(x, y), k


@pytest.mark.parametrize("npz,pt,card,system", SHIPPED, ids=["quadrotor", "diff_drive"])
def test_shipped_npz_weights_name_their_checkpoint_and_card(npz, pt, card, system):
    w = TubeWeights.load(npz)
    c = load_card(card)
    assert w.source == {"file": pt.name, "sha256": file_sha256(pt)} == {"file": c["model"]["file"], "sha256": c["model"]["sha256"]}
    assert c["weights"]["sha256"] == file_sha256(npz) and c["weights"]["bytes"] == npz.stat().st_size
    assert w.net == c["model"]["network"] and w.info["margins"] == c["margins"] and w.dt_s == c["valid_for"]["dt_s"]
    assert all(v.dtype == np.float32 for v in w.params.values()) and sum(v.size for v in w.params.values()) == c["model"]["n_parameters"]


@pytest.mark.parametrize("npz,pt,card,system", SHIPPED, ids=["quadrotor", "diff_drive"])
def test_shipped_npz_weights_give_the_checkpoints_inference_bit_for_bit(npz, pt, card, system, tmp_path):
    torch = pytest.importorskip("torch")
    from flightsamp.learning.train import Checkpoint

    ck = Checkpoint.load(pt)
    w = TubeWeights.load(npz)
    sd = ck.model.state_dict()
    assert sorted(w.params) == sorted(sd) and all(np.array_equal(w.params[k], sd[k].numpy()) for k in sd)
    for f in ("in_bound", "out_mean", "out_std"):
        assert np.array_equal(getattr(w.scaling, f), getattr(ck.scaling, f)), f
    assert (w.signature, w.dt_s, w.dataset_config, w.train_config, w.curves, w.info) == (
        ck.signature, ck.dt_s, ck.dataset_config, ck.train_config, ck.curves, ck.info)

    from_pt, from_npz = LearnedTubeBackend(ck, pt), LearnedTubeBackend.load(npz)
    assert from_npz.engine == from_pt.engine == "numpy"
    trajs = _trajectories(system)
    for a, b in zip(from_npz.predict_batch(trajs), from_pt.predict_batch(trajs)):  # batched (grouped by length)
        _same(a, b)
    h_a = h_b = None
    for t in trajs[:5]:  # single edges, chained through their hidden states as tree nodes are
        a, b = from_npz.predict(t, h_a), from_pt.predict(t, h_b)
        _same(a, b)
        h_a, h_b = a.final, b.final
    # the torch engine on the .npz weights is the checkpoint's network
    t_npz, t_pt = LearnedTubeBackend.load(npz, engine="torch"), LearnedTubeBackend.load(pt, engine="torch")
    assert isinstance(t_npz.model, torch.nn.Module)
    _same(t_npz.predict(trajs[0]), t_pt.predict(trajs[0]))
    # converting again gives the committed file byte for byte (tools/export_weights.py writes reproducible bytes)
    again = ck.save_npz(tmp_path / npz.name, source=w.source)
    assert again.read_bytes() == npz.read_bytes()


@pytest.mark.parametrize("npz,pt,card,system", SHIPPED, ids=["quadrotor", "diff_drive"])
def test_shipped_files_round_trip_unchanged(npz, pt, card, system, tmp_path):
    """Loading and saving again writes the same .npz bytes and the same .pt content (keys, order and values)."""
    assert TubeWeights.load(npz).save(tmp_path / "w.npz").read_bytes() == npz.read_bytes()
    torch = pytest.importorskip("torch")
    from flightsamp.learning.train import Checkpoint

    a = torch.load(pt, map_location="cpu", weights_only=True)
    b = torch.load(Checkpoint.load(pt).save(tmp_path / "c.pt"), map_location="cpu", weights_only=True)
    assert list(a) == list(b) and list(a["state_dict"]) == list(b["state_dict"])
    assert all(torch.equal(a["state_dict"][k], b["state_dict"][k]) for k in a["state_dict"])
    assert {k: v for k, v in a.items() if k != "state_dict"} == {k: v for k, v in b.items() if k != "state_dict"}


def test_train_writes_torch_free_weights_that_load_without_torch(tmp_path, request):
    pytest.importorskip("torch")
    from flightsamp.cli import main

    small = DatasetConfig(d_max=2.0)
    generate_split(small, "train", 12, seed=0).save(tmp_path / "train.npz")
    generate_split(small, "val", 4, seed=0).save(tmp_path / "val.npz")
    out = tmp_path / "m.npz"
    assert main(["train", str(tmp_path), "-o", str(out), "--hidden", "8", "--epochs", "1", "--batch-size", "8", "-q"]) == 0
    request.getfixturevalue("no_torch")  # from here `import torch` fails: loading and inference must not try
    be = LearnedTubeBackend.load(out)
    assert be.weights.hidden == 8 and be.margins is not None
    p = be.predict(_trajectories("quadrotor")[0])
    assert p.r_q.shape == (100, 3) and np.all(np.isfinite(p.u))


def test_what_needs_torch_is_a_one_line_error_naming_the_extra(tmp_path, no_torch, capsys):
    from flightsamp.cli import main

    cases = [
        (["train", str(tmp_path), "-o", str(tmp_path / "m.pt")], "flightsamp train: training needs torch"),
        (["eval-model", str(SHIPPED_CHECKPOINT), "--fresh", "1"], f"the torch checkpoint {SHIPPED_CHECKPOINT.name} needs torch"),
        (["plan", str(ROOT / "missions" / "free_space.toml"), "--planner", "deep_sarrt", "--option", f"model={SHIPPED_CHECKPOINT}",
          "--max-iterations", "5", "-q", "--dry-run"], f"flightsamp plan: the torch checkpoint {SHIPPED_CHECKPOINT.name} needs torch"),
    ]
    for argv, what in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and what in err[0] and 'pip install "flightsamp[learn]"' in err[0], err
    assert not (tmp_path / "m.pt").exists()
    # the shipped (.npz) model needs none of it
    assert main(["eval-model", "--fresh", "2", "--seed", "3", "--json", str(tmp_path / "m.json")]) == 0
    assert (tmp_path / "m.json").exists() and "gru_quadrotor_ch6.npz" in capsys.readouterr().out


def test_inference_and_deep_planning_never_import_torch():
    """In a fresh interpreter that has torch installed: load the shipped models, predict, plan with DeepSARRT through
    the CLI on the packaged free-space mission: torch is never imported. The plan is bounded by iterations alone (the
    wall-clock limit set out of reach), so its outcome is the seed's: seed 0 reaches the goal (exit 0)."""
    pytest.importorskip("torch")
    code = """
import sys
import numpy as np
import flightsamp.cli, flightsamp.planning.deep, flightsamp.learning.inference
from flightsamp.layout import QUADROTOR_DESIRED
from flightsamp.learning.backend import SHIPPED_DD_MODEL, LearnedTubeBackend
from flightsamp.trajectory import DesiredTrajectory
assert np.all(np.isfinite(LearnedTubeBackend.load().predict(DesiredTrajectory(np.zeros((20, QUADROTOR_DESIRED.size)), 0.05)).r_q))
LearnedTubeBackend.load(SHIPPED_DD_MODEL)
rc = flightsamp.cli.main(["plan", "missions/free_space.toml", "--planner", "deep_sarrt", "--max-iterations", "300", "--time-limit", "1e9",
                        "--seed", "0", "-q", "--dry-run"])
print("rc", rc, "torch" in sys.modules)
"""
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split()[-3:] == ["rc", "0", "False"], r.stdout[-500:]
