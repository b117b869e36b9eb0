"""Objects knocked out of the bin onto the table beside it, against independent truths.

Which places are beside the bin (:func:`~lgp_binpick.loop.world.beside_bin`) against the cell's own geometry;
the regions the depth image shows there (:func:`~lgp_binpick.perception.proposals.table_segments`) and their
principal-axis grasps on images ray-cast exactly (slab intersection) from hand-built boxes, against the
boxes' footprints.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_grasp_closing import _box, raycast_boxes

from lgp_binpick.cell import load_cell
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.loop.config import PerceptionConfig
from lgp_binpick.loop.world import RESTING_HEIGHT, beside_bin
from lgp_binpick.perception.postprocess import GripperShape, surface_points
from lgp_binpick.perception.proposals import lowest_tcp, segment_grasps, table_segments


@pytest.fixture(scope="module")
def tri_cell():
    return load_cell("panda_tri")


def test_beside_the_bin_is_the_strip_outside_its_walls(tri_cell):
    b = tri_cell.bin
    x0, x1, y0, y1 = b.floor_bounds()
    t = b.wall_thickness
    z = tri_cell.table_top + 0.02
    outside = y1 + t + 0.04  # 4 cm beyond the +y wall's outer face
    assert beside_bin(tri_cell, (0.0, outside, z), 0.12)
    assert beside_bin(tri_cell, (x0 - t - 0.11, 0.0, z), 0.12)  # beyond the -x wall, inside the strip
    assert not beside_bin(tri_cell, (0.0, outside, z), 0.0)  # margin 0: the bin only
    assert not beside_bin(tri_cell, (0.0, 0.0, z), 0.12)  # in the bin
    assert not beside_bin(tri_cell, (x1 - 0.001, y1 - 0.001, z), 0.12)  # in the bin, at its corner
    assert not beside_bin(tri_cell, (0.0, y1 + t + 0.13, z), 0.12)  # beyond the strip
    assert not beside_bin(tri_cell, (0.0, outside, tri_cell.table_top + RESTING_HEIGHT + 0.01), 0.12)  # held up, not resting
    # over a wall's top is beside the bin, not over its floor (BinSpec.over_floor, the test Pipeline.origin shares)
    on_wall = (x1 + t / 2, 0.5 * (y0 + y1), z)
    assert beside_bin(tri_cell, on_wall, 0.12) and not b.over_floor(on_wall)
    assert b.over_floor((x1, y1)) and b.over_floor((x0, 0.0)) and not b.over_floor((x1 + 1e-6, 0.0))
    # a drop zone is not beside the bin, however wide the strip: what lies there was delivered
    zone = tri_cell.arms[0].drop_zone
    assert beside_bin(tri_cell, (zone.center[0], zone.center[1] + zone.size[1] / 2 + 0.02, z), 1.0)
    assert not beside_bin(tri_cell, (zone.center[0], zone.center[1], z), 1.0)
    with pytest.raises(InvalidInputError, match="table_margin"):
        PerceptionConfig(table_margin=-0.1)
    # the strip is the cell's: the three-arm cell's file gives 12 cm, the two-arm cell none (the loop's default
    # ``table_margin`` None takes the cell's)
    assert tri_cell.bin.table_margin == 0.12 and load_cell("panda_dual").bin.table_margin == 0.0
    assert PerceptionConfig().table_margin is None


def _scene(cell):
    """Boxes on ``cell``'s table: the bin's four walls, a knife-like box in the bin, one on the table 8 cm
    beyond the +y wall (its long side along x), one beyond a 12 cm strip, and an arm-like block 0.3 m up
    over the strip. Returns the boxes and the one beside the bin."""
    b = cell.bin
    x0, x1, y0, y1 = b.floor_bounds()
    t, h = b.wall_thickness, b.inner_size[2]
    walls = [_box(0.5 * (x0 + x1), y0 - t / 2, x1 - x0 + 2 * t, t, 0.0, h), _box(0.5 * (x0 + x1), y1 + t / 2, x1 - x0 + 2 * t, t, 0.0, h),
             _box(x0 - t / 2, 0.5 * (y0 + y1), t, y1 - y0, 0.0, h), _box(x1 + t / 2, 0.5 * (y0 + y1), t, y1 - y0, 0.0, h)]
    beside = _box(0.03, y1 + t + 0.08, 0.15, 0.02, 0.0, 0.02)
    others = [_box(0.0, 0.0, 0.15, 0.02, 0.0, 0.02),  # in the bin
              _box(0.0, y1 + t + 0.20, 0.10, 0.02, 0.0, 0.02),  # beyond the strip
              _box(-0.12, y0 - t - 0.06, 0.08, 0.08, 0.30, 0.40)]  # a forearm over the strip
    return walls + [beside] + others, beside


def test_the_table_strip_holds_the_object_beside_the_bin_and_nothing_else(tri_cell):
    """Of the boxes, only the one beside the bin is seen on the table: the regions hold exactly the pixels
    whose seen point lies on it, over the table (its top face, and its side facing the camera, a region of
    its own at each step of whole pixels), and none of the walls, the box in the bin, the one beyond the
    strip or the block in the air."""
    camera = tri_cell.camera
    boxes, beside = _scene(tri_cell)
    points = surface_points(raycast_boxes(camera, boxes), camera)
    b = tri_cell.bin
    t = b.wall_thickness
    labels = table_segments(points, tri_cell.table_top, b.floor_bounds(-(t + 0.12)), (b.floor_bounds(-(t + 0.005)),))
    lo, hi = beside
    truth = ((points[..., 0] >= lo[0] - 1e-6) & (points[..., 0] <= hi[0] + 1e-6) & (points[..., 1] >= lo[1] - 1e-6)
             & (points[..., 1] <= hi[1] + 1e-6) & (points[..., 2] > 0.003))
    assert truth.sum() > 300
    assert np.array_equal(labels > 0, truth)
    sizes = np.bincount(labels[labels > 0])
    assert sizes.max() == (points[truth][:, 2] > 0.02 - 1e-6).sum()  # the top face, one region
    # without the bin's footprint left out, its walls are regions as well
    assert table_segments(points, tri_cell.table_top, b.floor_bounds(-(t + 0.12))).max() > 1
    with pytest.raises(InvalidInputError, match="rectangles"):
        table_segments(points, tri_cell.table_top, (1.0, 0.0, 0.0, 1.0))


def test_the_principal_axis_grasps_on_it_close_across_the_box(tri_cell):
    """The region's grasps lie over the box's top face, close across its long side (along y: yaw ±90°) and
    are as wide as the box is (2 cm, within a pixel and a half at the table)."""
    camera = tri_cell.camera
    boxes, (lo, hi) = _scene(tri_cell)
    points = surface_points(raycast_boxes(camera, boxes), camera)
    b = tri_cell.bin
    t = b.wall_thickness
    labels = table_segments(points, tri_cell.table_top, b.floor_bounds(-(t + 0.12)), (b.floor_bounds(-(t + 0.005)),))
    shape = GripperShape(max_opening=tri_cell.gripper.max_opening)
    gs = segment_grasps(points, labels, camera, shape, tri_cell.table_top, lowest_tcp(tri_cell.table_top, shape))
    assert len(gs) >= 3  # along the 15 cm box every 3 cm
    for g in gs:
        assert lo[0] <= g.position[0] <= hi[0] and lo[1] <= g.position[1] <= hi[1]
        assert abs(abs(g.yaw) - math.pi / 2) < math.radians(3)
        assert g.width == pytest.approx(hi[1] - lo[1], abs=0.003)
