"""``lgp-binpick dataset``: generate synthetic labelled bins for GR-ConvNet training."""

from __future__ import annotations

import argparse
import json


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "dataset", help="generate synthetic settled bins with depth images and grasp labels"
    )
    p.add_argument("--out", required=True, help="output folder (shards + manifest.json)")
    p.add_argument("--bins", type=int, required=True, help="number of bins (one image each)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first bin (bin i uses seed + i)")
    p.add_argument("--cell", default="panda_dual", help="cell name or file")
    p.add_argument("--size", type=int, default=96, help="network input side S [px]")
    p.add_argument("--min-objects", type=int, default=3)
    p.add_argument("--max-objects", type=int, default=12)
    p.add_argument("--shard-size", type=int, default=200)
    p.add_argument(
        "--no-hand-check",
        action="store_true",
        help="label grasps by the single-pixel finger test only (the first shipped checkpoint's labels), "
        "without the Franka-hand collision test on the depth image",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from lgp_binpick.errors import InvalidInputError
    from lgp_binpick.perception.dataset import DatasetConfig, write_dataset

    if args.bins < 1:
        raise InvalidInputError(f"--bins must be >= 1, got {args.bins}")
    cfg = DatasetConfig(
        cell=args.cell,
        input_size=args.size,
        min_objects=args.min_objects,
        max_objects=args.max_objects,
        shard_size=args.shard_size,
        hand_check=not args.no_hand_check,
    )
    manifest = write_dataset(args.out, args.bins, args.seed, cfg)
    print(
        json.dumps(
            {k: manifest[k] for k in ("bins", "seed", "rects", "bins_without_grasps")} | {"out": args.out}
        )
    )
    return 0
