"""How far each collision approximation lies *inside* the exact meshes: the under-approximation per link.

The exact shape of a Panda link is its STL collision mesh (``example-robot-data``, read here with trimesh,
independently of Pinocchio's loader); the exact shape of a finger is ``finger.stl``, which the URDF (and so
the cell's collision model) replaces by four boxes. Each approximation the library plans or optimises with
is a union of pieces fixed to the link:

* ``collision_model``: the geometry :meth:`~lgp_binpick.collision.CollisionChecker.is_valid` tests (the
  planners' validity checker): the STL meshes, and the URDF's boxes for the fingers;
* ``convex_hulls``: :meth:`~lgp_binpick.collision.CollisionChecker.distances` / ``min_distance`` (the
  convex hull of each geometry of the collision model);
* ``capsules``: the capsule prefilter (one enclosing capsule per geometry);
* ``spheres``: the optimiser's spheres (:func:`lgp_binpick.motion.spheres.fit_sphere_model`).

At each of ``states`` random configurations (uniform in the joint limits, each gripper at a random
opening; seeded), every exact mesh is placed in the world and the approximation of its link too, and the
*under-approximation* of the link is the largest distance [m] from a point of the mesh surface to the
union of the link's pieces (0 where the point is inside a piece). The points are the vertices and a grid on
every triangle whose cells are at most ``spacing`` [m] across, so the surface's true under-approximation
exceeds the measured one by at most ``spacing``. Against a single convex piece the vertices alone decide
(the distance to a convex set is convex along a triangle, so its maximum is at a vertex); those pieces
(hulls, capsules, the STL meshes of the collision model, which are the exact mesh itself: the vertices
check that Pinocchio places them where the URDF says) are measured with Coal's signed distance on the
vertices; boxes, capsules and spheres against the dense points analytically.

**Which mesh is exact.** The STLs are themselves simplified shapes of the links; the visual meshes
(``meshes/visual/*.dae``, 3-20 k triangles) are the real surfaces. :func:`visual_check` measures how far the
visual meshes lie outside the collision model: at most 0.93 mm outside the link and hand STLs (every link,
the vertices of the visual mesh; ``lgp-binpick bench collision --model-check --visual``), so the STLs are
exact to 1 mm. ``finger.stl`` is a coarse 32-triangle block that also fills the real finger's recess
between its pad and its sledge: it lies up to 10.9 mm beyond the finger boxes there, while the real
(visual) finger lies at most 0.91 mm outside the boxes (1.44 mm with the URDF's diagonal box, on its sides:
the cell widens it, :data:`lgp_binpick.workcell.FINGER_DIAGONAL_BOX`): the boxes are the better model of the
finger, and the under-approximation of ``finger.stl`` by the checker's geometry, its hulls and capsules is
the finger.stl's recess, not the finger's.

Command: ``lgp-binpick bench collision --cell C --model-check --json``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from lgp_binpick import assets
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.workcell import PANDA_FINGER_TRAVEL, Workcell

#: The approximations measured, in report order.
MODELS = ("collision_model", "convex_hulls", "capsules", "spheres")


@dataclass(frozen=True)
class ModelCheckConfig:
    """Settings of :func:`model_check`.

    Attributes:
        states: random configurations per cell (each with random gripper openings).
        spacing: largest size of a cell of the grid of surface points on each triangle [m].
        seed: of the random configurations and openings.
    """

    states: int = 8
    spacing: float = 0.002
    seed: int = 0

    def __post_init__(self):
        if int(self.states) < 1:
            raise InvalidInputError(f"ModelCheckConfig.states must be >= 1, got {self.states}")
        if not (np.isfinite(self.spacing) and 1e-4 <= self.spacing <= 0.05):
            raise InvalidInputError(f"ModelCheckConfig.spacing must be in [0.0001, 0.05] m, got {self.spacing}")


@dataclass(frozen=True)
class ModelCheckResult:
    """Under-approximations of one cell.

    Attributes:
        cell: the cell's name.
        per_model_per_link_m: per approximation (:data:`MODELS`), per unprefixed link name, the largest
            under-approximation over arms and states [m].
        per_link_m: per link, the largest over the approximations [m].
        worst_m: the largest of all [m].
        worst_model, worst_link: where it is.
        states, spacing, seed: as configured; ``points``: surface points tested per state.
    """

    cell: str
    per_model_per_link_m: dict[str, dict[str, float]]
    per_link_m: dict[str, float]
    worst_m: float
    worst_model: str
    worst_link: str
    states: int
    spacing: float
    seed: int
    points: int

    def to_json(self) -> dict:
        """The benchmark's JSON (millimetres, rounded to 0.01 mm)."""
        def mm(x):
            return round(1e3 * float(x), 2)

        return {"cell": self.cell, "worst_under_approximation_mm": mm(self.worst_m),
                "worst_model": self.worst_model, "worst_link": self.worst_link,
                "per_link_mm": {k: mm(v) for k, v in self.per_link_m.items()},
                "per_model_per_link_mm": {m: {k: mm(v) for k, v in d.items()} for m, d in self.per_model_per_link_m.items()},
                "states": self.states, "spacing_mm": 1e3 * self.spacing, "seed": self.seed, "surface_points": self.points}


