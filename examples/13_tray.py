"""Example 13: fill the slots of a tray in order, two arms sharing the work.

A tray (a user-defined object: a floor and four low walls, in Coal and in MuJoCo like any object) stands
between the two arms of ``panda_dual_table``, bananas lie on both sides of it. ``TrayGoal`` names the slots
(poses in the tray's frame) and their order; its task level assigns to every slot, in order, the object and
the arm (a feasible pick-and-place chain, the arms taking turns, the object in its slot free of the tray's
walls and of the objects already placed, checked with Coal). Every slot is then a placement onto the tray's
floor, optimised, retimed, executed in the same MuJoCo scene and scored; the next slot starts from the poses
MuJoCo measured. The goal succeeds when every slot is filled in order and every object is still in its slot
at the end.

Run:  python examples/13_tray.py [--seeds 0 1 ...] [--slots N] [--test]
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

import lgp_binpick as lb

PITCH = 0.11  # distance between slot centres [m]


def make_case(seed: int, n_slots: int) -> tuple[lb.Problem, lb.TrayGoal]:
    """A tray of ``n_slots`` slots near the middle of the table and as many bananas around it (settled)."""
    cell = lb.load_cell("panda_dual_table")
    rng = np.random.default_rng(seed)
    library = {**lb.object_library(), "tray": lb.tray_spec(size=(0.26, PITCH * n_slots + 0.05))}  # room for the opening hand

    def pose(x, y, z, yaw):
        T = np.eye(4)
        T[:3, :3] = [[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0.0, 0.0, 1.0]]
        T[:3, 3] = [x, y, z]
        return T

    objects = [lb.ObjectInstance("tray", pose(rng.uniform(0.47, 0.53), rng.uniform(-0.03, 0.03), 0.005,
                                             rng.uniform(-0.15, 0.15)), 0)]
    for i in range(n_slots):  # alternately on a1's side (y > 0) and a0's side
        x, y = 0.40 + 0.18 * (i // 2) + rng.uniform(-0.03, 0.03), (-1.0) ** i * rng.uniform(0.29, 0.35)
        objects.append(lb.ObjectInstance("banana", pose(x, y, 0.02, rng.uniform(-math.pi, math.pi)), i + 1))
    problem = lb.settle(lb.Problem("tray", cell, tuple(objects), library)).problem
    slots = tuple((0.0, (k - (n_slots - 1) / 2) * PITCH, 0.0) for k in range(n_slots))
    return problem, lb.TrayGoal(0, slots, order=tuple(range(n_slots)))


def main(seeds: list[int], n_slots: int) -> list[lb.GoalResult]:
    """Fill the tray for every seed; print each result's JSON and a summary."""
    planner, results = None, []
    for seed in seeds:
        problem, goal = make_case(seed, n_slots)
        planner = planner or lb.GoalPlanner(lb.Workcell.load(problem.cell))
        result = lb.run_goal(problem, goal, planner)
        results.append(result)
        print(json.dumps({"seed": seed, **result.to_dict()}))
    filled = sum(r.success for r in results)
    print(json.dumps({"kind": "tray", "slots": n_slots, "seeds": seeds, "filled_in_order": filled, "n": len(results)}))
    return results


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(10)))
    ap.add_argument("--slots", type=int, default=3)
    ap.add_argument("--test", action="store_true", help="one seed, two slots; exit 1 if the tray is not filled")
    a = ap.parse_args()
    res = main([a.seeds[0]] if a.test else a.seeds, 2 if a.test else a.slots)
    if a.test and not all(r.success for r in res):
        raise SystemExit(f"tray not filled: {[r.message for r in res]}")
