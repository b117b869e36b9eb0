"""lgp_binpick: multi-arm bin-picking by combined task and motion planning.

Stages (data flows one way): perception -> task -> motion (sample -> optimise -> retime) -> execution.
Standard data types (:mod:`lgp_binpick.types`) are the only currency between stages.

The public API is the names in ``__all__``, importable from the package itself::

    import lgp_binpick as lb

    problem = lb.load_problem("centred", seed=0)
    record = lb.clear_bin(problem, lb.PipelineConfig(perception=lb.PerceptionConfig(grasps="oracle")), seed=lb.episode_seed(0, 0))

Cells and problems, skeletons, the sampling planner, the optimiser, retiming, the executor, the task
policies, the grasp detector, goal kinds (place at pose; plan, execute and score in one call) and the loop
(its config and records). Names other than the cell's are
imported on first use (a module-level ``__getattr__``), so that ``import lgp_binpick`` loads neither
OMPL, CasADi, TOPPRA, MuJoCo nor torch.
"""

from __future__ import annotations

import importlib
import logging

from lgp_binpick.cell import CellSpec, load_cell
from lgp_binpick.errors import LgpError
from lgp_binpick.workcell import Workcell

__version__ = "0.1.0"

#: public name -> the module that defines it (imported on first use)
_LAZY = {
    # errors
    "InvalidInputError": "lgp_binpick.errors",
    "UnknownNameError": "lgp_binpick.errors",
    # cells and problems
    "CollisionChecker": "lgp_binpick.collision",
    "Problem": "lgp_binpick.problem",
    "ObjectInstance": "lgp_binpick.problem",
    "load_problem": "lgp_binpick.problem_catalog",
    "make_bin_problem": "lgp_binpick.problem",
    "load_sized_problem": "lgp_binpick.problem_catalog",
    "MissingSectionError": "lgp_binpick.errors",
    "ProblemFileError": "lgp_binpick.errors",
    "ObstacleSpec": "lgp_binpick.cell",
    "reachable_arms": "lgp_binpick.kinematics",
    "ObjectSpec": "lgp_binpick.objects",
    "Primitive": "lgp_binpick.objects",
    "GraspSegment": "lgp_binpick.objects",
    "object_library": "lgp_binpick.objects",
    # the data types between stages
    "Grasp": "lgp_binpick.types",
    "JointAction": "lgp_binpick.types",
    "JointPath": "lgp_binpick.types",
    "JointTrajectory": "lgp_binpick.types",
    "MotionSegment": "lgp_binpick.types",
    "RoundPlan": "lgp_binpick.types",
    # skeletons and phases
    "Skeleton": "lgp_binpick.skeleton",
    "PhaseSpec": "lgp_binpick.skeleton",
    "ConstraintSpec": "lgp_binpick.skeleton",
    "ConstraintKind": "lgp_binpick.skeleton",
    "CostSpec": "lgp_binpick.skeleton",
    "PhaseContext": "lgp_binpick.skeleton",
    "pick_phases": "lgp_binpick.skeleton",
    "joint_to_joint": "lgp_binpick.skeleton",
    # motion: sample -> optimise -> retime
    "SamplingPlanner": "lgp_binpick.motion.sampling",
    "PlannerConfig": "lgp_binpick.motion.sampling",
    "choose_joint_grasp": "lgp_binpick.motion.pick",
    "TrajectoryOptimizer": "lgp_binpick.motion.optimize",
    "OptimizeConfig": "lgp_binpick.motion.optimize",
    "OptimizeResult": "lgp_binpick.motion.optimize",
    "optimize": "lgp_binpick.motion.optimize",
    "retime": "lgp_binpick.motion.retime",
    "RetimeConfig": "lgp_binpick.motion.retime",
    "RetimeResult": "lgp_binpick.motion.retime",
    # execution in MuJoCo (through lgp_binpick.sim, which picks the headless GL backend first)
    "Executor": "lgp_binpick.sim",
    "ExecutorConfig": "lgp_binpick.sim",
    "RoundResult": "lgp_binpick.sim",
    "TrackingResult": "lgp_binpick.sim",
    "settle": "lgp_binpick.sim",
    # perception
    "GraspDetector": "lgp_binpick.perception.detector",
    # task policies
    "Policy": "lgp_binpick.task",
    "GeometryAware": "lgp_binpick.task",
    "TaskContext": "lgp_binpick.task",
    "make_policy": "lgp_binpick.task",
    "policy_names": "lgp_binpick.task",
    "register_policy": "lgp_binpick.task",
    # goal kinds beyond drop zones (plan -> execute in MuJoCo -> score), user constraints
    "PlaceGoal": "lgp_binpick.goals",
    "HandoverGoal": "lgp_binpick.goals",
    "TrayGoal": "lgp_binpick.goals",
    "tray_spec": "lgp_binpick.goals",
    "PlaceConfig": "lgp_binpick.goals",
    "GoalSkeleton": "lgp_binpick.goals",
    "GoalPlanner": "lgp_binpick.goals",
    "GoalPlanConfig": "lgp_binpick.goals",
    "GoalPlan": "lgp_binpick.goals",
    "GoalResult": "lgp_binpick.goals",
    "GoalScore": "lgp_binpick.goals",
    "run_goal": "lgp_binpick.goals",
    "execute_goal": "lgp_binpick.goals",
    "pose_constraints": "lgp_binpick.goals",
    "vertical_line": "lgp_binpick.goals",
    "Knot": "lgp_binpick.motion.user_terms",
    # the loop, its config and records
    "Pipeline": "lgp_binpick.loop.pipeline",
    "PipelineConfig": "lgp_binpick.loop.config",
    "PerceptionConfig": "lgp_binpick.loop.config",
    "SecondLookConfig": "lgp_binpick.loop.config",
    "LiftCheckConfig": "lgp_binpick.loop.config",
    "TaskConfig": "lgp_binpick.loop.config",
    "TogetherConfig": "lgp_binpick.loop.config",
    "MotionConfig": "lgp_binpick.loop.config",
    "ExecutionConfig": "lgp_binpick.loop.config",
    "ActionSpaceConfig": "lgp_binpick.task",
    "EpisodeRecord": "lgp_binpick.loop.records",
    "RoundRecord": "lgp_binpick.loop.records",
    "clear_bin": "lgp_binpick.loop.pipeline",
    "episode_seed": "lgp_binpick.seeds",
    # presets: named partial configs of the loop, and the experiments that use them
    "Preset": "lgp_binpick.experiments.presets",
    "load_preset": "lgp_binpick.experiments.presets",
    "preset_names": "lgp_binpick.experiments.presets",
    "resolve_config": "lgp_binpick.experiments.presets",
}

__all__ = ["CellSpec", "LgpError", "Workcell", "load_cell", *sorted(_LAZY)]


def __getattr__(name: str):
    """Import a public name on first use (``lgp_binpick.Pipeline`` imports :mod:`lgp_binpick.loop.pipeline`)."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # the next look-up does not come here
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


logging.getLogger(__name__).addHandler(logging.NullHandler())
