"""Post-processing: missing depth, the bin crop, peak decoding and back-projection to world grasps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lgp_binpick.cell import load_cell
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.perception.labels import GraspRect, rasterise
from lgp_binpick.perception.postprocess import (
    BinCrop,
    DecodeConfig,
    GraspPoseConfig,
    GripperShape,
    decode,
    fill_missing,
    gripper_collision,
    peaks,
    to_world,
)
from lgp_binpick.pinhole import DepthImage, backproject, project
from lgp_binpick.types import Grasp


@pytest.fixture(scope="module")
def cell():
    return load_cell("panda_dual")


def test_fill_missing_uses_nearest_valid_pixel():
    d = np.full((5, 6), 0.9, np.float32)
    d[:, 3:] = 0.8
    d[2, 1] = np.nan
    d[2, 4] = 0.0
    d[0, 5] = -1.0
    f = fill_missing(d)
    assert f[2, 1] == pytest.approx(0.9) and f[2, 4] == pytest.approx(0.8) and f[0, 5] == pytest.approx(0.8)
    assert np.all(np.isfinite(f))
    with pytest.raises(InvalidInputError, match="no valid pixel"):
        fill_missing(np.full((4, 4), np.nan))
    with pytest.raises(InvalidInputError, match="2-D"):
        fill_missing(np.zeros(5))


def test_backprojected_grasp_is_the_known_world_point(cell):
    cam = cell.camera
    p_world = np.array([0.55, -0.08, 0.03])
    r, c, z = project(cam, p_world)
    depth = np.full((cam.height, cam.width), float(z), np.float32)
    # closing direction along world +x, which the camera shows as image-up (cell file: up = +x)
    rect = GraspRect(float(r), float(c), math.pi / 2, width=20.0, length=10.0)
    g = to_world(rect, depth, cam, quality=0.7)
    # a flat surface shows no thickness: the TCP stays on the back-projected surface point
    np.testing.assert_allclose(g.position, p_world, atol=1e-6)  # float32 depth image
    assert g.yaw == pytest.approx(0.0, abs=1e-9)
    # opening [px] * depth / f, minus the two 10 mm finger clearances of the labels
    assert g.width == pytest.approx(20.0 * float(z) / cam.fy - 0.02)
    assert g.quality == 0.7
    # a 30 mm tall slab on the table, narrower than the opening: the TCP goes to the slab's middle height
    _, _, z_floor = project(cam, np.array([0.55, -0.08, 0.0]))
    slab = np.full((cam.height, cam.width), float(z_floor), np.float32)
    ri, ci = int(round(float(r))), int(round(float(c)))
    slab[ri - 5 : ri + 6, ci - 5 : ci + 6] = float(z)  # 11 px across < 20 px opening
    g2 = to_world(rect, slab, cam)
    assert g2.position[2] == pytest.approx(0.015, abs=1e-6)
    # ... but never more than max_depth_offset below the top, nor below the floor clearance
    g2b = to_world(rect, slab, cam, config=GraspPoseConfig(max_depth_offset=0.005))
    assert g2b.position[2] == pytest.approx(0.025, abs=1e-6)
    assert to_world(rect, np.full_like(slab, float(z_floor)), cam).position[2] == pytest.approx(0.01)
    # closing direction along image +col is world -y for this camera -> yaw ±90°
    g3 = to_world(GraspRect(float(r), float(c), 0.0, 20.0, 10.0), depth, cam)
    assert abs(abs(g3.yaw) - math.pi / 2) < 1e-9


def test_bin_crop_covers_the_bin_and_round_trips(cell):
    crop = BinCrop.around_bin(cell, 96)
    b = cell.bin
    corners = np.array(
        [
            [b.center[0] + sx * b.inner_size[0] / 2, b.center[1] + sy * b.inner_size[1] / 2, 0.0]
            for sx in (-1, 1)
            for sy in (-1, 1)
        ]
    )
    r, c, _ = project(cell.camera, corners)
    ri, ci = crop.to_input(r, c)
    assert np.all((ri >= 0) & (ri <= 95) & (ci >= 0) & (ci <= 95))
    r2, c2 = crop.to_image(ri, ci)
    np.testing.assert_allclose(r2, r)
    np.testing.assert_allclose(c2, c)
    img = np.add.outer(np.arange(cell.camera.height), np.zeros(cell.camera.width)).astype(
        np.float32
    )  # value = row
    out = crop.apply(img)
    assert out.shape == (96, 96)
    rr, _ = crop.to_image(np.arange(96), 0)
    np.testing.assert_allclose(out[:, 10], np.clip(rr, crop.row0, crop.row0 + crop.side - 1), atol=1e-4)
    with pytest.raises(InvalidInputError, match="shape"):
        crop.apply(np.zeros((10, 10)))


def test_windows_see_a_wide_area_at_the_trained_scale():
    """A bin of the training size gets its one window; the flat table's 40 x 70 cm area gets windows of the
    training window's side (0.50 m at the table, analytic for the 40-degree camera 1 m up) that cover its
    corners, inside the image, neighbours overlapping by at least a quarter."""
    from lgp_binpick.perception.detector import training_window_m

    dual, table = load_cell("panda_dual"), load_cell("panda_dual_table")
    wm = training_window_m("panda_dual")
    single = BinCrop.around_bin(dual, 96)
    assert wm == pytest.approx(single.side * 1.0 * math.tan(math.radians(20.0)) / 120.0, rel=1e-9)  # side x metres per px
    assert BinCrop.windows(dual, 96, wm) == (single,)
    ws = BinCrop.windows(table, 96, wm)
    assert len(ws) == 2 and all(w.side == single.side and w.size == 96 for w in ws)
    assert all(0 <= w.row0 <= 240 - w.side and 0 <= w.col0 <= 320 - w.side for w in ws)
    b = table.bin
    rim = np.array([[b.center[0] + sx * b.inner_size[0] / 2, b.center[1] + sy * b.inner_size[1] / 2, 0.0]
                    for sx in (-1, 1) for sy in (-1, 1)])
    r, c, _ = project(table.camera, rim)
    for ri, ci in zip(r, c, strict=True):
        assert any(w.row0 <= ri <= w.row0 + w.side and w.col0 <= ci <= w.col0 + w.side for w in ws)
    (a, bb) = sorted(ws, key=lambda w: w.col0)
    assert a.col0 + a.side - bb.col0 >= 0.25 * a.side
    assert BinCrop.around_bin(table, 96).side > 1.4 * single.side  # one window would shrink the objects by a third
    for bad, what in ((0.0, "window_m"), (float("nan"), "window_m")):
        with pytest.raises(InvalidInputError, match=what):
            BinCrop.windows(table, 96, bad)
    with pytest.raises(InvalidInputError, match="overlap"):
        BinCrop.windows(table, 96, wm, overlap=1.0)


def test_decode_recovers_rasterised_grasps():
    rects = [
        GraspRect(20.0, 20.0, math.radians(30), 18.0, 9.0),
        GraspRect(60.0, 70.0, math.radians(-75), 24.0, 12.0),
    ]
    maps = rasterise(rects, 96)
    dets = decode(maps, DecodeConfig(k=5, min_distance=5))
    assert len(dets) == 2
    for rect in rects:
        best = min(dets, key=lambda d: math.hypot(d.rect.row - rect.row, d.rect.col - rect.col))
        assert math.hypot(best.rect.row - rect.row, best.rect.col - rect.col) <= 1.5
        assert abs(best.rect.angle - rect.angle) < math.radians(3)
        assert best.rect.width == pytest.approx(rect.width, rel=0.1)


def test_peaks_order_distance_and_threshold():
    q = np.zeros((40, 40))
    q[10, 10], q[10, 12], q[30, 30], q[5, 35] = 0.9, 0.8, 0.5, 0.1
    assert peaks(q, k=5, min_distance=3, threshold=0.2) == [(10, 10), (30, 30)]
    assert peaks(q, k=1, min_distance=1, threshold=0.05) == [(10, 10)]
    assert len(peaks(q, k=5, min_distance=1, threshold=0.05)) == 4


def test_depth_image_wrong_size_is_refused(cell):
    with pytest.raises(InvalidInputError, match="shape"):
        DepthImage(np.zeros((10, 10)), cell.camera)


def _box_heights(cam, boxes):
    """Exact seen heights [m] of axis-aligned box tops ((x0, x1, y0, y1, top) [m]) on the table z = 0."""
    rows, cols = np.indices((cam.height, cam.width))
    o = backproject(cam, rows, cols, np.zeros(rows.shape))
    v = backproject(cam, rows, cols, np.ones(rows.shape)) - o
    heights = np.zeros(rows.shape)
    for x0, x1, y0, y1, top in sorted(boxes, key=lambda b: b[4]):
        p = o + ((top - o[..., 2]) / v[..., 2])[..., None] * v  # where each pixel's ray crosses z = top
        inside = (p[..., 0] >= x0) & (p[..., 0] <= x1) & (p[..., 1] >= y0) & (p[..., 1] <= y1)
        heights[inside] = np.maximum(heights[inside], top)
    return heights


def test_gripper_collision_finds_what_stops_the_hand(cell):
    cam, sh = cell.camera, GripperShape()
    x, y = 0.55, -0.05
    # a 25 mm wide, 14 mm thick bar (the wrench's handle) along world y; closing along world x (yaw 0)
    bar = (x - 0.0125, x + 0.0125, y - 0.08, y + 0.08, 0.014)
    g = Grasp(np.array([x, y, 0.007]), 0.0, 0.025)
    free = gripper_collision(g, _box_heights(cam, [bar]), cam, sh)
    # nothing in the way: the TCP goes down to where the pads touch the floor, the pads cover the bar
    assert free.free and free.part == ""
    assert free.z_stop == pytest.approx(sh.pad_below_tcp)
    assert free.grip == pytest.approx(0.014)
    # a 20 mm tall neighbour under the +x pad (pad inner face at 12.5 + 15 mm from the centre)
    nb = (x + 0.03, x + 0.05, y - 0.02, y + 0.02, 0.020)
    chk = gripper_collision(g, _box_heights(cam, [bar, nb]), cam, sh)
    assert chk.part == "pad+" and not chk.free
    assert chk.z_stop == pytest.approx(0.020 + sh.pad_below_tcp)
    assert chk.grip == pytest.approx(0.014 - 0.020)
    # a 60 mm bin wall 90 mm away along the closing direction: only the hand reaches over it
    wall = (x + 0.09, x + 0.11, y - 0.3, y + 0.3, 0.060)
    chk = gripper_collision(g, _box_heights(cam, [bar, wall]), cam, sh)
    assert chk.part == "hand" and not chk.free
    assert chk.z_stop == pytest.approx(0.060 - sh.hand_above_tcp)
    assert chk.grip == pytest.approx(0.014 - (0.060 - sh.hand_above_tcp - sh.pad_below_tcp))
    # closing along the wall instead (yaw 90 deg) keeps the hand clear of it (the bar, turned, too)
    bar_x = (x - 0.08, x + 0.08, y - 0.0125, y + 0.0125, 0.014)
    g90 = Grasp(np.array([x, y, 0.007]), math.pi / 2, 0.025)
    assert gripper_collision(g90, _box_heights(cam, [bar_x, wall]), cam, sh).free


def test_gripper_shape_is_the_simulated_franka_hand(cell):
    """The defaults of GripperShape against the hand's collision geoms in the MuJoCo cell (TCP frame)."""
    mujoco = pytest.importorskip("mujoco")
    from lgp_binpick.objects import object_library
    from lgp_binpick.problem import Problem
    from lgp_binpick.sim.scene import scene_from_problem
    from lgp_binpick.workcell import Workcell

    wc = Workcell(cell)
    scene = scene_from_problem(Problem("empty", cell, (), object_library(None)))
    scene.forward()
    m, d = scene.model, scene.data
    T_tcp_world = np.linalg.inv(wc.tcp_pose(wc.q_home, 0).homogeneous)
    half = scene.gripper_opening(0) / 2
    boxes = {}
    for name in ("panda_hand", "panda_leftfinger"):
        body = m.body(f"{scene.arms[0].name}/{name}").id
        for gid in range(m.ngeom):
            if m.geom_bodyid[gid] != body or not (m.geom_contype[gid] or m.geom_conaffinity[gid]):
                continue
            if m.geom_type[gid] == mujoco.mjtGeom.mjGEOM_MESH:
                mid = m.geom_dataid[gid]
                v = m.mesh_vert[m.mesh_vertadr[mid] : m.mesh_vertadr[mid] + m.mesh_vertnum[mid]]
            else:
                v = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T * m.geom_size[gid]
            w = v @ d.geom_xmat[gid].reshape(3, 3).T + d.geom_xpos[gid]
            p = w @ T_tcp_world[:3, :3].T + T_tcp_world[:3, 3]  # TCP frame: x across, y closing, z down
            boxes.setdefault(name, []).append((p.min(0), p.max(0)))
    ((hlo, hhi),) = boxes["panda_hand"]
    sh = GripperShape()
    assert -hhi[2] == pytest.approx(sh.hand_above_tcp, abs=5e-4)  # bottom of the hand above the TCP
    assert max(-hlo[1], hhi[1]) <= sh.hand_half_length + 5e-4
    assert max(-hlo[0], hhi[0]) <= sh.hand_half_width + 5e-4
    fingers = boxes["panda_leftfinger"]
    pad = max(fingers, key=lambda b: b[1][2])  # the lowest-reaching box is the pad
    assert pad[1][2] == pytest.approx(sh.pad_below_tcp, abs=5e-4)
    assert pad[0][1] == pytest.approx(half, abs=5e-4)  # inner face at half the opening
    assert pad[1][1] - pad[0][1] == pytest.approx(sh.pad_depth, abs=5e-4)
    assert max(-pad[0][0], pad[1][0]) == pytest.approx(sh.pad_half_width, abs=5e-4)
    for lo, hi in fingers:  # every other finger box lies within the "finger" part of the shape
        if hi[2] > 0:
            continue
        assert -hi[2] >= sh.finger_above_tcp - 5e-4
        assert hi[1] - half <= sh.finger_reach + 5e-4 and max(-lo[0], hi[0]) <= sh.finger_half_width + 5e-4
