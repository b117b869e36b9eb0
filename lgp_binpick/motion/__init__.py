"""Motion planning: sampling-based path planning in the composite joint space of several arms.

* :mod:`lgp_binpick.motion.sampling`: :class:`SamplingPlanner` (OMPL BIT*, RRT, RRT*, RRT-Connect,
  Informed RRT*, AORRTC, PRM*), :class:`PlannerConfig`, :class:`PlanResult`, :class:`PlanStatus`.
* :mod:`lgp_binpick.motion.pick`: the pick motions of a joint action (home, pre-grasp, grasp, lift, drop, home).
* :mod:`lgp_binpick.motion.prioritized`: prioritised planning of the arms one after another in
  configuration-time space.
* :mod:`lgp_binpick.motion.optimize`: trajectory optimisation of a skeleton (CasADi + IPOPT),
  :class:`TrajectoryOptimizer`, :class:`OptimizeConfig`, :class:`OptimizeResult`, :func:`optimize`.
* :mod:`lgp_binpick.motion.retime`: TOPPRA retiming, :func:`retime`, :class:`RetimeConfig`, :class:`RetimeResult`.
* :mod:`lgp_binpick.motion.casadi_kinematics`, :mod:`lgp_binpick.motion.spheres`: symbolic kinematics from the
  Pinocchio model and the sphere collision model of the optimiser.

Names are imported lazily (``from lgp_binpick.motion import SamplingPlanner``) so that importing one
submodule does not load OMPL or the others.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "SamplingPlanner": "sampling",
    "PlannerConfig": "sampling",
    "BITstarConfig": "sampling",
    "PlanResult": "sampling",
    "PlanStatus": "sampling",
    "ALGORITHMS": "sampling",
    "PickPlanner": "pick",
    "PickConfig": "pick",
    "PickResult": "pick",
    "PrioritizedPlanner": "prioritized",
    "PrioritizedConfig": "prioritized",
    "PrioritizedResult": "prioritized",
    "TrajectoryOptimizer": "optimize",
    "OptimizeConfig": "optimize",
    "OptimizeResult": "optimize",
    "OptimizeStatus": "optimize",
    "optimize": "optimize",
    "retime": "retime",
    "RetimeConfig": "retime",
    "RetimeResult": "retime",
    "RetimeStatus": "retime",
    "SymbolicKinematics": "casadi_kinematics",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
