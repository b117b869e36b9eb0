"""Synthetic training data: cluttered bins, their overhead depth images and GR-ConvNet labels.

One sample: a bin of the stand-in objects (:func:`lgp_binpick.problem.make_bin_problem`, a random number
of objects), dropped and settled in MuJoCo, seen by the cell's overhead depth camera. The image source is
one function (:data:`IMAGE_SOURCES`, chosen by name): ``mujoco-raycast`` builds a MuJoCo model of the
table, bin and objects from the cell and problem specs, settles it, and casts one ray per pixel with
``mj_multiRay`` (GL-free, exact for the primitives, and it tells which object each pixel sees).

Labels: each object's analytic top-down antipodal grasps (``ObjectSpec.grasps``, every 10 mm along its
grasp segments) become grasp rectangles (opening = object width + 2 x ``clearance``, jaw = half the
opening). A grasp is kept only when (1) the object lies flat enough (tilt <= 35 deg), (2) the ray
through the grasp centre hits that same object (not occluded), and (3) where the two fingers come down
(half the opening either side, along the closing direction), the seen surface is no higher than the
grasp point (no collision with what lies around), and (4) with ``hand_check`` (the default), the Franka
hand coming straight down to the grasp, open, does not stop on the seen surface before its pads cover the
object (:func:`~lgp_binpick.perception.postprocess.gripper_collision` on the image's surface heights, the
same hand model and test the detector ranks its grasps by): a neighbour under a finger pad or a finger
body, a bin wall under the hand. Test (3) alone misses these; without (4) the labels include grasps the
hand cannot execute. The oracle (:mod:`lgp_binpick.perception.oracle`) uses the same labels.

Augmentation (at training time, :func:`augment`): Gaussian depth noise, pixel dropout (set missing,
then filled as at inference), and random 90-degree rotations and flips with the labels moved along.
Shards: compressed ``.npz`` files of up to ``shard_size`` samples: ``depth`` (N, S, S) float32 crops [m]
and ``rects`` (M, 7) rows (sample, row, col, angle [rad], width [px], length [px], object id).
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from lgp_binpick.cell import CellSpec, load_cell
from lgp_binpick.errors import InvalidInputError, ProblemError
from lgp_binpick.perception.labels import GraspRect
from lgp_binpick.perception.postprocess import (
    BinCrop,
    GripperShape,
    fill_missing,
    gripper_collision,
    surface_heights,
)
from lgp_binpick.pinhole import project, ray_directions
from lgp_binpick.problem import Problem, make_bin_problem

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DatasetConfig:
    """How synthetic bins are generated and labelled.

    Attributes:
        cell: cell name or path.
        input_size: network input side S [px].
        min_objects, max_objects: objects per bin (uniform).
        spread: standard deviation of the drop positions around the bin centre [m].
        clearance: finger clearance either side of the object in the labelled opening [m].
        finger_margin: how much higher than the grasp point the surface under a finger may be [m].
        settle_time: simulated settling time [s].
        image_source: name in :data:`IMAGE_SOURCES`.
        shard_size: samples per shard.
        hand_check: keep only grasps the hand reaches without stopping on the seen surface (test (4) of
            the module docstring; False gives the labels of the first shipped checkpoint).
    """

    cell: str = "panda_dual"
    input_size: int = 96
    min_objects: int = 3
    max_objects: int = 12
    spread: float = 0.09
    clearance: float = 0.01
    finger_margin: float = 0.005
    settle_time: float = 1.0
    image_source: str = "mujoco-raycast"
    shard_size: int = 200
    hand_check: bool = True

    def __post_init__(self):
        if not 1 <= self.min_objects <= self.max_objects:
            raise InvalidInputError(
                f"need 1 <= min_objects <= max_objects, got {self.min_objects}, {self.max_objects}"
            )
        if self.image_source not in IMAGE_SOURCES:
            raise InvalidInputError(
                f"unknown image source {self.image_source!r}; valid: {', '.join(IMAGE_SOURCES)}"
            )


# ------------------------------------------------------------------------------ MuJoCo raycast source


def _camera_xml(cam) -> str:
    """The cell camera as an MJCF camera (MuJoCo cameras look along -z with y up: x = x_cv, y = -y_cv)."""
    T = cam.T_world_camera
    x, y = T[:3, 0], -T[:3, 1]
    p = T[:3, 3]
    return (
        f'<camera name="overhead" pos="{p[0]} {p[1]} {p[2]}" fovy="{cam.fovy_deg}" '
        f'xyaxes="{x[0]} {x[1]} {x[2]} {y[0]} {y[1]} {y[2]}"/>'
    )


def _scene_xml(problem: Problem) -> str:
    """MJCF of the table, bin walls and the problem's stand-in objects (free bodies), from their specs."""
    from lgp_binpick.transforms import quat_wxyz_from_matrix

    cell = problem.cell
    t = cell.table
    parts = [
        '<mujoco model="bin"><option timestep="0.002" cone="elliptic" impratio="10"/>',
        '<default><geom friction="0.8 0.02 0.001" solref="0.005 1"/></default>',
        '<visual><headlight ambient="0.3 0.3 0.3" diffuse="0.3 0.3 0.3"/></visual><worldbody>',
        '<light pos="0.5 0 2" dir="0 0 -1" directional="true" diffuse="0.4 0.4 0.4"/>',
        _camera_xml(cell.camera),
        f'<geom name="table" type="box" pos="{t.center[0]} {t.center[1]} {t.center[2]}" size="{t.size[0] / 2} {t.size[1] / 2} {t.size[2] / 2}" rgba="0.55 0.5 0.45 1"/>',
    ]
    for name, w in cell.bin.walls(cell.table_top).items():
        c, s = w.center, w.size
        parts.append(
            f'<geom name="{name}" type="box" pos="{c[0]} {c[1]} {c[2]}" size="{s[0] / 2} {s[1] / 2} {s[2] / 2}" rgba="0.3 0.45 0.6 1"/>'
        )
    for o in problem.objects:
        spec = problem.spec(o)
        if spec.is_mesh:
            raise InvalidInputError(
                f"the raycast image source renders primitive stand-ins only; {spec.name} is a mesh"
            )
        T = o.T_world_object
        q = quat_wxyz_from_matrix(T[:3, :3])
        parts.append(
            f'<body name="obj{o.id}" pos="{T[0, 3]} {T[1, 3]} {T[2, 3]}" quat="{q[0]} {q[1]} {q[2]} {q[3]}"><freejoint/>'
        )
        m = spec.mass / len(spec.primitives)
        for k, p in enumerate(spec.primitives):
            qp = quat_wxyz_from_matrix(p.T_object_part[:3, :3])
            pos = p.T_object_part[:3, 3]
            if p.kind == "box":
                size = " ".join(str(v / 2) for v in p.size)
            elif p.kind in ("cylinder", "capsule"):
                size = f"{p.size[0]} {p.size[1] / 2}"
            else:
                size = f"{p.size[0]}"
            parts.append(
                f'<geom name="obj{o.id}_{k}" type="{p.kind}" size="{size}" pos="{pos[0]} {pos[1]} {pos[2]}" '
                f'quat="{qp[0]} {qp[1]} {qp[2]} {qp[3]}" mass="{m}" rgba="{" ".join(str(v) for v in spec.rgba)}"/>'
            )
        parts.append("</body>")
    parts.append("</worldbody></mujoco>")
    return "".join(parts)


