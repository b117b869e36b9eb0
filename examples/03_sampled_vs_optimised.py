"""Tutorial 03: a sampled two-arm pick motion, its optimised version, both retimed by TOPPRA.

On ``panda_dual`` we draw a start and a joint grasp where the arms cross (the scenario generator of
``lgp-binpick bench motion``) until the straight joint motion collides, plan start -> pre-grasp of both arms with the sampling planner
(OMPL, straight motion first) and add the straight descend to the grasp. The same motion is then optimised
as the ``approach, descend, grasp`` phases of the round's :class:`~lgp_binpick.skeleton.Skeleton` (CasADi +
IPOPT, time-optimal, warm-started from the sampled path with its TOPPRA timing), and both paths are retimed
by TOPPRA under the Panda's limits with the same settings.
The figure shows joint positions and velocities of the two trajectories side by side.

Run:  python examples/03_sampled_vs_optimised.py [--seed 3] [--out sampled_vs_optimised.png] [--test]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from lgp_binpick import (
    CollisionChecker,
    JointPath,
    JointTrajectory,
    PlannerConfig,
    RetimeConfig,
    SamplingPlanner,
    Skeleton,
    TrajectoryOptimizer,
    Workcell,
    retime,
)
from lgp_binpick.commands.bench_motion import draw_crossing_action
from lgp_binpick.motion.retime import trajectory_metrics


def plot(sampled: JointTrajectory, optimised: JointTrajectory, path: Path) -> None:
    """Joint positions (top) and velocities (bottom), sampled (left) and optimised (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 2, figsize=(11, 6), sharex="col", sharey="row")
    for col, (name, tr) in enumerate((("sampled + TOPPRA", sampled), ("optimised + TOPPRA", optimised))):
        ax[0, col].plot(tr.t, tr.q, lw=1)
        ax[1, col].plot(tr.t, tr.qd, lw=1)
        ax[0, col].set_title(f"{name}: {tr.duration:.2f} s")
        ax[1, col].set_xlabel("time [s]")
    ax[0, 0].set_ylabel("joint position [rad]")
    ax[1, 0].set_ylabel("joint velocity [rad/s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=3, help="seed of the scenario and the planner")
    parser.add_argument("--out", default="sampled_vs_optimised.png", help="figure file")
    parser.add_argument("--test", action="store_true", help="fast mode for the test suite (figure in a temp dir)")
    args = parser.parse_args(argv)

    w = Workcell.load("panda_dual")
    checker = CollisionChecker(w)
    arms = (0, 1)
    rng = np.random.default_rng(args.seed)
    for _ in range(100):  # a scenario whose straight motion collides: the arms must avoid each other
        q_start, action, gcs, crossing = draw_crossing_action(w, checker, rng, cross=0.8)
        start = q_start[w.arm_indices(arms)]
        pre = np.concatenate([gcs[k].q_pregrasp for k in arms])
        grasp = np.concatenate([gcs[k].q_grasp for k in arms])
        if not checker.motion_valid(q_start, w.compose(pre, arms), 0.02):
            break

    # 1. sampled: start -> pre-grasp planned, pre-grasp -> grasp straight
    plan = SamplingPlanner(w, checker, PlannerConfig(seed=args.seed)).plan(start, pre, arms)
    if not plan.success:
        print(f"sampling failed: {plan.message}")
        return 1
    sampled_path = JointPath(arms, np.vstack([plan.path.q, grasp]))
    print(f"sampled path: {len(plan.path)} waypoints ({plan.status.value}), {plan.time_total * 1e3:.0f} ms")

    # 2. optimised: the skeleton's approach, descend and grasp phases, warm-started from the sampled path
    skeleton = Skeleton.from_action(action, w, q_start=q_start).sub(["approach", "descend", "grasp"])
    opt = TrajectoryOptimizer(w)
    rcfg = RetimeConfig(min_grid=200)  # the bench's TOPPRA settings, for both trajectories
    program = opt.build(skeleton)  # inspectable: program.nlp, program.row_names, program.describe()
    print(f"program: {program.describe()['variables']} variables, {program.describe()['constraints']} constraints")
    # warm start: the sampled path with its TOPPRA timing (phase start times mark approach and descend)
    rs = retime(w, sampled_path, checker=checker, config=rcfg,
                phases=[("approach", 0), ("descend", len(sampled_path) - 2)])
    seed = rs.trajectory if rs.trajectory is not None else {"approach": plan.path, "descend": JointPath(arms, np.vstack([pre, grasp]))}
    res = opt.solve(skeleton, seed=seed)
    print(f"optimised: {res.status.value}, {res.message}; solve {res.timings_ms['solve']:.0f} ms")
    if not res.success:
        for v in res.violations:
            print(f"  violated {v.name} by {v.value:.3g} at knot {v.knot}")
        return 1

    # 3. retime the optimised path like the sampled one: chord-length parameter, the same TOPPRA settings
    ph = [(n, a) for n, a, _ in res.phase_knots]
    ro = retime(w, res.path, rest=res.rest_knots, checker=checker, config=rcfg, phases=ph)
    if not ro.success:  # the spline through the knots by chord length fails its checks: use the knot times
        ro = retime(w, res.path, s=res.times, rest=res.rest_knots, checker=checker, config=rcfg, phases=ph)
    for name, r in (("sampled", rs), ("optimised", ro)):
        m = trajectory_metrics(w, r.trajectory) if r.trajectory is not None else {}
        print(f"{name:9s}: {r.status.value}, {m.get('duration_s', float('nan')):.3f} s, joint length "
              f"{m.get('joint_length_rad', float('nan')):.2f} rad, TCP length {m.get('tcp_length_total_m', float('nan')):.2f} m, "
              f"worst limit ratio {max(r.worst_velocity_ratio, r.worst_acceleration_ratio):.3f}")
    if not (rs.success and ro.success):
        return 1
    out = Path(tempfile.mkdtemp()) / "sampled_vs_optimised.png" if args.test else Path(args.out)
    plot(rs.trajectory, ro.trajectory, out)
    print(f"figure: {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