# ------------------------------------------------------------------------------------------ surfaces
def visual_check(workcell: Workcell, links: tuple[str, ...] | None = None) -> dict[str, dict[str, float]]:
    """How far the visual meshes (the real surfaces) lie outside each link's collision model [m].

    Per unprefixed link name of arm 0 (or ``links``): ``"collision_model"``, the largest distance of a
    visual-mesh vertex outside the union of the link's collision geometries (STL meshes: trimesh's inside
    test and closest point; finger boxes: exact point-box distances), and for the fingers also
    ``"finger_stl"``, the same against ``finger.stl`` (against the boxes, the points are a 0.5 mm grid on the
    visual triangles). Computed in the link's frame (the placement of
    both meshes is the URDF's, so no state matters). The visual meshes are read with Coal's loader (assimp).
    """
    import trimesh

    out: dict[str, dict[str, float]] = {}
    root = assets.robot_dir(workcell.spec.robot_model)
    gm = workcell.geom_model
    for link, _j, T, path, sign in _exact_meshes(workcell, 0):
        if links is not None and link not in links:
            continue
        name = "finger" if "finger" in link else link.replace("panda_", "")
        vis = coal.MeshLoader().load(str(root / "meshes" / "visual" / f"{name}.dae"))
        V = np.asarray(vis.vertices(), float)
        res = {}
        stl = trimesh.Trimesh(*_stl(path), process=False)
        d = trimesh.proximity.closest_point(stl, V)[1]
        d[stl.contains(V)] = 0.0
        if sign == 0.0:
            res["collision_model"] = float(d.max())
        else:
            res["finger_stl"] = float(d.max())
            # the boxes at the closed gripper, in the joint frame, against the visual mesh placed like
            # finger.stl (a union of boxes: a 0.5 mm grid on the triangles, not only the vertices)
            F = np.array([[t[0], t[1], t[2]] for t in (vis.tri_indices(i) for i in range(vis.num_tris))], int)
            P = surface_grid(V, F, 0.0005) @ T.rotation.T + T.translation
            D = np.full(len(P), np.inf)
            for gid, T0, _sign in workcell._finger_geoms[0]:
                if workcell.geometry_link(gid) == link:
                    D = np.minimum(D, _analytic_distance(P, gm.geometryObjects[gid].geometry, T0))
            res["collision_model"] = float(max(0.0, D.max()))
        out[link] = res
    return out


@functools.cache
def _stl(path: str) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    m = trimesh.load(path, force="mesh")
    return np.asarray(m.vertices, float), np.asarray(m.faces, int)


