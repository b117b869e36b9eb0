"""The worlds the loop executes its rounds in: the :class:`World` protocol and its two kinds.

:class:`KinematicWorld` (no physics: a planned grasp of a present object counts as a pick, for fast
task-level studies) and :class:`MujocoWorld` (:mod:`lgp_binpick.sim`: settles the bin, executes round plans,
reports fates; success is what the simulator saw, lifted and released in the arm's drop zone).
:func:`make_world` builds one by name; :func:`final_states` reads what became of each object at the end.
MuJoCo is imported lazily, inside :class:`MujocoWorld`, so that the kinematic world runs without it.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any, Protocol

import numpy as np

from lgp_binpick.errors import UnknownNameError
from lgp_binpick.loop.records import Collision, ExecutionOutcome
from lgp_binpick.problem import Problem
from lgp_binpick.types import RoundPlan

log = logging.getLogger(__name__)

class World(Protocol):
    """Where rounds are executed: the simulator, or the kinematic stand-in."""

    def object_poses(self) -> dict[int, np.ndarray]:
        """Poses (4, 4) of the objects still in the bin, by object id."""

    def table_poses(self, margin: float) -> dict[int, np.ndarray]:
        """Poses (4, 4) of the objects resting on the table beside the bin: outside its walls, within
        ``margin`` [m] of them (:func:`beside_bin`), by object id."""

    def depth_image(self) -> Any:
        """The cell camera's :class:`~lgp_binpick.pinhole.DepthImage`."""

    def execute(self, plan: RoundPlan, revise: Callable[[int], RoundPlan | None] | None = None,
                defer_release: bool = False) -> ExecutionOutcome:
        """Run a planned round; ``revise(i)``, if given, is called before every segment ``i`` > 0 and may
        return a plan for the rest of the round (see :meth:`~lgp_binpick.sim.executor.Executor.execute`);
        ``defer_release``: the release is judged later (:attr:`ExecutionOutcome.pending`, :meth:`finish`)."""

    def finish(self) -> tuple[ExecutionOutcome, ...]:
        """Judge the releases still pending (``defer_release``), in a final settle: their outcomes."""

    def object_fates(self) -> dict[int, tuple[str, np.ndarray | None]]:
        """Every object's place now, by object id: ``in_bin``, ``in_zone`` (resting in a drop zone) or
        ``elsewhere``, and its position (3,) [m] (None where the world does not know it)."""


class KinematicWorld:
    """No physics: a planned grasp of an object still in the bin delivers it; nothing else moves.

    Plans were collision-checked against the arms, table and bin by the planner, so the world reports no
    collisions. Use it for fast task-level studies; success rates from it are upper bounds, not results.
    """

    def __init__(self, problem: Problem):
        self.problem = problem
        self._poses = {o.id: np.array(o.T_world_object) for o in problem.objects}
        self._rounds = 0  # rounds executed

    def object_poses(self) -> dict[int, np.ndarray]:
        return dict(self._poses)

    def table_poses(self, margin: float) -> dict[int, np.ndarray]:
        """None: nothing moves here but the picked objects, so nothing ever leaves the bin for the table."""
        return {}

    def depth_image(self):
        return None

    def object_fates(self) -> dict[int, tuple[str, np.ndarray | None]]:
        """Objects still in the bin at their poses; the delivered ones in a zone at no known position."""
        return {o.id: ("in_bin", self._poses[o.id][:3, 3].copy()) if o.id in self._poses else ("in_zone", None)
                for o in self.problem.objects}

    def execute(self, plan: RoundPlan, revise: Callable[[int], RoundPlan | None] | None = None,
                defer_release: bool = False) -> ExecutionOutcome:
        """Deliver the planned grasps' objects; ``revise`` is not called (nothing moves that a second look
        could see); ``defer_release`` changes nothing (nothing settles: every release is known at once)."""
        succ, picked = {}, []
        for k in plan.arms:
            oid = plan.action.grasps[k].object_id
            ok = oid is not None and oid in self._poses
            succ[k] = ok
            if ok:
                picked.append(oid)
                del self._poses[oid]
        self._rounds += 1
        return ExecutionOutcome(succ, tuple(picked), (), plan.duration, 0.0, lifted=dict(succ), index=self._rounds - 1)

    def finish(self) -> tuple[ExecutionOutcome, ...]:
        """Nothing is ever pending here."""
        return ()


#: the highest an object's origin stands over the table top [m] for :func:`beside_bin` to take it for one resting
#: on the table (the objects lie flat, their origins a few centimetres up; a lifted one is 0.2 m up or more)
RESTING_HEIGHT = 0.10


