"""Place at pose: an object goes from where it lies to a target position and yaw on the table.

The skeleton of :class:`PlaceGoal` (one arm, nine phases)::

    approach  -> pre-grasp pose (``pregrasp_offset`` above the grasp)         free motion
    descend   -> vertical line down to the grasp                              slow
    grasp        the gripper closes (the arm holds still)
    lift      -> vertical line up by ``lift_height``
    transfer  -> pre-place pose: the place pose ``carry_height`` higher        free motion
    lower     -> vertical line down to the place pose                         slow (``slow_speed``)
    release      the gripper opens to the approach opening (the arm holds still)
    retreat   -> vertical line up by ``retreat_height``                       slow
    home      -> the arm's home configuration                                 free motion

The place pose of the TCP is ``T_world_tcp_place = T_world_object_target · (T_tcp_object)⁻¹``, where the grasp
``T_tcp_object = (T_world_tcp_grasp)⁻¹ T_world_object`` comes from the grasp configuration's forward
kinematics (the half turn of the parallel-jaw grasp that IK chose), and the target object pose is the current
one turned about the world z axis to the target yaw, moved to the target (x, y), at the *contact height*: the
height at which the object's lowest point (its collision geometry, :meth:`ObjectSpec.half_height`) is
``release_clearance`` [m] above the table. Every pose is fixed in full (:func:`~lgp_binpick.goals.skeletons.
pose_constraints`, with the half turn), so the object is put down at the target yaw, not 180° from it.

The grasp is the one of the object's analytic top-down grasps nearest its centre of mass (in the table plane)
for which every configuration of the chain has an IK solution free of collision (Coal); the arm is the goal's,
or the first of the arms ordered by distance from their base to the object that has such a grasp.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lgp_binpick.collision import CollisionChecker
from lgp_binpick.errors import InvalidInputError, UnknownNameError
from lgp_binpick.goals.score import GoalScore, combine, object_score
from lgp_binpick.goals.skeletons import GoalSkeleton, pose_constraints, vertical_line
from lgp_binpick.kinematics import IKConfig, grasp_configurations, solve_ik
from lgp_binpick.skeleton import ConstraintKind, PhaseContext, PhaseSpec, Skeleton
from lgp_binpick.task.actions import grasp_opening
from lgp_binpick.transforms import rot_z
from lgp_binpick.types import Grasp, JointAction

#: Phases of a place-at-pose skeleton, in order.
PLACE_PHASES = ("approach", "descend", "grasp", "lift", "transfer", "lower", "release", "retreat", "home")


@dataclass(frozen=True)
class PlaceConfig:
    """How a placement is set up.

    Attributes:
        lift_height: TCP rise after the grasp [m] (None: the cell's ``gripper.lift_height``).
        carry_height: height of the pre-place pose above the place pose [m].
        retreat_height: TCP rise after the release [m].
        release_clearance: gap between the object's lowest point and the table when the gripper opens [m].
        speed: limit scale of the free motions' retiming [-].
        slow_speed: limit scale of the motions near contact (descend, lower, retreat) [-].
        grasp_spacing: spacing of the candidate grasps along the object's grasp segments [m].
        max_grasps: candidate grasps tried per arm, nearest the centre of mass first [-].
        ik_restarts: random restarts of each IK solve [-].
        open_fully: open the hand fully at the release; False: to the approach's opening, which cleared the object
            on the way down (a tray's walls stand closer to a slot than a fully open hand reaches: the object
            check found the opening fingers 8.5 mm into the wall of ``tray_case(1)``'s last slot).
    """

    lift_height: float | None = None
    carry_height: float = 0.10
    retreat_height: float = 0.08
    release_clearance: float = 0.003
    speed: float = 0.5
    slow_speed: float = 0.15
    grasp_spacing: float = 0.01
    max_grasps: int = 12
    ik_restarts: int = 3
    open_fully: bool = True

    def __post_init__(self):
        for k in ("carry_height", "retreat_height", "release_clearance", "grasp_spacing"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v >= 0):
                raise InvalidInputError(f"PlaceConfig.{k} must be finite and >= 0 [m], got {v}")
        if self.lift_height is not None and not (np.isfinite(self.lift_height) and self.lift_height > 0):
            raise InvalidInputError(f"PlaceConfig.lift_height must be > 0 [m] or None, got {self.lift_height}")
        for k in ("speed", "slow_speed"):
            v = getattr(self, k)
            if not (np.isfinite(v) and 0 < v <= 1):
                raise InvalidInputError(f"PlaceConfig.{k} must be in (0, 1], got {v}")
        if self.max_grasps < 1 or self.ik_restarts < 0:
            raise InvalidInputError("PlaceConfig.max_grasps must be >= 1 and ik_restarts >= 0")


@dataclass(frozen=True)
class PlaceGoal:
    """Put object ``object_id`` down at ``(x, y)`` [m] with yaw ``yaw`` [rad] on the table.

    Attributes:
        object_id: the object (its id in the problem).
        xy: target position of the object's frame (its centre of mass) in the table plane [m].
        yaw: target yaw of the object's x axis about the world z axis [rad].
        position_tolerance: largest distance in the table plane counted as at the target [m].
        yaw_tolerance: largest yaw error counted as at the target [rad].
        upright_tolerance: largest tilt of the object's z axis from its tilt before the pick [rad].
        arm: the arm that places it (None: the nearest arm that can).
        support_z: height of the surface it is put on [m] (None: the table top; a tray's floor for a tray goal).
        config: the set-up settings :meth:`skeleton` uses when it is given none (None: ``PlaceConfig()``).
    """

    object_id: int
    xy: tuple[float, float]
    yaw: float
    position_tolerance: float = 0.01
    yaw_tolerance: float = math.radians(5.0)
    upright_tolerance: float = math.radians(10.0)
    arm: int | None = None
    support_z: float | None = None
    config: PlaceConfig | None = None

    def __post_init__(self):
        xy = tuple(float(v) for v in np.asarray(self.xy, float).reshape(-1))
        if len(xy) != 2 or not all(np.isfinite(xy)):
            raise InvalidInputError(f"PlaceGoal.xy must be two finite numbers [m], got {self.xy!r}")
        object.__setattr__(self, "xy", xy)
        if not np.isfinite(self.yaw):
            raise InvalidInputError(f"PlaceGoal.yaw must be finite [rad], got {self.yaw}")
        for k in ("position_tolerance", "yaw_tolerance", "upright_tolerance"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v > 0):
                raise InvalidInputError(f"PlaceGoal.{k} must be finite and > 0, got {v}")

    @property
    def kind(self) -> str:
        return "place_at_pose"

    def target_pose(self, problem) -> np.ndarray:
        """T_world_object (4, 4) at the target: the current pose turned about z to ``yaw`` and moved to ``xy``,
        at the contact height (the lowest point on the table; the placement adds ``release_clearance``)."""
        o = _object(problem, self.object_id)
        T = np.array(o.T_world_object, float)
        yaw_now = math.atan2(T[1, 0], T[0, 0])
        out = np.eye(4)
        out[:3, :3] = rot_z(self.yaw - yaw_now) @ T[:3, :3]
        z0 = problem.cell.table_top if self.support_z is None else float(self.support_z)
        out[:3, 3] = [self.xy[0], self.xy[1], z0 + problem.spec(o).half_height()]
        return out

    def skeleton(self, problem, workcell, checker=None, config: PlaceConfig | None = None,
                 q_start=None) -> GoalSkeleton:
        """The placing skeleton (see the module docstring), or a :class:`GoalSkeleton` saying why there is none.

        Args:
            problem: the problem (the object's current pose is its pose in it).
            workcell: the cell's models.
            checker: collision checker for the configurations (the workcell's by default).
            config: set-up settings.
            q_start: full configuration at the start [rad] (home by default).
        """
        cfg = config or self.config or PlaceConfig()
        checker = checker or CollisionChecker(workcell)
        o = _object(problem, self.object_id)
        if not problem.cell.on_table(np.asarray(self.xy)):
            raise InvalidInputError(f"PlaceGoal.xy {list(self.xy)} is outside the table of cell {problem.cell.name}")
        q_full = workcell.q_home.copy() if q_start is None else workcell.check_q(q_start, "q_start")
        if self.arm is not None and not 0 <= self.arm < workcell.n_arms:
            raise InvalidInputError(f"PlaceGoal.arm {self.arm} is not an arm of cell {problem.cell.name} "
                                    f"(0..{workcell.n_arms - 1})")
        arms = [self.arm] if self.arm is not None else sorted(
            range(workcell.n_arms), key=lambda k: float(np.linalg.norm(
                np.asarray(problem.cell.arms[k].base_xyz[:2]) - o.position[:2])))
        T_target = self.target_pose(problem)
        T_target[2, 3] += cfg.release_clearance
        reasons = []
        for arm in arms:
            chain = place_chain(workcell, checker, arm, problem, self.object_id, T_target, cfg, q_full)
            if isinstance(chain, str):
                reasons.append(f"{workcell.arms[arm].name}: {chain}")
                continue
            return place_skeleton(workcell, arm, chain, cfg, q_full, info={"goal": self.kind, "arm": arm})
        return GoalSkeleton(None, reason="; ".join(reasons) or "no arm")

    def score(self, problem, result) -> GoalScore:
        """Score an executed round (:class:`~lgp_binpick.sim.executor.RoundResult`) against the goal: the object's
        pose after the round, as MuJoCo measured it, against :meth:`target_pose` (``problem``: the problem the
        round started from)."""
        o = _object(problem, self.object_id)
        s = object_score(self.object_id, result.poses[self.object_id], self.target_pose(problem), o.T_world_object,
                         self.position_tolerance, self.yaw_tolerance, self.upright_tolerance)
        lifted = any(a.lifted for a in result.arms if a.object_id == self.object_id)
        return combine(self.kind, [s], lifted, len(result.collisions))


def _object(problem, object_id: int):
    for o in problem.objects:
        if o.id == object_id:
            return o
    raise UnknownNameError("object id", str(object_id), [str(o.id) for o in problem.objects])


@dataclass(frozen=True)
class PlaceChain:
    """The poses and IK configurations of one arm's pick-and-place.

    Attributes:
        grasp: the grasp; T_grasp: TCP pose at the grasp (4, 4), the half turn IK chose.
        T_place: TCP pose at the release (4, 4); T_tcp_object: the object in the hand (4, 4).
        q: configuration name -> joints (7,) [rad]: ``pregrasp``, ``grasp``, ``lift``, ``preplace``,
            ``place``, ``retreat``.
    """

    grasp: Grasp
    T_grasp: np.ndarray
    T_place: np.ndarray
    T_tcp_object: np.ndarray
    q: dict


def place_chain(workcell, checker, arm: int, problem, object_id: int, T_world_object_target: np.ndarray,
                cfg: PlaceConfig, q_full: np.ndarray, grasps=None) -> PlaceChain | str:
    """The first grasp of the object (nearest its centre of mass) whose whole chain of configurations is
    reachable and collision-free for ``arm``; a reason string when there is none.

    ``grasps`` (optional) replaces the object's analytic grasps as candidates.
    """
    o = _object(problem, object_id)
    T_obj = np.asarray(o.T_world_object, float)
    if grasps is None:
        grasps = problem.spec(o).grasps(T_obj, cfg.grasp_spacing, object_id=o.id)
    if not grasps:
        return "the object has no top-down grasp where it lies"
    cand = sorted(grasps, key=lambda g: float(np.linalg.norm(g.position[:2] - T_obj[:2, 3])))[: cfg.max_grasps]
    ikc = IKConfig(restarts=cfg.ik_restarts)
    lift = workcell.spec.gripper.lift_height if cfg.lift_height is None else cfg.lift_height
    last = "no grasp"
    for g in cand:
        gc, T_grasp, T_tcp_object, rng = _grasp_in_hand(workcell, arm, g, checker, q_full, ikc, T_obj)
        if not gc.success:
            last = f"grasp: {gc.reason}"
            continue
        T_place = T_world_object_target @ np.linalg.inv(T_tcp_object)
        if T_place[2, 2] > -0.9:
            last = "the place pose does not point the hand down"
            continue
        poses = {"lift": _raised(T_grasp, lift), "preplace": _raised(T_place, cfg.carry_height), "place": T_place,
                 "retreat": _raised(T_place, cfg.retreat_height)}
        q = {"pregrasp": gc.q_pregrasp, "grasp": gc.q_grasp}
        prev, ok = gc.q_grasp, True
        for name in ("lift", "preplace", "place", "retreat"):
            r = solve_ik(workcell, arm, poses[name], prev, ikc, rng)
            if not r.success or not checker.is_valid(workcell.compose(r.q, [arm], q_full)):
                last = f"{name}: {'ik' if not r.success else 'collision'}"
                ok = False
                break
            q[name] = prev = r.q
        if ok:
            return PlaceChain(g, T_grasp, T_place, T_tcp_object, q)
    return last


def _grasp_in_hand(workcell, arm: int, grasp: Grasp, checker: CollisionChecker, q_full: np.ndarray, ikc: IKConfig,
                   T_obj: np.ndarray):
    """``arm``'s configurations for ``grasp`` (:func:`~lgp_binpick.kinematics.grasp_configurations`, seeded 0),
    the TCP pose at the grasp (4, 4) and the object's pose in the TCP frame (4, 4) (None, None where the IK
    fails), and the generator the IK drew from, for the chain's further IK to go on with."""
    rng = np.random.default_rng(0)
    gc = grasp_configurations(workcell, arm, grasp, checker, q_full, ikc, rng)
    if not gc.success:
        return gc, None, None, rng
    T_grasp = workcell.tcp_pose(workcell.compose(gc.q_grasp, [arm], q_full), arm).homogeneous
    return gc, T_grasp, np.linalg.inv(T_grasp) @ T_obj, rng


def _raised(T: np.ndarray, dz: float) -> np.ndarray:
    out = np.array(T, float)
    out[2, 3] += dz
    return out


def place_phase_specs(arm: int, chain: PlaceChain, lift_height: float, carry_height: float, retreat_height: float,
                      q_home: np.ndarray) -> list[PhaseSpec]:
    """The nine :data:`PLACE_PHASES` of ``arm``'s chain (other arms of the skeleton get no constraint); heights [m]."""
    Tg, Tp = chain.T_grasp, chain.T_place

    def mine(f):
        return lambda ctx: f(ctx) if ctx.arm == arm else []

    def approach(ctx: PhaseContext):
        return [ctx.spec("start", ConstraintKind.JOINT_STATE, ctx.q_start, where="start"),
                *pose_constraints(ctx, "pregrasp", _raised(Tg, ctx.cell.gripper.pregrasp_offset))]

    return [
        PhaseSpec("approach", mine(approach)),
        PhaseSpec("descend", mine(lambda ctx: [vertical_line(ctx, "descend", Tg[:3, 3])])),
        PhaseSpec("grasp", mine(lambda ctx: pose_constraints(ctx, "grasp", Tg)), moves=False, gripper="close"),
        PhaseSpec("lift", mine(lambda ctx: [vertical_line(ctx, "lift", Tg[:3, 3]),
                                            ctx.spec("lift_position", ConstraintKind.TCP_POSITION,
                                                     _raised(Tg, lift_height)[:3, 3], tolerance=1e-3)])),
        PhaseSpec("transfer", mine(lambda ctx: pose_constraints(ctx, "preplace", _raised(Tp, carry_height)))),
        PhaseSpec("lower", mine(lambda ctx: [vertical_line(ctx, "lower", Tp[:3, 3])])),
        PhaseSpec("release", mine(lambda ctx: pose_constraints(ctx, "place", Tp)), moves=False, gripper="open"),
        PhaseSpec("retreat", mine(lambda ctx: [vertical_line(ctx, "retreat", Tp[:3, 3]),
                                               ctx.spec("retreat_position", ConstraintKind.TCP_POSITION,
                                                        _raised(Tp, retreat_height)[:3, 3], tolerance=1e-3)])),
        PhaseSpec("home", mine(lambda ctx: [ctx.spec("home", ConstraintKind.JOINT_STATE, q_home, tolerance=1e-3)])),
    ]


def place_skeleton(workcell, arm: int, chain: PlaceChain, cfg: PlaceConfig, q_full: np.ndarray,
                   info: dict | None = None) -> GoalSkeleton:
    """The :class:`GoalSkeleton` of one arm's pick-and-place chain (the skeleton, seeds, grippers, speeds)."""
    lift = workcell.spec.gripper.lift_height if cfg.lift_height is None else cfg.lift_height
    home = np.asarray(workcell.spec.arms[arm].home, float)
    phases = place_phase_specs(arm, chain, lift, cfg.carry_height, cfg.retreat_height, home)
    grasps = tuple(chain.grasp if k == arm else None for k in range(workcell.n_arms))
    q_start = q_full[workcell.arm_slice(arm)]
    sk = Skeleton.from_action(JointAction(grasps), workcell, q_start={arm: q_start}, phases=phases)
    opening = grasp_opening(workcell, chain.grasp)
    q = chain.q
    waypoints = {"approach": q["pregrasp"], "descend": q["grasp"], "lift": q["lift"], "transfer": q["preplace"],
                 "lower": q["place"], "retreat": q["retreat"], "home": home}
    gripper = {"approach": (opening,), "grasp": (0.0,),
               "release": (workcell.spec.gripper.max_opening if cfg.open_fully else opening,)}
    speeds = {"descend": cfg.slow_speed, "lower": cfg.slow_speed, "retreat": cfg.slow_speed}
    speeds.update({p: cfg.speed for p in ("approach", "lift", "transfer", "home")})
    out = dict(info or {})
    out.update({"object_id": chain.grasp.object_id, "T_place_tcp": chain.T_place, "T_tcp_object": chain.T_tcp_object})
    return GoalSkeleton(sk, waypoints, gripper, speeds, q_start, ("descend", "lift", "lower", "retreat"), "", out,
                        workcell.spec)
