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
    """Stay at ``q`` [rad] for ``duration`` [s]."""
    q = np.asarray(q, float)
    z = np.zeros((2, q.size))
    return JointTrajectory(tuple(arms), np.array([0.0, duration]), np.vstack([q, q]), z, z)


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
        open_margin: pre-grasp opening = grasp width + this [m] (capped at the hand's maximum).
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
            open=min(cell.gripper.max_opening, g.width + cfg.open_margin),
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


def collision_width(
    scene, grasp: Grasp, reach: float = 0.04, heights: Sequence[float] = (-0.006, 0.0, 0.006)
) -> float:
    """Distance between the first collision surfaces the two fingers meet when closing on ``grasp`` [m].

    Rays are cast in the MuJoCo scene (colliding geoms of objects: stand-in parts and convex pieces) from
    ``reach`` [m] outside the grasp point on either side, along the closing direction towards it, at TCP
    heights offset by ``heights`` [m] (the finger pads' span). The result is the opening the fingers
    need to pass around whatever they will touch first (``inf`` if a finger would start inside something).
    A grasp sampled on a mesh's visual surface may need more than its nominal width, because convex
    pieces can bridge gaps (e.g. between the YCB clamp's handles).
    """
    import mujoco

    from lgp_binpick.sim.scene import GROUP_MESH_COLLISION, GROUP_PARTS

    groups = np.zeros(6, np.uint8)
    groups[[GROUP_PARTS, GROUP_MESH_COLLISION]] = 1
    c = grasp.rotation[:, 1]
    geomid = np.zeros(1, np.int32)
    gaps = []
    for dz in heights:
        p = grasp.position + np.array([0.0, 0.0, dz])
        half = []
        for sgn in (1.0, -1.0):
            start = p + sgn * reach * c
            d = mujoco.mj_ray(scene.model, scene.data, start, -sgn * c, groups, 0, -1, geomid)
            if d < 0 or d > reach:  # nothing on this side up to the grasp point
                half.append(0.0)
            elif d < 1e-4:
                return float("inf")
            else:
                half.append(reach - d)
        gaps.append(half[0] + half[1])
    return float(max(gaps))


def choose_grasp(
    scene, grasps: Sequence[Grasp], max_width: float | None = None, tolerance: float = 0.006
) -> tuple[Grasp, float] | None:
    """The grasp of ``grasps`` most likely to hold in physics, and the opening it needs [m].

    Prefers grasps whose :func:`collision_width` agrees with their nominal width within ``tolerance``
    [m] (the collision shape is faithful there), then the highest grasp point (thickest part); falls back
    to the narrowest collision width. None if no grasp fits in the open hand.
    """
    max_w = (scene.cell.gripper.max_opening - 0.015) if max_width is None else max_width
    cand = [(g, collision_width(scene, g)) for g in grasps]
    cand = [(g, w) for g, w in cand if w < max_w]
    if not cand:
        return None
    good = [(g, w) for g, w in cand if abs(w - g.width) < tolerance]
    if good:
        return max(good, key=lambda gw: gw[0].position[2] + gw[1])
    return min(cand, key=lambda gw: gw[1])
