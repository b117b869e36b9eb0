"""``lgp-binpick compare BASELINE OTHER``: two runs of one experiment, policy by policy, paired by bin.

Each argument is the folder of an earlier ``lgp-binpick experiment NAME ... --out DIR`` (its
``episodes.json`` and ``results.json``), e.g. the same experiment with ``--planner sampling`` and with
``--planner round``, or without and with a preset. Prints JSON (:func:`~lgp_binpick.experiments.stats.compare_runs`)::

    {"experiment": NAME, "baseline": DIR, "other": DIR,
     "policies": {key: {"bins", "episodes", "baseline": {...}, "other": {...}, "exec_rate_ratio",
                        "exec_rate_ratio_ci95", "round_rate_gain", "round_rate_gain_ci95", "same_fingerprints"}}}

``exec_rate_ratio`` is the other run's picks per minute of execution over the baseline's, ``round_rate_gain``
its picks per round over the baseline's minus one; each interval is a 95 % bootstrap over bins that draws the
same bins for both runs.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from lgp_binpick.errors import InvalidInputError


def _load(folder: Path) -> tuple[str, list[dict]]:
    """(experiment name, episode records) of the run in ``folder``."""
    try:
        eps = json.loads((folder / "episodes.json").read_text())
        name = json.loads((folder / "results.json").read_text())["meta"]["experiment"]
    except FileNotFoundError as exc:
        raise InvalidInputError(f"{folder}: no {Path(exc.filename).name} there (the folder of an earlier "
                                f"`lgp-binpick experiment NAME ... --out DIR`)") from exc
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise InvalidInputError(f"{folder}: malformed episodes.json or results.json ({exc!r})") from exc
    if not isinstance(eps, list):
        raise InvalidInputError(f"{folder}/episodes.json: a list of episode records expected, got {type(eps).__name__}")
    return name, eps


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("compare", help="two runs of one experiment, paired by bin (e.g. two planners)",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("baseline", type=Path, help="folder of the baseline run (its episodes.json, results.json)")
    p.add_argument("other", type=Path, help="folder of the run compared with it")
    p.add_argument("--out", type=Path, default=None, metavar="FILE", help="also write the JSON here")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from lgp_binpick.experiments.stats import compare_runs

    name_a, eps_a = _load(args.baseline)
    name_b, eps_b = _load(args.other)
    if name_a != name_b:
        raise InvalidInputError(f"{args.baseline} holds experiment {name_a!r} and {args.other} {name_b!r}: "
                                "compare runs of one experiment")
    out = {"experiment": name_a, "baseline": str(args.baseline), "other": str(args.other),
           "policies": compare_runs(eps_a, eps_b)}
    text = json.dumps(out, indent=1)
    if args.out is not None:
        args.out.write_text(text + "\n")
    sys.stdout.write(text + "\n")
    return 0
