"""Grasps whose closing fingers meet a bin wall or close on two objects, against independent truths.

The wall: :func:`~lgp_binpick.task.actions.fingers_close_free` (each finger box slid in Coal from the round's
opening to closed) against the whole workcell checker (Pinocchio's broadphase over every collision pair)
stepped every millimetre of opening, on grasps placed analytically about the bin's walls. Two objects: the
depth-image checks of :mod:`lgp_binpick.perception.proposals` on images ray-cast exactly (slab
intersection) from hand-built boxes, against the boxes' own geometry.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from lgp_binpick.motion.checkers import planning_checker
from lgp_binpick.perception.postprocess import GripperShape, surface_points
from lgp_binpick.perception.proposals import closing_line_surfaces, encloses_several
from lgp_binpick.pinhole import backproject
from lgp_binpick.task.actions import ActionSpaceConfig, fingers_close_free, grasp_opening, reach
from lgp_binpick.types import Grasp

PLAIN = ActionSpaceConfig(check_closing=False)


def stepped_close_free(wc, chk, arm, q_grasp, grasp, step=0.001) -> bool:
    """The independent truth: the whole checker at every ``step`` [m] of opening, from the round's
    opening to closed (the fingers at the hand's largest opening afterwards)."""
    q = wc.compose(q_grasp, [arm])
    hi = grasp_opening(wc, grasp)
    try:
        for w in np.linspace(hi, 0.0, int(math.ceil(hi / step)) + 1):
            wc.set_gripper(arm, float(w))
            if not chk.is_valid(q):
                return False
        return True
    finally:
        wc.set_gripper(arm, wc.spec.gripper.max_opening)


@pytest.fixture(scope="module")
def cell(dual):
    return dual, planning_checker(dual, 0.01)


def _wall_grasp(wc, offset: float, width: float) -> Grasp:
    """A top-down grasp closing along y at the +y wall: its centre ``offset`` [m] from the wall's mid-plane
    (+: outwards), 25 mm over the floor."""
    b = wc.spec.bin
    y_mid = b.center[1] + b.inner_size[1] / 2 + b.wall_thickness / 2
    return Grasp(np.array([b.center[0] - 0.05, y_mid + offset, wc.spec.table_top + 0.025]), math.pi / 2, width)


def test_a_wall_between_the_pads_is_caught_by_closing_to_closed(cell):
    """The wall stands between the pads at the grasp's width (5 mm clear of each pad), so the hand at that
    width collides with nothing; closing further the pads meet it, as the MuJoCo fingers did."""
    wc, chk = cell
    t = wc.spec.bin.wall_thickness
    g = _wall_grasp(wc, 0.0, t + 0.01)
    r = reach(wc, chk, 1, g, PLAIN)
    assert r.success, r.reason
    q = wc.compose(r.q_grasp, [1])
    wc.set_gripper(1, g.width)
    try:
        assert chk.is_valid(q)  # at the grasp's width the wall is between the pads
    finally:
        wc.set_gripper(1, wc.spec.gripper.max_opening)
    assert not stepped_close_free(wc, chk, 1, r.q_grasp, g)
    assert not fingers_close_free(wc, chk, 1, r.q_grasp, g)
    assert reach(wc, chk, 1, g, ActionSpaceConfig(check_closing=True)).reason == "collision_closing"
    assert wc.gripper_opening(1) == wc.spec.gripper.max_opening  # left as joint feasibility expects


def test_grasps_clear_of_the_walls_pass(cell):
    """In the bin's middle, and beside the wall with the open outer pad's face 5 mm inside it: free."""
    wc, chk = cell
    b = wc.spec.bin
    width = 0.02
    beside = _wall_grasp(wc, 0.0, width)
    # the outer pad's outer face 5 mm inside the wall's inner face: pad depth 15.2 mm (GripperShape)
    shift = b.wall_thickness / 2 + 0.005 + grasp_opening(wc, beside) / 2 + GripperShape().pad_depth
    for g in (Grasp(np.array([b.center[0], b.center[1], wc.spec.table_top + 0.025]), 0.3, width),
              Grasp(beside.position - np.array([0.0, shift, 0.0]), beside.yaw, width)):
        r = reach(wc, chk, 1, g, PLAIN)
        assert r.success, r.reason
        assert stepped_close_free(wc, chk, 1, r.q_grasp, g)
        assert fingers_close_free(wc, chk, 1, r.q_grasp, g)


def test_the_coal_sweep_agrees_with_the_whole_checker_near_every_wall(cell):
    """Seeded grasps about the four walls (both arms, any yaw and width): the same verdict as the whole
    checker stepped every millimetre, and both verdicts occur."""
    wc, chk = cell
    b = wc.spec.bin
    rng = np.random.default_rng(7)
    hx, hy = b.inner_size[0] / 2 + b.wall_thickness / 2, b.inner_size[1] / 2 + b.wall_thickness / 2
    verdicts = []
    while len(verdicts) < 24:
        side = int(rng.integers(4))
        u, d = rng.uniform(-0.8, 0.8), rng.uniform(-0.04, 0.04)
        x, y = [(hx + d, u * hy), (-hx + d, u * hy), (u * hx, hy + d), (u * hx, -hy + d)][side]
        g = Grasp(np.array([b.center[0] + x, b.center[1] + y, wc.spec.table_top + rng.uniform(0.013, 0.035)]),
                  float(rng.uniform(-math.pi, math.pi)), float(rng.uniform(0.0, 0.045)))
        arm = int(rng.integers(2))
        r = reach(wc, chk, arm, g, PLAIN)
        if not r.success:
            continue
        truth = stepped_close_free(wc, chk, arm, r.q_grasp, g)
        assert fingers_close_free(wc, chk, arm, r.q_grasp, g) == truth, (arm, g)
        verdicts.append(truth)
    assert any(verdicts) and not all(verdicts)


# ------------------------------------------------------------------------------------ two objects


def raycast_boxes(camera, boxes) -> np.ndarray:
    """Exact depth image [m] (along the optical axis) of axis-aligned boxes ``(lo, hi)`` (3,) [m] on the
    floor z = 0, by slab intersection of each pixel's ray."""
    rows, cols = np.indices((camera.height, camera.width))
    o = np.asarray(camera.T_world_camera)[:3, 3]
    d = backproject(camera, rows, cols, np.ones(rows.shape)) - o  # depth 1 along the axis at t = 1
    depth = (0.0 - o[2]) / d[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        for lo, hi in boxes:
            t0, t1 = (np.asarray(lo) - o) / d, (np.asarray(hi) - o) / d
            enter = np.minimum(t0, t1).max(axis=-1)
            leave = np.maximum(t0, t1).min(axis=-1)
            hit = (enter <= leave) & (enter > 0)
            depth = np.where(hit & (enter < depth), enter, depth)
    return depth


def _box(cx, cy, sx, sy, z0, z1):
    return (np.array([cx - sx / 2, cy - sy / 2, z0]), np.array([cx + sx / 2, cy + sy / 2, z1]))


@pytest.mark.parametrize("scene, several", [
    ("one box", False),
    ("neighbour outside the opening", False),
    ("neighbour between the pads", True),
    ("box lying on a lower box", True),
])
def test_two_objects_in_the_closing_volume(dual, scene, several):
    """A grasp closing along x on a 2 cm box (its TCP 10 mm up, the pads 50 mm apart where they come
    down): a second box counts where it stands between the pads and above their lower edge (the boxes'
    geometry decides it), not where it stands beyond the open pads."""
    camera = dual.spec.camera
    cx, cy = dual.spec.bin.center
    shape = GripperShape(max_opening=dual.spec.gripper.max_opening)
    g = Grasp(np.array([cx, cy, 0.010]), 0.0, 0.02)
    half = shape.opening(g.width) / 2
    boxes = [_box(cx, cy, 0.02, 0.06, 0.0, 0.02)]
    if scene == "neighbour outside the opening":
        boxes.append(_box(cx + half + 0.02, cy, 0.02, 0.06, 0.0, 0.02))
    elif scene == "neighbour between the pads":
        boxes.append(_box(cx + 0.019, cy, 0.008, 0.06, 0.0, 0.015))  # 5 mm gap, inside the pads' 25 mm
    elif scene == "box lying on a lower box":
        boxes = [_box(cx + 0.005, cy, 0.04, 0.06, 0.0, 0.008), _box(cx - 0.005, cy, 0.02, 0.06, 0.008, 0.024)]
        g = Grasp(np.array([cx - 0.005, cy, 0.012]), 0.0, 0.02)
    # the truth from the boxes: footprints inside the closing rectangle, tops above the pads' lower edge
    lo_x, hi_x = g.position[0] - half, g.position[0] + half
    inside = [b for b in boxes if b[0][0] < hi_x and b[1][0] > lo_x and b[1][2] > g.position[2] - shape.pad_below_tcp]
    assert (len(inside) > 1) == several
    depth = raycast_boxes(camera, boxes)
    points = surface_points(depth, camera)
    assert abs(np.nanmin(points[..., 2])) < 1e-9  # the floor seen at z = 0
    assert encloses_several(g, points[..., 2], camera, shape) == several
    assert closing_line_surfaces(g, points[..., 2], camera, shape) == (2 if several else 1)
