"""Example 07: a sampled and an optimised motion of one scenario, side by side in the browser.

Both arms of ``panda_dual`` move from home to the pre-grasp poses of a joint grasp on the ``centred``
problem. The *sampled* motion is the raw path of OMPL's RRT-Connect (stop-and-go at every waypoint, on a
min-jerk profile per segment); the *optimised* motion is the same query after OMPL's shortcutting and
smoothing (the library's trajectory optimiser, when present, slots in at the same place). The viewer
shows them side by side on one timeline, with TCP traces coloured by clearance and the closest approach
marked; the motion is saved as a motion file (``lgp-binpick view --motion FILE`` replays it) and exported
as a self-contained HTML page.

    python examples/07_view_sampled_vs_optimised.py              # serve on 127.0.0.1:8080 until Ctrl+C
    python examples/07_view_sampled_vs_optimised.py --test       # build, export, exit (fast; CI)
    python examples/07_view_sampled_vs_optimised.py --screenshot docs/viewer.png   # README picture
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

import numpy as np

from lgp_binpick import (
    CollisionChecker,
    JointPath,
    JointTrajectory,
    MotionSegment,
    PlannerConfig,
    SamplingPlanner,
    Workcell,
    choose_joint_grasp,
    load_problem,
    viz,
)
from lgp_binpick.motion.linear import min_jerk_segment
from lgp_binpick.motion_file import MotionRecord, concatenate_segments, save_motion


def timed(workcell: Workcell, path: JointPath, speed_scale: float = 0.5) -> JointTrajectory:
    """Rest-to-rest min-jerk segments through every waypoint of ``path`` at ``speed_scale`` of the limits."""
    idx = workcell.arm_indices(path.arms)
    vmax = speed_scale * workcell.velocity_limit[idx]
    amax = speed_scale * workcell.acceleration_limit[idx]
    segs = [MotionSegment("approach", min_jerk_segment(a, b, vmax, amax, arms=path.arms)) for a, b in zip(path.q[:-1], path.q[1:], strict=True)]
    return dataclasses.replace(concatenate_segments(segs), phases=(("approach", 0.0),))


def plan_scenario(seed: int) -> tuple[Workcell, object, dict[str, JointTrajectory]]:
    """The cell, the problem and the two timed motions of its first joint grasp."""
    workcell = Workcell.load("panda_dual")
    problem = load_problem("centred", seed=seed)
    checker = CollisionChecker(workcell)
    chosen = choose_joint_grasp(workcell, problem.grasps(spacing=0.02), (0, 1), checker, np.random.default_rng(seed))
    if chosen is None:
        raise SystemExit(f"no joint grasp of both arms on centred seed {seed}")
    _, configs = chosen
    goal = np.concatenate([configs[k].q_pregrasp for k in (0, 1)])
    start = workcell.q_home[workcell.arm_indices((0, 1))]
    planner = SamplingPlanner(workcell, checker, PlannerConfig("RRTConnect", seed=seed, try_straight=False))
    result = planner.plan(start, goal, (0, 1))
    if not result.success:
        raise SystemExit(f"planning failed: {result.status.name} {result.message}")
    return workcell, problem, {"sampled": timed(workcell, result.path_raw), "optimised": timed(workcell, result.path)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--port", type=int, default=8080)
    parser.add_argument("--layout", choices=viz.LAYOUTS, default="side_by_side")
    parser.add_argument("--out", type=Path, default=None,
                        help="folder for the motion file and the HTML page (default: out/example07; a temporary folder with --test)")
    parser.add_argument("--test", action="store_true", help="build the scene, save and export, then exit")
    parser.add_argument("--screenshot", type=Path, default=None, help="also take a headless-Chromium screenshot to this PNG")
    args = parser.parse_args(argv)
    scratch = tempfile.TemporaryDirectory(prefix="lgp_example07_") if args.out is None and args.test else None
    if args.out is None:
        args.out = Path(scratch.name) if scratch else Path("out/example07")

    workcell, problem, motions = plan_scenario(args.seed)
    for label, tr in motions.items():
        print(f"{label}: {len(tr.t)} samples, {tr.duration:.2f} s")
    record = MotionRecord.from_trajectories(workcell, motions, problem="centred", seed=args.seed, source="examples/07")
    motion_path = save_motion(args.out / "motion.npz", record)
    viewer = viz.show(workcell, problem, record, layout=args.layout, port=0 if args.test else args.port,
                      next_free_port=True, clearance_samples=40 if args.test else 120)
    try:
        for s, tr, prof in zip(viewer.scenes, viewer.tracks, viewer.profiles, strict=True):
            print(f"{s.root[1:]} {tr.label}: min clearance {1000 * prof.minimum:.1f} mm at {prof.t_min:.2f} s "
                  f"({prof.pair[prof.argmin][0]} / {prof.pair[prof.argmin][1]})")
        page = viewer.export(args.out / "motion.html", fps=10 if args.test else 20)
        print(f"motion file {motion_path} (lgp-binpick view --motion {motion_path}); static page {page}")
        if args.screenshot is not None:
            from lgp_binpick.viz.browser import screenshot_viewer

            viewer.set_time(0.5 * viewer.duration)
            _, shares = screenshot_viewer(viewer.url, args.screenshot)
            print(f"screenshot {args.screenshot}: arm pixels {', '.join(f'{k} {100 * v:.2f}%' for k, v in shares.items())}")
        if args.test:
            return 0
        print(f"viewer at {viewer.url} (Ctrl+C to stop)", flush=True)
        viewer.wait()
    finally:
        viewer.close()
        if scratch is not None:
            scratch.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
