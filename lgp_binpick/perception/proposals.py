"""GR-ConvNet grasp proposals for the pipeline (the shipped checkpoint on the cell's overhead camera).

The network gives a grasp centre, angle and width per peak; how deep the TCP goes is decided here with
the hand model of :class:`~lgp_binpick.perception.postprocess.GripperShape` on the depth image
(:func:`grasp_height`), since the network's width is often narrower than the object and the pad
positions it implies then land on the object itself.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.pinhole import CameraSpec, project
from lgp_binpick.types import Grasp

if TYPE_CHECKING:
    from lgp_binpick.problem import Problem


def _seen_heights(heights: np.ndarray, camera: CameraSpec, xy: np.ndarray, z: float) -> tuple[np.ndarray, np.ndarray]:
    """Seen surface [m] under each of the world points ``xy`` (N, 2) (projected at height ``z``), and the mask
    of the points inside the image (the heights of the others are NaN)."""
    r, c, _ = project(camera, np.concatenate([xy, np.full((len(xy), 1), z)], axis=1))
    r, c = np.round(r).astype(int), np.round(c).astype(int)
    inside = (r >= 0) & (r < heights.shape[0]) & (c >= 0) & (c < heights.shape[1])
    h = np.full(len(xy), np.nan)
    h[inside] = heights[r[inside], c[inside]]
    return h, inside


def _footprint_max(heights: np.ndarray, camera: CameraSpec, xy: np.ndarray, z: float) -> float | None:
    """Highest seen surface [m] under the world points ``xy`` (N, 2) (projected at height ``z``)."""
    h, inside = _seen_heights(heights, camera, xy, z)
    if not inside.any():
        return None
    return float(h[inside].max())


def surface_change(grasp: Grasp, heights0: np.ndarray, heights1: np.ndarray, camera: CameraSpec,
                   radius: float = 0.03, spacing: float = 0.003) -> float:
    """Largest change [m] of the seen surface within ``radius`` [m] (in xy) of ``grasp``'s point between two
    height images of one camera (``heights0`` before, ``heights1`` after, (H, W) [m]), sampled on a grid of
    ``spacing`` [m]; 0 where no sample falls inside the image. What a second look at the bin compares: a
    grasp planned on the first image still fits where the surface under it did not change."""
    r = np.arange(-radius, radius + 1e-9, spacing)
    dx, dy = np.meshgrid(r, r)
    keep = dx ** 2 + dy ** 2 <= radius ** 2 + 1e-12
    xy = np.stack([dx[keep], dy[keep]], axis=1) + np.asarray(grasp.position[:2], float)
    h0, inside = _seen_heights(heights0, camera, xy, float(grasp.position[2]))
    h1, _ = _seen_heights(heights1, camera, xy, float(grasp.position[2]))
    d = np.abs(h1[inside] - h0[inside])
    d = d[np.isfinite(d)]
    return float(d.max()) if d.size else 0.0


def seen_width(grasp: Grasp, heights: np.ndarray, camera: CameraSpec, floor_z: float, max_width: float,
               step: float = 0.0015, drop: float = 0.006, above: float = 0.003, pixel: float = 0.003) -> float | None:
    """Width [m] of the object seen under ``grasp`` along its closing line, from the depth image.

    From the grasp point outwards, both ways, the line is followed in ``step`` [m] samples while the seen
    surface stays more than ``above`` [m] over ``floor_z`` and does not drop by more than ``drop`` [m]
    from one sample to the next (an object's outline is a jump in depth); the width is the distance between
    the two last samples plus ``pixel`` [m] (the last pixel's own extent). None where the grasp point is not
    on an object or the run is wider than ``max_width`` [m] (the hand could not enclose it)."""
    c = np.array([math.cos(grasp.yaw), math.sin(grasp.yaw)])
    p = np.asarray(grasp.position, float)
    ts = np.arange(0.0, 0.5 * max_width + 1e-9, step)
    ends = []
    for sgn in (1.0, -1.0):
        h, _ = _seen_heights(heights, camera, p[:2] + sgn * ts[:, None] * c, float(p[2]))
        if not (np.isfinite(h[0]) and h[0] > floor_z + above):
            return None
        last = None
        for i in range(1, len(ts)):
            if not np.isfinite(h[i]) or h[i] <= floor_z + above or h[i] < h[i - 1] - drop:
                last = ts[i - 1]
                break
        if last is None:
            return None  # still on the object at half the largest width
        ends.append(last)
    return float(ends[0] + ends[1] + pixel)


def _pad_footprints(grasp: Grasp, width: float, shape, opening: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The two finger pads' footprints (16, 2) [m] in the table plane where they come down on ``grasp``,
    ``shape.opening(width, opening)`` apart as the pick rounds open them (``width + shape.open_margin``
    where ``opening`` is None): a 4 x 4 grid over each pad, ``shape.pad_depth`` outwards from its inner
    face, ``shape.pad_half_width`` either side of the closing line."""
    c = np.array([math.cos(grasp.yaw), math.sin(grasp.yaw)])
    a = np.array([-c[1], c[0]])
    p = np.asarray(grasp.position, float)[:2]
    half = 0.5 * shape.opening(width, opening)
    cc, aa = np.meshgrid(np.linspace(half, half + shape.pad_depth, 4),
                         np.linspace(-shape.pad_half_width, shape.pad_half_width, 4))
    cc, aa = cc.reshape(-1, 1), aa.reshape(-1, 1)
    return p + cc * c + aa * a, p - cc * c + aa * a


def _pads_top(grasp: Grasp, width: float, shape, opening: float | None, heights: np.ndarray, camera: CameraSpec,
              z: float) -> float | None:
    """The highest surface [m] the depth image sees under either finger pad's footprint
    (:func:`_pad_footprints`), projected at height ``z``; None where neither footprint is in the image."""
    tops = [t for xy in _pad_footprints(grasp, width, shape, opening)
            if (t := _footprint_max(heights, camera, xy, z)) is not None]
    return max(tops) if tops else None


def grasp_height(grasp: Grasp, heights: np.ndarray, camera: CameraSpec, shape, floor_z: float, z_min: float,
                 widths: tuple[float, ...] | None = None, margins: tuple[float, ...] = ()) -> tuple[Grasp, float]:
    """Grasp height and opening from the hand model on the depth image.

    For each candidate width (by default only the grasp's own), the support ``z_s`` is the highest surface
    under the two finger pads where they come down (open to ``width + shape.open_margin``, as the pick
    rounds open them), at most the surface ``z_top`` seen at the grasp point; the TCP aims at the middle of
    the seen slab, ``(z_top + z_s) / 2`` (where a lying cylinder is widest), not below ``z_min`` [m]. The
    hand must reach that height (:func:`~lgp_binpick.perception.postprocess.gripper_collision` free); of the
    widths where it does, the one leaving the pads the most of the object's side (``grip``) wins. Where it
    does not, the grasp is returned unchanged with grip -1 (such grasps go last). Trying wider openings
    (``widths``) picked more objects but failed more grasps (8 centred bins: 64 picks in 65 rounds against
    62 in 53), so it is off by default.

    ``margins`` [m], each less than ``shape.open_margin``, are narrower openings tried after it for every
    width (``width + margin``, set as the grasp's :attr:`~lgp_binpick.types.Grasp.opening`): one wins only
    with more grip than every wider one, as where the wide-open pads would come down on a neighbour or the
    fingers on a bin wall and the narrower ones come down on the floor between.

    Returns:
        (the grasp with that height, width and opening, its grip [m]).
    """
    from lgp_binpick.perception.postprocess import gripper_collision

    p = np.asarray(grasp.position, float)
    z_top = _footprint_max(heights, camera, p[None, :2], float(p[2]))
    if z_top is None:
        return grasp, 0.0
    w_max = shape.max_width
    if widths is None:
        widths = (min(float(grasp.width), w_max),)
    best = None
    for w in widths:
        for m in (None, *sorted((float(m) for m in margins if m < shape.open_margin), reverse=True)):
            opening = None if m is None else w + m
            top = _pads_top(grasp, w, shape, opening, heights, camera, z_top)
            support = min(floor_z if top is None else max(floor_z, top), z_top)
            z = max(0.5 * (z_top + support), z_min)
            g = replace(grasp, position=np.array([p[0], p[1], z]), width=float(w), opening=opening)
            chk = gripper_collision(g, heights, camera, shape, floor_z)
            if chk.free and (best is None or chk.grip > best[1] + 1e-4):
                best = (g, chk.grip)
    return best if best is not None else (grasp, -1.0)


def pads_on_floor(grasp: Grasp, heights: np.ndarray, camera: CameraSpec, shape, floor_z: float,
                  tolerance: float = 0.005) -> bool:
    """Whether the depth image sees only floor where ``grasp``'s finger pads come down: nothing more than
    ``tolerance`` [m] over ``floor_z`` under either pad's footprint, the fingers open to the grasp's width
    plus ``shape.open_margin`` as the pick rounds open them (the footprints :func:`grasp_height` reads its
    support from). A pad over something else, a neighbour or the object's own flank, lands on it: in the
    simulator such grasps, whose open fingers touched another object on the way down, succeeded in 55 % of
    the quality policy's attempts against 96 % for those that touched nothing (README). Footprints outside
    the image count as floor. A grasp's own :attr:`~lgp_binpick.types.Grasp.opening` sets the pads' distance
    where it has one."""
    top = _pads_top(grasp, float(grasp.width), shape, grasp.opening, heights, camera, float(grasp.position[2]))
    return top is None or top <= floor_z + tolerance


def check_window(window: tuple[float, float] | None, what: str = "window") -> None:
    """Raise :class:`InvalidInputError` naming ``what`` unless ``window`` is None or (along, across) > 0 [m]
    (:func:`tilt_to_surface`'s strip)."""
    if window is not None and not (len(window) == 2 and all(np.isfinite(v) and v > 0 for v in window)):
        raise InvalidInputError(f"{what} must be (along, across) > 0 [m] or None, got {window}")


def tilt_to_surface(grasp: Grasp, points: np.ndarray, camera: CameraSpec, radius: float = 0.008,
                    min_tilt: float = math.radians(20.0), max_tilt: float = math.radians(45.0),
                    max_rms: float = 0.0015, depth: float = 0.007,
                    window: tuple[float, float] | None = None) -> Grasp:
    """The grasp with its approach along the inward normal of the surface seen around it, where that surface
    is a tilted plane (a flat object leaning on another).

    A plane is fitted (least squares, SVD) to the seen points (``points``: (H, W, 3) world points of the
    depth image) within ``radius`` [m] of the grasp point in the table plane and at most 2 cm below the
    highest of them. Where it fits (RMS residual at most ``max_rms`` [m]) and is tilted by at least
    ``min_tilt`` [rad], the approach becomes its inward normal, tilted at most ``max_tilt``; the closing
    direction is then the grasp's, projected into the plane (:func:`~lgp_binpick.transforms.grasp_rotation`),
    i.e. across the object within its own plane rather than across its slanted edges, and the TCP goes
    ``depth`` [m] in from the seen surface point along the approach (half a flat object's thickness). The
    grasp is returned unchanged otherwise (flat, curved or cluttered surroundings).

    ``window`` = (along, across) [m] fits the plane to a strip instead of the disk: the points within
    ``along`` of the grasp point along the horizontal axis across the closing direction (along a long
    object) and within ``across`` along the closing direction. On a narrow handle rolled onto its edge the
    disk reaches over the handle's side and its lower neighbours: on the four-arm bins' images of wrenches
    rolled 35-52° its plane lay 4-21° off the handle's face, or failed the RMS test (``max_rms``), where a
    strip of 15 x 3 mm along the handle fitted it within 0-6° (README, four-arm section).

    Raises:
        InvalidInputError: a ``window`` that is not two lengths > 0.
    """
    check_window(window)
    p = np.asarray(grasp.position, float)
    r, c, _ = project(camera, p[None])
    r0, c0 = int(round(float(r[0]))), int(round(float(c[0])))
    h, w = points.shape[:2]
    if not (0 <= r0 < h and 0 <= c0 < w):
        return grasp
    span = 12  # pixels: the disk's (8 mm) in the cells' images, with room to spare
    if window is not None:  # the strip's corners, in pixels from the grasp point
        ext = math.hypot(*window)
        rr, cc, _ = project(camera, np.array([p + (ext, 0.0, 0.0), p + (0.0, ext, 0.0)]))
        span = max(span, int(math.ceil(float(np.max(np.hypot(rr - r[0], cc - c[0]))))) + 1)
    patch = points[max(0, r0 - span):r0 + span + 1, max(0, c0 - span):c0 + span + 1].reshape(-1, 3)
    off = patch[:, :2] - p[:2]
    if window is None:
        near = np.linalg.norm(off, axis=1) <= radius
    else:
        closing = np.array([math.cos(grasp.yaw), math.sin(grasp.yaw)])
        near = (np.abs(off @ across_closing(grasp)) <= window[0]) & (np.abs(off @ closing) <= window[1])
    P = patch[near & np.isfinite(patch).all(axis=1)]
    if len(P) < 8:
        return grasp
    P = P[P[:, 2] >= P[:, 2].max() - 0.02]
    if len(P) < 8:
        return grasp
    mu = P.mean(axis=0)
    _, sv, vt = np.linalg.svd(P - mu, full_matrices=False)
    n = vt[-1] if vt[-1][2] > 0 else -vt[-1]
    rms = float(sv[-1] / math.sqrt(len(P)))
    tilt = math.acos(min(1.0, float(n[2])))
    if rms > max_rms or tilt < min_tilt:
        return grasp
    if tilt > max_tilt:  # keep the azimuth, clip the tilt
        hor = n[:2] / np.linalg.norm(n[:2])
        n = np.array([hor[0] * math.sin(max_tilt), hor[1] * math.sin(max_tilt), math.cos(max_tilt)])
    # the seen surface point at the grasp point: on the fitted plane, above the grasp's table position
    z_surf = float(mu[2] - (n[0] * (grasp.position[0] - mu[0]) + n[1] * (grasp.position[1] - mu[1])) / n[2])
    top = np.array([grasp.position[0], grasp.position[1], z_surf])
    return replace(grasp, position=top - depth * n, approach=-n)


def seen_region(grasp: Grasp, points: np.ndarray, camera: CameraSpec, floor_z: float, reach: float = 0.15,
                above: float = 0.003, step: float = 0.006, inside: tuple[float, float, float, float] | None = None
                ) -> tuple[int, int, np.ndarray] | None:
    """The object under ``grasp`` as the depth image shows it: ``(row0, col0, mask)``, a boolean mask of the
    image window whose top-left pixel is ``(row0, col0)``.

    The region is grown from the grasp's pixel over pixels seen more than ``above`` [m] over ``floor_z``
    whose 4-neighbours differ in height by less than ``step`` [m] (an object's outline is a jump in depth;
    touching objects of one height merge), within ``reach`` [m] of the grasp in the table plane and, if
    given, within ``inside`` = (x_min, x_max, y_min, y_max) [m] (the bin's floor: without it, objects lying
    against a wall of about their height merge through the wall). ``points``: (H, W, 3) world points of
    the depth image. None where the grasp's pixel is outside the image or not on an object."""
    r, c, _ = project(camera, np.asarray(grasp.position, float)[None])
    r0, c0 = int(round(float(r[0]))), int(round(float(c[0])))
    h, w = points.shape[:2]
    if not (0 <= r0 < h and 0 <= c0 < w):
        return None
    # a window around the grasp holding the reach (the pixel size at the grasp's depth)
    px = max(1e-3, float(camera.T_world_camera[2, 3] - grasp.position[2])) / camera.fy
    span = int(math.ceil(reach / px)) + 1
    r_lo, c_lo = max(0, r0 - span), max(0, c0 - span)
    P = points[r_lo:r0 + span + 1, c_lo:c0 + span + 1]
    z = P[..., 2]
    ok = np.isfinite(P).all(axis=-1) & (z > floor_z + above)
    ok &= np.linalg.norm(P[..., :2] - np.asarray(grasp.position[:2]), axis=-1) <= reach
    if inside is not None:
        ok &= (P[..., 0] >= inside[0]) & (P[..., 0] <= inside[1]) & (P[..., 1] >= inside[2]) & (P[..., 1] <= inside[3])
    seed = (r0 - r_lo, c0 - c_lo)
    if not ok[seed]:
        return None
    comp = _linked_components(np.where(ok, z, np.nan), step)
    return r_lo, c_lo, comp == comp[seed]


def region_points(region: tuple[int, int, np.ndarray], points: np.ndarray) -> np.ndarray:
    """The world points (n, 3) [m] of a :func:`seen_region` region ``(row0, col0, mask)`` of the image
    ``points`` ((H, W, 3) world points)."""
    r0, c0, mask = region
    return points[r0:r0 + mask.shape[0], c0:c0 + mask.shape[1]][mask]


def _linked_components(zf: np.ndarray, step: float) -> np.ndarray:
    """Connected components (H, W) of the pixels of a height image ``zf`` [m] (NaN: no object) linked to
    their 4-neighbours where the heights differ by less than ``step`` [m]; each NaN pixel is alone."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    h, w = zf.shape
    idx = np.arange(h * w).reshape(h, w)
    with np.errstate(invalid="ignore"):
        down = np.abs(zf[1:] - zf[:-1]) < step  # NaN compares False
        right = np.abs(zf[:, 1:] - zf[:, :-1]) < step
    rows = np.concatenate([idx[:-1][down], idx[:, :-1][right]])
    cols = np.concatenate([idx[1:][down], idx[:, 1:][right]])
    graph = coo_matrix((np.ones(len(rows), np.int8), (rows, cols)), shape=(h * w, h * w))
    return connected_components(graph, directed=False)[1].reshape(h, w)


def object_segments(points: np.ndarray, floor_z: float, above: float = 0.003, step: float = 0.003,
                    inside: tuple[float, float, float, float] | None = None) -> np.ndarray:
    """The objects of a depth image as :func:`seen_region` grows them, all at once: an (H, W) int label
    image, 0 where no object is seen, 1..n for the connected regions of pixels seen more than ``above``
    [m] over ``floor_z`` whose 4-neighbours differ in height by less than ``step`` [m] (and, if given,
    inside ``inside`` = (x_min, x_max, y_min, y_max) [m]). Unlike :func:`seen_region` it has no reach: a
    long object is one region end to end, which is what tells two grasps on it apart from grasps on two
    objects. Touching objects of one height merge into one region. ``points``: (H, W, 3) world points.

    The step is half :func:`seen_region`'s. On the detections of four-arm bins 0-79 (the ray-cast object
    under each grasp as the truth), 3 mm keys 83 % of the pairs on one object as one, and merges 1.3 % of
    the pairs on two (0.3 % with :func:`~lgp_binpick.task.actions.select_grasps`' 12 cm merge radius); 2 mm,
    82 % and 0.5 %; 6 mm, 94 % and 6.4 %; the 4 cm clusters alone, 23 % and none.
    The camera here has no depth noise: a real one may need the larger step."""
    z = points[..., 2]
    ok = np.isfinite(points).all(axis=-1) & (z > floor_z + above)
    if inside is not None:
        ok &= ((points[..., 0] >= inside[0]) & (points[..., 0] <= inside[1])
               & (points[..., 1] >= inside[2]) & (points[..., 1] <= inside[3]))
    comp = _linked_components(np.where(ok, z, np.nan), step)
    labels = np.zeros(z.shape, np.int32)
    # number the components that hold object pixels 1..n, in order of their first pixel
    _, inverse = np.unique(comp[ok], return_inverse=True)
    labels[ok] = inverse + 1
    return labels


def _in_rect(points: np.ndarray, rect: tuple[float, float, float, float]) -> np.ndarray:
    """Mask of the (H, W, 3) ``points`` whose (x, y) lie in ``rect`` = (x_min, x_max, y_min, y_max) [m]."""
    return ((points[..., 0] >= rect[0]) & (points[..., 0] <= rect[1])
            & (points[..., 1] >= rect[2]) & (points[..., 1] <= rect[3]))


def table_segments(points: np.ndarray, floor_z: float, area: tuple[float, float, float, float],
                   exclude: tuple[tuple[float, float, float, float], ...] = (), max_height: float = 0.10,
                   above: float = 0.003, step: float = 0.003) -> np.ndarray:
    """The objects a depth image shows on the table in ``area`` = (x_min, x_max, y_min, y_max) [m] outside
    the rectangles ``exclude`` (the bin's outer footprint, the drop zones): an (H, W) int label image as
    :func:`object_segments`' (0: none, 1..n: connected regions of pixels seen more than ``above`` [m] over
    ``floor_z`` whose 4-neighbours differ in height by less than ``step`` [m]), of the pixels seen at most
    ``max_height`` [m] over the floor (an object lying on the table; an arm over it is higher). The bin's
    walls stand in its footprint, so an object against a wall's outer face is a region of its own, cut where
    it lies over the wall. ``points``: (H, W, 3) world points.

    Raises:
        InvalidInputError: an ``area`` or ``exclude`` rectangle that is not (x_min <= x_max, y_min <= y_max),
            or ``max_height`` not above ``above``.
    """
    for rect in (area, *exclude):
        if len(rect) != 4 or not (rect[0] <= rect[1] and rect[2] <= rect[3]):
            raise InvalidInputError(f"table_segments needs rectangles (x_min, x_max, y_min, y_max) [m], got {rect}")
    if not max_height > above:
        raise InvalidInputError(f"table_segments needs max_height > above [m], got {max_height} and {above}")
    z = points[..., 2]
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(points).all(axis=-1) & (z > floor_z + above) & (z <= floor_z + max_height)
    ok &= _in_rect(points, area)
    for rect in exclude:
        ok &= ~_in_rect(points, rect)
    comp = _linked_components(np.where(ok, z, np.nan), step)
    labels = np.zeros(z.shape, np.int32)
    _, inverse = np.unique(comp[ok], return_inverse=True)
    labels[ok] = inverse + 1
    return labels


def segment_of(grasp: Grasp, labels: np.ndarray, camera: CameraSpec, window: int = 2) -> int | None:
    """The :func:`object_segments` label under ``grasp``'s point: its pixel's, or where that pixel is on no
    object (a grasp centre on an outline), the most common label within ``window`` pixels; None where
    there is none or the point is outside the image."""
    r, c, _ = project(camera, np.asarray(grasp.position, float)[None])
    r0, c0 = int(round(float(r[0]))), int(round(float(c[0])))
    h, w = labels.shape
    if not (0 <= r0 < h and 0 <= c0 < w):
        return None
    if labels[r0, c0]:
        return int(labels[r0, c0])
    near = labels[max(0, r0 - window):r0 + window + 1, max(0, c0 - window):c0 + window + 1]
    near = near[near > 0]
    if not near.size:
        return None
    values, counts = np.unique(near, return_counts=True)
    return int(values[np.argmax(counts)])


def segment_centroids(points: np.ndarray, labels: np.ndarray, camera: CameraSpec, floor_z: float) -> np.ndarray:
    """The seen-volume centroid (x, y) [m] of every :func:`object_segments` region, as rows ``1..n`` of an
    (n + 1, 2) array (row 0 and regions with no volume: NaN).

    Each pixel of a region stands for the column of the object between the floor ``floor_z`` and the
    surface it sees, of the pixel's footprint at its range (``(range / f)^2``): the centroid is the
    column-volume-weighted mean of the pixels' table-plane positions. For an object of uniform density
    lying on the floor that is its centre of mass in the table plane (an adjustable wrench's lies towards
    its head, not at the middle of its outline); for one lying on another, the columns count the space
    under it too. ``points``: (H, W, 3) world points of the depth image."""
    points, labels = np.asarray(points, float), np.asarray(labels)
    if points.ndim != 3 or points.shape[2] != 3 or labels.shape != points.shape[:2]:
        raise InvalidInputError(f"segment_centroids needs points (H, W, 3) and labels (H, W) of one image, got "
                                f"points {points.shape} and labels {labels.shape}")
    n = int(labels.max()) if labels.size else 0
    out = np.full((n + 1, 2), np.nan)
    on = (labels > 0) & np.isfinite(points).all(axis=-1)
    if not on.any():
        return out
    P, lab = points[on], labels[on]
    rng = np.linalg.norm(P - np.asarray(camera.position, float), axis=1)
    w = np.maximum(P[:, 2] - floor_z, 0.0) * (rng / camera.fy) ** 2
    total = np.bincount(lab, w, n + 1)
    ok = total > 0
    for j in range(2):
        out[ok, j] = np.bincount(lab, w * P[:, j], n + 1)[ok] / total[ok]
    return out


def across_closing(grasp: Grasp) -> np.ndarray:
    """The horizontal unit vector (2,) across ``grasp``'s closing direction (along the finger pads)."""
    return np.array([-math.sin(float(grasp.yaw)), math.cos(float(grasp.yaw))])


def lever_arm(grasp: Grasp, centroid: np.ndarray) -> float:
    """The horizontal distance [m] from ``grasp``'s closing axis (the line through its point along its
    closing direction) to ``centroid`` (x, y): the lever of the object's weight about the axis the pads
    pinch it on, which only their friction holds against (an object gripped far from its centre of mass
    turns between the pads as it is lifted). NaN where ``centroid`` is NaN."""
    return float(abs((np.asarray(centroid, float)[:2] - np.asarray(grasp.position, float)[:2]) @ across_closing(grasp)))


def segment_grasps(points: np.ndarray, labels: np.ndarray, camera: CameraSpec, shape, floor_z: float,
                   z_min: float, min_pixels: int = 20, slice_half: float = 0.01, spacing: float = 0.03,
                   min_width: float = 0.005, quality: float = 0.1, margins: tuple[float, ...] = ()) -> list[Grasp]:
    """Model-free top-down grasps on the :func:`object_segments` regions of a depth image: for each region
    of at least ``min_pixels`` pixels, its principal axes in the table plane (the long axis ``e1`` from the
    covariance of its points); at the centroid and every ``spacing`` [m] along ``e1`` to both ends of the
    region, the slice of the region within ``slice_half`` [m] gives a grasp: centred across the slice,
    closing along ``e2`` (across the long axis), as wide as the slice, its height and opening from the hand
    model (:func:`grasp_height`, trying the narrower openings ``margins``). Grasps along the whole object, not only at its middle, give a long object
    that lies by a wall, or under another's end, a grasp where the hand fits.
    Grasps wider than the hand opens, narrower than ``min_width`` [m] (a sliver, a corner of a region), or
    where the hand does not reach their height, are left out. They carry
    ``quality`` (below the network's peaks, so policies that rank by quality take them last) and the region's
    centroid pixel, and come most grip first (the height of the object's side the pads cover,
    :func:`grasp_height`). This is the classic principal-axis grasp of bin picking; the pipeline proposes them in
    rounds in which the network's grasps give nothing to execute (``PipelineConfig.perception.segment_fallback``).

    Args:
        points: (H, W, 3) world points of the image (:func:`~lgp_binpick.perception.postprocess.surface_points`).
        labels: (H, W) regions (:func:`object_segments`; 0: none).
        shape: the hand (:class:`~lgp_binpick.perception.postprocess.GripperShape`).
        floor_z, z_min: the floor the hand model stands on, and the lowest TCP height [m].

    Raises:
        InvalidInputError: ``points`` not (H, W, 3), ``labels`` not of its (H, W), ``spacing`` not > 0 or
            ``min_width`` < 0.
    """
    points, labels = np.asarray(points, float), np.asarray(labels)
    if points.ndim != 3 or points.shape[2] != 3 or labels.shape != points.shape[:2]:
        raise InvalidInputError(f"segment_grasps needs points (H, W, 3) and labels (H, W) of one image, got "
                                f"points {points.shape} and labels {labels.shape}")
    if not (spacing > 0 and min_width >= 0):
        raise InvalidInputError(f"segment_grasps needs spacing > 0 and min_width >= 0 [m], got {spacing} and {min_width}")
    heights = points[..., 2]
    w_max = shape.max_width
    out = []
    n = int(labels.max()) if labels.size else 0
    for lab in range(1, n + 1):
        rows, cols = np.nonzero(labels == lab)
        if len(rows) < min_pixels:
            continue
        P = points[rows, cols]
        xy = P[:, :2]
        c = xy.mean(axis=0)
        _, vecs = np.linalg.eigh(np.cov((xy - c).T))
        e1, e2 = vecs[:, 1], vecs[:, 0]  # long axis, across it
        s1, s2 = (xy - c) @ e1, (xy - c) @ e2
        yaw = (math.atan2(e2[1], e2[0]) + math.pi / 2) % math.pi - math.pi / 2
        pixel = (int(round(float(rows.mean()))), int(round(float(cols.mean()))))
        steps = int(max(-s1.min(), s1.max()) // spacing)  # offsets out to the region's farther end
        for off in sorted((k * spacing for k in range(-steps, steps + 1)), key=abs):
            sel = np.abs(s1 - off) <= slice_half
            if np.count_nonzero(sel) < 3:
                continue
            lo, hi = float(s2[sel].min()), float(s2[sel].max())
            width = hi - lo
            if not min_width <= width <= w_max:
                continue
            centre = c + off * e1 + 0.5 * (lo + hi) * e2
            g = Grasp(position=np.array([centre[0], centre[1], float(P[sel, 2].max())]), yaw=yaw, width=width,
                      quality=quality, pixel=pixel)
            g, grip = grasp_height(g, heights, camera, shape, floor_z, z_min, margins=margins)
            if grip >= shape.min_grip:
                out.append((grip, g))
    out.sort(key=lambda t: -t[0])  # the most grip first: a screwdriver's handle before its shaft
    return [g for _, g in out]


def floor_between(a: Grasp, b: Grasp, points: np.ndarray, camera: CameraSpec, floor_z: float,
                  above: float = 0.003) -> bool:
    """Whether the depth image sees the floor somewhere on the straight line between the points of grasps
    ``a`` and ``b``: a pixel on it (one per pixel step) whose point lies at most ``above`` [m] over
    ``floor_z``. Where it sees none, the two grasps may be on one object (the two ends of a knife), or on
    two that touch or lie on each other. ``points``: (H, W, 3) world points of the image. A grasp point
    outside the image counts as floor between (nothing tells them together).

    Raises:
        InvalidInputError: ``points`` not (H, W, 3).
    """
    points = np.asarray(points, float)
    if points.ndim != 3 or points.shape[2] != 3:
        raise InvalidInputError(f"floor_between needs points (H, W, 3), got {points.shape}")
    r, c, _ = project(camera, np.array([a.position, b.position], float))
    h, w = points.shape[:2]
    if not all(0 <= float(x) <= h - 1 for x in r) or not all(0 <= float(x) <= w - 1 for x in c):
        return True
    n = int(math.ceil(max(abs(float(r[1] - r[0])), abs(float(c[1] - c[0]))))) + 1
    t = np.linspace(0.0, 1.0, n)
    rows = np.rint(r[0] + t * (r[1] - r[0])).astype(int)
    cols = np.rint(c[0] + t * (c[1] - c[0])).astype(int)
    z = points[rows, cols, 2]
    return bool(np.any(~np.isfinite(z) | (z <= floor_z + above)))


def regions_touch(a: tuple[int, int, np.ndarray], b: tuple[int, int, np.ndarray], gap: int = 2) -> bool:
    """Whether two :func:`seen_region` regions overlap or come within ``gap`` pixels of each other (one
    object lying on or against the other, as the camera sees them)."""
    (ra, ca, ma), (rb, cb, mb) = a, b
    ia, ja = np.nonzero(ma)
    ib, jb = np.nonzero(mb)
    if not len(ia) or not len(ib):
        return False
    A = np.stack([ia + ra, ja + ca], axis=1)
    B = np.stack([ib + rb, jb + cb], axis=1)
    lo, hi = np.minimum(A.min(0), B.min(0)) - gap, np.maximum(A.max(0), B.max(0)) + gap
    grid = np.zeros(tuple(hi - lo + 1), bool)
    grid[A[:, 0] - lo[0], A[:, 1] - lo[1]] = True
    # A grown by ``gap`` pixels (8-neighbourhood); the grid's margin of ``gap`` keeps it inside
    near = ndimage.binary_dilation(grid, structure=np.ones((3, 3), bool), iterations=gap) if gap > 0 else grid
    return bool(near[B[:, 0] - lo[0], B[:, 1] - lo[1]].any())


def regions_gap(a: tuple[int, int, np.ndarray], b: tuple[int, int, np.ndarray], points: np.ndarray) -> float:
    """The clearance in the table plane between two :func:`seen_region` regions of the image ``points``
    ((H, W, 3) world points) [m]: the smallest distance between a point of one and a point of the other,
    0 where they share a pixel (one object, or objects the image joins). Where :func:`regions_touch` tells
    contact in pixels, this says how far apart two objects lie."""
    from scipy.spatial import cKDTree

    pa, pb = (np.asarray(region_points(reg, points)[:, :2], float) for reg in (a, b))
    if not len(pa) or not len(pb):
        raise InvalidInputError("regions_gap needs two non-empty regions")
    return float(cKDTree(pa).query(pb, k=1)[0].min())


def carried_extent(grasp: Grasp, points: np.ndarray, camera: CameraSpec, floor_z: float, reach: float = 0.15,
                   above: float = 0.003, step: float = 0.006, min_radius: float = 0.01,
                   max_radius: float = 0.04, inside: tuple[float, float, float, float] | None = None
                   ) -> tuple[float, float, float] | None:
    """A capsule for the object ``grasp`` would carry, sized from the depth image: ``(x_lo, x_hi, radius)``
    [m], a segment from ``x_lo`` to ``x_hi`` along the TCP's x axis (across the jaws and the approach)
    and its radius, in the grasp's TCP frame.

    The object is the :func:`seen_region` of the grasp (touching objects of one height merge, which only
    makes the capsule larger). Its seen points, in the TCP frame, give the segment (their x range) and the
    radius (their largest distance from the TCP's x axis, at least half the grasp width, clipped to
    ``[min_radius, max_radius]``). ``points``: (H, W, 3) world points of the depth image. None where the
    grasp's pixel is outside the image or not on an object."""
    reg = seen_region(grasp, points, camera, floor_z, reach, above, step, inside)
    if reg is None:
        return None
    Q = (region_points(reg, points) - np.asarray(grasp.position, float)) @ grasp.rotation  # rows: TCP frame
    rad = float(np.sqrt(Q[:, 1] ** 2 + Q[:, 2] ** 2).max())
    rad = min(max_radius, max(min_radius, rad, 0.5 * float(grasp.width)))
    return float(Q[:, 0].min()), float(Q[:, 0].max()), rad


def carried_points(grasp: Grasp, points: np.ndarray, camera: CameraSpec, floor_z: float, reach: float = 0.15,
                   above: float = 0.003, step: float = math.inf, inside: tuple[float, float, float, float] | None = None
                   ) -> np.ndarray | None:
    """The points that bound the object ``grasp`` would carry, as the depth image shows it: (N, 3) [m] in the
    grasp's TCP frame, the vertices of the convex hull of the :func:`seen_region`'s points and of the same
    points dropped to ``floor_z`` (the object is taken to fill the space under what the camera sees of it,
    down to the floor). Unlike :func:`carried_extent`'s capsule (an axis along the TCP's x, its radius
    capped) nothing is clipped: a hull of these points holds the whole seen object, e.g. a clamp's L
    reaching 7-11 cm from the TCP's x axis. The region crosses height steps up to ``step`` [m]; by default
    any: everything seen above the floor and connected to the grasp's pixel within ``reach`` [m] (a
    screwdriver's shaft and a knife's blade lie 1-2 cm under their handle's top, a step :func:`seen_region`'s
    6 mm does not cross, and whatever lies against the object: touching objects' bounds then overlap).
    ``points``: (H, W, 3) world points of the depth image. None where the grasp's pixel is outside the image
    or not on an object."""
    from scipy.spatial import ConvexHull, QhullError

    reg = seen_region(grasp, points, camera, floor_z, reach, above, step, inside)
    if reg is None:
        return None
    P = region_points(reg, points)
    V = np.concatenate([P, np.column_stack([P[:, :2], np.full(len(P), float(floor_z))])])
    try:
        V = V[ConvexHull(V).vertices]
    except QhullError:  # a degenerate region (a line of pixels): every point is kept
        pass
    return (V - np.asarray(grasp.position, float)) @ grasp.rotation


def closing_line_surfaces(grasp: Grasp, heights: np.ndarray, camera: CameraSpec, shape, spacing: float = 0.0015,
                          jump: float = 0.003, min_run: int = 4, lines: int = 5) -> int:
    """The most surfaces the closing pads of ``grasp`` meet along one line: on each of ``lines`` lines
    parallel to the closing direction, spread over the pads' width (``shape.pad_half_width`` [m] either
    side), from one pad's inner face to the other's where they come down (``shape.opening(grasp.width,
    grasp.opening)`` apart), sampled every ``spacing`` [m], the samples whose seen surface stands above the
    pads' lower edge (``shape.pad_below_tcp`` under the TCP) form runs of neighbours whose heights differ by
    less than ``jump`` [m]; runs of at least ``min_run`` samples (6 mm) count as surfaces: a steep flank
    seen in steps of whole pixels (about 3 mm here) makes runs of two or three samples, which do not (3
    samples flagged a lying banana's flank). Two surfaces on one line are two objects side by side with a gap, or one lying on
    the other with a step at its edge, both within the pads' reach."""
    c = np.array([math.cos(grasp.yaw), math.sin(grasp.yaw)])
    a = np.array([-c[1], c[0]])
    p = np.asarray(grasp.position, float)
    half = 0.5 * shape.opening(float(grasp.width), grasp.opening)
    ts = np.arange(-half, half + 1e-9, spacing)
    most = 0
    for off in np.linspace(-shape.pad_half_width, shape.pad_half_width, lines):
        h, _ = _seen_heights(heights, camera, p[:2] + ts[:, None] * c + off * a, float(p[2]))
        with np.errstate(invalid="ignore"):
            up = h > p[2] - shape.pad_below_tcp  # NaN: not seen, not in reach
        runs, n = 0, 0
        for i in range(len(h)):
            if up[i] and n and abs(h[i] - h[i - 1]) < jump:
                n += 1
                continue
            runs += n >= min_run
            n = 1 if up[i] else 0
        runs += n >= min_run
        most = max(most, runs)
    return most


def encloses_several(grasp: Grasp, heights: np.ndarray, camera: CameraSpec, shape) -> bool:
    """Whether the closing volume of ``grasp`` holds more than one object as the depth image shows it: two
    surfaces on one line across the pads (:func:`closing_line_surfaces`). Closing, the pads would squeeze
    two objects together, and one may fall in the transfer. ``panda_tri`` ``centred`` bin 7, round 4: a
    wrench lying on a knife, the knife's surface 12-15 mm high under the pads, the wrench's 19-33 mm; both
    lifted, the knife lost. Touching objects of one height are one surface and are not told apart.

    The image's object segments (:func:`object_segments`, 3 mm steps) were tried as well (two segments in
    the closing rectangle): on the executed grasps of ``panda_tri`` seeds 0-9 they flagged many more
    grasps that closed on one object (docs/loop.md, "Fingers closing on a wall or on two objects")."""
    return closing_line_surfaces(grasp, heights, camera, shape) > 1


def lowest_tcp(floor_z: float, shape) -> float:
    """The lowest TCP height [m] of a top-down grasp: the finger pads' reach below the TCP and 3 mm over the
    floor ``floor_z`` (``shape``: :class:`~lgp_binpick.perception.postprocess.GripperShape`)."""
    return floor_z + shape.pad_below_tcp + 0.003


def make_detector(problem: Problem, k: int | None = 30, gripper_check: bool = True,
                  z_min: float | None = None, tilt: bool = False,
                  narrow_margins: tuple[float, ...] = (),
                  tilt_window: tuple[float, float] | None = None, threads: int = 1,
                  dtype: str = "fp32", single_object: bool = False) -> Callable[[object], list[Grasp]]:
    """A function depth image -> world-frame grasps, best first (at most ``k``).

    With ``gripper_check`` the detections whose open hand would stop on the surface seen in the depth image (a
    neighbour under a finger pad, the hand on a bin wall) are ranked after the free ones
    (:class:`~lgp_binpick.perception.postprocess.GripperShape`, the Franka hand of the cell), and each
    grasp's height and opening come from :func:`grasp_height` (TCP not below ``z_min`` [m], by default the
    table top plus the pads' reach below the TCP plus 3 mm, :func:`lowest_tcp`). With ``tilt`` a grasp on a tilted flat surface
    approaches along its normal (:func:`tilt_to_surface`).
    ``narrow_margins`` [m] are the narrower openings (width + margin) :func:`grasp_height` tries where the
    usual one (width + 3 cm) would put a pad on a neighbour or a finger on a wall. ``tilt_window``: the
    strip :func:`tilt_to_surface` fits its plane to (None: its disk). ``threads`` and ``dtype``: the network's
    torch CPU threads and number format (:class:`~lgp_binpick.perception.detector.GraspDetector`).
    With ``single_object`` (and ``gripper_check``) a grasp whose closing volume holds more than one object
    surface (:func:`encloses_several`) is left out, its pads would close on two objects, unless no other grasp
    is left: then the image's grasps are all kept (objects lying together, the last ones in the bin, would
    otherwise never be picked: ``panda_dual`` ``centred`` bins 0 and 5 ended with two such objects and no
    grasp). Off by default: on ``panda_tri`` ``centred`` seeds 0-5 it picked 52 of 60 with the sampling
    planner against 60 without, 56 against 52 with the round planner, and on ``panda_dual`` seeds 0-5 (round
    planner) 56 against 57 (docs/loop.md, "Fingers closing on a wall or on two objects")."""
    from lgp_binpick.perception.detector import GraspDetector
    from lgp_binpick.perception.postprocess import GripperShape, surface_points

    cell = problem.cell
    shape = GripperShape(max_opening=cell.gripper.max_opening)
    det = GraspDetector.from_checkpoint(cell, gripper=shape if gripper_check else None, threads=threads, dtype=dtype)
    z_lo = lowest_tcp(cell.table_top, shape) if z_min is None else float(z_min)

    def detect(image) -> list[Grasp]:
        grasps = list(det.detect(image, k).grasps)
        if not gripper_check or not grasps:
            return grasps
        points = surface_points(image.depth, image.camera)
        heights = points[..., 2]
        refined = [grasp_height(g, heights, image.camera, shape, cell.table_top, z_lo, None, narrow_margins)
                   for g in grasps]
        if tilt:
            refined = [(tilt_to_surface(g, points, image.camera, window=tilt_window), grip) for g, grip in refined]
        if single_object:
            # a grasp on two objects only where no other is left (two objects lying together at the end)
            one = [(g, grip) for g, grip in refined if not encloses_several(g, heights, image.camera, shape)]
            refined = one if one else refined
        # free grasps (the pads keep at least min_grip of the object's side) first, the detector's order within
        order = sorted(range(len(refined)), key=lambda i: refined[i][1] < shape.min_grip)
        return [refined[i][0] for i in order]

    return detect
