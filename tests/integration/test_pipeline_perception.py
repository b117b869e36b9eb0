"""Grasp height from the hand model on a depth image (lgp_binpick.perception.proposals.grasp_height).

The truth is the analytic geometry of boxes on the table: a box of height h lying free is grasped at h / 2,
and a neighbour taller than the box under a finger pad makes the grasp unreachable.
"""

import numpy as np
import pytest

from lgp_binpick.cell import load_cell
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.perception.postprocess import GripperShape
from lgp_binpick.perception.proposals import grasp_height, tilt_to_surface
from lgp_binpick.pinhole import backproject, project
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


def _points(cell, height):
    """World points (H, W, 3) the camera sees of the surface z = height(x, y) (the depth re-projected until
    it settles; the camera looks straight down from 1 m, so depth = 1 - z)."""
    cam = cell.camera
    rows, cols = np.indices((cam.height, cam.width))
    d = np.full(rows.shape, 1.0)
    for _ in range(4):
        p = backproject(cam, rows, cols, d)
        d = cam.T_world_camera[2, 3] - height(p[..., 0], p[..., 1])
    return backproject(cam, rows, cols, d)


def _boxes(boxes):
    """The surface of the table (z = 0) and axis-aligned boxes (x0, x1, y0, y1, h), as in :func:`_heights`."""
    def height(x, y):
        z = np.zeros(np.shape(x))
        for x0, x1, y0, y1, h in boxes:
            z = np.where((x >= x0) & (x <= x1) & (y >= y0) & (y <= y1), np.maximum(z, h), z)
        return z
    return height


def _tilted_plate(theta, half_width=0.03, z0=0.03, y0=0.0):
    """A plate along x, tilted by theta about x: z = z0 + tan(theta) (y - y0) over |y - y0| <= half_width."""
    def height(x, y):
        z = z0 + np.tan(theta) * (y - y0)
        return np.where((np.abs(y - y0) <= half_width) & (np.abs(x - 0.45) <= 0.05), z, 0.0)
    return height


def test_grasp_on_a_tilted_plate_approaches_along_its_normal(cell):
    theta = np.radians(35.0)
    pts = _points(cell, _tilted_plate(theta))
    g = Grasp((0.45, 0.0, 0.02), np.pi / 2, 0.02)  # the network's top-down grasp, closing across the plate
    out = tilt_to_surface(g, pts, cell.camera)
    n = np.array([0.0, -np.sin(theta), np.cos(theta)])  # the plate's upward normal
    assert np.degrees(np.arccos(np.clip(-out.approach @ n, -1, 1))) < 2.0
    assert np.allclose(out.position, np.array([0.45, 0.0, 0.03]) - 0.007 * n, atol=1e-3)
    # the closing direction lies in the plate, across it
    y_tcp = out.rotation[:, 1]
    assert abs(y_tcp @ n) < 0.03 and abs(y_tcp[0]) < 0.03


def _rolled_bar(theta, width=0.025, thickness=0.012, x0=0.45, half_length=0.075):
    """A bar along x (a wrench handle, ``width`` x ``thickness``) rolled by ``theta`` about x onto its lower
    edge, which rests on the table: its seen top is the broad face (normal (0, -sin, cos)) from its highest
    edge to its left edge and the narrow face beyond; returns the height function and the footprint's
    middle y."""
    c, s = np.cos(theta), np.sin(theta)
    yp, zp = np.array([c, s]), np.array([-s, c])  # the section's axes in the (y, z) plane
    centre = np.array([0.0, 0.5 * width * s + 0.5 * thickness * c])  # lowest corner on the table
    left, top, right = (centre + a * 0.5 * width * yp + b * 0.5 * thickness * zp for a, b in ((-1, 1), (1, 1), (1, -1)))

    def height(x, y):
        z = np.interp(y, [left[0], top[0], right[0]], [left[1], top[1], right[1]])
        return np.where((np.abs(x - x0) <= half_length) & (y >= left[0]) & (y <= right[0]), z, 0.0)
    return height, 0.5 * (left[0] + right[0])


