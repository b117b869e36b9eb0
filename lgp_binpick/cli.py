"""The ``lgp-binpick`` command line.

Each command lives in its own module under :mod:`lgp_binpick.commands` and exposes
``register(subparsers)``, which adds its parser and sets ``func`` (a callable taking the parsed
arguments and returning an exit code). Benchmarks are sub-commands of ``bench`` and live in
``lgp_binpick.commands.bench_<name>``. Modules are imported lazily so that ``--help`` stays fast and a
command's heavy dependencies are loaded only when it runs.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import logging
import sys

from lgp_binpick.errors import LgpError

#: command name -> module under lgp_binpick.commands
COMMANDS: dict[str, str] = {
    "info": "info",
    "import-objects": "import_objects",
    "render": "render",
    "dataset": "dataset",
    "train-grasp": "train_grasp",
    "eval-grasp": "eval_grasp",
    "clear": "clear",
    "experiment": "experiment",
    "view": "view",
    "demo": "demo",
    "report": "report",
    "compare": "compare",
}

#: benchmark name -> module under lgp_binpick.commands
BENCHES: dict[str, str] = {
    "collision": "bench_collision",
    "planners": "bench_planners",
    "motion": "bench_motion",
    "sim": "bench_sim",
    "cycle": "bench_cycle",
    "throughput": "bench_throughput",
    "goals": "bench_goals",
    "bound": "bench_bound",
}


def _available(table: dict[str, str]) -> dict[str, str]:
    """The entries whose module exists (so that the CLI works while the library grows)."""
    out = {}
    for name, mod in table.items():
        if importlib.util.find_spec(f"lgp_binpick.commands.{mod}") is not None:
            out[name] = mod
    return out


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="lgp-binpick", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="log at INFO level to stderr")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    # Only import the module of the command that is asked for (all of them for --help).
    wanted = None
    if argv:
        wanted = next((a for a in argv if not a.startswith("-")), None)
    for name, mod in _available(COMMANDS).items():
        if wanted in (None, name) or wanted not in COMMANDS and wanted != "bench":
            importlib.import_module(f"lgp_binpick.commands.{mod}").register(sub)
        else:
            sub.add_parser(name)
    bench = sub.add_parser("bench", help="benchmarks that print JSON")
    bsub = bench.add_subparsers(dest="bench", metavar="BENCH")
    bsub.required = True
    for _name, mod in _available(BENCHES).items():
        if wanted in (None, "bench"):
            importlib.import_module(f"lgp_binpick.commands.{mod}").register(bsub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if args.verbose:
        logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args) or 0)
    except LgpError as exc:
        print(f"lgp-binpick: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into `head` and the like
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
