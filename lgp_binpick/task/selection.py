"""Choosing a joint action that the motion level can realise, with the paper's fallback.

:func:`choose_and_plan` asks the policy for its ranked joint actions and hands them, best first, to a
``plan`` callable supplied by the caller (the pipeline wires the motion planner in; the task package never
imports the motion package). The first whose outcome reports ``success`` wins. If none does, the robots
fall back to sequential picking, as in the paper: the :class:`~lgp_binpick.task.policies.Sequential`
policy's single-arm actions are tried the same way.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Protocol

from lgp_binpick.task.policies import Policy, Sequential, TaskContext
from lgp_binpick.types import JointAction


class PlanOutcome(Protocol):
    """What the task level needs to know of a motion-planning result."""

    success: bool


class SelectionStatus(StrEnum):
    POLICY = "policy"  # an action of the policy was planned
    FALLBACK = "fallback"  # the policy's actions all failed or there were none; a sequential one worked
    NO_ACTION = "no_action"  # no arm reaches any grasp
    PLANNING_FAILED = "planning_failed"  # actions existed, none could be planned


@dataclass(frozen=True)
class Attempt:
    """One joint action handed to the planner.

    Attributes:
        action: the joint action.
        source: ``"policy"`` or ``"fallback"``.
        success: whether it was planned.
        status: the planner's status (its ``status`` attribute, as text).
        plan_ms: time the planner took [ms].
    """

    action: JointAction
    source: str
    success: bool
    status: str
    plan_ms: float


@dataclass
class Selection:
    """Result of :func:`choose_and_plan`.

    Attributes:
        success: an action was planned.
        status: see :class:`SelectionStatus`.
        action: the planned joint action (None on failure).
        outcome: the planner's result for it (None on failure).
        attempts: every action tried, in order.
        task_ms: time spent in the policies [ms]; plan_ms: time in the planner [ms].
    """

    success: bool
    status: SelectionStatus
    action: JointAction | None = None
    outcome: Any = None
    attempts: list[Attempt] = field(default_factory=list)
    task_ms: float = 0.0
    plan_ms: float = 0.0

    @property
    def fell_back(self) -> bool:
        return self.status == SelectionStatus.FALLBACK


def choose_and_plan(
    policy: Policy,
    context: TaskContext,
    plan: Callable[[JointAction], PlanOutcome],
    max_attempts: int = 3,
    fallback: Policy | None = None,
    max_fallback_attempts: int = 3,
) -> Selection:
    """Ranked actions of ``policy`` -> the first one ``plan`` succeeds on; then the sequential fallback.

    Args:
        policy: the task policy.
        context: the round's action space and generator.
        plan: motion planning of one joint action; returns an object with ``success`` (and ``status``).
        max_attempts: actions of the policy tried at most [-].
        fallback: the fallback policy (``Sequential()`` by default).
        max_fallback_attempts: fallback actions tried at most [-].
    """
    sel = Selection(False, SelectionStatus.NO_ACTION)
    fallback = Sequential() if fallback is None else fallback
    stages = [("policy", policy, max_attempts)]
    if not isinstance(policy, Sequential) or fallback is not policy:
        stages.append(("fallback", fallback, max_fallback_attempts))
    tried: set[tuple] = set()
    for source, pol, limit in stages:
        t0 = time.perf_counter()
        actions = pol.choose(context)
        sel.task_ms += (time.perf_counter() - t0) * 1e3
        n = 0
        for a in actions:
            key = tuple(None if g is None else (g.position.tobytes(), g.yaw) for g in a.grasps)
            if key in tried:
                continue
            if n >= limit:
                break
            tried.add(key)
            n += 1
            t1 = time.perf_counter()
            out = plan(a)
            dt = (time.perf_counter() - t1) * 1e3
            sel.plan_ms += dt
            status = getattr(out, "status", "")
            sel.attempts.append(Attempt(a, source, bool(out.success), str(getattr(status, "value", status)), dt))
            if out.success:
                sel.success = True
                sel.status = SelectionStatus.POLICY if source == "policy" else SelectionStatus.FALLBACK
                sel.action = a
                sel.outcome = out
                return sel
    sel.status = SelectionStatus.PLANNING_FAILED if sel.attempts else SelectionStatus.NO_ACTION
    return sel