def test_a_strip_along_a_rolled_handle_finds_its_face_where_the_disk_does_not(cell):
    """A handle 25 x 12 mm rolled 45° onto its edge (as wrenches leaning on a neighbour lie in the four-arm
    bins), the network's top-down grasp at its footprint's middle, closing across it: the 8 mm disk reaches
    over the narrow face and fits a plane more than 4° flatter than the broad face (4.8° here, 4-21° on the
    four-arm bins' images of such wrenches); the strip along the handle (15 mm along, 3 mm across) fits the
    broad face within 1°."""
    theta = np.radians(45.0)
    height, y_mid = _rolled_bar(theta)
    pts = _points(cell, height)
    g = Grasp((0.45, y_mid, float(height(np.array(0.45), np.array(y_mid)))), np.pi / 2, 0.02)
    face = np.array([0.0, -np.sin(theta), np.cos(theta)])

    def off_face(out):
        return np.degrees(np.arccos(np.clip(-out.approach @ face, -1, 1)))
    disk = tilt_to_surface(g, pts, cell.camera)
    assert np.degrees(np.arccos(-disk.approach[2])) < 45.0 - 4.0 and off_face(disk) > 4.0
    out = tilt_to_surface(g, pts, cell.camera, window=(0.015, 0.003))
    assert off_face(out) < 1.0
    assert abs(out.rotation[:, 1] @ face) < 0.03  # closing within the face, across the handle
    # a flat bar stays top-down with the strip too; a window that is not two lengths is refused
    flat, _ = _rolled_bar(0.0)
    g0 = Grasp((0.45, 0.0, 0.012), np.pi / 2, 0.02)
    assert tilt_to_surface(g0, _points(cell, flat), cell.camera, window=(0.015, 0.003)) is g0
    from lgp_binpick.loop.config import PerceptionConfig, PipelineConfig

    for bad in ((0.015,), (0.015, 0.0), (np.nan, 0.003)):
        with pytest.raises(InvalidInputError, match="window"):
            tilt_to_surface(g, pts, cell.camera, window=bad)
        with pytest.raises(InvalidInputError, match="tilt_window"):
            PipelineConfig(perception=PerceptionConfig(tilt_grasps=True, tilt_window=bad))


def test_flat_or_steep_surfaces(cell):
    flat = _points(cell, _tilted_plate(0.0))
    g = Grasp((0.45, 0.0, 0.02), 0.0, 0.02)
    assert tilt_to_surface(g, flat, cell.camera) is g  # top-down stays top-down
    steep = _points(cell, _tilted_plate(np.radians(60.0), half_width=0.05))
    out = tilt_to_surface(g, steep, cell.camera)
    a = -out.approach
    assert np.degrees(np.arccos(a[2])) == pytest.approx(45.0, abs=1e-6)  # clipped to max_tilt ...
    assert abs(a[0]) < 0.02 and a[1] < 0  # ... with the plate's azimuth kept


def test_carried_extent_is_the_seen_object_in_the_tcp_frame(cell):
    """A 10 cm bar along y, 34 mm high, grasped across (closing along x) 2 cm off its middle: the capsule
    runs along the bar (the TCP's x axis is world y) from its one end to the other, with the radius of
    the bar's seen top edge about the TCP; a neighbour beyond a gap is not part of it, one touching it at
    the same height is; a grasp pixel on the table gives none."""
    from lgp_binpick.perception.proposals import carried_extent

    bar = (0.433, 0.467, -0.05, 0.05, 0.034)
    g = Grasp((0.45, 0.02, 0.017), 0.0, 0.034)
    sign = float(g.rotation[1, 0])  # TCP x along world +y or -y
    for boxes, y_far in (([bar], 0.05), ([bar, (0.433, 0.467, 0.06, 0.12, 0.034)], 0.05),
                         ([bar, (0.433, 0.467, 0.05, 0.12, 0.034)], 0.12)):
        x_lo, x_hi, r = carried_extent(g, _points(cell, _boxes(boxes)), cell.camera, 0.0)
        ends = sorted((sign * (-0.05 - 0.02), sign * (y_far - 0.02)))
        assert x_lo == pytest.approx(ends[0], abs=0.005) and x_hi == pytest.approx(ends[1], abs=0.005)
        assert r == pytest.approx(np.hypot(0.017, 0.017), abs=0.004)
    assert carried_extent(Grasp((0.30, 0.0, 0.017), 0.0, 0.03), _points(cell, _boxes([bar])), cell.camera, 0.0) is None


