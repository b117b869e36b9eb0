"""The MuJoCo execution world of the pipeline: settles the bin, executes round plans, reports fates.

Wraps :mod:`lgp_binpick.sim` (scene, settling, executor, depth camera) behind the pipeline's ``World``
interface; success is what the simulator saw (lifted, and released in the arm's drop zone).
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np

from lgp_binpick.pipeline import Collision, ExecutionOutcome
from lgp_binpick.problem import Problem
from lgp_binpick.types import RoundPlan

log = logging.getLogger(__name__)


class MujocoWorld:
    """MuJoCo execution of round plans on ``problem``'s cell.

    The objects are dropped into the bin and settled first (their settled poses are the initial state).

    Args:
        problem: the bin.
        seed: unused by the (deterministic) simulator; kept for a uniform interface.
        frames: record RGB frames of the rounds (for pictures and videos) into ``recorded``.
        settle: drop and settle the objects first.
        frame_every: seconds between recorded frames (None: key frames at segment ends) [s].
        frame_rounds: record only the first this many rounds (None: all).
    """

    def __init__(self, problem: Problem, seed: int = 0, frames: bool = False, settle: bool = True,
                 frame_every: float | None = None, frame_rounds: int | None = None):
        from lgp_binpick.sim.executor import Executor, ExecutorConfig, ObjectFate
        from lgp_binpick.sim.settle import settle as settle_fn

        self._IN_BIN = ObjectFate.IN_BIN
        self.initial = problem
        if settle:
            res = settle_fn(problem)
            self.settle_result = res
            problem = res.problem
        self.problem = problem
        self.executor = Executor.from_problem(problem, ExecutorConfig(frame_every=frame_every))
        self.frames = frames
        self.frame_rounds = frame_rounds
        self.recorded: list[tuple[float, np.ndarray]] = []
        self.rounds_run = 0
        self.last_result = None

    def object_poses(self) -> dict[int, np.ndarray]:
        fates, poses = self.executor.object_fates()
        return {i: poses[i] for i, f in fates.items() if f is self._IN_BIN}

    def object_fates(self) -> dict[int, tuple[str, np.ndarray | None]]:
        """Every object's place now (``in_bin``, ``in_zone``, ``elsewhere``; held objects are elsewhere) and
        its position [m], as the simulator sees it."""
        from lgp_binpick.sim.executor import ObjectFate

        fates, poses = self.executor.object_fates()
        name = {ObjectFate.IN_BIN: "in_bin", ObjectFate.PICKED: "in_zone", ObjectFate.ELSEWHERE: "elsewhere"}
        return {i: (name[f], poses[i][:3, 3].copy()) for i, f in fates.items()}

    def counts(self) -> dict[str, int]:
        c = self.executor.counts(self.executor.object_fates()[0])
        return {"in_bin": c.in_bin, "picked": c.picked, "elsewhere": c.elsewhere, "total": c.total}

    def depth_image(self):
        from lgp_binpick.sim.camera import depth_image

        return depth_image(self.executor.scene)

    def execute(self, plan: RoundPlan, revise: Callable[[int], RoundPlan | None] | None = None) -> ExecutionOutcome:
        """Execute ``plan``; ``revise`` may replace the rest of the round before any segment
        (:meth:`~lgp_binpick.sim.executor.Executor.execute`)."""
        frames = self.frames and (self.frame_rounds is None or self.rounds_run < self.frame_rounds)
        res = self.executor.execute(plan, frames=frames, revise=revise)
        self.rounds_run += 1
        self.last_result = res
        self.recorded.extend(res.frames)
        succ = {a.arm: bool(a.success) for a in res.arms}
        picked = tuple(a.object_id for a in res.arms if a.success and a.object_id is not None)
        cols = tuple(Collision(float(c.t_start), c.body1, c.body2) for c in res.collisions)
        return ExecutionOutcome(succ, picked, cols, float(res.sim_time), float(res.wall_time),
                                lifted={a.arm: bool(a.lifted) for a in res.arms}, elsewhere=self.counts()["elsewhere"],
                                lost_phase={a.arm: a.lost_phase for a in res.arms},
                                aimed_at={a.arm: a.aimed_at for a in res.arms},
                                closed_on={a.arm: a.closed_on for a in res.arms},
                                touched_open={a.arm: a.touched_open for a in res.arms},
                                failure={a.arm: a.failure for a in res.arms})
