"""``flightsamp train DATA_DIR -o MODEL.pt|MODEL.npz``: a tube model trained (§5.3.2); needs torch (``flightsamp[learn]``).

    flightsamp train DATA_DIR -o MODEL.pt|MODEL.npz [--kind gru|lstm|rnn|mlp] [--hidden H] [--epochs N]
                     [--time-limit S] [--tbptt K] [--lr LR] [--seed N] [--curves CURVES.json] [--card CARD.json]

``-o MODEL.npz`` writes torch-free weights, which the planners load without torch.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from flightsamp.cli import args as A
from flightsamp.cli._learning_common import bad_input_is_one_line
from flightsamp.cli.exit_codes import EXIT_OK


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("train", help="train a tube model (§5.3.2)")
    p.add_argument("data", type=A.input_dir, help="dataset directory (train.npz, val.npz)")
    p.add_argument("-o", "--output", required=True, type=A.output_file, help="model to write: .pt (torch checkpoint) or .npz (torch-free weights)")
    p.add_argument("--kind", choices=("gru", "lstm", "rnn", "mlp"), default="gru")
    p.add_argument("--hidden", type=A.positive_int, default=128)
    p.add_argument("--head", type=A.positive_int, default=None, help="width of the MLP head's hidden layers (default: --hidden)")
    p.add_argument("--epochs", type=A.positive_int, default=200)
    p.add_argument("--time-limit", type=A.positive_float, default=None, help="wall-clock budget, s")
    p.add_argument("--max-steps", type=A.positive_int, default=None)
    p.add_argument("--batch-size", type=A.positive_int, default=128)
    p.add_argument("--lr", type=A.positive_float, default=None, help="default: 1e-3 (1e-4 for rnn)")
    p.add_argument("--lr-decay", type=A.positive_float, default=1.0, help="cosine decay of the lr to lr*this over --epochs")
    p.add_argument("--tbptt", type=A.positive_int, default=None, help="truncated back-propagation chunk, samples")
    p.add_argument("--seed", type=A.seed, default=0)
    p.add_argument("--threads", type=A.positive_int, default=1)
    p.add_argument("--device", type=A.torch_device, default="cpu", help="torch device to train on (cpu, cuda; default cpu)")
    p.add_argument("--train-size", type=A.positive_int, default=None, help="use only the first N training trajectories")
    p.add_argument("--curves", type=A.output_file, help="learning curves (JSON; a PNG beside it when matplotlib is present)")
    p.add_argument("--card", type=A.output_file, help="also write a model card (JSON) with test metrics when DATA/test.npz exists")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(func=bad_input_is_one_line(_train))


class _Bar:
    def __init__(self, total: int, quiet: bool):
        from flightsamp.progress import NullBar, bar

        self.bar = NullBar() if quiet else bar(total, "train", unit="epoch")   # stderr, when it is a terminal

    def __call__(self, rec: dict) -> None:
        self.bar.update(1)
        self.bar.set_postfix_str(f"train {rec['train_loss']:.3g}, val {rec['val_loss']:.3g}, best {rec['best_val_loss']:.3g}")

    def close(self):
        self.bar.close()


def _train(args) -> int:
    from flightsamp.learning.weights import require_torch

    require_torch("training")
    if Path(args.output).suffix not in (".pt", ".npz"):
        raise ValueError(f"-o {args.output}: the model file must end in .pt (torch checkpoint) or .npz (torch-free weights)")
    from flightsamp.learning.dataset import TubeDataset
    from flightsamp.learning.train import TrainConfig, evaluate, train

    data = Path(args.data)
    tr = TubeDataset.load(data / "train.npz")
    va = TubeDataset.load(data / "val.npz")
    if args.train_size:
        tr = tr.subset(args.train_size)
    cfg = TrainConfig(kind=args.kind, hidden=args.hidden, head=args.head, epochs=args.epochs, batch_size=args.batch_size, lr=args.lr,
                      time_limit_s=args.time_limit, max_steps=args.max_steps, seed=args.seed, threads=args.threads,
                      tbptt=args.tbptt, lr_decay_final=args.lr_decay, device=args.device)
    bar = _Bar(args.epochs, args.quiet)
    try:
        ck = train(tr, va, cfg, progress=bar)
    finally:
        bar.close()
    ck.info["metrics_val"] = evaluate(ck.model, ck.scaling, va)
    from flightsamp.learning.backend import LearnedTubeBackend

    ck.info["margins"] = LearnedTubeBackend(ck).error_margins(va, 0.999)  # inflation of the learned tubes (DeepSARRT)
    test_path = data / "test.npz"
    te = TubeDataset.load(test_path) if test_path.exists() else None
    if te is not None:
        ck.info["metrics_test"] = evaluate(ck.model, ck.scaling, te)
    ck.info["command"] = "flightsamp " + " ".join(sys.argv[1:]) if len(sys.argv) > 1 else ""
    ck.info["dataset_sizes"] = {"train": len(tr), "val": len(va), "test": len(te) if te is not None else 0}
    if Path(args.output).suffix == ".npz":
        ck.save_npz(args.output)
    else:
        ck.save(args.output)
    if args.curves:
        write_curves(args.curves, ck.curves)
    if args.card:
        from flightsamp.learning.card import write_card

        write_card(args.card, ck, Path(args.output))
    m = ck.info.get("metrics_test", ck.info["metrics_val"])
    if not args.quiet:
        print(f"{args.kind} h={args.hidden}: {ck.info['epochs_run']} epochs in {ck.info['train_time_s']:.0f} s, best val loss "
              f"{ck.info['best_val_loss']:.4g}; MAE r_q {m['mae_rq_m']:.3g} m, u {m['mae_u']:.4g}, r_u {m['mae_ru']:.4g} -> {args.output}")
    return EXIT_OK


def write_curves(path, curves: list) -> None:
    """Learning curves as JSON, and a PNG beside it (log-scale train/val losses) when matplotlib is installed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(curves, indent=1))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    fig, ax = plt.subplots(figsize=(6, 4))
    ep = [c["epoch"] for c in curves]
    ax.semilogy(ep, [c["train_loss"] for c in curves], label="train")
    ax.semilogy(ep, [c["val_loss"] for c in curves], label="val")
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE (scaled outputs)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path.with_suffix(".png"), dpi=100)
    plt.close(fig)
