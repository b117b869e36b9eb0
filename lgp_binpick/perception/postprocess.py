"""From a depth image to network input, and from the network's maps to world-frame grasps.

Missing data: depth pixels that are NaN, infinite or not positive are missing, not depth. They are filled
with the depth of the nearest valid pixel (:func:`fill_missing`) before the network sees the image, and a
detection on a missing pixel is read at the filled depth. An image with no valid pixel is an error.

The crop (:class:`BinCrop`) is the square window of the image around the bin, fixed by the cell's
geometry, resized to the network's input side S. Depth input is the crop minus its mean depth, clipped to
[-1, 1] [m] (the authors' normalisation).

Decoding (after Kumra et al. 2020): Gaussian smoothing of the quality map (σ = 2 px), of cos 2θ and
sin 2θ weighted by the quality (σ = 2 px; smoothing the two components instead of θ avoids averaging
across the ±90° wrap, the weighting keeps the background's target out of the angle) and of the width
(σ = 1 px, quality-weighted likewise); local maxima of the quality at least ``min_distance`` apart and above
``threshold``; the best ``k`` of them.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from lgp_binpick.camera import backproject, project
from lgp_binpick.cell import CameraSpec, CellSpec
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.perception.labels import GraspMaps, GraspRect
from lgp_binpick.types import Grasp

log = logging.getLogger(__name__)


def missing_mask(depth: np.ndarray) -> np.ndarray:
    """Pixels that are missing data: NaN, infinite, or depth <= 0."""
    d = np.asarray(depth, dtype=np.float64)
    return ~np.isfinite(d) | (d <= 0)


def fill_missing(depth: np.ndarray) -> np.ndarray:
    """``depth`` [m] with every missing pixel set to the depth of its nearest valid pixel.

    Raises:
        InvalidInputError: not a 2-D image, or no valid pixel at all.
    """
    d = np.asarray(depth, dtype=np.float32)
    if d.ndim != 2:
        raise InvalidInputError(f"depth image must be 2-D (H, W), got shape {d.shape}")
    miss = missing_mask(d)
    if miss.all():
        raise InvalidInputError("depth image has no valid pixel (all NaN, infinite or <= 0)")
    if not miss.any():
        return d.copy()
    idx = ndimage.distance_transform_edt(miss, return_distances=False, return_indices=True)
    return d[idx[0], idx[1]]


@dataclass(frozen=True)
class BinCrop:
    """A square window of the camera image, resized to the network input.

    Attributes:
        row0, col0: top-left pixel of the window in the full image [px].
        side: window side in the full image [px].
        size: network input side S [px].
        image_shape: (H, W) of the full image [px].
    """

    row0: int
    col0: int
    side: int
    size: int
    image_shape: tuple[int, int]

    @property
    def scale(self) -> float:
        """Input pixels per image pixel."""
        return self.size / self.side

    @classmethod
    def around_bin(cls, cell: CellSpec, size: int, margin: float = 0.02) -> BinCrop:
        """The smallest square window holding the bin's inner rim (plus ``margin`` [m]), inside the image."""
        cam = cell.camera
        b = cell.bin
        cx, cy = b.center
        lx, ly, h = b.inner_size
        pts = []
        for sx in (-1, 1):
            for sy in (-1, 1):
                for z in (0.0, h):
                    pts.append([cx + sx * (lx / 2 + margin), cy + sy * (ly / 2 + margin), cell.table_top + z])
        r, c, _ = project(cam, np.array(pts))
        side = int(math.ceil(max(r.max() - r.min(), c.max() - c.min()))) + 1
        side = min(side, cam.height, cam.width)
        rc, cc = 0.5 * (r.max() + r.min()), 0.5 * (c.max() + c.min())
        row0 = int(round(rc - side / 2))
        col0 = int(round(cc - side / 2))
        row0 = min(max(row0, 0), cam.height - side)
        col0 = min(max(col0, 0), cam.width - side)
        return cls(row0, col0, side, size, (cam.height, cam.width))

    def apply(self, image: np.ndarray, order: int = 1) -> np.ndarray:
        """The window of ``image`` (H, W) resized to (S, S) (``order`` 1: bilinear, 0: nearest)."""
        img = np.asarray(image)
        if img.shape[:2] != self.image_shape:
            raise InvalidInputError(
                f"image has shape {img.shape[:2]}; this crop is for images of shape {self.image_shape}"
            )
        win = img[self.row0 : self.row0 + self.side, self.col0 : self.col0 + self.side]
        if self.side == self.size:
            return win.astype(np.float32).copy()
        f = self.scale
        # pixel centres: input pixel i covers image coordinate (i + 0.5) / f - 0.5
        src = (np.arange(self.size) + 0.5) / f - 0.5
        rr, cc = np.meshgrid(src, src, indexing="ij")
        if win.ndim == 2:
            return ndimage.map_coordinates(win.astype(np.float32), [rr, cc], order=order, mode="nearest")
        return np.stack(
            [
                ndimage.map_coordinates(win[..., k].astype(np.float32), [rr, cc], order=order, mode="nearest")
                for k in range(win.shape[2])
            ],
            axis=-1,
        )

    def to_image(self, row, col) -> tuple[np.ndarray, np.ndarray]:
        """Full-image pixel coordinates [px] of input coordinates (row, col)."""
        f = self.scale
        return (np.asarray(row) + 0.5) / f - 0.5 + self.row0, (np.asarray(col) + 0.5) / f - 0.5 + self.col0

    def to_input(self, row, col) -> tuple[np.ndarray, np.ndarray]:
        """Input coordinates of full-image pixels (row, col) [px]."""
        f = self.scale
        return (np.asarray(row) - self.row0 + 0.5) * f - 0.5, (np.asarray(col) - self.col0 + 0.5) * f - 0.5

    def rect_to_input(self, rect: GraspRect) -> GraspRect:
        r, c = self.to_input(rect.row, rect.col)
        f = self.scale
        return GraspRect(float(r), float(c), rect.angle, rect.width * f, rect.length * f, rect.object_id)

    def rect_to_image(self, rect: GraspRect) -> GraspRect:
        r, c = self.to_image(rect.row, rect.col)
        f = self.scale
        return GraspRect(float(r), float(c), rect.angle, rect.width / f, rect.length / f, rect.object_id)


