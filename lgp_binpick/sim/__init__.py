"""Execution in MuJoCo: the cell in physics, settled bins, a depth camera, an executor that measures.

Modules: :mod:`~lgp_binpick.sim.scene` (the MjModel from the cell and problem),
:mod:`~lgp_binpick.sim.settle` (cluttered bins), :mod:`~lgp_binpick.sim.camera` (depth and RGB images),
:mod:`~lgp_binpick.sim.executor` (trajectories and pick rounds, success and collisions),
:mod:`~lgp_binpick.sim.render` (pictures and key frames).
"""

import os as _os
import sys as _sys

# Headless Linux: let MuJoCo's Renderer use EGL (must be set before mujoco is first imported).
if _sys.platform.startswith("linux") and not _os.environ.get("DISPLAY") and "mujoco" not in _sys.modules:
    _os.environ.setdefault("MUJOCO_GL", "egl")

from lgp_binpick.sim.camera import RayCamera, depth_image  # noqa: E402
from lgp_binpick.sim.executor import Executor, ExecutorConfig, ObjectFate, RoundResult, TrackingResult  # noqa: E402
from lgp_binpick.sim.render import render_scene  # noqa: E402
from lgp_binpick.sim.scene import Scene, SceneConfig, build_scene, scene_from_problem  # noqa: E402
from lgp_binpick.sim.settle import SettleConfig, SettleResult, settle  # noqa: E402

__all__ = [
    "Executor",
    "ExecutorConfig",
    "ObjectFate",
    "RayCamera",
    "RoundResult",
    "Scene",
    "SceneConfig",
    "SettleConfig",
    "SettleResult",
    "TrackingResult",
    "build_scene",
    "depth_image",
    "render_scene",
    "scene_from_problem",
    "settle",
]
