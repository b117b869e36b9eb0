"""Pinhole camera model of a cell's depth camera: projection and back-projection.

The geometry only, shared by perception and simulation; the simulated camera that renders depth images of
a MuJoCo scene is :mod:`lgp_binpick.sim.camera`.

Frames: the OpenCV camera frame (x right, y down, z along the optical axis), posed in the world by
``CameraSpec.T_world_camera``. Pixels are (row, col) = (v, u) with (0, 0) the top-left pixel's centre.
Depth is the z coordinate in the camera frame [m] (not the ray length).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lgp_binpick.cell import CameraSpec
from lgp_binpick.errors import InvalidInputError


@dataclass(frozen=True)
class DepthImage:
    """A depth image [m] with the camera that took it.

    Attributes:
        depth: (H, W) depth along the optical axis [m]; NaN marks missing data.
        camera: intrinsics and pose.
        rgb: optional (H, W, 3) uint8 colour image of the same view.
    """

    depth: np.ndarray
    camera: CameraSpec
    rgb: np.ndarray | None = None

    def __post_init__(self):
        d = np.asarray(self.depth, dtype=np.float32)
        if d.shape != (self.camera.height, self.camera.width):
            raise InvalidInputError(
                f"depth image has shape {d.shape}; the camera gives ({self.camera.height}, {self.camera.width})"
            )
        object.__setattr__(self, "depth", d)

    @property
    def K(self) -> np.ndarray:
        return self.camera.K

    def to_points(self) -> np.ndarray:
        """World points (H, W, 3) of every pixel [m] (NaN where depth is missing)."""
        h, w = self.depth.shape
        v, u = np.mgrid[0:h, 0:w]
        return backproject(self.camera, v.ravel(), u.ravel(), self.depth.ravel()).reshape(h, w, 3)


def backproject(camera: CameraSpec, row, col, depth) -> np.ndarray:
    """World point(s) [m] of pixel(s) (row, col) seen at ``depth`` [m] along the optical axis.

    Accepts scalars or arrays of equal shape; returns (..., 3).
    """
    row, col, depth = (np.asarray(x, dtype=float) for x in (row, col, depth))
    K = camera.K
    x = (col - K[0, 2]) / K[0, 0] * depth
    y = (row - K[1, 2]) / K[1, 1] * depth
    p_cam = np.stack([x, y, depth], axis=-1)
    T = camera.T_world_camera
    return p_cam @ T[:3, :3].T + T[:3, 3]


def project(camera: CameraSpec, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel coordinates (row, col) and depth [m] of world point(s) (..., 3)."""
    p = np.asarray(points, dtype=float)
    if p.shape[-1] != 3:
        raise InvalidInputError(f"points must have a last dimension of 3, got shape {p.shape}")
    T = camera.T_world_camera
    pc = (p - T[:3, 3]) @ T[:3, :3]
    K = camera.K
    z = pc[..., 2]
    col = K[0, 0] * pc[..., 0] / z + K[0, 2]
    row = K[1, 1] * pc[..., 1] / z + K[1, 2]
    return row, col, z


def ray_directions(camera: CameraSpec) -> np.ndarray:
    """Unit world-frame ray direction of every pixel (H, W, 3), and the z-component scale for depth."""
    h, w = camera.height, camera.width
    v, u = np.mgrid[0:h, 0:w]
    K = camera.K
    d = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, dtype=float)], axis=-1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return d @ camera.T_world_camera[:3, :3].T