@dataclass(frozen=True)
class RenderedBin:
    """A settled bin seen by the overhead camera.

    Attributes:
        problem: the problem with the settled object poses.
        depth: (H, W) depth [m], NaN where no ray hit (or outside the cast window).
        owner: (H, W) id of the object each pixel sees, -1 for the table, bin or nothing.
        rgb: (H, W, 3) uint8 colour image, or None when not asked for.
        rgb_source: "opengl" (MuJoCo's renderer), "flat" (geom colours of the ray hits, no lighting) or "".
    """

    problem: Problem
    depth: np.ndarray
    owner: np.ndarray
    rgb: np.ndarray | None = None
    rgb_source: str = ""


def _render_rgb_gl(model, data, cam) -> np.ndarray | None:
    """MuJoCo's OpenGL rendering of camera 'overhead', None where no OpenGL context can be made."""
    import mujoco

    try:
        r = mujoco.Renderer(model, cam.height, cam.width)
    except Exception as exc:  # no EGL/OSMesa/GLFW context on this machine
        log.info("no OpenGL rendering (%s); falling back to flat colours", exc)
        return None
    try:
        r.update_scene(data, camera="overhead")
        return r.render().copy()
    finally:
        r.close()


def settle_and_raycast(
    problem: Problem, settle_time: float = 1.0, window: BinCrop | None = None, rgb: bool = False
) -> RenderedBin:
    """Settle the problem's objects in MuJoCo and ray-cast the overhead camera (GL-free).

    With ``window``, only its pixels are cast (the rest stay NaN / -1). With ``rgb``, a colour image is
    rendered by MuJoCo with OpenGL where a context can be made, else taken flat from the hit geoms' colours.
    """
    for section in ("camera", "bin"):
        problem.cell.require(section, "perception's rendered bin (settle_and_raycast)")
    import mujoco

    model = mujoco.MjModel.from_xml_string(_scene_xml(problem))
    data = mujoco.MjData(model)
    n = int(round(settle_time / model.opt.timestep))
    for i in range(n):
        mujoco.mj_step(model, data)
        if i > 100 and i % 50 == 0 and np.abs(data.qvel).max() < 1e-3:
            break
    mujoco.mj_forward(model, data)
    if not np.all(np.isfinite(data.qpos)):
        from lgp_binpick.errors import SimulationError

        raise SimulationError("settling the bin gave a NaN state")
    poses = []
    for o in problem.objects:
        b = model.body(f"obj{o.id}").id
        T = np.eye(4)
        T[:3, :3] = data.xmat[b].reshape(3, 3)
        T[:3, 3] = data.xpos[b]
        poses.append(T)
    settled = problem.with_poses(poses)
    cam = problem.cell.camera
    dirs = ray_directions(cam)
    h, w = cam.height, cam.width
    sl = (
        (slice(None), slice(None))
        if window is None
        else (slice(window.row0, window.row0 + window.side), slice(window.col0, window.col0 + window.side))
    )
    d = np.ascontiguousarray(dirs[sl].reshape(-1, 3), dtype=np.float64)
    geomid = np.zeros(len(d), np.int32)
    dist = np.zeros(len(d), np.float64)
    origin = np.asarray(cam.T_world_camera[:3, 3], np.float64)
    mujoco.mj_multiRay(model, data, origin, d.ravel(), None, 1, -1, geomid, dist, None, len(d), cam.far)
    axis = cam.T_world_camera[:3, 2]
    z = dist * (d @ axis)
    z[(geomid < 0) | (dist < 0)] = np.nan
    owner_of_geom = np.full(model.ngeom, -1, int)
    for o in problem.objects:
        b = model.body(f"obj{o.id}").id
        owner_of_geom[model.geom_bodyid == b] = o.id
    own = np.where(geomid >= 0, owner_of_geom[np.maximum(geomid, 0)], -1)
    depth = np.full((h, w), np.nan, np.float32)
    owner = np.full((h, w), -1, int)
    depth[sl] = z.reshape(depth[sl].shape)
    owner[sl] = own.reshape(owner[sl].shape)
    image, source = None, ""
    if rgb:
        image = _render_rgb_gl(model, data, cam)
        source = "opengl"
        if image is None:
            cols = (np.clip(model.geom_rgba[:, :3], 0, 1) * 255).astype(np.uint8)
            flat = np.zeros((len(d), 3), np.uint8)
            hit = geomid >= 0
            flat[hit] = cols[geomid[hit]]
            image = np.zeros((h, w, 3), np.uint8)
            image[sl] = flat.reshape(image[sl].shape)
            source = "flat"
    return RenderedBin(settled, depth, owner, image, source)


