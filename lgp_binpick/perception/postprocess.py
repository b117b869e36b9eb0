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

Reproducible grasps: the smoothed quality is rounded to steps of ``quality_step`` before the peaks are found
and ranked, peaks of equal rounded quality rank by position (row, then column), and each grasp's angle and
width are rounded to ``angle_step`` and ``width_step``, so that the last-bit differences between two
kernels, thread counts or CPUs (fp32 sums taken in another order, about 1e-6) change neither which grasps
are found, nor their order, nor their values, unless a value falls within that much of a step's boundary.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from lgp_binpick.cell import CameraSpec, CellSpec
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.perception.labels import GraspMaps, GraspRect
from lgp_binpick.pinhole import backproject, project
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

    @staticmethod
    def _rim_pixels(cell: CellSpec, margin: float) -> tuple[np.ndarray, np.ndarray]:
        """Image (rows, cols) [px] of the bin's inner rim grown by ``margin`` [m], at the floor and at the top
        of the walls."""
        cx, cy = cell.bin.center
        lx, ly, h = cell.bin.inner_size
        pts = [[cx + sx * (lx / 2 + margin), cy + sy * (ly / 2 + margin), cell.table_top + z]
               for sx in (-1, 1) for sy in (-1, 1) for z in (0.0, h)]
        r, c, _ = project(cell.camera, np.array(pts))
        return r, c

    @classmethod
    def around_bin(cls, cell: CellSpec, size: int, margin: float = 0.02) -> BinCrop:
        """The smallest square window holding the bin's inner rim (plus ``margin`` [m]), inside the image."""
        for section in ("camera", "bin"):
            cell.require(section, "the grasp detector's window onto the bin")
        cam = cell.camera
        r, c = cls._rim_pixels(cell, margin)
        side = int(math.ceil(max(r.max() - r.min(), c.max() - c.min()))) + 1
        side = min(side, cam.height, cam.width)
        rc, cc = 0.5 * (r.max() + r.min()), 0.5 * (c.max() + c.min())
        row0 = int(round(rc - side / 2))
        col0 = int(round(cc - side / 2))
        row0 = min(max(row0, 0), cam.height - side)
        col0 = min(max(col0, 0), cam.width - side)
        return cls(row0, col0, side, size, (cam.height, cam.width))

    @classmethod
    def windows(cls, cell: CellSpec, size: int, window_m: float, margin: float = 0.02,
                overlap: float = 0.25) -> tuple[BinCrop, ...]:
        """Windows that see the bin at the scale a network was trained at: squares of ``window_m`` [m] at the
        table around the bin's centre, as many as cover its inner rim (plus ``margin`` [m]), neighbours
        overlapping by at least ``overlap`` of a side, row by row. One window, :meth:`around_bin`'s, where
        that is at most 5 % wider than ``window_m`` (a bin of the size the network was trained on).

        Raises:
            InvalidInputError: ``window_m`` not positive or ``overlap`` outside [0, 0.9].
        """
        if not (math.isfinite(window_m) and window_m > 0):
            raise InvalidInputError(f"window_m must be a positive width [m], got {window_m!r}")
        if not 0.0 <= overlap <= 0.9:
            raise InvalidInputError(f"overlap must be in [0, 0.9] (a share of the window's side), got {overlap!r}")
        single = cls.around_bin(cell, size, margin)
        cam, b = cell.camera, cell.bin
        cx, cy = b.center
        z = cell.table_top
        r, c, _ = project(cam, np.array([[cx - window_m / 2, cy, z], [cx + window_m / 2, cy, z],
                                         [cx, cy - window_m / 2, z], [cx, cy + window_m / 2, z]]))
        side = int(round(max(math.hypot(r[1] - r[0], c[1] - c[0]), math.hypot(r[3] - r[2], c[3] - c[2]))))
        side = max(1, min(side, cam.height, cam.width))
        if single.side <= 1.05 * side:
            return (single,)
        pr, pc = cls._rim_pixels(cell, margin)

        def starts(lo: float, hi: float, limit: int) -> list[int]:
            extent = hi - lo
            if extent <= side:
                out = [0.5 * (lo + hi) - side / 2]
            else:
                n = 1 + math.ceil((extent - side) / (side * (1.0 - overlap)))
                out = list(np.linspace(lo, hi - side, n))
            return sorted({min(max(int(round(v)), 0), limit - side) for v in out})

        shape = (cam.height, cam.width)
        return tuple(cls(r0, c0, side, size, shape) for r0 in starts(pr.min(), pr.max(), cam.height)
                     for c0 in starts(pc.min(), pc.max(), cam.width))

    @property
    def center(self) -> tuple[float, float]:
        """(row, col) [px] of the window's centre in the full image."""
        return self.row0 + self.side / 2 - 0.5, self.col0 + self.side / 2 - 0.5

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
        quality_step: the smoothed quality is rounded to multiples of this before peak finding and ranking
            [-] (0: not rounded); a detection's quality is the rounded one.
        angle_step: a detection's angle is rounded to multiples of this [rad] (0: not rounded).
        width_step: a detection's width is rounded to multiples of this [input px] (0: not rounded).
    """

    k: int = 5
    min_distance: int = 4
    threshold: float = 0.2
    sigma_quality: float = 2.0
    sigma_angle: float = 2.0
    sigma_width: float = 1.0
    jaw_ratio: float = 0.5
    quality_step: float = 1e-3
    angle_step: float = 1e-3
    width_step: float = 0.01

    def __post_init__(self):
        if self.k < 1 or self.min_distance < 1:
            raise InvalidInputError(f"k and min_distance must be >= 1, got {self.k}, {self.min_distance}")
        for name in ("quality_step", "angle_step", "width_step"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InvalidInputError(f"{name} must be a step >= 0 (0: no rounding), got {v!r}")


def quantise(x, step: float):
    """``x`` rounded to the nearest multiple of ``step`` (float64; ``step`` 0: ``x`` unchanged)."""
    if step == 0:
        return x
    return np.rint(np.asarray(x, np.float64) / step) * step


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
    least ``min_distance`` apart (Chebyshev distance, like scikit-image's ``peak_local_max``). Maxima of equal
    quality rank by position (row, then column), and of a plateau the first in that order is kept."""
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
    q = quantise(s.quality, config.quality_step)
    half = maps.quality.shape[0] / 2.0
    out = []
    for r, c in peaks(q, config.k, config.min_distance, config.threshold):
        theta = float(quantise(0.5 * math.atan2(float(s.sin2[r, c]), float(s.cos2[r, c])), config.angle_step))
        w = float(quantise(max(float(s.width[r, c]) * half, 1.0), config.width_step))
        out.append(
            Detection(GraspRect(float(r), float(c), theta, w, max(config.jaw_ratio * w, 1.0)), float(q[r, c]))
        )
    return out


