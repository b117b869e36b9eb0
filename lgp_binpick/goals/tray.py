"""Tray: objects go into the slots of a tray, slot after slot in a given order, the arms sharing the work.

The tray is an object of the problem (:func:`tray_spec`: a floor and four low walls, in Coal and in MuJoCo like
every object), and the slots are poses in the tray's frame. :meth:`TrayGoal.assign` is the task level: for
every slot in the goal's order it picks, among the objects still to place and the arms, the pair whose
pick-and-place chain (:func:`~lgp_binpick.goals.place.place_chain`: every configuration reachable and
collision-free) exists and that is cheapest: the arm that did not act in the previous round first (the arms
take turns, so one can go home while the other picks), then the object nearest the arm's base; the object in
its slot must not intersect the tray's walls or the objects already placed (Coal). Each assigned round is a
:class:`~lgp_binpick.goals.place.PlaceGoal` onto the tray's floor, planned, executed in the same MuJoCo scene
(the state carries over) and scored; the next round starts from the poses MuJoCo measured.

Scoring (:meth:`TrayGoal.run`): slot ``k`` is *filled in order* when its round succeeded (the object at the
slot's pose within the round's tolerances, upright, as MuJoCo measured it right after the round) and, at the
end, the object still lies inside the slot (its centre within ``slot_half_size`` of the slot centre in the
tray's frame, upright). The goal succeeds when every slot is filled in order.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace

import numpy as np

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.goals.place import PlaceConfig, PlaceGoal, _object, place_chain
from lgp_binpick.goals.score import GoalScore, ObjectScore, object_score, tilt_between, yaw_of
from lgp_binpick.transforms import rot_z

log = logging.getLogger(__name__)


def tray_spec(size=(0.26, 0.36), wall_height=0.02, floor=0.01, wall=0.01, mass: float = 1.5):
    """A tray as an object kind: a floor ``size`` [m] (x, y), ``floor`` [m] thick, and walls ``wall_height`` [m]
    high and ``wall`` [m] thick around it; the frame at the floor's centre, on the floor's underside plus
    half its thickness (z up). No grasps (it is not picked)."""
    from lgp_binpick.objects import ObjectSpec, Primitive

    sx, sy = size
    h = wall_height

    def box(dims, xyz):
        T = np.eye(4)
        T[:3, 3] = xyz
        return Primitive("box", tuple(float(d) for d in dims), T)

    parts = (
        box((sx, sy, floor), (0.0, 0.0, 0.0)),
        box((wall, sy, h), (sx / 2 - wall / 2, 0.0, floor / 2 + h / 2)),
        box((wall, sy, h), (-sx / 2 + wall / 2, 0.0, floor / 2 + h / 2)),
        box((sx, wall, h), (0.0, sy / 2 - wall / 2, floor / 2 + h / 2)),
        box((sx, wall, h), (0.0, -sy / 2 + wall / 2, floor / 2 + h / 2)),
    )
    return ObjectSpec("tray", mass, parts, (), rgba=(0.55, 0.45, 0.35, 1.0))


@dataclass(frozen=True)
class TrayGoal:
    """Fill the slots of tray ``tray_id`` with ``objects``, in the order ``order``.

    Attributes:
        tray_id: the tray (an object of the problem, e.g. of kind :func:`tray_spec`).
        slots: per slot, (x, y, yaw) in the tray's frame [m, m, rad].
        objects: the objects to put in (default: every object but the tray).
        order: the order in which the slots are filled (default: 0, 1, ...).
        arms: the arms that share the work (default: every arm).
        floor_top: height of the tray's floor above the tray's frame origin [m] (:func:`tray_spec`: half its
            floor thickness).
        slot_half_size: (x, y) half size of a slot in the tray frame [m] (the "in slot" test).
        position_tolerance, yaw_tolerance, upright_tolerance: of every round's placement [m, rad, rad].
    """

    tray_id: int
    slots: tuple[tuple[float, float, float], ...]
    objects: tuple[int, ...] = ()
    order: tuple[int, ...] = ()
    arms: tuple[int, ...] = ()
    floor_top: float = 0.005
    slot_half_size: tuple[float, float] = (0.05, 0.04)
    position_tolerance: float = 0.015
    yaw_tolerance: float = math.radians(8.0)
    upright_tolerance: float = math.radians(10.0)

    def __post_init__(self):
        slots = tuple(tuple(float(v) for v in s) for s in self.slots)
        if not slots or any(len(s) != 3 or not all(np.isfinite(s)) for s in slots):
            raise InvalidInputError(f"TrayGoal.slots must be (x, y, yaw) triples [m, m, rad], got {self.slots!r}")
        object.__setattr__(self, "slots", slots)
        order = tuple(self.order) or tuple(range(len(slots)))
        if sorted(order) != list(range(len(slots))):
            raise InvalidInputError(f"TrayGoal.order must be a permutation of the slots 0..{len(slots) - 1}, got {order}")
        object.__setattr__(self, "order", order)

    @property
    def kind(self) -> str:
        return "tray"

    def slot_pose(self, problem, slot: int) -> tuple[tuple[float, float], float, float]:
        """World (x, y) [m], yaw [rad] and floor height [m] of a slot, from the tray's pose in ``problem``."""
        T = np.asarray(_object(problem, self.tray_id).T_world_object, float)
        x, y, yaw = self.slots[slot]
        p = T @ np.array([x, y, self.floor_top, 1.0])
        return (float(p[0]), float(p[1])), yaw_of(T) + yaw, float(p[2])

    def _objects(self, problem) -> list[int]:
        ids = list(self.objects) or [o.id for o in problem.objects if o.id != self.tray_id]
        if len(ids) < len(self.slots):
            raise InvalidInputError(f"TrayGoal: {len(ids)} objects for {len(self.slots)} slots")
        return ids

    def _fits(self, problem, oid: int, T_target: np.ndarray, placed: dict[int, np.ndarray]) -> bool:
        """The object at ``T_target`` intersects neither the tray's walls nor the objects placed (Coal)."""
        import coal

        from lgp_binpick.problem import _collision_objects

        def objs(i, T):
            return _collision_objects(problem.spec(_object(problem, i)), T)

        mine = objs(oid, T_target)
        tray = _object(problem, self.tray_id)
        walls = _collision_objects(problem.spec(tray), tray.T_world_object)[1:]  # the floor touches by design
        others = [objs(i, T) for i, T in placed.items()]
        req = coal.CollisionRequest()
        for group in [walls, *others]:
            for a in mine:
                for b in group:
                    if coal.collide(a, b, req, coal.CollisionResult()):
                        return False
        return True

    def round_goal(self, problem, slot: int, oid: int, arm: int) -> PlaceGoal:
        """The placement of object ``oid`` into ``slot`` by ``arm``."""
        xy, yaw, z = self.slot_pose(problem, slot)
        return PlaceGoal(oid, xy, yaw, self.position_tolerance, self.yaw_tolerance, self.upright_tolerance, arm, z,
                         PlaceConfig(open_fully=False))  # the walls stand closer than a fully open hand

    def assign(self, problem, workcell, checker, config: PlaceConfig | None = None,
               previous_arm: int | None = None, remaining=None, placed=None, slot: int | None = None):
        """The task level for one slot: (object, arm, PlaceGoal) of the cheapest feasible pair, or None."""
        cfg = config or PlaceConfig()
        arms = list(self.arms) or list(range(workcell.n_arms))
        arms.sort(key=lambda k: (k == previous_arm, k))
        remaining = self._objects(problem) if remaining is None else list(remaining)
        placed = {} if placed is None else placed
        for arm in arms:
            base = np.asarray(problem.cell.arms[arm].base_xyz[:2], float)
            for oid in sorted(remaining, key=lambda i: float(np.linalg.norm(_object(problem, i).position[:2] - base))):
                goal = self.round_goal(problem, slot, oid, arm)
                T = goal.target_pose(problem)
                if not self._fits(problem, oid, T, placed):
                    log.info("slot %d: object %d would intersect the tray or a placed object", slot, oid)
                    continue
                T[2, 3] += cfg.release_clearance
                chain = place_chain(workcell, checker, arm, problem, oid, T, cfg, workcell.q_home)
                if not isinstance(chain, str):
                    return oid, arm, goal
                log.info("slot %d: object %d by arm %d: %s", slot, oid, arm, chain)
        return None

    def run(self, problem, planner, executor=None):
        """Assign, plan, execute and score every slot in order (see the module docstring); a
        :class:`~lgp_binpick.goals.run.GoalResult` whose ``rounds`` are the slots' results."""
        from lgp_binpick.goals.plan import GoalPlan, GoalPlanStatus
        from lgp_binpick.goals.run import GoalResult, GoalStatus, run_goal
        from lgp_binpick.goals.skeletons import GoalSkeleton

        if executor is None:
            from lgp_binpick.sim import Executor

            executor = Executor.from_problem(problem)
        w = planner.workcell
        start = problem
        remaining = self._objects(problem)
        placed: dict[int, np.ndarray] = {}
        rounds, filled, previous, assigned = [], [], None, {}
        timings: dict[str, float] = {}
        for slot in self.order:
            a = self.assign(problem, w, planner.checker, previous_arm=previous, remaining=remaining, placed=placed,
                            slot=slot)
            if a is None:
                gp = GoalPlan(False, GoalPlanStatus.SETUP_FAILED, None,
                              GoalSkeleton(None, reason=f"slot {slot}: no object and arm can fill it"),
                              message=f"slot {slot}: no feasible object and arm")
                rounds.append(GoalResult(False, GoalStatus.PLAN_FAILED, gp, message=gp.message))
                break
            oid, arm, goal = a
            r = run_goal(problem, goal, planner, executor)
            rounds.append(replace(r, message=f"slot {slot}, object {oid}, arm {w.arms[arm].name}: {r.message}"))
            for k, v in r.timings_ms.items():
                timings[k] = timings.get(k, 0.0) + float(v)
            if r.execution is None:
                break
            assigned[slot] = oid
            filled.append(slot if r.success else -1)
            remaining.remove(oid)
            # the next round starts from what MuJoCo measured
            poses = r.execution.poses
            problem = problem.with_poses([poses[o.id] for o in problem.objects])
            placed[oid] = poses[oid]
            previous = arm
        # the end state: every slot's object still in its slot
        scores = []
        T_tray = np.asarray(_object(problem, self.tray_id).T_world_object, float)
        for slot in self.order:
            if slot not in assigned:
                continue
            oid = assigned[slot]
            T = np.asarray(_object(problem, oid).T_world_object, float)
            rel = np.linalg.inv(T_tray) @ T
            x, y, yaw = self.slots[slot]
            inside = abs(rel[0, 3] - x) <= self.slot_half_size[0] and abs(rel[1, 3] - y) <= self.slot_half_size[1]
            s = object_score(oid, T, _target(T_tray, self.slots[slot]), _object(start, oid).T_world_object,
                             self.position_tolerance, self.yaw_tolerance, self.upright_tolerance, slot)
            in_order = slot in filled
            scores.append(ObjectScore(oid, s.position_error, s.yaw_error, tilt_between(T, _object(start, oid).T_world_object),
                                      s.upright, bool(inside and s.upright and in_order), slot))
        n_ok = sum(o.at_target for o in scores)
        lifted = all(r.score is not None and r.score.lifted for r in rounds)
        collisions = sum(len(r.execution.collisions) for r in rounds if r.execution is not None)
        why = "" if n_ok == len(self.slots) else next(
            (r.message for r in rounds if not r.success), f"{len(self.slots) - n_ok} slots not filled in order")
        score = GoalScore(self.kind, not why, tuple(scores), lifted, collisions, why)
        last = rounds[-1]
        status = GoalStatus.SUCCESS if score.success else (
            GoalStatus.PLAN_FAILED if last.status == GoalStatus.PLAN_FAILED else GoalStatus.MISSED)
        msg = f"{n_ok}/{len(self.slots)} slots filled in order" + ("" if score.success else f"; {why}")
        return GoalResult(score.success, status, last.plan, last.execution, score, msg, timings, tuple(rounds))

    def skeleton(self, *args, **kwargs):
        raise InvalidInputError("a TrayGoal has one skeleton per slot (TrayGoal.assign, TrayGoal.round_goal); "
                                "run it with run_goal or TrayGoal.run")

    def score(self, *args, **kwargs):
        raise InvalidInputError("a TrayGoal is scored by TrayGoal.run (slot by slot)")


def _target(T_tray: np.ndarray, slot) -> np.ndarray:
    x, y, yaw = slot
    T = np.eye(4)
    T[:3, :3] = rot_z(yaw_of(T_tray) + yaw)
    T[:3, 3] = (T_tray @ np.array([x, y, 0.0, 1.0]))[:3]
    return T

