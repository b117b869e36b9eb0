"""The lift away from a bin wall, in MuJoCo (docs/cells.md, "The lift").

A knife lies along x on ``panda_dual``'s bin floor, its blade's end 1 mm from the +x wall; arm 0 grasps it
where :func:`~lgp_binpick.sim.simple_plan.choose_grasp` says (its handle, 13 cm from the wall) and lifts it.
Straight up, MuJoCo records the object's end rubbing the wall (a ``carried_object`` contact with
``env/wall_xpos``); with the lift direction that perception reads from the depth image
(:func:`~lgp_binpick.perception.lift.lift_direction`, ``gripper.lift_shift`` 4 cm), the same grasp lifts the
object clear of it. (The depth image follows the knife from its handle to its blade only over height steps
of 12 mm, :data:`~lgp_binpick.perception.lift.REGION_STEP`: at 6 mm it sees the object end 12 cm from the
wall. A screwdriver held by its handle, its shaft about 2 cm lower, is not followed to the wall even at 12 mm: with
``gripper.lift_follow`` the image is followed on along the handle's axis, over any pixel above the floor.)
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import lgp_binpick.sim  # noqa: F401  (sets MUJOCO_GL before mujoco's renderer is used)
from lgp_binpick.kinematics import IKConfig, solve_ik
from lgp_binpick.objects import STANDINS
from lgp_binpick.perception.lift import lift_direction
from lgp_binpick.perception.postprocess import surface_points
from lgp_binpick.problem import ObjectInstance, Problem
from lgp_binpick.sim.camera import depth_image
from lgp_binpick.sim.executor import Executor
from lgp_binpick.sim.settle import settle
from lgp_binpick.sim.simple_plan import choose_grasp, hold, quintic, simple_pick_round
from lgp_binpick.skeleton import lift_displacement
from lgp_binpick.transforms import rot_z
from lgp_binpick.types import MotionSegment, RoundPlan

GAP = 0.001  # the object's end from the wall's inner face when it is placed [m]


def _against_the_wall(dual, kind: str) -> Problem:
    """``kind`` lying along x, its +x end ``GAP`` from the bin's +x wall, settled."""
    spec = STANDINS[kind]
    x_hi = 0.0
    for g, T_part in spec.collision_geometries():
        g.computeLocalAABB()
        a = g.aabb_local
        corners = np.array([[x, y, z] for x in (a.min_[0], a.max_[0]) for y in (a.min_[1], a.max_[1])
                            for z in (a.min_[2], a.max_[2])])
        x_hi = max(x_hi, float((corners @ T_part[:3, :3].T + T_part[:3, 3])[:, 0].max()))
    b = dual.spec.bin
    T = np.eye(4)
    T[:3, :3] = rot_z(0.0)
    T[:3, 3] = [b.center[0] + b.inner_size[0] / 2 - x_hi - GAP, b.center[1], spec.half_height() + 0.002]
    return settle(Problem("wall", dual.spec, (ObjectInstance(kind, T, 0),), dict(STANDINS))).problem


def _lift(dual, kind: str, shift: float, follow: float = 0.0):
    """Arm 0's pick of the object up to the end of its lift (then 0.3 s still), the lift along the direction
    the depth image gives with ``gripper.lift_shift = shift`` and ``gripper.lift_follow = follow``; returns the
    round's result and the direction."""
    p = _against_the_wall(dual, kind)
    ex = Executor.from_problem(p)
    g, w = choose_grasp(ex.scene, p.grasps())
    image = depth_image(ex.scene)
    cell = dataclasses.replace(dual.spec, gripper=dataclasses.replace(dual.spec.gripper, lift_shift=shift,
                                                                                lift_follow=follow))
    g = lift_direction(g, surface_points(image.depth, image.camera), image.camera, cell.table_top, cell.bin,
                       cell.gripper, inside=cell.bin.floor_bounds(0.003))
    plan = simple_pick_round(dual, {0: g}, widths={0: w}).plan
    phases = [s.phase for s in plan.segments]
    segs = list(plan.segments[: phases.index("lift")])
    lift = plan.segments[phases.index("lift")]
    q_g = lift.trajectory.q[0]
    T = dual.tcp_pose(dual.compose(q_g, [0]), 0).homogeneous.copy()
    T[:3, 3] += lift_displacement(cell, g)
    ik = solve_ik(dual, 0, T, lift.trajectory.q[-1], IKConfig(restarts=5), np.random.default_rng(0))
    assert ik.success
    segs += [MotionSegment("lift", quintic(q_g, ik.q, lift.trajectory.duration, 30, (0,)), lift.gripper),
             MotionSegment("transfer", hold(ik.q, 0.3, (0,)))]
    return ex.execute(RoundPlan(plan.action, tuple(segs))), g.lift_direction


def _rubs_straight_and_clears_leaning(dual, straight, leaning, d):
    """Both lifts hold the object without an arm contact; ``d``, the leaning lift's direction, goes towards -x
    (away from the +x wall the image shows the object against), 4 cm over the 20 cm rise; the straight lift's
    object rubs that wall in the lift, the leaning one's touches nothing. Returns the straight lift's wall
    contacts."""
    assert d is not None and d[0] < 0 and abs(d[1]) < 1e-9
    assert -d[0] / d[2] == pytest.approx(0.04 / dual.spec.gripper.lift_height)
    for res in (straight, leaning):
        assert res.arms[0].lifted and res.arms[0].lost_phase is None and not res.collisions
    walls = [c for c in straight.carried_contacts if "env/wall_xpos" in (c.geom1, c.geom2)]
    assert walls and all(c.kind == "carried_object" and c.phase == "lift" for c in walls)
    assert leaning.carried_contacts == ()
    return walls


def test_a_lift_away_from_the_wall_keeps_the_object_off_it(dual):
    straight, d0 = _lift(dual, "knife", 0.0)
    away, d = _lift(dual, "knife", 0.04)
    assert d0 is None  # no shift: straight up
    _rubs_straight_and_clears_leaning(dual, straight, away, d)


def test_the_image_followed_along_the_handle_finds_the_shaft_against_the_wall(dual):
    """A screwdriver held by its handle, its shaft's end 1 mm from the +x wall: the shaft (8 mm thick, its top
    18 mm below the handle's) is not in the handle's seen region, so the image shows no wall near and the lift
    goes straight up; followed along the handle's axis over any pixel above the floor (``lift_follow``
    12 cm), the image reaches the shaft and the lift leans away from the wall."""
    plain, d0 = _lift(dual, "screwdriver", 0.04)
    followed, d = _lift(dual, "screwdriver", 0.04, follow=0.12)
    assert d0 is None
    walls = _rubs_straight_and_clears_leaning(dual, plain, followed, d)
    assert any("o0/part1" in (c.geom1, c.geom2) for c in walls)  # the shaft (the object's second geom)
