"""Tutorial 1: define a new cell and a problem in Python, then ask which arm reaches which object.

The cell here is not one of the shipped ``robots/*.toml`` files: two Panda arms face each other across a
bin (a "corridor" cell), written as a :class:`~lgp_binpick.cell.CellSpec` in Python. Two problems follow:
three YCB stand-ins placed by hand, and a cluttered bin drawn at random (seeded). Reachability is the
question the task planner asks first: for each object, which arms have a collision-free, IK-feasible
top-down grasp (:func:`lgp_binpick.kinematics.reachable_arms`).

Run it::

    python examples/01_define_a_problem.py          # full
    python examples/01_define_a_problem.py --test   # fast mode (used by the test suite)
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from lgp_binpick import (
    CellSpec,
    CollisionChecker,
    ObjectInstance,
    Problem,
    Workcell,
    make_bin_problem,
    reachable_arms,
)
from lgp_binpick.cell import ArmSpec, BinSpec, BoxSpec, CameraSpec, DropZone, GripperSpec
from lgp_binpick.objects import STANDINS
from lgp_binpick.transforms import rot_z

HOME = (0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398)  # [rad]


def corridor_cell(gap: float = 1.1) -> CellSpec:
    """Two arms facing each other along x, ``gap`` [m] apart, a bin half-way between them."""
    return CellSpec(
        name="panda_corridor",
        description="two Pandas facing each other across a bin",
        robot_model="panda",
        tcp_frame="panda_hand_tcp",
        arms=(
            ArmSpec("a0", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), HOME, DropZone((0.25, -0.45, 0.0), (0.2, 0.2))),
            ArmSpec("a1", (gap, 0.0, 0.0), (0.0, 0.0, math.pi), HOME, DropZone((gap - 0.25, 0.45, 0.0), (0.2, 0.2))),
        ),
        table=BoxSpec((gap / 2, 0.0, -0.025), (gap + 0.6, 1.4, 0.05)),  # top face at z = 0
        bin=BinSpec((gap / 2, 0.0), (0.36, 0.44, 0.06), 0.01),  # inner size and wall [m]
        camera=CameraSpec((gap / 2, 0.0, 1.0), (gap / 2, 0.0, 0.0), (1.0, 0.0, 0.0), 320, 240, 40.0),
        gripper=GripperSpec(),
    )


def hand_placed_problem(cell: CellSpec) -> Problem:
    """Three objects placed by hand: poses in the world, lying flat on the bin floor."""
    cx, cy = cell.bin.center

    def pose(kind: str, x: float, y: float, yaw: float) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = rot_z(yaw)
        T[:3, 3] = (x, y, cell.table_top + STANDINS[kind].half_height() + 0.001)  # [m]
        return T

    objects = (
        ObjectInstance("banana", pose("banana", cx - 0.08, cy - 0.10, 0.3), 0),  # nearer arm a0
        ObjectInstance("screwdriver", pose("screwdriver", cx + 0.07, cy + 0.10, -1.2), 1),  # nearer arm a1
        ObjectInstance("large_clamp", pose("large_clamp", cx, cy, math.pi / 2), 2),  # in the middle
    )
    return Problem("corridor_by_hand", cell, objects, dict(STANDINS), placement="custom")


def cluttered_problem(cell: CellSpec, seed: int, n_objects: int) -> Problem:
    """``n_objects`` stand-ins drawn into the bin (cluttered, not interpenetrating), reproducible from ``seed``."""
    return make_bin_problem("corridor_bin", cell, seed, n_objects)


def report(workcell: Workcell, checker, problem: Problem, spacing: float) -> None:
    print(f"problem {problem.name} (seed {problem.seed}): {len(problem.objects)} objects")
    for o in problem.objects:
        reach: set[int] = set()
        grasps = problem.spec(o).grasps(o.T_world_object, spacing=spacing, object_id=o.id)
        for g in grasps:
            reach |= set(reachable_arms(workcell, g, checker))
        names = ", ".join(workcell.arms[k].name for k in sorted(reach)) or "no arm"
        print(f"  {o.id} {o.kind:<18s} at ({o.position[0]:.3f}, {o.position[1]:.3f}, {o.position[2]:.3f}) m: "
              f"{len(grasps):2d} grasps, reachable by {names}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--test", action="store_true", help="fast mode: fewer objects and grasps")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    cell = corridor_cell()
    workcell = Workcell(cell)  # Pinocchio + Coal models of both arms, the table and the bin
    checker = CollisionChecker(workcell)
    print(f"{cell.name}: {workcell.n_arms} arms, {workcell.nq} DOF, {len(workcell.geom_model.collisionPairs)} collision pairs")
    assert checker.is_valid(workcell.q_home), "home must be collision-free"

    spacing = 0.04 if args.test else 0.01  # [m] between the analytic grasps tried
    report(workcell, checker, hand_placed_problem(cell), spacing)
    report(workcell, checker, cluttered_problem(cell, args.seed, 3 if args.test else 6), spacing)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
