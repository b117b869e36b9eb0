"""Example 09: the README's quick start, run as it stands there (the test suite runs it).

One problem, one joint grasp of both arms of ``panda_dual``, its motion from home down to the grasp
planned twice: sampled (OMPL, which takes the straight motion when it is free) and optimised (the
skeleton's approach, descend and grasp phases, CasADi + IPOPT, warm-started from the sampled path); both
retimed by TOPPRA, their durations compared, and the optimised one executed in MuJoCo; then the whole
loop on the bin in one call. Only names of the public API (``import lgp_binpick as lb``) are used.

Run:  python examples/09_quick_start.py [--test]
"""

from __future__ import annotations

import argparse

import numpy as np

import lgp_binpick as lb


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--test", action="store_true", help="the test suite's mode (the same run: it is short)")
    parser.parse_args(argv)

    # --- quick start (README.md shows the lines from here to the end marker) ---
    problem = lb.load_problem("centred", seed=0)  # panda_dual: two Pandas, ten objects in a walled bin
    cell = lb.Workcell.load(problem.cell)
    checker = lb.CollisionChecker(cell)
    arms = (0, 1)
    action, ik = lb.choose_joint_grasp(cell, problem.grasps(), arms, checker, np.random.default_rng(0))
    start = cell.q_home[cell.arm_indices(arms)]
    pre = np.concatenate([ik[a].q_pregrasp for a in arms])
    down = lb.JointPath(arms, np.vstack([pre, np.concatenate([ik[a].q_grasp for a in arms])]))

    sampled = lb.SamplingPlanner(cell, checker).plan(start, pre, arms)  # OMPL: home -> pre-grasp
    skeleton = lb.Skeleton.from_action(action, cell).sub(["approach", "descend", "grasp"])
    optimised = lb.TrajectoryOptimizer(cell).solve(skeleton, seed={"approach": sampled.path, "descend": down})
    paths = {"sampled": lb.JointPath(arms, np.vstack([sampled.path.q, down.q[1:]])), "optimised": optimised.path}
    timed = {k: lb.retime(cell, p, checker=checker).trajectory for k, p in paths.items()}  # TOPPRA
    for k, trajectory in timed.items():
        print(f"{k}: {trajectory.duration:.2f} s")
    result = lb.Executor.from_problem(problem).track(timed["optimised"])  # MuJoCo
    print(f"executed: {result.success}, RMS tracking error {result.rms_error:.4f} rad, {len(result.collisions)} contacts")
    # --- end of the quick start ---

    # --- the whole loop (README.md shows the lines from here to the end marker) ---
    record = lb.clear_bin(problem, lb.PipelineConfig(perception=lb.PerceptionConfig(grasps="oracle")), seed=lb.episode_seed(0, 0))
    print(record.summary())
    # --- end of the whole loop ---

    ok = sampled.success and optimised.success and result.success and record.picked > 0
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