def normalise_depth(crop: np.ndarray) -> np.ndarray:
    """Network input from a hole-free depth crop [m]: minus its mean, clipped to [-1, 1]."""
    d = np.asarray(crop, np.float32)
    return np.clip(d - d.mean(), -1.0, 1.0)


@dataclass(frozen=True)
class DecodeConfig:
    """Peak extraction from the network's maps.

    Attributes:
        k: number of grasps wanted.
        min_distance: minimum distance between two peaks [input px].
        threshold: minimum smoothed quality of a peak.
        sigma_quality, sigma_angle, sigma_width: Gaussian smoothing [input px].
        jaw_ratio: jaw size of a predicted rectangle as a fraction of its opening (the authors use 0.5).
    """

    k: int = 5
    min_distance: int = 4
    threshold: float = 0.2
    sigma_quality: float = 2.0
    sigma_angle: float = 2.0
    sigma_width: float = 1.0
    jaw_ratio: float = 0.5

    def __post_init__(self):
        if self.k < 1 or self.min_distance < 1:
            raise InvalidInputError(f"k and min_distance must be >= 1, got {self.k}, {self.min_distance}")


def smooth(maps: GraspMaps, config: DecodeConfig = DecodeConfig()) -> GraspMaps:
    """The maps after Gaussian smoothing ('nearest' borders).

    cos 2θ and sin 2θ are smoothed as quality-weighted components: only their ratio (the angle) is
    meaningful afterwards, not their magnitude. The width is a quality-weighted average
    G(q w) / G(q), so that the zero width of the background does not shrink it at a narrow grasp.
    """
    g = ndimage.gaussian_filter
    # angle components weighted by the (non-negative) quality, so that the background's target
    # (cos 2θ = 1, sin 2θ = 0) does not pull the angle at a grasp's edge; atan2 ignores the scale
    wq = np.clip(maps.quality.astype(np.float32), 0.0, None) + 1e-6
    return GraspMaps(
        g(maps.quality.astype(np.float32), config.sigma_quality, mode="nearest"),
        g(wq * maps.cos2.astype(np.float32), config.sigma_angle, mode="nearest"),
        g(wq * maps.sin2.astype(np.float32), config.sigma_angle, mode="nearest"),
        g(wq * maps.width.astype(np.float32), config.sigma_width, mode="nearest")
        / g(wq, config.sigma_width, mode="nearest"),
    )


