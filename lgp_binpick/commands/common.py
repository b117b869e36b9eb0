"""Options shared by the commands: a cell (name or path), a problem (name or ``.py`` path), ``--objects DIR``.

Every command that takes a cell accepts a shipped cell name (``panda_dual``) or the path of any cell file;
every command that takes a problem accepts a registered problem name (``centred``), the path of a problem
file (``.toml``, :mod:`lgp_binpick.problem_file`) or the path of a Python file defining one, with ``--seed`` and ``--objects DIR`` (a mesh object folder; stand-ins by default).
"""

from __future__ import annotations

import argparse
import json
import sys

from lgp_binpick.cell import cell_names
from lgp_binpick.perception import DTYPES


def add_cell_argument(p: argparse.ArgumentParser, default: str | None = "panda_dual", required: bool = False) -> None:
    """``--cell C``: a shipped cell name or a path to a cell file (TOML)."""
    p.add_argument(
        "--cell",
        default=None if required else default,
        required=required,
        help=f"cell name ({', '.join(cell_names())}) or path to a cell file"
        + ("" if required or default is None else f" (default: {default}; with a problem: the problem's own cell)"),
    )


def add_problem_arguments(p: argparse.ArgumentParser, default: str | None = "centred") -> None:
    """``--problem P``, ``--seed S``, ``--objects DIR``."""
    p.add_argument("--problem", default=default,
                   help="problem name, problem file (.toml) or .py file defining one (default: "
                        + (default or "centred if the cell has a bin, else the cell alone") + ")")
    p.add_argument("--seed", type=int, default=0, help="seed of the problem's random placement (default: 0)")
    p.add_argument(
        "--objects",
        default=None,
        metavar="DIR",
        help="folder of mesh objects (<name>/visual.obj, <name>/collision_XX.stl); primitive stand-ins by default",
    )


def add_torch_arguments(p: argparse.ArgumentParser) -> None:
    """``--threads N`` and ``--dtype D``: the grasp network's torch CPU threads and number format. Fixed by
    default (1 thread, fp32), so that neither the machine's cores nor its CPU's bf16 support decide the
    grasps; checked where the detector's settings are built (one-line errors naming the valid values)."""
    p.add_argument("--threads", type=int, default=1, metavar="N",
                   help="torch CPU threads of the grasp network (default: %(default)s)")
    p.add_argument("--dtype", default="fp32", metavar="{" + ",".join(DTYPES) + "}",
                   help="number format of the grasp network: fp32, or bf16 autocast (faster on CPUs with native "
                        "bf16, other grasps) (default: %(default)s)")


def load_problem_from_args(args: argparse.Namespace):
    """The :class:`~lgp_binpick.problem.Problem` named by ``--problem/--seed/--objects`` (and ``--cell`` if given)."""
    from lgp_binpick.problem_catalog import load_problem

    cell = getattr(args, "cell", None)
    return load_problem(args.problem, seed=args.seed, cell=cell, objects_dir=args.objects)


def print_json(obj) -> None:
    """Print one JSON document on stdout (the machine-readable output of every ``--json`` command)."""
    json.dump(obj, sys.stdout, indent=2)
    sys.stdout.write("\n")
    sys.stdout.flush()


def presets_epilog() -> str:
    """The presets with one line each, for a command's ``--help``."""
    from lgp_binpick.experiments.presets import summaries

    rows = summaries()
    width = max(map(len, rows))
    return "presets (--preset NAME; every value: --list-presets; docs/presets.md):\n" + "\n".join(
        f"  {name:<{width}}  {text}" for name, text in rows.items())


def add_preset_arguments(p: argparse.ArgumentParser) -> None:
    """``--preset NAME`` (repeatable, applied in order), ``--set PATH=VALUE`` (repeatable, wins over the
    presets) and ``--list-presets`` (print every preset's values and exit)."""
    p.add_argument("--preset", dest="presets", action="append", default=None, metavar="NAME",
                   help="apply a named configuration (repeatable, in order; a later one wins); listed below")
    p.add_argument("--set", dest="set_items", action="append", default=[], metavar="PATH=VALUE",
                   help="set one config field by its dotted path, over every preset (repeatable), e.g. "
                        "task.failed_radius=0 or motion.planner=round (on experiment, task.policy=P runs the one "
                        "arm P, as --policies P)")
    p.add_argument("--list-presets", action="store_true", help="print every preset's values and exit")


def print_presets() -> None:
    """Every preset's summary, values by dotted path and why (``--list-presets``)."""
    from lgp_binpick.experiments.presets import describe, preset_names

    print("\n\n".join(describe(n) for n in preset_names()))
