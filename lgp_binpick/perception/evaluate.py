"""Evaluation of a grasp detector on held-out synthetic bins.

For each bin (seeds ``seed``, ``seed + 1``...; the shipped checkpoint was trained on seeds 1000-6999
and validated on 500000-500299, so the default 900000 is held out): settle it in MuJoCo, cast the full
camera image, detect grasps and compare the top-1 rectangle with the labelled ones (IoU >= 0.25 and
angle within 30 degrees, in the detector's input pixels). The forward pass is timed on the detector's
threads (``GraspDetector.threads``, 1 by default) in its dtype (fp32 by default).

Executed grasp success needs the MuJoCo executor. Perception does not import the execution layer, so the
caller passes ``render`` (bin -> :class:`RenderedBin`) and ``execute`` ((settled problem, grasp) -> dict
with ``success``); ``lgp-binpick eval-grasp`` wires them to ``lgp_binpick.sim``. Without ``execute`` the
executed-success fields are None and ``exec_note`` says why; no number is invented. The oracle
(:mod:`lgp_binpick.perception.oracle`) is executed on the same bins for comparison.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from lgp_binpick.cell import load_cell
from lgp_binpick.errors import InvalidInputError, ProblemError
from lgp_binpick.perception.dataset import DatasetConfig, RenderedBin, grasp_rects, settle_and_raycast
from lgp_binpick.perception.detector import GraspDetector
from lgp_binpick.perception.labels import rect_matches
from lgp_binpick.perception.oracle import ranked_oracle_grasps
from lgp_binpick.pinhole import DepthImage
from lgp_binpick.problem import Problem, make_bin_problem
from lgp_binpick.types import Grasp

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
        objects_dir: folder of real mesh objects (e.g. the YCB meshes) instead of the stand-ins.
        hand_check: labels and oracle keep only grasps the Franka hand reaches (the default, see
            :class:`~lgp_binpick.perception.dataset.DatasetConfig`); False: the single-pixel finger test
            only (the labels of the first shipped checkpoint's evaluations).
    """

    bins: int = 50
    seed: int = 900_000
    cell: str = "panda_dual"
    n_objects: int = 10
    execute: bool = True
    objects_dir: str | None = None
    hand_check: bool = True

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


def evaluate(
    detector: GraspDetector,
    config: EvalConfig = EvalConfig(),
    progress: bool = True,
    render: Callable[..., RenderedBin] = settle_and_raycast,
    execute: Callable[[Problem, Grasp | None], dict] | None = None,
) -> EvalResult:
    """Grasp-rectangle accuracy, inference time and (with ``execute``) executed success on held-out bins.

    Args:
        render: settles a bin and takes its picture: ``render(problem, settle_time, window, rgb)``.
        execute: executes a grasp in the settled bin and reports ``{"success": bool, ...}``.
    """
    from tqdm import tqdm

    cell = load_cell(config.cell)
    labels = DatasetConfig(cell=config.cell, hand_check=config.hand_check)
    hits, labelled, detected = 0, 0, 0
    t_inf, t_tot, per_bin = [], [], []
    rgb_source = ""
    detector.warmup()
    for i in tqdm(range(config.bins), desc=f"eval {detector.name}", disable=not progress, unit="bin"):
        seed = config.seed + i
        n = config.n_objects
        while True:
            try:
                problem = make_bin_problem(
                    "heldout", cell, seed=seed, n_objects=n, objects_dir=config.objects_dir
                )
                break
            except ProblemError:
                n -= 1
                if n < 1:
                    raise
        rb = render(problem, DatasetConfig().settle_time, None, rgb=detector.rgb)
        rgb_source = rb.rgb_source or rgb_source
        image = DepthImage(rb.depth, cell.camera, rb.rgb)
        res = detector.detect(image, owner=rb.owner)
        t_inf.append(res.inference_s)
        t_tot.append(res.total_s)
        rects = grasp_rects(rb.problem, rb.depth, rb.owner, labels)
        truth = [detector.crop.rect_to_input(r) for r in rects]
        ok = None
        if truth:
            labelled += 1
            ok = bool(res.detections) and rect_matches(res.detections[0].rect, truth)
            hits += bool(ok)
        detected += bool(res.detections)
        row = {
            "seed": seed,
            "objects": n,
            "labels": len(truth),
            "correct": ok,
            "top_quality": res.detections[0].quality if res.detections else None,
        }
        if execute is not None and config.execute:
            top = res.grasps[0] if res.grasps else None
            row["exec"] = execute(rb.problem, top)
            og = ranked_oracle_grasps(rb.problem, rb.depth, rb.owner, k=1, config=labels)
            row["oracle_exec"] = execute(rb.problem, og[0] if og else None)
        per_bin.append(row)
    ex = [b["exec"]["success"] for b in per_bin if "exec" in b]
    oex = [b["oracle_exec"]["success"] for b in per_bin if "oracle_exec" in b]
    if not config.execute:
        note = "execution not requested"
    elif execute is None:
        note = "executed success not measured: no MuJoCo executor was given to the evaluation"
    else:
        note = "top-1 grasp executed in MuJoCo (lgp_binpick.sim) with the nearest arm that reaches it; success = lifted and released in the drop zone"
    return EvalResult(
        detector=detector.name,
        bins=config.bins,
        grasp_accuracy=hits / labelled if labelled else math.nan,
        exec_success=float(np.mean(ex)) if ex else None,
        oracle_exec_success=float(np.mean(oex)) if oex else None,
        inference_ms_median=float(np.median(t_inf) * 1000),
        total_ms_median=float(np.median(t_tot) * 1000),
        bins_with_labels=labelled,
        bins_with_detection=detected,
        exec_note=note,
        rgb_source=rgb_source,
        per_bin=tuple(per_bin),
    )
