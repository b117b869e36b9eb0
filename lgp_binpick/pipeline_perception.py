"""GR-ConvNet grasp proposals for the pipeline (the shipped checkpoint on the cell's overhead camera)."""

from __future__ import annotations

from collections.abc import Callable

from lgp_binpick.problem import Problem
from lgp_binpick.types import Grasp


def make_detector(problem: Problem, k: int | None = 30) -> Callable[[object], list[Grasp]]:
    """A function depth image -> world-frame grasps, best first (at most ``k``)."""
    from lgp_binpick.perception.detector import GraspDetector

    det = GraspDetector.from_checkpoint(problem.cell)

    def detect(image) -> list[Grasp]:
        return list(det.detect(image, k).grasps)

    return detect
