"""A viser scene of one copy of a workcell and its problem, built from the Workcell and the Problem only.

Node names (``root`` is ``/A`` for the first copy, ``/B`` for a second one)::

    {root}                        frame at the copy's offset (side-by-side views shift the second copy)
    {root}/{arm}                  one frame per arm (a0, a1...): its visibility is the arm toggle
    {root}/{arm}/{geometry}       one mesh per collision geometry of the arm (panda_link0_0 ... the STL
                                  meshes of example-robot-data, and the finger boxes) at its world placement
    {root}/env/{name}             table and bin walls (the ``env/`` geometries of the Coal model)
    {root}/env/drop_zone_{arm}    one drop zone per arm (cell file)
    {root}/env/camera             the overhead camera's frustum (cell file, OpenCV frame)
    {root}/objects/{id}_{kind}/part{j}   the problem's objects (primitives, or their visual mesh)
    {root}/spheres                the collision-sphere layer (optional)

A link node's pose is expressed in its copy's root frame and equals Pinocchio's geometry placement
``oMg`` (``pin.updateGeometryPlacements``) for the state shown. Colours: every arm mesh of a copy has the
copy's colour (magenta for ``A``, teal for ``B``) so that the arms stand out in screenshots.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Sequence
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from lgp_binpick.errors import InvalidInputError, UnknownNameError
from lgp_binpick.transforms import quat_wxyz_from_matrix
from lgp_binpick.workcell import ENV_PREFIX, Workcell

log = logging.getLogger(__name__)

#: Colours [0-255 RGB] of the arms of each copy: distinctive hues that nothing else in the scene uses.
ARM_COLORS = {"A": (230, 40, 190), "B": (20, 180, 200)}
TABLE_COLOR = (170, 150, 125)
WALL_COLOR = (120, 95, 70)
DROP_ZONE_COLOR = (60, 170, 60)
SPHERE_COLOR = (250, 210, 40)


@dataclass(frozen=True)
class CollisionSphere:
    """A sphere attached to a frame of the workcell model (the optimiser's collision model).

    Attributes:
        frame: Pinocchio frame name (``a0/panda_link3``).
        center: centre in that frame (3,) [m].
        radius: [m], positive.
    """

    frame: str
    center: tuple[float, float, float]
    radius: float

    def __post_init__(self):
        c = tuple(float(x) for x in np.asarray(self.center, float).reshape(-1))
        if len(c) != 3 or not np.all(np.isfinite(c)):
            raise InvalidInputError(f"sphere on {self.frame}: centre must be 3 finite numbers, got {self.center}")
        if not np.isfinite(self.radius) or self.radius <= 0:
            raise InvalidInputError(f"sphere on {self.frame}: radius must be positive [m], got {self.radius}")
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "radius", float(self.radius))


def as_spheres(spheres) -> list[CollisionSphere]:
    """Spheres from :class:`CollisionSphere` objects or ``(frame, centre, radius)`` triples (any sequence)."""
    out = []
    for s in spheres:
        if isinstance(s, CollisionSphere):
            out.append(s)
        else:
            frame, center, radius = s
            out.append(CollisionSphere(str(frame), center, float(radius)))
    return out


def link_bounding_spheres(workcell: Workcell) -> list[CollisionSphere]:
    """One bounding sphere per STL link mesh of every arm (centre of the mesh's bounding box, radius to its
    farthest vertex). A crude sphere model to show the sphere layer before the optimiser's own is at hand."""
    out = []
    for go in workcell.geom_model.geometryObjects:
        if not isinstance(go.geometry, coal.BVHModelBase):
            continue
        m = _stl(go.meshPath)
        v = np.asarray(m.vertices, float) * np.asarray(go.meshScale, float)
        c = 0.5 * (v.min(0) + v.max(0))
        r = float(np.linalg.norm(v - c, axis=1).max())
        c_frame = go.placement.act(c)  # the geometry's placement in its parent joint ...
        frame = workcell.model.frames[go.parentFrame]
        c_frame = frame.placement.actInv(c_frame)  # ... expressed in the parent frame
        out.append(CollisionSphere(frame.name, tuple(c_frame), r))
    return out


@functools.cache
def _stl(path: str):
    import trimesh

    return trimesh.load(path, force="mesh")


def geometry_mesh(go: pin.GeometryObject):
    """Vertices (V, 3) [m] and faces (F, 3) of one collision geometry in its own frame."""
    import trimesh

    g = go.geometry
    if isinstance(g, coal.BVHModelBase):
        m = _stl(go.meshPath)
        return np.asarray(m.vertices, float) * np.asarray(go.meshScale, float), np.asarray(m.faces)
    if isinstance(g, coal.Box):
        m = trimesh.creation.box(extents=2 * np.asarray(g.halfSide))
    elif isinstance(g, coal.Sphere):
        m = trimesh.creation.icosphere(2, g.radius)
    elif isinstance(g, coal.Cylinder):
        m = trimesh.creation.cylinder(g.radius, 2 * g.halfLength)
    elif isinstance(g, coal.Capsule):
        m = trimesh.creation.capsule(2 * g.halfLength, g.radius)
    else:
        raise InvalidInputError(f"geometry {go.name}: cannot draw a {type(g).__name__}")
    return np.asarray(m.vertices, float), np.asarray(m.faces)


def primitive_mesh(kind: str, size: Sequence[float]):
    """Vertices and faces of an object primitive (:class:`lgp_binpick.objects.Primitive`) in its frame."""
    import trimesh

    if kind == "box":
        m = trimesh.creation.box(extents=size)
    elif kind == "cylinder":
        m = trimesh.creation.cylinder(size[0], size[1])
    elif kind == "capsule":
        m = trimesh.creation.capsule(size[1], size[0])
    elif kind == "sphere":
        m = trimesh.creation.icosphere(2, size[0])
    else:
        raise InvalidInputError(f"unknown primitive kind {kind!r}; valid: box, cylinder, capsule, sphere")
    return np.asarray(m.vertices, float), np.asarray(m.faces)


def _rgb(rgba) -> tuple[int, int, int]:
    return tuple(int(round(255 * float(c))) for c in rgba[:3])


class CellScene:
    """One copy of a workcell (and a problem's objects) in a viser scene, posed by :meth:`set_state`.

    Args:
        scene: a viser ``SceneApi`` (``server.scene``).
        workcell: the cell; its geometry model is the only description drawn.
        problem: a :class:`~lgp_binpick.problem.Problem` whose objects are drawn (None: no objects).
        root: root node name (``/A``, ``/B``).
        offset: position of the copy's root frame in the viewer's world (3,) [m].
        color: RGB colour of the arm meshes (0-255).
        opacity: None for opaque, else 0...1 (a ghost copy).
        environment: draw table, bin, drop zones, camera and objects (False for a ghost over another copy).
        spheres: collision spheres to draw in a layer (``(frame, centre, radius)`` triples).
    """

    def __init__(
        self,
        scene,
        workcell: Workcell,
        problem=None,
        root: str = "/A",
        offset: Sequence[float] = (0.0, 0.0, 0.0),
        color: Sequence[int] = ARM_COLORS["A"],
        opacity: float | None = None,
        environment: bool = True,
        spheres=None,
    ):
        if problem is not None and problem.cell.name != workcell.name:
            raise InvalidInputError(f"problem {problem.name!r} is for cell {problem.cell.name!r}, not {workcell.name!r}")
        self.scene = scene
        self.workcell = workcell
        self.problem = problem
        self.root = root.rstrip("/")
        self.offset = np.asarray(offset, float).reshape(3)
        self.model = workcell.model
        self.data = workcell.model.createData()
        self.geom_data = pin.GeometryData(workcell.geom_model)
        self.root_frame = scene.add_frame(self.root, show_axes=False, position=self.offset)
        self.arm_frames = {a.name: scene.add_frame(f"{self.root}/{a.name}", show_axes=False) for a in workcell.arms}
        #: geometry id -> node handle of every arm geometry
        self.link_nodes: dict[int, object] = {}
        self.env_nodes: dict[str, object] = {}
        self.object_nodes: dict[str, object] = {}
        for gid, go in enumerate(workcell.geom_model.geometryObjects):
            k = workcell.geometry_arm(gid)
            if k is None:
                continue
            v, f = geometry_mesh(go)
            arm = workcell.arms[k].name
            name = f"{self.root}/{arm}/{go.name[len(arm) + 1:]}"
            self.link_nodes[gid] = scene.add_mesh_simple(name, v, f, color=tuple(color), opacity=opacity)
        if environment:
            self._add_environment()
            if problem is not None:
                self._add_objects(problem)
        self.spheres: list[CollisionSphere] = []
        self.sphere_node = None
        self._sphere_frames: list[int] = []
        if spheres is not None:
            self.set_spheres(spheres)
        self.q = np.asarray(workcell.q_home, float).copy()
        self.set_state(self.q)

    # ------------------------------------------------------------------------------------ building
    def _add_environment(self) -> None:
        w, sc, r = self.workcell, self.scene, self.root
        for go in w.geom_model.geometryObjects:
            if not go.name.startswith(ENV_PREFIX):
                continue
            name = go.name[len(ENV_PREFIX):]
            M = go.placement  # environment geometries hang on the universe joint: placement = world pose
            if isinstance(go.geometry, coal.Box):
                self.env_nodes[name] = sc.add_box(
                    f"{r}/env/{name}", color=TABLE_COLOR if name == "table" else WALL_COLOR,
                    dimensions=tuple(2 * np.asarray(go.geometry.halfSide)), position=M.translation,
                    wxyz=quat_wxyz_from_matrix(M.rotation))
            else:
                v, f = geometry_mesh(go)
                self.env_nodes[name] = sc.add_mesh_simple(f"{r}/env/{name}", v, f, color=WALL_COLOR, position=M.translation,
                                                          wxyz=quat_wxyz_from_matrix(M.rotation))
        spec = w.spec
        for a in spec.arms:
            z = a.drop_zone
            if z is None:
                continue
            self.env_nodes[f"drop_zone_{a.name}"] = sc.add_box(
                f"{r}/env/drop_zone_{a.name}", color=DROP_ZONE_COLOR, dimensions=(z.size[0], z.size[1], 0.004),
                position=(z.center[0], z.center[1], z.center[2] + 0.002), opacity=0.6)
        cam = spec.camera
        if cam is None:
            return
        T = cam.T_world_camera
        self.env_nodes["camera"] = sc.add_camera_frustum(
            f"{r}/env/camera", fov=np.radians(cam.fovy_deg), aspect=cam.width / cam.height, scale=0.08,
            color=(40, 40, 40), position=T[:3, 3], wxyz=quat_wxyz_from_matrix(T[:3, :3]))

    def _add_objects(self, problem) -> None:
        for o in problem.objects:
            spec = problem.spec(o)
            base = f"{self.root}/objects/{o.id}_{o.kind}"
            T = o.T_world_object
            node = self.scene.add_frame(base, show_axes=False, position=T[:3, 3], wxyz=quat_wxyz_from_matrix(T[:3, :3]))
            self.object_nodes[base] = node
            color = _rgb(spec.rgba)
            if spec.is_mesh:
                import trimesh

                m = trimesh.load(spec.visual_mesh_path(), force="mesh")
                self.scene.add_mesh_simple(f"{base}/part0", np.asarray(m.vertices), np.asarray(m.faces), color=color)
                continue
            for j, p in enumerate(spec.primitives):
                v, f = primitive_mesh(p.kind, p.size)
                P = p.T_object_part
                self.scene.add_mesh_simple(f"{base}/part{j}", v, f, color=color, position=P[:3, 3],
                                           wxyz=quat_wxyz_from_matrix(P[:3, :3]))

    def set_spheres(self, spheres) -> None:
        """Draw ``spheres`` (:class:`CollisionSphere` or ``(frame, centre, radius)`` triples) as one layer.

        Raises:
            UnknownNameError: a frame that the workcell model does not have (lists the valid frames).
        """
        spheres = as_spheres(spheres)
        names = [f.name for f in self.model.frames]
        ids = []
        for s in spheres:
            if not self.model.existFrame(s.frame):
                raise UnknownNameError("frame", s.frame, names)
            ids.append(self.model.getFrameId(s.frame))
        self.spheres, self._sphere_frames = spheres, ids
        if self.sphere_node is not None:
            self.sphere_node.remove()
            self.sphere_node = None
        if not spheres:
            return
        import trimesh

        ico = trimesh.creation.icosphere(2, 1.0)
        n = len(spheres)
        self.sphere_node = self.scene.add_batched_meshes_simple(
            f"{self.root}/spheres", np.asarray(ico.vertices), np.asarray(ico.faces),
            batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)), batched_positions=np.zeros((n, 3)),
            batched_scales=np.array([s.radius for s in spheres]), batched_colors=SPHERE_COLOR, opacity=0.45,
            lod="off")
        if hasattr(self, "q"):
            self.set_state(self.q)

    # --------------------------------------------------------------------------------------- state
    def sphere_centres(self) -> np.ndarray:
        """World centres (N, 3) [m] of the sphere layer at the current state (in the copy's root frame)."""
        return np.array([self.data.oMf[f].act(np.asarray(s.center)) for s, f in zip(self.spheres, self._sphere_frames, strict=True)]).reshape(-1, 3)

    def set_state(self, q) -> None:
        """Pose every arm geometry (and the spheres) for the full configuration ``q`` [rad]."""
        q = self.workcell.check_q(q, "viewer state")
        self.q = q
        wm = self.workcell
        pin.framesForwardKinematics(self.model, self.data, q)
        pin.updateGeometryPlacements(self.model, self.data, wm.geom_model, self.geom_data)
        for gid, node in self.link_nodes.items():
            M = self.geom_data.oMg[gid]
            node.position = M.translation
            node.wxyz = quat_wxyz_from_matrix(M.rotation)
        if self.sphere_node is not None:
            self.sphere_node.batched_positions = self.sphere_centres().astype(np.float32)

    def set_arm_visible(self, arm: int | str, visible: bool) -> None:
        self.arm_frames[self.workcell.arm(arm).name].visible = bool(visible)

    def set_spheres_visible(self, visible: bool) -> None:
        if self.sphere_node is not None:
            self.sphere_node.visible = bool(visible)

    def link_pose(self, gid: int) -> pin.SE3:
        """Pose of the node of arm geometry ``gid`` in the copy's root frame, read back from the viser handle."""
        from lgp_binpick.transforms import matrix_from_quat_wxyz

        node = self.link_nodes[gid]
        return pin.SE3(matrix_from_quat_wxyz(np.asarray(node.wxyz)), np.asarray(node.position, float))

    def remove(self) -> None:
        self.root_frame.remove()
