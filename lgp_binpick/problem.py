"""Problems: a cell, a set of objects and their poses, the bin, a placement mode and a seed.

A :class:`Problem` is plain data. Problems are made by *problem factories* registered by name
(:func:`~lgp_binpick.problem_catalog.register`, in :mod:`lgp_binpick.problem_catalog` with :func:`~lgp_binpick.problem_catalog.load_problem`); the shipped ones live in the top-level ``problems/`` folder (``centred``,
``excentred``, ``four_arm``), with the problem files (TOML, :mod:`lgp_binpick.problem_file`) there, registered
under their file names (``centred_tri``). Every CLI option that takes a problem accepts a registered name,
the path of a problem file (``.toml``) or the path of a Python file that defines one (a function decorated
with :func:`~lgp_binpick.problem_catalog.register`, or a ``make_problem(seed, cell, objects_dir)`` function, or a module-level
``PROBLEM``).

Placements are cluttered (objects may touch and overlap in projection, lying on one another) but never
interpenetrate: each new object is tested against the ones already placed with Coal and raised until free.
Physical settling comes from the simulator. A factory may have some objects drawn again (``redraw`` of
:func:`make_bin_problem`; the built-in ones: those no arm can grasp where placed or once settled).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import coal
import numpy as np

from lgp_binpick.cell import BinSpec, CellSpec, load_cell
from lgp_binpick.errors import InvalidInputError, ProblemError, UnknownNameError
from lgp_binpick.objects import PAPER_KINDS, ObjectSpec, object_library
from lgp_binpick.transforms import rot_z
from lgp_binpick.types import Grasp


@dataclass(frozen=True)
class ObjectInstance:
    """One object of a problem.

    Attributes:
        kind: name of its :class:`~lgp_binpick.objects.ObjectSpec`.
        T_world_object: pose (4, 4) of its frame in the world.
        id: index in the problem.
    """

    kind: str
    T_world_object: np.ndarray
    id: int

    def __post_init__(self):
        T = np.array(self.T_world_object, dtype=float, copy=True)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ProblemError(f"object {self.id} ({self.kind}): pose must be a finite 4x4 matrix, got {T!r}")
        T.setflags(write=False)
        object.__setattr__(self, "T_world_object", T)

    @property
    def position(self) -> np.ndarray:
        return self.T_world_object[:3, 3]


@dataclass(frozen=True)
class Problem:
    """A bin-picking problem.

    Attributes:
        name: problem name.
        cell: the cell.
        objects: the objects and their poses.
        library: the object kinds (stand-ins or meshes) by name.
        placement: how the poses were drawn (``centred``, ``excentred``, ``uniform``, ``custom``).
        seed: the seed they were drawn with.
        objects_dir: the mesh folder, None for stand-ins.
    """

    name: str
    cell: CellSpec
    objects: tuple[ObjectInstance, ...]
    library: dict[str, ObjectSpec] = field(compare=False)
    placement: str = "custom"
    seed: int = 0
    objects_dir: str | None = None

    def __post_init__(self):
        for o in self.objects:
            if o.kind not in self.library:
                raise UnknownNameError("object", o.kind, self.library)
            xy = o.position[:2]
            if not self.cell.on_table(xy):
                raise ProblemError(f"object {o.id} ({o.kind}) at {xy.round(3).tolist()} is outside the table of cell {self.cell.name}")

    def spec(self, obj: ObjectInstance | int) -> ObjectSpec:
        o = self.objects[obj] if isinstance(obj, int) else obj
        return self.library[o.kind]

    def grasps(self, spacing: float = 0.01) -> list[Grasp]:
        """The analytic (oracle) top-down grasps of every object at its pose."""
        out = []
        for o in self.objects:
            out.extend(self.spec(o).grasps(o.T_world_object, spacing, object_id=o.id))
        return out

    def with_poses(self, poses: Sequence[np.ndarray], ids: Sequence[int] | None = None) -> Problem:
        """The same problem with new object poses (e.g. settled by the simulator), optionally a subset of ids."""
        keep = [o for o in self.objects if ids is None or o.id in ids]
        if len(poses) != len(keep):
            raise ProblemError(f"got {len(poses)} poses for {len(keep)} objects")
        objs = tuple(ObjectInstance(o.kind, T, o.id) for o, T in zip(keep, poses, strict=True))
        return Problem(self.name, self.cell, objs, self.library, self.placement, self.seed, self.objects_dir)

    def describe(self) -> dict:
        return {
            "problem": self.name,
            "cell": self.cell.name,
            "placement": self.placement,
            "seed": self.seed,
            "objects": [{"id": o.id, "kind": o.kind, "position": o.position.round(4).tolist()} for o in self.objects],
        }


# ---------------------------------------------------------------------------------------- placement


def _collision_objects(spec: ObjectSpec, T: np.ndarray) -> list[coal.CollisionObject]:
    out = []
    for g, T_op in spec.collision_geometries():
        M = T @ T_op
        out.append(coal.CollisionObject(g, coal.Transform3s(M[:3, :3], M[:3, 3])))
    return out


def _collides(a: list[coal.CollisionObject], b: list[coal.CollisionObject]) -> bool:
    req = coal.CollisionRequest()
    for x in a:
        for y in b:
            res = coal.CollisionResult()
            if coal.collide(x, y, req, res):
                return True
    return False


def place_objects(
    cell: CellSpec,
    kinds: Sequence[str],
    rng: np.random.Generator,
    library: dict[str, ObjectSpec],
    center_xy: Sequence[float] | None = None,
    spread: float = 0.06,
    margin: float = 0.03,
    max_layers_height: float = 0.05,
    centers: Sequence[Sequence[float]] | None = None,
    keep: Sequence[np.ndarray | None] | None = None,
) -> list[np.ndarray]:
    """Cluttered, non-interpenetrating poses for objects of ``kinds`` inside the cell's bin.

    Positions are drawn from a normal distribution of standard deviation ``spread`` [m] around
    ``center_xy`` (the bin centre by default), clipped so the object's centre stays ``margin`` [m] inside
    the walls and its whole footprint inside them; yaw is uniform. An object that would intersect those already placed is raised in 5 mm steps
    (so it lies on them) up to ``max_layers_height`` [m]; failing that, a new position is drawn.
    ``centers`` (one (x, y) [m] per object) replaces ``center_xy`` object by object, for stratified layouts.
    ``keep`` (one pose or None per object): the objects with a pose keep it, and the others are drawn around
    them, in order (a redraw of some objects of a placement).
    """
    cell.require("bin", "placing objects in the bin")
    b = cell.bin
    cx0, cy0 = b.center if center_xy is None else center_xy
    if centers is not None and len(centers) != len(kinds):
        raise ProblemError(f"{len(centers)} placement centres for {len(kinds)} objects")
    if keep is not None and len(keep) != len(kinds):
        raise ProblemError(f"{len(keep)} kept poses for {len(kinds)} objects")
    top = cell.table_top
    walls = _wall_objects(cell)
    poses: list[np.ndarray | None] = ([None] * len(kinds) if keep is None
                                      else [None if T is None else np.array(T, float) for T in keep])
    placed = [_collision_objects(library[k], T) for k, T in zip(kinds, poses, strict=True) if T is not None]
    for i_obj, kind in enumerate(kinds):
        if poses[i_obj] is not None:
            continue
        spec = library[kind]
        h0 = spec.half_height()
        cx, cy = (cx0, cy0) if centers is None else (float(centers[i_obj][0]), float(centers[i_obj][1]))
        for _attempt in range(200):
            x_raw, y_raw = rng.normal(cx, spread), rng.normal(cy, spread)
            yaw = float(rng.uniform(-math.pi, math.pi))
            box = _centre_box(b, spec, yaw, margin)
            if box is None:
                continue  # does not fit in the bin at this yaw
            (lo_x, hi_x), (lo_y, hi_y) = box
            x = float(np.clip(x_raw, lo_x, hi_x))
            y = float(np.clip(y_raw, lo_y, hi_y))
            found = _lowest_free_pose(spec, x, y, yaw, top + h0 + 0.001, max_layers_height, placed, walls)
            if found is not None:
                poses[i_obj], co = found
                placed.append(co)
                break
        else:
            raise ProblemError(f"could not place object {i_obj} ({kind}) in the bin of {cell.name} without interpenetration")
    return poses


def _centre_box(
    b: BinSpec, spec: ObjectSpec, yaw: float, margin: float
) -> tuple[tuple[float, float], tuple[float, float]] | None:
    """The (x, y) range [m] of an object's centre, at ``yaw`` [rad], that keeps the centre ``margin`` [m] inside
    the bin's walls and the whole footprint inside them, so that no object hangs over a wall, even when it lies
    on others above the wall's top; None when the object does not fit in the bin at this yaw."""
    lx, ly, _ = b.inner_size
    (x_lo, x_hi), (y_lo, y_hi) = _footprint(spec, yaw)
    lo_x = max(b.center[0] - lx / 2 + margin, b.center[0] - lx / 2 - x_lo + 0.001)
    hi_x = min(b.center[0] + lx / 2 - margin, b.center[0] + lx / 2 - x_hi - 0.001)
    lo_y = max(b.center[1] - ly / 2 + margin, b.center[1] - ly / 2 - y_lo + 0.001)
    hi_y = min(b.center[1] + ly / 2 - margin, b.center[1] + ly / 2 - y_hi - 0.001)
    if lo_x > hi_x or lo_y > hi_y:
        return None
    return (lo_x, hi_x), (lo_y, hi_y)


