"""The lift away from the bin walls: the direction from an object's points against the bin's wall planes, the
task level's lift configurations and the round optimiser's lift against it by Pinocchio forward kinematics,
the skeleton's lift constraints, and bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lgp_binpick.cell import GripperSpec, load_cell
from lgp_binpick.collision import CollisionChecker
from lgp_binpick.errors import CellFileError, InvalidInputError
from lgp_binpick.motion.round_optimizer import MOVING_PHASES, RoundOptimizer, RoundWaypoints
from lgp_binpick.perception.lift import away_from_walls, wall_gaps
from lgp_binpick.skeleton import ConstraintKind, Skeleton, lift_displacement
from lgp_binpick.task.actions import ActionSpace
from lgp_binpick.types import Grasp, JointAction
from lgp_binpick.workcell import Workcell

SHIFT = 0.04  # [m]


@pytest.fixture(scope="module")
def tri_shifted():
    """``panda_tri`` with lifts shifted ``SHIFT`` away from the walls."""
    spec = load_cell("panda_tri")
    return Workcell(dataclasses.replace(spec, gripper=dataclasses.replace(spec.gripper, lift_shift=SHIFT)))


def test_the_direction_points_away_from_the_walls_the_points_lie_against(tri_shifted):
    """Against the bin's inner faces (x = +-0.18, y = +-0.22 m on ``panda_tri``): points 4 mm from the +x
    wall tilt the lift towards -x by ``lift_shift`` over ``lift_height``; a corner's two walls diagonally; none
    near, two opposite walls, or no shift: straight up (None)."""
    b, g = tri_shifted.spec.bin, tri_shifted.spec.gripper
    hx, hy = b.inner_size[0] / 2, b.inner_size[1] / 2
    near_xpos = np.array([[hx - 0.004, 0.0], [hx - 0.1, 0.01]])
    gaps = wall_gaps(near_xpos, b)
    assert gaps["wall_xpos"][0] == pytest.approx(0.004) and gaps["wall_xneg"][0] == pytest.approx(2 * hx - 0.1)
    d = away_from_walls(near_xpos, b, g)
    assert np.allclose(d, np.array([-SHIFT, 0.0, g.lift_height]) / np.hypot(SHIFT, g.lift_height))
    corner = away_from_walls(np.array([[-hx + 0.005, -hy + 0.005]]), b, g)
    assert np.allclose(corner[:2] / np.linalg.norm(corner[:2]), np.array([1.0, 1.0]) / np.sqrt(2))
    assert np.hypot(*corner[:2]) / corner[2] == pytest.approx(SHIFT / g.lift_height)
    assert away_from_walls(np.array([[0.0, 0.0], [0.1, -0.1]]), b, g) is None
    assert away_from_walls(np.array([[hx - 0.004, 0.0], [-hx + 0.004, 0.0]]), b, g) is None
    assert away_from_walls(near_xpos, b, dataclasses.replace(g, lift_shift=0.0)) is None


def _wall_grasp(workcell: Workcell) -> tuple[Grasp, int]:
    """A top-down grasp 5 cm in from the +x wall, its lift tilted away from it, and an arm that reaches it."""
    b, g = workcell.spec.bin, workcell.spec.gripper
    d = away_from_walls(np.array([[b.inner_size[0] / 2 - 0.004, 0.0]]), b, g)
    grasp = Grasp(np.array([b.inner_size[0] / 2 - 0.05, 0.02, 0.02]), np.pi / 2, 0.02, lift_direction=d)
    return grasp, 1


def test_the_lift_configuration_follows_the_direction(tri_shifted):
    """Pinocchio FK of the task level's lift configuration: the TCP ``lift_height`` above the grasp's TCP and
    ``lift_shift`` farther from the +x wall's plane, the orientation unchanged; the same grasp without a
    direction lifts straight up."""
    grasp, arm = _wall_grasp(tri_shifted)
    checker = CollisionChecker(tri_shifted)
    hx = tri_shifted.spec.bin.inner_size[0] / 2
    for g, shift in ((grasp, SHIFT), (dataclasses.replace(grasp, lift_direction=None), 0.0)):
        space = ActionSpace.build(tri_shifted, checker, [g], arms=[arm])
        (c,) = space.candidates[arm]
        q_lift = space.lift_configuration(c)
        assert q_lift is not None
        T_g = tri_shifted.tcp_pose(tri_shifted.compose(c.q_grasp, [arm]), arm)
        T_l = tri_shifted.tcp_pose(tri_shifted.compose(q_lift, [arm]), arm)
        rise = T_l.translation - T_g.translation
        assert rise[2] == pytest.approx(tri_shifted.spec.gripper.lift_height, abs=2e-4)
        # distance from the +x wall's inner face (x = hx) grows by the shift
        assert (hx - T_l.translation[0]) - (hx - T_g.translation[0]) == pytest.approx(shift, abs=2e-4)
        assert abs(rise[1]) < 2e-4
        assert np.allclose(T_l.rotation, T_g.rotation, atol=2e-3)
        assert np.allclose(rise, lift_displacement(tri_shifted.spec, g), atol=2e-4)


def test_the_round_optimisers_lift_follows_the_tilted_line(tri_shifted):
    """The optimised round's lift, sampled every 2 ms and checked by Pinocchio FK, stays within the
    ``vertical/lift`` tolerance (plus the 1.5 mm the parabolas between knots may add) of the line from the
    grasp's TCP along ``lift_direction``, and so leaves the vertical by ``lift_shift`` at its end."""
    grasp, arm = _wall_grasp(tri_shifted)
    space = ActionSpace.build(tri_shifted, CollisionChecker(tri_shifted), [grasp], arms=[arm])
    (c,) = space.candidates[arm]
    q_lift, q_drop = space.lift_configuration(c), space.drop_configuration(c)
    home = np.asarray(tri_shifted.arm(arm).home, float)
    opt = RoundOptimizer(tri_shifted)
    res = opt.optimize(RoundWaypoints((arm,), home, c.q_pregrasp, c.q_grasp, q_lift, q_drop, home))
    assert res.success, res.violated
    lift = dict(zip(MOVING_PHASES, res.trajectories, strict=True))["lift"]
    q, _ = lift.sample(np.arange(0.0, lift.duration + 1e-9, 0.002))
    p_g = tri_shifted.tcp_pose(tri_shifted.compose(c.q_grasp, [arm]), arm).translation
    d = grasp.lift_direction
    dev, off_vertical = [], []
    for x in q:
        e = tri_shifted.tcp_pose(tri_shifted.compose(x, [arm]), arm).translation - p_g
        dev.append(np.linalg.norm(e[:2] - e[2] / d[2] * d[:2]))  # horizontal distance from the line
        off_vertical.append(np.linalg.norm(e[:2]))
    assert max(dev) < opt.config.vertical_tolerance + 1.5e-3, max(dev)
    assert off_vertical[-1] == pytest.approx(SHIFT, abs=1e-3)


