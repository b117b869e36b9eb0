"""Problem files (TOML): a cell, the bin's contents, a seed rule and the goals, without Python.

A problem file names its cell (a shipped cell or a cell file, relative to the problem file), says what lies
in the bin (object kinds and a placement rule, or explicit poses), how the seed is used, and the goals::

    name = "centred_tri"
    cell = "panda_tri"

    [objects]
    count = 9                       # objects; the kinds (default: the paper's five) in turn, shuffled by the seed
    placement = "random"            # drawn around the bin centre + offset_xy, standard deviation spread
    offset_xy = [0.0, 0.0]          # [m]
    spread = 0.08                   # [m]
    redraw = "ungraspable"          # objects no arm can grasp are drawn again ("none": kept)

    [seed]
    fixed = 3                       # optional: always this seed (default: the seed the problem is loaded with)

    [goals]
    kind = "drop_zones"             # each picked object released in its arm's drop zone

Explicit poses replace ``count``/``kinds`` and the placement rule (``placement = "explicit"``)::

    [[objects.poses]]
    kind = "banana"
    xyz = [0.05, -0.02, 0.02]       # object frame origin in the world [m]
    yaw = 0.3                       # about the world z axis [rad]

Every key, its unit and default are in ``docs/cells.md``. A malformed file raises
:class:`~lgp_binpick.errors.ProblemFileError` naming the file, the key and what is valid.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np

from lgp_binpick.cell import CellSpec, _Reader, load_cell
from lgp_binpick.errors import CellFileError, ProblemFileError, UnknownNameError
from lgp_binpick.objects import object_library
from lgp_binpick.transforms import rot_z

#: Placement rules of ``[objects] placement``.
PLACEMENTS = ("random", "explicit")
#: Redraw rules of ``[objects] redraw``: ``ungraspable`` draws again the objects no arm can grasp where placed
#: or once settled (:func:`lgp_binpick.graspable.ungraspable`), ``none`` keeps every draw.
REDRAWS = ("ungraspable", "none")
#: Goal kinds of ``[goals] kind`` (``drop_zones``: each picked object released in its arm's drop zone).
GOAL_KINDS = ("drop_zones",)

_TOP = ("name", "description", "cell", "objects", "seed", "goals")


class _ProblemReader(_Reader):
    def error(self, key: str, message: str) -> ProblemFileError:
        return ProblemFileError(self.path, self._name(key), message)

    def table(self, key: str) -> _ProblemReader:
        v = self.data.get(key)
        if not isinstance(v, dict):
            raise self.error(key, "missing table" if v is None else f"must be a table, got {type(v).__name__}")
        return _ProblemReader(self.path, v, self._name(key) + ".")

    def keys(self, valid: tuple[str, ...]) -> None:
        for key in self.data:
            if key not in valid:
                raise self.error(key, f"unknown key; valid keys here: {', '.join(valid)}")

    def choice(self, key: str, valid: tuple[str, ...], default: str) -> str:
        v = self.str(key, default)
        if v not in valid:
            raise self.error(key, f"unknown value {v!r}; valid: {', '.join(valid)}")
        return v

    def int(self, key: str, minimum: int, default=None) -> int:
        v = self.data.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
            raise self.error(key, "missing" if v is None else f"must be an integer >= {minimum}, got {v!r}")
        return v


def parse_problem(data: dict, path: str, seed: int = 0, cell: str | CellSpec | None = None,
                  objects_dir: str | Path | None = None, n_objects: int | None = None):
    """Build the :class:`~lgp_binpick.problem.Problem` a parsed problem file describes.

    Args:
        data: the parsed TOML.
        path: the file (for messages, and the base of a relative cell path).
        seed: the seed of the placement, unless the file fixes one (``[seed] fixed``).
        cell: replaces the file's cell (a name, a path or a :class:`CellSpec`).
        objects_dir: a mesh object folder (stand-ins by default).
        n_objects: replaces ``[objects] count`` (random placement only).

    Raises:
        ProblemFileError: a malformed file (the file, the key, what is valid).
    """
    from lgp_binpick.problem import Problem, make_bin_problem

    r = _ProblemReader(path, data)
    r.keys(_TOP)
    name = r.str("name", Path(path).stem)
    spec = _file_cell(r) if cell is None else load_cell(cell)
    o = r.table("objects")
    o.keys(("count", "kinds", "placement", "offset_xy", "spread", "redraw", "poses"))
    placement = o.choice("placement", PLACEMENTS, "explicit" if "poses" in o.data else "random")
    lib = object_library(objects_dir)
    kinds = _parse_kinds(o, lib) if "kinds" in o.data else None
    seed = _parse_seed(r, seed)
    _parse_goals(r)
    spec.require("drop_zone", f"the drop-zone goals of problem file {path}")
    if placement == "explicit":
        objs = _explicit_objects(o, spec, lib)
        return Problem(name, spec, objs, lib, "custom", seed, None if objects_dir is None else str(objects_dir))
    if "poses" in o.data:
        raise o.error("poses", "explicit poses need placement = \"explicit\"")
    count = n_objects if n_objects is not None else (o.int("count", 1, default=len(kinds) if kinds else None))
    if kinds is not None:  # in turn, in the file's order (without kinds: the paper's, shuffled by the seed)
        kinds = [kinds[i % len(kinds)] for i in range(count)]
    spread = o.num("spread", 0.08, positive=True)
    offset = o.vec("offset_xy", 2, default=[0.0, 0.0])
    redraw = o.choice("redraw", REDRAWS, "ungraspable")
    spec.require("bin", f"the random placement of problem file {path}")
    rule = None
    if redraw == "ungraspable":
        from lgp_binpick.graspable import ungraspable

        rule = ungraspable
    return make_bin_problem(name, spec, seed, count, "random", offset, spread, objects_dir, kinds, redraw=rule)


def _file_cell(r: _ProblemReader) -> CellSpec:
    """The file's ``cell``: a shipped cell's name or a cell file (``.toml``, relative to the problem file)."""
    cell_ref = r.str("cell")
    p = Path(cell_ref)
    if cell_ref.endswith(".toml") and not p.is_absolute():
        p = Path(r.path).parent / p
    try:
        return load_cell(str(p) if cell_ref.endswith(".toml") else cell_ref)
    except (UnknownNameError, CellFileError) as exc:
        raise r.error("cell", str(exc)) from exc


def _parse_kinds(o: _ProblemReader, lib: dict) -> list[str]:
    """``[objects] kinds``: a non-empty list of the library's object kinds."""
    raw = o.data["kinds"]
    if not isinstance(raw, list) or not raw or not all(isinstance(k, str) for k in raw):
        raise o.error("kinds", f"must be a non-empty list of object kinds, got {raw!r}")
    bad = [k for k in raw if k not in lib]
    if bad:
        raise o.error("kinds", f"unknown object kind {bad[0]!r}; valid: {', '.join(sorted(lib))}")
    return list(raw)


