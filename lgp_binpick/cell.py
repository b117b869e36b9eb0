"""Cell files: the one description of a multi-arm workcell.

A cell file (TOML) gives the arm model, base poses, home configurations, the table, the gripper parameters
and what else the cell has: a bin, an overhead camera, a drop zone per arm (each optional: a motion-planning
cell has none of them) and free obstacles (boxes, cylinders, meshes). Pinocchio, Coal and MuJoCo models are
all built from the :class:`CellSpec` parsed here; nothing else describes a cell. Shipped cells live in the
top-level ``robots/`` folder (importable as ``lgp_binpick.robots``); any other file can be given by path.
Every key, with its unit, is in ``docs/cells.md``.

What needs a section asks for it with :meth:`CellSpec.require` (bin problems, perception, the loop), which
raises :class:`~lgp_binpick.errors.MissingSectionError` naming the file and the missing section.

An arm's base stands either *on the table top* (base z = the top's height, (x, y) over the table; its base
link then rests on the table and that pair is not checked), or anywhere else where its base link
(``panda_link0``'s collision mesh) does not intersect the table: beside the table, on a pedestal, or below
the top of a table whose outline leaves room for it. A table with a cut-out is a smaller table plus obstacle
boxes around the cut-out.

Units: metres, radians (the camera's field of view in degrees, as the field name says).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from lgp_binpick.errors import CellFileError, InvalidInputError, MissingSectionError, UnknownNameError

ARM_DOF = {"panda": 7}
#: Maximum reach of each arm model from its shoulder axis [m] (Franka Emika Panda datasheet: 855 mm).
ARM_REACH = {"panda": 0.855}


@dataclass(frozen=True)
class DropZone:
    """Rectangle on the table where an arm releases what it picked, optionally a tray with walls around it.

    Attributes:
        center: (x, y, z) of the zone's centre on the table [m].
        size: (length x, width y) [m], inside the walls if there are any.
        wall_height: height of the tray's walls around the rectangle [m]; 0 (the default): a flat zone,
            from which an object that bounces or rolls after its release can leave.
        wall_thickness: [m].
    """

    center: tuple[float, float, float]
    size: tuple[float, float]
    wall_height: float = 0.0
    wall_thickness: float = 0.01

    def tray(self) -> BinSpec | None:
        """The tray around the zone as an open box (its floor the zone's plane); None for a flat zone."""
        if self.wall_height <= 0:
            return None
        return BinSpec(self.center[:2], (*self.size, self.wall_height), self.wall_thickness)

    def walls(self) -> dict[str, BoxSpec]:
        """The tray's four walls as boxes standing on the zone's plane, keyed like :meth:`BinSpec.walls`
        (none for a flat zone)."""
        tray = self.tray()
        return {} if tray is None else tray.walls(self.center[2])

    def contains(self, xy, margin: float = 0.0) -> bool:
        """Whether the point (x, y) [m] lies inside the zone grown by ``margin`` [m]."""
        return (
            abs(float(xy[0]) - self.center[0]) <= self.size[0] / 2 + margin
            and abs(float(xy[1]) - self.center[1]) <= self.size[1] / 2 + margin
        )

    def holds(self, point, ceiling: float) -> bool:
        """Whether an object whose centre of mass is at ``point`` (x, y, z) [m] lies in the zone: over its
        rectangle and less than ``ceiling`` [m] above its plane.

        The executor passes the gripper's transfer height, from which objects are released over the zone, so
        a pile of released objects counts however high it grows (a fixed 0.1 m used to leave the top of a
        pile uncounted); whether an arm still holds the object is for the caller to check.
        """
        if not np.isfinite(ceiling) or ceiling <= 0:
            raise InvalidInputError(f"ceiling must be a finite height > 0 [m], got {ceiling}")
        z = float(point[2]) - self.center[2]
        return self.contains(point[:2]) and z < ceiling


@dataclass(frozen=True)
class ArmSpec:
    """One arm of the cell.

    Attributes:
        name: prefix of every joint, frame and geometry of this arm (``a0``, ``a1``...).
        base_xyz: base position in the world [m].
        base_rpy: base orientation, roll-pitch-yaw [rad].
        home: home configuration (7,) [rad].
        drop_zone: where this arm releases picked objects (None: the arm has none, e.g. in a
            motion-planning cell).
    """

    name: str
    base_xyz: tuple[float, float, float]
    base_rpy: tuple[float, float, float]
    home: tuple[float, ...]
    drop_zone: DropZone | None = None


@dataclass(frozen=True)
class BoxSpec:
    """An axis-aligned box: centre (x, y, z) [m] and size (x, y, z) [m]."""

    center: tuple[float, float, float]
    size: tuple[float, float, float]


#: Table shapes: a box, or a vertical cylinder (a round table) whose diameter is ``size[0]`` = ``size[1]``.
TABLE_SHAPES = ("box", "cylinder")


@dataclass(frozen=True)
class TableSpec(BoxSpec):
    """The table: a box, or with ``shape = "cylinder"`` a round table of diameter ``size[0]`` (= ``size[1]``)
    and thickness ``size[2]`` [m] centred on ``center`` [m]."""

    shape: str = "box"

    def __post_init__(self):
        if self.shape not in TABLE_SHAPES:
            raise InvalidInputError(f"table shape must be one of {TABLE_SHAPES}, got {self.shape!r}")
        if self.shape == "cylinder" and abs(self.size[0] - self.size[1]) > 1e-9:
            raise InvalidInputError(f"a round table's size[0] and size[1] are its diameter, got {self.size}")

    @property
    def radius(self) -> float:
        """Radius of a round table [m] (half the box's x size for a box)."""
        return self.size[0] / 2


#: Obstacle shapes of ``[[obstacles]]``.
OBSTACLE_SHAPES = ("box", "cylinder", "mesh")


@dataclass(frozen=True)
class ObstacleSpec:
    """A fixed obstacle of the cell, in the Coal model, the optimiser's sphere model and MuJoCo.

    Attributes:
        name: unique name (its geometry is ``env/<name>``).
        shape: ``"box"``, ``"cylinder"`` (axis along its local z) or ``"mesh"``.
        xyz: position of its centre (box, cylinder) or of the mesh's origin in the world [m].
        rpy: orientation, roll-pitch-yaw [rad].
        size: box: (x, y, z) edge lengths [m]; cylinder: (radius, length) [m]; mesh: scale (x, y, z) [-].
        mesh: path of the mesh file (STL or OBJ; relative paths are relative to the cell file).
    """

    name: str
    shape: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    size: tuple[float, ...] = (1.0, 1.0, 1.0)
    mesh: str = ""

    def __post_init__(self):
        if self.shape not in OBSTACLE_SHAPES:
            raise InvalidInputError(f"obstacle {self.name!r}: shape must be one of {OBSTACLE_SHAPES}, got {self.shape!r}")
        n = 2 if self.shape == "cylinder" else 3
        if len(self.size) != n or any(not (math.isfinite(v) and v > 0) for v in self.size):
            raise InvalidInputError(f"obstacle {self.name!r}: a {self.shape}'s size must be {n} positive numbers, got {self.size}")
        if self.shape == "mesh" and not self.mesh:
            raise InvalidInputError(f"obstacle {self.name!r}: a mesh obstacle needs a mesh file")

    @property
    def T_world_obstacle(self) -> np.ndarray:
        """Pose (4, 4) of the obstacle's frame in the world."""
        from lgp_binpick.transforms import rpy_to_matrix

        T = np.eye(4)
        T[:3, :3] = rpy_to_matrix(self.rpy)
        T[:3, 3] = self.xyz
        return T


@dataclass(frozen=True)
class BinSpec:
    """An open box standing on the table, or with a wall height of 0 an area of the flat table (the paper's
    "objects lie on a flat surface"): no walls, the same floor, placement and bookkeeping.

    Attributes:
        center: (x, y) of the centre of the bin floor [m] (the floor is the table top).
        inner_size: inner length (x), width (y) and wall height [m] (0: no walls).
        wall_thickness: [m].
        table_margin: the strip of table beyond the walls' outer faces [m] whose objects (knocked out of
            the bin) the bin-picking loop picks as well, by default
            (:attr:`~lgp_binpick.loop.config.PerceptionConfig.table_margin`); 0: the bin only. It should
            lie in the camera's view and the arms' reach.
    """

    center: tuple[float, float]
    inner_size: tuple[float, float, float]
    wall_thickness: float
    table_margin: float = 0.0

    def walls(self, floor_z: float = 0.0) -> dict[str, BoxSpec]:
        """The four walls as boxes, keyed ``wall_xneg``, ``wall_xpos``, ``wall_yneg``, ``wall_ypos``; none for a
        wall height of 0 (an area on the flat table)."""
        cx, cy = self.center
        lx, ly, h = self.inner_size
        if h <= 0:
            return {}
        t = self.wall_thickness
        z = floor_z + h / 2
        return {
            "wall_xneg": BoxSpec((cx - lx / 2 - t / 2, cy, z), (t, ly + 2 * t, h)),
            "wall_xpos": BoxSpec((cx + lx / 2 + t / 2, cy, z), (t, ly + 2 * t, h)),
            "wall_yneg": BoxSpec((cx, cy - ly / 2 - t / 2, z), (lx, t, h)),
            "wall_ypos": BoxSpec((cx, cy + ly / 2 + t / 2, z), (lx, t, h)),
        }

    def floor_bounds(self, inset: float = 0.0) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) [m] of the bin's floor, ``inset`` [m] in from the walls' inner faces."""
        (cx, cy), (lx, ly, _) = self.center, self.inner_size
        return (cx - lx / 2 + inset, cx + lx / 2 - inset, cy - ly / 2 + inset, cy + ly / 2 - inset)

    def over_floor(self, xy) -> bool:
        """Whether the point (x, y) [m] lies over the bin's floor, within its walls' inner faces: an object or a
        grasp there is in the bin, one outside it on the table (over a wall's top included). The one test of
        both :meth:`~lgp_binpick.loop.pipeline.Pipeline.origin` and :func:`~lgp_binpick.loop.world.beside_bin`."""
        x0, x1, y0, y1 = self.floor_bounds()
        return x0 <= xy[0] <= x1 and y0 <= xy[1] <= y1

    def outer_corners(self) -> tuple[tuple[float, float], ...]:
        """(x, y) [m] of the four corners of the bin's outline, walls included."""
        lx, ly, _ = self.inner_size
        t = self.wall_thickness
        return tuple((self.center[0] + sx * (lx / 2 + t), self.center[1] + sy * (ly / 2 + t))
                     for sx in (-1, 1) for sy in (-1, 1))

    def contains(self, xyz, margin: float = 0.0) -> bool:
        """Whether a point [m] lies inside the bin's inner volume (grown by ``margin`` [m] sideways)."""
        lx, ly, h = self.inner_size
        return (
            abs(float(xyz[0]) - self.center[0]) <= lx / 2 + margin
            and abs(float(xyz[1]) - self.center[1]) <= ly / 2 + margin
            and -margin <= float(xyz[2]) <= h + 0.5
        )


@dataclass(frozen=True)
class CameraSpec:
    """A pinhole depth camera (OpenCV frame: x right, y down, z along the optical axis).

    Attributes:
        position: optical centre in the world [m].
        look_at: a point on the optical axis [m].
        up: world direction that appears as "up" in the image.
        width, height: image size [px].
        fovy_deg: vertical field of view [deg].
        near, far: clipping range [m].
    """

    position: tuple[float, float, float]
    look_at: tuple[float, float, float]
    up: tuple[float, float, float]
    width: int
    height: int
    fovy_deg: float
    near: float = 0.05
    far: float = 3.0

    @property
    def fy(self) -> float:
        """Focal length in pixels (square pixels, fx = fy)."""
        return 0.5 * self.height / math.tan(math.radians(self.fovy_deg) / 2)

    @property
    def K(self) -> np.ndarray:
        """Intrinsic matrix (3, 3) [px]."""
        f = self.fy
        return np.array([[f, 0.0, (self.width - 1) / 2], [0.0, f, (self.height - 1) / 2], [0.0, 0.0, 1.0]])

    @property
    def T_world_camera(self) -> np.ndarray:
        """Pose (4, 4) of the OpenCV camera frame in the world."""
        p = np.asarray(self.position, float)
        z = np.asarray(self.look_at, float) - p
        z /= np.linalg.norm(z)
        up = np.asarray(self.up, float)
        y = -(up - z * (z @ up))
        y /= np.linalg.norm(y)
        x = np.cross(y, z)
        T = np.eye(4)
        T[:3, :3] = np.column_stack([x, y, z])
        T[:3, 3] = p
        return T


@dataclass(frozen=True)
class GripperSpec:
    """Parallel-jaw gripper parameters.

    Attributes:
        max_opening: distance between the finger pads fully open [m].
        pregrasp_offset: stand-off of the pre-grasp pose along the approach axis [m].
        lift_height: lift after grasping [m].
        transfer_height: TCP height above the table while transferring [m].
        lift_shift: horizontal displacement of the TCP over the lift, away from the bin walls the depth image
            shows the grasped object against [m] (:func:`~lgp_binpick.perception.lift.lift_direction` sets the
            grasp's ``lift_direction``); 0: every lift goes straight up (the default).
        lift_reach: how far from the grasp the object is followed in the depth image to find the walls it
            lies against [m] (the longest stand-in is 0.216 m, and a grasp may hold it near one end).
        lift_gap: a wall counts when the object's seen points come within this of its inner face [m].
        lift_follow: how far beyond either end of the object's seen region, along the region's long axis, the
            depth image is followed over any pixel seen above the floor [m] (a knife's blade, 3 mm thick, or a
            screwdriver's shaft, 26 mm below its handle, continue the handle the region stops at:
            :func:`~lgp_binpick.perception.lift.follow_axis`); 0: not followed (the default).
    """

    max_opening: float = 0.08
    pregrasp_offset: float = 0.10
    lift_height: float = 0.20
    transfer_height: float = 0.30
    lift_shift: float = 0.0
    lift_reach: float = 0.22
    lift_gap: float = 0.01
    lift_follow: float = 0.0

    def __post_init__(self):
        bad = _lift_problem(vars(self))
        if bad is not None:
            raise InvalidInputError(f"gripper.{bad[0]}: {bad[1]}")


#: The ``[gripper]`` keys of the lift, each a distance >= 0 [m].
LIFT_KEYS = ("lift_shift", "lift_reach", "lift_gap", "lift_follow")


def _lift_problem(gripper: dict[str, float]) -> tuple[str, str] | None:
    """What is wrong with a gripper's lift keys (a :class:`GripperSpec`'s fields by name), as (key, what is valid),
    or None: each of :data:`LIFT_KEYS` is a distance >= 0 [m] and ``lift_shift`` is less than ``lift_height``.
    The one check behind both :class:`GripperSpec` (an :class:`InvalidInputError`) and a cell file's ``[gripper]``
    table (a :class:`CellFileError` that names the file too)."""
    for name in LIFT_KEYS:
        v = gripper[name]
        if not (math.isfinite(v) and v >= 0.0):
            return name, f"must be a distance >= 0 [m], got {v}"
    shift, height = gripper["lift_shift"], gripper["lift_height"]
    if shift >= height:
        return "lift_shift", f"must be less than lift_height {height} [m] (the lift rises more than it moves sideways), got {shift}"
    return None


#: The optional sections of a cell, as :meth:`CellSpec.require` names them.
SECTIONS = ("bin", "camera", "drop_zone")


@dataclass(frozen=True)
class CellSpec:
    """Everything a cell file says. Built by :func:`load_cell`.

    Attributes:
        bin, camera: None when the cell has none (a motion-planning cell); each arm's ``drop_zone`` likewise.
        obstacles: the free obstacles (``[[obstacles]]``).
        path: the file it was read from ('' for a cell built in Python).
    """

    name: str
    description: str
    robot_model: str
    tcp_frame: str
    arms: tuple[ArmSpec, ...]
    table: BoxSpec
    bin: BinSpec | None
    camera: CameraSpec | None
    gripper: GripperSpec
    path: str = field(default="", compare=False)
    obstacles: tuple[ObstacleSpec, ...] = ()

    def __post_init__(self):
        if not isinstance(self.table, TableSpec):
            object.__setattr__(self, "table", TableSpec(tuple(self.table.center), tuple(self.table.size)))

    @property
    def n_arms(self) -> int:
        return len(self.arms)

    def has(self, section: str) -> bool:
        """Whether the cell has ``section`` (one of :data:`SECTIONS`; ``drop_zone``: every arm has one)."""
        if section not in SECTIONS:
            raise UnknownNameError("cell section", section, SECTIONS)
        if section == "drop_zone":
            return all(a.drop_zone is not None for a in self.arms)
        return getattr(self, section) is not None

    def require(self, section: str, needed_by: str) -> None:
        """Raise :class:`~lgp_binpick.errors.MissingSectionError` (naming the file, the section and what needs
        it) unless the cell has ``section`` (see :meth:`has`)."""
        if not self.has(section):
            missing = (f"[{section}]" if section != "drop_zone" else
                       "a drop_zone on arms " + ", ".join(a.name for a in self.arms if a.drop_zone is None))
            raise MissingSectionError(self.path or f"<cell {self.name}>", section,
                                      f"cell {self.name} has no {missing}; {needed_by} needs it")

    @property
    def table_top(self) -> float:
        """Height of the table's top face [m]."""
        return self.table.center[2] + self.table.size[2] / 2

    def on_table(self, xy, margin: float = 0.0) -> bool:
        """Whether (x, y) [m] lies over the table top (shrunk by ``margin``)."""
        return _on_table(self.table, xy, margin)

    def base_on_table(self, arm: int) -> bool:
        """Whether arm ``arm``'s base stands on the table top (z at the top, (x, y) over the table)."""
        xyz = self.arms[arm].base_xyz
        return abs(xyz[2] - self.table_top) <= 1e-6 and self.on_table(xyz[:2])

    def walls(self) -> dict[str, BoxSpec]:
        """Every fixed wall of the cell as a box: the bin's (``wall_xneg`` ...) and those of the drop-zone
        trays (``<arm>_tray_wall_xneg`` ...; none for flat zones); none without a bin or zones."""
        out = {} if self.bin is None else dict(self.bin.walls(self.table_top))
        for a in self.arms:
            if a.drop_zone is not None:
                out.update({f"{a.name}_tray_{k}": b for k, b in a.drop_zone.walls().items()})
        return out


# --------------------------------------------------------------------------------------------- parsing


class _Reader:
    """Typed access to a TOML table that names the file and the dotted field on every error."""

    def __init__(self, path: str, data: dict, prefix: str = ""):
        self.path, self.data, self.prefix = path, data, prefix

    def _name(self, key: str) -> str:
        return f"{self.prefix}{key}"

    def error(self, key: str, message: str) -> CellFileError:
        return CellFileError(self.path, self._name(key), message)

    def table(self, key: str) -> _Reader:
        v = self.data.get(key)
        if not isinstance(v, dict):
            raise self.error(key, "missing table" if v is None else f"must be a table, got {type(v).__name__}")
        return _Reader(self.path, v, self._name(key) + ".")

    def str(self, key: str, default: str | None = None) -> str:
        v = self.data.get(key, default)
        if not isinstance(v, str) or not v:
            raise self.error(key, "missing" if v is None else f"must be a non-empty string, got {v!r}")
        return v

    def num(self, key: str, default: float | None = None, positive: bool = False) -> float:
        v = self.data.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.error(key, "missing" if v is None else f"must be a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise self.error(key, f"must be finite, got {v}")
        if positive and v <= 0:
            raise self.error(key, f"must be positive, got {v}")
        return v

    def vec(self, key: str, n: int, positive: bool = False, default=None) -> tuple[float, ...]:
        v = self.data.get(key, default)
        if not isinstance(v, list | tuple) or len(v) != n:
            raise self.error(key, "missing" if v is None else f"must be a list of {n} numbers, got {v!r}")
        out = []
        for i, x in enumerate(v):
            if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(float(x)):
                raise self.error(f"{key}[{i}]", f"must be a finite number, got {x!r}")
            if positive and x <= 0:
                raise self.error(f"{key}[{i}]", f"must be positive, got {x!r}")
            out.append(float(x))
        return tuple(out)


def _base_link_hits_table(model: str, arm: ArmSpec, table: TableSpec) -> bool:
    """Whether the arm's base link (its collision mesh at the base pose) intersects the table (Coal)."""
    import coal

    from lgp_binpick import assets
    from lgp_binpick.transforms import rpy_to_matrix

    mesh = coal.MeshLoader().load(str(assets.collision_mesh_path("link0", model)), np.ones(3))
    T_base = coal.Transform3s(rpy_to_matrix(arm.base_rpy), np.asarray(arm.base_xyz, float))
    if table.shape == "cylinder":
        geom = coal.Cylinder(table.radius, table.size[2])
    else:
        geom = coal.Box(*table.size)
    T_table = coal.Transform3s(np.eye(3), np.asarray(table.center, float))
    res = coal.CollisionResult()
    return bool(coal.collide(mesh, T_base, geom, T_table, coal.CollisionRequest(), res))


def _reject_unknown(r: _Reader, valid: tuple[str, ...]) -> None:
    for key in r.data:
        if key not in valid:
            raise r.error(key, f"unknown key; valid keys here: {', '.join(valid)}")


_TOP_KEYS = ("name", "description", "robot", "arms", "table", "bin", "camera", "gripper", "obstacles")


def _parse_obstacle(r: _Reader, i: int, path: str) -> ObstacleSpec:
    _reject_unknown(r, ("name", "shape", "xyz", "rpy", "size", "radius", "length", "mesh", "scale"))
    name = r.str("name", f"obstacle{i}")
    shape = r.str("shape")
    if shape not in OBSTACLE_SHAPES:
        raise r.error("shape", f"unknown shape {shape!r}; valid: {', '.join(OBSTACLE_SHAPES)}")
    xyz, rpy = r.vec("xyz", 3), r.vec("rpy", 3, default=[0, 0, 0])
    mesh = ""
    if shape == "box":
        size = r.vec("size", 3, positive=True)
    elif shape == "cylinder":
        size = (r.num("radius", positive=True), r.num("length", positive=True))
    else:
        size = r.vec("scale", 3, positive=True, default=[1, 1, 1])
        mesh_path = Path(r.str("mesh"))
        if not mesh_path.is_absolute() and path and not path.startswith("<"):
            mesh_path = Path(path).parent / mesh_path
        if not mesh_path.is_file():
            raise r.error("mesh", f"no mesh file {str(mesh_path)!r} (STL or OBJ, relative to the cell file)")
        mesh = str(mesh_path)
    for key, shapes in (("size", ("box",)), ("radius", ("cylinder",)), ("length", ("cylinder",)),
                        ("mesh", ("mesh",)), ("scale", ("mesh",))):
        if key in r.data and shape not in shapes:
            raise r.error(key, f"not a key of a {shape} obstacle (only of: {', '.join(shapes)})")
    return ObstacleSpec(name, shape, xyz, rpy, size, mesh)


def parse_cell(data: dict, path: str = "<cell>") -> CellSpec:
    """Validate a parsed cell file and build its :class:`CellSpec`.

    ``[bin]``, ``[camera]``, each arm's ``drop_zone`` and ``[[obstacles]]`` are optional; an unknown key is an
    error that lists the valid ones. The sections are read in the file's order of dependence (the robot model
    sets the arms' DOF, the table their footing), then the placements are checked against the whole cell.

    Raises:
        CellFileError: naming the file and the field that is wrong.
    """
    r = _Reader(path, data)
    _reject_unknown(r, _TOP_KEYS)
    name = r.str("name")
    model, tcp = _parse_robot(r.table("robot"))
    table = _parse_table(r.table("table"))
    arms = _parse_arms(r, model, table)
    binspec = _parse_bin(r.table("bin")) if "bin" in data else None
    cam = _parse_camera(r.table("camera")) if "camera" in data else None
    grip = _parse_gripper(r)
    obstacles = _parse_obstacles(r, arms, binspec)
    spec = CellSpec(name, str(data.get("description", "")), model, tcp, tuple(arms), table, binspec, cam, grip, path,
                    tuple(obstacles))
    if binspec is not None:
        _check_bin_placement(spec, r.table("bin"))
    _check_drop_zones(spec)
    return spec


def _parse_robot(robot: _Reader) -> tuple[str, str]:
    """The ``[robot]`` table: the arm model (a key of :data:`ARM_DOF`) and the TCP frame's name."""
    _reject_unknown(robot, ("model", "tcp_frame"))
    model = robot.str("model", "panda")
    if model not in ARM_DOF:
        raise robot.error("model", f"unknown arm model {model!r}; valid: {', '.join(ARM_DOF)}")
    return model, robot.str("tcp_frame", "panda_hand_tcp")


def _parse_table(table_r: _Reader) -> TableSpec:
    """The ``[table]`` table: a box (``size`` [m]) or a round table (``radius``, ``thickness`` [m])."""
    _reject_unknown(table_r, ("shape", "center", "size", "radius", "thickness"))
    shape = table_r.str("shape", "box")
    if shape not in TABLE_SHAPES:
        raise table_r.error("shape", f"unknown table shape {shape!r}; valid: {', '.join(TABLE_SHAPES)}")
    if shape == "cylinder":
        if "size" in table_r.data:
            raise table_r.error("size", "a round table (shape = \"cylinder\") takes radius and thickness, not size")
        d = 2 * table_r.num("radius", positive=True)
        return TableSpec(table_r.vec("center", 3), (d, d, table_r.num("thickness", positive=True)), "cylinder")
    for key in ("radius", "thickness"):
        if key in table_r.data:
            raise table_r.error(key, "a box table takes size = [x, y, z]; radius and thickness are a round table's")
    return TableSpec(table_r.vec("center", 3), table_r.vec("size", 3, positive=True))


def _parse_arms(r: _Reader, model: str, table: TableSpec) -> list[ArmSpec]:
    """The ``[[arms]]`` array: unique names, a home of the model's DOF, a base that clears the table."""
    raw_arms = r.data.get("arms")
    if not isinstance(raw_arms, list) or not raw_arms:
        raise r.error("arms", "must be a non-empty array of tables ([[arms]])")
    top = table.center[2] + table.size[2] / 2
    arms: list[ArmSpec] = []
    for i, a in enumerate(raw_arms):
        if not isinstance(a, dict):
            raise r.error(f"arms[{i}]", "must be a table")
        ar = _Reader(r.path, a, f"arms[{i}].")
        _reject_unknown(ar, ("name", "base_xyz", "base_rpy", "home", "drop_zone"))
        aname = ar.str("name", f"a{i}")
        if "/" in aname or any(x.name == aname for x in arms):
            raise ar.error("name", f"arm names must be unique and contain no '/', got {aname!r}")
        xyz = ar.vec("base_xyz", 3)
        zone = _parse_drop_zone(ar.table("drop_zone")) if "drop_zone" in a else None
        arm = ArmSpec(aname, xyz, ar.vec("base_rpy", 3, default=[0, 0, 0]), ar.vec("home", ARM_DOF[model]), zone)
        on_top = abs(xyz[2] - top) <= 1e-6 and _on_table(table, xyz[:2])
        if not on_top and _base_link_hits_table(model, arm, table):
            raise ar.error(
                "base_xyz",
                f"the base link at {xyz} intersects the table (top z={top}): a base stands on the table top "
                f"(z = {top}, inside its outline) or where its base link clears the table (beside it, above or below it)",
            )
        arms.append(arm)
    return arms


def _parse_drop_zone(dz: _Reader) -> DropZone:
    """An arm's ``drop_zone`` table: centre [m], size [m], optional tray walls (``wall_height`` 0: flat)."""
    _reject_unknown(dz, ("center", "size", "wall_height", "wall_thickness"))
    wall_h = dz.num("wall_height", 0.0)
    if wall_h < 0:
        raise dz.error("wall_height", f"must be >= 0 [m] (0: a flat zone), got {wall_h}")
    return DropZone(dz.vec("center", 3), dz.vec("size", 2, positive=True), wall_h,
                    dz.num("wall_thickness", 0.01, positive=True))


def _parse_bin(b: _Reader) -> BinSpec:
    """The ``[bin]`` table: centre (x, y) [m], inner size [m] (height 0: an area without walls), wall thickness,
    the strip of table beside it the loop clears too [m]."""
    _reject_unknown(b, ("center", "inner_size", "wall_thickness", "table_margin"))
    inner = b.vec("inner_size", 3)
    for i, what in enumerate(("length (x)", "width (y)")):
        if inner[i] <= 0:
            raise b.error(f"inner_size[{i}]", f"the {what} must be positive [m], got {inner[i]!r}")
    if inner[2] < 0:
        raise b.error("inner_size[2]", f"the wall height must be >= 0 [m] (0: an area on the flat table, no walls), got {inner[2]!r}")
    margin = b.num("table_margin", 0.0)
    if margin < 0:
        raise b.error("table_margin", f"must be >= 0 [m] (0: the loop picks from the bin only), got {margin!r}")
    return BinSpec(b.vec("center", 2), inner, b.num("wall_thickness", positive=True), margin)


def _parse_camera(c: _Reader) -> CameraSpec:
    """The ``[camera]`` table: pose by position / look-at / up [m], image size [px], field of view [deg]."""
    _reject_unknown(c, ("position", "look_at", "up", "width", "height", "fovy_deg", "near", "far"))
    cam = CameraSpec(
        c.vec("position", 3),
        c.vec("look_at", 3),
        c.vec("up", 3, default=[1, 0, 0]),
        int(c.num("width", positive=True)),
        int(c.num("height", positive=True)),
        c.num("fovy_deg", positive=True),
        c.num("near", 0.05, positive=True),
        c.num("far", 3.0, positive=True),
    )
    if not 1.0 < cam.fovy_deg < 170.0:
        raise c.error("fovy_deg", f"must be between 1 and 170 degrees, got {cam.fovy_deg}")
    axis = np.subtract(cam.look_at, cam.position)
    if np.linalg.norm(axis) < 1e-6 or np.linalg.norm(np.cross(axis, cam.up)) < 1e-6:
        raise c.error("up", "look_at must differ from position and up must not be parallel to the optical axis")
    return cam


def _parse_gripper(r: _Reader) -> GripperSpec:
    """The optional ``[gripper]`` table: opening and the pre-grasp, lift and transfer heights [m]."""
    g = r.data.get("gripper", {})
    gr = _Reader(r.path, g if isinstance(g, dict) else {}, "gripper.")
    keys = ("max_opening", "pregrasp_offset", "lift_height", "transfer_height", *LIFT_KEYS)
    _reject_unknown(gr, keys)
    default = GripperSpec()
    values = {k: gr.num(k, getattr(default, k), positive=k not in LIFT_KEYS) for k in keys}
    bad = _lift_problem(values)
    if bad is not None:
        raise gr.error(*bad)
    grip = GripperSpec(**values)
    if grip.max_opening > 0.08 + 1e-9:
        raise gr.error("max_opening", f"the Panda hand opens at most 0.08 m, got {grip.max_opening}")
    return grip


def _parse_obstacles(r: _Reader, arms: list[ArmSpec], binspec: BinSpec | None) -> list[ObstacleSpec]:
    """The ``[[obstacles]]`` array; names unique and distinct from the table's, the bin's and the trays' walls."""
    path = r.path
    raw_obs = r.data.get("obstacles", [])
    if not isinstance(raw_obs, list):
        raise r.error("obstacles", "must be an array of tables ([[obstacles]])")
    obstacles: list[ObstacleSpec] = []
    for i, o in enumerate(raw_obs):
        if not isinstance(o, dict):
            raise r.error(f"obstacles[{i}]", "must be a table")
        ob = _parse_obstacle(_Reader(path, o, f"obstacles[{i}]."), i, path)
        taken = {x.name for x in obstacles} | {"table"} | (set(binspec.walls()) if binspec else set()) | {
            f"{a.name}_tray_{k}" for a in arms for k in ("wall_xneg", "wall_xpos", "wall_yneg", "wall_ypos")}
        if ob.name in taken or "/" in ob.name:
            raise CellFileError(path, f"obstacles[{i}].name", f"obstacle names must be unique, contain no '/' and "
                                f"differ from the table's and the walls', got {ob.name!r}")
        obstacles.append(ob)
    return obstacles


def _check_bin_placement(spec: CellSpec, b: _Reader) -> None:
    """The bin stands on the table and lies within some arm's reach [m] (errors name ``bin.center``)."""
    binspec, arms, model = spec.bin, spec.arms, spec.robot_model
    lx, ly, _ = binspec.inner_size
    for corner in binspec.outer_corners():
        if not spec.on_table(corner):
            raise b.error("center", f"the bin (corner {corner}) does not stand on the table")
    # a bin that no arm can reach: every arm's base farther (horizontally) than its reach from the bin
    near = [
        math.hypot(max(abs(a.base_xyz[0] - binspec.center[0]) - lx / 2, 0.0), max(abs(a.base_xyz[1] - binspec.center[1]) - ly / 2, 0.0))
        for a in arms
    ]
    if min(near) > ARM_REACH[model]:
        raise b.error(
            "center",
            f"no arm can reach the bin: the nearest arm base is {min(near):.3f} m from the bin's inside, "
            f"beyond the {model} reach of {ARM_REACH[model]} m",
        )


def _check_drop_zones(spec: CellSpec) -> None:
    """Each arm's drop zone, and its tray's walls, stand on the table."""
    for i, a in enumerate(spec.arms):
        if a.drop_zone is None:
            continue
        if not spec.on_table(a.drop_zone.center[:2]):
            raise CellFileError(spec.path, f"arms[{i}].drop_zone.center", "the drop zone is not on the table")
        tray = a.drop_zone.tray()
        for corner in () if tray is None else tray.outer_corners():
            if not spec.on_table(corner):
                raise CellFileError(spec.path, f"arms[{i}].drop_zone.wall_height",
                                    f"the tray's walls (corner {corner}) do not stand on the table")


def _on_table(table: TableSpec, xy, margin: float = 0.0) -> bool:
    """Whether (x, y) [m] lies over the table top shrunk by ``margin`` [m] (a disc for a round table)."""
    c, s = table.center, table.size
    if table.shape == "cylinder":
        return math.hypot(xy[0] - c[0], xy[1] - c[1]) <= s[0] / 2 - margin
    return abs(xy[0] - c[0]) <= s[0] / 2 - margin and abs(xy[1] - c[1]) <= s[1] / 2 - margin


def cell_names() -> list[str]:
    """Names of the cells shipped in ``robots/``."""
    return sorted(p.name[:-5] for p in resources.files("lgp_binpick.robots").iterdir() if p.name.endswith(".toml"))


def load_cell(name_or_path: str | Path) -> CellSpec:
    """Load a shipped cell by name (``panda_dual``) or any cell file by path.

    Raises:
        UnknownNameError: a name that is neither a shipped cell nor an existing file (lists the valid names).
        CellFileError: a malformed file (names the file and the field).
    """
    if isinstance(name_or_path, CellSpec):
        return name_or_path
    s = str(name_or_path)
    p = Path(s)
    if p.suffix == ".toml" or p.exists() or "/" in s:
        if not p.is_file():
            raise UnknownNameError("cell", s, cell_names())
        text = p.read_text()
        where = str(p)
    else:
        f = resources.files("lgp_binpick.robots").joinpath(f"{s}.toml")
        if not f.is_file():
            raise UnknownNameError("cell", s, cell_names())
        text = f.read_text()
        where = str(f)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CellFileError(where, "<toml>", f"not valid TOML: {exc}") from exc
    return parse_cell(data, where)