def test_seen_width_is_the_object_under_the_closing_line(cell):
    """The width seen along the closing line is the bar's 34 mm (within a pixel, ~3 mm at 1 m), also from a
    grasp point 8 mm off its middle and for a bar lying on a wider, lower plate (a 20 mm step down is an
    outline); None on the table and on a plate wider than the hand opens."""
    from lgp_binpick.perception.proposals import seen_width

    cam, shape = cell.camera, GripperShape()
    bar = (0.433, 0.467, -0.05, 0.05, 0.034)
    for boxes, x in (([bar], 0.45), ([bar], 0.458), ([bar, (0.40, 0.50, -0.08, 0.08, 0.014)], 0.45)):
        w = seen_width(Grasp((x, 0.0, 0.034), 0.0, 0.01), _heights(cell, boxes), cam, 0.0, shape.max_opening)
        assert w == pytest.approx(0.034, abs=0.0045), (boxes, x, w)
    assert seen_width(Grasp((0.30, 0.0, 0.0), 0.0, 0.01), _heights(cell, [bar]), cam, 0.0, shape.max_opening) is None
    plate = _heights(cell, [(0.38, 0.52, -0.05, 0.05, 0.012)])
    assert seen_width(Grasp((0.45, 0.0, 0.012), 0.0, 0.01), plate, cam, 0.0, shape.max_opening) is None


def test_a_seen_width_takes_the_pads_off_the_object_itself(cell):
    """The network's 5 mm on the 34 mm bar opens the pads to 17.5 mm from the middle, onto the bar's own
    edge: the hand does not get down (grip -1, the grasp left at the seen top). Offered the seen width as
    well, grasp_height takes it and goes to the bar's mid-height, as for a free object."""
    from lgp_binpick.perception.proposals import seen_width

    cam, shape = cell.camera, GripperShape()
    heights = _heights(cell, [(0.433, 0.467, -0.05, 0.05, 0.034)])
    g = Grasp((0.45, 0.0, 0.034), 0.0, 0.005)
    narrow, grip_narrow = grasp_height(g, heights, cam, shape, 0.0, 0.0125)
    w = seen_width(g, heights, cam, 0.0, shape.max_opening)
    both, grip = grasp_height(g, heights, cam, shape, 0.0, 0.0125, widths=(g.width, w))
    assert grip_narrow < 0 and narrow.position[2] == pytest.approx(0.034)
    assert both.position[2] == pytest.approx(0.017, abs=0.002) and both.width == pytest.approx(w) and grip > grip_narrow


def test_regions_touch_when_objects_lie_against_or_on_each_other(cell):
    """Two bars side by side touch; 2 cm apart (the table between them) they do not; a thin plate lying over
    one end of a bar touches it, though a 10 mm step separates their regions."""
    from lgp_binpick.perception.proposals import regions_touch, seen_region
    from lgp_binpick.pinhole import project

    a = (0.433, 0.467, -0.05, 0.05, 0.034)
    ga, gb = Grasp((0.442, 0.0, 0.03), 0.0, 0.03), Grasp((0.495, 0.0, 0.03), 0.0, 0.03)
    for boxes, touch in (([a, (0.467, 0.51, -0.05, 0.05, 0.02)], True), ([a, (0.487, 0.52, -0.05, 0.05, 0.02)], False),
                         ([a, (0.45, 0.52, -0.05, 0.05, 0.044)], True)):
        P = _points(cell, _boxes(boxes))
        ra, rb = seen_region(ga, P, cell.camera, 0.0), seen_region(gb, P, cell.camera, 0.0)
        assert ra is not None and rb is not None
        assert regions_touch(ra, rb) is touch, boxes
        r, c, _ = project(cell.camera, np.array([gb.position]))  # b's pixel is not in a's region: two objects
        i, j = int(round(float(r[0]))) - ra[0], int(round(float(c[0]))) - ra[1]
        assert not (0 <= i < ra[2].shape[0] and 0 <= j < ra[2].shape[1] and ra[2][i, j])


def test_regions_gap_measures_the_table_between_two_objects(cell):
    """Two bars whose facing sides stand 0, 2 and 5 cm apart: ``regions_gap`` gives that clearance to within
    a pixel and a half (the camera 1 m over the table); one bar's two grasps share a region, gap 0."""
    from lgp_binpick.perception.proposals import regions_gap, seen_region

    px = 1.0 / cell.camera.fy  # a pixel on the table [m]
    ga = Grasp((0.450, 0.0, 0.03), 0.0, 0.03)
    for gap in (0.0, 0.02, 0.05):
        x0 = 0.467 + gap
        P = _points(cell, _boxes([(0.433, 0.467, -0.05, 0.05, 0.034), (x0, x0 + 0.034, -0.05, 0.05, 0.02)]))
        gb = Grasp((x0 + 0.017, 0.0, 0.02), 0.0, 0.03)
        ra, rb = seen_region(ga, P, cell.camera, 0.0), seen_region(gb, P, cell.camera, 0.0)
        assert abs(regions_gap(ra, rb, P) - gap) <= 1.5 * px, gap
    one = seen_region(Grasp((0.45, 0.03, 0.03), 0.0, 0.03), P, cell.camera, 0.0)
    assert regions_gap(ra, one, P) == 0.0


