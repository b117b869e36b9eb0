"""``lgp-binpick demo``: clear a bin on ``panda_dual`` + ``centred`` with the default policy in MuJoCo.

Shows a live progress bar on stderr and writes under ``--out`` (default ``out/demo``): ``record.json``
(the ``clear --json`` record), ``scene.png`` (the settled bin before the first round), ``after.png`` (the
cell after the last round) and ``rounds.gif`` (a short video of the first rounds).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from lgp_binpick.commands.common import add_torch_arguments
from lgp_binpick.loop.config import DEFAULT_POLICY


def register(subparsers) -> None:
    p = subparsers.add_parser("demo", help="clear one bin in MuJoCo and write a record, a picture and a video",
                              description=__doc__)
    p.add_argument("--cell", default="panda_dual")
    p.add_argument("--problem", default="centred")
    p.add_argument("--policy", default=DEFAULT_POLICY)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--grasps", choices=("detector", "oracle"), default="detector",
                   help="grasp proposals: the shipped GR-ConvNet on the depth image, or the oracle (default: %(default)s)")
    p.add_argument("--n-objects", type=int, default=None, help="objects in the bin (default: the problem's own)")
    p.add_argument("--video-rounds", type=int, default=2, help="rounds recorded in the video (default: %(default)s)")
    p.add_argument("--out", type=Path, default=Path("out/demo"))
    add_torch_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import importlib.util

    from tqdm import tqdm

    from lgp_binpick.errors import InvalidInputError, UnknownNameError
    from lgp_binpick.loop.config import ExecutionConfig, PerceptionConfig, PipelineConfig, TaskConfig
    from lgp_binpick.loop.pipeline import Pipeline
    from lgp_binpick.problem import check_seed
    from lgp_binpick.problem_sizes import load_sized_problem
    from lgp_binpick.task import make_policy

    if importlib.util.find_spec("lgp_binpick.sim") is None:
        raise UnknownNameError("executor", "mujoco (lgp_binpick.sim is not installed)", ["kinematic"])
    from lgp_binpick.loop.world import MujocoWorld
    from lgp_binpick.sim.render import default_view, render_scene, write_png

    make_policy(args.policy)
    check_seed(args.seed, "--seed")
    config = PipelineConfig(perception=PerceptionConfig(grasps=args.grasps, threads=args.threads, dtype=args.dtype),
                            task=TaskConfig(policy=args.policy), execution=ExecutionConfig("mujoco"))
    out: Path = args.out
    if out.exists() and not out.is_dir():
        raise InvalidInputError(f"--out {out} is a file, not a folder: name a folder (it is made if missing)")
    out.mkdir(parents=True, exist_ok=True)
    problem = load_sized_problem(args.problem, args.seed, args.cell, None, args.n_objects)
    print(f"demo: {problem.name} on {problem.cell.name}, {len(problem.objects)} objects, policy {args.policy}; settling the bin...",
          file=sys.stderr)
    world = MujocoWorld(problem, args.seed, frames=True, frame_every=0.25, frame_rounds=args.video_rounds)
    scene = world.executor.scene
    view = default_view(scene, 480, 360)
    write_png(out / "scene.png", render_scene(scene, view))
    pipe = Pipeline(world.problem, config, seed=args.seed * 1000, world=world)
    pipe.executor_name = pipe.record.executor = "mujoco"
    bar = tqdm(total=len(problem.objects), desc="objects picked", unit="obj", file=sys.stderr)

    def progress(r):
        bar.update(len(r.picked))
        bar.set_postfix(round=r.index, arms=len(r.arms), ok=sum(r.success), cycle_ms=round(r.cycle_ms))

    rec = pipe.run(progress)
    bar.close()
    write_png(out / "after.png", render_scene(scene, view))
    d = rec.to_dict()
    (out / "record.json").write_text(json.dumps(d, indent=1))
    files = ["record.json", "scene.png", "after.png"]
    frames = [f for _, f in world.recorded]
    if frames:
        import imageio.v3 as iio

        iio.imwrite(out / "rounds.gif", frames, duration=100, loop=0)
        files.append("rounds.gif")
    print(rec.summary())
    print("wrote " + ", ".join(str(out / f) for f in files))
    return 0