def _lowest_free_pose(
    spec: ObjectSpec,
    x: float,
    y: float,
    yaw: float,
    z0: float,
    max_raise: float,
    placed: list[list[coal.CollisionObject]],
    walls: list[coal.CollisionObject],
) -> tuple[np.ndarray, list[coal.CollisionObject]] | None:
    """The lowest pose at (x, y) [m] and ``yaw`` [rad], from height ``z0`` [m] up in 5 mm steps to ``max_raise``
    [m] above it, where the object intersects neither the objects ``placed`` nor the ``walls``: the pose and
    its collision objects, or None."""
    for dz in np.arange(0.0, max_raise + 1e-9, 0.005):
        T = np.eye(4)
        T[:3, :3] = rot_z(yaw)
        T[:3, 3] = (x, y, z0 + dz)
        co = _collision_objects(spec, T)
        if not any(_collides(co, p) for p in placed) and not _collides(co, walls):
            return T, co
    return None


def _support(geometry, T_world_part: np.ndarray, u: np.ndarray) -> float:
    """Support function max over the part of u . x [m] (exact for boxes, capsules, cylinders, spheres, convexes)."""
    R, c = T_world_part[:3, :3], T_world_part[:3, 3]
    ul = R.T @ u
    if isinstance(geometry, coal.Box):
        return float(u @ c + np.abs(ul) @ np.asarray(geometry.halfSide))
    if isinstance(geometry, coal.Capsule):
        return float(u @ c + abs(ul[2]) * geometry.halfLength + geometry.radius)
    if isinstance(geometry, coal.Cylinder):
        return float(u @ c + abs(ul[2]) * geometry.halfLength + geometry.radius * math.sqrt(max(0.0, 1.0 - ul[2] ** 2)))
    if isinstance(geometry, coal.Sphere):
        return float(u @ c + geometry.radius)
    if isinstance(geometry, coal.ConvexBase):
        return float(u @ c + np.max(np.asarray(geometry.points()) @ ul))
    raise ProblemError(f"no support function for a {type(geometry).__name__}")


