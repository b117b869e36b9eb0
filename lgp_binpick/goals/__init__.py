"""Goal kinds beyond drop zones: an object placed at a pose, handed over, trays filled.

Each goal kind builds a skeleton from the public phase and constraint specs
(:class:`~lgp_binpick.skeleton.PhaseSpec`, :class:`~lgp_binpick.skeleton.ConstraintSpec`, user constraints as
CasADi expressions), :class:`~lgp_binpick.goals.plan.GoalPlanner` optimises and retimes it into a
:class:`~lgp_binpick.types.RoundPlan`, and :func:`~lgp_binpick.goals.run.run_goal` executes it in MuJoCo and
scores it from what the simulator measured (:class:`~lgp_binpick.goals.score.GoalScore`). See docs/goals.md.
"""

from lgp_binpick.goals.handover import HandoverGoal
from lgp_binpick.goals.place import PlaceConfig, PlaceGoal
from lgp_binpick.goals.plan import GoalPlan, GoalPlanConfig, GoalPlanner, GoalPlanStatus
from lgp_binpick.goals.run import GoalResult, GoalStatus, execute_goal, run_goal
from lgp_binpick.goals.score import GoalScore, ObjectScore
from lgp_binpick.goals.skeletons import GoalSkeleton, pose_constraints, same_branch, vertical_line
from lgp_binpick.goals.tray import TrayGoal, tray_spec

__all__ = ["GoalPlan", "GoalPlanConfig", "GoalPlanStatus", "GoalPlanner", "GoalResult", "GoalScore", "GoalSkeleton",
           "GoalStatus", "HandoverGoal", "ObjectScore", "PlaceConfig", "PlaceGoal", "TrayGoal", "execute_goal", "pose_constraints", "run_goal", "same_branch",
           "tray_spec", "vertical_line"]
