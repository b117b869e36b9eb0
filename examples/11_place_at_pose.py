"""Example 11: put an object down at a given pose on the table, optimised, executed in MuJoCo and scored.

A banana lies on the flat table of ``panda_dual_table`` (settled in MuJoCo); the goal is a target position and
yaw 20 cm away. ``PlaceGoal.skeleton`` builds the nine phases (approach, descend, grasp, lift, transfer,
lower, release, retreat, home) with the full TCP pose at the grasp and at the release (the release at the
object's contact height), ``run_goal`` optimises them with CasADi + IPOPT, retimes every phase with TOPPRA
(slow near contact), executes the plan in MuJoCo and scores the object's measured pose against the goal.

Run:  python examples/11_place_at_pose.py [--seeds 0 1 ...] [--test]
(prints one JSON line per seed and a summary; ``--test``: one seed, exits non-zero if MuJoCo says it missed)
"""

from __future__ import annotations

import argparse
import json
import math

import lgp_binpick as lb


def make_case(seed: int) -> tuple[lb.Problem, lb.PlaceGoal]:
    """One settled banana on the table and a target 20 cm further from the centre, turned by 90 degrees."""
    problem = lb.settle(lb.make_bin_problem("place", "panda_dual_table", seed, n_objects=1, kinds=["banana"],
                                            spread=0.05)).problem
    obj = problem.objects[0]
    x, y = obj.position[:2]
    side = -1.0 if y <= 0 else 1.0  # towards the nearer arm (a0 at y = -0.5, a1 at y = +0.5)
    yaw = math.atan2(obj.T_world_object[1, 0], obj.T_world_object[0, 0])
    goal = lb.PlaceGoal(obj.id, xy=(x + 0.05, y + side * 0.2), yaw=yaw + math.pi / 2,
                        position_tolerance=0.01, yaw_tolerance=math.radians(5))
    return problem, goal


def main(seeds: list[int], test: bool = False) -> list[lb.GoalResult]:
    """Run the goal for every seed; print its JSON and a summary line; return the results."""
    planner = None  # one planner for every seed: the program is built once
    results = []
    for seed in seeds:
        problem, goal = make_case(seed)
        planner = planner or lb.GoalPlanner(lb.Workcell.load(problem.cell))
        result = lb.run_goal(problem, goal, planner)
        results.append(result)
        print(json.dumps({"seed": seed, **result.to_dict()}))
    reached = sum(r.success for r in results)
    print(json.dumps({"kind": "place_at_pose", "seeds": seeds, "reached": reached, "n": len(results)}))
    return results


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(10)))
    ap.add_argument("--test", action="store_true", help="one seed; exit 1 if the goal is missed")
    a = ap.parse_args()
    res = main([a.seeds[0]] if a.test else a.seeds, a.test)
    if a.test and not all(r.success for r in res):
        raise SystemExit(f"goal missed: {[r.message for r in res]}")