#: name -> function(problem, settle_time, window, rgb) -> RenderedBin
IMAGE_SOURCES: dict[str, Callable] = {"mujoco-raycast": settle_and_raycast}


# ------------------------------------------------------------------------------------------- labels


def grasp_rects(
    problem: Problem, depth: np.ndarray, owner: np.ndarray, config: DatasetConfig = DatasetConfig()
) -> list[GraspRect]:
    """Visible, collision-free analytic grasps of the problem's objects as full-image rectangles [px].

    The tests (1)-(4) of the module docstring; ``depth`` [m] and ``owner`` are the full camera image
    (NaN: missing, filled from the nearest valid pixel for the finger and hand tests).
    """
    cam = problem.cell.camera
    h, w = depth.shape
    d = fill_missing(depth)
    rects = []
    T_wc = cam.T_world_camera
    hand = GripperShape(max_opening=problem.cell.gripper.max_opening) if config.hand_check else None
    heights = surface_heights(d, cam) if config.hand_check else None
    for o in problem.objects:
        spec = problem.spec(o)
        for g in spec.grasps(o.T_world_object, spacing=0.01, object_id=o.id):
            r, c, z = project(cam, g.position)
            ri, ci = int(round(float(r))), int(round(float(c)))
            if not (0 <= ri < h and 0 <= ci < w) or owner[ri, ci] != o.id:
                continue  # outside the image or occluded
            closing = np.array([math.cos(g.yaw), math.sin(g.yaw), 0.0])
            opening = g.width + 2 * config.clearance
            r2, c2, _ = project(cam, g.position + 0.01 * closing)
            dr, dc = float(r2 - r), float(c2 - c)
            px_per_m = math.hypot(dr, dc) / 0.01
            ok = True
            for sgn in (-1.0, 1.0):
                pf = g.position + sgn * 0.5 * opening * closing
                rf, cf, _ = project(cam, pf)
                rf, cf = int(round(float(rf))), int(round(float(cf)))
                if not (0 <= rf < h and 0 <= cf < w):
                    ok = False
                    break
                # world height of the surface seen under the finger
                zc = d[rf, cf]
                ray = np.array([(cf - cam.K[0, 2]) / cam.K[0, 0], (rf - cam.K[1, 2]) / cam.K[1, 1], 1.0]) * zc
                zf = (T_wc[:3, :3] @ ray + T_wc[:3, 3])[2]
                if zf > g.position[2] + config.finger_margin:
                    ok = False
                    break
            if not ok:
                continue
            if hand is not None and not gripper_collision(g, heights, cam, hand, problem.cell.table_top).free:
                continue  # the hand stops on a neighbour or a wall before its pads cover the object
            theta = (math.atan2(-dr, dc) + math.pi / 2) % math.pi - math.pi / 2
            wpx = opening * px_per_m
            rects.append(GraspRect(float(r), float(c), theta, wpx, 0.5 * wpx, o.id))
    return rects


