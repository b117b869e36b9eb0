"""``lgp-binpick eval-grasp``: grasp accuracy, executed success and inference time on held-out bins."""

from __future__ import annotations

import argparse
import json
import os

from lgp_binpick.commands.common import add_torch_arguments


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "eval-grasp", help="evaluate a grasp detector on held-out synthetic bins (JSON)"
    )
    p.add_argument("--bins", type=int, default=50, help="number of held-out bins")
    p.add_argument("--seed", type=int, default=900000, help="seed of the first bin (training used 1000-6999)")
    p.add_argument("--cell", default="panda_dual")
    p.add_argument("--detector", choices=("grconvnet", "grconvnet-cornell"), default="grconvnet")
    p.add_argument("--checkpoint", default=None, help="our checkpoint (default: the shipped one)")
    p.add_argument(
        "--weights", default=None, help="the authors' safetensors file (for --detector grconvnet-cornell)"
    )
    p.add_argument("--no-exec", action="store_true", help="skip executing grasps in MuJoCo")
    p.add_argument(
        "--prefer-top",
        type=float,
        default=0.0,
        help="rank grasps within this quality margin of the best by height (0: by quality only)",
    )
    p.add_argument(
        "--gripper-check",
        choices=("on", "off"),
        default="on",
        help="collision-aware ranking (default on): grasps whose open hand, coming down, would stop on the "
        "seen surface (a neighbour under a pad, the hand on a bin wall) go after the free ones",
    )
    p.add_argument(
        "--objects",
        default=None,
        help="folder of real mesh objects (e.g. ../shared/assets/ycb) instead of the stand-ins",
    )
    p.add_argument(
        "--source",
        choices=("sim", "raycast"),
        default="sim",
        help="bins settled and seen in the full MuJoCo cell (lgp_binpick.sim), or in the dataset's bin-only scene",
    )
    p.add_argument(
        "--no-hand-check",
        action="store_true",
        help="labels and oracle by the single-pixel finger test only (as before the hand check), "
        "not only grasps the Franka hand reaches",
    )
    add_torch_arguments(p)
    p.add_argument("--json", action="store_true", help="print only the JSON result")
    p.add_argument("--per-bin", action="store_true", help="include per-bin results in the JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from lgp_binpick.cell import load_cell
    from lgp_binpick.errors import InvalidInputError

    if args.detector == "grconvnet-cornell":
        if not args.weights:
            raise InvalidInputError(
                "--detector grconvnet-cornell needs --weights PATH (the authors' safetensors file)"
            )
        # MuJoCo's OpenGL rendering gives the RGB image where a headless EGL context exists
        os.environ.setdefault("MUJOCO_GL", "egl")
    from lgp_binpick.perception.detector import GraspDetector
    from lgp_binpick.perception.evaluate import EvalConfig, evaluate

    cell = load_cell(args.cell)
    gripper = None
    if args.gripper_check == "on":
        from lgp_binpick.perception.postprocess import GripperShape

        gripper = GripperShape(max_opening=cell.gripper.max_opening)
    if args.detector == "grconvnet":
        det = GraspDetector.from_checkpoint(
            cell, args.checkpoint, prefer_top=args.prefer_top, gripper=gripper, threads=args.threads, dtype=args.dtype
        )
    else:
        det = GraspDetector.cornell(cell, args.weights, prefer_top=args.prefer_top, gripper=gripper,
                                    threads=args.threads, dtype=args.dtype)
    from lgp_binpick.perception.dataset import settle_and_raycast

    kw = {}
    if args.source == "sim":
        from lgp_binpick.commands.grasp_sim import execute_top_grasp, render_bin_sim
        from lgp_binpick.workcell import Workcell

        wc = Workcell.load(args.cell)
        kw = {
            "render": render_bin_sim,
            "execute": lambda problem, grasp: execute_top_grasp(problem, grasp, wc),
        }
    else:
        kw = {"render": settle_and_raycast}
    res = evaluate(
        det,
        EvalConfig(
            bins=args.bins,
            seed=args.seed,
            cell=args.cell,
            execute=not args.no_exec,
            objects_dir=args.objects,
            hand_check=not args.no_hand_check,
        ),
        progress=not args.json,
        **kw,
    )
    out = res.to_json()
    out["source"] = args.source
    out["dtype"] = det.dtype
    out["threads"] = det.threads
    out["prefer_top"] = det.prefer_top
    out["gripper_check"] = args.gripper_check
    out["objects"] = args.objects or "stand-ins"
    out["labels"] = "finger-pixel" if args.no_hand_check else "hand-check"
    if args.per_bin:
        out["per_bin"] = list(res.per_bin)
    print(json.dumps(out, indent=None if args.json else 2))
    return 0
