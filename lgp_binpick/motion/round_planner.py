"""The round-optimising stage of the IMAPIP loop (``MotionConfig(planner="round")``).

:class:`OptimisedRoundPlanner` plans every joint action with the ``sampling`` planner first
(:class:`~lgp_binpick.motion.linear.LinearRoundPlanner` with OMPL: straight joint segments between the IK
waypoints, checked on the exact meshes) and keeps that plan as the round's **fallback**. Its waypoints
(start, pre-grasp, grasp, lift, drop, end) then go to the :class:`~lgp_binpick.motion.round_optimizer.RoundOptimizer`,
one time-optimal NLP for all active arms over the whole round (via-points passed at speed, stops only where a
gripper closes or opens), warm-started from the linear plan's shape, in the linear plan's steps: all arms at
once, or the task level's two waves (a staggered plan's delays, :class:`~lgp_binpick.motion.round_optimizer.RoundSchedule`;
each arm still outside its own phases; with ``park`` only the last wave parks). The optimised round uses the NLP's own
timing (the limits hold exactly on its piecewise-quadratic motion; no TOPPRA retiming) and is checked densely,
at states ``check_dt`` [s] apart, on the exact meshes with the checkers the linear plan was checked with (the
fingers at the grasp openings; the carried objects' capsules in the transfer, where the loop models them).

The linear plan is made with the stage's limit on sampled detours of carrying arms
(:attr:`RoundStageConfig.sampled_carriers`, 1 by default; the linear planner's rule,
``LinearRoundPlanner.plan(sampled_carriers=...)``): a step in which more arms transfer their objects is not
sampled where its straight motion collides, so the plan fails at the transfer and the loop tries its next joint
action (on ``panda_tri`` such detours lost most of the objects lost in a transfer, carried objects striking
another arm or each other; docs/cells.md). The linear planner's own limit (``MotionConfig.sampled_carriers``)
stays the rule of its other callers (the second look's re-plans).

The linear plan is executed instead, and counted, when

* a sampled segment (one whose straight motion collided, planned by OMPL) cannot be retimed at the round's
  limits collision-free: ``sampled``. Otherwise the sampled segment is kept as the step's motion, retimed
  by TOPPRA at the round's limits (:func:`~lgp_binpick.motion.retime.retime`, re-checked on the exact meshes),
  and the NLP brings the arms to rest at its ends (``RoundOptimizer.optimize(rest_steps=...)``);
* the NLP fails (IPOPT did not converge within ``max_iter``, or a named constraint is violated):
  ``solver``;
* the optimised round leaves the joint position limits between the NLP's knots (or in a retimed sampled
  segment), also when solved once more with the arms at rest at the via-points and the position bounds
  :data:`LIMITS_RETRY_MARGIN` further in (``round_limits_retry`` 1): ``limits``;
* the optimised round collides on the dense check, even after keeping the linear plan's motion in each
  step that collided (retimed at the round's limits, the arms at rest at its ends, and the NLP solved again;
  ``round_kept`` counts those steps; in a staggered round a wave-2 arm that meets a wave-1 arm is such a
  collision): ``collision``;
* the optimised round is not faster than the linear plan: ``slower``.

Per round the planner adds to ``RoundPlanResult.timings_ms`` (the record's ``motion_stages_ms``): ``round_nlp``
(the solve [ms]), ``round_build`` (program builds inside the round [ms], 0 after :meth:`warm_up`),
``round_check`` (the dense check [ms]), ``round_optimised`` (1 if the optimised round is the plan, else 0) and
``round_fallback_<reason>`` (1 for the reason of a fallback). :attr:`OptimisedRoundPlanner.stats` counts them
over the planner's life.
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from dataclasses import dataclass, field, replace

import numpy as np

from lgp_binpick.collision import CollisionChecker
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.motion.linear import (
    LinearRoundPlanner,
    RoundPlanResult,
    RoundPlanStatus,
    check_sampled_carriers,
)
from lgp_binpick.motion.round_optimizer import (
    MOVING_PHASES,
    WAYPOINTS,
    RoundOptimizer,
    RoundOptimizerConfig,
    RoundOptimizeResult,
    RoundSchedule,
    RoundWaypoints,
)
from lgp_binpick.task import ActionSpace
from lgp_binpick.task.actions import grasp_opening
from lgp_binpick.types import JointAction, JointTrajectory, MotionSegment, RoundPlan
from lgp_binpick.workcell import Workcell

log = logging.getLogger(__name__)

#: the joint position margin of the NLP's solve after a round left the joint limits between its knots [rad]
LIMITS_RETRY_MARGIN = 0.02

#: why a round fell back to the linear plan
FALLBACK_REASONS = ("sampled", "solver", "limits", "collision", "slower")

#: optimisers shared by the planners of one process, by cell (name, bases, limits) and settings: the programs are
#: built once per process
_SHARED: dict[tuple, RoundOptimizer] = {}


@dataclass(frozen=True)
class RoundStageConfig:
    """Settings of the round-optimising stage.

    Attributes:
        optimizer: the NLP's settings (:class:`~lgp_binpick.motion.round_optimizer.RoundOptimizerConfig`).
        check_dt: time between the states of the dense exact-mesh check [s] (<= 5 ms).
        park: end an optimised round where each arm released its object (its drop configuration, the TCP
            ``gripper.transfer_height`` [m] above the centre of its drop zone), not at home: the arm's *park
            pose*, from which its next round starts (the loop carries each arm's state, ``Pipeline``). Both
            home and the park poses are outside the overhead camera's view (measured on ``panda_dual`` and
            ``panda_quad``: no pixel of the depth image sees a robot geom, docs/loop.md). False: the round
            returns home, as the linear plan does.
        stagger_steps: the second wave's delay of the task level's staggered rounds [steps]
            (``ActionSpaceConfig.stagger_steps`` where ``stagger`` is on), whose programs :meth:`OptimisedRoundPlanner.warm_up`
            builds too (one per number of arms and size of the second wave); 0: none (built on first use).
        sampled_carriers: the limit the linear plan is made with: a step in which more than this many arms
            carry their objects (transfer) is not sampled (OMPL) where its straight motion collides, so the plan
            fails at that step (status ``collision``, phase ``transfer``; counted in the linear planner's
            ``stats["sampled_carriers"]``) and the loop tries its next joint action, then the sequential
            fallback (``MotionConfig.sampled_carriers``, where set, is this limit; None: no limit). Such a
            step would be a detour of the carrying arms found by the sampler, which does not model the carried objects,
            and the round would keep it as its motion (retimed at the round's limits). Traced in MuJoCo on
            ``panda_tri`` ``centred`` (seeds 0-9, without the limit): 10 of the 11 objects lost in a transfer were
            lost on such a detour of two or three carrying arms, 9 of them after touching another arm or the other
            carried object; with the limit 1, 1 of 100 was, on a straight transfer (docs/cells.md, "The round
            planner on the three-arm cell"). ``panda_dual``'s records are unchanged (its straight transfers are
            free).
    """

    optimizer: RoundOptimizerConfig = field(default_factory=RoundOptimizerConfig)
    check_dt: float = 0.005
    park: bool = False
    stagger_steps: int = 0
    sampled_carriers: int | None = 1

    def __post_init__(self):
        check_sampled_carriers(self.sampled_carriers)
        if not (np.isfinite(self.check_dt) and 0.0 < self.check_dt <= 0.005):
            raise InvalidInputError(f"RoundStageConfig.check_dt must be in (0, 0.005] s, got {self.check_dt}")
        if int(self.stagger_steps) != self.stagger_steps or self.stagger_steps < 0:
            raise InvalidInputError(f"RoundStageConfig.stagger_steps must be a whole number of steps >= 0, got "
                                    f"{self.stagger_steps}")


def round_stage_config(config) -> RoundStageConfig:
    """The stage settings of a :class:`~lgp_binpick.loop.config.PipelineConfig`: its ``motion.carry_speed`` (if set) is
    the optimiser's ``carry_scale`` (the fraction of the limits in the lift and the transfer); its ``motion.park``
    the stage's ``park``; its ``task.action_space.stagger_steps``, where ``stagger`` is on, the stage's; its
    ``motion.sampled_carriers``, where set, the stage's (else the stage's own default)."""
    opt = RoundOptimizerConfig()
    if config.motion.carry_speed is not None:
        opt = replace(opt, carry_scale=float(config.motion.carry_speed))
    space = config.task.action_space
    extra = {} if config.motion.sampled_carriers is None else {"sampled_carriers": int(config.motion.sampled_carriers)}
    return RoundStageConfig(optimizer=opt, park=bool(config.motion.park),
                            stagger_steps=int(space.stagger_steps) if space.stagger else 0, **extra)


def plan_schedule(plan: RoundPlan) -> RoundSchedule:
    """The steps of a linear plan: its staggered delays (:attr:`~lgp_binpick.types.RoundPlan.delays`; step ``t``
    is segment ``t``), or simultaneous."""
    if plan.delays and any(plan.delays):
        return RoundSchedule(plan.delays)
    return RoundSchedule.simultaneous(len(plan.arms))


def round_waypoints(plan: RoundPlan, park: bool = False) -> RoundWaypoints:
    """The waypoints of a linear plan, simultaneous or staggered (each arm's states at the ends of its phases'
    segments); with ``park`` the arms of the last wave (all of a simultaneous round's) end at their drop
    configurations (:attr:`RoundStageConfig.park`) instead of the plan's end, the others return as planned
    (home: the second wave works while they retreat)."""
    sch = plan_schedule(plan)
    if len(plan.segments) != sch.n_steps:
        raise InvalidInputError(f"plan has {len(plan.segments)} segments, its schedule {sch.delays} has {sch.n_steps} "
                                f"steps ({', '.join(MOVING_PHASES)} and the holds per arm)")
    out = {name: [] for name in WAYPOINTS}
    for j, d in enumerate(sch.delays):
        c = slice(7 * j, 7 * j + 7)
        seg = {p: plan.segments[sch.step_of(j, p)].trajectory for p in MOVING_PHASES}
        bad = [p for p in MOVING_PHASES if plan.segments[sch.step_of(j, p)].phase.split("+").count(p) == 0]
        if bad:
            raise InvalidInputError(f"plan segments of arm {plan.arms[j]} do not have its phases {bad} at the steps "
                                    f"of delay {d}; a round plan has {MOVING_PHASES}")
        out["start"].append(seg["approach"].q[0, c])
        out["pregrasp"].append(seg["approach"].q[-1, c])
        out["grasp"].append(seg["descend"].q[-1, c])
        out["lift"].append(seg["lift"].q[-1, c])
        out["drop"].append(seg["transfer"].q[-1, c])
        out["end"].append(seg["transfer"].q[-1, c] if park and d == max(sch.delays) else seg["retreat"].q[-1, c])
    return RoundWaypoints(plan.arms, *[np.concatenate(out[name]) for name in WAYPOINTS])


class OptimisedRoundPlanner:
    """The ``round`` planner: a linear plan, optimised as one NLP, checked densely, or the linear plan.

    Args:
        workcell, checker: the cell and the planning checker (the linear planner's).
        linear: the planner of the fallback plans (with its sampler).
        config: stage settings.
    """

    def __init__(self, workcell: Workcell, checker: CollisionChecker, linear: LinearRoundPlanner,
                 config: RoundStageConfig | None = None):
        self.workcell = workcell
        self.checker = checker
        self.linear = linear
        self.config = config or RoundStageConfig()
        # the programs depend on the robot's kinematics, the bases and the limits: shared by the episodes of a
        # process, whose workcells are loaded one by one from the same cell
        bases = np.concatenate([np.asarray(workcell.arm(k).T_world_base.homogeneous).reshape(-1)
                                for k in range(workcell.n_arms)])
        key = (workcell.name, bases.tobytes(), workcell.lower.tobytes(), workcell.upper.tobytes(),
               workcell.velocity_limit.tobytes(), workcell.acceleration_limit.tobytes(), self.config.optimizer)
        shared = _SHARED.get(key)
        if shared is None:
            shared = _SHARED[key] = RoundOptimizer(workcell, self.config.optimizer)
        self.optimizer = shared
        #: rounds optimised and fallbacks by reason, over the planner's life
        self.stats: Counter = Counter()
        #: the last optimiser result (for inspection)
        self.last: RoundOptimizeResult | None = None

    def warm_up(self) -> None:
        """Build the programs of every number of active arms of the cell (one each) outside the timed rounds, and
        with ``stagger_steps`` those of the two-wave rounds (per number of arms, one per size of the second
        wave)."""
        for n in range(1, self.workcell.n_arms + 1):
            self.optimizer.program(range(n))
        D = int(self.config.stagger_steps)
        for n in range(2, self.workcell.n_arms + 1) if D else ():
            for m in range(1, n):
                self.optimizer.program(range(n), RoundSchedule((0,) * (n - m) + (D,) * m))

    def plan(self, action: JointAction, space: ActionSpace) -> RoundPlanResult:
        """Plan ``action``: the linear plan, then the optimised round where it is valid (module docstring)."""
        base = self.linear.plan(action, space, sampled_carriers=self.config.sampled_carriers)
        if not base.success:
            return base
        try:
            return self._optimise(base, action, space)
        finally:
            self.workcell.open_grippers()

    def _fallback(self, base: RoundPlanResult, reason: str, timings: dict) -> RoundPlanResult:
        self.stats[reason] += 1
        t = dict(base.timings_ms)
        t.update(timings)
        t["round_optimised"] = 0.0
        t[f"round_fallback_{reason}"] = 1.0
        plan = base.plan
        return RoundPlanResult(True, RoundPlanStatus.SUCCESS, RoundPlan(plan.action, plan.segments, t, plan.delays), timings_ms=t)

    def _optimise(self, base: RoundPlanResult, action: JointAction, space: ActionSpace) -> RoundPlanResult:
        plan = base.plan
        timings = {"round_nlp": 0.0, "round_build": 0.0, "round_check": 0.0}
        sch = plan_schedule(plan)
        # steps whose linear-plan motion is kept (retimed at the round's limits): the sampled ones, then each
        # step in which an optimised round collided (its linear segment was checked collision-free)
        from lgp_binpick.motion.optimising_planner import is_straight

        keep = {t for t in sch.moving_steps if not is_straight(plan.segments[t].trajectory, 1e-6)}
        if self.config.park:
            # the last wave's retreat does not move in a parked round (it ends at the drop configurations)
            keep -= {sch.step_of(j, "retreat") for j, d in enumerate(sch.delays) if d == max(sch.delays)}
        wps = round_waypoints(plan, self.config.park)
        timings["round_kept"] = 0.0
        timings["round_limits_retry"] = 0.0
        stops: set[str] = set()  # via-points the arms stop at after a limits retry
        margin = None
        while True:
            kept = self._retimed(plan, action, space, keep, sch)
            if kept is None:
                return self._fallback(base, "sampled" if timings["round_kept"] == 0 else "collision", timings)
            res = self.optimizer.optimize(wps, rest=sorted(stops), q_rest=self.linear.start_configuration(),
                                          position_margin=margin, schedule=sch, rest_steps=sorted(kept))
            self.last = res
            timings["round_nlp"] += res.timings_ms.get("solve", 0.0)
            timings["round_build"] += res.timings_ms.get("build", 0.0)
            if not res.success:
                log.info("round NLP failed (%s, %s): %s %.2e", res.status, res.solver_status, *res.violated)
                return self._fallback(base, "solver", timings)
            segs = self._segments(plan, res, sch, kept)
            if sum(x.trajectory.duration for x in segs) >= plan.duration:
                return self._fallback(base, "slower", timings)
            if not self._within_limits(segs):
                if timings["round_limits_retry"]:
                    return self._fallback(base, "limits", timings)
                # a via-point passed at speed next to a limit overshoots it (its bound is the via-point itself):
                # solved once more with the arms at rest at the via-points and the bounds further in
                timings["round_limits_retry"] = 1.0
                stops = {"pregrasp", "lift"}
                margin = LIMITS_RETRY_MARGIN
                continue
            t0 = time.perf_counter()
            bad = self._check(segs, action, space, sch)
            timings["round_check"] += (time.perf_counter() - t0) * 1e3
            if bad is None:
                break
            if bad in keep:
                return self._fallback(base, "collision", timings)
            keep.add(bad)
            timings["round_kept"] += 1.0
        self.stats["optimised"] += 1
        t = dict(base.timings_ms)
        t.update(timings)
        t["round_optimised"] = 1.0
        return RoundPlanResult(True, RoundPlanStatus.SUCCESS, RoundPlan(action, tuple(segs), t, plan.delays), timings_ms=t)

    def _open_hands(self, action: JointAction, space: ActionSpace) -> tuple[tuple[int, ...], dict, np.ndarray]:
        """The action's arms, grasps by arm and grasp state (the arms at their grasp configurations, the others
        where they are: the carried capsules' reference, ``LinearRoundPlanner._checkers``), each hand set to
        its grasp's opening in the workcell (the checkers' fingers)."""
        w = self.workcell
        choice = space.choice_of(action)
        for c in choice:
            w.set_gripper(c.arm, grasp_opening(w, c.grasp))
        arms = tuple(c.arm for c in choice)
        reference = space.joint_configuration(choice, q_rest=self.linear.start_configuration())
        return arms, {c.arm: c.grasp for c in choice}, reference

    def _retimed(self, plan: RoundPlan, action: JointAction, space: ActionSpace, steps,
                 schedule: RoundSchedule) -> dict | None:
        """The plan's segments of ``steps`` (by step index), each retimed by TOPPRA at the round's limits (rest
        to rest, along the segment's path; the smallest limit scale of the step's moving phases) and re-checked on
        the exact meshes with the checker of its step (the carrying one where an arm transfers); None if one
        cannot be."""
        from lgp_binpick.motion.retime import RetimeConfig, retime
        from lgp_binpick.types import JointPath

        w = self.workcell
        arms, grasps, reference = self._open_hands(action, space)
        q_now = self.linear.start_configuration()  # the other arms are obstacles where they are
        out = {}
        cfg = self.optimizer.config
        for t in sorted(steps):
            s = plan.segments[t]
            checker, _ = self.linear._checkers(self._carrying(arms, schedule, t), grasps,
                                               start=w.compose(s.trajectory.q[0], arms, q_now), reference=reference)
            scale = min(cfg.velocity_scale, cfg.acceleration_scale) * min(
                self.optimizer.phase_scale(p) for p in schedule.phases(t) if p in MOVING_PHASES)
            r = retime(w, JointPath(arms, s.trajectory.q),
                       config=RetimeConfig(limit_scale=scale, check_collisions=True,
                                           check_resolution=self.linear.resolution), checker=checker, q_rest=q_now)
            if not (r.success and r.trajectory is not None) or r.worst_overshoot > 0.02:
                log.info("kept %s segment not retimed (%s)", s.phase, r.status)
                return None
            out[t] = r.trajectory
        return out

    def _carrying(self, arms: tuple[int, ...], schedule: RoundSchedule, t: int) -> tuple[int, ...]:
        """The arms whose carried objects the checks of step ``t`` model: those in a phase of the linear
        planner's :meth:`~lgp_binpick.motion.linear.LinearRoundPlanner.carried_phases` (the transfer; with its
        ``carry_between``, the lift too)."""
        phases = self.linear.carried_phases()
        return tuple(a for j, a in enumerate(arms) if schedule.phase(t, j) in phases)

    def _segments(self, plan: RoundPlan, res: RoundOptimizeResult, schedule: RoundSchedule,
                  sampled: dict | None = None) -> list[MotionSegment]:
        """The optimised round as the executor's segments, one per step, with the linear plan's names and gripper
        commands (the ``sampled`` steps' motions replace the NLP's; a step in which no arm moves holds for its
        hold time)."""
        traj = dict(zip(schedule.moving_steps, res.trajectories, strict=True))
        traj.update(sampled or {})
        cfg = self.optimizer.config
        out: list[MotionSegment] = []
        for t, s in enumerate(plan.segments):
            tr = traj[t] if schedule.moving(t) else JointTrajectory.hold(
                out[-1].trajectory.q[-1], self.optimizer.hold_time(schedule, t), plan.arms)
            if s.phase == "place" and not schedule.moving(t) and cfg.drop_still > 0.0:  # standing still before the open
                out.append(MotionSegment("transfer", JointTrajectory.hold(tr.q[0], cfg.drop_still, plan.arms), ()))
            out.append(MotionSegment(s.phase, tr, s.gripper))
        return out

    def _within_limits(self, segs: list[MotionSegment]) -> bool:
        """Every segment's samples, and its states ``check_dt`` apart, inside the joint position limits (the NLP
        bounds its knots; between them a parabola can pass a limit, and a TOPPRA spline can too)."""
        w = self.workcell
        for s in segs:
            tr = s.trajectory
            idx = w.arm_indices(tr.arms)
            ts = np.append(np.arange(0.0, tr.duration, self.config.check_dt), tr.duration)
            for q in (tr.q, tr.sample(ts)[0]):
                if np.any(q < w.lower[idx] - 1e-9) or np.any(q > w.upper[idx] + 1e-9):
                    log.info("optimised round leaves the joint limits in %s", s.phase)
                    return False
        return True

    def _check(self, segs: list[MotionSegment], action: JointAction, space: ActionSpace,
               schedule: RoundSchedule) -> int | None:
        """The first moving step that collides on the exact meshes at states ``check_dt`` apart, with the
        linear planner's checkers (fingers at the grasp openings; the carrying checker where an arm transfers);
        None if none does."""
        w = self.workcell
        arms, grasps, reference = self._open_hands(action, space)
        q_now = self.linear.start_configuration()  # the other arms are obstacles where they are
        dt = self.config.check_dt
        for t, s in enumerate(segs):
            if not schedule.moving(t):
                continue
            tr = s.trajectory
            ts = np.append(np.arange(0.0, tr.duration, dt), tr.duration)
            qs, _ = tr.sample(ts)
            checker, _ = self.linear._checkers(self._carrying(arms, schedule, t), grasps,
                                               start=w.compose(qs[0], arms, q_now), reference=reference)
            for q in qs:
                if not checker.is_valid(w.compose(q, arms, q_now)):
                    log.info("optimised round collides in step %d (%s)", t, s.phase)
                    return t
        return None
