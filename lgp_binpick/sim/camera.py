"""The cell's overhead depth camera in MuJoCo.

Two ways to take a picture:

- **ray casting** (default, GL-free: works on any headless machine): one ray per pixel from the optical
  centre through the pixel centre (:func:`lgp_binpick.pinhole.ray_directions`), intersected with the scene
  by :func:`mujoco.mj_multiRay` (exact ray-primitive and ray-triangle tests, object visual meshes rather
  than their convex pieces). The depth of a pixel is the hit distance times the cosine between its ray and
  the optical axis (depth is the z coordinate in the OpenCV camera frame [m]); no hit gives NaN.
- **OpenGL** (:class:`mujoco.Renderer`, ``MUJOCO_GL=egl`` by default): the same camera, rendered; gives RGB
  too. Falls back to ray casting where no GL context can be made.

Pixel + depth -> world point: :func:`lgp_binpick.pinhole.backproject` (or :meth:`DepthImage.to_points`).
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

import mujoco
import numpy as np

from lgp_binpick.cell import CameraSpec
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.pinhole import DepthImage, ray_directions
from lgp_binpick.sim.scene import GROUP_MESH_VISUAL, GROUP_PARTS, GROUP_ROBOT_ENV, Scene

log = logging.getLogger(__name__)

#: geom groups the camera sees: robot and environment, stand-in parts, mesh visuals (not the convex pieces).
VISIBLE_GROUPS = np.zeros(6, dtype=np.uint8)
VISIBLE_GROUPS[[GROUP_ROBOT_ENV, GROUP_PARTS, GROUP_MESH_VISUAL]] = 1


@dataclass(frozen=True)
class RayHits:
    """Raw result of a ray-cast picture.

    Attributes:
        depth: (H, W) depth along the optical axis [m], NaN where nothing was hit.
        geom: (H, W) id of the geom each ray hit (-1 for none).
        normal: (H, W, 3) world surface normal at the hit (zeros where nothing was hit).
    """

    depth: np.ndarray
    geom: np.ndarray
    normal: np.ndarray


class RayCamera:
    """A GL-free pinhole camera on a :class:`Scene` (precomputes its rays; call it for each picture).

    Args:
        scene: the MuJoCo cell.
        camera: intrinsics and pose; the cell's overhead camera by default.
        groups: which geom groups are visible (6 flags).
    """

    def __init__(self, scene: Scene, camera: CameraSpec | None = None, groups: np.ndarray | None = None):
        self.scene = scene
        if camera is None:
            scene.cell.require("camera", "the depth camera")
        self.camera = camera or scene.cell.camera
        self.groups = (
            VISIBLE_GROUPS.copy() if groups is None else np.asarray(groups, dtype=np.uint8).reshape(6)
        )
        dirs = ray_directions(self.camera)  # (H, W, 3) unit, world frame
        self._dirs = np.ascontiguousarray(dirs.reshape(-1, 3), dtype=np.float64)
        self._cos = (self._dirs @ self.camera.T_world_camera[:3, 2]).reshape(
            self.camera.height, self.camera.width
        )
        self._origin = np.ascontiguousarray(self.camera.T_world_camera[:3, 3], dtype=np.float64)
        n = self._dirs.shape[0]
        self._geomid = np.zeros(n, dtype=np.int32)
        self._dist = np.zeros(n, dtype=np.float64)
        self._normal = np.zeros((n, 3), dtype=np.float64)

    def cast(self, normals: bool = False) -> RayHits:
        """Cast every pixel's ray in the scene's current state (``mj_forward`` must be up to date)."""
        n = self._dirs.shape[0]
        mujoco.mj_multiRay(
            self.scene.model,
            self.scene.data,
            self._origin,
            self._dirs.ravel(),
            self.groups,
            1,
            -1,
            self._geomid,
            self._dist,
            self._normal.ravel() if normals else None,
            n,
            self.camera.far,
        )
        h, w = self.camera.height, self.camera.width
        dist = self._dist.reshape(h, w)
        geom = self._geomid.reshape(h, w).copy()
        depth = dist * self._cos
        miss = (geom < 0) | (dist < 0) | (depth < self.camera.near) | (depth > self.camera.far)
        depth = np.where(miss, np.nan, depth).astype(np.float32)
        geom[miss] = -1
        normal = self._normal.reshape(h, w, 3).copy() if normals else np.zeros((h, w, 3))
        normal[miss] = 0.0
        return RayHits(depth, geom, normal)

    def depth_image(self) -> DepthImage:
        """The depth image [m] of the scene's current state."""
        return DepthImage(self.cast().depth, self.camera)


def gl_available() -> bool:
    """Whether an offscreen OpenGL context can be made (tries ``MUJOCO_GL``, default ``egl``)."""
    try:
        _gl_renderer_probe()
        return True
    except Exception as exc:  # noqa: BLE001 - any GL failure means "not available"
        log.info("OpenGL rendering not available: %s", exc)
        return False


_GL_OK: bool | None = None


def _gl_renderer_probe() -> None:
    global _GL_OK
    if _GL_OK is False:
        raise RuntimeError("OpenGL context creation failed before")
    if _GL_OK:
        return
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        m = mujoco.MjModel.from_xml_string(
            "<mujoco><worldbody><geom type='sphere' size='.1'/></worldbody></mujoco>"
        )
        r = mujoco.Renderer(m, 8, 8)
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        r.update_scene(d)
        r.render()
        r.close()
        _GL_OK = True
    except Exception:
        _GL_OK = False
        raise