# -------------------------------------------------------------------------------------- generation


@dataclass(frozen=True)
class Sample:
    """One labelled bin image in network-input coordinates.

    Attributes:
        depth: (S, S) depth crop [m] (missing pixels filled).
        rects: grasp rectangles in input pixels.
        problem: the settled bin.
    """

    depth: np.ndarray
    rects: tuple[GraspRect, ...]
    problem: Problem


def generate_sample(
    seed: int, config: DatasetConfig = DatasetConfig(), cell: CellSpec | None = None
) -> Sample:
    """One settled, rendered and labelled bin from ``seed``."""
    cell = cell or load_cell(config.cell)
    rng = np.random.default_rng(seed)
    n = int(rng.integers(config.min_objects, config.max_objects + 1))
    pseed = int(rng.integers(2**31))
    while True:
        try:
            problem = make_bin_problem("synthetic", cell, seed=pseed, n_objects=n, spread=config.spread)
            break
        except ProblemError:
            if n <= 1:
                raise
            n -= 1  # too crowded for this draw: one object fewer
    crop = BinCrop.around_bin(cell, config.input_size)
    rb = IMAGE_SOURCES[config.image_source](problem, config.settle_time, crop)
    rects = grasp_rects(rb.problem, rb.depth, rb.owner, config)
    depth_in = crop.apply(fill_missing(rb.depth))
    return Sample(depth_in, tuple(crop.rect_to_input(r) for r in rects), rb.problem)


def rect_rows(rects, sample_index: int) -> np.ndarray:
    return np.array(
        [
            [
                sample_index,
                r.row,
                r.col,
                r.angle,
                r.width,
                r.length,
                -1 if r.object_id is None else r.object_id,
            ]
            for r in rects
        ],
        dtype=np.float32,
    ).reshape(-1, 7)


def rows_to_rects(rows: np.ndarray) -> list[GraspRect]:
    return [
        GraspRect(
            float(r[1]), float(r[2]), float(r[3]), float(r[4]), float(r[5]), int(r[6]) if r[6] >= 0 else None
        )
        for r in rows
    ]


