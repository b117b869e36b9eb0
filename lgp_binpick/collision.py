"""Exact collision checking of the workcell on its STL meshes, through Coal.

* :meth:`CollisionChecker.is_valid`: a Coal broadphase (:data:`BROADPHASE`) followed by exact narrow-phase
  tests on the active pairs it reports. This is the planners' validity checker.
* :meth:`CollisionChecker.is_valid_pairwise`: the same verdict by testing every active collision pair
  (reference for the broadphase, and the baseline of ``lgp-binpick bench collision``).
* :meth:`CollisionChecker.motion_valid`: a straight joint-space segment checked at a resolution [rad]
  (the largest joint step between checked states), bisection order so that collisions are found early.
* :meth:`CollisionChecker.distances`: signed distances and witness points on the convex hulls of the
  meshes (smooth, cheap), for whoever needs clearances or gradients.
* Optional conservative capsule prefilter (``CollisionChecker(..., capsule_prefilter=True)``): every link
  geometry is enclosed in a capsule fitted to contain all its vertices (:func:`fit_capsule`); if no pair of
  capsules collides (Coal broadphase on the capsules), the state is valid without the mesh narrow phase;
  otherwise the exact mesh check decides. The verdict stays exact. Measured by ``lgp-binpick bench
  collision`` (2000 uniform random states, CPU time): it is *slower* than the plain mesh broadphase,
  34.6 against 24.3 µs per state on ``panda_dual`` and 72 against 49 µs on ``panda_quad`` (with the AABB
  tree, on an earlier machine; with the naive broadphase, on a slower one: 56.4 against 47.1 and 145.5
  against 99.6 µs): the capsule broadphase alone costs 2/3 of a mesh check (most of a check is kinematics,
  broadphase updates and call overhead, not mesh narrow phase) and accepts only 55 % (dual) / 29 % (quad)
  of the states. So it is off by default.

Counters (``checks``, ``pairwise_checks``, ``motion_checks``, ``prefilter_accepts``) count the states
checked.

Inside ``with checker.remembering():`` :meth:`CollisionChecker.is_valid` keeps its verdicts by configuration
(bit for bit) and answers a configuration it has checked from memory (counted in ``remembered``, not in
``checks``). A sampling query checks many states twice (the planner's edges, then the re-check of its
path at the same resolution; the shortcuts' segments); the planner turns it on for one query, in which the
geometry does not change. Nothing else may move geometry (fingers, carried shapes, pairs, margins) inside.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from lgp_binpick.workcell import Workcell

#: The broadphase of every checker. Coal's naive manager (every pair of bounding boxes) rather than its
#: dynamic AABB tree: with a cell's few dozen geometries the tree costs more to update and rebalance at each
#: query than it saves (on the states of four-arm rounds, about 20 % less time per check). The verdict does
#: not depend on the broadphase: it only decides which active pairs get the exact test.
BROADPHASE = pin.BroadPhaseManager_NaiveCollisionManager
#: Coal's dynamic AABB-tree broadphase, the checkers' default before ``b8fa0cd`` (the benchmarks' baseline)
AABB_TREE = pin.BroadPhaseManager_DynamicAABBTreeCollisionManager
#: Slack of the hull lower bound in :meth:`CollisionChecker.exact_min_distance` [m]: Coal's GJK returns hull
#: distances up to about 1e-6 m above the mesh distance of the same pair.
HULL_TOLERANCE = 1e-5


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
        capsule_prefilter: accept states whose enclosing capsules are all apart without the mesh check.
        geom_model: the geometry model to check (default the workcell's; a copy with more geometry, e.g.
            :func:`lgp_binpick.motion.checkers.carrying_checker`).
        broadphase: the Pinocchio broadphase manager class (default :data:`BROADPHASE`; the verdicts are
            the same with any).
    """

    def __init__(self, workcell: Workcell, margin: float = 0.0, capsule_prefilter: bool = False,
                 geom_model: pin.GeometryModel | None = None, broadphase=None):
        self.workcell = workcell
        self.model = workcell.model
        self.geom_model = workcell.geom_model if geom_model is None else geom_model
        self.data = self.model.createData()
        self.geom_data = pin.GeometryData(self.geom_model)
        self.margin = float(margin)
        for req in self.geom_data.collisionRequests:
            req.security_margin = self.margin
        self._broadphase_type = BROADPHASE if broadphase is None else broadphase
        self.broadphase = self._broadphase_type(self.model, self.geom_model, self.geom_data)
        self.checks = 0
        self.pairwise_checks = 0
        self.motion_checks = 0
        self.prefilter_accepts = 0
        self.remembered = 0
        self._memo: dict[bytes, bool] | None = None
        self._convex: pin.GeometryModel | None = None
        self._capsules: pin.GeometryModel | None = None
        self.capsule_prefilter = bool(capsule_prefilter)
        if self.capsule_prefilter:
            self.capsule_geometry_model()

    # ------------------------------------------------------------------------------------------ state
    def rebuild_broadphase(self) -> None:
        """Build the broadphase again, after the security margins of pairs changed (it inflates each
        geometry's box by the margins of its pairs when it is built)."""
        self.broadphase = self._broadphase_type(self.model, self.geom_model, self.geom_data)

    def reset_counters(self) -> None:
        self.checks = self.pairwise_checks = self.motion_checks = self.prefilter_accepts = self.remembered = 0

    @contextlib.contextmanager
    def remembering(self) -> Iterator[CollisionChecker]:
        """A scope in which :meth:`is_valid` answers configurations it checked before in the scope from
        memory (exact: keyed by the configuration's bytes). The geometry must not change in the scope
        (gripper openings, carried shapes, active pairs, margins). Nested scopes share the outer memory."""
        if self._memo is not None:
            yield self
            return
        self._memo = {}
        try:
            yield self
        finally:
            self._memo = None

    def set_pair_active(self, name1: str, name2: str, active: bool) -> int:
        """Enable or disable every pair between geometries whose names start with ``name1`` and ``name2``.

        Returns the number of pairs changed. Useful to allow contact between the fingers and a grasped object.
        """
        gm = self.geom_model
        n = 0
        for k, cp in enumerate(gm.collisionPairs):
            a, b = gm.geometryObjects[cp.first].name, gm.geometryObjects[cp.second].name
            if (a.startswith(name1) and b.startswith(name2)) or (a.startswith(name2) and b.startswith(name1)):
                self.geom_data.activateCollisionPair(k) if active else self.geom_data.deactivateCollisionPair(k)
                if self._capsules is not None:
                    cd = self._capsule_data
                    cd.activateCollisionPair(k) if active else cd.deactivateCollisionPair(k)
                n += 1
        return n

    # ----------------------------------------------------------------------------------------- checks
    def is_valid(self, q) -> bool:
        """Whether the full configuration ``q`` is collision-free (broadphase + exact narrow phase).

        With the capsule prefilter on, a state whose capsules are all apart is accepted at once (exact,
        because each capsule contains its link); any other state gets the exact mesh check.
        """
        q = np.asarray(q, float)
        memo = self._memo
        if memo is not None:
            key = q.tobytes()
            hit = memo.get(key)
            if hit is not None:
                self.remembered += 1
                return hit
        self.checks += 1
        if self.capsule_prefilter and self.capsules_free(q):
            self.prefilter_accepts += 1
            ok = True
        else:
            ok = not pin.computeCollisions(self.model, self.data, self.broadphase, q, True)
        if memo is not None:
            memo[key] = ok
        return ok

    def capsules_free(self, q) -> bool:
        """Whether no active pair of enclosing capsules collides at ``q`` (implies :meth:`is_valid`)."""
        self.capsule_geometry_model()
        return not pin.computeCollisions(self.model, self.data, self._capsule_broadphase, np.asarray(q, float), True)

    def capsule_geometry_model(self) -> pin.GeometryModel:
        """A copy of the geometry model with every arm geometry replaced by its enclosing capsule.

        Environment boxes (table, bin walls) stay boxes. Finger capsules follow the gripper opening.
        """
        if self._capsules is None:
            gm = self.geom_model.copy()
            self._capsule_local: list[pin.SE3 | None] = []
            for go in gm.geometryObjects:
                if self.workcell.geometry_arm(self.geom_model.getGeometryId(go.name)) is None:
                    self._capsule_local.append(None)
                    continue
                cap = fit_capsule(geometry_vertices(go.geometry))
                go.geometry = coal.Capsule(cap.radius, cap.length)
                self._capsule_local.append(cap.T_geometry_capsule)
                go.placement = go.placement * cap.T_geometry_capsule
            self._capsules = gm
            self._capsule_data = pin.GeometryData(gm)
            for req in self._capsule_data.collisionRequests:
                req.security_margin = self.margin
            for k in range(len(gm.collisionPairs)):
                if not self.geom_data.activeCollisionPairs[k]:
                    self._capsule_data.deactivateCollisionPair(k)
            self._capsule_broadphase = self._broadphase_type(self.model, gm, self._capsule_data)
            self._capsule_opening = None
        opening = self.workcell._gripper_opening
        if self._capsule_opening is None or not np.array_equal(opening, self._capsule_opening):
            # fingers moved (set_gripper): move their capsules with them
            for go_c, go, T in zip(self._capsules.geometryObjects, self.geom_model.geometryObjects, self._capsule_local, strict=True):
                if T is not None:
                    go_c.placement = go.placement * T
            self._capsule_opening = opening.copy()
        return self._capsules

    def is_valid_pairwise(self, q) -> bool:
        """The same verdict as :meth:`is_valid`, testing every active pair exactly (no broadphase)."""
        self.pairwise_checks += 1
        return not pin.computeCollisions(self.model, self.data, self.geom_model, self.geom_data, np.asarray(q, float), True)

    def colliding_pairs(self, q, involving: Sequence[str] | None = None) -> list[tuple[str, str]]:
        """Names of all colliding geometry pairs at ``q`` (exhaustive; for diagnostics). With ``involving``
        (geometry names; names the model does not have are ignored), only the active pairs with one of
        those geometries are tested, each exactly with its security margin: the same pairs as the
        exhaustive result has with them, for a fraction of its cost."""
        gm, gd = self.geom_model, self.geom_data
        q = np.asarray(q, float)
        if involving is None:
            pin.computeCollisions(self.model, self.data, gm, gd, q, False)
            pairs = [k for k in range(len(gm.collisionPairs)) if gd.activeCollisionPairs[k] and gd.collisionResults[k].isCollision()]
        else:
            ids = frozenset(gm.getGeometryId(n) for n in involving if gm.existGeometryName(n))
            # the pairs of those geometries (looked up once per set: a checker's pairs do not change)
            cache = self.__dict__.setdefault("_pairs_involving", {})
            if ids not in cache:
                cache[ids] = [k for k, cp in enumerate(gm.collisionPairs) if cp.first in ids or cp.second in ids]
            pin.updateGeometryPlacements(self.model, self.data, gm, gd, q)
            pairs = [k for k in cache[ids] if gd.activeCollisionPairs[k] and pin.computeCollision(gm, gd, k)]
        cps, gos = gm.collisionPairs, gm.geometryObjects
        return [(gos[cps[k].first].name, gos[cps[k].second].name) for k in pairs]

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
        dq = q1 - q0
        for i in _bisection_order(n):
            if not self.is_valid(q0 + dq * (i / n)):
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

    def exact_min_distance(self, q, arms_only: bool = False) -> PairDistance:
        """The closest active pair at ``q`` on the exact geometry (the STL meshes, the finger boxes) [m].

        Exact and cheap: a pair's convex-hull distance is a lower bound of its mesh distance (the hull
        contains the mesh), so the pairs are visited by increasing hull distance and the mesh distance
        (Coal, on the meshes' BVHs) is computed until the next hull distance exceeds the best mesh distance
        found. A pair in collision gives 0 or Coal's (negative) penetration estimate.
        """
        hull = sorted(self._hull_pairs(q, arms_only), key=lambda t: t[0])
        gm, gd = self.geom_model, self.geom_data
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, float))
        pin.updateGeometryPlacements(self.model, self.data, gm, gd)
        best = None
        for d_hull, k in hull:
            if best is not None and d_hull - HULL_TOLERANCE >= best.distance:
                break
            pin.computeDistance(gm, gd, k)
            r = gd.distanceResults[k]
            if best is None or r.min_distance < best.distance:
                cp = gm.collisionPairs[k]
                best = PairDistance(gm.geometryObjects[cp.first].name, gm.geometryObjects[cp.second].name,
                                    float(r.min_distance), np.array(r.getNearestPoint1()), np.array(r.getNearestPoint2()))
        if best is None:
            raise ValueError("no active collision pair to measure")
        return best

    def _hull_pairs(self, q, arms_only: bool) -> list[tuple[float, int]]:
        """(convex-hull distance [m], pair index) of the active pairs (of different arms with ``arms_only``)."""
        gm = self.convex_geometry_model()
        gd = self._convex_data
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, float))
        pin.updateGeometryPlacements(self.model, self.data, gm, gd)
        w = self.workcell
        out = []
        for k, cp in enumerate(gm.collisionPairs):
            if not self.geom_data.activeCollisionPairs[k]:
                continue
            if arms_only:
                a1, a2 = w.geometry_arm(cp.first), w.geometry_arm(cp.second)
                if a1 is None or a2 is None or a1 == a2:
                    continue
            pin.computeDistance(gm, gd, k)
            out.append((float(gd.distanceResults[k].min_distance), k))
        return out

    def arm_arm_distance(self, q) -> float:
        """Smallest convex-hull distance between two different arms at ``q`` [m] (inf with one arm)."""
        ds = self.distances(q, arms_only=True)
        return min((d.distance for d in ds), default=float("inf"))


