"""Wall pushes: a non-prehensile action for a long object that lies flush against a bin wall.

A parallel-jaw hand coming from above cannot take such an object across its long axis: one finger would
have to go between the object and the wall. The push moves it off the wall instead. The closed fingers
come down on free floor just beyond one end of the object, at the object's inner edge, and move back along
it and away from the wall (``turn`` off the wall's direction): they press the end face, and with it and
their friction on it drive the object along and off the wall. In the simulator a knife flush against the
-x wall ends with its centre 5.5 cm farther from the wall, turned 4 degrees, after the default 14 cm push at
25 degrees, and is picked in the next round; a screwdriver or an adjustable wrench turns a few degrees and
stays by the wall (README). The next round's grasps find the object there (the segment grasps along the
whole object, :func:`~lgp_binpick.perception.proposals.segment_grasps`, or the oracle's).

In LGP terms this is a second action kind with its own skeleton: ``approach`` (planned, to above the
start), ``descend`` (straight down to the push height), ``push`` (straight, slow, in the table plane),
``lift`` and ``retreat`` (planned, home). :func:`wall_pushes` finds candidates in a depth image;
:func:`plan_wall_push` plans one for one arm. The pipeline uses them in rounds where no grasp gives an
action (``PipelineConfig.task.wall_push``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lgp_binpick.cell import BinSpec
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.types import Grasp, JointAction, MotionSegment, RoundPlan

#: The phases of a push round, in order.
PUSH_PHASES = ("approach", "descend", "push", "lift", "retreat")


@dataclass(frozen=True)
class WallPush:
    """One push of an object's end along a wall.

    Attributes:
        start: (x, y) [m] where the closed fingers' centre comes down (beyond the object's end).
        direction: unit (x, y) of the push in the table plane.
        length: how far the fingers move [m].
        height: TCP height during the push [m].
        yaw: closing direction of the fingers about the vertical [rad] (along the wall).
        wall: the bin wall the object lies against (``wall_xneg`` ...).
        label: the depth-image region of the object (:func:`~lgp_binpick.perception.proposals.object_segments`).
    """

    start: tuple[float, float]
    direction: tuple[float, float]
    length: float
    height: float
    yaw: float
    wall: str
    label: int

    def tcp_poses(self, lift: float, n_push: int = 4) -> list[np.ndarray]:
        """TCP poses (4, 4) of the push: above the start, at the start, ``n_push`` steps along the push,
        above its end (``lift`` [m] over the push height)."""
        s, d = np.asarray(self.start, float), np.asarray(self.direction, float)
        pts = [(s, self.height + lift), (s, self.height)]
        pts += [(s + d * self.length * (i / n_push), self.height) for i in range(1, n_push + 1)]
        pts.append((s + d * self.length, self.height + lift))
        return [Grasp(np.array([p[0], p[1], z]), self.yaw, 0.0).T_world_tcp() for p, z in pts]


def _walls(bin_spec: BinSpec) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Each bin wall's inner face as (a point on it, its inward unit normal), in the table plane; none for an
    area of the flat table (wall height 0)."""
    cx, cy = bin_spec.center
    lx, ly, h = bin_spec.inner_size
    if h <= 0:
        return {}
    return {
        "wall_xneg": (np.array([cx - lx / 2, cy]), np.array([1.0, 0.0])),
        "wall_xpos": (np.array([cx + lx / 2, cy]), np.array([-1.0, 0.0])),
        "wall_yneg": (np.array([cx, cy - ly / 2]), np.array([0.0, 1.0])),
        "wall_ypos": (np.array([cx, cy + ly / 2]), np.array([0.0, -1.0])),
    }