def test_seen_region_stops_at_the_bin_floor_edge(cell):
    """A bar lying against a wall of its own height merges with the wall in the image; limited to the floor
    inside the wall, the region is the bar alone."""
    from lgp_binpick.perception.proposals import seen_region

    cam = cell.camera
    P = _points(cell, _boxes([(0.433, 0.467, -0.05, 0.05, 0.036), (0.467, 0.477, -0.2, 0.2, 0.04)]))  # bar, wall at x > 0.467
    g = Grasp((0.45, 0.0, 0.03), 0.0, 0.03)
    free = seen_region(g, P, cam, 0.0)
    inner = seen_region(g, P, cam, 0.0, inside=(0.2, 0.467, -0.3, 0.3))
    ys = [P[r:r + m.shape[0], c:c + m.shape[1]][m][:, 1] for r, c, m in (free, inner)]
    assert ys[0].max() - ys[0].min() > 0.25  # along the wall, as far as the reach
    assert ys[1].max() - ys[1].min() == pytest.approx(0.10, abs=0.01)  # the 10 cm bar


def test_surface_change_sees_what_moved_under_a_grasp(cell):
    """Boxes before and after: the same scene changes nothing; a 20 mm bar that slid 2 cm under the grasp
    changes the surface by its height; a bar that moved 10 cm away beyond the 3 cm radius does not count,
    nor does one beyond it to begin with."""
    from lgp_binpick.perception.proposals import surface_change

    bar = (0.44, 0.46, -0.05, 0.05, 0.02)
    before = _heights(cell, [bar])
    g = Grasp((0.45, 0.0, 0.01), 0.0, 0.02)
    assert surface_change(g, before, before, cell.camera) == 0.0
    slid = _heights(cell, [(0.46, 0.48, -0.05, 0.05, 0.02)])
    assert surface_change(g, before, slid, cell.camera) == pytest.approx(0.02, abs=1e-6)
    far = (0.55, 0.57, -0.05, 0.05, 0.02)
    assert surface_change(Grasp((0.45, 0.2, 0.01), 0.0, 0.02), before, _heights(cell, [far]), cell.camera) == 0.0
    # the radius is what is looked at: the same slide seen from 4 cm away is outside a 3 cm radius
    g_off = Grasp((0.41, 0.0, 0.0), 0.0, 0.02)
    assert surface_change(g_off, before, slid, cell.camera, radius=0.025) == 0.0
    assert surface_change(g_off, before, slid, cell.camera, radius=0.045) == pytest.approx(0.02, abs=1e-6)


