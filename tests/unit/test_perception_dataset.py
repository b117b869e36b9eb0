"""Synthetic data: rendered depth against analytic geometry, labels, augmentation and shards."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lgp_binpick.cell import load_cell
from lgp_binpick.objects import STANDINS
from lgp_binpick.perception.dataset import (
    AugmentConfig,
    DatasetConfig,
    augment,
    generate_sample,
    grasp_rects,
    load_dataset,
    settle_and_raycast,
    transform_rects,
    write_dataset,
)
from lgp_binpick.perception.labels import GraspRect, angle_difference, rasterise
from lgp_binpick.perception.oracle import ranked_oracle_grasps
from lgp_binpick.pinhole import backproject, project
from lgp_binpick.problem import ObjectInstance, Problem


@pytest.fixture(scope="module")
def cell():
    return load_cell("panda_dual")


def _one_wrench(cell, yaw: float) -> Problem:
    spec = STANDINS["adjustable_wrench"]
    T = np.eye(4)
    T[:3, :3] = [[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]]
    T[:3, 3] = [0.52, -0.04, spec.half_height()]
    return Problem("one", cell, (ObjectInstance("adjustable_wrench", T, 0),), dict(STANDINS))


@pytest.mark.parametrize("yaw", [0.0, 0.7, -1.2])
def test_raycast_depth_and_labels_of_a_known_object(cell, yaw):
    p = _one_wrench(cell, yaw)
    rb = settle_and_raycast(p, settle_time=0.0)  # no stepping: the pose as given
    T = p.objects[0].T_world_object
    # handle: box 0.15 x 0.025 x 0.012 centred 0.0265 m behind the COM along x, 1 mm low: top at z0 + 0.005
    top = T[:3, :3] @ np.array([-0.06, 0.0, -0.001 + 0.006]) + T[:3, 3]
    r, c, z = project(cell.camera, top)
    r, c = int(round(float(r))), int(round(float(c)))
    assert rb.owner[r, c] == 0
    # the pixel centre is within half a pixel of the projected point; the handle top is flat
    assert rb.depth[r, c] == pytest.approx(float(z), abs=1e-4)
    # floor of the bin beside the object: the table top at z = 0 -> depth 1.0 / cos of the ray
    assert np.nanmax(rb.depth) > 0.99 and rb.owner.max() == 0
    rects = grasp_rects(rb.problem, rb.depth, rb.owner)
    assert len(rects) == 13  # 0.12 m grasp segment every 10 mm, all visible and free
    for rect in rects:
        # closing direction across the handle: world yaw + 90 deg, which this camera (image up = world +x)
        # shows at image angle yaw + 180 deg = yaw (mod 180)
        assert angle_difference(rect.angle, yaw) < 1e-6
        # opening = 25 mm handle + 2 x 10 mm clearance, in pixels at the grasp depth
        depth_g = float(project(cell.camera, T[:3, 3])[2])
        assert rect.width == pytest.approx(0.045 * cell.camera.fy / depth_g, rel=0.02)
        assert rb.owner[int(round(rect.row)), int(round(rect.col))] == 0


def test_occluded_grasps_are_dropped(cell):
    p = _one_wrench(cell, 0.0)
    rb = settle_and_raycast(p, settle_time=0.0)
    owner = rb.owner.copy()
    owner[:120, :] = -1  # pretend something else covers the image above row 120 (part of the handle)
    n_all = len(grasp_rects(rb.problem, rb.depth, rb.owner))
    n_vis = len(grasp_rects(rb.problem, rb.depth, owner))
    assert 0 < n_vis < n_all
    # a surface 10 cm above the table all around the object (under the fingers) removes every grasp
    depth = np.where(rb.owner == 0, rb.depth, 0.9)
    assert len(grasp_rects(rb.problem, depth, rb.owner)) == 0


@pytest.mark.parametrize(
    "band,stopped",
    [
        ((0.016, 0.026), True),  # under a finger pad (15.0-30.2 mm beyond the side)
        ((0.033, 0.040), True),  # beyond the pads, under a finger body (to 41 mm beyond the side)
        ((0.003, 0.008), False),  # between the object and the open pads: nothing touches it
    ],
)
def test_hand_check_drops_grasps_whose_hand_lands_on_a_neighbour(cell, band, stopped):
    """A 30 mm high strip along the wrench handle, beyond the single-pixel finger point (10 mm from the
    side), stops the descending Franka hand when it lies under a pad or a finger body."""
    p = _one_wrench(cell, 0.0)
    rb = settle_and_raycast(p, settle_time=0.0)
    cam = cell.camera
    rows, cols = np.indices(rb.depth.shape)
    h = 0.03
    z_plane = float(project(cam, np.array([0.45, 0.0, h]))[2])  # the camera looks straight down
    xy = backproject(cam, rows, cols, np.full(rb.depth.shape, z_plane))
    dy = xy[..., 1] - p.objects[0].T_world_object[1, 3]  # the handle runs along world x, 12.5 mm half-width
    strip = (dy > 0.0125 + band[0]) & (dy < 0.0125 + band[1]) & (rb.owner != 0)
    assert strip.sum() > 100
    depth = np.where(strip, z_plane, rb.depth).astype(np.float32)
    n_free = len(grasp_rects(rb.problem, rb.depth, rb.owner))
    n_pixel = len(grasp_rects(rb.problem, depth, rb.owner, DatasetConfig(hand_check=False)))
    n_hand = len(grasp_rects(rb.problem, depth, rb.owner))
    assert n_free == n_pixel == 13  # the single-pixel finger test does not see the strip
    assert n_hand == (0 if stopped else 13)
    assert len(ranked_oracle_grasps(rb.problem, depth, rb.owner)) == (0 if stopped else 1)


@pytest.mark.parametrize("k,flip", [(1, False), (2, True), (3, False), (0, True)])
def test_augmentation_moves_labels_with_the_image(k, flip):
    rects = [
        GraspRect(20.0, 30.0, math.radians(25), 14.0, 7.0),
        GraspRect(60.0, 45.0, math.radians(-70), 10.0, 5.0),
    ]
    m = rasterise(rects, 96)
    img = np.rot90(m.quality, k)
    ang = np.rot90(m.angle, k) + k * math.pi / 2  # rotating the image anticlockwise turns every grasp too
    if flip:
        img, ang = img[:, ::-1], math.pi - ang[:, ::-1]  # mirroring the columns mirrors the angle
    m2 = rasterise(transform_rects(rects, 96, k, flip), 96)
    assert np.abs(m2.quality - img).sum() <= 4  # pixel-centre ties on the rectangle's edges
    both = (m2.quality > 0) & (img > 0)
    d = np.abs(((m2.angle - ang)[both] + math.pi / 2) % math.pi - math.pi / 2)
    assert d.max() < 1e-5


def test_augment_noise_and_dropout_are_filled():
    rng = np.random.default_rng(0)
    d = np.full((32, 32), 0.95, np.float32)
    out, rects = augment(d, [], rng, AugmentConfig(noise_std=0.002, dropout=0.2, rotate=False))
    assert np.all(np.isfinite(out)) and out.shape == (32, 32)
    assert 0.0005 < np.std(out) < 0.004


def test_shards_round_trip(tmp_path):
    cfg = DatasetConfig(min_objects=2, max_objects=4, shard_size=2)
    man = write_dataset(tmp_path, 3, seed=7, config=cfg, progress=False)
    assert man["shards"] == ["shard_0000.npz", "shard_0001.npz"]
    depth, rects, man2 = load_dataset(tmp_path)
    assert depth.shape == (3, 96, 96) and man2["rects"] == sum(len(r) for r in rects) > 0
    s = generate_sample(8, cfg)  # the second bin again: same seed, same sample
    np.testing.assert_allclose(depth[1], s.depth)
    np.testing.assert_allclose(
        [(r.row, r.col, r.angle) for r in rects[1]], [(r.row, r.col, r.angle) for r in s.rects], atol=1e-4
    )