class GLCamera:
    """The overhead camera rendered with OpenGL (:class:`mujoco.Renderer`): depth [m] and RGB.

    Raises:
        RuntimeError: when no OpenGL context can be made (check :func:`gl_available` first).
    """

    def __init__(self, scene: Scene, width: int | None = None, height: int | None = None):
        _gl_renderer_probe()
        self.scene = scene
        scene.cell.require("camera", "the rendered camera")
        self.camera = scene.cell.camera
        self.width = width or self.camera.width
        self.height = height or self.camera.height
        self._renderer = mujoco.Renderer(scene.model, self.height, self.width)
        self._opt = mujoco.MjvOption()
        self._opt.geomgroup[:] = VISIBLE_GROUPS
        self._opt.sitegroup[:] = 1

    def rgb(self, camera: str | mujoco.MjvCamera = "overhead", sites: bool = True) -> np.ndarray:
        """RGB image (H, W, 3) uint8 from the named model camera or a free :class:`mujoco.MjvCamera`."""
        self._opt.sitegroup[:] = 1 if sites else 0
        self._renderer.disable_depth_rendering()
        self._renderer.update_scene(self.scene.data, camera=camera, scene_option=self._opt)
        return self._renderer.render().copy()

    def depth(self) -> np.ndarray:
        """Depth image (H, W) along the optical axis [m] of the overhead camera (NaN beyond ``far``)."""
        self._renderer.enable_depth_rendering()
        self._renderer.update_scene(self.scene.data, camera="overhead", scene_option=self._opt)
        d = self._renderer.render().astype(np.float32)
        self._renderer.disable_depth_rendering()
        d[(d <= self.camera.near) | (d >= self.camera.far * 0.999)] = np.nan
        return d

    def depth_image(self, rgb: bool = True) -> DepthImage:
        if (self.width, self.height) != (self.camera.width, self.camera.height):
            raise InvalidInputError("a DepthImage needs the camera's own resolution")
        return DepthImage(self.depth(), self.camera, self.rgb(sites=False) if rgb else None)

    def close(self) -> None:
        self._renderer.close()


def depth_image(scene: Scene, method: str = "raycast", rgb: bool = False) -> DepthImage:
    """The overhead camera's depth image [m] of the scene's current state.

    Args:
        scene: the MuJoCo cell.
        method: ``"raycast"`` (GL-free, default), ``"gl"`` (OpenGL; raises without a GL context) or
            ``"auto"`` (OpenGL when available, else ray casting).
        rgb: also an RGB image (OpenGL, or ray-cast shading without GL).
    """
    if method not in ("raycast", "gl", "auto"):
        raise InvalidInputError(f"unknown camera method {method!r}; valid: raycast, gl, auto")
    scene.forward()
    if method == "gl" or (method == "auto" and gl_available()):
        cam = GLCamera(scene)
        try:
            return cam.depth_image(rgb=rgb)
        finally:
            cam.close()
    rc = RayCamera(scene)
    if not rgb:
        return rc.depth_image()
    hits = rc.cast(normals=True)
    return DepthImage(hits.depth, rc.camera, shade(scene, hits, rc.camera))


#: direction towards the light of the ray-cast pictures (:func:`shade`), unit, world frame
LIGHT_DIR = np.array([0.3, 0.2, 1.0]) / np.linalg.norm([0.3, 0.2, 1.0])


def _geom_colours(scene: Scene) -> np.ndarray:
    m = scene.model
    rgba = m.geom_rgba.copy()
    for g in range(m.ngeom):  # geoms that take their colour from a material
        if m.geom_matid[g] >= 0:
            rgba[g] = m.mat_rgba[m.geom_matid[g]]
    # robot links without colour: Franka white/grey
    default = np.all(np.isclose(rgba, [0.5, 0.5, 0.5, 1.0]), axis=1)
    rgba[default] = [0.85, 0.85, 0.88, 1.0]
    return rgba[:, :3]


def shade(scene: Scene, hits, camera: CameraSpec) -> np.ndarray:
    """RGB image (H, W, 3) uint8 from ray hits: geom colour times ``0.35 + 0.65 max(0, n . l)``."""
    colours = _geom_colours(scene)
    h, w = hits.geom.shape
    img = np.empty((h, w, 3))
    img[:] = [0.93, 0.95, 0.98]
    hit = hits.geom >= 0
    lam = np.clip(hits.normal @ LIGHT_DIR, 0.0, 1.0)
    col = colours[hits.geom[hit]]
    table = scene.env_geoms.get("table", -2)
    on_table = hits.geom[hit] == table
    if on_table.any():  # drop zones are sites (not hit by rays): tint the table where they lie
        from lgp_binpick.pinhole import backproject

        v, u = np.nonzero(hit)
        pts = backproject(camera, v[on_table], u[on_table], hits.depth[hit][on_table])
        tints = ([0.2, 0.7, 0.3], [0.3, 0.4, 0.8])
        for k, arm in enumerate(scene.cell.arms):
            if arm.drop_zone is None:
                continue
            inside = np.array([arm.drop_zone.contains(p[:2]) for p in pts], bool)
            idx = np.flatnonzero(on_table)[inside]
            col[idx] = 0.5 * col[idx] + 0.5 * np.asarray(tints[k % 2])
    img[hit] = col * (0.35 + 0.65 * lam[hit])[:, None]
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)