def test_object_segments_tell_long_objects_from_neighbours(cell):
    """Boxes: a 24 cm bar is one segment end to end; a bar 2 cm beside it is another; a plate lying over the
    long bar's end (a 10 mm step) is a third; two bars of one height side by side merge into one. Grasps on
    the long bar 10 cm apart are one object with the segments and two without them (the 4 cm clusters);
    18 cm apart, only with a merge radius over 18 cm; grasps on the two separate bars stay two either way."""
    from lgp_binpick.perception.proposals import object_segments, segment_of
    from lgp_binpick.task.actions import select_grasps

    long_bar, beside = (0.43, 0.45, -0.12, 0.12, 0.02), (0.47, 0.49, -0.05, 0.05, 0.02)
    plate = (0.42, 0.46, 0.10, 0.16, 0.03)
    P = _points(cell, _boxes([long_bar, beside, plate]))
    labels = object_segments(P, 0.0)
    cam = cell.camera
    ends = [Grasp((0.44, y, 0.01), 0.0, 0.02, quality=0.9) for y in (-0.05, 0.05)]
    other, on_plate = Grasp((0.48, 0.0, 0.01), 0.0, 0.02, quality=0.8), Grasp((0.44, 0.14, 0.02), 0.0, 0.02, quality=0.7)
    seg = [segment_of(g, labels, cam) for g in (*ends, other, on_plate)]
    assert None not in seg
    assert seg[0] == seg[1] and len({seg[0], seg[2], seg[3]}) == 3
    assert segment_of(Grasp((0.46, -0.2, 0.0), 0.0, 0.02), labels, cam) is None  # on the table
    gs = [*ends, other]
    plain = dict((id(g), k) for g, k in select_grasps(gs))
    seen = dict((id(g), k) for g, k in select_grasps(gs, object_of=lambda g: segment_of(g, labels, cam)))
    assert plain[id(ends[0])] != plain[id(ends[1])]  # 10 cm apart: two clusters
    assert seen[id(ends[0])] == seen[id(ends[1])] != seen[id(other)]
    far = [Grasp((0.44, y, 0.01), 0.0, 0.02, quality=0.9) for y in (-0.09, 0.09)]
    for radius, one in ((0.12, False), (0.2, True)):
        keys = [k for _, k in select_grasps(far, object_of=lambda g: segment_of(g, labels, cam), merge_radius=radius)]
        assert (keys[0] == keys[1]) is one
    # touching, of one height: one segment
    P2 = _points(cell, _boxes([(0.43, 0.45, -0.05, 0.05, 0.02), (0.45, 0.47, -0.05, 0.05, 0.02)]))
    l2 = object_segments(P2, 0.0)
    assert segment_of(Grasp((0.44, 0.0, 0.01), 0.0, 0.02), l2, cam) == segment_of(Grasp((0.46, 0.0, 0.01), 0.0, 0.02), l2, cam)


def test_object_segments_against_the_simulator(tmp_path):
    """In MuJoCo four-arm bins 0-7, detection pairs on one object (by the ray-cast geometry under each
    grasp: the simulator's truth) get one key with the depth segments far more often than with the 4 cm
    clusters alone, and pairs on two objects mostly stay two."""
    pytest.importorskip("mujoco")
    import itertools

    from lgp_binpick.loop.config import ExecutionConfig, PerceptionConfig, PipelineConfig
    from lgp_binpick.loop.pipeline import Pipeline
    from lgp_binpick.problem_catalog import load_problem
    from lgp_binpick.sim.camera import RayCamera
    from lgp_binpick.task.actions import select_grasps

    count = {m: [0, 0, 0, 0] for m in ("cluster", "segment")}  # same object: keyed same, apart; two: same, apart
    for b in range(8):
        p = Pipeline(load_problem("four_arm", seed=b), PipelineConfig(perception=PerceptionConfig(grasps="detector", segment_objects=True, tilt_grasps=True), execution=ExecutionConfig(executor="mujoco")), seed=b)
        gs = p.propose()
        scene = p.world.executor.scene
        geom = RayCamera(scene).cast().geom

        def truth(g, p=p, geom=geom, scene=scene):  # this bin's
            r, c, _ = project(p._image.camera, np.asarray(g.position, float)[None])
            k = int(geom[int(round(float(r[0]))), int(round(float(c[0])))])
            what, who = scene.geom_owner(k) if k >= 0 else (None, None)
            return who if what == "object" else None

        for m, of in (("cluster", None), ("segment", p._segment_of)):
            for (ga, ka), (gb, kb) in itertools.combinations(select_grasps(gs, object_of=of), 2):
                ta, tb = truth(ga), truth(gb)
                if ta is not None and tb is not None:
                    count[m][(0 if ta == tb else 2) + (0 if ka == kb else 1)] += 1
    same_c, same_s = count["cluster"][:2], count["segment"][:2]
    assert sum(same_s) == sum(same_c) >= 10
    assert same_s[0] / sum(same_s) >= 0.7 > 0.4 >= same_c[0] / sum(same_c), count
    two_s = count["segment"][2:]
    assert two_s[1] / sum(two_s) >= 0.95, count


def _rotated_bar(cx, cy, length, width, height, phi):
    """The surface of a bar of ``length`` x ``width`` x ``height`` [m] lying at (cx, cy), its long axis at
    ``phi`` [rad] from the world x axis."""
    def inside(x, y):
        u = (x - cx) * np.cos(phi) + (y - cy) * np.sin(phi)
        v = -(x - cx) * np.sin(phi) + (y - cy) * np.cos(phi)
        return (np.abs(u) <= length / 2) & (np.abs(v) <= width / 2), u, v
    return inside