@dataclass(frozen=True)
class GraspPoseConfig:
    """How an image grasp becomes a TCP pose.

    Attributes:
        max_depth_offset: deepest the TCP goes below the seen surface [m].
        floor_clearance: lowest TCP height above the bin floor [m].
        depth_window: half-size of the window whose median depth is read at the peak [px].
        clearance: finger clearance either side of the object in the predicted opening [m] (the labels'
            opening is the object width plus twice this, see :class:`~lgp_binpick.perception.dataset.DatasetConfig`).
        min_width: smallest object width reported [m].
    """

    max_depth_offset: float = 0.02
    floor_clearance: float = 0.01
    depth_window: int = 1
    clearance: float = 0.01
    min_width: float = 0.005


def _height(camera: CameraSpec, d: np.ndarray, row: float, col: float, w: int) -> float:
    r = min(max(int(round(row)), 0), d.shape[0] - 1)
    c = min(max(int(round(col)), 0), d.shape[1] - 1)
    z = float(np.median(d[max(r - w, 0) : r + w + 1, max(c - w, 0) : c + w + 1]))
    return float(backproject(camera, row, col, z)[2])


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
    with the pinhole model: the top of the object, height z_top. Where the two fingers come down (either
    end of the opening) the image shows the support, height z_s (the higher of the two, at most z_top).
    The TCP goes to the middle of the seen slab, z = (z_top + z_s) / 2, but at most
    ``max_depth_offset`` below z_top and not below ``floor_z + floor_clearance``. Yaw is the world angle of
    the closing direction, from back-projecting a second pixel one step along it at the same depth; the
    width [m] is the opening [px] times depth / f, minus the two finger clearances.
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
    opening = rect.width * z / camera.fy
    width = max(opening - 2 * config.clearance, config.min_width)
    z_top = float(p[2])
    half = 0.5 * rect.width
    z_s = max(_height(camera, d, rect.row + s * half * dr, rect.col + s * half * dc, w) for s in (-1.0, 1.0))
    z_s = min(z_s, z_top)
    pos = np.array(p, float)
    pos[2] = max(0.5 * (z_top + z_s), z_top - config.max_depth_offset, floor_z + config.floor_clearance)
    return Grasp(
        position=pos, yaw=yaw, width=width, quality=float(quality), object_id=rect.object_id, pixel=(r, c)
    )