class _FingersFollowing(CollisionChecker):
    """A checker of a geometry model of its own (a subset or an extension of the workcell's) whose finger
    geometries follow the workcell's gripper openings (:meth:`Workcell.set_gripper`) at each query, as in the
    workcell's own model. A subclass names its finger geometries with :meth:`_follow`."""

    def _follow(self, fingers) -> None:
        """``fingers``: (index in this checker's model, index in the workcell's) of each finger geometry."""
        self._fingers: list[tuple[int, int]] = list(fingers)
        self._opening: np.ndarray | None = None

    def _follow_fingers(self) -> None:
        opening = self.workcell._gripper_opening
        if self._opening is None or not np.array_equal(opening, self._opening):
            src, gos = self.workcell.geom_model.geometryObjects, self.geom_model.geometryObjects
            for j, g in self._fingers:
                gos[j].placement = src[g].placement
            self._opening = opening.copy()
            self._memo = {} if self._memo is not None else None  # verdicts of other fingers are void

    def is_valid(self, q) -> bool:
        self._follow_fingers()
        return super().is_valid(q)

    def is_valid_pairwise(self, q) -> bool:
        self._follow_fingers()
        return super().is_valid_pairwise(q)

    def colliding_pairs(self, q, involving: Sequence[str] | None = None) -> list[tuple[str, str]]:
        self._follow_fingers()
        return super().colliding_pairs(q, involving)


