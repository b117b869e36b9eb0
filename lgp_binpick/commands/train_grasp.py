"""``lgp-binpick train-grasp``: train GR-ConvNet on a generated dataset and write a checkpoint."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

from lgp_binpick.perception import DTYPES


def register(subparsers) -> None:
    p = subparsers.add_parser("train-grasp", help="train the depth-only GR-ConvNet grasp detector")
    p.add_argument("--data", required=True, help="dataset folder from `lgp-binpick dataset`")
    p.add_argument(
        "--val", default=None, help="separate validation dataset folder (default: hold out 10%% of --data)"
    )
    p.add_argument(
        "--out", required=True, help="checkpoint file to write (.safetensors); a .json record goes next to it"
    )
    p.add_argument(
        "--init",
        default=None,
        metavar="CKPT",
        help="start from this checkpoint (continued training; fresh optimiser and schedule) "
        "instead of random weights from --seed",
    )
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument(
        "--pos-weight",
        type=float,
        default=5.0,
        help="extra loss weight of labelled pixels (0: the authors' loss)",
    )
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--channels", type=int, default=16, help="network width C")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--threads", type=int, default=1, help="torch threads (1 is fastest on a loaded 2-core machine)"
    )
    p.add_argument("--dtype", choices=DTYPES, default="fp32",
                   help="number format: fp32, or bf16 autocast (faster on CPUs with native bf16) (default: %(default)s)")
    p.add_argument("--max-batches", type=int, default=0, help="batches per epoch (0: all)")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from lgp_binpick.perception.train import TrainConfig, train

    cfg = TrainConfig(
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        channels=args.channels,
        seed=args.seed,
        dtype=args.dtype,
        threads=args.threads,
        max_batches=args.max_batches,
        pos_weight=args.pos_weight,
    )
    command = "lgp-binpick " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    res = train(
        args.data,
        args.out,
        cfg,
        val_data=args.val,
        progress=not args.no_progress,
        extra={"command": command, "train_seed": args.seed, "init": args.init},
        init=args.init,
    )
    manifest = json.loads((Path(args.data) / "manifest.json").read_text())
    record = {
        "command": command,
        "data": {
            "folder": args.data,
            "bins": manifest["bins"],
            "seed": manifest["seed"],
            "config": manifest["config"],
        },
        "val": args.val,
        "init": args.init,
        **res.record(),
    }
    if args.val:
        vm = json.loads((Path(args.val) / "manifest.json").read_text())
        record["val_data"] = {"bins": vm["bins"], "seed": vm["seed"]}
    out = Path(args.out)
    out.with_suffix(".json").write_text(json.dumps(record, indent=2))
    print(
        json.dumps(
            {
                "checkpoint": str(res.checkpoint),
                "best_val_accuracy": res.best_val_accuracy,
                "seconds": round(res.seconds, 1),
                "dtype": res.dtype,
            }
        )
    )
    return 0
