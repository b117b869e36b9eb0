"""Example 04: execute a pick round of both arms in MuJoCo and write its key frames.

The bin is settled in physics, each arm picks the object on its side that is highest in the pile (a
top-down grasp from the objects' analytic grasps, chosen by :func:`~lgp_binpick.sim.simple_plan.choose_grasp`),
and the round (approach, descend, grasp, lift, transfer, place, retreat) is planned with IK and quintic
joint interpolation (:func:`~lgp_binpick.sim.simple_plan.simple_pick_round`; a real plan comes from
``lgp_binpick.motion``). The executor reports what the simulator saw: per arm whether the object was
lifted and released in the drop zone, the tracking error, collisions, and where every object ended.

Run:  python examples/04_execute_in_mujoco.py [--out DIR] [--video] [--test]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import lgp_binpick.sim  # noqa: F401  (sets MUJOCO_GL=egl on headless Linux before MuJoCo renders)
from lgp_binpick import (
    CollisionChecker,
    Executor,
    ExecutorConfig,
    RoundResult,
    Workcell,
    load_problem,
    settle,
)
from lgp_binpick.kinematics import grasp_configurations
from lgp_binpick.sim.render import frame_strip, write_png, write_video
from lgp_binpick.sim.simple_plan import SimplePlanConfig, choose_grasp, simple_pick_round


def main(
    out: Path = Path("out/04_execute_in_mujoco"), test: bool = False, seed: int = 0, video: bool = False
) -> RoundResult:
    """Settle a bin, pick one object per arm, write ``keyframes.png`` (and ``round.gif``); returns the result."""
    problem = settle(load_problem("centred", seed=seed)).problem
    workcell = Workcell.load(problem.cell)
    executor = Executor.from_problem(problem, ExecutorConfig(frame_every=0.2 if video else None))
    checker = CollisionChecker(workcell)
    grasps, widths = {}, {}
    for arm, side in ((0, -1.0), (1, 1.0)):  # arm 0 stands at y = -0.5, arm 1 at y = +0.5
        # on the arm's half of the bin, 5 cm clear of the walls, highest in the pile first
        mine = [
            o
            for o in problem.objects
            if side * (o.position[1] - problem.cell.bin.center[1]) > 0
            and abs(o.position[0] - problem.cell.bin.center[0]) < problem.cell.bin.inner_size[0] / 2 - 0.05
            and abs(o.position[1] - problem.cell.bin.center[1]) < problem.cell.bin.inner_size[1] / 2 - 0.05
        ]
        for obj in sorted(mine, key=lambda o: -o.position[2]):
            if any(g.object_id == obj.id for g in grasps.values()):
                continue
            chosen = choose_grasp(executor.scene, [g for g in problem.grasps() if g.object_id == obj.id])
            # the grasp must be free of the bin walls and the table (Pinocchio/Coal check, hand fully open)
            if chosen is None or not grasp_configurations(workcell, arm, chosen[0], checker).success:
                continue
            if simple_pick_round(workcell, {arm: chosen[0]}).success:
                grasps[arm], widths[arm] = chosen
                break
    cfg = SimplePlanConfig(speed_scale=0.8 if test else 0.5)
    planned = simple_pick_round(workcell, grasps, config=cfg, widths=widths)
    if not planned.success:
        raise SystemExit(f"no pick round: {planned.reason}")
    result = executor.execute(planned.plan, frames=True)
    for a in result.arms:
        print(
            f"arm {a.arm}: object {a.object_id} ({problem.objects[a.object_id].kind}) lifted={a.lifted} "
            f"released_in_zone={a.released_in_zone} rms={a.rms_error:.4f} rad"
        )
    print(f"round: {result.status.value}, collisions: {len(result.collisions)}, counts: {result.counts}")
    frames = [f for _, f in result.frames]
    if video:
        print(f"video: {write_video(Path(out) / 'round.gif', frames, fps=5.0)}")
        frames = frames[:: max(1, len(frames) // 8)]
    step = max(1, len(frames) // (4 if test else 8))
    path = write_png(Path(out) / "keyframes.png", frame_strip(frames[::step], columns=4))
    print(f"key frames: {path}")
    return result


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/04_execute_in_mujoco"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--test", action="store_true", help="fast mode (faster motions, fewer frames)")
    ap.add_argument("--video", action="store_true", help="also write round.gif (a frame every 0.2 s)")
    a = ap.parse_args()
    res = main(a.out, a.test, a.seed, a.video)
    if a.test and (res.n_picked == 0 or res.counts.total != len(res.fates)):
        raise SystemExit("no pick was confirmed by the simulator")