def _footprint(spec: ObjectSpec, yaw: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """(x_min, x_max), (y_min, y_max) [m] of the object turned by ``yaw`` [rad], relative to its origin."""
    T = np.eye(4)
    T[:3, :3] = rot_z(yaw)
    parts = [(g, T @ Tp) for g, Tp in spec.collision_geometries()]
    ex, ey = np.eye(3)[0], np.eye(3)[1]
    return (
        (-max(_support(g, M, -ex) for g, M in parts), max(_support(g, M, ex) for g, M in parts)),
        (-max(_support(g, M, -ey) for g, M in parts), max(_support(g, M, ey) for g, M in parts)),
    )


def _wall_objects(cell: CellSpec) -> list[coal.CollisionObject]:
    """The bin walls as Coal collision objects (an object touching one reaches into or beyond the walls)."""
    return [coal.CollisionObject(coal.Box(*box.size), coal.Transform3s(np.eye(3), np.asarray(box.center, float)))
            for box in cell.bin.walls(cell.table_top).values()]


def paper_kinds(n: int) -> list[str]:
    """``n`` objects cycling through the paper's five kinds (10 objects: two of each)."""
    return [PAPER_KINDS[i % len(PAPER_KINDS)] for i in range(n)]


def make_bin_problem(
    name: str,
    cell: str | CellSpec = "panda_dual",
    seed: int = 0,
    n_objects: int = 10,
    placement: str = "centred",
    offset_xy: Sequence[float] = (0.0, 0.0),
    spread: float = 0.08,
    objects_dir: str | Path | None = None,
    kinds: Sequence[str] | None = None,
    centers_xy: Sequence[Sequence[float]] | None = None,
    redraw: Callable[[Problem], Sequence[int]] | None = None,
    max_redraws: int = 20,
) -> Problem:
    """A bin of ``n_objects`` cluttered objects around the bin centre shifted by ``offset_xy`` [m].

    ``centers_xy`` (one (x, y) [m] per object, relative to the bin centre) draws each object around its own
    centre instead (see :func:`place_objects`). ``redraw`` (optional) names the ids of the objects of a drawn
    problem to draw again (the built-in problems: those no arm can grasp once settled,
    :func:`lgp_binpick.graspable.ungraspable`); they are drawn again from the same generator, around the
    others, which keep their poses, until it names none, at most ``max_redraws`` times. The problem is
    therefore a function of the seed alone, as long as ``redraw`` is.

    Raises:
        ProblemError: the objects do not fit, or ``redraw`` still names some after ``max_redraws`` redraws.
    """
    cell = load_cell(cell)
    cell.require("bin", f"bin problem {name!r}")
    lib = object_library(objects_dir)
    rng = np.random.default_rng(seed)
    if kinds is None:
        names = list(lib) if objects_dir is not None else list(PAPER_KINDS)
        kinds = [names[i % len(names)] for i in range(n_objects)]
        rng.shuffle(kinds)
    c = np.asarray(cell.bin.center) + np.asarray(offset_xy, float)
    centers = None if centers_xy is None else [c + np.asarray(xy, float) for xy in centers_xy]
    poses = place_objects(cell, kinds, rng, lib, c, spread, centers=centers)
    for n_redraws in range(max_redraws + 1):
        objs = tuple(ObjectInstance(k, T, i) for i, (k, T) in enumerate(zip(kinds, poses, strict=True)))
        problem = Problem(name, cell, objs, lib, placement, seed, None if objects_dir is None else str(objects_dir))
        again = set() if redraw is None else {int(i) for i in redraw(problem)}
        if not again:
            return problem
        if n_redraws < max_redraws:
            poses = place_objects(cell, kinds, rng, lib, c, spread, centers=centers,
                                  keep=[None if i in again else T for i, T in enumerate(poses)])
    raise ProblemError(f"problem {name} (seed {seed}, cell {cell.name}): objects {sorted(again)} still to be drawn again "
                       f"after {max_redraws} redraws")


def check_seed(seed: int, what: str = "seed") -> None:
    """Raise :class:`InvalidInputError` for a seed that is not an integer >= 0 (numpy's generators take no other)."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise InvalidInputError(f"{what} must be an integer >= 0, got {seed!r}")
