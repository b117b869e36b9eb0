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

from lgp_binpick.camera import DepthImage
from lgp_binpick.cell import CellSpec
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.perception.grconvnet import GRConvNet, load_checkpoint
from lgp_binpick.perception.labels import GraspMaps, GraspRect
from lgp_binpick.perception.postprocess import (
    BinCrop,
    DecodeConfig,
    Detection,
    GraspPoseConfig,
    decode,
    fill_missing,
    missing_mask,
    normalise_depth,
    to_world,
)
from lgp_binpick.types import Grasp

log = logging.getLogger(__name__)

#: file name of the shipped checkpoint under lgp_binpick/data/
SHIPPED_CHECKPOINT = "grconvnet_d_c16_s96.safetensors"


def shipped_checkpoint() -> Path:
    """Path of the checkpoint shipped with the package."""
    return Path(str(resources.files("lgp_binpick") / "data" / SHIPPED_CHECKPOINT))


@dataclass(frozen=True)
class DetectionResult:
    """Grasps detected in one image.

    Attributes:
        grasps: world-frame grasps, best first.
        detections: the same in network-input pixels.
        maps: the raw network maps (S, S).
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
        bf16: run the forward pass under bf16 autocast: "auto" (where the CPU computes bf16 natively,
            AVX512-BF16 or AMX; the shipped model was validated that way), "on" or "off".
    """

    def __init__(
        self,
        model: GRConvNet,
        cell: CellSpec,
        decode_config: DecodeConfig | None = None,
        pose_config: GraspPoseConfig | None = None,
        name: str = "grconvnet",
        crop: BinCrop | None = None,
        bf16: str = "auto",
    ):
        if bf16 not in ("auto", "on", "off"):
            raise InvalidInputError(f"bf16 must be auto, on or off, got {bf16!r}")
        from lgp_binpick.perception.train import cpu_has_bf16

        self.bf16 = bf16 == "on" or (bf16 == "auto" and cpu_has_bf16())
        self.model = model.eval()
        self.cell = cell
        self.decode_config = decode_config or DecodeConfig()
        self.pose_config = pose_config or GraspPoseConfig()
        self.name = name
        self.rgb = model.config.input_channels == 4
        self.crop = crop or BinCrop.around_bin(cell, model.config.input_size)
        if self.crop.size != model.config.input_size:
            raise InvalidInputError(
                f"crop size {self.crop.size} != network input size {model.config.input_size}"
            )

    @classmethod
    def from_checkpoint(cls, cell: CellSpec, path: str | Path | None = None, **kw) -> GraspDetector:
        """Our depth-only detector from a checkpoint (the shipped one by default)."""
        model, _ = load_checkpoint(path or shipped_checkpoint())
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
        with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.bf16):
            self.model(torch.zeros(1, self.model.config.input_channels, s, s))

    def input_tensor(self, image: DepthImage) -> tuple[torch.Tensor, np.ndarray]:
        """Network input (1, N_in, S, S) and the hole-filled full depth image [m]."""
        if image.depth.shape != self.crop.image_shape:
            raise InvalidInputError(
                f"depth image has shape {image.depth.shape}; this detector needs {self.crop.image_shape}"
            )
        filled = fill_missing(image.depth)
        d = normalise_depth(self.crop.apply(filled))
        if not self.rgb:
            return torch.from_numpy(d[None, None]), filled
        if image.rgb is None:
            raise InvalidInputError(
                f"detector {self.name!r} needs an RGB image (RGB-D input); the image has none"
            )
        c = self.crop.apply(image.rgb).astype(np.float32) / 255.0
        c -= c.mean()
        x = np.concatenate([d[None], np.moveaxis(c, -1, 0)], axis=0)[None]
        return torch.from_numpy(x.astype(np.float32)), filled

    def predict_maps(self, x: torch.Tensor) -> tuple[GraspMaps, float]:
        """Raw maps and the forward time [s]."""
        t0 = time.perf_counter()
        with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.bf16):
            out = self.model(x)
        dt = time.perf_counter() - t0
        q, c, s, w = (o[0, 0].float().numpy() for o in out)
        return GraspMaps(q, c, s, w), dt

    def detect(
        self, image: DepthImage, k: int | None = None, owner: np.ndarray | None = None
    ) -> DetectionResult:
        """Top-k world grasps in ``image`` (``k`` defaults to the decode config's).

        ``owner`` (H, W), when known (simulation), gives the id of the object each pixel sees (-1: none);
        each grasp then carries the id of the object it falls on.
        """
        t0 = time.perf_counter()
        miss = float(missing_mask(image.depth).mean())
        x, filled = self.input_tensor(image)
        maps, dt = self.predict_maps(x)
        cfg = self.decode_config if k is None else DecodeConfig(**{**self.decode_config.__dict__, "k": k})
        dets = decode(maps, cfg)
        grasps = []
        for det in dets:
            rect = self.crop.rect_to_image(det.rect)
            if owner is not None:
                r, c = int(round(rect.row)), int(round(rect.col))
                oid = int(owner[min(max(r, 0), owner.shape[0] - 1), min(max(c, 0), owner.shape[1] - 1)])
                rect = GraspRect(
                    rect.row, rect.col, rect.angle, rect.width, rect.length, oid if oid >= 0 else None
                )
            grasps.append(
                to_world(rect, filled, image.camera, det.quality, self.cell.table_top, self.pose_config)
            )
        return DetectionResult(tuple(grasps), tuple(dets), maps, dt, time.perf_counter() - t0, miss)
