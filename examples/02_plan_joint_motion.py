"""Tutorial 02: plan the joint motion of two arms to a joint grasp with two OMPL planners.

The two arms of ``panda_dual`` are one composite 14-DOF robot. We draw a cluttered bin, choose a joint
grasp that both arms reach together, and plan home -> pre-grasp of both arms with RRT-Connect (the
library's default) and BIT* (the paper's planner), without the straight-line shortcut so that the
planners really search. Every returned path has been re-checked by the collision checker.

Run:  python examples/02_plan_joint_motion.py [--cell panda_quad] [--seed 3] [--test]
"""

from __future__ import annotations

import argparse

import numpy as np

from lgp_binpick import (
    CollisionChecker,
    PlannerConfig,
    SamplingPlanner,
    Workcell,
    choose_joint_grasp,
    make_bin_problem,
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cell", default="panda_dual", help="cell (default panda_dual)")
    parser.add_argument("--seed", type=int, default=3, help="seed of the bin and of the planners")
    parser.add_argument("--planners", default="RRTConnect,BITstar", help="comma-separated OMPL planners")
    parser.add_argument("--max-checks", type=int, default=25_000, help="planner budget [collision checks]")
    parser.add_argument("--time-limit", type=float, default=10.0, help="planner wall-clock safety cap [s]")
    parser.add_argument("--test", action="store_true", help="fast mode for the test suite")
    args = parser.parse_args(argv)

    workcell = Workcell.load(args.cell)
    checker = CollisionChecker(workcell)
    arms = tuple(range(workcell.n_arms))
    found = None
    for s in range(args.seed, args.seed + 20):  # the first bin with a joint grasp for every arm
        problem = make_bin_problem("tutorial", workcell.spec, seed=s, n_objects=10, spread=0.15)
        found = choose_joint_grasp(workcell, problem.grasps(spacing=0.02), arms, checker, np.random.default_rng(s))
        if found is not None:
            break
    if found is None:
        print("no joint grasp found")
        return 1
    action, configs = found
    start = workcell.q_home[workcell.arm_indices(arms)]
    goal = np.concatenate([configs[a].q_pregrasp for a in arms])
    print(f"{workcell.name}: {len(arms)} arms, {start.size} DOF; grasps on objects "
          f"{[g.object_id for g in action.grasps]}; straight motion valid: "
          f"{checker.motion_valid(workcell.compose(start, arms), workcell.compose(goal, arms), 0.02)}")

    planner = SamplingPlanner(workcell, checker)
    print(f"{'planner':12s} {'status':8s} {'first [ms]':>10s} {'total [ms]':>10s} {'checks':>7s} "
          f"{'checks/s':>9s} {'length raw -> simplified [rad]':>31s}")
    ok = True
    for name in args.planners.split(","):
        cfg = PlannerConfig(algorithm=name, max_checks=args.max_checks, time_limit=args.time_limit, seed=args.seed,
                            try_straight=(name == "AORRTC"))
        r = planner.plan(start, goal, arms, config=cfg)
        ok &= r.success
        print(f"{name:12s} {r.status.value:8s} {1e3 * r.time_first:10.1f} {1e3 * r.time_total:10.1f} {r.checks:7d} "
              f"{r.checks_per_s:9.0f} {r.length_raw:14.2f} -> {r.length:.2f}")
    return 0 if ok or not args.test else 1


if __name__ == "__main__":
    raise SystemExit(main())