class SubsetChecker(_FingersFollowing):
    """A checker of some of the workcell's collision pairs, on a geometry model of only the geometries those
    pairs involve, each pair with the security margin ``margins`` gives it.

    Same verdicts as a checker of the whole model with every other pair deactivated, faster: a broadphase
    moves every geometry of its model at each query, active in a pair or not (in ``panda_quad``, the pairs
    between two arms are checked in about half the time of the whole model with the others deactivated).
    The finger geometries follow the workcell's gripper openings (:meth:`Workcell.set_gripper`) at each
    query, as in the workcell's own model.

    Args:
        workcell: the cell.
        pairs: indices into ``workcell.geom_model.collisionPairs``.
        margins: security margin [m] of each pair (default 0).
    """

    def __init__(self, workcell: Workcell, pairs: Sequence[int], margins: Sequence[float] | None = None):
        src = workcell.geom_model
        pairs = [int(k) for k in pairs]
        margins = [0.0] * len(pairs) if margins is None else [float(m) for m in margins]
        if len(margins) != len(pairs):
            raise ValueError(f"one margin per pair: {len(pairs)} pairs, {len(margins)} margins")
        keep = sorted({g for k in pairs for g in (src.collisionPairs[k].first, src.collisionPairs[k].second)})
        gm = pin.GeometryModel()
        new = {g: gm.addGeometryObject(src.geometryObjects[g]) for g in keep}
        for k in pairs:
            cp = src.collisionPairs[k]
            gm.addCollisionPair(pin.CollisionPair(new[cp.first], new[cp.second]))
        super().__init__(workcell, margin=0.0, geom_model=gm)
        for j, m in enumerate(margins):
            self.geom_data.collisionRequests[j].security_margin = m
        self.rebuild_broadphase()
        fingers = {gid for geoms in workcell._finger_geoms.values() for gid, _, _ in geoms}
        self._follow((new[g], g) for g in keep if g in fingers)


