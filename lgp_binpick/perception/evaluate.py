"""Evaluation of a grasp detector on held-out synthetic bins.

For each bin (seeds ``seed``, ``seed + 1``...; the shipped checkpoint was trained on seeds 1000-3999
and validated on 500000-500299, so the default 900000 is held out): settle it in MuJoCo, cast the full
camera image, detect grasps and compare the top-1 rectangle with the labelled ones (IoU >= 0.25 and
angle within 30 degrees, in the detector's input pixels). The forward pass is timed on one thread.

Executed grasp success needs the MuJoCo executor (``lgp_binpick.sim``, issue 5): when that package is
not importable the executed-success fields are None and ``exec_note`` says why; no number is invented.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
import torch

from lgp_binpick.camera import DepthImage
from lgp_binpick.cell import load_cell
from lgp_binpick.errors import InvalidInputError, ProblemError
from lgp_binpick.perception.dataset import DatasetConfig, grasp_rects, settle_and_raycast
from lgp_binpick.perception.detector import GraspDetector
from lgp_binpick.perception.labels import rect_matches
from lgp_binpick.problem import make_bin_problem

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EvalConfig:
    """Evaluation settings.

    Attributes:
        bins: number of held-out bins.
        seed: seed of the first bin.
        cell: cell name.
        n_objects: objects per bin (the paper's bins hold ten).
        execute: try executing the top grasp in MuJoCo.
        threads: torch threads while timing inference (1: "one core").
    """

    bins: int = 50
    seed: int = 900_000
    cell: str = "panda_dual"
    n_objects: int = 10
    execute: bool = True
    threads: int = 1

    def __post_init__(self):
        if self.bins < 1:
            raise InvalidInputError(f"bins must be >= 1, got {self.bins}")


@dataclass(frozen=True)
class EvalResult:
    """Outcome of an evaluation (``to_json`` gives the CLI's output contract)."""

    detector: str
    bins: int
    grasp_accuracy: float
    exec_success: float | None
    oracle_exec_success: float | None
    inference_ms_median: float
    total_ms_median: float
    bins_with_labels: int
    bins_with_detection: int
    exec_note: str = ""
    rgb_source: str = ""
    per_bin: tuple[dict, ...] = field(default=(), repr=False)

    def to_json(self) -> dict:
        return {
            "detector": self.detector,
            "bins": self.bins,
            "grasp_accuracy": self.grasp_accuracy,
            "exec_success": self.exec_success,
            "oracle_exec_success": self.oracle_exec_success,
            "inference_ms_median": self.inference_ms_median,
            "total_ms_median": self.total_ms_median,
            "bins_with_labels": self.bins_with_labels,
            "bins_with_detection": self.bins_with_detection,
            "exec_note": self.exec_note,
            "rgb_source": self.rgb_source,
        }


def _executor_available() -> tuple[bool, str]:
    import importlib.util

    if importlib.util.find_spec("lgp_binpick.sim") is None:
        return False, "executed success not measured: the MuJoCo executor (lgp_binpick.sim, issue 5) is not available in this build"
    return False, "executed success not measured: the executor of lgp_binpick.sim is not wired into eval-grasp yet"


def evaluate(detector: GraspDetector, config: EvalConfig = EvalConfig(), progress: bool = True) -> EvalResult:
    """Grasp-rectangle accuracy and inference time of ``detector`` on held-out bins."""
    from tqdm import tqdm

    cell = load_cell(config.cell)
    old_threads = torch.get_num_threads()
    torch.set_num_threads(config.threads)
    hits, labelled, detected = 0, 0, 0
    t_inf, t_tot, per_bin = [], [], []
    rgb_source = ""
    try:
        for i in tqdm(range(config.bins), desc=f"eval {detector.name}", disable=not progress, unit="bin"):
            seed = config.seed + i
            n = config.n_objects
            while True:
                try:
                    problem = make_bin_problem("heldout", cell, seed=seed, n_objects=n)
                    break
                except ProblemError:
                    n -= 1
                    if n < 1:
                        raise
            rb = settle_and_raycast(problem, DatasetConfig().settle_time, None, rgb=detector.rgb)
            rgb_source = rb.rgb_source or rgb_source
            image = DepthImage(rb.depth, cell.camera, rb.rgb)
            res = detector.detect(image, owner=rb.owner)
            t_inf.append(res.inference_s)
            t_tot.append(res.total_s)
            truth = [detector.crop.rect_to_input(r) for r in grasp_rects(rb.problem, rb.depth, rb.owner)]
            ok = None
            if truth:
                labelled += 1
                ok = bool(res.detections) and rect_matches(res.detections[0].rect, truth)
                hits += bool(ok)
            detected += bool(res.detections)
            per_bin.append({"seed": seed, "objects": n, "labels": len(truth), "correct": ok,
                            "top_quality": res.detections[0].quality if res.detections else None})
    finally:
        torch.set_num_threads(old_threads)
    _, note = _executor_available() if config.execute else (False, "execution not requested")
    return EvalResult(
        detector=detector.name,
        bins=config.bins,
        grasp_accuracy=hits / labelled if labelled else math.nan,
        exec_success=None,
        oracle_exec_success=None,
        inference_ms_median=float(np.median(t_inf) * 1000),
        total_ms_median=float(np.median(t_tot) * 1000),
        bins_with_labels=labelled,
        bins_with_detection=detected,
        exec_note=note,
        rgb_source=rgb_source,
        per_bin=tuple(per_bin),
    )
