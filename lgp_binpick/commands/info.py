"""``lgp-binpick info``: the cell (arms, DOF, collision pairs) and which arms reach each object of a problem.

An arm *reaches* an object when it can grasp it as the loop's task level decides it: one of the object's
oracle grasps, raised off the table as the loop raises them, is a candidate of that arm in the loop's action
space (pre-grasp and grasp IK, each collision-free alone with the other arms at home, against the loop's
planning checker; :func:`lgp_binpick.graspable.graspable_arms`). The objects are judged at the problem's
poses, before settling.

JSON output (other tools read these keys)::

    {"cell": str, "arms": int, "dof": int, "collision_pairs": int,
     "objects": [{"name": str, "reachable_by": [int, ...], ...}, ...], ...}
"""

from __future__ import annotations

import argparse
import time

from lgp_binpick.commands.common import (
    add_cell_argument,
    add_problem_arguments,
    load_problem_from_args,
    print_json,
)


def register(subparsers) -> None:
    p = subparsers.add_parser("info", help="the cell and, per object of a problem, which arms reach a grasp of it")
    add_cell_argument(p, default=None)
    add_problem_arguments(p)
    p.add_argument("--grasp-spacing", type=float, default=0.01,
                   help="spacing of the oracle grasps along each grasp segment [m] (the loop's 0.01)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def info(problem, grasp_spacing: float = 0.01) -> dict:
    """The ``info`` report of a problem as a dict (see the module docstring for the keys)."""
    from lgp_binpick.graspable import graspable_arms
    from lgp_binpick.perception.oracle import oracle_grasps
    from lgp_binpick.workcell import Workcell

    t0 = time.perf_counter()
    workcell = Workcell.load(problem.cell)
    arms = graspable_arms(problem, spacing=grasp_spacing)
    objects = []
    for o in problem.objects:
        grasps = oracle_grasps(problem, {o.id: o.T_world_object}, grasp_spacing)
        objects.append(
            {
                "name": o.kind,
                "id": o.id,
                "position": [round(float(v), 4) for v in o.position],
                "grasps": len(grasps),
                "reachable_by": list(arms[o.id]),
            }
        )
    d = workcell.describe()
    return {
        "cell": d["cell"],
        "arms": d["arms"],
        "dof": d["dof"],
        "collision_pairs": d["collision_pairs"],
        "geometries": d["geometries"],
        "arm_names": d["arm_names"],
        "cell_file": problem.cell.path,
        "problem": problem.name,
        "seed": problem.seed,
        "objects_dir": problem.objects_dir,
        "objects": objects,
        "seconds": round(time.perf_counter() - t0, 3),
    }


def format_text(r: dict) -> str:
    lines = [
        f"cell {r['cell']}: {r['arms']} arms ({', '.join(r['arm_names'])}), {r['dof']} DOF, "
        f"{r['geometries']} geometries, {r['collision_pairs']} collision pairs",
        f"problem {r['problem']} (seed {r['seed']}, objects {r['objects_dir'] or 'stand-ins'}): {len(r['objects'])} objects",
    ]
    for o in r["objects"]:
        arms = ", ".join(r["arm_names"][k] for k in o["reachable_by"]) or "no arm"
        lines.append(f"  {o['id']:2d} {o['name']:<18s} at {o['position']}: {o['grasps']:3d} grasps, reachable by {arms}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    r = info(load_problem_from_args(args), args.grasp_spacing)
    if args.json:
        print_json(r)
    else:
        print(format_text(r))
    return 0
