"""The bound of a carried object from the depth image (``perception.proposals.carried_points`` and
``collision.fit_capsule``, ``TogetherConfig.carried_bounds``), on exact ray-cast images of boxes whose geometry is
known: the bound holds every corner of an L-shaped object (a clamp's L reaching 9 cm from the grasp's closing
line, where ``carried_extent``'s capsule, its radius capped at 4 cm, does not), down to the floor; and two
objects' bounds are never farther apart than the objects (Coal's box-box distance), so a neighbour lying
against the object gives bounds that overlap (the action refused), while one far off gives bounds apart."""

from __future__ import annotations

import coal
import numpy as np
import pytest
from test_grasp_closing import _box, raycast_boxes

from lgp_binpick.collision import fit_capsule, point_segment_distance
from lgp_binpick.motion.checkers import bound_distance
from lgp_binpick.perception.proposals import carried_extent, carried_points
from lgp_binpick.pinhole import backproject
from lgp_binpick.types import Grasp


def _points(camera, boxes) -> np.ndarray:
    rows, cols = np.indices((camera.height, camera.width))
    return backproject(camera, rows, cols, raycast_boxes(camera, boxes))


def _corners(lo, hi) -> np.ndarray:
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def _ell(cx, cy):
    """An L of two 3 cm high boxes: a 12 x 2.4 cm bar along x (grasped across, at its middle) and a
    2.4 x 9 cm arm along y from its +x end."""
    return [_box(cx, cy, 0.12, 0.024, 0.0, 0.03), _box(cx + 0.048, cy + 0.057, 0.024, 0.09, 0.0, 0.03)]


def test_the_bound_holds_every_corner_of_an_l_shaped_object(tri):
    cam = tri.spec.camera
    cx, cy = tri.spec.bin.center
    boxes = _ell(cx, cy)
    P = _points(cam, boxes)
    g = Grasp(np.array([cx, cy, 0.015]), np.pi / 2, 0.024)  # closing along y, across the bar
    V = carried_points(g, P, cam, 0.0)
    assert V is not None and len(V) >= 8
    fit = fit_capsule(V)
    corners = np.concatenate([_corners(lo, hi) for lo, hi in boxes])
    tcp = (corners - g.position) @ g.rotation  # in the TCP frame, as the bound
    pixel = 0.004  # the image's outline to a pixel (about 3 mm at the bin)
    assert np.all(point_segment_distance(tcp, fit.a, fit.b) <= fit.radius + pixel)
    # the image capsule along the TCP's x with its 4 cm radius misses the L's far end
    x_lo, x_hi, r = carried_extent(g, P, cam, 0.0)
    assert r == pytest.approx(0.04)
    far = point_segment_distance(tcp, np.array([x_lo, 0.0, 0.0]), np.array([x_hi, 0.0, 0.0]))
    assert far.max() > r + 0.03
    # a grasp pixel on the floor gives none
    assert carried_points(Grasp(np.array([cx - 0.12, cy - 0.1, 0.015]), 0.0, 0.02), P, cam, 0.0) is None


@pytest.mark.parametrize("gap, apart", [(0.0, False), (0.003, False), (0.15, True)])
def test_two_bounds_are_never_farther_apart_than_the_objects(tri, gap, apart):
    """The L and a 4 x 4 x 2 cm box ``gap`` beyond the bar's -x end: the bounds' distance is at most the
    boxes' (Coal), negative where the box lies against the L, at least a 5 mm margin where it lies 15 cm off."""
    cam = tri.spec.camera
    cx, cy = tri.spec.bin.center
    ell = _ell(cx, cy)
    other = _box(cx - 0.06 - gap - 0.02, cy, 0.04, 0.04, 0.0, 0.02)
    P = _points(cam, ell + [other])
    ga = Grasp(np.array([cx, cy, 0.015]), np.pi / 2, 0.024)
    gb = Grasp(np.array([cx - 0.06 - gap - 0.02, cy, 0.01]), 0.0, 0.04)
    fa, fb = (fit_capsule(carried_points(g, P, cam, 0.0)) for g in (ga, gb))
    d_bounds = bound_distance(fa, ga.T_world_tcp(), fb, gb.T_world_tcp())

    def box(lo, hi):
        return coal.Box(*(np.asarray(hi) - lo)), coal.Transform3s(np.eye(3), 0.5 * (np.asarray(lo) + hi))

    req = coal.DistanceRequest()
    d_true = min(coal.distance(*box(*b), *box(*other), req, coal.DistanceResult()) for b in ell)
    assert d_true == pytest.approx(gap, abs=1e-9)
    assert d_bounds <= d_true + 0.004  # to a pixel of the outline
    assert (d_bounds >= 0.005) is apart


def test_the_bound_crosses_the_step_from_a_handle_to_its_shaft(tri):
    """A screwdriver of boxes: a 10 x 3 cm handle 3 cm high and an 8 x 0.8 cm shaft 8 mm high from its end
    (a 22 mm step down, which ``seen_region``'s 6 mm does not cross): grasped at the handle, the bound holds
    the shaft's tip; with ``step=0.006`` it ends at the handle."""
    cam = tri.spec.camera
    cx, cy = tri.spec.bin.center
    handle, shaft = _box(cx, cy, 0.10, 0.03, 0.0, 0.03), _box(cx + 0.09, cy, 0.08, 0.008, 0.0, 0.008)
    P = _points(cam, [handle, shaft])
    g = Grasp(np.array([cx, cy, 0.015]), np.pi / 2, 0.03)
    tip = (_corners(*shaft)[4:] - g.position) @ g.rotation  # the four corners at the shaft's far end (x = hi)
    for step, holds in ((np.inf, True), (0.006, False)):
        fit = fit_capsule(carried_points(g, P, cam, 0.0, step=step))
        inside = point_segment_distance(tip, fit.a, fit.b) <= fit.radius + 0.004
        assert inside.all() if holds else not inside.any(), step
