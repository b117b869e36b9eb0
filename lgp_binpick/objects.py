"""Objects: YCB stand-ins built from primitives, and real meshes loaded from a folder.

The default object set is made by this code: primitive stand-ins (boxes, cylinders, capsules) with the
principal (oriented-box) extents and the published masses of the paper's five YCB objects (banana, large
clamp, flat screwdriver, adjustable wrench, knife; Calli et al. 2015). Each stand-in carries its analytic
top-down antipodal grasps as *grasp segments*: a line in the object frame along which the TCP may sit, the
closing direction across it, and the width the fingers must open to.

Real meshes come from a folder in the layout ``<name>/visual.obj`` + ``<name>/collision_XX.stl`` (+ an
``objects.json`` with masses and inertias), chosen with ``--objects DIR``; the project ships none.
Object frames: origin at the centre of mass, z up when the object lies flat, x along its longest axis
(stand-ins; real meshes keep their source axes).
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import coal
import numpy as np

from lgp_binpick.errors import InvalidInputError, ProblemError, UnknownNameError
from lgp_binpick.grasps_mesh import GraspSegment
from lgp_binpick.types import Grasp

#: The paper's five YCB objects: published mass [kg] and principal extents (sorted, [m]) of the scans.
YCB_FACTS = {
    "banana": {"ycb_id": "011_banana", "mass": 0.066, "extents": (0.198, 0.069, 0.036)},
    "large_clamp": {"ycb_id": "051_large_clamp", "mass": 0.125, "extents": (0.165, 0.122, 0.036)},
    "screwdriver": {"ycb_id": "044_flat_screwdriver", "mass": 0.0984, "extents": (0.216, 0.035, 0.034)},
    "adjustable_wrench": {"ycb_id": "042_adjustable_wrench", "mass": 0.252, "extents": (0.203, 0.058, 0.014)},
    "knife": {"ycb_id": "032_knife", "mass": 0.031, "extents": (0.215, 0.020, 0.015)},
}


def _pose(xyz=(0.0, 0.0, 0.0), yaw: float = 0.0, roll: float = 0.0, pitch: float = 0.0) -> np.ndarray:
    from lgp_binpick.transforms import rpy_to_matrix

    T = np.eye(4)
    T[:3, :3] = rpy_to_matrix((roll, pitch, yaw))
    T[:3, 3] = xyz
    return T


@dataclass(frozen=True)
class Primitive:
    """A convex primitive part of a stand-in object.

    Attributes:
        kind: ``box`` (size = full lengths x, y, z), ``cylinder`` or ``capsule`` (size = radius, length of
            the axis segment, along the part's z axis), ``sphere`` (size = radius).
        size: see ``kind`` [m].
        T_object_part: pose (4, 4) of the part in the object frame.
    """

    kind: str
    size: tuple[float, ...]
    T_object_part: np.ndarray

    def coal_geometry(self) -> coal.CollisionGeometry:
        if self.kind == "box":
            return coal.Box(*self.size)
        if self.kind == "cylinder":
            return coal.Cylinder(self.size[0], self.size[1])
        if self.kind == "capsule":
            return coal.Capsule(self.size[0], self.size[1])
        if self.kind == "sphere":
            return coal.Sphere(self.size[0])
        raise InvalidInputError(f"unknown primitive kind {self.kind!r}; valid: box, cylinder, capsule, sphere")

    @property
    def volume(self) -> float:
        s = self.size
        if self.kind == "box":
            return s[0] * s[1] * s[2]
        if self.kind == "cylinder":
            return math.pi * s[0] ** 2 * s[1]
        if self.kind == "capsule":
            return math.pi * s[0] ** 2 * s[1] + 4 / 3 * math.pi * s[0] ** 3
        return 4 / 3 * math.pi * s[0] ** 3


@dataclass(frozen=True)
class ObjectSpec:
    """One kind of object.

    Attributes:
        name: kind name (``banana``...).
        mass: [kg].
        primitives: convex parts for the stand-ins (empty for meshes).
        grasp_segments: analytic grasps (stand-ins); meshes get sampled grasps.
        mesh_dir: folder of a real mesh object (``visual.obj``, ``collision_XX.stl``), None for stand-ins.
        inertia: inertia tensor about the COM (3, 3) [kg m^2], None to let the simulator compute it.
        rgba: display colour.
    """

    name: str
    mass: float
    primitives: tuple[Primitive, ...] = ()
    grasp_segments: tuple[GraspSegment, ...] = ()
    mesh_dir: str | None = None
    inertia: np.ndarray | None = None
    rgba: tuple[float, float, float, float] = (0.8, 0.6, 0.2, 1.0)
    sampled_grasps: tuple[GraspSegment, ...] = field(default=(), compare=False)

    @property
    def is_mesh(self) -> bool:
        return self.mesh_dir is not None

    def convex_piece_paths(self) -> list[Path]:
        if self.mesh_dir is None:
            return []
        return sorted(Path(self.mesh_dir).glob("collision_*.stl"))

    def visual_mesh_path(self) -> Path | None:
        return None if self.mesh_dir is None else Path(self.mesh_dir) / "visual.obj"

    def collision_geometries(self) -> list[tuple[coal.CollisionGeometry, np.ndarray]]:
        """Coal geometries with their poses in the object frame: the primitives, or the convex pieces."""
        if self.mesh_dir is None:
            return [(p.coal_geometry(), p.T_object_part) for p in self.primitives]
        return [(g, np.eye(4)) for g in _convex_pieces(str(self.mesh_dir))]

    def half_height(self) -> float:
        """Height of the COM above a flat support when the object lies flat [m] (its lowest point at z = 0)."""
        lo = 0.0
        for g, T in self.collision_geometries():
            g.computeLocalAABB()
            aabb = g.aabb_local
            corners = np.array([[x, y, z] for x in (aabb.min_[0], aabb.max_[0]) for y in (aabb.min_[1], aabb.max_[1]) for z in (aabb.min_[2], aabb.max_[2])])
            lo = min(lo, float((corners @ T[:3, :3].T + T[:3, 3])[:, 2].min()))
        return -lo

    def all_grasp_segments(self) -> tuple[GraspSegment, ...]:
        return self.grasp_segments or self.sampled_grasps

    def grasps(self, T_world_object, spacing: float = 0.01, max_tilt: float = math.radians(35), object_id: int | None = None) -> list[Grasp]:
        """Top-down antipodal grasps of this object at ``T_world_object`` (world frame).

        Grasps are spaced ``spacing`` [m] along each grasp segment. Parts tilted more than ``max_tilt``
        [rad] from lying flat give no top-down grasp. The TCP sits at the segment point; the yaw is the
        closing direction projected on the table plane.
        """
        T = np.asarray(T_world_object, float)
        R = T[:3, :3]
        if float(R[2, 2]) < math.cos(max_tilt):
            return []
        out = []
        for seg in self.all_grasp_segments():
            a, b = np.asarray(seg.a), np.asarray(seg.b)
            n = max(1, int(round(np.linalg.norm(b - a) / spacing)) + 1)
            c = R @ np.asarray(seg.closing)
            yaw = math.atan2(c[1], c[0])
            for s in np.linspace(0.0, 1.0, n) if n > 1 else [0.5]:
                p = T[:3, :3] @ (a + s * (b - a)) + T[:3, 3]
                out.append(Grasp(p, yaw, seg.width, quality=1.0, object_id=object_id))
        return out


# ------------------------------------------------------------------------------------------ stand-ins


def _standins() -> dict[str, ObjectSpec]:
    f = YCB_FACTS
    # banana: three capsules in an arc (length 0.198, width 0.069, height 0.036)
    r_b = 0.018
    mid = 0.08
    end_len = 0.055
    ang = math.radians(32)
    bx = mid / 2 + 0.5 * end_len * math.cos(ang)
    by = -0.5 * end_len * math.sin(ang)
    banana = ObjectSpec(
        "banana",
        f["banana"]["mass"],
        (
            Primitive("capsule", (r_b, mid), _pose((0, 0.0155, 0), roll=0, pitch=math.pi / 2)),
            Primitive("capsule", (r_b, end_len), _pose((bx, 0.0155 + by, 0), pitch=math.pi / 2, yaw=-ang)),
            Primitive("capsule", (r_b, end_len), _pose((-bx, 0.0155 + by, 0), pitch=math.pi / 2, yaw=ang)),
        ),
        (GraspSegment((-0.03, 0.0155, 0.0), (0.03, 0.0155, 0.0), (0.0, 1.0, 0.0), 2 * r_b),),
        rgba=(0.95, 0.85, 0.2, 1.0),
    )
    # large clamp: a handle bar plus a jaw across it (0.165 x 0.122 x 0.036)
    clamp = ObjectSpec(
        "large_clamp",
        f["large_clamp"]["mass"],
        (
            Primitive("box", (0.165, 0.03, 0.036), _pose((0.0, -0.046, 0.0))),
            Primitive("box", (0.03, 0.092, 0.03), _pose((0.0675, 0.015, -0.003))),
        ),
        (GraspSegment((-0.06, -0.046, 0.0), (0.04, -0.046, 0.0), (0.0, 1.0, 0.0), 0.03),),
        rgba=(0.15, 0.15, 0.15, 1.0),
    )
    # screwdriver: handle cylinder and a thin shaft (0.216 x 0.035 x 0.034)
    screwdriver = ObjectSpec(
        "screwdriver",
        f["screwdriver"]["mass"],
        (
            Primitive("cylinder", (0.017, 0.10), _pose((-0.058, 0.0, 0.0), pitch=math.pi / 2)),
            Primitive("cylinder", (0.004, 0.116), _pose((0.05, 0.0, -0.005), pitch=math.pi / 2)),
        ),
        (GraspSegment((-0.09, 0.0, 0.0), (-0.025, 0.0, 0.0), (0.0, 1.0, 0.0), 0.034),),
        rgba=(0.1, 0.3, 0.8, 1.0),
    )
    # adjustable wrench: flat handle and head (0.203 x 0.058 x 0.014)
    wrench = ObjectSpec(
        "adjustable_wrench",
        f["adjustable_wrench"]["mass"],
        (
            Primitive("box", (0.15, 0.025, 0.012), _pose((-0.0265, 0.0, -0.001))),
            Primitive("box", (0.053, 0.058, 0.014), _pose((0.075, 0.0, 0.0))),
        ),
        (GraspSegment((-0.09, 0.0, 0.0), (0.03, 0.0, 0.0), (0.0, 1.0, 0.0), 0.025),),
        rgba=(0.7, 0.7, 0.75, 1.0),
    )
    # knife: handle and a thin blade (0.215 x 0.020 x 0.015)
    knife = ObjectSpec(
        "knife",
        f["knife"]["mass"],
        (
            Primitive("box", (0.10, 0.020, 0.015), _pose((-0.0575, 0.0, 0.0))),
            Primitive("box", (0.115, 0.018, 0.003), _pose((0.05, 0.0, -0.004))),
        ),
        (GraspSegment((-0.09, 0.0, 0.0), (-0.02, 0.0, 0.0), (0.0, 1.0, 0.0), 0.020),),
        rgba=(0.85, 0.2, 0.2, 1.0),
    )
    return {o.name: o for o in (banana, clamp, screwdriver, wrench, knife)}


STANDINS: dict[str, ObjectSpec] = _standins()
#: The paper's object kinds, in its order.
PAPER_KINDS = ("banana", "large_clamp", "screwdriver", "adjustable_wrench", "knife")


# ------------------------------------------------------------------------------------------ meshes


@functools.cache
def _convex_pieces(mesh_dir: str) -> tuple[coal.ConvexBase, ...]:
    import trimesh

    out = []
    for p in sorted(Path(mesh_dir).glob("collision_*.stl")):
        m = trimesh.load(p, force="mesh")
        verts = np.asarray(m.vertices, float)
        out.append(_convex_from_points(verts))
    if not out:
        raise ProblemError(f"{mesh_dir}: no collision_XX.stl convex pieces")
    return tuple(out)


def _convex_from_points(verts: np.ndarray) -> coal.ConvexBase:
    bvh = coal.BVHModelOBBRSS()
    bvh.beginModel(0, len(verts))
    bvh.addVertices(np.asarray(verts, float))
    bvh.endModel()
    bvh.buildConvexHull(True, "Qt")
    return bvh.convex


@functools.cache
def visual_bvh(mesh_dir: str) -> coal.BVHModelOBBRSS:
    """The visual surface of a mesh object as a Coal BVH (exact mesh-to-mesh distances)."""
    import trimesh

    m = trimesh.load(Path(mesh_dir) / "visual.obj", force="mesh")
    bvh = coal.BVHModelOBBRSS()
    bvh.beginModel(len(m.faces), len(m.vertices))
    bvh.addVertices(np.asarray(m.vertices, float))
    bvh.addTriangles(np.asarray(m.faces, dtype=np.int64))
    bvh.endModel()
    return bvh


def load_object_set(folder: str | Path) -> dict[str, ObjectSpec]:
    """Real mesh objects from a folder laid out as ``<name>/visual.obj``, ``<name>/collision_XX.stl``.

    Masses and inertias are read from ``objects.json`` in the folder when present (keys ``mass_kg``,
    ``inertia_at_com_kg_m2``); otherwise a density of 1000 kg/m^3 on the visual mesh's volume is assumed.
    Grasps are sampled on the visual surface (:func:`lgp_binpick.grasps_mesh.sample_antipodal_grasps`).

    Raises:
        ProblemError: a missing folder, or an object folder without its files (names the file).
    """
    import trimesh

    root = Path(folder)
    if not root.is_dir():
        raise ProblemError(f"object folder {root} does not exist")
    meta = {}
    if (root / "objects.json").is_file():
        try:
            meta = json.loads((root / "objects.json").read_text())
        except json.JSONDecodeError as exc:
            raise ProblemError(f"{root / 'objects.json'}: not valid JSON: {exc}") from exc
    out = {}
    palette = [(0.95, 0.85, 0.2, 1), (0.15, 0.15, 0.15, 1), (0.1, 0.3, 0.8, 1), (0.7, 0.7, 0.75, 1), (0.85, 0.2, 0.2, 1)]
    for i, d in enumerate(sorted(p for p in root.iterdir() if p.is_dir())):
        if not (d / "visual.obj").is_file():
            raise ProblemError(f"{d}: missing visual.obj (expected <name>/visual.obj and <name>/collision_XX.stl)")
        if not list(d.glob("collision_*.stl")):
            raise ProblemError(f"{d}: no collision_XX.stl convex pieces")
        m = meta.get(d.name, {})
        if "mass_kg" in m:
            mass = float(m["mass_kg"])
        else:
            mass = 1000.0 * abs(float(trimesh.load(d / "visual.obj", force="mesh").volume))
        inertia = np.asarray(m["inertia_at_com_kg_m2"], float) if "inertia_at_com_kg_m2" in m else None
        spec = ObjectSpec(d.name, mass, mesh_dir=str(d.resolve()), inertia=inertia, rgba=palette[i % len(palette)])
        from lgp_binpick.grasps_mesh import sample_antipodal_grasps

        segs = sample_antipodal_grasps(d / "visual.obj")
        object.__setattr__(spec, "sampled_grasps", tuple(segs))
        out[d.name] = spec
    if not out:
        raise ProblemError(f"object folder {root} holds no object folders")
    return out


def object_library(objects_dir: str | Path | None = None) -> dict[str, ObjectSpec]:
    """The stand-ins, or the mesh objects of ``objects_dir``."""
    return dict(STANDINS) if objects_dir is None else load_object_set(objects_dir)


def get_object(name: str, library: dict[str, ObjectSpec] | None = None) -> ObjectSpec:
    lib = STANDINS if library is None else library
    if name not in lib:
        raise UnknownNameError("object", name, lib)
    return lib[name]