# ------------------------------------------------------------------------------ gripper collision test


@dataclass(frozen=True)
class GripperShape:
    """Top-down shape of the parallel-jaw hand for the depth-image collision test.

    Boxes in the TCP's frame, with ``c`` the closing direction (cos yaw, sin yaw, 0), ``a`` the horizontal
    axis across it, heights measured upwards from the TCP. The defaults are the Franka hand's collision
    geometry (the Panda URDF's finger pads and hand mesh, as loaded in MuJoCo; checked against it in
    ``tests/test_perception_postprocess.py``).

    Attributes:
        pad_below_tcp: how far the finger pads reach below the TCP [m].
        pad_half_width: half-size of a pad along ``a`` [m].
        pad_depth: thickness of a pad along ``c``, from its inner face outwards [m].
        finger_above_tcp: bottom of the wider finger bodies behind the pads, above the TCP [m].
        finger_half_width: their half-size along ``a`` [m].
        finger_reach: how far beyond a pad's inner face they extend along ``c`` [m].
        hand_above_tcp: bottom of the hand body above the TCP [m].
        hand_half_length: half-size of the hand along ``c`` [m].
        hand_half_width: half-size of the hand along ``a`` [m].
        open_margin: pre-grasp opening = grasp width + this [m] (as the executed pick rounds open).
        max_opening: largest pad distance [m].
        min_grip: least height of the object's side the pads must still cover where the hand stops [m].
        spacing: sampling step over each part's footprint [m].
    """

    pad_below_tcp: float = 0.0095
    pad_half_width: float = 0.0088
    pad_depth: float = 0.0152
    finger_above_tcp: float = 0.0047
    finger_half_width: float = 0.011
    finger_reach: float = 0.026
    hand_above_tcp: float = 0.0374
    hand_half_length: float = 0.104
    hand_half_width: float = 0.0316
    open_margin: float = 0.03
    max_opening: float = 0.08
    min_grip: float = 0.005
    spacing: float = 0.003

    def __post_init__(self):
        if self.spacing <= 0 or self.min_grip < 0 or self.max_opening <= 0:
            raise InvalidInputError(
                f"gripper shape needs spacing > 0, min_grip >= 0 and max_opening > 0, got {self}"
            )

    @property
    def max_width(self) -> float:
        """The widest grasp [m] whose pre-grasp opening (width + ``open_margin``) the hand still opens to."""
        return self.max_opening - self.open_margin

    def opening(self, width: float, opening: float | None = None) -> float:
        """Pad distance [m] of the hand coming down on a grasp of ``width`` [m]: ``opening`` where given
        (a grasp's own, :attr:`~lgp_binpick.types.Grasp.opening`), else ``width + open_margin``; at most
        ``max_opening``."""
        return min(self.max_opening, width + self.open_margin if opening is None else float(opening))

    def parts(self, width: float, opening: float | None = None) -> list[tuple[str, np.ndarray, float]]:
        """Footprint samples of each part for a grasp of ``width`` [m], the pads ``opening`` apart
        (:meth:`opening`).

        Returns:
            (name, (N, 2) sample points (c, a) in the TCP's horizontal frame [m], bottom height above the
            TCP [m]) per part.
        """
        half = 0.5 * self.opening(width, opening)

        def grid(c0, c1, a):
            cs = np.linspace(c0, c1, max(2, int(math.ceil((c1 - c0) / self.spacing)) + 1))
            as_ = np.linspace(-a, a, max(2, int(math.ceil(2 * a / self.spacing)) + 1))
            cc, aa = np.meshgrid(cs, as_)
            return np.stack([cc.ravel(), aa.ravel()], axis=1)

        out = []
        for sgn, side in ((1.0, "+"), (-1.0, "-")):
            pad = grid(half, half + self.pad_depth, self.pad_half_width) * [sgn, 1.0]
            finger = grid(half, half + self.finger_reach, self.finger_half_width) * [sgn, 1.0]
            out.append((f"pad{side}", pad, -self.pad_below_tcp))
            out.append((f"finger{side}", finger, self.finger_above_tcp))
        out.append(
            (
                "hand",
                grid(-self.hand_half_length, self.hand_half_length, self.hand_half_width),
                self.hand_above_tcp,
            )
        )
        return out