def _parse_seed(r: _ProblemReader, seed: int) -> int:
    """The optional ``[seed]`` table: ``fixed = N`` replaces the caller's seed."""
    data = r.data
    sd = _ProblemReader(r.path, data.get("seed", {}) if isinstance(data.get("seed", {}), dict) else {}, "seed.")
    if "seed" in data and not isinstance(data["seed"], dict):
        raise r.error("seed", "must be a table ([seed] fixed = N)")
    sd.keys(("fixed",))
    return sd.int("fixed", 0) if "fixed" in sd.data else seed


def _parse_goals(r: _ProblemReader) -> None:
    """The optional ``[goals]`` table: ``kind`` one of :data:`GOAL_KINDS`."""
    data = r.data
    g = _ProblemReader(r.path, data.get("goals", {}) if isinstance(data.get("goals", {}), dict) else {}, "goals.")
    if "goals" in data and not isinstance(data["goals"], dict):
        raise r.error("goals", "must be a table ([goals] kind = ...)")
    g.keys(("kind",))
    g.choice("kind", GOAL_KINDS, "drop_zones")


def _explicit_objects(o: _ProblemReader, spec: CellSpec, lib: dict) -> tuple:
    """The ``[[objects.poses]]`` of an explicit placement: kind, position [m] over the table, yaw [rad]."""
    from lgp_binpick.problem import ObjectInstance

    for key in ("count", "kinds", "offset_xy", "spread", "redraw"):
        if key in o.data:
            raise o.error(key, "not a key of an explicit placement (its objects are the poses)")
    raw = o.data.get("poses")
    if not isinstance(raw, list) or not raw:
        raise o.error("poses", "an explicit placement needs a non-empty array of tables [[objects.poses]]")
    objs = []
    for i, pose in enumerate(raw):
        if not isinstance(pose, dict):
            raise o.error(f"poses[{i}]", "must be a table")
        pr = _ProblemReader(o.path, pose, f"objects.poses[{i}].")
        pr.keys(("kind", "xyz", "yaw"))
        kind = pr.str("kind")
        if kind not in lib:
            raise pr.error("kind", f"unknown object kind {kind!r}; valid: {', '.join(sorted(lib))}")
        T = np.eye(4)
        T[:3, :3] = rot_z(pr.num("yaw", 0.0))
        T[:3, 3] = pr.vec("xyz", 3)
        if not spec.on_table(T[:2, 3]):
            raise pr.error("xyz", f"{list(T[:3, 3])} is not over the table of cell {spec.name}")
        objs.append(ObjectInstance(kind, T, i))
    return tuple(objs)


def load_problem_file(path: str | Path, seed: int = 0, cell: str | CellSpec | None = None,
                      objects_dir: str | Path | None = None, n_objects: int | None = None):
    """Read and build a problem file (see :func:`parse_problem`).

    Raises:
        UnknownNameError: no such file.
        ProblemFileError: not valid TOML, or a malformed key.
    """
    p = Path(path)
    if not p.is_file():
        raise ProblemFileError(str(p), "<file>", "no such file")
    try:
        data = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ProblemFileError(str(p), "<toml>", f"not valid TOML: {exc}") from exc
    return parse_problem(data, str(p), seed, cell, objects_dir, n_objects)