def surface_grid(V: np.ndarray, F: np.ndarray, spacing: float) -> np.ndarray:
    """Points (N, 3) on the triangles ``V[F]``: each triangle's barycentric grid of ``m`` steps per side,
    ``m`` the smallest with every grid cell's edges at most ``spacing`` [m] (vertices included)."""
    T = np.asarray(V, float)[np.asarray(F, int)]
    edge = np.max(np.linalg.norm(T - np.roll(T, 1, axis=1), axis=2), axis=1)
    m_of = np.maximum(1, np.ceil(edge / spacing).astype(int))
    out = [np.asarray(V, float)]
    for m in np.unique(m_of):
        i, j = np.meshgrid(np.arange(m + 1), np.arange(m + 1), indexing="ij")
        keep = i + j <= m
        u, v = i[keep] / m, j[keep] / m
        W = np.stack([1 - u - v, u, v], axis=1)  # (P, 3) barycentric weights
        out.append(np.einsum("pk,tkd->tpd", W, T[m_of == m]).reshape(-1, 3))
    return np.vstack(out)


def _exact_meshes(workcell: Workcell, arm: int) -> list[tuple[str, int, pin.SE3, str, float]]:
    """(link, parent joint, T_joint_mesh at the closed gripper, STL path, finger sign) of every exact mesh of
    one arm: the link STLs as the geometry model places them, ``finger.stl`` for each finger."""
    from lgp_binpick.motion.spheres import finger_mesh_placement

    gm = workcell.geom_model
    out = []
    for gid, go in enumerate(gm.geometryObjects):
        if workcell.geometry_arm(gid) == arm and go.meshPath.endswith((".stl", ".STL")):
            if not np.allclose(go.meshScale, 1.0):
                raise InvalidInputError(f"geometry {go.name}: the model check expects unscaled meshes")
            out.append((workcell.geometry_link(gid), int(go.parentJoint), pin.SE3(go.placement), go.meshPath, 0.0))
    hand = next(j for link, j, *_ in out if link == "panda_hand")
    finger = str(assets.collision_mesh_path("finger"))
    for side, sign in (("left", 1.0), ("right", -1.0)):
        out.append((f"panda_{side}finger", hand, finger_mesh_placement(workcell, arm, side), finger, sign))
    return out


# ------------------------------------------------------------------------------------ pieces, distances
def _analytic_distance(P: np.ndarray, geometry, M: pin.SE3) -> np.ndarray | None:
    """Signed distance [m] of points (N, 3) to a box, capsule or sphere placed at ``M`` (None for others)."""
    L = (P - M.translation) @ M.rotation  # into the shape's frame
    if isinstance(geometry, coal.Box):
        q = np.abs(L) - np.asarray(geometry.halfSide, float)
        return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)
    if isinstance(geometry, coal.Capsule):
        z = np.clip(L[:, 2], -geometry.halfLength, geometry.halfLength)
        return np.linalg.norm(L - np.outer(z, [0.0, 0.0, 1.0]), axis=1) - geometry.radius
    if isinstance(geometry, coal.Sphere):
        return np.linalg.norm(L, axis=1) - geometry.radius
    return None


def coal_point_distance(geometry, M: pin.SE3, P: np.ndarray) -> np.ndarray:
    """Coal's signed distance [m] from each point (N, 3) to a geometry placed at ``M`` (a zero-radius sphere
    at the point; negative inside a convex geometry)."""
    point = coal.Sphere(0.0)
    T = coal.Transform3s(M.rotation, M.translation)
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    out = np.empty(len(P))
    for i, p in enumerate(P):
        res.clear()
        out[i] = coal.distance(geometry, T, point, coal.Transform3s(np.eye(3), p), req, res)
    return out


def _union_outside(P_dense: np.ndarray, P_vertices: np.ndarray, pieces) -> float:
    """Largest distance [m] from the points to the union of ``pieces`` ((geometry, world placement) pairs):
    analytic pieces against the dense points; a single other convex piece (or a mesh) on the vertices."""
    if len(pieces) == 1 and _analytic_distance(P_vertices[:1], *pieces[0]) is None:
        return float(max(0.0, coal_point_distance(pieces[0][0], pieces[0][1], P_vertices).max()))
    D = np.full(len(P_dense), np.inf)
    for g, M in pieces:
        d = _analytic_distance(P_dense, g, M)
        if d is None:
            raise InvalidInputError(f"cannot measure a union with a {type(g).__name__} piece")
        D = np.minimum(D, d)
    return float(max(0.0, D.max()))


