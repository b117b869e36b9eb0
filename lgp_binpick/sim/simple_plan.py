"""A simple pick round from IK and quintic joint interpolation (for tests, examples and benchmarks).

This is *not* a planner: it checks no collisions and optimises nothing. It turns one grasp per arm into a
:class:`~lgp_binpick.types.RoundPlan` whose segments follow :data:`~lgp_binpick.types.PICK_PHASES`:

approach (start -> pre-grasp), descend (-> grasp), grasp (hold, close), lift (-> grasp raised by
``lift_height``), transfer (-> above the arm's drop zone), place (hold, open), retreat (-> start).

Each segment is a quintic (minimum-jerk) joint interpolation ``q(s) = q0 + (q1 - q0)(10 s^3 - 15 s^4 +
6 s^5)``, ``s = t / T``, with zero velocity and acceleration at both ends; the duration ``T`` keeps the
peak velocity ``1.875 |q1 - q0| / T`` under ``speed_scale`` times each joint's velocity limit. All arms of
a segment share its duration.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.kinematics import IKConfig, grasp_configurations, solve_ik
from lgp_binpick.types import Grasp, JointAction, JointTrajectory, MotionSegment, RoundPlan
from lgp_binpick.workcell import Workcell

#: Distance from the TCP down to the bottom of the Panda's finger pads [m] (URDF: pad centre 0.10365 m
#: below the hand frame, half-height 0.00925 m; the TCP at 0.1034 m).
FINGERTIP_BELOW_TCP = 0.0095


def quintic(
    q0, q1, duration: float, n: int = 50, arms: Sequence[int] = (0,), t0: float = 0.0
) -> JointTrajectory:
    """Rest-to-rest minimum-jerk trajectory from ``q0`` to ``q1`` [rad] in ``duration`` [s], ``n`` samples."""
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    if duration <= 0 or n < 2:
        raise InvalidInputError(f"quintic needs duration > 0 and n >= 2, got {duration}, {n}")
    t = np.linspace(0.0, duration, n)
    s = t / duration
    p = 10 * s**3 - 15 * s**4 + 6 * s**5
    dp = (30 * s**2 - 60 * s**3 + 30 * s**4) / duration
    ddp = (60 * s - 180 * s**2 + 120 * s**3) / duration**2
    dq = q1 - q0
    return JointTrajectory(tuple(arms), t, q0 + p[:, None] * dq, dp[:, None] * dq, ddp[:, None] * dq)


def hold(q, duration: float, arms: Sequence[int] = (0,)) -> JointTrajectory:
    """Stay at ``q`` [rad] for ``duration`` [s] (:meth:`~lgp_binpick.types.JointTrajectory.hold`)."""
    return JointTrajectory.hold(q, duration, arms)


def quintic_duration(
    workcell: Workcell, arms: Sequence[int], q0, q1, speed_scale: float = 0.5, min_duration: float = 0.4
) -> float:
    """Shortest quintic duration [s] whose peak joint speed stays under ``speed_scale`` x the limits."""
    vmax = workcell.velocity_limit[workcell.arm_indices(arms)] * speed_scale
    return float(max(min_duration, np.max(1.875 * np.abs(np.asarray(q1) - np.asarray(q0)) / vmax)))


@dataclass(frozen=True)
class SimplePlanConfig:
    """Settings of :func:`simple_pick_round`.

    Attributes:
        speed_scale: fraction of the joint velocity limits at the peak of each quintic [-].
        grasp_time: hold while the fingers close or open [s].
        lift_height: TCP rise after grasping [m] (default: the cell's ``gripper.lift_height``).
        open_margin: pre-grasp opening = grasp width + this [m] (capped at the hand's maximum), for a grasp
            without its own :attr:`~lgp_binpick.types.Grasp.opening`.
        fingertip_clearance: lowest TCP height is table top + fingertip depth + this [m].
        samples: samples per segment.
    """

    speed_scale: float = 0.5
    grasp_time: float = 0.5
    lift_height: float | None = None
    open_margin: float = 0.03
    fingertip_clearance: float = 0.002
    samples: int = 40


@dataclass(frozen=True)
class SimplePlanResult:
    """A pick round, or why there is none.

    Attributes:
        success: IK found every configuration.
        plan: the round (None on failure).
        reason: e.g. ``"a0: ik_grasp"`` ('' on success).
    """

    success: bool
    plan: RoundPlan | None
    reason: str = ""


def _segment(workcell, phase, arms, qa, qb, cfg, gripper=None) -> MotionSegment:
    qa, qb = np.concatenate(qa), np.concatenate(qb)
    T = quintic_duration(workcell, arms, qa, qb, cfg.speed_scale)
    return MotionSegment(phase, quintic(qa, qb, T, cfg.samples, arms), tuple(gripper) if gripper else ())


def simple_pick_round(
    workcell: Workcell,
    grasps: Mapping[int, Grasp],
    q_start=None,
    config: SimplePlanConfig | None = None,
    rng: np.random.Generator | None = None,
    widths: Mapping[int, float] | None = None,
) -> SimplePlanResult:
    """One pick round of the arms in ``grasps`` (arm -> grasp), from ``q_start`` (full; home by default).

    ``widths`` (arm -> [m]) overrides the grasps' widths for the pre-grasp opening, e.g. with
    :func:`collision_width`.
    """
    cfg = config or SimplePlanConfig()
    cell = workcell.spec
    cell.require("drop_zone", "sim.simple_plan.simple_pick_round (it releases over the arm's drop zone)")
    arms = tuple(sorted(int(k) for k in grasps))
    if not arms:
        raise InvalidInputError("simple_pick_round needs at least one arm with a grasp")
    q_start = workcell.q_home if q_start is None else workcell.check_q(q_start, "start configuration")
    lift = cell.gripper.lift_height if cfg.lift_height is None else cfg.lift_height
    z_min = cell.table_top + FINGERTIP_BELOW_TCP + cfg.fingertip_clearance
    ikc = IKConfig(restarts=3)
    rng = rng or np.random.default_rng(0)
    per = {}
    for k in arms:
        g = grasps[k]
        if g.position[2] < z_min:  # keep the finger pads off the table
            g = Grasp(
                np.array([g.position[0], g.position[1], z_min]),
                g.yaw,
                g.width,
                g.approach,
                g.quality,
                g.object_id,
                g.pixel,
            )
        gc = grasp_configurations(workcell, k, g, rng=rng, config=ikc)
        if not gc.success:
            return SimplePlanResult(False, None, f"{workcell.arms[k].name}: {gc.reason}")
        T_g = workcell.tcp_pose(workcell.compose(gc.q_grasp, [k]), k).homogeneous
        T_lift = T_g.copy()
        T_lift[2, 3] += lift
        r_lift = solve_ik(workcell, k, T_lift, gc.q_grasp, ikc, rng)
        if not r_lift.success:
            return SimplePlanResult(False, None, f"{workcell.arms[k].name}: ik_lift")
        dz = cell.arms[k].drop_zone
        T_drop = T_lift.copy()
        T_drop[:3, 3] = [dz.center[0], dz.center[1], max(cell.gripper.transfer_height, T_lift[2, 3])]
        r_drop = solve_ik(workcell, k, T_drop, r_lift.q, ikc, rng)
        if not r_drop.success:
            return SimplePlanResult(False, None, f"{workcell.arms[k].name}: ik_drop")
        per[k] = dict(
            start=q_start[workcell.arm_slice(k)],
            pre=gc.q_pregrasp,
            grasp=gc.q_grasp,
            lift=r_lift.q,
            drop=r_drop.q,
            open=min(cell.gripper.max_opening, g.width + cfg.open_margin if g.opening is None else g.opening),
        )
    seq = ("start", "pre", "grasp", "lift", "drop")

    def qs(key):
        return [per[k][key] for k in arms]

    segs = [
        _segment(workcell, "approach", arms, qs(seq[0]), qs(seq[1]), cfg, [per[k]["open"] for k in arms]),
        _segment(workcell, "descend", arms, qs("pre"), qs("grasp"), cfg),
    ]
    segs.append(
        MotionSegment(
            "grasp", hold(np.concatenate(qs("grasp")), cfg.grasp_time, arms), tuple(0.0 for _ in arms)
        )
    )
    segs.append(_segment(workcell, "lift", arms, qs("grasp"), qs("lift"), cfg))
    segs.append(_segment(workcell, "transfer", arms, qs("lift"), qs("drop"), cfg))
    segs.append(
        MotionSegment(
            "place",
            hold(np.concatenate(qs("drop")), cfg.grasp_time, arms),
            tuple(cell.gripper.max_opening for _ in arms),
        )
    )
    segs.append(_segment(workcell, "retreat", arms, qs("drop"), qs("start"), cfg))
    action = JointAction(tuple(grasps.get(k) for k in range(workcell.n_arms)))
    return SimplePlanResult(True, RoundPlan(action, tuple(segs)))


@dataclass(frozen=True)
class GraspProbe:
    """What the fingers would meet when closing on a grasp (from :func:`probe_grasp`).

    Attributes:
        width: distance between the first collision surfaces met by the two fingers [m] (``inf`` if a
            finger would start inside something).
        contact_rays: per finger, how many of the pad's probe rays end on a surface (a proxy for the
            contact patch: more is a firmer grip); the smaller of the two.
        rays: probe rays per finger.
        blocked: a finger pad, descending open from the pre-grasp, would land on something (another
            object, the bin wall, the table) before reaching the grasp depth.
    """

    width: float
    contact_rays: int
    rays: int
    blocked: bool = False


def probe_grasp(
    scene,
    grasp: Grasp,
    reach: float = 0.04,
    heights: Sequence[float] = (-0.008, -0.004, 0.0, 0.004, 0.008),
    lateral: Sequence[float] = (-0.008, 0.0, 0.008),
    open_margin: float = 0.03,
) -> GraspProbe:
    """Cast the finger pads' closing motion as rays in the MuJoCo scene.

    Rays (against colliding object geoms: stand-in parts and convex pieces) start ``reach`` [m] (half the
    open hand) outside the grasp point on either side and run along the closing direction towards it, on
    a grid over the pad face: TCP heights offset by ``heights`` [m] and sideways (TCP x) by ``lateral``
    [m]. A grasp sampled on a mesh's visual surface may need more than its nominal width, because convex
    pieces can bridge gaps (e.g. between the YCB clamp's handles).
    """
    import mujoco

    from lgp_binpick.sim.scene import GROUP_MESH_COLLISION, GROUP_PARTS

    groups = np.zeros(6, np.uint8)
    groups[[GROUP_PARTS, GROUP_MESH_COLLISION]] = 1
    R = grasp.rotation
    c, x = R[:, 1], R[:, 0]
    geomid = np.zeros(1, np.int32)
    sides = [0.0, 0.0]
    hits = [0, 0]
    n = len(heights) * len(lateral)
    for dz in heights:
        for dx in lateral:
            p = grasp.position + np.array([0.0, 0.0, dz]) + dx * x
            for i, sgn in enumerate((1.0, -1.0)):
                start = p + sgn * reach * c
                d = mujoco.mj_ray(scene.model, scene.data, start, -sgn * c, groups, 0, -1, geomid)
                if 0 <= d < 1e-4:
                    return GraspProbe(float("inf"), 0, n)
                if 0 <= d <= reach:
                    sides[i] = max(sides[i], reach - d)
                    hits[i] += 1
    width = float(sides[0] + sides[1])
    # the open fingers' way down: rays from the pre-grasp height to the pad bottoms, at the pad centres
    opening = min(scene.cell.gripper.max_opening, width + open_margin)
    down = np.array([0.0, 0.0, -1.0])
    all_groups = np.ones(6, np.uint8)
    all_groups[2] = 0  # mesh visuals do not collide
    blocked = False
    top = scene.cell.gripper.pregrasp_offset
    # the TCP height the fingers go down to: as in simple_pick_round, finger pads kept off the table
    z_tcp = max(
        float(grasp.position[2]),
        scene.cell.table_top + FINGERTIP_BELOW_TCP + SimplePlanConfig.fingertip_clearance,
    )
    for sgn in (1.0, -1.0):
        for dx in lateral:
            for dc in (0.0005, 0.0076, 0.0147):  # across the pad's depth (15.2 mm from its inner face)
                pad = grasp.position + sgn * (opening / 2 + dc) * c + dx * x
                pad[2] = z_tcp
                start = pad + np.array([0.0, 0.0, top])
                d = mujoco.mj_ray(scene.model, scene.data, start, down, all_groups, 1, -1, geomid)
                if 0 <= d < top + FINGERTIP_BELOW_TCP - 0.001:
                    blocked = True
    return GraspProbe(width, min(hits), n, blocked)


def collision_width(scene, grasp: Grasp, **kwargs) -> float:
    """The opening [m] the fingers need to pass around what they meet first (:func:`probe_grasp`)."""
    return probe_grasp(scene, grasp, **kwargs).width


def choose_grasp(
    scene,
    grasps: Sequence[Grasp],
    max_width: float | None = None,
    tolerance: float = 0.0035,
    rel_tolerance: float = 0.2,
) -> tuple[Grasp, float] | None:
    """The grasp of ``grasps`` most likely to hold in physics, and the opening it needs [m].

    Keeps grasps that fit in the open hand (probe width below ``max_width`` [m], default the hand's
    opening less 5 mm) and whose fingers can get down to them (not :attr:`GraspProbe.blocked`); prefers those whose probe width agrees with their nominal width ``w0`` within
    ``tolerance + rel_tolerance w0`` [m] (the collision shape is faithful there); among them maximises
    ``z + w - 0.02 d``: a high grasp point (thick part, ``z`` [m]), a wide one (``w`` probe width [m]) and
    one near the object's centre of mass (``d`` [m] in the table plane, the pose of the object's frame
    when ``object_id`` is set). Without such grasps, the narrowest probe width. None if no grasp fits.
    """
    max_w = (scene.cell.gripper.max_opening - 0.005) if max_width is None else max_width
    com = {o.id: scene.object_pose(i)[:3, 3] for i, o in enumerate(scene.objects)}
    cand = []
    for g in grasps:
        pr = probe_grasp(scene, g)
        if pr.width < max_w and pr.contact_rays > 0 and not pr.blocked:
            dist = float(np.linalg.norm(g.position[:2] - com[g.object_id][:2])) if g.object_id in com else 0.0
            cand.append((g, pr, dist))
    if not cand:
        return None
    good = [c for c in cand if abs(c[1].width - c[0].width) <= tolerance + rel_tolerance * c[0].width]
    if not good:
        g, pr, _ = min(cand, key=lambda c: c[1].width)
        return g, pr.width
    g, pr, _ = max(good, key=lambda c: c[0].position[2] + c[1].width - 0.02 * c[2])
    return g, pr.width