def test_segment_grasps_close_across_a_bar_and_skip_what_the_hand_cannot_span(cell):
    """Principal-axis grasps on boxes: a 20 cm bar, 24 mm wide and 34 mm high, lying at 30 degrees is taken
    across its long axis (closing at 120 degrees), on its centre line at the centroid and every 3 cm to
    both ends, as wide as the bar, at mid-height (the hand model's); a 12 x 10 cm plate beside it, wider
    across than the open hand, gets none."""
    from lgp_binpick.perception.postprocess import GripperShape
    from lgp_binpick.perception.proposals import object_segments, segment_grasps

    phi, c = np.radians(30.0), (0.45, 0.06)
    bar = _rotated_bar(*c, 0.20, 0.024, 0.034, phi)

    def height(x, y):
        on_bar, _, _ = bar(x, y)
        z = np.where(on_bar, 0.034, 0.0)
        on_plate = (x >= 0.39) & (x <= 0.51) & (y >= -0.17) & (y <= -0.07)
        return np.where(on_plate, 0.015, z)

    P = _points(cell, height)
    labels = object_segments(P, 0.0)
    assert labels.max() == 2
    shape = GripperShape()
    gs = segment_grasps(P, labels, cell.camera, shape, 0.0, 0.0125)
    assert len(gs) == 7
    along = []
    for g in gs:
        on, u, v = bar(np.array(g.position[0]), np.array(g.position[1]))
        assert on and abs(float(v)) < 0.003  # on the bar's centre line
        along.append(float(u))
        closing = np.array([np.cos(g.yaw), np.sin(g.yaw)])
        assert abs(closing @ np.array([np.cos(phi), np.sin(phi)])) < np.sin(np.radians(2.0))  # across the bar
        assert g.width == pytest.approx(0.024, abs=0.006)
        assert g.position[2] == pytest.approx(0.017, abs=0.002)
        assert g.quality == pytest.approx(0.1) and g.approach.tolist() == [0.0, 0.0, -1.0]
    assert sorted(along) == pytest.approx([-0.09, -0.06, -0.03, 0.0, 0.03, 0.06, 0.09], abs=0.004)


def test_segment_grasps_along_a_bar_by_a_wall_reach_where_its_middle_does_not(cell):
    """A 20 cm bar (24 mm wide, 34 mm high) lying at 10 degrees to the bin's -x wall, its near end 1 cm
    from it: an arm's fingers hit the wall (Coal, at the IK solution) at every grasp within 3 cm of the
    bar's middle, but some grasp toward its far end is reached by an arm without collision."""
    from lgp_binpick.motion.checkers import planning_checker
    from lgp_binpick.perception.postprocess import GripperShape
    from lgp_binpick.perception.proposals import object_segments, segment_grasps
    from lgp_binpick.task import reach
    from lgp_binpick.workcell import Workcell

    x_wall = cell.bin.center[0] - cell.bin.inner_size[0] / 2
    a = np.radians(10.0)
    phi = np.pi / 2 - a  # the long axis 10 degrees off the wall's direction (world y)
    half, w = 0.10, 0.024
    # the near end's corner 1 cm from the wall: the centre lies half * sin(a) + w/2 * cos(a) further
    cx = x_wall + 0.01 + half * np.sin(a) + w / 2 * np.cos(a)
    bar = _rotated_bar(cx, 0.0, 2 * half, w, 0.034, phi)
    P = _points(cell, lambda x, y: np.where(bar(x, y)[0], 0.034, 0.0))
    gs = segment_grasps(P, object_segments(P, 0.0), cell.camera, GripperShape(), 0.0, 0.0125)
    assert len(gs) == 7
    workcell = Workcell.load(cell)
    checker = planning_checker(workcell)
    middle, ends = [], []
    for g in gs:
        u = float(bar(np.array(g.position[0]), np.array(g.position[1]))[1])
        rs = [reach(workcell, checker, k, g) for k in range(workcell.n_arms)]
        (middle if abs(u) <= 0.031 else ends).append(rs)
    assert len(middle) == 3
    assert all(not r.success and r.reason.startswith("collision") for rs in middle for r in rs)
    assert any(r.success for rs in ends for r in rs)