# ----------------------------------------------------------------------------------------------- check
def model_check(workcell: Workcell, config: ModelCheckConfig | None = None, sphere_model=None) -> ModelCheckResult:
    """Measure every approximation of :data:`MODELS` against the exact meshes (see the module docstring).

    Args:
        workcell: the cell (its gripper openings are restored afterwards).
        config: states, grid spacing, seed.
        sphere_model: the optimiser's spheres (default :func:`~lgp_binpick.motion.spheres.fit_sphere_model`).
    """
    from lgp_binpick.collision import CollisionChecker
    from lgp_binpick.motion.spheres import fit_sphere_model

    cfg = config or ModelCheckConfig()
    sm = fit_sphere_model(workcell) if sphere_model is None else sphere_model
    checker = CollisionChecker(workcell)
    model, data = workcell.model, workcell.model.createData()
    meshes = {k: _exact_meshes(workcell, k) for k in range(workcell.n_arms)}
    local = {}  # surface points and vertices of each mesh in its own frame
    for k in meshes:
        for _, _, _, path, _ in meshes[k]:
            if path not in local:
                V, F = _stl(path)
                local[path] = (surface_grid(V, F, cfg.spacing), V)
    worst: dict[str, dict[str, float]] = {m: {} for m in MODELS}
    rng = np.random.default_rng(cfg.seed)
    openings0 = workcell._gripper_opening.copy()
    n_points = 0
    try:
        for _ in range(int(cfg.states)):
            q = workcell.random_configuration(rng)
            for k in range(workcell.n_arms):
                workcell.set_gripper(k, float(rng.uniform(0.0, 2 * PANDA_FINGER_TRAVEL)))
            pin.forwardKinematics(model, data, q)
            # the hulls' and capsules' finger placements follow the openings when asked for
            models = {"collision_model": workcell.geom_model, "convex_hulls": checker.convex_geometry_model(),
                      "capsules": checker.capsule_geometry_model()}
            placements = {}
            for name, gm in models.items():
                gd = pin.GeometryData(gm)
                pin.updateGeometryPlacements(model, data, gm, gd)
                placements[name] = gd.oMg
            centers = sm.centers(workcell, q)
            n_points = 0
            for k, items in meshes.items():
                y = workcell._hand_y_in_joint(workcell.arm(k))
                for link, j, T, path, sign in items:
                    T_world = data.oMi[j] * pin.SE3(np.eye(3), sign * 0.5 * workcell.gripper_opening(k) * y) * T
                    dense, verts = (X @ T_world.rotation.T + T_world.translation for X in local[path])
                    n_points += len(dense)
                    for name, gm in models.items():
                        pieces = [(go.geometry, placements[name][gid]) for gid, go in enumerate(gm.geometryObjects)
                                  if workcell.geometry_arm(gid) == k and workcell.geometry_link(gid) == link]
                        u = _union_outside(dense, verts, pieces)
                        worst[name][link] = max(worst[name].get(link, 0.0), u)
                    idx = [i for i, s in enumerate(sm.spheres) if s.arm == k and s.link == link]
                    D = np.min([np.linalg.norm(dense - centers[i], axis=1) - sm.spheres[i].radius for i in idx], axis=0)
                    worst["spheres"][link] = max(worst["spheres"].get(link, 0.0), float(max(0.0, D.max())))
    finally:
        for k in range(workcell.n_arms):
            workcell.set_gripper(k, float(openings0[k]))
    links = list(worst["spheres"])
    per_link = {link: max(worst[m][link] for m in MODELS) for link in links}
    m_w, l_w = max(((m, link) for m in MODELS for link in links), key=lambda ml: worst[ml[0]][ml[1]])
    return ModelCheckResult(workcell.name, worst, per_link, worst[m_w][l_w], m_w, l_w, int(cfg.states),
                            float(cfg.spacing), int(cfg.seed), n_points)
