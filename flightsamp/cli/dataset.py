"""``flightsamp dataset OUT_DIR``: a learned-tube dataset (§5.2.3), generated on Dask or in this process.

    flightsamp dataset OUT_DIR [--system quadrotor|diff_drive] [--train N --val N --test N] [--seed N]
                       [--workers N | --scheduler ADDRESS | --serial]
"""

from __future__ import annotations

from flightsamp.cli import args as A
from flightsamp.cli._learning_common import bad_input_is_one_line
from flightsamp.cli.exit_codes import EXIT_OK


def add_parser(subparsers) -> None:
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
    p.set_defaults(func=bad_input_is_one_line(_dataset))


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
