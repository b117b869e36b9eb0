"""``lgp-binpick report``: the results table, generated from committed result files.

Every ``DIR/*/results.json`` written by ``lgp-binpick experiment NAME ... --out DIR/NAME`` becomes rows of
one table (ours beside the paper's, the run's size beside each), written to ``docs/results.md`` with the
deviations from the paper explained, and, with ``--readme``, into the README between the markers
``<!-- results:begin -->`` and ``<!-- results:end -->``. The table is regenerated from whatever files are
there: rerun the experiments at full size (``--bins 10 --trials 10``) into the same folders and run::

    lgp-binpick report --write docs/results.md --readme README.md
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from lgp_binpick.experiments.report import (
    BEGIN,
    COMMAND,
    END,
    RESULTS_DIR,
    load_results,
    page,
    readme_block,
    replace_block,
    results_table,
)

__all__ = ["BEGIN", "COMMAND", "END", "RESULTS_DIR", "load_results", "page", "readme_block", "register",
           "replace_block", "results_table", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="the results table from committed result files (docs/results.md, README)",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("--results", type=Path, default=RESULTS_DIR, help="folder of DIR/NAME/results.json (default: %(default)s)")
    p.add_argument("--write", type=Path, default=None, metavar="FILE", help="write the results page here (else print it)")
    p.add_argument("--readme", type=Path, default=None, metavar="FILE", help="also replace the README's results block")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    results = load_results(args.results)
    text = page(results, args.results)
    if args.write is None:
        sys.stdout.write(text)
    else:
        args.write.write_text(text)
    if args.readme is not None:
        args.readme.write_text(replace_block(args.readme.read_text(), readme_block(results)))
    return 0