def peaks(quality: np.ndarray, k: int, min_distance: int, threshold: float) -> list[tuple[int, int]]:
    """Up to ``k`` local maxima (row, col) of ``quality`` above ``threshold``, best first, pairwise at
    least ``min_distance`` apart (Chebyshev distance, like scikit-image's ``peak_local_max``)."""
    q = np.asarray(quality, np.float64)
    size = 2 * min_distance + 1
    is_max = (q == ndimage.maximum_filter(q, size=size, mode="nearest")) & (q > threshold)
    rr, cc = np.nonzero(is_max)
    order = np.argsort(-q[rr, cc], kind="stable")
    out: list[tuple[int, int]] = []
    for i in order:
        r, c = int(rr[i]), int(cc[i])
        if all(max(abs(r - r2), abs(c - c2)) >= min_distance for r2, c2 in out):  # plateaus
            out.append((r, c))
        if len(out) == k:
            break
    return out


@dataclass(frozen=True)
class Detection:
    """One decoded grasp in network-input coordinates, with its quality."""

    rect: GraspRect
    quality: float


def decode(maps: GraspMaps, config: DecodeConfig = DecodeConfig()) -> list[Detection]:
    """Top-k grasp rectangles (input pixels) from raw network maps, best first."""
    s = smooth(maps, config)
    half = maps.quality.shape[0] / 2.0
    out = []
    for r, c in peaks(s.quality, config.k, config.min_distance, config.threshold):
        theta = 0.5 * math.atan2(float(s.sin2[r, c]), float(s.cos2[r, c]))
        w = max(float(s.width[r, c]) * half, 1.0)
        out.append(
            Detection(
                GraspRect(float(r), float(c), theta, w, max(config.jaw_ratio * w, 1.0)),
                float(s.quality[r, c]),
            )
        )
    return out


@dataclass(frozen=True)
class GraspPoseConfig:
    """How an image grasp becomes a TCP pose.

    Attributes:
        depth_offset: how far below the seen surface the TCP goes [m].
        floor_clearance: lowest TCP height above the bin floor [m].
        depth_window: half-size of the window whose median depth is read at the peak [px].
    """

    depth_offset: float = 0.015
    floor_clearance: float = 0.01
    depth_window: int = 1


def to_world(
    rect: GraspRect,
    depth: np.ndarray,
    camera: CameraSpec,
    quality: float = 1.0,
    floor_z: float = 0.0,
    config: GraspPoseConfig = GraspPoseConfig(),
) -> Grasp:
    """A top-down world :class:`Grasp` from an image rectangle in full-image pixels.

    The centre pixel and its depth (median of a small window of the hole-filled image) are back-projected
    with the pinhole model; the TCP goes ``depth_offset`` below that surface point but not below
    ``floor_z + floor_clearance``. Yaw is the world angle of the closing direction, from back-projecting a
    second pixel one step along it at the same depth; the width [m] is the opening [px] times depth / f.
    """
    d = fill_missing(depth)
    r, c = int(round(rect.row)), int(round(rect.col))
    r = min(max(r, 0), d.shape[0] - 1)
    c = min(max(c, 0), d.shape[1] - 1)
    w = config.depth_window
    z = float(np.median(d[max(r - w, 0) : r + w + 1, max(c - w, 0) : c + w + 1]))
    p = backproject(camera, rect.row, rect.col, z)
    dr, dc = rect.direction
    p2 = backproject(camera, rect.row + dr, rect.col + dc, z)
    yaw = math.atan2(p2[1] - p[1], p2[0] - p[0])
    yaw = (yaw + math.pi / 2) % math.pi - math.pi / 2  # a grasp is symmetric under yaw + π
    width = rect.width * z / camera.fy
    pos = np.array(p, float)
    pos[2] = max(pos[2] - config.depth_offset, floor_z + config.floor_clearance)
    return Grasp(
        position=pos, yaw=yaw, width=width, quality=float(quality), object_id=rect.object_id, pixel=(r, c)
    )
