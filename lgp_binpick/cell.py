"""Cell files: the one description of a multi-arm workcell.

A cell file (TOML) gives the arm model, base poses, home configurations, table and bin geometry, the
overhead camera, one drop zone per arm and the gripper parameters. Pinocchio, Coal and MuJoCo models are all
built from the :class:`CellSpec` parsed here; nothing else describes a cell. Shipped cells live in the
top-level ``robots/`` folder (importable as ``lgp_binpick.robots``); any other file can be given by path.

Units: metres, radians (the camera's field of view in degrees, as the field name says).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from lgp_binpick.errors import CellFileError, InvalidInputError, UnknownNameError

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
        drop_zone: where this arm releases picked objects.
    """

    name: str
    base_xyz: tuple[float, float, float]
    base_rpy: tuple[float, float, float]
    home: tuple[float, ...]
    drop_zone: DropZone


@dataclass(frozen=True)
class BoxSpec:
    center: tuple[float, float, float]
    size: tuple[float, float, float]


@dataclass(frozen=True)
class BinSpec:
    """An open box standing on the table, or with a wall height of 0 an area of the flat table (the paper's
    "objects lie on a flat surface"): no walls, the same floor, placement and bookkeeping.

    Attributes:
        center: (x, y) of the centre of the bin floor [m] (the floor is the table top).
        inner_size: inner length (x), width (y) and wall height [m] (0: no walls).
        wall_thickness: [m].
    """

    center: tuple[float, float]
    inner_size: tuple[float, float, float]
    wall_thickness: float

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
    """

    max_opening: float = 0.08
    pregrasp_offset: float = 0.10
    lift_height: float = 0.20
    transfer_height: float = 0.30


@dataclass(frozen=True)
class CellSpec:
    """Everything a cell file says. Built by :func:`load_cell`."""

    name: str
    description: str
    robot_model: str
    tcp_frame: str
    arms: tuple[ArmSpec, ...]
    table: BoxSpec
    bin: BinSpec
    camera: CameraSpec
    gripper: GripperSpec
    path: str = field(default="", compare=False)

    @property
    def n_arms(self) -> int:
        return len(self.arms)

    @property
    def table_top(self) -> float:
        """Height of the table's top face [m]."""
        return self.table.center[2] + self.table.size[2] / 2

    def on_table(self, xy, margin: float = 0.0) -> bool:
        """Whether (x, y) [m] lies over the table top (shrunk by ``margin``)."""
        c, s = self.table.center, self.table.size
        return abs(xy[0] - c[0]) <= s[0] / 2 - margin and abs(xy[1] - c[1]) <= s[1] / 2 - margin

    def walls(self) -> dict[str, BoxSpec]:
        """Every fixed wall of the cell as a box: the bin's (``wall_xneg`` ...) and those of the drop-zone
        trays (``<arm>_tray_wall_xneg`` ...; none for flat zones)."""
        out = dict(self.bin.walls(self.table_top))
        for a in self.arms:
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


def parse_cell(data: dict, path: str = "<cell>") -> CellSpec:
    """Validate a parsed cell file and build its :class:`CellSpec`.

    Raises:
        CellFileError: naming the file and the field that is wrong.
    """
    r = _Reader(path, data)
    name = r.str("name")
    robot = r.table("robot")
    model = robot.str("model", "panda")
    if model not in ARM_DOF:
        raise robot.error("model", f"unknown arm model {model!r}; valid: {', '.join(ARM_DOF)}")
    tcp = robot.str("tcp_frame", "panda_hand_tcp")
    dof = ARM_DOF[model]
    table_r = r.table("table")
    table = BoxSpec(table_r.vec("center", 3), table_r.vec("size", 3, positive=True))
    raw_arms = data.get("arms")
    if not isinstance(raw_arms, list) or not raw_arms:
        raise r.error("arms", "must be a non-empty array of tables ([[arms]])")
    top = table.center[2] + table.size[2] / 2
    arms = []
    for i, a in enumerate(raw_arms):
        if not isinstance(a, dict):
            raise r.error(f"arms[{i}]", "must be a table")
        ar = _Reader(path, a, f"arms[{i}].")
        aname = ar.str("name", f"a{i}")
        if "/" in aname or any(x.name == aname for x in arms):
            raise ar.error("name", f"arm names must be unique and contain no '/', got {aname!r}")
        xyz = ar.vec("base_xyz", 3)
        if not (abs(xyz[0] - table.center[0]) <= table.size[0] / 2 and abs(xyz[1] - table.center[1]) <= table.size[1] / 2):
            raise ar.error("base_xyz", f"base {xyz} is outside the table (centre {table.center}, size {table.size})")
        if abs(xyz[2] - top) > 1e-6 and xyz[2] < top:
            raise ar.error("base_xyz", f"base z={xyz[2]} is below the table top z={top}")
        dz = ar.table("drop_zone")
        wall_h = dz.num("wall_height", 0.0)
        if wall_h < 0:
            raise dz.error("wall_height", f"must be >= 0 [m] (0: a flat zone), got {wall_h}")
        zone = DropZone(dz.vec("center", 3), dz.vec("size", 2, positive=True), wall_h,
                        dz.num("wall_thickness", 0.01, positive=True))
        arms.append(ArmSpec(aname, xyz, ar.vec("base_rpy", 3, default=[0, 0, 0]), ar.vec("home", dof), zone))
    b = r.table("bin")
    inner = b.vec("inner_size", 3)
    for i, what in enumerate(("length (x)", "width (y)")):
        if inner[i] <= 0:
            raise b.error(f"inner_size[{i}]", f"the {what} must be positive [m], got {inner[i]!r}")
    if inner[2] < 0:
        raise b.error("inner_size[2]", f"the wall height must be >= 0 [m] (0: an area on the flat table, no walls), got {inner[2]!r}")
    binspec = BinSpec(b.vec("center", 2), inner, b.num("wall_thickness", positive=True))
    c = r.table("camera")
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
    g = data.get("gripper", {})
    gr = _Reader(path, g if isinstance(g, dict) else {}, "gripper.")
    grip = GripperSpec(
        gr.num("max_opening", 0.08, positive=True),
        gr.num("pregrasp_offset", 0.10, positive=True),
        gr.num("lift_height", 0.20, positive=True),
        gr.num("transfer_height", 0.30, positive=True),
    )
    if grip.max_opening > 0.08 + 1e-9:
        raise gr.error("max_opening", f"the Panda hand opens at most 0.08 m, got {grip.max_opening}")
    spec = CellSpec(name, str(data.get("description", "")), model, tcp, tuple(arms), table, binspec, cam, grip, path)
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
    for i, a in enumerate(arms):
        if not spec.on_table(a.drop_zone.center[:2]):
            raise CellFileError(path, f"arms[{i}].drop_zone.center", "the drop zone is not on the table")
        tray = a.drop_zone.tray()
        for corner in () if tray is None else tray.outer_corners():
            if not spec.on_table(corner):
                raise CellFileError(path, f"arms[{i}].drop_zone.wall_height",
                                    f"the tray's walls (corner {corner}) do not stand on the table")
    return spec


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
