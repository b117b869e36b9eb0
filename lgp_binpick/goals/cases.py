"""Small seeded goal problems on ``panda_dual_table`` (the bench's and the examples' cases).

Every random choice comes from ``numpy.random.default_rng(seed)``; the object is settled in MuJoCo before the
goal is set, so the case starts from a pose the simulator agrees with.
"""

from __future__ import annotations

import math

import numpy as np

from lgp_binpick.goals.place import PlaceGoal
from lgp_binpick.objects import object_library
from lgp_binpick.problem import ObjectInstance, Problem
from lgp_binpick.transforms import rot_z

#: the cell of the cases: two Pandas 1 m apart over a flat table
CASE_CELL = "panda_dual_table"


def _settled(cell, kinds_poses, name: str, seed: int) -> Problem:
    from lgp_binpick.sim.settle import settle

    lib = object_library()
    objs = tuple(ObjectInstance(k, T, i) for i, (k, T) in enumerate(kinds_poses))
    return settle(Problem(name, cell, objs, lib, "custom", seed)).problem


def _pose(lib, kind: str, xy, yaw: float, table_top: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rot_z(yaw)
    T[:3, 3] = [xy[0], xy[1], table_top + lib[kind].half_height() + 0.002]
    return T


def place_case(seed: int, kind: str = "banana") -> tuple[Problem, PlaceGoal]:
    """One object of ``kind`` on arm a0's side of the table and a target 12-25 cm away with a random yaw."""
    from lgp_binpick.cell import load_cell

    cell = load_cell(CASE_CELL)
    rng = np.random.default_rng(seed)
    lib = object_library()
    start = (rng.uniform(0.40, 0.55), rng.uniform(-0.30, -0.10))
    problem = _settled(cell, [(kind, _pose(lib, kind, start, rng.uniform(-math.pi, math.pi), cell.table_top))],
                       "place_at_pose", seed)
    for _ in range(100):
        d, a = rng.uniform(0.12, 0.25), rng.uniform(-math.pi, math.pi)
        xy = (start[0] + d * math.cos(a), start[1] + d * math.sin(a))
        if 0.35 <= xy[0] <= 0.60 and -0.45 <= xy[1] <= 0.0:
            break
    return problem, PlaceGoal(0, xy, float(rng.uniform(-math.pi, math.pi)), arm=0)


def baton():
    """A light bar (28 x 3.5 x 3.5 cm, 0.06 kg) with top-down grasps along its whole length: room for two hands."""
    from lgp_binpick.objects import GraspSegment, ObjectSpec, Primitive

    return ObjectSpec("baton", 0.06, (Primitive("box", (0.28, 0.035, 0.035), np.eye(4)),),
                      (GraspSegment((-0.12, 0.0, 0.0), (0.12, 0.0, 0.0), (0.0, 1.0, 0.0), 0.035),),
                      rgba=(0.2, 0.6, 0.3, 1.0))


def handover_case(seed: int):
    """A baton on arm a0's side (y < 0) and a target on a1's side, out of a0's reach: a0 gives, a1 places."""
    from lgp_binpick.cell import load_cell
    from lgp_binpick.goals.handover import HandoverGoal
    from lgp_binpick.sim.settle import settle

    cell = load_cell(CASE_CELL)
    rng = np.random.default_rng(seed)
    lib = {**object_library(), "baton": baton()}
    start = (rng.uniform(0.42, 0.55), rng.uniform(-0.30, -0.18))
    T = _pose(lib, "baton", start, rng.uniform(-math.pi, math.pi), cell.table_top)
    problem = settle(Problem("handover", cell, (ObjectInstance("baton", T, 0),), lib, "custom", seed)).problem
    xy = (rng.uniform(0.42, 0.55), rng.uniform(0.22, 0.34))
    return problem, HandoverGoal(0, xy, float(rng.uniform(-math.pi, math.pi)), giver=0, taker=1)


def tray_case(seed: int, n_objects: int = 3):
    """A tray of ``n_objects`` slots between the arms and as many bananas on both sides of it (settled)."""
    from lgp_binpick.cell import load_cell
    from lgp_binpick.goals.tray import TrayGoal, tray_spec

    cell = load_cell(CASE_CELL)
    rng = np.random.default_rng(seed)
    pitch = 0.11
    lib = {**object_library(), "tray": tray_spec(size=(0.26, pitch * n_objects + 0.05))}  # 2.5 cm beside the outer slots: the opening hand
    T_tray = np.eye(4)
    T_tray[:3, :3] = rot_z(rng.uniform(-0.15, 0.15))
    T_tray[:3, 3] = [rng.uniform(0.47, 0.53), rng.uniform(-0.03, 0.03), cell.table_top + 0.005]
    from lgp_binpick.problem import _collides, _collision_objects

    kinds_poses = [("tray", T_tray)]
    placed = [_collision_objects(lib["tray"], T_tray)]
    sides = [(-1.0) ** i for i in range(n_objects)]
    for i, side in enumerate(sides):
        for _ in range(100):  # clear of the tray and of each other (Coal), 5 mm inflated by a higher draw
            x = 0.40 + 0.18 * (i // 2) + rng.uniform(-0.03, 0.03)
            T = _pose(lib, "banana", (x, side * rng.uniform(0.27, 0.35)), rng.uniform(-math.pi, math.pi),
                      cell.table_top)
            co = _collision_objects(lib["banana"], T)
            moved = [_collision_objects(lib["banana"], T @ _shift(dx, dy)) for dx, dy in
                     ((0.005, 0), (-0.005, 0), (0, 0.005), (0, -0.005))]
            if not any(_collides(c, p) for c in [co, *moved] for p in placed):
                break
        placed.append(co)
        kinds_poses.append(("banana", T))
    objs = tuple(ObjectInstance(k, T, i) for i, (k, T) in enumerate(kinds_poses))
    from lgp_binpick.sim.settle import settle

    problem = settle(Problem("tray", cell, objs, lib, "custom", seed)).problem
    slots = tuple((0.0, (k - (n_objects - 1) / 2) * pitch, 0.0) for k in range(n_objects))
    return problem, TrayGoal(0, slots, order=tuple(range(n_objects)))


def _shift(dx: float, dy: float) -> np.ndarray:
    T = np.eye(4)
    T[:2, 3] = dx, dy
    return T
