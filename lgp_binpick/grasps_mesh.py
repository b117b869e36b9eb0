"""Grasp segments (:class:`GraspSegment`), and antipodal top-down grasps sampled on a mesh surface (for
real YCB meshes).

For a mesh lying in its source frame (z up), surface points are sampled; from each, a ray is cast along
the inward normal's horizontal part; a hit whose normal opposes the first (within the friction cone) and
whose distance is below the gripper opening gives a grasp at the midpoint, closing along the ray. Grasps
are returned as degenerate :class:`GraspSegment` (a == b).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class GraspSegment:
    """Analytic top-down antipodal grasps of one part: TCP positions on the segment a-b (object frame).

    Attributes:
        a, b: segment end points in the object frame [m] (at the height of the part's middle).
        closing: closing direction of the fingers in the object frame (unit, normal to a-b).
        width: object width between the finger pads at these grasps [m].
    """

    a: tuple[float, float, float]
    b: tuple[float, float, float]
    closing: tuple[float, float, float]
    width: float


def sample_antipodal_grasps(
    mesh_path: str | Path,
    n_samples: int = 400,
    max_width: float = 0.075,
    min_width: float = 0.008,
    friction_deg: float = 20.0,
    max_grasps: int = 40,
    seed: int = 0,
):
    """Sample top-down antipodal grasps on a closed mesh.

    Args:
        mesh_path: mesh file (OBJ/STL), metres, object frame.
        n_samples: surface points tried.
        max_width: largest admissible width between the contacts [m].
        min_width: smallest width [m] (thinner features are not graspable robustly).
        friction_deg: half-angle of the friction cone [deg].
        max_grasps: at most this many grasps, spread by farthest-point selection.
        seed: random seed of the surface sampling.
    """
    import trimesh

    mesh = trimesh.load(mesh_path, force="mesh")
    rng = np.random.default_rng(seed)
    pts, fidx = trimesh.sample.sample_surface(mesh, n_samples, seed=int(rng.integers(1 << 31)))
    normals = mesh.face_normals[fidx]
    cos_fc = math.cos(math.radians(friction_deg))
    cands = []
    for p, n in zip(pts, normals, strict=True):
        d = -np.array([n[0], n[1], 0.0])
        if np.linalg.norm(d) < 0.8:  # surface not steep enough for a horizontal closing direction
            continue
        d /= np.linalg.norm(d)
        if -n @ d < cos_fc:
            continue
        locs, _, tri = mesh.ray.intersects_location([p + d * 1e-4], [d], multiple_hits=True)
        if len(locs) == 0:
            continue
        dist = np.linalg.norm(locs - p, axis=1)
        k = int(np.argmin(np.where(dist > 1e-3, dist, np.inf)))
        if not np.isfinite(dist[k]) or dist[k] > max_width or dist[k] < min_width:
            continue
        n2 = mesh.face_normals[tri[k]]
        if n2 @ d < cos_fc:
            continue
        mid = 0.5 * (p + locs[k])
        cands.append((mid, d, float(dist[k])))
    if not cands:
        return []
    # farthest-point selection for spread
    chosen = [0]
    P = np.array([c[0] for c in cands])
    dmin = np.linalg.norm(P - P[0], axis=1)
    while len(chosen) < min(max_grasps, len(cands)):
        i = int(np.argmax(dmin))
        if dmin[i] < 1e-3:
            break
        chosen.append(i)
        dmin = np.minimum(dmin, np.linalg.norm(P - P[i], axis=1))
    return [GraspSegment(tuple(cands[i][0]), tuple(cands[i][0]), tuple(cands[i][1]), cands[i][2]) for i in chosen]
