"""The ORACLE grasp proposers: analytic grasps from the TRUE object poses (for ablations, not perception).

They read the simulator's ground truth, which a real system does not have.

* :func:`oracle_grasps`, the loop's (``PerceptionConfig(grasps="oracle")``): every object's analytic top-down
  grasps at its current pose, those with nothing over them (:func:`visible`).
* :func:`ranked_oracle_grasps`, the detector evaluation's: one grasp per object, best first, from each
  object's analytic top-down antipodal grasps (``ObjectSpec.grasps``), kept when visible and collision-free
  in the camera image by the same tests as the training labels
  (:func:`lgp_binpick.perception.dataset.grasp_rects`: by default including the Franka-hand collision test
  on the depth image, so that no grasp whose hand would stop on a neighbour or a wall is proposed), ranked
  by the height of the object (top-most first, least likely to be pinned by others), then by closeness to
  the middle of the object's grasp segment.

Use them to separate perception errors from planning and execution errors.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from lgp_binpick.perception.dataset import DatasetConfig, grasp_rects
from lgp_binpick.problem import Problem
from lgp_binpick.types import Grasp


def ranked_oracle_grasps(
    problem: Problem, depth: np.ndarray, owner: np.ndarray, k: int = 5, config: DatasetConfig | None = None
) -> list[Grasp]:
    """Up to ``k`` oracle grasps, best first, one per object.

    Args:
        problem: the bin with its true (settled) object poses.
        depth: (H, W) depth image of it [m]; owner: (H, W) object id seen by each pixel (-1: none).
    """
    config = config or DatasetConfig()
    problem.cell.require("camera", "the oracle's grasps (seen by the camera)")
    visible = {(r.object_id, round(r.row), round(r.col)) for r in grasp_rects(problem, depth, owner, config)}
    from lgp_binpick.pinhole import project

    cam = problem.cell.camera
    best: dict[int, tuple[float, float, Grasp]] = {}
    for o in problem.objects:
        gs = problem.spec(o).grasps(o.T_world_object, spacing=0.01, object_id=o.id)
        if not gs:
            continue
        mid = np.mean([g.position for g in gs], axis=0)
        for g in gs:
            r, c, _ = project(cam, g.position)
            if (o.id, round(float(r)), round(float(c))) not in visible:
                continue
            key = (-float(o.position[2]), float(np.linalg.norm(g.position - mid)))
            if o.id not in best or key < best[o.id][:2]:
                best[o.id] = (
                    *key,
                    Grasp(
                        g.position,
                        g.yaw,
                        g.width,
                        quality=1.0,
                        object_id=o.id,
                        pixel=(int(round(float(r))), int(round(float(c)))),
                    ),
                )
    ranked = sorted(best.values(), key=lambda t: t[:2])
    return [t[2] for t in ranked[:k]]


def visible(problem: Problem, oid: int, poses: dict[int, np.ndarray], grasp: Grasp, radius: float = 0.03) -> bool:
    """Whether nothing lies over ``grasp``: no other object's centre within ``radius`` [m] in the table
    plane and higher than the grasp (the gripper would land on it)."""
    for j, T in poses.items():
        if j == oid:
            continue
        if T[2, 3] > grasp.position[2] + 0.005 and np.linalg.norm(T[:2, 3] - grasp.position[:2]) < radius + 0.02:
            return False
    return True


def raised_grasps(grasps: Sequence[Grasp], z_min: float) -> list[Grasp]:
    """``grasps`` with every TCP below ``z_min`` [m] raised to it (the lowest TCP height that keeps the finger
    pads off the table, :func:`~lgp_binpick.perception.proposals.lowest_tcp`)."""
    return [g if g.position[2] >= z_min else replace(g, position=(g.position[0], g.position[1], z_min)) for g in grasps]


def oracle_grasps(problem: Problem, poses: dict[int, np.ndarray], spacing: float = 0.01) -> list[Grasp]:
    """Oracle grasp proposals: each object's analytic top-down grasps at its current pose, visible ones."""
    out = []
    for o in problem.objects:
        if o.id not in poses:
            continue
        T = poses[o.id]
        # an object lying flat upside down is grasped from the top like one lying flat
        tilt = np.pi if T[2, 2] < -np.cos(np.radians(35)) else np.radians(35)
        for g in problem.spec(o).grasps(T, spacing, max_tilt=tilt, object_id=o.id):
            if visible(problem, o.id, poses, g):
                out.append(g)
    return out
