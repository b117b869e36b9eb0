"""The lift's direction from the depth image: away from the bin walls the grasped object lies against.

An object lying within a few millimetres of a bin wall when the fingers close rubs the wall as it rises: it
swings in the grasp as it leaves the floor (7-34 degrees about the closing axis, measured on ``panda_tri``
``centred`` seeds 0-9, the TCP itself within 1 mm of the vertical), and its end swings into the wall
(docs/cells.md, "The lift"). :func:`lift_direction` tilts such a grasp's lift away from those walls, by the
cell's ``gripper.lift_shift`` [m] over its ``gripper.lift_height`` [m]; the grasp carries it
(:attr:`~lgp_binpick.types.Grasp.lift_direction`), and the task level, the skeleton and the round optimiser
follow it (:func:`~lgp_binpick.skeleton.lift_displacement`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from lgp_binpick.cell import BinSpec, CameraSpec, GripperSpec
from lgp_binpick.perception.proposals import region_points, seen_region
from lgp_binpick.pinhole import project
from lgp_binpick.types import Grasp

#: Largest height step between neighbouring pixels of one object's region [m] (``seen_region``'s ``step``): twice
#: the grasp proposals' 6 mm, so that a knife's handle and blade are one object (``tests/integration/test_sim_lift.py``:
#: at 6 mm its knife, held by the handle, is seen ending 12 cm from the wall its blade touches; seed 0 of
#: ``panda_tri`` ``centred``, round 6: an object held 0.15 m from the wall it lay against, seen 113 mm from it at
#: 6 mm and 3 mm at 12 mm). A screwdriver held by its handle, its shaft 26 mm lower, is not followed even so
#: (:func:`follow_axis`, ``gripper.lift_follow``, follows it on along the handle's axis).
REGION_STEP = 0.012


#: Height over the floor above which :func:`follow_axis` takes a pixel as an object's [m]: below ``seen_region``'s
#: 3 mm, so that a knife's blade (3 mm thick, lying flat) is followed (the simulated camera has no depth noise).
FOLLOW_ABOVE = 0.001
#: :func:`follow_axis`'s step along the axis [m] (about a pixel at the bin floor) and the longest run of floor
#: pixels it steps over [m].
FOLLOW_STEP = 0.002
FOLLOW_GAP = 0.004


def follow_axis(xy: np.ndarray, points: np.ndarray, camera: CameraSpec, floor_z: float, centre: np.ndarray,
                reach: float, length: float, inside: tuple[float, float, float, float] | None = None) -> np.ndarray:
    """The seen points (m, 2) [m] that continue an object's seen region ``xy`` (n, 2) [m] along its long axis.

    From either end of the region along its principal axis ``a`` (the first right singular vector of the
    centred points), the image is read every :data:`FOLLOW_STEP` at ``floor_z`` + ``t a``, ``t`` up to
    ``length`` [m]: the pixel's seen point is kept while it lies more than :data:`FOLLOW_ABOVE` over ``floor_z``,
    within ``reach`` [m] of ``centre`` (2,) in the table plane and within ``inside`` (x_min, x_max, y_min, y_max)
    [m] if given; the walk ends after :data:`FOLLOW_GAP` of floor or outside those bounds. A part of the object
    lower than the region's height step (a knife's blade, a screwdriver's shaft) lies along the handle the
    region stops at. ``points``: (H, W, 3) world points of the depth image [m]. Empty for ``length`` 0 or fewer
    than 3 points."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    if length <= 0.0 or len(xy) < 3:
        return np.zeros((0, 2))
    c = xy.mean(axis=0)
    a = np.linalg.svd(xy - c, full_matrices=False)[2][0]
    s = (xy - c) @ a
    h, w = points.shape[:2]
    out = []
    for sign, s_end in ((1.0, float(s.max())), (-1.0, float(s.min()))):
        miss = 0.0
        for t in np.arange(FOLLOW_STEP, length + 1e-9, FOLLOW_STEP):
            q = c + a * (s_end + sign * t)
            if np.linalg.norm(q - centre) > reach or (inside is not None and not (
                    inside[0] <= q[0] <= inside[1] and inside[2] <= q[1] <= inside[3])):
                break
            r, col, _ = project(camera, np.array([q[0], q[1], floor_z]))
            ri, ci = int(round(float(r))), int(round(float(col)))
            P = points[ri, ci] if (0 <= ri < h and 0 <= ci < w) else None
            if P is None or not np.isfinite(P).all() or P[2] <= floor_z + FOLLOW_ABOVE:
                miss += FOLLOW_STEP
                if miss > FOLLOW_GAP:
                    break
                continue
            miss = 0.0
            out.append(P[:2])
    return np.asarray(out, float).reshape(-1, 2)


