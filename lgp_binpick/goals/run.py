"""Plan, execute and score a goal in one call.

:func:`run_goal` builds the goal's skeleton on the problem, plans it (:class:`~lgp_binpick.goals.plan.GoalPlanner`:
optimise, retime, assemble), executes the plan in MuJoCo (:class:`~lgp_binpick.sim.executor.Executor`) and
scores it against the goal from the poses MuJoCo reports (:meth:`score` of the goal). The
:class:`GoalResult` is a success only if the simulator confirms the goal: the executor's own round status
(whose success means "released in a drop zone") is not used.

A goal is any object with ``kind`` (a name), ``skeleton(problem, workcell, checker) -> GoalSkeleton`` and
``score(problem, round_result) -> GoalScore``: :class:`~lgp_binpick.goals.place.PlaceGoal` is one, and a user's
own goal class is another (``examples/14_custom_constraint.py``). A goal that also has ``observe(scene, phase)
-> str`` is shown the MuJoCo scene before every segment (``phase``: the segment about to run); its non-empty
notes (e.g. :class:`~lgp_binpick.goals.handover.HandoverGoal`'s drop test) go to ``score(problem, round_result,
notes)`` and fail the goal. A goal of several rounds has ``run(problem, planner, executor) -> GoalResult``
(:class:`~lgp_binpick.goals.tray.TrayGoal`), which calls this function once per round.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from enum import StrEnum

from lgp_binpick.goals.plan import GoalPlan, GoalPlanner
from lgp_binpick.goals.score import GoalScore


class GoalStatus(StrEnum):
    """Outcome of :func:`run_goal`."""

    SUCCESS = "success"
    PLAN_FAILED = "plan_failed"  # no skeleton, no optimised motion or no timing (see GoalResult.plan)
    MISSED = "missed"  # executed; MuJoCo measured the goal missed (see GoalResult.score)


@dataclass(frozen=True)
class GoalResult:
    """A goal planned, executed in MuJoCo and scored.

    Attributes:
        success: the simulator confirmed the goal (``score.success``).
        status: :class:`GoalStatus`.
        plan: the :class:`~lgp_binpick.goals.plan.GoalPlan` (its message names the phase of a planning failure).
        execution: the executor's :class:`~lgp_binpick.sim.executor.RoundResult` (None when nothing ran).
        score: the :class:`~lgp_binpick.goals.score.GoalScore` (None when nothing ran).
        message: what happened.
        timings_ms: ``setup``, ``optimise``, ``retime`` (planning) and ``execute`` [ms] (summed over rounds).
        rounds: for a goal of several rounds (a tray), each round's result, in order (``plan`` and ``execution``
            are the last round's).
    """

    success: bool
    status: GoalStatus
    plan: GoalPlan
    execution: object | None = None
    score: GoalScore | None = None
    message: str = ""
    timings_ms: dict = field(default_factory=dict, compare=False)
    rounds: tuple[GoalResult, ...] = ()

    def to_dict(self) -> dict:
        """The JSON of the result (the bench's and the examples' output)."""
        t = self.timings_ms
        return {"success": self.success, "status": self.status.value, "message": self.message,
                "plan_status": self.plan.status.value, "plan_duration_s": round(self.plan.duration, 3)
                if self.plan.plan is not None else None,
                "violated": [{"constraint": n, "phase": p, "value": v} for n, p, v in self.plan.violated],
                "score": None if self.score is None else self.score.to_dict(),
                "timings_ms": {k: round(float(v), 1) for k, v in t.items()},
                **({"rounds": [{"message": r.message, "success": r.success} for r in self.rounds]} if self.rounds else {})}


def run_goal(problem, goal, planner: GoalPlanner | None = None, executor=None, q_start=None) -> GoalResult:
    """Plan ``goal`` on ``problem``, execute it in MuJoCo and score it.

    Args:
        problem: the problem (its objects at the poses the round starts from, e.g. settled).
        goal: a goal (``kind``, ``skeleton(...)``, ``score(...)``; e.g. a :class:`~lgp_binpick.goals.place.PlaceGoal`).
        planner: the planner (reuse one across calls: its programs are built once); a new one by default.
        executor: the MuJoCo executor (a new one on ``problem`` by default; its state carries over).
        q_start: full configuration at the start [rad] (home by default; must be the executor's state).
    """
    from lgp_binpick.workcell import Workcell

    if planner is None:
        planner = GoalPlanner(Workcell.load(problem.cell))
    if hasattr(goal, "run"):  # a goal of several rounds (TrayGoal) runs them itself, through this function
        return goal.run(problem, planner, executor)
    t0 = time.perf_counter()
    gs = goal.skeleton(problem, planner.workcell, planner.checker, q_start=q_start)
    t_setup = 1e3 * (time.perf_counter() - t0)
    gp = planner.plan(gs, q_start, problem)
    gp = replace(gp, timings_ms={"setup": t_setup, **gp.timings_ms})
    return execute_goal(problem, goal, gp, executor)


def execute_goal(problem, goal, plan: GoalPlan, executor=None) -> GoalResult:
    """Execute a planned goal in MuJoCo and score it (the second half of :func:`run_goal`).

    Args:
        problem: the problem the plan starts from (its objects at their poses).
        goal: the goal the plan was made for (it scores the result).
        plan: a :class:`~lgp_binpick.goals.plan.GoalPlan` (a failed one gives a failed result, nothing runs).
        executor: the MuJoCo executor (a new one on ``problem`` by default).
    """
    gp = plan
    timings = dict(gp.timings_ms)
    if not gp.success:
        return GoalResult(False, GoalStatus.PLAN_FAILED, gp, message=gp.message, timings_ms=timings)
    if executor is None:
        from lgp_binpick.sim import Executor

        executor = Executor.from_problem(problem)
    t1 = time.perf_counter()
    observe = getattr(goal, "observe", None)
    if observe is None:
        execution = executor.execute(gp.plan)
        score_args = ()
    else:  # the goal looks at the simulator before every segment (e.g. the handover's drop test)
        phases = [s.phase for s in gp.plan.segments]
        notes: list[str] = []

        def revise(i: int):
            notes.append(observe(executor.scene, phases[i]))

        execution = executor.execute(gp.plan, revise=revise)
        score_args = (tuple(n for n in notes if n),)
    timings["execute"] = 1e3 * (time.perf_counter() - t1)
    score = goal.score(problem, execution, *score_args)
    status = GoalStatus.SUCCESS if score.success else GoalStatus.MISSED
    msg = "goal reached (measured in MuJoCo)" if score.success else f"missed: {score.message}"
    return GoalResult(score.success, status, gp, execution, score, msg, timings)
