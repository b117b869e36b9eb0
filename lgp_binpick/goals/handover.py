"""Handover: arm A picks an object, meets arm B at a pose the optimiser chooses, B takes it and places it.

The skeleton of :class:`HandoverGoal` (both arms active in every phase; ``A``: the giver, ``B``: the taker)::

    phase      moves  A                                         B
    approach   yes    -> pre-grasp pose                         free (moves towards the meeting at once)
    descend    yes    vertical line to the grasp                free
    grasp      no     closes
    lift       yes    vertical line up                          free
    meet       yes    -> the handover pose H: hand down, height  -> H · T_AB raised by take_height
                      in [height_min, height_max], position and  (USER: relative to A's TCP at the knot)
                      yaw free (decision variables of the NLP)
    take       yes    holds still (USER: q_A = q_A at the        vertical line down to H · T_AB (USER)
                      phase start)
    exchange   no                                               closes
    give       no     opens
    separate   yes    straight up by retreat_height (USER)       holds still (USER)
    transfer   yes    -> home                                    -> pre-place pose
    lower      yes    holds home                                 vertical line down to the place pose
    release    no                                               opens
    retreat    yes    holds home                                 vertical line up
    home       yes    holds home                                 -> home

``T_AB`` is B's grasp in A's TCP frame: ``T_AB = T_tcpA_object · (T_world_object)⁻¹ · T_world_tcpB``, from the two
grasps of the object (A's nearest one end, B's nearest the other, at least ``min_separation`` apart along the
object so that the hands fit side by side). The handover pose is *not* given: its position and yaw are the
meet phase's end knot, chosen by the NLP under the collision constraints of both arms (the seed puts it
between the arms at ``seed_xyz``). B's place pose follows from B's grasp of the object
(:mod:`~lgp_binpick.goals.place`).

Scoring (:meth:`HandoverGoal.score`): the object at the target as for a placement, and no drop at the
exchange, measured by :meth:`HandoverGoal.observe` before the ``separate``, ``transfer`` and ``lower`` phases:
the object must be above the table by at least ``held_height`` [m] and touch both of B's fingers (MuJoCo
contacts).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lgp_binpick.collision import CollisionChecker
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.goals.place import PlaceConfig, _grasp_in_hand, _object, _raised
from lgp_binpick.goals.score import GoalScore, combine, object_score
from lgp_binpick.goals.skeletons import GoalSkeleton, pose_constraints, vertical_line
from lgp_binpick.kinematics import IKConfig, solve_grasp_ik, solve_ik
from lgp_binpick.skeleton import ConstraintKind, ConstraintSpec, PhaseSpec, Skeleton
from lgp_binpick.task.actions import grasp_opening
from lgp_binpick.transforms import rot_z
from lgp_binpick.types import JointAction

#: Phases of a handover skeleton, in order.
HANDOVER_PHASES = ("approach", "descend", "grasp", "lift", "meet", "take", "exchange", "give", "separate", "transfer",
                   "lower", "release", "retreat", "home")


# ------------------------------------------------------------------------------ USER expressions (module level:
# a constraint's expression is part of its program's key, so these are built once)


def relative_pose(knot, target):
    """B's TCP at A's TCP · T_AB, raised by ``h``: ``target = (t_AB (3), R_AB (9, column-major), h)`` [m]; A is the
    skeleton's other active arm.

    Rows (= 0): the position (3), the approach axis (2) and the yaw (1), as ``TCP_POSITION``, ``TCP_AXIS``
    and ``TCP_YAW`` do for a fixed pose; the half turn is fixed by :func:`relative_branch`.
    """
    import casadi as cs

    a = int(knot.arms[0] if knot.arms[0] != knot.arm else knot.arms[1])
    R_a, p_a = knot.tcp_rotation(a), knot.tcp_position(a)
    R_ab = cs.reshape(target[3:12], 3, 3)
    Rt = cs.mtimes(R_a, R_ab)
    p_t = p_a + cs.mtimes(R_a, target[0:3]) + cs.vertcat(0, 0, target[12])
    R_b, p_b = knot.tcp_rotation(), knot.tcp_position()
    return cs.vertcat(p_b - p_t, cs.dot(R_b[:, 2], Rt[:, 0]), cs.dot(R_b[:, 2], Rt[:, 1]), cs.dot(R_b[:, 1], Rt[:, 0]))


def relative_branch(knot, target):
    """``-(y_B . y_target) <= 0`` for the relative target of :func:`relative_pose` (same ``target``)."""
    import casadi as cs

    a = int(knot.arms[0] if knot.arms[0] != knot.arm else knot.arms[1])
    Rt = cs.mtimes(knot.tcp_rotation(a), cs.reshape(target[3:12], 3, 3))
    return -cs.dot(knot.tcp_rotation()[:, 1], Rt[:, 1])


def relative_xy(knot, target):
    """B's TCP on the vertical through A's TCP · T_AB (2 rows = 0; ``target`` as :func:`relative_pose`)."""
    import casadi as cs

    a = int(knot.arms[0] if knot.arms[0] != knot.arm else knot.arms[1])
    p_t = knot.tcp_position(a) + cs.mtimes(knot.tcp_rotation(a), target[0:3])
    return (knot.tcp_position() - p_t)[0:2]


def hold_still(knot, target):
    """The arm's joints at their value at the phase's first knot (7 rows = 0; no parameters)."""
    return knot.q() - knot.at(knot.phase_start).q()


def height_window(knot, target):
    """``target = (z_min, z_max)`` [m]: z_min - z <= 0 and z - z_max <= 0 (the TCP height)."""
    import casadi as cs

    z = knot.tcp_position()[2]
    return cs.vertcat(target[0] - z, z - target[1])


def rise_from_start(knot, target):
    """The TCP straight above where the phase started, ``target[0]`` [m] higher at the end (3 rows = 0)."""
    import casadi as cs

    p0, p = knot.at(knot.phase_start).tcp_position(), knot.tcp_position()
    return cs.vertcat(p[0] - p0[0], p[1] - p0[1], p[2] - p0[2] - target[0])


def stay_above_start(knot, target):
    """The TCP on the vertical through where the phase started (2 rows = 0; no parameters)."""
    p0, p = knot.at(knot.phase_start).tcp_position(), knot.tcp_position()
    return (p - p0)[0:2]


@dataclass(frozen=True)
class HandoverGoal:
    """Arm ``giver`` picks object ``object_id``, hands it to ``taker``, which puts it at ``(x, y)``, ``yaw``.

    Attributes:
        object_id: the object.
        xy: target position of the object's frame in the table plane [m]; yaw: its target yaw [rad].
        giver, taker: arm indices (A and B).
        position_tolerance, yaw_tolerance, upright_tolerance: as :class:`~lgp_binpick.goals.place.PlaceGoal`
            [m, rad, rad].
        height_min, height_max: window of the handover TCP height [m] (the NLP chooses within it).
        seed_xyz: where the seed puts the middle of the two TCPs at the handover [m] (None: between the arms'
            bases, 0.45 m in front, 0.30 m high).
        min_separation: least distance along the object between the two grasps [m] (the hands side by side).
        take_height: B comes down onto its grasp from this high [m].
        held_height: the no-drop test: the object at least this high above the table [m] (module docstring).
    """

    object_id: int
    xy: tuple[float, float]
    yaw: float
    giver: int = 0
    taker: int = 1
    position_tolerance: float = 0.01
    yaw_tolerance: float = math.radians(5.0)
    upright_tolerance: float = math.radians(10.0)
    height_min: float = 0.2
    height_max: float = 0.45
    seed_xyz: tuple[float, float, float] | None = None
    min_separation: float = 0.16
    take_height: float = 0.08
    held_height: float = 0.08

    def __post_init__(self):
        xy = tuple(float(v) for v in np.asarray(self.xy, float).reshape(-1))
        if len(xy) != 2 or not all(np.isfinite(xy)) or not np.isfinite(self.yaw):
            raise InvalidInputError(f"HandoverGoal.xy must be two finite numbers [m] and yaw finite, got {self.xy}, {self.yaw}")
        object.__setattr__(self, "xy", xy)
        if self.giver == self.taker:
            raise InvalidInputError(f"HandoverGoal: giver and taker must be two arms, got {self.giver} twice")
        if not 0 < self.height_min < self.height_max:
            raise InvalidInputError(f"HandoverGoal needs 0 < height_min < height_max [m], got {self.height_min}, "
                                    f"{self.height_max}")

    @property
    def kind(self) -> str:
        return "handover"

    def target_pose(self, problem) -> np.ndarray:
        """T_world_object at the target (as :meth:`PlaceGoal.target_pose`)."""
        from lgp_binpick.goals.place import PlaceGoal

        return PlaceGoal(self.object_id, self.xy, self.yaw).target_pose(problem)

    # -------------------------------------------------------------------------------------- skeleton
    def skeleton(self, problem, workcell, checker=None, config: PlaceConfig | None = None, q_start=None) -> GoalSkeleton:
        """The handover skeleton (see the module docstring), or a :class:`GoalSkeleton` saying why there is none."""
        cfg = config or PlaceConfig()
        checker = checker or CollisionChecker(workcell)
        n = workcell.n_arms
        for k in (self.giver, self.taker):
            if not 0 <= k < n:
                raise InvalidInputError(f"HandoverGoal arm {k} is not an arm of cell {problem.cell.name} (0..{n - 1})")
        if not problem.cell.on_table(np.asarray(self.xy)):
            raise InvalidInputError(f"HandoverGoal.xy {list(self.xy)} is outside the table of cell {problem.cell.name}")
        A, B = self.giver, self.taker
        q_full = workcell.q_home.copy() if q_start is None else workcell.check_q(q_start, "q_start")
        o = _object(problem, self.object_id)
        T_obj = np.asarray(o.T_world_object, float)
        grasps = problem.spec(o).grasps(T_obj, cfg.grasp_spacing, object_id=o.id)
        if len(grasps) < 2:
            return GoalSkeleton(None, reason="the object has fewer than two top-down grasps where it lies")
        ikc = IKConfig(restarts=cfg.ik_restarts)
        lift = workcell.spec.gripper.lift_height if cfg.lift_height is None else cfg.lift_height
        x_obj = T_obj[:3, 0]
        along = [float((g.position - T_obj[:3, 3]) @ x_obj) for g in grasps]
        T_target = self.target_pose(problem)
        T_target[2, 3] += cfg.release_clearance
        last = "no pair of grasps far enough apart"
        # A takes one side of the centre of mass, B the other: of the pairs at least min_separation apart, those
        # nearest the centre first (a bar held at its end pivots in the fingers)
        order = sorted(((i, j) for i in range(len(grasps)) for j in range(len(grasps))
                        if abs(along[i] - along[j]) >= self.min_separation - 1e-9),
                       key=lambda ij: (max(abs(along[ij[0]]), abs(along[ij[1]])), -along[ij[0]]))
        for i, j in order[:6]:
            gA, gB = grasps[i], grasps[j]
            gc, T_gA, T_tcpA_obj, rng = _grasp_in_hand(workcell, A, gA, checker, q_full, ikc, T_obj)
            if not gc.success:
                last = f"{workcell.arms[A].name} grasp: {gc.reason}"
                continue
            q = {"A": {"pregrasp": gc.q_pregrasp, "grasp": gc.q_grasp}, "B": {}}
            r = solve_ik(workcell, A, _raised(T_gA, lift), gc.q_grasp, ikc, rng)
            if not r.success:
                last = f"{workcell.arms[A].name} lift: ik"
                continue
            q["A"]["lift"] = r.q
            # the seed's handover pose: the two TCPs centred at seed_xyz, B's grasp towards B's base
            T_gB0 = gB.T_world_tcp(0.0)
            T_AB = T_tcpA_obj @ np.linalg.inv(T_obj) @ T_gB0
            seed_c = np.asarray(self.seed_xyz if self.seed_xyz is not None else (
                *(0.5 * (np.asarray(problem.cell.arms[A].base_xyz[:2]) + np.asarray(problem.cell.arms[B].base_xyz[:2]))
                  + np.array([0.45, 0.0])), 0.30), float)
            toward_B = np.asarray(problem.cell.arms[B].base_xyz[:2], float) - np.asarray(problem.cell.arms[A].base_xyz[:2])
            d = (T_gA[:3, :3] @ T_AB[:3, 3])[:2]
            th = math.atan2(toward_B[1], toward_B[0]) - math.atan2(d[1], d[0])
            T_H = np.eye(4)
            T_H[:3, :3] = rot_z(th) @ T_gA[:3, :3]
            T_H[:3, 3] = seed_c - 0.5 * (T_H[:3, :3] @ T_AB[:3, 3])
            r = solve_ik(workcell, A, T_H, q["A"]["lift"], ikc, rng)
            if not r.success:
                last = f"{workcell.arms[A].name} handover seed: ik"
                continue
            q["A"]["meet"] = r.q
            T_take = T_H @ T_AB
            rb = solve_grasp_ik(workcell, B, _raised(T_take, self.take_height), None, ikc, rng)
            if not rb.success:
                last = f"{workcell.arms[B].name} pre-take: ik"
                continue
            # B's half turn as IK chose it: the relative pose and B's grasp of the object follow from it
            R_b = workcell.tcp_pose(workcell.compose(rb.q, [B], q_full), B).rotation
            if float(R_b[:, 1] @ T_take[:3, 1]) < 0:
                T_AB = T_AB @ np.diag([-1.0, -1.0, 1.0, 1.0])
                T_take = T_H @ T_AB
            q["B"]["pretake"] = rb.q
            r = solve_ik(workcell, B, T_take, rb.q, ikc, rng)
            if not r.success:
                last = f"{workcell.arms[B].name} take: ik"
                continue
            q["B"]["take"] = r.q
            r = solve_ik(workcell, A, _raised(T_H, cfg.retreat_height), q["A"]["meet"], ikc, rng)
            if not r.success:
                last = f"{workcell.arms[A].name} separate: ik"
                continue
            q["A"]["separate"] = r.q
            T_tcpB_obj = np.linalg.inv(T_AB) @ T_tcpA_obj
            T_place = T_target @ np.linalg.inv(T_tcpB_obj)
            ok = True
            prev = q["B"]["take"]
            poses = {"preplace": _raised(T_place, cfg.carry_height), "place": T_place,
                     "retreat": _raised(T_place, cfg.retreat_height)}
            for name, T in poses.items():
                r = solve_ik(workcell, B, T, prev, ikc, rng)
                if not r.success:
                    last, ok = f"{workcell.arms[B].name} {name}: ik", False
                    break
                q["B"][name] = prev = r.q
            if not ok:
                continue
            full = workcell.compose(np.concatenate([q["A"]["meet"], q["B"]["take"]]), [A, B], q_full)
            if not checker.is_valid(full):
                last = "the hands collide at the seed's handover pose"
                continue
            return self._goal_skeleton(workcell, cfg, q_full, gA, gB, T_gA, T_AB, T_place, q, lift,
                                       {"goal": self.kind, "giver": A, "taker": B, "T_AB": T_AB, "T_handover_seed": T_H})
        return GoalSkeleton(None, reason=last)

    def _goal_skeleton(self, workcell, cfg, q_full, gA, gB, T_gA, T_AB, T_place, q, lift, info) -> GoalSkeleton:
        A, B = self.giver, self.taker
        arms = tuple(sorted((A, B)))
        homes = {k: np.asarray(workcell.spec.arms[k].home, float) for k in arms}
        rel = np.concatenate([T_AB[:3, 3], T_AB[:3, :3].reshape(-1, order="F")])
        down = np.diag([1.0, -1.0, -1.0])

        def user(ctx, what, target, fn, where="end", equality=True):
            return ConstraintSpec(ctx.name(what), ctx.arm, ctx.phase, ConstraintKind.USER, target, where, 1e-3,
                                  expression=fn, equality=equality)

        def home_path(ctx):
            return [ctx.spec(f"{ctx.phase}_at_home", ConstraintKind.JOINT_STATE, homes[ctx.arm], "path", 1e-3)]

        def per_arm(a_fn, b_fn):
            return lambda ctx: (a_fn(ctx) if ctx.arm == A else b_fn(ctx)) if ctx.arm in (A, B) else []

        def none(ctx):
            return []

        def start(ctx):
            return [ctx.spec("start", ConstraintKind.JOINT_STATE, ctx.q_start, where="start")]

        phases = [
            PhaseSpec("approach", per_arm(lambda c: [*start(c), *pose_constraints(c, "pregrasp", _raised(
                T_gA, workcell.spec.gripper.pregrasp_offset))], start)),
            PhaseSpec("descend", per_arm(lambda c: [vertical_line(c, "descend", T_gA[:3, 3])], none)),
            PhaseSpec("grasp", per_arm(lambda c: pose_constraints(c, "grasp", T_gA), none), moves=False),
            PhaseSpec("lift", per_arm(lambda c: [vertical_line(c, "lift", T_gA[:3, 3]), c.spec(
                "lift_position", ConstraintKind.TCP_POSITION, _raised(T_gA, lift)[:3, 3], tolerance=1e-3)], none)),
            PhaseSpec("meet", per_arm(
                lambda c: [c.spec("handover_axis", ConstraintKind.TCP_AXIS, down, tolerance=1e-2),
                           user(c, "handover_height", [self.height_min, self.height_max], height_window,
                                equality=False)],
                lambda c: [user(c, "pretake", [*rel, self.take_height], relative_pose),
                           user(c, "pretake_branch", [*rel, self.take_height], relative_branch, equality=False)])),
            PhaseSpec("take", per_arm(
                lambda c: [user(c, "hold", [], hold_still, "path")],
                lambda c: [user(c, "take_line", [*rel, 0.0], relative_xy, "path"),
                           user(c, "take", [*rel, 0.0], relative_pose)])),
            PhaseSpec("exchange", none, moves=False),
            PhaseSpec("give", none, moves=False),
            PhaseSpec("separate", per_arm(
                lambda c: [user(c, "separate_line", [], stay_above_start, "path"),
                           user(c, "separate", [cfg.retreat_height], rise_from_start)],
                lambda c: [user(c, "hold_object", [], hold_still, "path")])),
            PhaseSpec("transfer", per_arm(
                lambda c: [c.spec("home", ConstraintKind.JOINT_STATE, homes[A], tolerance=1e-3)],
                lambda c: pose_constraints(c, "preplace", _raised(T_place, cfg.carry_height)))),
            PhaseSpec("lower", per_arm(home_path, lambda c: [vertical_line(c, "lower", T_place[:3, 3])])),
            PhaseSpec("release", per_arm(none, lambda c: pose_constraints(c, "place", T_place)), moves=False),
            PhaseSpec("retreat", per_arm(home_path, lambda c: [vertical_line(c, "retreat", T_place[:3, 3]), c.spec(
                "retreat_position", ConstraintKind.TCP_POSITION, _raised(T_place, cfg.retreat_height)[:3, 3],
                tolerance=1e-3)])),
            PhaseSpec("home", per_arm(home_path, lambda c: [c.spec("home", ConstraintKind.JOINT_STATE, homes[B],
                                                                      tolerance=1e-3)])),
        ]
        grasps = tuple(gA if k == A else gB if k == B else None for k in range(workcell.n_arms))
        q_start = {k: q_full[workcell.arm_slice(k)] for k in arms}
        sk = Skeleton.from_action(JointAction(grasps), workcell, q_start=q_start, phases=phases)

        def wp(a_q, b_q):
            d = {A: a_q, B: b_q}
            return np.concatenate([d[k] for k in arms])

        qa, qb = q["A"], q["B"]
        waypoints = {"approach": wp(qa["pregrasp"], qb["pretake"]), "descend": wp(qa["grasp"], qb["pretake"]),
                     "lift": wp(qa["lift"], qb["pretake"]), "meet": wp(qa["meet"], qb["pretake"]),
                     "take": wp(qa["meet"], qb["take"]), "separate": wp(qa["separate"], qb["take"]),
                     "transfer": wp(homes[A], qb["preplace"]), "lower": wp(homes[A], qb["place"]),
                     "retreat": wp(homes[A], qb["retreat"]), "home": wp(homes[A], homes[B])}
        full = workcell.spec.gripper.max_opening

        def grip(a=None, b=None):
            d = {A: a, B: b}
            return tuple(d[k] for k in arms)

        gripper = {"approach": grip(grasp_opening(workcell, gA), full), "grasp": grip(a=0.0), "exchange": grip(b=0.0),
                   "give": grip(a=full), "release": grip(b=full)}
        speeds = {p: cfg.slow_speed for p in ("descend", "take", "separate", "lower", "retreat")}
        speeds.update({p: cfg.speed for p in ("approach", "lift", "meet", "transfer", "home")})
        straight = ("descend", "lift", "take", "separate", "lower", "retreat")
        return GoalSkeleton(sk, waypoints, gripper, speeds, np.concatenate([q_start[k] for k in arms]), straight, "",
                            info, workcell.spec)

    # -------------------------------------------------------------------------------- observe, score
    def observe(self, scene, phase: str) -> str:
        """Before ``separate``, ``transfer`` and ``lower``: '' if the object is up in the air between both of the
        taker's fingers (MuJoCo contacts), else what MuJoCo shows (the drop test of the module docstring)."""
        if phase not in ("separate", "transfer", "lower"):
            return ""
        m, d = scene.model, scene.data
        obj = next(o for o in scene.objects if o.id == self.object_id)
        p = scene.object_pose(scene.objects.index(obj))[:3, 3]
        if p[2] < scene.cell.table_top + self.held_height:
            return f"dropped before {phase}: the object is {1e3 * (p[2] - scene.cell.table_top):.0f} mm above the table"
        name = scene.arms[self.taker].name
        fingers = {m.body(f"{name}/panda_leftfinger").id: "left", m.body(f"{name}/panda_rightfinger").id: "right"}
        touching = set()
        for c in d.contact[: d.ncon]:
            b1, b2 = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
            if b1 == obj.body and b2 in fingers:
                touching.add(fingers[b2])
            elif b2 == obj.body and b1 in fingers:
                touching.add(fingers[b1])
        if touching != {"left", "right"}:
            return f"not held before {phase}: the taker's fingers touching it: {sorted(touching) or 'none'}"
        return ""

    def score(self, problem, result, notes=()) -> GoalScore:
        """The object's measured pose against the target, and the drop notes of :meth:`observe`."""
        o = _object(problem, self.object_id)
        s = object_score(self.object_id, result.poses[self.object_id], self.target_pose(problem), o.T_world_object,
                         self.position_tolerance, self.yaw_tolerance, self.upright_tolerance)
        lifted = all(a.lifted for a in result.arms if a.object_id == self.object_id)
        return combine(self.kind, [s], lifted, len(result.collisions), "; ".join(n for n in notes if n))
