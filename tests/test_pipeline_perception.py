"""Grasp height from the hand model on a depth image (lgp_binpick.pipeline_perception.grasp_height).

The truth is the analytic geometry of boxes on the table: a box of height h lying free is grasped at h / 2,
and a neighbour taller than the box under a finger pad makes the grasp unreachable.
"""

import numpy as np
import pytest

from lgp_binpick.camera import backproject
from lgp_binpick.cell import load_cell
from lgp_binpick.perception.postprocess import GripperShape
from lgp_binpick.pipeline_perception import grasp_height
from lgp_binpick.types import Grasp


@pytest.fixture(scope="module")
def cell():
    return load_cell("panda_dual")


def _heights(cell, boxes):
    """Surface height seen by each pixel: the table (z = 0) and axis-aligned boxes (x0, x1, y0, y1, h),
    each pixel reading the box under its table-plane point (top faces only; fine for a camera 1 m up)."""
    cam = cell.camera
    rows, cols = np.indices((cam.height, cam.width))
    d = np.full(rows.shape, 1.0)
    for _ in range(2):  # the ray meets the top face at depth 1 - h: re-project once at that depth
        p = backproject(cam, rows, cols, d)
        hz = np.zeros(rows.shape)
        for x0, x1, y0, y1, h in boxes:
            inside = (p[..., 0] >= x0) & (p[..., 0] <= x1) & (p[..., 1] >= y0) & (p[..., 1] <= y1)
            hz = np.where(inside, np.maximum(hz, h), hz)
        d = cam.T_world_camera[2, 3] - hz
    return hz


def test_free_object_is_grasped_at_mid_height_even_with_a_narrow_width(cell):
    # a 34 mm wide, 34 mm high bar along y (a lying screwdriver handle); the network said 22 mm wide
    heights = _heights(cell, [(0.433, 0.467, -0.05, 0.05, 0.034)])
    g = Grasp((0.45, 0.0, 0.034), 0.0, 0.022)  # closing along x, across the bar
    out, grip = grasp_height(g, heights, cell.camera, GripperShape(), 0.0, 0.0125)
    assert out.position[2] == pytest.approx(0.017, abs=0.002)
    assert grip == pytest.approx(0.034 - (0.017 - 0.0095), abs=0.002)
    assert out.yaw == g.yaw and out.width == pytest.approx(0.022)


def test_flat_object_is_grasped_at_the_lowest_height(cell):
    heights = _heights(cell, [(0.44, 0.46, -0.1, 0.1, 0.012)])  # a 12 mm flat bar (a wrench)
    out, _ = grasp_height(Grasp((0.45, 0.0, 0.012), 0.0, 0.02), heights, cell.camera, GripperShape(), 0.0, 0.0125)
    assert out.position[2] == pytest.approx(0.0125, abs=1e-9)


def test_tall_neighbour_under_a_pad_leaves_the_grasp_unchanged(cell):
    # the pads come down 26-41 mm from the centre: a 60 mm neighbour at 30-60 mm stops the hand
    heights = _heights(cell, [(0.433, 0.467, -0.05, 0.05, 0.034), (0.48, 0.51, -0.05, 0.05, 0.06)])
    g = Grasp((0.45, 0.0, 0.030), 0.0, 0.022)
    out, grip = grasp_height(g, heights, cell.camera, GripperShape(), 0.0, 0.0125)
    assert grip < 0 and out is g
