"""Exact collision checking of the workcell on its STL meshes, through Coal.

* :meth:`CollisionChecker.is_valid`: Coal's dynamic AABB-tree broadphase (Pinocchio's
  ``BroadPhaseManager_DynamicAABBTreeCollisionManager``) followed by exact narrow-phase tests on the
  active pairs it reports. This is the planners' validity checker.
* :meth:`CollisionChecker.is_valid_pairwise`: the same verdict by testing every active collision pair
  (reference for the broadphase, and the baseline of ``lgp-binpick bench collision``).
* :meth:`CollisionChecker.motion_valid`: a straight joint-space segment checked at a resolution [rad]
  (the largest joint step between checked states), bisection order so that collisions are found early.
* :meth:`CollisionChecker.distances`: signed distances and witness points on the convex hulls of the
  meshes (smooth, cheap), for whoever needs clearances or gradients.

Counters (``checks``, ``pairwise_checks``, ``motion_checks``) count the states checked.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from lgp_binpick.workcell import Workcell


@dataclass(frozen=True)
class PairDistance:
    """Signed distance of one collision pair (negative: penetration depth) [m] with witness points."""

    name1: str
    name2: str
    distance: float
    point1: np.ndarray
    point2: np.ndarray


class CollisionChecker:
    """Validity and distance queries on a :class:`Workcell`.

    The checker keeps its own Pinocchio and geometry data, so several checkers on one workcell can be used
    side by side. Geometry placements (for example the gripper opening) are read from the workcell's
    geometry model at every query.

    Args:
        workcell: the cell.
        margin: security margin [m]; pairs closer than this count as colliding (0: exact contact).
    """

    def __init__(self, workcell: Workcell, margin: float = 0.0):
        self.workcell = workcell
        self.model = workcell.model
        self.geom_model = workcell.geom_model
        self.data = self.model.createData()
        self.geom_data = pin.GeometryData(self.geom_model)
        self.margin = float(margin)
        for req in self.geom_data.collisionRequests:
            req.security_margin = self.margin
        self.broadphase = pin.BroadPhaseManager_DynamicAABBTreeCollisionManager(self.model, self.geom_model, self.geom_data)
        self.checks = 0
        self.pairwise_checks = 0
        self.motion_checks = 0
        self._convex: pin.GeometryModel | None = None

    # ------------------------------------------------------------------------------------------ state
    def reset_counters(self) -> None:
        self.checks = self.pairwise_checks = self.motion_checks = 0

    def set_pair_active(self, name1: str, name2: str, active: bool) -> int:
        """Enable or disable every pair between geometries whose names start with ``name1`` and ``name2``.

        Returns the number of pairs changed. Useful to allow contact between the fingers and a grasped object.
        """
        gm = self.geom_model
        n = 0
        for k, cp in enumerate(gm.collisionPairs):
            a, b = gm.geometryObjects[cp.first].name, gm.geometryObjects[cp.second].name
            if (a.startswith(name1) and b.startswith(name2)) or (a.startswith(name2) and b.startswith(name1)):
                self.geom_data.activateCollisionPair(k, active) if active else self.geom_data.deactivateCollisionPair(k)
                n += 1
        return n

    # ----------------------------------------------------------------------------------------- checks
    def is_valid(self, q) -> bool:
        """Whether the full configuration ``q`` is collision-free (broadphase + exact narrow phase)."""
        self.checks += 1
        return not pin.computeCollisions(self.model, self.data, self.broadphase, np.asarray(q, float), True)

    def is_valid_pairwise(self, q) -> bool:
        """The same verdict as :meth:`is_valid`, testing every active pair exactly (no broadphase)."""
        self.pairwise_checks += 1
        return not pin.computeCollisions(self.model, self.data, self.geom_model, self.geom_data, np.asarray(q, float), True)

    def colliding_pairs(self, q) -> list[tuple[str, str]]:
        """Names of all colliding geometry pairs at ``q`` (exhaustive; for diagnostics)."""
        pin.computeCollisions(self.model, self.data, self.geom_model, self.geom_data, np.asarray(q, float), False)
        out = []
        for k, cp in enumerate(self.geom_model.collisionPairs):
            if self.geom_data.activeCollisionPairs[k] and self.geom_data.collisionResults[k].isCollision():
                out.append((self.geom_model.geometryObjects[cp.first].name, self.geom_model.geometryObjects[cp.second].name))
        return out

    def motion_valid(self, q0, q1, resolution: float = 0.02, check_ends: bool = True) -> bool:
        """Whether the straight joint-space segment q0 -> q1 is collision-free.

        Args:
            q0, q1: full configurations.
            resolution: largest joint step between checked states [rad].
            check_ends: also check q0 and q1 themselves.
        """
        q0 = np.asarray(q0, float)
        q1 = np.asarray(q1, float)
        n = max(1, int(np.ceil(np.max(np.abs(q1 - q0)) / max(resolution, 1e-9))))
        self.motion_checks += 1
        if check_ends and (not self.is_valid(q0) or not self.is_valid(q1)):
            return False
        # van der Corput order: midpoints first
        for i in _bisection_order(n):
            if not self.is_valid(q0 + (q1 - q0) * (i / n)):
                return False
        return True

    def path_valid(self, path: np.ndarray, resolution: float = 0.02) -> bool:
        """Whether a piecewise-linear joint path (K, nq) is collision-free at ``resolution`` [rad]."""
        path = np.asarray(path, float)
        if not self.is_valid(path[0]):
            return False
        return all(self.motion_valid(a, b, resolution, check_ends=False) and self.is_valid(b) for a, b in zip(path[:-1], path[1:], strict=True))

    # -------------------------------------------------------------------------------------- distances
    def convex_geometry_model(self) -> pin.GeometryModel:
        """A copy of the geometry model whose meshes are replaced by their convex hulls (built once)."""
        if self._convex is None:
            gm = self.geom_model.copy()
            for go in gm.geometryObjects:
                g = go.geometry
                if isinstance(g, coal.BVHModelBase):
                    g.buildConvexHull(True, "Qt")
                    go.geometry = g.convex
            self._convex = gm
            self._convex_data = pin.GeometryData(gm)
        # keep finger placements in sync with the workcell
        for go_c, go in zip(self._convex.geometryObjects, self.geom_model.geometryObjects, strict=True):
            go_c.placement = go.placement
        return self._convex

    def distances(self, q, pairs: Sequence[int] | None = None, arms_only: bool = False) -> list[PairDistance]:
        """Signed distances [m] on convex hulls for the active collision pairs (or the given pair indices).

        Args:
            q: full configuration.
            pairs: indices into ``geom_model.collisionPairs``; all active pairs by default.
            arms_only: only pairs between two different arms.
        """
        gm = self.convex_geometry_model()
        gd = self._convex_data
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, float))
        pin.updateGeometryPlacements(self.model, self.data, gm, gd)
        idx = range(len(gm.collisionPairs)) if pairs is None else pairs
        out = []
        w = self.workcell
        for k in idx:
            if not self.geom_data.activeCollisionPairs[k]:
                continue
            cp = gm.collisionPairs[k]
            if arms_only:
                a1, a2 = w.geometry_arm(cp.first), w.geometry_arm(cp.second)
                if a1 is None or a2 is None or a1 == a2:
                    continue
            pin.computeDistance(gm, gd, k)
            r = gd.distanceResults[k]
            out.append(PairDistance(gm.geometryObjects[cp.first].name, gm.geometryObjects[cp.second].name,
                                    float(r.min_distance), np.array(r.getNearestPoint1()), np.array(r.getNearestPoint2())))
        return out

    def min_distance(self, q, arms_only: bool = False) -> PairDistance:
        """The closest active pair at ``q`` on convex hulls."""
        return min(self.distances(q, arms_only=arms_only), key=lambda d: d.distance)

    def arm_arm_distance(self, q) -> float:
        """Smallest convex-hull distance between two different arms at ``q`` [m] (inf with one arm)."""
        ds = self.distances(q, arms_only=True)
        return min((d.distance for d in ds), default=float("inf"))


def _bisection_order(n: int) -> list[int]:
    """Indices 1..n-1 in bisection order (midpoint first), so that a collision is found early."""
    out: list[int] = []
    seen = {0, n}
    step = n
    while step > 1:
        half = step / 2
        k = half
        while k < n:
            i = int(round(k))
            if i not in seen:
                seen.add(i)
                out.append(i)
            k += step
        step = half
    out.extend(i for i in range(1, n) if i not in seen)
    return out