def surface_points(depth: np.ndarray, camera: CameraSpec) -> np.ndarray:
    """World point [m] of the surface each pixel of the (hole-filled) depth image [m] sees, (H, W, 3)."""
    d = fill_missing(depth)
    rows, cols = np.indices(d.shape)
    return backproject(camera, rows, cols, d)


def surface_heights(depth: np.ndarray, camera: CameraSpec) -> np.ndarray:
    """World height [m] of the surface each pixel of the (hole-filled) depth image [m] sees, (H, W)."""
    return surface_points(depth, camera)[..., 2]


@dataclass(frozen=True)
class GripperCheck:
    """Outcome of :func:`gripper_collision` for one grasp.

    Attributes:
        free: where the hand stops, the pads still cover at least ``min_grip`` of the object.
        part: the part that stops the hand above the grasp height ('' if none: ``pad+``, ``pad-``,
            ``finger+``, ``finger-``, ``hand``).
        z_stop: TCP height where the descending hand stops [m] (the grasp height if nothing is in the way).
        grip: height of the object's side between the pads there, ``z_top - (z_stop - pad_below_tcp)`` [m].
    """

    free: bool
    part: str
    z_stop: float
    grip: float


def gripper_collision(
    grasp: Grasp,
    heights: np.ndarray,
    camera: CameraSpec,
    shape: GripperShape = GripperShape(),
    floor_z: float = 0.0,
) -> GripperCheck:
    """Where the open hand, coming straight down to ``grasp``, stops on the surface seen in the depth image.

    The TCP heads for height z (at least ``floor_z + pad_below_tcp``, where the pads touch the floor).
    Part p of :class:`GripperShape` has its bottom h_p above the TCP and touches the seen surface s(x, y)
    (``heights``, see :func:`surface_heights`) under its footprint F_p when the TCP is at
    ``max_{F_p} s - h_p``; the hand stops at ``z_stop = max(z, max_p (max_{F_p} s - h_p))``. The pads
    then reach down to ``z_stop - pad_below_tcp`` and cover ``grip = z_top - (z_stop - pad_below_tcp)``
    of the object, z_top being the seen surface at the grasp point; the grasp is free when
    ``grip >= min_grip``. A neighbour under a pad, a bin wall under the hand or a wider part of the object
    itself under a finger all stop the hand. Footprint points outside the image are not tested.
    """
    c = np.array([math.cos(grasp.yaw), math.sin(grasp.yaw)])
    a = np.array([-c[1], c[0]])
    z_tcp = max(float(grasp.position[2]), floor_z + shape.pad_below_tcp)
    h, w = heights.shape

    def pixels(xy, z):
        r, col, _ = project(camera, np.concatenate([xy, np.full((len(xy), 1), z)], axis=1))
        r, col = np.round(r).astype(int), np.round(col).astype(int)
        inside = (r >= 0) & (r < h) & (col >= 0) & (col < w)
        return r[inside], col[inside]

    r0, c0 = pixels(grasp.position[None, :2], float(grasp.position[2]))
    z_top = float(heights[r0[0], c0[0]]) if len(r0) else float(grasp.position[2])
    z_stop, part = z_tcp, ""
    for name, pts, dz in shape.parts(grasp.width, grasp.opening):
        r, col = pixels(grasp.position[:2] + pts[:, :1] * c + pts[:, 1:] * a, z_tcp + dz)
        if len(r) == 0:
            continue
        stop = float(heights[r, col].max()) - dz
        if stop > z_stop:
            z_stop, part = stop, name
    grip = z_top - (z_stop - shape.pad_below_tcp)
    return GripperCheck(grip >= shape.min_grip, part, z_stop, grip)
