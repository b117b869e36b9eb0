"""Pictures of the MuJoCo cell: a view of the settled scene and key-frame strips of a round.

With OpenGL (:class:`mujoco.Renderer`, EGL on headless Linux) pictures are rendered from a free camera
looking at the bin. Without it, a GL-free fallback ray-casts the scene (:func:`mujoco.mj_multiRay`) from
the same viewpoint and shades each pixel by its geom's colour times a Lambert term of the hit normal, so
:func:`render_scene` always works headless.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lgp_binpick.cell import CameraSpec
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.sim.camera import shade
from lgp_binpick.sim.scene import Scene

log = logging.getLogger(__name__)

@dataclass(frozen=True)
class View:
    """A viewpoint for pictures.

    Attributes:
        look_at: point the camera looks at [m].
        distance: distance from it [m].
        azimuth: horizontal angle of the viewing direction [deg] (MuJoCo convention: 180 looks along +x).
        elevation: vertical angle [deg] (negative looks down).
        fovy_deg: vertical field of view [deg].
        width, height: image size [px].
    """

    look_at: tuple[float, float, float]
    distance: float = 1.9
    azimuth: float = 200.0
    elevation: float = -40.0
    fovy_deg: float = 45.0
    width: int = 480
    height: int = 360

    def camera_spec(self) -> CameraSpec:
        """The same viewpoint as a pinhole :class:`CameraSpec` (for the ray-cast fallback)."""
        az, el = np.radians(self.azimuth), np.radians(self.elevation)
        forward = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        pos = np.asarray(self.look_at) - self.distance * forward
        return CameraSpec(
            tuple(pos),
            tuple(self.look_at),
            (0.0, 0.0, 1.0),
            self.width,
            self.height,
            self.fovy_deg,
            0.05,
            6.0,
        )


def default_view(scene: Scene, width: int = 480, height: int = 360) -> View:
    """A three-quarter view from in front of the arms, centred between the bin and the arm bases."""
    bases = np.array([a.base_xyz for a in scene.cell.arms])
    c = np.array([*(scene.cell.bin.center if scene.cell.bin is not None else scene.cell.table.center[:2]), 0.1])
    look = 0.6 * c + 0.4 * np.array([*bases[:, :2].mean(0), 0.25])
    span = float(np.ptp(bases[:, 1])) if len(bases) > 1 else 0.0
    return View(tuple(float(x) for x in look), 1.6 + 0.6 * span, 200.0, -35.0, 45.0, width, height)


def _gl_image(scene: Scene, view: View) -> np.ndarray:
    import mujoco

    from lgp_binpick.sim.camera import VISIBLE_GROUPS, _gl_renderer_probe

    _gl_renderer_probe()
    r = mujoco.Renderer(scene.model, view.height, view.width)
    try:
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = view.look_at
        cam.distance = view.distance
        cam.azimuth = view.azimuth
        cam.elevation = view.elevation
        opt = mujoco.MjvOption()
        opt.geomgroup[:] = VISIBLE_GROUPS
        r.update_scene(scene.data, camera=cam, scene_option=opt)
        return r.render().copy()
    finally:
        r.close()


def _ray_image(scene: Scene, view: View) -> np.ndarray:
    from lgp_binpick.sim.camera import RayCamera

    cam = view.camera_spec()
    rc = RayCamera(scene, cam)
    return shade(scene, rc.cast(normals=True), cam)


def render_scene(scene: Scene, view: View | None = None, method: str = "auto") -> np.ndarray:
    """A picture (H, W, 3) uint8 of the scene's current state.

    Args:
        scene: the MuJoCo cell.
        view: viewpoint; :func:`default_view` by default.
        method: ``"gl"``, ``"raycast"`` or ``"auto"`` (OpenGL when available, else ray casting).
    """
    if method not in ("gl", "raycast", "auto"):
        raise InvalidInputError(f"unknown render method {method!r}; valid: gl, raycast, auto")
    view = view or default_view(scene)
    scene.forward()
    if method in ("gl", "auto"):
        try:
            return _gl_image(scene, view)
        except Exception as exc:  # noqa: BLE001
            if method == "gl":
                raise
            log.info("OpenGL rendering failed (%s); using the ray-cast fallback", exc)
    return _ray_image(scene, view)


def write_png(path: str | Path, image: np.ndarray) -> Path:
    """Write an RGB uint8 image as PNG (parent folders created)."""
    import imageio.v3 as iio

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(p, np.asarray(image, dtype=np.uint8))
    return p


def frame_strip(frames: list[np.ndarray], columns: int = 4, pad: int = 4) -> np.ndarray:
    """Key frames tiled into one image, ``columns`` per row, separated by ``pad`` [px] of white."""
    if not frames:
        raise InvalidInputError("no frames to tile")
    h, w = frames[0].shape[:2]
    rows = (len(frames) + columns - 1) // columns
    cols = min(columns, len(frames))
    out = np.full((rows * h + (rows - 1) * pad, cols * w + (cols - 1) * pad, 3), 255, np.uint8)
    for i, f in enumerate(frames):
        r, c = divmod(i, columns)
        out[r * (h + pad) : r * (h + pad) + h, c * (w + pad) : c * (w + pad) + w] = f[:h, :w]
    return out


def frame_renderer(scene: Scene, view: View | None = None, width: int = 320, height: int = 240):
    """A callable that returns a picture (H, W, 3) of the scene's current state, reusing one renderer.

    OpenGL when available, otherwise the ray-cast fallback. Call ``.close()`` on it when done.
    """
    view = view or default_view(scene, width, height)
    try:
        import mujoco

        from lgp_binpick.sim.camera import VISIBLE_GROUPS, _gl_renderer_probe

        _gl_renderer_probe()
        r = mujoco.Renderer(scene.model, view.height, view.width)
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = view.look_at
        cam.distance, cam.azimuth, cam.elevation = view.distance, view.azimuth, view.elevation
        opt = mujoco.MjvOption()
        opt.geomgroup[:] = VISIBLE_GROUPS

        class _GL:
            def __call__(self):
                r.update_scene(scene.data, camera=cam, scene_option=opt)
                return r.render().copy()

            def close(self):
                r.close()

        return _GL()
    except Exception as exc:  # noqa: BLE001
        log.info("key frames without OpenGL (%s): ray-cast fallback", exc)
        from lgp_binpick.sim.camera import RayCamera

        cam_spec = view.camera_spec()
        rc = RayCamera(scene, cam_spec)

        class _Ray:
            def __call__(self):
                return shade(scene, rc.cast(normals=True), cam_spec)

            def close(self):
                pass

        return _Ray()


def write_video(path: str | Path, frames: list[np.ndarray], fps: float = 10.0) -> Path:
    """Write RGB frames as an animated GIF (``.gif``, Pillow) or, with imageio-ffmpeg installed, ``.mp4``."""
    import imageio.v3 as iio

    if not frames:
        raise InvalidInputError("no frames to write")
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    if p.suffix.lower() == ".gif":
        iio.imwrite(p, np.stack(frames).astype(np.uint8), duration=1000.0 / fps, loop=0)
    else:
        iio.imwrite(p, np.stack(frames).astype(np.uint8), fps=fps)
    return p