def wall_pushes(points: np.ndarray, labels: np.ndarray, bin_spec: BinSpec, floor_z: float, height: float,
                flush: float = 0.015, max_angle: float = math.radians(15), min_length: float = 0.08,
                clear: float = 0.025, free_radius: float = 0.015, free_above: float = 0.005,
                margin: float = 0.02, length: float = 0.14, turn: float = math.radians(25),
                min_pixels: int = 20) -> list[WallPush]:
    """Pushes for the objects a depth image shows lying along a bin wall.

    A region of ``labels`` (at least ``min_pixels`` pixels) qualifies where its long axis (the principal
    axis of its points in the table plane) is within ``max_angle`` [rad] of a wall's direction, it is at
    least ``min_length`` [m] long, and its nearest point is within ``flush`` [m] of the wall's inner face.
    For each of its two ends, the push starts ``clear`` [m] beyond the end, at the region's inner edge
    near that end (its farthest point from the wall within 2 cm of the end), where the image sees free
    floor (no point more than ``free_above`` [m] over ``floor_z``) within ``free_radius`` [m] and which lies
    ``margin`` [m] inside the bin's other walls; it runs ``length`` [m] back along the object, ``turn``
    [rad] away from the wall, at TCP height ``height`` [m]. Longest regions first.

    Raises:
        InvalidInputError: ``points`` not (H, W, 3) or ``labels`` not of its (H, W); a length, margin or
            angle out of range.
    """
    points, labels = np.asarray(points, float), np.asarray(labels)
    if points.ndim != 3 or points.shape[2] != 3 or labels.shape != points.shape[:2]:
        raise InvalidInputError(f"wall_pushes needs points (H, W, 3) and labels (H, W) of one image, got "
                                f"points {points.shape} and labels {labels.shape}")
    if not (flush >= 0 and min_length > 0 and clear > 0 and free_radius >= 0 and length > 0 and margin >= 0):
        raise InvalidInputError(f"wall_pushes needs flush, free_radius, margin >= 0 and min_length, clear, length > 0 "
                                f"[m], got {flush}, {free_radius}, {margin}, {min_length}, {clear}, {length}")
    if not (0 <= max_angle < math.pi / 2 and 0 < turn < math.pi / 2):
        raise InvalidInputError(f"wall_pushes needs 0 <= max_angle < pi/2 and 0 < turn < pi/2 [rad], got "
                                f"{max_angle}, {turn}")
    flat = points.reshape(-1, 3)
    finite = np.all(np.isfinite(flat), axis=1)
    x0, x1, y0, y1 = bin_spec.floor_bounds(0.003)
    inside = bin_spec.floor_bounds(margin)  # where a push may start
    inner = (flat[:, 0] > x0) & (flat[:, 0] < x1) & (flat[:, 1] > y0) & (flat[:, 1] < y1)
    # everything inside the bin that is not free floor (the walls' tops are outside the inner faces)
    high = flat[finite & inner & (flat[:, 2] > floor_z + free_above), :2]
    walls = _walls(bin_spec)
    found = []
    for lab in range(1, int(labels.max()) + 1 if labels.size else 1):
        rows, cols = np.nonzero(labels == lab)
        if len(rows) < min_pixels:
            continue
        xy = points[rows, cols, :2]
        c = xy.mean(axis=0)
        _, vecs = np.linalg.eigh(np.cov((xy - c).T))
        e1 = vecs[:, 1]
        for name, (f, n) in walls.items():
            if abs(float(e1 @ n)) > math.sin(max_angle):
                continue
            d = (xy - f) @ n  # distance of each point from the wall's face
            if float(d.min()) > flush:
                continue
            t = np.array([-n[1], n[0]])  # along the wall
            s = xy @ t
            if float(s.max() - s.min()) < min_length:
                continue
            for sign in (1.0, -1.0):
                te = sign * t
                se = sign * s
                end = float(se.max())
                d_in = float(d[se >= end - 0.02].max())
                start = f + n * d_in + te * (end + clear - float(f @ te))
                if not (inside[0] <= start[0] <= inside[1] and inside[2] <= start[1] <= inside[3]):
                    continue
                if len(high) and float(np.min(np.linalg.norm(high - start, axis=1))) < free_radius:
                    continue
                direction = -te * math.cos(turn) + n * math.sin(turn)
                yaw = math.atan2(te[1], te[0])
                found.append((float(s.max() - s.min()),
                              WallPush((float(start[0]), float(start[1])), (float(direction[0]), float(direction[1])),
                                       float(length), float(height), yaw, name, lab)))
    found.sort(key=lambda x: -x[0])
    return [p for _, p in found]


