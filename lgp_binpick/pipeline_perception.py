"""GR-ConvNet grasp proposals for the pipeline (the shipped checkpoint on the cell's overhead camera).

The network gives a grasp centre, angle and width per peak; how deep the TCP goes is decided here with
the hand model of :class:`~lgp_binpick.perception.postprocess.GripperShape` on the depth image
(:func:`grasp_height`), since the network's width is often narrower than the object and the pad
positions it implies then land on the object itself.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from lgp_binpick.camera import CameraSpec, project
from lgp_binpick.problem import Problem
from lgp_binpick.types import Grasp


def _footprint_max(heights: np.ndarray, camera: CameraSpec, xy: np.ndarray, z: float) -> float | None:
    """Highest seen surface [m] under the world points ``xy`` (N, 2) (projected at height ``z``)."""
    r, c, _ = project(camera, np.concatenate([xy, np.full((len(xy), 1), z)], axis=1))
    r, c = np.round(r).astype(int), np.round(c).astype(int)
    inside = (r >= 0) & (r < heights.shape[0]) & (c >= 0) & (c < heights.shape[1])
    if not inside.any():
        return None
    return float(heights[r[inside], c[inside]].max())


def grasp_height(grasp: Grasp, heights: np.ndarray, camera: CameraSpec, shape, floor_z: float, z_min: float,
                 widths: tuple[float, ...] | None = None) -> tuple[Grasp, float]:
    """Grasp height and opening from the hand model on the depth image.

    For each candidate width (by default only the grasp's own), the support ``z_s`` is the highest surface
    under the two finger pads where they come down (open to ``width + shape.open_margin``, as the pick
    rounds open them), at most the surface ``z_top`` seen at the grasp point; the TCP aims at the middle of
    the seen slab, ``(z_top + z_s) / 2`` (where a lying cylinder is widest), not below ``z_min`` [m]. The
    hand must reach that height (:func:`~lgp_binpick.perception.postprocess.gripper_collision` free); of the
    widths where it does, the one leaving the pads the most of the object's side (``grip``) wins. Where it
    does not, the grasp is returned unchanged with grip -1 (such grasps go last). Trying wider openings
    (``widths``) picked more objects but failed more grasps (8 centred bins: 64 picks in 65 rounds against
    62 in 53), so it is off by default.

    Returns:
        (the grasp with that height and width, its grip [m]).
    """
    from lgp_binpick.perception.postprocess import gripper_collision

    c = np.array([math.cos(grasp.yaw), math.sin(grasp.yaw)])
    a = np.array([-c[1], c[0]])
    p = np.asarray(grasp.position, float)
    z_top = _footprint_max(heights, camera, p[None, :2], float(p[2]))
    if z_top is None:
        return grasp, 0.0
    w_max = shape.max_opening - shape.open_margin
    if widths is None:
        widths = (min(float(grasp.width), w_max),)
    best = None
    for w in widths:
        half = 0.5 * min(shape.max_opening, w + shape.open_margin)
        support = floor_z
        for sgn in (1.0, -1.0):
            cs = np.linspace(half, half + shape.pad_depth, 4)
            as_ = np.linspace(-shape.pad_half_width, shape.pad_half_width, 4)
            cc, aa = np.meshgrid(cs, as_)
            xy = p[:2] + sgn * cc.reshape(-1, 1) * c + aa.reshape(-1, 1) * a
            s = _footprint_max(heights, camera, xy, z_top)
            if s is not None:
                support = max(support, s)
        support = min(support, z_top)
        z = max(0.5 * (z_top + support), z_min)
        g = replace(grasp, position=np.array([p[0], p[1], z]), width=float(w))
        chk = gripper_collision(g, heights, camera, shape, floor_z)
        if chk.free and (best is None or chk.grip > best[1] + 1e-4):
            best = (g, chk.grip)
    return best if best is not None else (grasp, -1.0)


def make_detector(problem: Problem, k: int | None = 30, gripper_check: bool = True,
                  z_min: float | None = None) -> Callable[[object], list[Grasp]]:
    """A function depth image -> world-frame grasps, best first (at most ``k``).

    With ``gripper_check`` the detections whose open hand would stop on the surface seen in the depth image (a
    neighbour under a finger pad, the hand on a bin wall) are ranked after the free ones
    (:class:`~lgp_binpick.perception.postprocess.GripperShape`, the Franka hand of the cell), and each
    grasp's height and opening come from :func:`grasp_height` (TCP not below ``z_min`` [m], by default the
    table top plus the pads' reach below the TCP plus 3 mm)."""
    from lgp_binpick.perception.detector import GraspDetector
    from lgp_binpick.perception.postprocess import GripperShape, surface_heights

    cell = problem.cell
    shape = GripperShape(max_opening=cell.gripper.max_opening)
    det = GraspDetector.from_checkpoint(cell, gripper=shape if gripper_check else None)
    z_lo = cell.table_top + shape.pad_below_tcp + 0.003 if z_min is None else float(z_min)

    def detect(image) -> list[Grasp]:
        grasps = list(det.detect(image, k).grasps)
        if not gripper_check or not grasps:
            return grasps
        heights = surface_heights(image.depth, image.camera)
        refined = [grasp_height(g, heights, image.camera, shape, cell.table_top, z_lo) for g in grasps]
        # free grasps (the pads keep at least min_grip of the object's side) first, the detector's order within
        order = sorted(range(len(refined)), key=lambda i: refined[i][1] < shape.min_grip)
        return [refined[i][0] for i in order]

    return detect