def beside_bin(cell, position, margin: float) -> bool:
    """Whether ``position`` (3,) [m] is on the table beside ``cell``'s bin: outside the bin's inner footprint,
    within ``margin`` [m] of its outer walls in the table plane, at most :data:`RESTING_HEIGHT` over the table
    top, and in no drop zone. False with ``margin`` 0 or without a bin."""
    if margin <= 0 or cell.bin is None:
        return False
    p = np.asarray(position, float)
    if not p[2] <= cell.table_top + RESTING_HEIGHT:
        return False
    if cell.bin.over_floor(p):
        return False
    x0, x1, y0, y1 = cell.bin.floor_bounds(-(cell.bin.wall_thickness + margin))
    if not (x0 <= p[0] <= x1 and y0 <= p[1] <= y1):
        return False
    return not any(a.drop_zone is not None and a.drop_zone.contains(p[:2]) for a in cell.arms)


def _sim_available() -> bool:
    import importlib.util

    return importlib.util.find_spec("lgp_binpick.sim") is not None and importlib.util.find_spec("lgp_binpick.sim.executor") is not None


def make_world(problem: Problem, executor: str = "auto", seed: int = 0) -> tuple[World, str]:
    """The execution world for ``problem`` and its name (``auto``: MuJoCo when available)."""
    if executor == "auto":
        executor = "mujoco" if _sim_available() else "kinematic"
    if executor == "kinematic":
        return KinematicWorld(problem), "kinematic"
    if not _sim_available():
        raise UnknownNameError("executor", "mujoco (lgp_binpick.sim is not installed)", ["kinematic"])
    return MujocoWorld(problem, seed=seed), "mujoco"