@dataclass(frozen=True)
class PushPlan:
    """A planned push: the round to execute, or why there is none.

    Attributes:
        success: whether ``plan`` is set.
        plan: segments :data:`PUSH_PHASES` of the one arm (its action: a zero-width grasp at the push's
            start, no object), or None.
        reason: why it failed (``ik``, ``collision_<phase>``, ``planner_<phase>``; '' on success).
    """

    success: bool
    plan: RoundPlan | None = None
    reason: str = ""


def plan_wall_push(planner, arm: int, push: WallPush, rng: np.random.Generator, lift: float = 0.10,
                   push_speed: float = 0.1) -> PushPlan:
    """Plan ``push`` for ``arm`` with the pipeline's round planner (its workcell, checker, sampler, speed):
    IK of each TCP pose of :meth:`WallPush.tcp_poses` in a chain from home, the fingers closed; the
    descend, push and lift motions straight in joint space and collision-free (the arm against the
    environment and the other arms at home); approach and retreat straight where free, else sampled.
    The push moves at ``push_speed`` times the limits."""
    from lgp_binpick.kinematics import IKConfig, solve_grasp_ik, solve_ik
    from lgp_binpick.motion.linear import min_jerk_segment, path_trajectory
    from lgp_binpick.motion.sampling import PlannerConfig

    w, chk = planner.workcell, planner.checker
    home = w.arm(arm).home
    poses = push.tcp_poses(lift)
    ikc = IKConfig(restarts=3)
    first = solve_grasp_ik(w, arm, poses[0], home, ikc, rng)
    if not first.success:
        return PushPlan(False, reason="ik")
    R = w.tcp_pose(w.compose(first.q, [arm]), arm).rotation  # keep the yaw branch along the chain
    qs = [first.q]
    for T in poses[1:]:
        T = np.array(T)
        T[:3, :3] = R
        r = solve_ik(w, arm, T, qs[-1], ikc, rng)
        if not r.success:
            return PushPlan(False, reason="ik")
        qs.append(r.q)
    before = w.gripper_opening(arm)
    w.set_gripper(arm, 0.0)
    try:
        full = [w.compose(q, [arm]) for q in qs]
        for i, q in enumerate(full):
            if not chk.is_valid(q):
                return PushPlan(False, reason=f"collision_{'approach' if i == 0 else 'push'}")
        for a, b in zip(full[1:], full[2:], strict=False):
            if not chk.motion_valid(a, b, planner.resolution):
                return PushPlan(False, reason="collision_push")
        q_home = w.compose(home, [arm])
        paths = {}
        for name, a, b in (("approach", home, qs[0]), ("retreat", qs[-1], home)):
            qa, qb = w.compose(a, [arm]), w.compose(b, [arm])
            if chk.motion_valid(qa, qb, planner.resolution):
                continue
            if planner.sampler is None:
                return PushPlan(False, reason=f"collision_{name}")
            r = planner.sampler.plan(a, b, (arm,), q_home, PlannerConfig(max_checks=planner.sampling_checks,
                                                                         time_limit=planner.sampling_time_limit, seed=len(paths)))
            planner.capped += r.capped
            if not r.success:
                return PushPlan(False, reason=f"planner_{name}")
            paths[name] = np.asarray(r.path.q)
    finally:
        w.set_gripper(arm, before)
    idx = w.arm_indices([arm])
    vmax, amax = planner.speed * w.velocity_limit[idx], planner.speed * w.acceleration_limit[idx]

    def move(name, a, b):
        if name in paths:
            return path_trajectory(paths[name], vmax, amax, arms=(arm,))
        return min_jerk_segment(a, b, vmax, amax, arms=(arm,))

    segs = [
        MotionSegment("approach", move("approach", home, qs[0]), (0.0,)),
        MotionSegment("descend", move("descend", qs[0], qs[1])),
        MotionSegment("push", path_trajectory(np.array(qs[1:-1]), vmax * push_speed / planner.speed,
                                              amax * push_speed / planner.speed, arms=(arm,))),
        MotionSegment("lift", move("lift", qs[-2], qs[-1])),
        MotionSegment("retreat", move("retreat", qs[-1], home)),
    ]
    grasps = [None] * w.n_arms
    grasps[arm] = Grasp(np.array([push.start[0], push.start[1], push.height]), push.yaw, 0.0)
    return PushPlan(True, RoundPlan(JointAction(tuple(grasps)), tuple(segs)))
