"""Task level (the paper's P1): reachability-filtered joint actions and the policies that rank them.

The task package never imports the motion package: motion planning is handed in as a callable by the
pipeline, and its failures come back as result objects (:func:`choose_and_plan`).
"""

from lgp_binpick.task.actions import (
    ActionSpace,
    ActionSpaceConfig,
    Candidate,
    ReachabilityCache,
    reach,
    select_grasps,
)
from lgp_binpick.task.policies import (
    ClearanceAware,
    DistanceAware,
    GeometryAware,
    GraspQuality,
    JointQuality,
    KinematicFeasibility,
    MultiArm,
    Policy,
    Sequential,
    SplitSpace,
    TaskContext,
    WeightedQualityDistance,
    make_policy,
    policy_names,
    register_policy,
)
from lgp_binpick.task.selection import Attempt, Selection, SelectionStatus, choose_and_plan

__all__ = [
    "ActionSpace", "ActionSpaceConfig", "Attempt", "Candidate", "ClearanceAware", "DistanceAware", "GeometryAware",
    "GraspQuality", "JointQuality", "KinematicFeasibility", "MultiArm", "Policy", "ReachabilityCache", "Selection",
    "SelectionStatus", "Sequential", "SplitSpace", "TaskContext", "WeightedQualityDistance", "choose_and_plan",
    "make_policy", "policy_names", "reach", "register_policy", "select_grasps",
]
