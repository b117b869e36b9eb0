"""GR-ConvNet grasp proposals for the pipeline (the shipped checkpoint on the cell's overhead camera)."""

from __future__ import annotations

from collections.abc import Callable

from lgp_binpick.problem import Problem
from lgp_binpick.types import Grasp


def make_detector(problem: Problem, k: int | None = 30, gripper_check: bool = True) -> Callable[[object], list[Grasp]]:
    """A function depth image -> world-frame grasps, best first (at most ``k``).

    With ``gripper_check`` the detections whose open hand would stop on the surface seen in the depth image (a
    neighbour under a finger pad, the hand on a bin wall) are ranked after the free ones
    (:class:`~lgp_binpick.perception.postprocess.GripperShape`, the Franka hand of the cell)."""
    from lgp_binpick.perception.detector import GraspDetector
    from lgp_binpick.perception.postprocess import GripperShape

    gripper = GripperShape(max_opening=problem.cell.gripper.max_opening) if gripper_check else None
    det = GraspDetector.from_checkpoint(problem.cell, gripper=gripper)

    def detect(image) -> list[Grasp]:
        return list(det.detect(image, k).grasps)

    return detect
