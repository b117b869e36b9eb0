"""Grasp rectangles: rasterisation into GR-ConvNet maps, IoU and the accuracy criterion."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.perception.labels import GraspRect, angle_difference, iou, rasterise, rect_matches


def test_axis_aligned_grasp_rasterises_to_its_central_third():
    # closing direction along +col (θ = 0): opening 12 px along cols, jaw 6 px along rows
    rect = GraspRect(row=20.0, col=30.0, angle=0.0, width=12.0, length=6.0)
    maps = rasterise([rect], 64)
    rr, cc = np.nonzero(maps.quality)
    # central third of the opening: cols 30 +- 2, rows 20 +- 3 (pixel centres on the boundary included)
    assert set(cc) == set(range(28, 33)) and set(rr) == set(range(17, 24))
    assert maps.quality.sum() == 5 * 7
    np.testing.assert_allclose(maps.cos2[rr, cc], 1.0)
    np.testing.assert_allclose(maps.sin2[rr, cc], 0.0)
    np.testing.assert_allclose(maps.width[rr, cc], 12.0 / 32.0)
    assert maps.width.sum() == pytest.approx(35 * 12.0 / 32.0)
    # background: cos 1, sin 0, width 0
    assert maps.cos2[0, 0] == 1.0 and maps.sin2[0, 0] == 0.0 and maps.width[0, 0] == 0.0


def test_rotated_grasp_angle_and_pixels():
    theta = math.radians(60.0)  # closing direction up-right in the image
    rect = GraspRect(row=32.0, col=32.0, angle=theta, width=30.0, length=4.0)
    maps = rasterise([rect], 64)
    rr, cc = np.nonzero(maps.quality)
    # every labelled pixel lies within the central third along the closing direction (d_row, d_col)
    d = np.array([-math.sin(theta), math.cos(theta)])
    along = (rr - 32.0) * d[0] + (cc - 32.0) * d[1]
    across = (rr - 32.0) * -d[1] + (cc - 32.0) * d[0]
    assert np.all(np.abs(along) <= 5.0 + 1e-9) and np.all(np.abs(across) <= 2.0 + 1e-9)
    assert along.max() > 4.0 and along.min() < -4.0  # and fills it
    np.testing.assert_allclose(maps.angle[rr, cc], theta, atol=1e-6)
    np.testing.assert_allclose(maps.cos2[rr, cc], math.cos(2 * theta), atol=1e-6)
    # moving up-right along the closing direction stays inside
    assert maps.quality[32 - 4, 32 + 2] == 1.0 and maps.quality[32 + 4, 32 + 2] == 0.0


def test_width_is_clipped_and_rect_outside_image_is_empty():
    maps = rasterise([GraspRect(5.0, 5.0, 0.0, 100.0, 4.0), GraspRect(-50.0, -50.0, 0.0, 6.0, 4.0)], 32)
    assert maps.width.max() == 1.0
    assert maps.quality[:, 25:].sum() == 0


def test_iou_analytic_values():
    a = GraspRect(10.0, 10.0, 0.0, 10.0, 4.0)
    assert iou(a, a) == pytest.approx(1.0)
    # shifted by half the opening along cols: overlap 5 x 4 of union 60
    b = GraspRect(10.0, 15.0, 0.0, 10.0, 4.0)
    assert iou(a, b) == pytest.approx(20.0 / 60.0)
    # rotated by 90 degrees: a 4 x 4 square overlap of union 80 - 16
    c = GraspRect(10.0, 10.0, math.pi / 2, 10.0, 4.0)
    assert iou(a, c) == pytest.approx(16.0 / 64.0)
    assert iou(a, GraspRect(50.0, 50.0, 0.0, 10.0, 4.0)) == 0.0


def test_accuracy_criterion():
    truth = [GraspRect(10.0, 10.0, 0.0, 10.0, 5.0)]
    assert rect_matches(GraspRect(10.0, 11.0, math.radians(25), 10.0, 5.0), truth)
    assert not rect_matches(GraspRect(10.0, 10.0, math.radians(35), 10.0, 5.0), truth)  # angle off by 35°
    assert rect_matches(GraspRect(10.0, 10.0, math.radians(178), 10.0, 5.0), truth)  # θ ≡ θ + π
    assert not rect_matches(GraspRect(10.0, 30.0, 0.0, 10.0, 5.0), truth)  # no overlap
    assert angle_difference(math.radians(89), math.radians(-89)) == pytest.approx(math.radians(2))


def test_bad_rect():
    with pytest.raises(InvalidInputError):
        GraspRect(0.0, 0.0, 0.0, -1.0, 2.0)
    with pytest.raises(InvalidInputError):
        GraspRect(float("nan"), 0.0, 0.0, 1.0, 2.0)
