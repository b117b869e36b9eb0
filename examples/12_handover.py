"""Example 12: hand an object over from one arm to the other, at a pose the optimiser chooses.

A 28 cm baton (a user-defined object: one box with grasps along its length) lies on arm a0's side of the
flat table; its target is on a1's side, out of a0's reach. ``HandoverGoal`` builds fourteen phases: a0 picks
it, both arms *meet* (a0's hand at a pose whose position, height and yaw are decision variables of the NLP;
a1's hand tied to it by CasADi constraints), a1 comes down on the other end, closes, a0 opens and rises,
then a1 places it while a0 goes home. While a0 picks, a1 already moves towards the meeting (both arms are
in every phase of the one program). ``run_goal`` optimises, retimes, executes in MuJoCo and scores: the
object at the target, and no drop at the exchange (MuJoCo is asked before the separate, transfer and lower
phases whether the object is held up by a1).

Run:  python examples/12_handover.py [--seeds 0 1 ...] [--test]
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

import lgp_binpick as lb


def baton() -> lb.ObjectSpec:
    """A light bar, 28 x 3.5 x 3.5 cm, 60 g, with top-down grasps along 24 cm of it."""
    return lb.ObjectSpec("baton", 0.06, (lb.Primitive("box", (0.28, 0.035, 0.035), np.eye(4)),),
                         (lb.GraspSegment((-0.12, 0.0, 0.0), (0.12, 0.0, 0.0), (0.0, 1.0, 0.0), 0.035),),
                         rgba=(0.2, 0.6, 0.3, 1.0))


def make_case(seed: int) -> tuple[lb.Problem, lb.HandoverGoal]:
    """The baton on a0's side at a random pose (settled in MuJoCo) and a random target on a1's side."""
    cell = lb.load_cell("panda_dual_table")
    rng = np.random.default_rng(seed)
    library = {**lb.object_library(), "baton": baton()}
    yaw = rng.uniform(-math.pi, math.pi)
    T = np.eye(4)
    T[:3, :3] = [[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = [rng.uniform(0.42, 0.55), rng.uniform(-0.30, -0.18), cell.table_top + 0.0195]
    problem = lb.settle(lb.Problem("handover", cell, (lb.ObjectInstance("baton", T, 0),), library)).problem
    target = (rng.uniform(0.42, 0.55), rng.uniform(0.22, 0.34))
    return problem, lb.HandoverGoal(0, target, float(rng.uniform(-math.pi, math.pi)), giver=0, taker=1)


def main(seeds: list[int]) -> list[lb.GoalResult]:
    """Run the handover for every seed; print its JSON (with the chosen handover pose) and a summary."""
    planner, results = None, []
    for seed in seeds:
        problem, goal = make_case(seed)
        planner = planner or lb.GoalPlanner(lb.Workcell.load(problem.cell))
        result = lb.run_goal(problem, goal, planner)
        results.append(result)
        out = {"seed": seed, **result.to_dict()}
        if result.plan.success:  # the handover pose the NLP chose: a0's TCP at the end of the meet phase
            w, opt = planner.workcell, result.plan.optimized
            q_meet = opt.phase_path("meet").q[-1]
            T = w.tcp_pose(w.compose(q_meet, opt.arms), goal.giver)
            out["handover_tcp_xyz_m"] = np.round(T.translation, 4).tolist()
        print(json.dumps(out))
    reached = sum(r.success for r in results)
    print(json.dumps({"kind": "handover", "seeds": seeds, "reached": reached, "n": len(results)}))
    return results


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(10)))
    ap.add_argument("--test", action="store_true", help="one seed; exit 1 if the goal is missed")
    a = ap.parse_args()
    res = main([a.seeds[0]] if a.test else a.seeds)
    if a.test and not all(r.success for r in res):
        raise SystemExit(f"goal missed: {[r.message for r in res]}")
