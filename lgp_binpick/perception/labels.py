"""Grasp rectangles in the image and their rasterisation into GR-ConvNet's training maps.

Conventions (those of GR-ConvNet and the Cornell/Jacquard loaders):

- A grasp rectangle has a centre (row, col) [px], an angle θ [rad] of the closing direction (the line
  joining the fingers) measured anticlockwise from the image's +col axis with image-up (decreasing row)
  positive, so the closing direction is (d_col, d_row) = (cos θ, -sin θ); θ and θ + π are the same grasp.
  ``width`` is the opening along the closing direction [px], ``length`` the jaw size across it [px].
- Targets (Kumra et al. 2020, after Morrison et al. 2018): quality q = 1 on the rectangle's central third
  along the closing direction (full jaw length), 0 elsewhere; angle as cos 2θ and sin 2θ there (cos = 1,
  sin = 0 elsewhere, as in the authors' code); width = opening / (S/2), clipped to [0, 1], with S the
  input side, 0 elsewhere.
- Grasp-rectangle accuracy: a predicted rectangle is correct when its IoU with some labelled rectangle is
  at least 0.25 and their angles differ by at most 30 degrees (modulo 180 degrees).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lgp_binpick.errors import InvalidInputError


@dataclass(frozen=True)
class GraspRect:
    """An oriented grasp rectangle in image coordinates.

    Attributes:
        row, col: centre [px] (row down, col right; (0, 0) is the top-left pixel's centre).
        angle: closing direction θ [rad], anticlockwise from +col with image-up positive.
        width: opening along the closing direction [px].
        length: jaw size across the closing direction [px].
        object_id: index of the object it belongs to, when known.
    """

    row: float
    col: float
    angle: float
    width: float
    length: float
    object_id: int | None = None

    def __post_init__(self):
        vals = (self.row, self.col, self.angle, self.width, self.length)
        if not all(math.isfinite(v) for v in vals) or self.width <= 0 or self.length <= 0:
            raise InvalidInputError(f"grasp rectangle needs finite values and positive sizes, got {vals}")

    @property
    def direction(self) -> np.ndarray:
        """Unit closing direction as (d_row, d_col)."""
        return np.array([-math.sin(self.angle), math.cos(self.angle)])

    def corners(self, width_scale: float = 1.0) -> np.ndarray:
        """The four corners (4, 2) as (row, col), counter-clockwise in the image; the opening scaled."""
        d = self.direction
        n = np.array([d[1], -d[0]])  # perpendicular: jaw direction
        c = np.array([self.row, self.col])
        a = 0.5 * self.width * width_scale * d
        b = 0.5 * self.length * n
        return np.array([c + a + b, c - a + b, c - a - b, c + a - b])

    def scaled(self, factor: float, offset=(0.0, 0.0)) -> GraspRect:
        """The rectangle in an image resized by ``factor`` after removing ``offset`` (row, col) [px]."""
        return GraspRect(
            (self.row - offset[0]) * factor,
            (self.col - offset[1]) * factor,
            self.angle,
            self.width * factor,
            self.length * factor,
            self.object_id,
        )


def _inside(corners: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Mask of the points (rows, cols) inside the convex quadrilateral ``corners``."""
    c = corners
    inside = np.ones(rows.shape, bool)
    sign = None
    for i in range(4):
        p, q = c[i], c[(i + 1) % 4]
        cross = (q[0] - p[0]) * (cols - p[1]) - (q[1] - p[1]) * (rows - p[0])
        if sign is None:
            # orientation of the polygon from its centroid
            m = c.mean(axis=0)
            sign = np.sign((q[0] - p[0]) * (m[1] - p[1]) - (q[1] - p[1]) * (m[0] - p[0])) or 1.0
        inside &= cross * sign >= 0
    return inside


def rect_pixels(
    rect: GraspRect, shape: tuple[int, int], width_scale: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """Rows and cols of the pixel centres inside ``rect`` (its opening scaled by ``width_scale``)."""
    c = rect.corners(width_scale)
    r0, c0 = np.floor(c.min(axis=0)).astype(int)
    r1, c1 = np.ceil(c.max(axis=0)).astype(int)
    r0, c0 = max(r0, 0), max(c0, 0)
    r1, c1 = min(r1, shape[0] - 1), min(c1, shape[1] - 1)
    if r1 < r0 or c1 < c0:
        return np.zeros(0, int), np.zeros(0, int)
    rr, cc = np.mgrid[r0 : r1 + 1, c0 : c1 + 1]
    m = _inside(c, rr, cc)
    return rr[m], cc[m]


@dataclass(frozen=True)
class GraspMaps:
    """GR-ConvNet targets or outputs, each (S, S) float32.

    Attributes:
        quality: grasp quality in [0, 1].
        cos2: cos 2θ.
        sin2: sin 2θ.
        width: opening / (S/2), in [0, 1].
    """

    quality: np.ndarray
    cos2: np.ndarray
    sin2: np.ndarray
    width: np.ndarray

    def stack(self) -> np.ndarray:
        """(4, S, S) in the network's head order (pos, cos, sin, width)."""
        return np.stack([self.quality, self.cos2, self.sin2, self.width]).astype(np.float32)

    @property
    def angle(self) -> np.ndarray:
        """θ [rad] per pixel, in (-π/2, π/2]."""
        return 0.5 * np.arctan2(self.sin2, self.cos2)


def rasterise(rects: list[GraspRect], size: int) -> GraspMaps:
    """GR-ConvNet training maps of an S x S input (S = ``size``) from its grasp rectangles [px].

    Later rectangles overwrite earlier ones where they overlap (as in the authors' loader).
    """
    q = np.zeros((size, size), np.float32)
    cos2 = np.ones((size, size), np.float32)
    sin2 = np.zeros((size, size), np.float32)
    w = np.zeros((size, size), np.float32)
    half = size / 2.0
    for r in rects:
        rr, cc = rect_pixels(r, (size, size), width_scale=1.0 / 3.0)
        q[rr, cc] = 1.0
        cos2[rr, cc] = math.cos(2 * r.angle)
        sin2[rr, cc] = math.sin(2 * r.angle)
        w[rr, cc] = min(max(r.width / half, 0.0), 1.0)
    return GraspMaps(q, cos2, sin2, w)


def _clip(subject: list[np.ndarray], a: np.ndarray, b: np.ndarray, sign: float) -> list[np.ndarray]:
    def side(p):
        return sign * ((b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]))

    out = []
    n = len(subject)
    for i in range(n):
        p, q = subject[i], subject[(i + 1) % n]
        sp, sq = side(p), side(q)
        if sp >= 0:
            out.append(p)
        if (sp >= 0) != (sq >= 0):
            t = sp / (sp - sq)
            out.append(p + t * (q - p))
    return out


def _area(poly) -> float:
    if len(poly) < 3:
        return 0.0
    p = np.asarray(poly)
    x, y = p[:, 0], p[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def iou(a: GraspRect, b: GraspRect) -> float:
    """Intersection over union of two grasp rectangles (exact convex polygon clipping)."""
    pa, pb = a.corners(), b.corners()
    m = pb.mean(axis=0)
    p0, p1 = pb[0], pb[1]
    sign = 1.0 if ((p1[0] - p0[0]) * (m[1] - p0[1]) - (p1[1] - p0[1]) * (m[0] - p0[0])) >= 0 else -1.0
    poly = list(pa)
    for i in range(4):
        poly = _clip(poly, pb[i], pb[(i + 1) % 4], sign)
        if not poly:
            return 0.0
    inter = _area(poly)
    union = _area(pa) + _area(pb) - inter
    return inter / union if union > 0 else 0.0


def angle_difference(a: float, b: float) -> float:
    """|a - b| modulo π, in [0, π/2] [rad] (grasp angles are defined modulo π)."""
    d = (a - b) % math.pi
    return min(d, math.pi - d)


def rect_matches(
    pred: GraspRect, truth: list[GraspRect], min_iou: float = 0.25, max_angle_deg: float = 30.0
) -> bool:
    """The standard grasp-rectangle criterion: IoU >= ``min_iou`` and angle within ``max_angle_deg`` of one label."""
    tol = math.radians(max_angle_deg)
    for t in truth:
        if angle_difference(pred.angle, t.angle) <= tol and iou(pred, t) >= min_iou:
            return True
    return False