def test_floor_between_tells_two_ends_of_one_bar_from_two_bars(cell):
    """On boxes: two grasps on the two ends of one 20 cm bar see no floor between them; on two bars 1 cm
    apart they do; on two bars that touch, or along a bar and one lying across it, they do not (across the
    floor beside them, they do). A grasp point outside the image counts as floor between. A bad
    ``max_object_length`` is named."""
    from lgp_binpick.errors import InvalidInputError
    from lgp_binpick.perception.proposals import floor_between

    def grasp(x, y, z=0.017):
        return Grasp((x, y, z), 0.0, 0.024)

    a, b = grasp(0.45, -0.08), grasp(0.45, 0.08)
    one = _points(cell, lambda x, y: np.where((np.abs(x - 0.45) <= 0.012) & (np.abs(y) <= 0.10), 0.034, 0.0))
    assert not floor_between(a, b, one, cell.camera, 0.0)

    def bars(gap):  # two 10 cm bars end to end, ``gap`` [m] between them
        return _points(cell, lambda x, y: np.where((np.abs(x - 0.45) <= 0.012) & (np.abs(y) <= 0.10)
                                                   & (np.abs(y) >= gap / 2), 0.034, 0.0))

    assert floor_between(a, b, bars(0.01), cell.camera, 0.0)
    assert not floor_between(a, b, bars(0.0), cell.camera, 0.0)
    crossed = _points(cell, lambda x, y: np.where((np.abs(x - 0.45) <= 0.012) & (np.abs(y) <= 0.10), 0.034,
                                                  np.where((np.abs(y) <= 0.012) & (np.abs(x - 0.45) <= 0.10), 0.012, 0.0)))
    assert not floor_between(grasp(0.45, 0.0), grasp(0.52, 0.0, 0.006), crossed, cell.camera, 0.0)  # along the lower bar
    assert floor_between(grasp(0.45, 0.05), grasp(0.52, 0.0, 0.006), crossed, cell.camera, 0.0)  # across the floor
    assert floor_between(a, grasp(5.0, 0.0), one, cell.camera, 0.0)
    with pytest.raises(InvalidInputError, match=r"\(H, W, 3\)"):
        floor_between(a, b, one[..., 2], cell.camera, 0.0)
    from lgp_binpick.loop.config import PipelineConfig, TaskConfig

    for bad in (0.0, float("nan")):
        with pytest.raises(InvalidInputError, match="max_object_length"):
            PipelineConfig(task=TaskConfig(floor_between=True, max_object_length=bad))


def test_segment_grasps_name_mismatched_inputs(cell):
    from lgp_binpick.errors import InvalidInputError
    from lgp_binpick.perception.postprocess import GripperShape
    from lgp_binpick.perception.proposals import segment_grasps

    P = _points(cell, _boxes([(0.43, 0.45, -0.05, 0.05, 0.02)]))
    with pytest.raises(InvalidInputError, match=r"labels \(H, W\).*labels \(10, 10\)"):
        segment_grasps(P, np.zeros((10, 10), int), cell.camera, GripperShape(), 0.0, 0.0125)
    with pytest.raises(InvalidInputError, match=r"points \(240, 320\)"):
        segment_grasps(P[..., 2], np.zeros(P.shape[:2], int), cell.camera, GripperShape(), 0.0, 0.0125)
    assert segment_grasps(P, np.zeros(P.shape[:2], int), cell.camera, GripperShape(), 0.0, 0.0125) == []  # no regions
    with pytest.raises(InvalidInputError, match="spacing"):
        segment_grasps(P, np.zeros(P.shape[:2], int), cell.camera, GripperShape(), 0.0, 0.0125, spacing=0.0)


