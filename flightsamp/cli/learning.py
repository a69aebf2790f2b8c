"""``flightsamp dataset``, ``flightsamp train``, ``flightsamp eval-model`` (edge module).

    flightsamp dataset OUT_DIR [--system quadrotor|diff_drive] [--train N --val N --test N] [--seed N]
                       [--workers N | --scheduler ADDRESS | --serial]
    flightsamp train DATA_DIR -o MODEL.pt|MODEL.npz [--kind gru|lstm|rnn|mlp] [--hidden H] [--epochs N]
                     [--time-limit S] [--tbptt K] [--lr LR] [--seed N] [--curves CURVES.json] [--card CARD.json]
    flightsamp eval-model [MODEL.npz|MODEL.pt] [--data DIR | --fresh N --seed N] [--json OUT.json]

Only ``train`` (and reading a ``.pt`` checkpoint) needs torch, the ``flightsamp[learn]`` extra; without it they exit
2 with a one-line error naming the extra. ``train -o MODEL.npz`` writes torch-free weights, which the planners load
without torch. Exit codes: 0 ok, 1 no result, 2 bad input or missing extra.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from flightsamp.cli import args as A
from flightsamp.cli.exit_codes import EXIT_BAD_INPUT, EXIT_OK

COMMANDS = ("dataset", "train", "eval-model")


def add_learning_parsers(subparsers) -> None:
    p = subparsers.add_parser("dataset", help="generate a learned-tube dataset (§5.2.3) on Dask")
    p.add_argument("out", type=A.output_dir, help="output directory (train.npz, val.npz, test.npz)")
    p.add_argument("--system", choices=("quadrotor", "diff_drive"), default="quadrotor")
    p.add_argument("--train", type=A.nonnegative_int, default=8000, help="training trajectories (thesis: 8000)")
    p.add_argument("--val", type=A.nonnegative_int, default=2000, help="validation trajectories (thesis: 2000)")
    p.add_argument("--test", type=A.nonnegative_int, default=1000, help="test trajectories (thesis: 1000)")
    p.add_argument("--seed", type=A.seed, default=0)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=A.positive_int, default=None, help="LocalCluster workers (default: one per core)")
    g.add_argument("--scheduler", type=A.dask_address, default=None, metavar="ADDRESS", help="an existing Dask scheduler")
    g.add_argument("--serial", action="store_true", help="no Dask: generate in this process")
    p.add_argument("--chunk-size", type=A.positive_int, default=50, help="trajectories per Dask task")

    t = subparsers.add_parser("train", help="train a tube model (§5.3.2)")
    t.add_argument("data", type=A.input_dir, help="dataset directory (train.npz, val.npz)")
    t.add_argument("-o", "--output", required=True, type=A.output_file, help="model to write: .pt (torch checkpoint) or .npz (torch-free weights)")
    t.add_argument("--kind", choices=("gru", "lstm", "rnn", "mlp"), default="gru")
    t.add_argument("--hidden", type=A.positive_int, default=128)
    t.add_argument("--head", type=A.positive_int, default=None, help="width of the MLP head's hidden layers (default: --hidden)")
    t.add_argument("--epochs", type=A.positive_int, default=200)
    t.add_argument("--time-limit", type=A.positive_float, default=None, help="wall-clock budget, s")
    t.add_argument("--max-steps", type=A.positive_int, default=None)
    t.add_argument("--batch-size", type=A.positive_int, default=128)
    t.add_argument("--lr", type=A.positive_float, default=None, help="default: 1e-3 (1e-4 for rnn)")
    t.add_argument("--lr-decay", type=A.positive_float, default=1.0, help="cosine decay of the lr to lr*this over --epochs")
    t.add_argument("--tbptt", type=A.positive_int, default=None, help="truncated back-propagation chunk, samples")
    t.add_argument("--seed", type=A.seed, default=0)
    t.add_argument("--threads", type=A.positive_int, default=1)
    t.add_argument("--device", type=A.torch_device, default="cpu", help="torch device to train on (cpu, cuda; default cpu)")
    t.add_argument("--train-size", type=A.positive_int, default=None, help="use only the first N training trajectories")
    t.add_argument("--curves", type=A.output_file, help="learning curves (JSON; a PNG beside it when matplotlib is present)")
    t.add_argument("--card", type=A.output_file, help="also write a model card (JSON) with test metrics when DATA/test.npz exists")
    t.add_argument("-q", "--quiet", action="store_true")

    e = subparsers.add_parser("eval-model", help="metrics (eq. 5.2) of a tube model on a test set")
    e.add_argument("model", nargs="?", type=A.input_file, default=None, help="model, .npz or .pt (default: the shipped model)")
    e.add_argument("--data", type=A.input_path, help="dataset directory or .npz (default: a fresh test set)")
    e.add_argument("--fresh", type=A.positive_int, default=100, help="size of the fresh test set")
    e.add_argument("--split", choices=("train", "val", "test"), default="test")
    e.add_argument("--seed", type=A.seed, default=12345)
    e.add_argument("--json", type=A.output_file, help="write the metrics as JSON")
    for parser in (p, t, e):
        parser.set_defaults(func=run_learning_command)


def run_learning_command(args) -> int | None:
    """Run ``args.command`` when it is one of ours (exit code), None otherwise."""
    from flightsamp.learning.weights import TorchMissingError

    cmd = getattr(args, "command", None)
    if cmd not in COMMANDS:
        return None
    try:
        if cmd == "dataset":
            return _dataset(args)
        if cmd == "train":
            return _train(args)
        return _eval(args)
    except (ValueError, FileNotFoundError, OSError, TorchMissingError) as e:
        print(f"flightsamp {cmd}: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT


def _dataset(args) -> int:
    from flightsamp.learning.dataset import DatasetConfig, generate_dataset, local_client

    sizes = {k: v for k, v in (("train", args.train), ("val", args.val), ("test", args.test)) if v > 0}
    if not sizes:
        raise ValueError("nothing to generate: every split size is 0")
    if args.scheduler and (why := A.check_reachable(args.scheduler)):
        raise ValueError(why)
    cfg = DatasetConfig(system=args.system)
    client = None if args.serial else local_client(args.workers, args.scheduler)
    try:
        out = generate_dataset(args.out, sizes, cfg, args.seed, client, args.chunk_size)
    finally:
        if client is not None:
            cluster = client.cluster
            client.close()
            if cluster is not None:
                cluster.close()
    for split, (path, wall) in out.items():
        print(f"{split}: {sizes[split]} trajectories -> {path} ({wall:.2f} s)")
    return EXIT_OK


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


def _eval(args) -> int:
    from flightsamp.learning import TorchMissingError
    from flightsamp.learning.backend import LearnedTubeBackend
    from flightsamp.learning.dataset import DatasetConfig, TubeDataset, generate_split

    try:
        backend = LearnedTubeBackend.load(args.model)
    except (FileNotFoundError, TorchMissingError):
        raise
    except Exception as e:   # torch's unpickler: any error of a file that is no checkpoint of ours
        raise ValueError(f"{args.model}: not a tube model checkpoint ({type(e).__name__})") from None
    if args.data:
        p = Path(args.data)
        ds = TubeDataset.load(p / f"{args.split}.npz" if p.is_dir() else p)
    else:
        dc = backend.checkpoint.dataset_config
        cfg = DatasetConfig(**{**dc, "limits": tuple(map(tuple, dc["limits"]))})
        ds = generate_split(cfg, args.split, args.fresh, args.seed)
    m = backend.evaluate(ds)
    m.update({"model": str(backend.path), "n": len(ds), "split": args.split})
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(m, indent=2))
    print(f"{backend.path.name} on {len(ds)} {args.split} trajectories: MAE r_q {m['mae_rq_m']:.3g} m, u {m['mae_u']:.4g}, "
          f"r_u {m['mae_ru']:.4g}")
    return EXIT_OK
