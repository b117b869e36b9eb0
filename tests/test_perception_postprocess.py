"""Post-processing: missing depth, the bin crop, peak decoding and back-projection to world grasps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lgp_binpick.camera import DepthImage, project
from lgp_binpick.cell import load_cell
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.perception.labels import GraspRect, rasterise
from lgp_binpick.perception.postprocess import (
    BinCrop,
    DecodeConfig,
    GraspPoseConfig,
    decode,
    fill_missing,
    peaks,
    to_world,
)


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
    g = to_world(rect, depth, cam, quality=0.7, config=GraspPoseConfig(depth_offset=0.0))
    np.testing.assert_allclose(g.position, p_world, atol=1e-6)  # float32 depth image
    assert g.yaw == pytest.approx(0.0, abs=1e-9)
    assert g.width == pytest.approx(20.0 * float(z) / cam.fy)
    assert g.quality == 0.7
    # with the default offset the TCP goes 15 mm below the seen surface, never below the floor clearance
    g2 = to_world(rect, depth, cam)
    assert g2.position[2] == pytest.approx(0.03 - 0.015, abs=1e-6)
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