def write_dataset(
    out: str | Path, n_bins: int, seed: int, config: DatasetConfig = DatasetConfig(), progress: bool = True
) -> dict:
    """Generate ``n_bins`` samples (seeds ``seed``, ``seed + 1``...) into shards under ``out``.

    Returns the manifest written to ``out/manifest.json``.
    """
    from tqdm import tqdm

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cell = load_cell(config.cell)
    depths, rows, shards, n_rects = [], [], [], 0
    empty = 0

    def flush():
        if not depths:
            return
        name = f"shard_{len(shards):04d}.npz"
        np.savez_compressed(
            out / name,
            depth=np.stack(depths).astype(np.float32),
            rects=np.concatenate(rows) if rows else np.zeros((0, 7), np.float32),
        )
        shards.append(name)
        depths.clear()
        rows.clear()

    for i in tqdm(range(n_bins), desc="bins", disable=not progress, unit="bin"):
        s = generate_sample(seed + i, config, cell)
        rows.append(rect_rows(s.rects, len(depths)))
        depths.append(s.depth)
        n_rects += len(s.rects)
        empty += len(s.rects) == 0
        if len(depths) == config.shard_size:
            flush()
    flush()
    manifest = {
        "bins": n_bins,
        "seed": seed,
        "config": asdict(config),
        "shards": shards,
        "rects": n_rects,
        "bins_without_grasps": empty,
    }
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2))
    return manifest


def load_dataset(folder: str | Path) -> tuple[np.ndarray, list[list[GraspRect]], dict]:
    """All samples of a dataset folder: depth crops (N, S, S) [m], per-sample rectangles, manifest."""
    folder = Path(folder)
    mf = folder / "manifest.json"
    if not mf.is_file():
        raise InvalidInputError(
            f"{folder} is not a dataset folder (no manifest.json); make one with `lgp-binpick dataset`"
        )
    manifest = json.loads(mf.read_text())
    depths, rects = [], []
    for name in manifest["shards"]:
        z = np.load(folder / name)
        d, rows = z["depth"], z["rects"]
        for k in range(len(d)):
            rects.append(rows_to_rects(rows[rows[:, 0] == k]))
        depths.append(d)
    return np.concatenate(depths), rects, manifest


# ------------------------------------------------------------------------------------ augmentation


def transform_rects(rects: list[GraspRect], size: int, k: int, flip: bool) -> list[GraspRect]:
    """Rectangles after ``np.rot90(img, k)`` (anticlockwise) and then, if ``flip``, ``img[:, ::-1]``."""
    out = []
    n = size - 1
    for r in rects:
        row, col, a = r.row, r.col, r.angle
        for _ in range(k % 4):
            row, col = n - col, row  # rot90 anticlockwise: (r, c) -> (n - c, r)
            a = a + math.pi / 2
        if flip:
            col = n - col
            a = math.pi - a
        a = (a + math.pi / 2) % math.pi - math.pi / 2
        out.append(GraspRect(row, col, a, r.width, r.length, r.object_id))
    return out


@dataclass(frozen=True)
class AugmentConfig:
    """Training-time augmentation.

    Attributes:
        noise_std: Gaussian depth noise [m].
        dropout: fraction of pixels made missing (then filled).
        dropout_blobs: number of missing blobs (3x3 to 7x7 px) per image.
        rotate: random 90-degree rotations and flips.
    """

    noise_std: float = 0.002
    dropout: float = 0.01
    dropout_blobs: int = 3
    rotate: bool = True


def augment(
    depth: np.ndarray,
    rects: list[GraspRect],
    rng: np.random.Generator,
    config: AugmentConfig = AugmentConfig(),
) -> tuple[np.ndarray, list[GraspRect]]:
    """One augmented copy of a sample (depth [m] and its rectangles)."""
    d = depth.astype(np.float32).copy()
    s = d.shape[0]
    d += rng.normal(0.0, config.noise_std, d.shape).astype(np.float32)
    miss = rng.random(d.shape) < config.dropout
    for _ in range(config.dropout_blobs):
        r, c, k = int(rng.integers(s)), int(rng.integers(s)), int(rng.integers(1, 4))
        miss[max(r - k, 0) : r + k + 1, max(c - k, 0) : c + k + 1] = True
    d[miss] = np.nan
    d = fill_missing(d)
    if config.rotate:
        k, flip = int(rng.integers(4)), bool(rng.integers(2))
        d = np.rot90(d, k)
        if flip:
            d = d[:, ::-1]
        rects = transform_rects(rects, s, k, flip)
    return np.ascontiguousarray(d), rects