def wall_gaps(xy: np.ndarray, bin_spec: BinSpec) -> dict[str, tuple[float, np.ndarray]]:
    """Per bin wall (``wall_xneg``, ``wall_xpos``, ``wall_yneg``, ``wall_ypos``), the smallest distance of the
    points ``xy`` (n, 2) [m] from its inner face [m] and the face's inward unit normal (2,); empty for a bin
    without walls or no points."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    if bin_spec.inner_size[2] <= 0.0 or not len(xy):
        return {}
    x0, x1, y0, y1 = bin_spec.floor_bounds()  # the walls' inner faces
    return {
        "wall_xneg": (float((xy[:, 0] - x0).min()), np.array([1.0, 0.0])),
        "wall_xpos": (float((x1 - xy[:, 0]).min()), np.array([-1.0, 0.0])),
        "wall_yneg": (float((xy[:, 1] - y0).min()), np.array([0.0, 1.0])),
        "wall_ypos": (float((y1 - xy[:, 1]).min()), np.array([0.0, -1.0])),
    }


def away_from_walls(xy: np.ndarray, bin_spec: BinSpec, gripper: GripperSpec) -> np.ndarray | None:
    """The lift direction (3,) of an object whose points are ``xy`` (n, 2) [m]: with ``u`` the unit sum of the
    inward normals of the walls those points come within ``gripper.lift_gap`` [m] of,
    ``(lift_shift u, lift_height)`` normalised; None (straight up) where no wall is that close, or with
    ``lift_shift`` 0."""
    if gripper.lift_shift <= 0.0:
        return None
    u = np.zeros(2)
    for gap, n in wall_gaps(xy, bin_spec).values():
        if gap <= gripper.lift_gap:
            u += n
    norm = float(np.linalg.norm(u))
    if norm < 1e-9:  # no wall near, or two opposite ones
        return None
    d = np.array([*(gripper.lift_shift * u / norm), gripper.lift_height])
    return d / np.linalg.norm(d)


def lift_direction(grasp: Grasp, points: np.ndarray, camera: CameraSpec, floor_z: float, bin_spec: BinSpec,
                   gripper: GripperSpec, inside: tuple[float, float, float, float] | None = None) -> Grasp:
    """``grasp`` with its ``lift_direction`` set away from the bin walls the depth image shows its object
    against (:func:`away_from_walls` of the object's :func:`~lgp_binpick.perception.proposals.seen_region`,
    followed up to ``gripper.lift_reach`` [m] from the grasp, over height steps up to :data:`REGION_STEP`, and
    with ``gripper.lift_follow`` > 0 beyond its ends along its long axis, :func:`follow_axis`); ``grasp`` itself where the image shows none, the
    grasp's pixel is on no object, or ``gripper.lift_shift`` is 0. ``points``: (H, W, 3) world points of the
    depth image [m]; ``inside``: the bin floor's bounds (x_min, x_max, y_min, y_max) [m] the region is kept in
    (objects lying against a wall of about their height would merge through it)."""
    if gripper.lift_shift <= 0.0:
        return grasp
    reg = seen_region(grasp, points, camera, floor_z, reach=gripper.lift_reach, step=REGION_STEP, inside=inside)
    if reg is None:
        return grasp
    xy = region_points(reg, points)[:, :2]
    if gripper.lift_follow > 0.0:
        xy = np.concatenate([xy, follow_axis(xy, points, camera, floor_z, np.asarray(grasp.position, float)[:2],
                                             gripper.lift_reach, gripper.lift_follow, inside)])
    d = away_from_walls(xy, bin_spec, gripper)
    if d is None:
        return grasp
    return replace(grasp, lift_direction=d)