class ExtendedChecker(_FingersFollowing):
    """A checker of ``geom_model``, a copy of the workcell's geometry model with more geometry appended (the
    carried objects' capsules, :func:`lgp_binpick.motion.checkers.carrying_checker`), whose finger geometries
    follow the workcell's gripper openings (:meth:`Workcell.set_gripper`) at each query, as in the workcell's
    own model: the copy's first geometries are the workcell's, in its order.

    Args:
        workcell: the cell.
        geom_model: the extended copy.
        margin: security margin of every pair [m] (the caller may set per-pair margins and rebuild the
            broadphase).
    """

    def __init__(self, workcell: Workcell, geom_model: pin.GeometryModel, margin: float = 0.0):
        n = len(workcell.geom_model.geometryObjects)
        if len(geom_model.geometryObjects) < n or any(
                geom_model.geometryObjects[g].name != workcell.geom_model.geometryObjects[g].name for g in range(n)):
            raise ValueError("an extended geometry model starts with the workcell's geometries, in its order")
        super().__init__(workcell, margin=margin, geom_model=geom_model)
        self._follow((g, g) for g in sorted({gid for geoms in workcell._finger_geoms.values() for gid, _, _ in geoms}))


@dataclass(frozen=True)
class CapsuleFit:
    """A capsule enclosing a set of points, in the points' frame.

    Attributes:
        radius: [m].
        a, b: end points of the axis segment (3,) [m].
    """

    radius: float
    a: np.ndarray
    b: np.ndarray

    @property
    def length(self) -> float:
        """Length of the axis segment [m] (Coal's ``Capsule(radius, length)``)."""
        return float(np.linalg.norm(self.b - self.a))

    @property
    def T_geometry_capsule(self) -> pin.SE3:
        """Pose of a Coal capsule (axis along its local z, centred) in the points' frame."""
        d = self.b - self.a
        L = float(np.linalg.norm(d))
        z = d / L if L > 1e-12 else np.array([0.0, 0.0, 1.0])
        x = np.cross(z, [1.0, 0.0, 0.0])
        if np.linalg.norm(x) < 1e-6:
            x = np.cross(z, [0.0, 1.0, 0.0])
        x /= np.linalg.norm(x)
        return pin.SE3(np.column_stack([x, np.cross(z, x), z]), 0.5 * (self.a + self.b))

    def contains(self, points, tol: float = 1e-9) -> np.ndarray:
        """Whether each point (N, 3) [m] lies inside the capsule."""
        return point_segment_distance(points, self.a, self.b) <= self.radius + tol


