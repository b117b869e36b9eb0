"""The grasp detector: depth image in, world-frame grasps out.

``GraspDetector.detect(image)`` fills missing depth, crops the bin window, runs the network, decodes the
top-k peaks and back-projects them (see :mod:`lgp_binpick.perception.postprocess`). Two detectors:
``grconvnet`` (ours, depth only, the checkpoint shipped in ``lgp_binpick/data/`` or one the user trained)
and ``grconvnet-cornell`` (the authors' RGB-D weights from a path the user gives).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
import torch

from lgp_binpick.cell import CellSpec, load_cell
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.perception import check_torch_settings
from lgp_binpick.perception.grconvnet import GRConvNet, load_checkpoint, torch_threads
from lgp_binpick.perception.labels import GraspMaps, GraspRect
from lgp_binpick.perception.postprocess import (
    BinCrop,
    DecodeConfig,
    Detection,
    GraspPoseConfig,
    GripperShape,
    decode,
    fill_missing,
    gripper_collision,
    missing_mask,
    normalise_depth,
    surface_heights,
    to_world,
)
from lgp_binpick.pinhole import DepthImage
from lgp_binpick.types import Grasp

log = logging.getLogger(__name__)

#: file name of the shipped checkpoint under lgp_binpick/data/
SHIPPED_CHECKPOINT = "grconvnet_d_c16_s96.safetensors"


def shipped_checkpoint() -> Path:
    """Path of the checkpoint shipped with the package."""
    return Path(str(resources.files("lgp_binpick") / "data" / SHIPPED_CHECKPOINT))


def training_window_m(cell: str | CellSpec = "panda_dual", size: int = 96) -> float:
    """Width [m, at the table] of the image window a detector trained on ``cell``'s images sees: its bin
    window (:meth:`BinCrop.around_bin`) times the pixel's footprint on the table under its camera (looking
    straight down, as the shipped cells' do). The shipped checkpoint was trained on ``panda_dual``'s
    (``DatasetConfig.cell``): 166 px of the 240 px image, 0.50 m."""
    spec = load_cell(cell) if isinstance(cell, str) else cell
    cam = spec.camera
    crop = BinCrop.around_bin(spec, size)
    return float(crop.side * (cam.position[2] - spec.table_top) / cam.K[1, 1])


@dataclass(frozen=True)
class DetectionResult:
    """Grasps detected in one image.

    Attributes:
        grasps: world-frame grasps, best first.
        detections: the same in network-input pixels.
        maps: the raw network maps (S, S) of the first window (``GraspDetector.windows``); every window's
            are in ``info["window_maps"]``, and each grasp's window (its index) in ``info["window_of"]``.
        inference_s: network forward time [s]; total_s: the whole detection [s].
        missing_fraction: share of image pixels that were missing and filled.
    """

    grasps: tuple[Grasp, ...]
    detections: tuple[Detection, ...]
    maps: GraspMaps
    inference_s: float
    total_s: float
    missing_fraction: float = 0.0
    info: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return len(self.grasps) > 0


class GraspDetector:
    """GR-ConvNet grasp detection on a cell's overhead camera.

    Args:
        model: the network (eval mode is set here).
        cell: the cell whose camera and bin fix the crop.
        decode_config, pose_config: post-processing settings.
        name: detector name reported by the evaluation.
        crop: the image window fed to the network (default: the bin's, at the network's input size).
        window_m: the width [m at the table] of the window the network was trained at
            (:func:`training_window_m`; None: the bin's window whatever its size). A bin wider than that by
            more than 5 % (an area of the flat table) is seen through overlapping windows of that width
            (:meth:`BinCrop.windows`), one forward pass for all; each window keeps the grasps nearer its
            centre than any other's, and the best ``k`` of all are returned. ``crop`` is then the first.
        dtype: number format of the forward pass (:data:`~lgp_binpick.perception.DTYPES`): ``fp32``
            by default; ``bf16`` autocast only when asked for (faster on CPUs that compute bf16 natively,
            AVX512-BF16 or AMX; its quality maps differ from fp32's by up to about 0.04, so its grasps
            differ too). Never chosen from the CPU: before this option, CPUs with native bf16 ran bf16.
        threads: torch CPU threads of the forward pass [-]; set for each pass and the process's own count
            given back afterwards, so that neither the machine's cores nor ``OMP_NUM_THREADS`` decide it.
        prefer_top: clutter-aware ranking. Among the decoded grasps whose quality is within this margin
            of the best one, the one on the highest surface comes first (an object on top of the pile is
            the least likely to be pinned by others, the rule the oracle uses); 0 ranks by quality only.
        gripper: collision-aware ranking (None: off). Grasps whose open hand, coming straight down,
            would hit the surface seen in the depth image (a neighbour under a finger pad, the hand on a
            bin wall; :func:`~lgp_binpick.perception.postprocess.gripper_collision`) go after the free
            ones, in their order; ``info["gripper"]`` names the part that stops each grasp ('' if free).
    """

    def __init__(
        self,
        model: GRConvNet,
        cell: CellSpec,
        decode_config: DecodeConfig | None = None,
        pose_config: GraspPoseConfig | None = None,
        name: str = "grconvnet",
        crop: BinCrop | None = None,
        dtype: str = "fp32",
        threads: int = 1,
        prefer_top: float = 0.0,
        gripper: GripperShape | None = None,
        window_m: float | None = None,
    ):
        check_torch_settings(threads, dtype)
        self.dtype = dtype
        self.threads = threads
        if prefer_top < 0:
            raise InvalidInputError(f"prefer_top must be >= 0, got {prefer_top}")
        self.prefer_top = prefer_top
        self.gripper = gripper
        self.model = model.eval()
        self.cell = cell
        self.decode_config = decode_config or DecodeConfig()
        self.pose_config = pose_config or GraspPoseConfig()
        self.name = name
        self.rgb = model.config.input_channels == 4
        if crop is not None or window_m is None:
            self.windows = (crop or BinCrop.around_bin(cell, model.config.input_size),)
        else:
            self.windows = BinCrop.windows(cell, model.config.input_size, window_m)
        self.crop = self.windows[0]
        if self.crop.size != model.config.input_size:
            raise InvalidInputError(
                f"crop size {self.crop.size} != network input size {model.config.input_size}"
            )

    @classmethod
    def from_checkpoint(cls, cell: CellSpec, path: str | Path | None = None, **kw) -> GraspDetector:
        """Our depth-only detector from a checkpoint (the shipped one by default), at the window width it was
        trained at (its record's ``window_m``, written by ``train-grasp``; the shipped checkpoint's record
        predates the field, its window is :func:`training_window_m` of ``panda_dual``) unless ``window_m`` is
        given; a checkpoint that records none sees each bin through one window of the bin's size."""
        shipped = path is None or Path(path).resolve() == shipped_checkpoint().resolve()
        path = path or shipped_checkpoint()
        model, extra = load_checkpoint(path)
        if model.config.input_channels != 1 or not extra:
            raise InvalidInputError(
                f"{path} is not a checkpoint of our depth-only detector (input channels "
                f"{model.config.input_channels}, {'no' if not extra else 'a'} training record); for the authors' "
                "RGB-D weights use GraspDetector.cornell / --detector grconvnet-cornell --weights PATH"
            )
        if "window_m" not in kw:
            kw["window_m"] = extra.get("window_m", training_window_m("panda_dual") if shipped else None)
            if kw["window_m"] is None:
                log.info("%s records no training window: the detector sees each bin through one window", path)
        return cls(model, cell, **kw)

    @classmethod
    def cornell(cls, cell: CellSpec, weights: str | Path, **kw) -> GraspDetector:
        """The authors' Cornell RGB-D GR-ConvNet from ``weights`` (224 x 224 native-resolution crop)."""
        from lgp_binpick.perception.cornell import CORNELL_INPUT_SIZE, load_cornell

        model = load_cornell(weights)
        full = BinCrop.around_bin(cell, CORNELL_INPUT_SIZE)
        # native resolution: a 224 px window centred on the bin window (no resizing)
        side = min(CORNELL_INPUT_SIZE, cell.camera.height, cell.camera.width)
        if side != CORNELL_INPUT_SIZE:
            raise InvalidInputError(
                f"the camera image ({cell.camera.height}x{cell.camera.width}) is smaller than 224 px"
            )
        rc, cc = full.row0 + full.side / 2, full.col0 + full.side / 2
        row0 = int(min(max(round(rc - side / 2), 0), cell.camera.height - side))
        col0 = int(min(max(round(cc - side / 2), 0), cell.camera.width - side))
        crop = BinCrop(row0, col0, side, side, (cell.camera.height, cell.camera.width))
        kw.setdefault("name", "grconvnet-cornell")
        return cls(model, cell, crop=crop, **kw)

    def warmup(self) -> None:
        """One forward pass on zeros (the first call pays torch's one-off set-up; keep it out of timings)."""
        s = self.model.config.input_size
        self._forward(torch.zeros(1, self.model.config.input_channels, s, s))

    def input_tensor(self, image: DepthImage) -> tuple[torch.Tensor, np.ndarray]:
        """Network input (1, N_in, S, S) of the first window and the hole-filled full depth image [m]."""
        filled = self._filled_depth(image)
        return torch.from_numpy(self._window_input(self.crop, filled, image)[None]), filled

    def _filled_depth(self, image: DepthImage) -> np.ndarray:
        """The image's depth [m] with missing pixels filled, after checking its size against the camera's."""
        if image.depth.shape != self.crop.image_shape:
            raise InvalidInputError(
                f"depth image has shape {image.depth.shape}; this detector needs {self.crop.image_shape}"
            )
        return fill_missing(image.depth)

    def _window_input(self, window: BinCrop, filled: np.ndarray, image: DepthImage) -> np.ndarray:
        """Network input (N_in, S, S) of one window: normalised depth, and the centred RGB for RGB-D models."""
        d = normalise_depth(window.apply(filled))
        if not self.rgb:
            return d[None]
        if image.rgb is None:
            raise InvalidInputError(
                f"detector {self.name!r} needs an RGB image (RGB-D input); the image has none"
            )
        c = window.apply(image.rgb).astype(np.float32) / 255.0
        c -= c.mean()
        return np.concatenate([d[None], np.moveaxis(c, -1, 0)], axis=0).astype(np.float32)

    def predict_maps(self, x: torch.Tensor) -> tuple[GraspMaps, float]:
        """Raw maps of the first input of ``x`` (N, N_in, S, S) and the forward time [s]."""
        maps, dt = self._forward(x)
        return maps[0], dt

    def _forward(self, x: torch.Tensor) -> tuple[list[GraspMaps], float]:
        """Raw maps of every input of ``x`` (N, N_in, S, S), and the forward time [s] of the batch (on
        ``threads`` threads, in ``dtype``)."""
        with torch_threads(self.threads), torch.inference_mode(), torch.autocast(
                "cpu", dtype=torch.bfloat16, enabled=self.dtype == "bf16"):
            t0 = time.perf_counter()
            out = self.model(x)
            dt = time.perf_counter() - t0
        return [GraspMaps(*(o[i, 0].float().numpy() for o in out)) for i in range(x.shape[0])], dt

    def _detect_windows(self, image: DepthImage, cfg: DecodeConfig):
        """Detections of every window (one batched forward pass), each window keeping those nearer its centre
        than any other window's, the best ``cfg.k`` of all: (detections in their window's input pixels,
        their image rectangles, their windows, all windows' maps, forward time [s], the filled depth). With
        one window: its decoded detections, in their order."""
        filled = self._filled_depth(image)
        x = np.stack([self._window_input(w, filled, image) for w in self.windows])
        all_maps, dt = self._forward(torch.from_numpy(x))
        centres = np.array([w.center for w in self.windows])
        found = []  # (-quality, window, rank, detection, image rectangle)
        for i, (w, maps) in enumerate(zip(self.windows, all_maps, strict=True)):
            for rank, det in enumerate(decode(maps, cfg)):
                rect = w.rect_to_image(det.rect)
                if int(np.argmin(np.hypot(centres[:, 0] - rect.row, centres[:, 1] - rect.col))) == i:
                    found.append((-det.quality, i, rank, det, rect))
        found.sort(key=lambda f: f[:3])
        found = found[: cfg.k]
        return [f[3] for f in found], [f[4] for f in found], [f[1] for f in found], all_maps, dt, filled

    def detect(
        self, image: DepthImage, k: int | None = None, owner: np.ndarray | None = None
    ) -> DetectionResult:
        """Top-k world grasps in ``image`` (``k`` defaults to the decode config's).

        ``owner`` (H, W), when known (simulation), gives the id of the object each pixel sees (-1: none);
        each grasp then carries the id of the object it falls on.
        """
        t0 = time.perf_counter()
        miss = float(missing_mask(image.depth).mean())
        cfg = self.decode_config if k is None else DecodeConfig(**{**self.decode_config.__dict__, "k": k})
        dets, rects, wins, all_maps, dt, filled = self._detect_windows(image, cfg)
        info = {"windows": self.windows, "window_maps": tuple(all_maps)}
        grasps = []
        for det, rect in zip(dets, rects, strict=True):
            if owner is not None:
                r, c = int(round(rect.row)), int(round(rect.col))
                oid = int(owner[min(max(r, 0), owner.shape[0] - 1), min(max(c, 0), owner.shape[1] - 1)])
                rect = GraspRect(
                    rect.row, rect.col, rect.angle, rect.width, rect.length, oid if oid >= 0 else None
                )
            grasps.append(
                to_world(rect, filled, image.camera, det.quality, self.cell.table_top, self.pose_config)
            )
        if self.prefer_top > 0 and grasps:
            best = max(g.quality for g in grasps)
            order = sorted(
                range(len(grasps)),
                key=lambda i: (
                    grasps[i].quality < best - self.prefer_top,
                    -grasps[i].position[2],
                    -grasps[i].quality,
                ),
            )
            grasps, dets, wins = [grasps[i] for i in order], [dets[i] for i in order], [wins[i] for i in order]
        if self.gripper is not None and grasps:
            heights = surface_heights(filled, image.camera)
            checks = [
                gripper_collision(g, heights, image.camera, self.gripper, self.cell.table_top) for g in grasps
            ]
            order = sorted(range(len(grasps)), key=lambda i: not checks[i].free)
            grasps, dets, wins = [grasps[i] for i in order], [dets[i] for i in order], [wins[i] for i in order]
            info["gripper"] = [checks[i].part if not checks[i].free else "" for i in order]
        info["window_of"] = wins
        return DetectionResult(tuple(grasps), tuple(dets), all_maps[0], dt, time.perf_counter() - t0, miss, info)