def test_the_skeletons_lift_targets_the_displaced_point_along_the_direction(tri_shifted):
    grasp, arm = _wall_grasp(tri_shifted)
    grasps = [None] * tri_shifted.n_arms
    grasps[arm] = grasp
    sk = Skeleton.from_action(JointAction(tuple(grasps)), tri_shifted.spec)
    specs = {s.name.split("/")[-1]: s for s in sk.constraints if s.phase == "lift"}
    assert np.allclose(specs["lift_position"].target, grasp.position + lift_displacement(tri_shifted.spec, grasp))
    line = specs["lift_line"]
    assert line.kind is ConstraintKind.TCP_LINE
    assert np.allclose(line.target[:3], grasp.position) and np.allclose(line.target[3:], grasp.lift_direction)
    assert np.allclose(specs["lift_position"].target - grasp.position,
                       [-SHIFT, 0.0, tri_shifted.spec.gripper.lift_height], atol=1e-9)


def test_bad_lift_input_is_refused_naming_it(tmp_path):
    with pytest.raises(InvalidInputError, match="lift_direction"):
        Grasp(np.zeros(3), 0.0, 0.02, lift_direction=np.array([0.1, 0.0, -1.0]))
    src = open(load_cell("panda_dual").path).read()  # a cell file without lift keys
    for bad, what, valid in (("lift_shift = -0.01", "gripper.lift_shift", ">= 0 [m]"),
                             ("lift_shift = 0.25", "gripper.lift_shift", "less than lift_height 0.2 [m]"),
                             ("lift_gap = -1", "gripper.lift_gap", ">= 0 [m]"),
                             ("lift_follow = -0.1", "gripper.lift_follow", ">= 0 [m]")):
        p = tmp_path / "cell.toml"
        p.write_text(src.replace("[gripper]\n", f"[gripper]\n{bad}\n"))
        with pytest.raises(CellFileError) as in_file:
            load_cell(str(p))
        assert in_file.value.path == str(p) and in_file.value.field == what and valid in str(in_file.value)
        # the same check, by hand: the same key and the same words, without a file
        key, value = bad.split(" = ")
        with pytest.raises(InvalidInputError) as by_hand:
            GripperSpec(**{key: float(value)})
        assert str(by_hand.value) == f"{what}: {str(in_file.value).split(': ', 2)[2]}"