def final_states(world: World, ids: Sequence[int], picked: set[int]) -> tuple[dict[int, str], dict[int, tuple[float, float, float] | None]]:
    """Each object's (``ids``) :data:`FINAL_STATES` entry and its position rounded to a millimetre [m].

    ``picked`` are the objects whose pick the world confirmed; an object in a zone that was not picked was
    ``carried`` there. A world without :meth:`World.object_fates` tells only which objects are in the bin:
    the others are then ``picked`` or, not knowing where they are, ``elsewhere``.
    """
    if hasattr(world, "object_fates"):
        fates = world.object_fates()
    else:
        poses = world.object_poses()
        fates = {i: ("in_bin", poses[i][:3, 3]) if i in poses else ("elsewhere", None) for i in ids}
    states, positions = {}, {}
    for i, (where, p) in sorted(fates.items()):
        if i in picked:
            states[i] = "picked"
        else:
            states[i] = {"in_zone": "carried", "in_bin": "in_bin"}.get(where, "elsewhere")
        positions[i] = None if p is None else tuple(round(float(v), 3) for v in p)
    return states, positions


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

    def table_poses(self, margin: float) -> dict[int, np.ndarray]:
        """The objects the simulator has outside the bin and its drop zones, out of every gripper
        (``elsewhere``), resting on the table within ``margin`` [m] of the bin's outer walls
        (:func:`beside_bin`): knocked out of the bin, still the loop's to pick (``PerceptionConfig.table_margin``)."""
        from lgp_binpick.sim.executor import ObjectFate

        if margin <= 0:
            return {}
        fates, poses = self.executor.object_fates()
        cell = self.problem.cell
        return {i: poses[i] for i, f in fates.items()
                if f is ObjectFate.ELSEWHERE and beside_bin(cell, poses[i][:3, 3], margin)}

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

    def _view(self):
        """One ray cast of every pixel of the overhead camera in the current state
        (:class:`~lgp_binpick.sim.camera.RayHits`), and whether it hit a robot geom."""
        from lgp_binpick.sim.camera import RayCamera

        sc = self.executor.scene
        if getattr(self, "_robot_geom", None) is None:
            self._camera = RayCamera(sc)
            self._robot_geom = np.array([sc.geom_owner(g)[0] == "arm" for g in range(sc.model.ngeom)] + [False])
        sc.forward()
        hits = self._camera.cast()
        return hits, bool(self._robot_geom[hits.geom].any())  # a miss (-1) indexes the trailing False

    def lifted_along(self, rise: float, speed: float) -> dict[int, tuple[int, ...]]:
        """During :meth:`execute` (from its ``revise``): per arm, the objects lifted along with its own
        (:meth:`~lgp_binpick.sim.executor.Executor.lifted_along`)."""
        return self.executor.lifted_along(rise, speed)

    def arms_in_view(self) -> bool:
        """Whether the overhead camera sees a robot geom now (a ray cast of its every pixel)."""
        return self._view()[1]

    def clear_view_image(self):
        """The depth image now (:class:`~lgp_binpick.pinhole.DepthImage`, the same as :meth:`depth_image`'s)
        if the camera sees no robot geom, else None: one ray cast serves the test and the image."""
        from lgp_binpick.pinhole import DepthImage

        hits, in_view = self._view()
        return None if in_view else DepthImage(hits.depth, self._camera.camera)

    @property
    def sim_time(self) -> float:
        """The simulation's clock [s]."""
        return float(self.executor.scene.data.time)

    def move(self, trajectory) -> tuple[float, tuple[Collision, ...]]:
        """Track ``trajectory`` (no gripper change, no pick): its simulated duration [s] and the contacts the
        simulator saw."""
        res = self.executor.track(trajectory)
        return float(res.sim_time), _collisions(res.collisions)

    def execute(self, plan: RoundPlan, revise: Callable[[int], RoundPlan | None] | None = None,
                defer_release: bool = False) -> ExecutionOutcome:
        """Execute ``plan``; ``revise`` may replace the rest of the round before any segment
        (:meth:`~lgp_binpick.sim.executor.Executor.execute`); ``defer_release``: the round ends with its last
        segment and its release is judged after the executor's settle time, during the next round
        (:attr:`ExecutionOutcome.judged`) or in :meth:`finish`."""
        frames = self.frames and (self.frame_rounds is None or self.rounds_run < self.frame_rounds)
        res = self.executor.execute(plan, frames=frames, revise=revise, defer_release=defer_release)
        self.rounds_run += 1
        self.last_result = res
        self.recorded.extend(res.frames)
        out = self._outcome(res.arms, res.collisions, float(res.sim_time), float(res.wall_time), res.index)
        return replace(out, pending=res.pending, judged=tuple(self._judged(j) for j in res.judged),
                       carried_contacts=_collisions(res.carried_contacts))

    def finish(self) -> tuple[ExecutionOutcome, ...]:
        """The releases still pending, judged in a final settle (every arm holding its command): one outcome per
        judged round, its ``duration`` the simulated time of the settle up to its judgement [s] (the first
        one's all of it, the others 0) and its ``collisions`` those of the settle."""
        judged, settle_s = self.executor.settle_pending()
        outs = [self._judged(j) for j in judged]
        return tuple(replace(o, duration=settle_s if i == 0 else 0.0) for i, o in enumerate(outs))

    def _judged(self, j) -> ExecutionOutcome:
        return self._outcome(j.arms, j.collisions, 0.0, 0.0, j.index, elsewhere=j.counts.elsewhere)

    def _outcome(self, arms, collisions, duration: float, wall_s: float, index: int,
                 elsewhere: int | None = None) -> ExecutionOutcome:
        succ = {a.arm: bool(a.success) for a in arms}
        picked = tuple(a.object_id for a in arms if a.success and a.object_id is not None)
        return ExecutionOutcome(succ, picked, _collisions(collisions), duration, wall_s,
                                lifted={a.arm: bool(a.lifted) for a in arms},
                                elsewhere=self.counts()["elsewhere"] if elsewhere is None else elsewhere,
                                lost_phase={a.arm: a.lost_phase for a in arms},
                                aimed_at={a.arm: a.aimed_at for a in arms},
                                closed_on={a.arm: a.closed_on for a in arms},
                                touched_open={a.arm: a.touched_open for a in arms},
                                failure={a.arm: a.failure for a in arms}, index=index)

    def snapshot(self) -> WorldSnapshot:
        """The whole simulation state now, for :meth:`restore`: MuJoCo's ``MjData`` (``mj_copyData``: the
        positions, velocities, controls, contacts' warm start and the clock) and the executor's and the world's
        own state (the gripper ramps, the step counter of the periodic checks, the rounds run), so that what
        runs after a restore repeats bit for bit what ran after the snapshot (``bench throughput --paired``)."""
        import copy

        import mujoco

        sc = self.executor.scene
        data = mujoco.MjData(sc.model)
        mujoco.mj_copyData(data, sc.model, sc.data)
        skip = ("scene", "_renderer")  # the scene is restored through its MjData; a renderer is per round
        ex = {k: copy.deepcopy(v) for k, v in vars(self.executor).items() if k not in skip}
        return WorldSnapshot(data, ex, (self.rounds_run, self.last_result, len(self.recorded)))

    def restore(self, snapshot: WorldSnapshot) -> None:
        """Put the simulation back into the state of ``snapshot`` (taken by :meth:`snapshot` on this world)."""
        import copy

        import mujoco

        sc = self.executor.scene
        mujoco.mj_copyData(sc.data, sc.model, snapshot.data)
        vars(self.executor).update(copy.deepcopy(snapshot.executor))
        self.rounds_run, self.last_result, n = snapshot.world
        del self.recorded[n:]


def _collisions(contacts) -> tuple[Collision, ...]:
    """The executor's :class:`~lgp_binpick.sim.executor.Contact` s as the record's :class:`Collision` s."""
    return tuple(Collision(float(c.t_start), c.body1, c.body2, c.phase) for c in contacts)


class WorldSnapshot:
    """A :class:`MujocoWorld`'s state (:meth:`MujocoWorld.snapshot`); opaque, only for :meth:`MujocoWorld.restore`."""

    def __init__(self, data: Any, executor: dict, world: tuple):
        self.data, self.executor, self.world = data, executor, world
