"""Tutorial 10: a motion-only problem — sampled vs optimised between two states, around an obstacle.

The cell is a cell file with no bin, camera or drop zone (``robots/panda_post.toml``): one Panda and a post
standing in front of it. The hand goes from one side of the post to the other (both states by IK), so the
straight joint motion hits the post. Three motions:

1. *sampled*: OMPL (RRT-Connect, straight motion first) from start to goal, retimed by TOPPRA;
2. *optimised*: the joint-to-joint skeleton (:func:`lgp_binpick.joint_to_joint`: joints at the start, joints
   at the goal, the paper's Eq. 1 with its limit and collision rows; no grasp anywhere), solved by CasADi +
   IPOPT from the sampled path with its TOPPRA timing, retimed by TOPPRA the same way;
3. *via-point*: the same skeleton with a TCP via-point in front of the post (two phases), seeded by IK at the
   via-point.

Each motion is checked outside the optimiser: collision-free on the exact meshes (Coal, dense), and the TCP
at the via-point (Pinocchio forward kinematics at the knot that ends the first phase). The optimised motion is
then executed in MuJoCo (the cell with no objects: a :class:`~lgp_binpick.Problem` without any), after a
sampled move from home to the start, and must track without a contact.

Run:  python examples/10_motion_only.py [--seed 0] [--test]
"""

from __future__ import annotations

import argparse

import numpy as np

from lgp_binpick import (
    CollisionChecker,
    Executor,
    Grasp,
    JointPath,
    PlannerConfig,
    Problem,
    RetimeConfig,
    SamplingPlanner,
    TrajectoryOptimizer,
    Workcell,
    joint_to_joint,
    reachable_arms,
    retime,
)


def state(w: Workcell, checker, xyz) -> np.ndarray:
    """The arm's joints [rad] with the TCP at ``xyz`` [m], pointing down: the configuration of a top-down
    grasp there (IK from home, collision-free)."""
    reach = reachable_arms(w, Grasp(np.asarray(xyz, float), 0.0, 0.0), checker, arms=[0])
    if 0 not in reach:
        raise SystemExit(f"arm a0 does not reach {xyz} top-down")
    return np.asarray(reach[0].q_grasp)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0, help="seed of the sampling planner")
    parser.add_argument("--cell", default="panda_post", help="a cell with an obstacle between the two states")
    parser.add_argument("--test", action="store_true", help="fast mode for the test suite (the same small case)")
    args = parser.parse_args(argv)

    w = Workcell.load(args.cell)
    checker = CollisionChecker(w)
    arms = (0,)
    start, goal = state(w, checker, (0.5, -0.25, 0.2)), state(w, checker, (0.5, 0.25, 0.2))
    via = np.array([0.32, 0.0, 0.35])  # [m], in front of the post
    print(f"cell {w.name}: obstacles {[o.name for o in w.spec.obstacles]}; straight motion free: "
          f"{checker.motion_valid(start, goal, 0.02)}")
    rcfg = RetimeConfig(min_grid=200)
    ok = True

    # 1. sampled
    plan = SamplingPlanner(w, checker, PlannerConfig(seed=args.seed)).plan(start, goal, arms)
    if not plan.success:
        print(f"sampling failed: {plan.message}")
        return 1
    rs = retime(w, plan.path, checker=checker, config=rcfg)
    print(f"sampled:   {len(plan.path)} waypoints, {rs.status.value}, {rs.trajectory.duration:.3f} s")
    ok &= rs.success

    # 2. optimised from the sampled motion
    opt = TrajectoryOptimizer(w)
    skeleton = joint_to_joint(w, start, goal, arms)
    print(f"skeleton: phases {skeleton.phase_names}, constraints {list(skeleton.names)}")
    res = opt.solve(skeleton, seed=rs.trajectory)
    ro = retime(w, res.path, rest=res.rest_knots, checker=checker, config=rcfg) if res.success else None
    dur = ro.trajectory.duration if ro is not None and ro.success else float("nan")
    print(f"optimised: {res.status.value}, {dur:.3f} s ({dur / rs.trajectory.duration:.3f} of the sampled), "
          f"solve {res.timings_ms['solve']:.0f} ms")
    ok &= bool(res.success and ro.success)

    # 3. through a TCP via-point
    sk_via = joint_to_joint(w, start, goal, arms, tcp_waypoints=[via])
    rv = opt.solve(sk_via)
    if rv.success:
        knot = rv.phase_knots[0][2]  # the knot that ends phase move0
        err = float(np.linalg.norm(w.tcp_pose(w.compose(rv.path.q[knot], arms), 0).translation - via))
        free = checker.path_valid(np.array([w.compose(q, arms) for q in rv.path.q]), 0.01)
        rt = retime(w, rv.path, rest=rv.rest_knots, checker=checker, config=rcfg)
        print(f"via-point: {rv.status.value}, TCP {1e3 * err:.2f} mm from the via-point (Pinocchio), "
              f"collision-free on the meshes: {free}, {rt.trajectory.duration if rt.success else float('nan'):.3f} s")
        ok &= err <= 1e-3 + 1e-9 and free and rt.success
    else:
        print(f"via-point: {rv.status.value}: {rv.message}")
        ok = False
    for name, path in (("sampled", plan.path), ("optimised", res.path)):
        if path is not None and not checker.path_valid(np.array([w.compose(q, arms) for q in JointPath(arms, path.q).q]), 0.01):
            print(f"{name} path collides on the exact meshes")
            ok = False

    # 4. MuJoCo: home -> start (sampled), then the optimised motion
    if ok:
        ex = Executor.from_problem(Problem("empty", w.spec, (), {}))
        to_start = SamplingPlanner(w, checker, PlannerConfig(seed=args.seed)).plan(w.arms[0].home, start, arms)
        first = ex.track(retime(w, to_start.path, checker=checker, config=rcfg).trajectory)
        run = ex.track(ro.trajectory)
        print(f"MuJoCo:    home -> start {first.success}, optimised motion {run.success}: RMS tracking error "
              f"{run.rms_error:.4f} rad, final {run.final_error:.4f} rad, {len(first.collisions) + len(run.collisions)} contacts")
        ok &= first.success and run.success and not run.collisions and not first.collisions
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
