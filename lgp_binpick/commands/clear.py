"""``lgp-binpick clear``: clear one bin with the IMAPIP loop and print its record."""

from __future__ import annotations

import argparse
import json
import sys

from lgp_binpick.commands.common import add_torch_arguments
from lgp_binpick.loop.config import DEFAULT_POLICY, EXECUTORS, GRASP_SOURCES, PLANNERS, PipelineConfig
from lgp_binpick.seeds import episode_seed


def add_episode_arguments(p: argparse.ArgumentParser, cell: str | None = None, problem: str = "centred") -> None:
    """Options shared by ``clear``, ``experiment`` and ``demo``."""
    p.add_argument("--cell", default=cell, help="cell name or cell file (default: the problem's own)")
    p.add_argument("--problem", default=problem, help="problem name or Python file (default: %(default)s)")
    p.add_argument("--objects", default=None, metavar="DIR", help="folder of real object meshes (default: stand-ins)")
    p.add_argument("--n-objects", type=int, default=None, help="objects in the bin (default: the problem's own)")
    p.add_argument("--grasps", choices=GRASP_SOURCES, default="detector",
                   help="grasp proposals: the shipped GR-ConvNet on the depth image, or the oracle (true poses) (default: %(default)s)")
    p.add_argument("--planner", choices=PLANNERS, default="sampling", help="motion planner (default: %(default)s)")
    p.add_argument("--executor", choices=EXECUTORS, default="auto", help="execution (default: %(default)s: MuJoCo when available)")
    p.add_argument("--max-rounds", type=int, default=40, help="round limit (default: %(default)s)")
    p.add_argument("--tilt-grasps", action="store_true",
                   help="detector grasps on tilted flat surfaces approach along the surface normal (default: top-down)")
    add_torch_arguments(p)


def load_episode_problem(args: argparse.Namespace, seed: int):
    from lgp_binpick.problem_sizes import load_sized_problem

    return load_sized_problem(args.problem, seed, args.cell, args.objects, args.n_objects)


def config_from_args(args: argparse.Namespace, policy: str) -> PipelineConfig:
    """The episode's settings; ``policy`` may name variants as the experiments do (``quality/stagger/look``,
    :data:`~lgp_binpick.commands.experiment.VARIANTS`)."""
    from lgp_binpick.commands.experiment import variant_fields

    base, action_space, pipeline = variant_fields(policy)
    fields = dict(pipeline)
    fields["perception.tilt_grasps"] = bool(getattr(args, "tilt_grasps", False) or fields.get("perception.tilt_grasps", False))
    return PipelineConfig(max_rounds=args.max_rounds).with_overrides({
        "task.policy": base, "perception.grasps": args.grasps, "motion.planner": args.planner,
        "execution.executor": args.executor, "perception.threads": getattr(args, "threads", 1),
        "perception.dtype": getattr(args, "dtype", "fp32"),
        **{f"task.action_space.{k}": v for k, v in action_space}, **fields})


def register(subparsers) -> None:
    p = subparsers.add_parser("clear", help="clear one bin with the IMAPIP loop and print its record",
                              description=__doc__)
    add_episode_arguments(p)
    p.add_argument("--policy", default=DEFAULT_POLICY,
                   help="task policy, optionally with variants as in `experiment` (quality/stagger/look) (default: %(default)s)")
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

    config = config_from_args(args, args.policy)  # fail early on an unknown variant or a bad setting ...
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
    d["variants"] = args.policy.split("/")[1:]
    d["threads"], d["dtype"] = config.perception.threads, config.perception.dtype  # the detector's torch settings
    if args.json:
        print(json.dumps(d, indent=1))
    else:
        print(f"{d['problem']} on {d['cell']}, policy {d['policy']}, seed {args.seed}: {rec.summary()}")
    return 0
