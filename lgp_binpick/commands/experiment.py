"""``lgp-binpick experiment NAME``: the paper's experiments, episodes in parallel worker processes or on Ray.

Experiments (IMAPIP, Sec. V):

* ``centred``: split space, kinematic feasibility and sequential on centred bins (Fig. 2 left: mean
  successful picks over grasp rounds with 95 % confidence bands).
* ``excentred``: split space and kinematic feasibility on excentred bins (Fig. 2 centre-left).
* ``policies``: grasp rounds to clear the bins for every geometry-aware variant, ours included.
* ``four-arm``: one round on the four-arm problem: success rate and task / motion cycle times (Table I).
* ``robot-usage``: share of rounds with one and with two robots, split space and kinematic feasibility,
  centred and excentred (Table II).

Bins are problem seeds ``0 .. B-1``; trials vary the policy's random choices on one bin. Each writes
``DIR/results.json``, ``DIR/episodes.json``, ``DIR/fingerprints.txt`` (one line per episode, for ``diff``), PNG plots
and ``DIR/table.md`` (our numbers next to the paper's).
``--policies P1,P2`` runs other policies on an experiment's problem (your own, registered ones included);
the picking rate's gain over ``sequential`` comes with a 95 % bootstrap interval over bins, paired with the
sequential run of the same bins; ``--from-episodes DIR`` writes the outputs again from an earlier run.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from lgp_binpick.commands.common import (
    add_preset_arguments,
    add_torch_arguments,
    presets_epilog,
    print_presets,
)
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.experiments.presets import load_preset, parse_overrides
from lgp_binpick.experiments.registry import EXPERIMENTS, get_experiment
from lgp_binpick.experiments.runner import JOURNAL, OUTPUTS, ExperimentInterrupted, experiment, resummarise
from lgp_binpick.loop.config import EXECUTORS, GRASP_SOURCES, PLANNERS


def register(subparsers) -> None:
    p = subparsers.add_parser("experiment", help="run one of the paper's experiments", description=__doc__,
                              epilog=presets_epilog(), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("name", nargs="?", help="one of: " + "; ".join(f"{e.name} ({e.summary})" for e in EXPERIMENTS.values()))
    p.add_argument("--bins", type=int, default=10, help="bins (problem seeds 0..B-1) (default: %(default)s)")
    p.add_argument("--trials", type=int, default=10, help="trials per bin (default: %(default)s)")
    p.add_argument("--out", type=Path, default=None, help="output folder (required to run)")
    p.add_argument("--cell", default=None, help="cell (default: each problem's own)")
    p.add_argument("--objects", default=None, metavar="DIR", help="folder of real object meshes (default: stand-ins)")
    p.add_argument("--n-objects", type=int, default=None, help="objects per bin (default: the problem's own)")
    p.add_argument("--grasps", choices=GRASP_SOURCES, default=None,
                   help="grasp source (default: a preset's, else oracle: perception.grasps)")
    p.add_argument("--planner", choices=PLANNERS, default=None, help="motion planner (default: a preset's, else round; sampling is the baseline)")
    p.add_argument("--executor", choices=EXECUTORS, default=None,
                   help="execution (default: a preset's, else auto: MuJoCo when available)")
    p.add_argument("--max-rounds", type=int, default=None,
                   help="round limit per bin (default: the arm's, 1 for four-arm; else a preset's, else 40)")
    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1), help="worker processes (default: %(default)s)")
    p.add_argument("--ray", default=None, metavar="auto|local|ADDRESS", help="run the episodes on Ray instead (extra lgp-binpick[ray])")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--resume", action="store_true",
                   help=f"take the episodes that --out's {JOURNAL} already holds (an interrupted run of the same "
                        "code) and run the rest (wall_s then counts the rest only); without it a run starts afresh")
    p.add_argument("--force", action="store_true",
                   help=f"a fresh run into an --out that holds an earlier run's outputs ({', '.join(OUTPUTS)}) "
                        "removes them first (without it the run is refused)")
    p.add_argument("--tilt-grasps", action="store_true",
                   help="every arm: detector grasps on tilted flat surfaces approach along the surface normal")
    add_torch_arguments(p)
    add_preset_arguments(p)
    p.add_argument("--policies", type=lambda v: [x for x in v.split(",") if x], default=None, metavar="P1,P2,...",
                   help="run these policies on the experiment's problem instead of its own arms (centred, excentred, "
                        "policies, four-arm; include sequential for the 'vs sequential' column)")
    p.add_argument("--from-episodes", type=Path, default=None, metavar="DIR",
                   help="re-summarise the episodes.json of an earlier run in DIR into --out, without running")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.list_presets:
        print_presets()
        return 0
    if args.name is None or args.out is None:
        raise InvalidInputError("experiment: give NAME (" + ", ".join(EXPERIMENTS) + ") and --out DIR "
                                "(or --list-presets)")
    get_experiment(args.name)
    args.set = parse_overrides(args.set_items)
    for name in args.presets or ():
        load_preset(name)  # an unknown preset fails before any episode, listing the valid ones
    if args.from_episodes is not None:
        res = resummarise(args.name, args.from_episodes, args.out)
        print((args.out / "table.md").read_text())
        print(json.dumps({"out": str(args.out), "from": str(args.from_episodes)}))
        return 0
    try:
        res = experiment(args.name, args.bins, args.trials, args.out, args, args.workers, args.ray, not args.no_progress)
    except ExperimentInterrupted as exc:
        print(f"lgp-binpick: {exc}", file=sys.stderr)
        return 130  # the shell's code for a run ended by SIGINT
    print((args.out / "table.md").read_text())
    print(json.dumps({"out": str(args.out), "wall_s": res["meta"]["wall_s"]}))
    return 0
