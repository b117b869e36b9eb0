"""``lgp-binpick render``: a picture of a problem's settled scene in MuJoCo (PNG)."""

from __future__ import annotations

import argparse
import json


def register(sub) -> None:
    from lgp_binpick.commands.common import add_cell_argument, add_problem_arguments

    p = sub.add_parser("render", help="write a PNG of the settled MuJoCo scene of a problem")
    add_cell_argument(p, default=None)
    add_problem_arguments(p)
    p.add_argument("--out", required=True, help="output PNG file")
    p.add_argument(
        "--method", choices=("auto", "gl", "raycast"), default="auto", help="OpenGL or GL-free ray casting"
    )
    p.add_argument(
        "--view",
        choices=("scene", "camera"),
        default="scene",
        help="three-quarter view, or the overhead camera's",
    )
    p.add_argument("--width", type=int, default=480, help="image width [px] (scene view)")
    p.add_argument("--height", type=int, default=360, help="image height [px] (scene view)")
    p.add_argument("--no-settle", action="store_true", help="show the placed poses without settling them")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from lgp_binpick.commands.common import load_problem_from_args
    from lgp_binpick.sim.camera import depth_image
    from lgp_binpick.sim.render import default_view, render_scene, write_png
    from lgp_binpick.sim.scene import scene_from_problem
    from lgp_binpick.sim.settle import settle

    problem = load_problem_from_args(args)
    info = {
        "cell": problem.cell.name,
        "problem": problem.name,
        "seed": problem.seed,
        "objects": len(problem.objects),
    }
    if not args.no_settle:
        r = settle(problem)
        problem = r.problem
        info.update(settled=r.status.value, settle_sim_time_s=round(r.sim_time, 3))
    scene = scene_from_problem(problem)
    if args.view == "camera":
        img = depth_image(scene, "auto" if args.method == "auto" else args.method, rgb=True).rgb
    else:
        img = render_scene(scene, default_view(scene, args.width, args.height), args.method)
    path = write_png(args.out, img)
    info["out"] = str(path)
    print(json.dumps(info))
    return 0
