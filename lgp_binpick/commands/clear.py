"""``lgp-binpick clear``: clear one bin with the IMAPIP loop and print its record."""

from __future__ import annotations

import argparse
import json
import sys

from lgp_binpick.commands.common import (
    add_preset_arguments,
    add_torch_arguments,
    presets_epilog,
    print_presets,
)
from lgp_binpick.loop.config import DEFAULT_POLICY, EXECUTORS, GRASP_SOURCES, PLANNERS, PipelineConfig
from lgp_binpick.seeds import episode_seed


def add_episode_arguments(p: argparse.ArgumentParser, cell: str | None = None, problem: str = "centred") -> None:
    """The episode options of ``clear``: the problem, and the loop's stage options, each set only where given
    (over the presets, under ``--set``)."""
    p.add_argument("--cell", default=cell, help="cell name or cell file (default: the problem's own)")
    p.add_argument("--problem", default=problem, help="problem name, problem file (.toml) or Python file (default: %(default)s)")
    p.add_argument("--objects", default=None, metavar="DIR", help="folder of real object meshes (default: stand-ins)")
    p.add_argument("--n-objects", type=int, default=None, help="objects in the bin (default: the problem's own)")
    p.add_argument("--grasps", choices=GRASP_SOURCES, default=None,
                   help="grasp proposals: the shipped GR-ConvNet on the depth image, or the oracle (true poses) "
                        "(default: a preset's, else detector)")
    p.add_argument("--planner", choices=PLANNERS, default=None, help="motion planner (default: a preset's, else round; sampling is the baseline)")
    p.add_argument("--executor", choices=EXECUTORS, default=None,
                   help="execution (default: a preset's, else auto: MuJoCo when available)")
    p.add_argument("--max-rounds", type=int, default=None, help="round limit (default: a preset's, else 40)")
    p.add_argument("--tilt-grasps", action="store_true",
                   help="detector grasps on tilted flat surfaces approach along the surface normal (default: top-down)")
    add_torch_arguments(p)
    add_preset_arguments(p)


def load_episode_problem(args: argparse.Namespace, seed: int):
    from lgp_binpick.problem_catalog import load_sized_problem

    return load_sized_problem(args.problem, seed, args.cell, args.objects, args.n_objects)




def config_from_args(args: argparse.Namespace, policy: str) -> PipelineConfig:
    """The episode's settings, in layers (each wins over the ones before): the library's defaults, the
    presets of ``--preset`` in order, ``policy`` with the presets named after it (``quality/stagger/look``:
    policy ``quality``, then presets ``stagger`` and ``look``), the options given (``--grasps``,
    ``--planner``, ``--executor``, ``--max-rounds``, ``--tilt-grasps``, ``--threads``/``--dtype`` where
    not 1/fp32), then the ``--set PATH=VALUE`` overrides.

    Raises:
        UnknownNameError: an unknown preset.
        InvalidInputError: an unknown config path or a bad value.
    """
    from lgp_binpick.experiments.presets import (
        option_overrides,
        parse_overrides,
        resolve_config,
        split_policy,
    )

    base, named = split_policy(policy)
    cfg = resolve_config(getattr(args, "presets", None) or ())
    cfg = resolve_config(named, {"task.policy": base}, base=cfg)
    options = option_overrides(args)
    return cfg.with_overrides(options).with_overrides(parse_overrides(getattr(args, "set_items", None) or ()))


def register(subparsers) -> None:
    p = subparsers.add_parser("clear", help="clear one bin with the IMAPIP loop and print its record",
                              description=__doc__, epilog=presets_epilog(), formatter_class=argparse.RawDescriptionHelpFormatter)
    add_episode_arguments(p)
    p.add_argument("--policy", default=DEFAULT_POLICY,
                   help="task policy, optionally with presets after it as in `experiment` (quality/stagger/look: "
                        "policy quality, presets stagger and look) (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="bin seed; also seeds the policy (default: %(default)s)")
    p.add_argument("--trial", type=int, default=0, help="trial index: varies the policy's random choices on one bin")
    p.add_argument("--json", action="store_true", help="print the record as JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument("--save-motion", default=None, metavar="FILE",
                   help="write the planned motion of every executed round as one motion file (.npz) for `lgp-binpick view`")
    p.set_defaults(func=run)


def save_episode_motion(path, pipe, args: argparse.Namespace):
    """The executed rounds' plans of ``pipe`` joined into one all-arm trajectory, saved as a motion file."""
    from lgp_binpick.errors import InvalidInputError
    from lgp_binpick.motion_file import MotionRecord, episode_trajectory, save_motion

    if not pipe.plans:
        raise InvalidInputError(f"--save-motion {path}: no round was executed, so there is no motion to save")
    traj = episode_trajectory(pipe.workcell, pipe.plans)
    rec = MotionRecord.from_trajectories(pipe.workcell, {"planned": traj}, problem=pipe.problem.name, seed=args.seed,
                                         source="clear", info={"policy": args.policy, "trial": args.trial,
                                                               "rounds": len(pipe.plans)})
    return save_motion(path, rec)


def run(args: argparse.Namespace) -> int:
    from lgp_binpick.problem import check_seed
    from lgp_binpick.task import make_policy

    if args.list_presets:
        print_presets()
        return 0
    config = config_from_args(args, args.policy)  # fail early on an unknown preset or a bad setting ...
    make_policy(config.task.policy)  # ... or policy name, listing the valid ones
    check_seed(args.seed, "--seed")
    check_seed(args.trial, "--trial")
    problem = load_episode_problem(args, args.seed)
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=len(problem.objects), desc=f"{problem.name}/{args.policy}", unit="obj", file=sys.stderr, leave=False)

    def progress(r):
        if bar is not None:
            bar.update(len(r.picked))
            bar.set_postfix(round=r.index, arms=len(r.arms), status=r.status)

    from lgp_binpick.loop.pipeline import Pipeline

    pipe = Pipeline(problem, config, episode_seed(args.seed, args.trial))
    rec = pipe.run(progress)
    if args.save_motion:
        save_episode_motion(args.save_motion, pipe, args)
    if bar is not None:
        bar.close()
    d = rec.to_dict()
    d["seed"] = args.seed
    d["trial"] = args.trial
    d["presets"] = [*(args.presets or ()), *args.policy.split("/")[1:]]
    d["config"] = config.to_dict()  # what produced the record
    d["threads"], d["dtype"] = config.perception.threads, config.perception.dtype  # the detector's torch settings
    if args.json:
        print(json.dumps(d, indent=1))
    else:
        print(f"{d['problem']} on {d['cell']}, policy {d['policy']}, seed {args.seed}: {rec.summary()}")
    return 0