def point_segment_distance(points, a, b) -> np.ndarray:
    """Distance [m] from each point (N, 3) to the segment a-b."""
    p = np.atleast_2d(np.asarray(points, float))
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = b - a
    dd = float(d @ d)
    t = np.zeros(len(p)) if dd < 1e-24 else np.clip((p - a) @ d / dd, 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * d), axis=1)


def fit_capsule(points, n_radii: int = 41) -> CapsuleFit:
    """A small capsule that contains every point (N, 3) [m].

    The axis is one of the points' principal axes (through their centroid). For a radius ``r`` no smaller
    than the largest distance ``rho_i`` of a point from the axis, a point at axial coordinate ``t_i`` is
    inside when ``t_0 - h_i <= t_i <= t_1 + h_i`` with ``h_i = sqrt(r^2 - rho_i^2)``, which gives the tightest
    segment ``[t_0, t_1]``; the radius (``n_radii`` values from ``max rho`` to twice that) and the axis are
    chosen to minimise the capsule's volume ``pi r^2 L + 4/3 pi r^3``. Containment of the vertices implies
    containment of the mesh (the capsule is convex).
    """
    V = np.asarray(points, float).reshape(-1, 3)
    c = V.mean(axis=0)
    X = V - c
    _, _, axes = np.linalg.svd(X, full_matrices=False)
    best = None
    for ax in axes:
        t = X @ ax
        rho = np.linalg.norm(X - np.outer(t, ax), axis=1)
        rmax = float(rho.max())
        for s in np.linspace(1.0, 2.0, n_radii):
            r = rmax * s
            h = np.sqrt(np.maximum(r * r - rho * rho, 0.0))
            t1, t0 = float(np.max(t - h)), float(np.min(t + h))
            if t0 > t1:  # a sphere does it
                m = 0.5 * (t0 + t1)
                t0 = t1 = m
                r = max(r, float(np.max(np.linalg.norm(X - m * ax, axis=1))))
            vol = np.pi * r * r * (t1 - t0) + 4.0 / 3.0 * np.pi * r**3
            if best is None or vol < best[0]:
                best = (vol, r, c + t0 * ax, c + t1 * ax)
    _, r, a, b = best
    fit = CapsuleFit(float(r), a, b)
    # guard against round-off: grow the radius until every vertex is inside
    excess = float(np.max(point_segment_distance(V, a, b) - r))
    if excess > 0:
        fit = CapsuleFit(float(r + excess + 1e-9), a, b)
    return fit


def geometry_vertices(geometry) -> np.ndarray:
    """Vertices (N, 3) [m] of a Coal mesh, convex or box, in the geometry's own frame."""
    if isinstance(geometry, coal.BVHModelBase):
        return np.asarray(geometry.vertices(), float)
    if isinstance(geometry, coal.ConvexBase):
        return np.asarray(geometry.points(), float)
    if isinstance(geometry, coal.Box):
        h = np.asarray(geometry.halfSide, float)
        return np.array([[sx * h[0], sy * h[1], sz * h[2]] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    raise TypeError(f"no vertices for a {type(geometry).__name__}")


@functools.lru_cache(maxsize=512)
def _bisection_order(n: int) -> tuple[int, ...]:
    """Indices 1..n-1 in bisection order (midpoint first), so that a collision is found early (cached:
    every motion check asks for it)."""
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
    return tuple(out)
