"""``lgp-binpick demo``: what ``make demo`` runs.

For now: ``lgp-binpick info`` on ``panda_dual`` + ``centred`` (seed 0), printed as text. Later issues
replace it with the whole pipeline (perception, task and motion planning, execution in MuJoCo).
"""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    p = subparsers.add_parser("demo", help="the demo that `make demo` runs (for now: info on panda_dual + centred)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from lgp_binpick.commands.common import print_json
    from lgp_binpick.commands.info import format_text, info
    from lgp_binpick.problem import load_problem

    r = info(load_problem("centred", seed=0, cell="panda_dual"))
    if args.json:
        print_json(r)
    else:
        print(format_text(r))
    return 0