def _height_field_points(camera, boxes) -> np.ndarray:
    """The world points (H, W, 3) [m] a noise-free depth image of ``camera`` sees over a floor at z = 0 with
    axis-aligned boxes ``(x0, x1, y0, y1, top)`` [m] on it: each pixel's ray met at the top face of the box
    it crosses there (the floor elsewhere; the boxes are low, their sides are not resolved)."""
    from lgp_binpick.pinhole import ray_directions

    R = ray_directions(camera)
    o = camera.T_world_camera[:3, 3]
    P = o + R * (-o[2] / R[..., 2])[..., None]  # on the floor
    for x0, x1, y0, y1, top in boxes:
        Q = o + R * ((top - o[2]) / R[..., 2])[..., None]
        on = (Q[..., 0] >= x0) & (Q[..., 0] <= x1) & (Q[..., 1] >= y0) & (Q[..., 1] <= y1)
        P = np.where(on[..., None] & (Q[..., 2:3] > P[..., 2:3]), Q, P)
    return P


def test_the_image_is_followed_along_the_handle_to_the_shaft(tri_shifted):
    """A screwdriver-like object along x on the floor: a handle 34 mm high over x in [0, 0.1] m and a shaft
    8 mm high and 8 mm wide over [0.1, 0.17] m, its end 5 mm from the +x wall's inner face (x = 0.18 m), and
    a box 20 mm high 1 cm past the handle's other end. The handle's seen region (12 mm height steps) stops
    where the shaft begins, 8 cm from the wall; :func:`follow_axis` reaches the shaft's end within a step and a
    pixel (the lift then leans away from the wall), and stops at the 1 cm of floor before the box."""
    from lgp_binpick.perception.lift import FOLLOW_STEP, REGION_STEP, follow_axis, lift_direction
    from lgp_binpick.perception.proposals import seen_region

    spec, cam = tri_shifted.spec, tri_shifted.spec.camera
    P = _height_field_points(cam, [(0.0, 0.1, -0.017, 0.017, 0.034), (0.1, 0.175, -0.004, 0.004, 0.008),
                                   (-0.06, -0.01, -0.02, 0.02, 0.02)])
    grasp = Grasp(np.array([0.05, 0.0, 0.02]), np.pi / 2, 0.034)
    inside = spec.bin.floor_bounds(0.003)
    r_lo, c_lo, mask = seen_region(grasp, P, cam, 0.0, reach=spec.gripper.lift_reach, step=REGION_STEP,
                                   inside=inside)
    xy = P[r_lo:r_lo + mask.shape[0], c_lo:c_lo + mask.shape[1]][mask][:, :2]
    px = (cam.T_world_camera[2, 3]) / cam.fy  # a pixel at the floor [m]
    assert xy[:, 0].max() == pytest.approx(0.1, abs=2 * px) and xy[:, 0].min() == pytest.approx(0.0, abs=2 * px)
    F = follow_axis(xy, P, cam, 0.0, grasp.position[:2], spec.gripper.lift_reach, 0.12, inside)
    assert F[:, 0].max() == pytest.approx(0.175, abs=FOLLOW_STEP + 2 * px)
    assert F[:, 0].min() > -0.01 - px  # not over the floor gap to the box
    assert np.all(np.abs(F[:, 1]) <= 0.004 + px)
    assert follow_axis(xy, P, cam, 0.0, grasp.position[:2], spec.gripper.lift_reach, 0.0, inside).shape == (0, 2)
    g = spec.gripper
    assert lift_direction(grasp, P, cam, 0.0, spec.bin, g, inside=inside).lift_direction is None
    d = lift_direction(grasp, P, cam, 0.0, spec.bin, dataclasses.replace(g, lift_follow=0.12),
                       inside=inside).lift_direction
    assert d is not None and d[0] < 0 and abs(d[1]) < 1e-9 and -d[0] / d[2] == pytest.approx(SHIFT / g.lift_height)
