"""``flightsamp eval-model [MODEL]``: metrics (eq. 5.2) of a tube model on a test set.

    flightsamp eval-model [MODEL.npz|MODEL.pt] [--data DIR | --fresh N --seed N] [--json OUT.json]
"""

from __future__ import annotations

import json
from pathlib import Path

from flightsamp.cli import args as A
from flightsamp.cli._learning_common import bad_input_is_one_line
from flightsamp.cli.exit_codes import EXIT_OK


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("eval-model", help="metrics (eq. 5.2) of a tube model on a test set")
    p.add_argument("model", nargs="?", type=A.input_file, default=None, help="model, .npz or .pt (default: the shipped model)")
    p.add_argument("--data", type=A.input_path, help="dataset directory or .npz (default: a fresh test set)")
    p.add_argument("--fresh", type=A.positive_int, default=100, help="size of the fresh test set")
    p.add_argument("--split", choices=("train", "val", "test"), default="test")
    p.add_argument("--seed", type=A.seed, default=12345)
    p.add_argument("--json", type=A.output_file, help="write the metrics as JSON")
    p.set_defaults(func=bad_input_is_one_line(_eval))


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