def test_a_narrower_opening_takes_the_pads_off_a_low_neighbour_onto_the_floor(cell):
    """The 20 mm bar (34 mm high) with a 20 mm high neighbour from x = 0.4877: opened to width + 3 cm the
    +x pad (25-40 mm from the middle) comes down on the neighbour, so the hand aims at the middle of the slab
    above it, (34 + 20) / 2 = 27 mm, and stops with the pad on it: grip 34 - 20 = 14 mm. Opened to width +
    2 cm (pad 20-35 mm out, clear of the neighbour by 2.5 mm) the pads reach the floor: the bar's
    mid-height, 17 mm, grip 34 - (17 - 9.5) = 26.5 mm; width + 1 cm gives the same grip, so the wider of
    the two is kept. With no neighbour no narrower opening is taken (no more grip)."""
    from lgp_binpick.perception.proposals import pads_on_floor
    from lgp_binpick.task.actions import GRASP_OPEN_MARGIN, grasp_opening
    from lgp_binpick.workcell import Workcell

    cam, shape = cell.camera, GripperShape()
    assert shape.open_margin == GRASP_OPEN_MARGIN  # the hand model opens as the pick rounds do
    heights = _heights(cell, [(0.44, 0.46, -0.05, 0.05, 0.034), (0.4877, 0.52, -0.05, 0.05, 0.020)])
    g = Grasp((0.45, 0.0, 0.034), 0.0, 0.02)
    wide, grip_wide = grasp_height(g, heights, cam, shape, 0.0, 0.0125)
    assert wide.opening is None and wide.position[2] == pytest.approx(0.027) and grip_wide == pytest.approx(0.014)
    assert not pads_on_floor(wide, heights, cam, shape, 0.0)
    narrow, grip = grasp_height(g, heights, cam, shape, 0.0, 0.0125, margins=(0.01, 0.02, 0.05))  # 5 cm: not narrower
    assert narrow.opening == pytest.approx(0.04) and narrow.width == pytest.approx(0.02)
    assert narrow.position[2] == pytest.approx(0.017) and grip == pytest.approx(0.0265)
    assert pads_on_floor(narrow, heights, cam, shape, 0.0)
    alone = _heights(cell, [(0.44, 0.46, -0.05, 0.05, 0.034)])
    same, grip_alone = grasp_height(g, alone, cam, shape, 0.0, 0.0125, margins=(0.02, 0.01))
    assert same.opening is None and same.position[2] == pytest.approx(0.017) and grip_alone == pytest.approx(0.0265)
    # the pick rounds open to a grasp's own opening (at most the hand's), else to width + 3 cm
    wc = Workcell(cell)
    assert grasp_opening(wc, narrow) == pytest.approx(0.04) and grasp_opening(wc, g) == pytest.approx(0.05)
    assert grasp_opening(wc, Grasp((0.45, 0.0, 0.02), 0.0, 0.02, opening=0.5)) == pytest.approx(cell.gripper.max_opening)
    with pytest.raises(InvalidInputError, match="opening must be finite and at least its width"):
        Grasp((0.45, 0.0, 0.02), 0.0, 0.02, opening=0.01)


def test_segment_centroids_find_a_wrenchs_centre_of_mass_towards_its_head(cell):
    """A wrench of two boxes (a 15 x 2.5 x 1.2 cm handle, a 5.3 x 5.8 x 1.4 cm head) and a bar apart from it:
    each region's seen-volume centroid is its analytic centre of volume (within 2 mm, the image's
    sampling), the wrench's 2.3 cm from the middle of its outline towards the head. The lever about a grasp
    across the handle is the distance along it to that centroid; a grasp closing along the handle has
    none. Mismatched inputs are refused."""
    from lgp_binpick.perception.proposals import lever_arm, object_segments, segment_centroids, segment_of

    handle, head = (0.36, 0.51, -0.0125, 0.0125, 0.012), (0.51, 0.563, -0.029, 0.029, 0.014)
    bar = (0.40, 0.46, 0.08, 0.10, 0.03)
    P = _points(cell, _boxes([handle, head, bar]))
    labels = object_segments(P, 0.0)
    cen = segment_centroids(P, labels, cell.camera, 0.0)
    assert cen.shape == (labels.max() + 1, 2) and np.isnan(cen[0]).all()

    def centre(*boxes):
        v = np.array([(b[1] - b[0]) * (b[3] - b[2]) * b[4] for b in boxes])
        c = np.array([[(b[0] + b[1]) / 2, (b[2] + b[3]) / 2] for b in boxes])
        return v @ c / v.sum()

    across = Grasp((0.40, 0.0, 0.006), np.pi / 2, 0.025)  # closing along y, across the handle
    along = Grasp((0.40, 0.0, 0.006), 0.0, 0.025)
    wrench, other = segment_of(across, labels, cell.camera), segment_of(Grasp((0.43, 0.09, 0.015), 0.0, 0.02), labels, cell.camera)
    assert wrench != other and None not in (wrench, other)
    truth = centre(handle, head)
    assert np.allclose(cen[wrench], truth, atol=0.002)
    assert truth[0] - (0.36 + 0.563) / 2 > 0.02  # 2.3 cm towards the head
    assert np.allclose(cen[other], centre(bar), atol=0.002)
    assert lever_arm(across, cen[wrench]) == pytest.approx(truth[0] - 0.40, abs=0.002)
    assert lever_arm(along, cen[wrench]) == pytest.approx(0.0, abs=0.002)
    assert np.isnan(lever_arm(across, cen[0]))
    with pytest.raises(InvalidInputError, match="segment_centroids"):
        segment_centroids(P, labels[:-1], cell.camera, 0.0)
