"""From a goal skeleton to an executable plan: optimise (CasADi + IPOPT), retime (TOPPRA), assemble segments.

:meth:`GoalPlanner.plan` takes a :class:`~lgp_binpick.goals.skeletons.GoalSkeleton` and

1. optimises its skeleton with :class:`~lgp_binpick.motion.optimize.TrajectoryOptimizer` (the paper's Eq. 1:
   time-optimal, joint limits, the skeleton's named constraints, sphere collisions), seeded phase by phase
   with the straight joint motion between the goal's IK waypoints; the program is built once per skeleton
   *structure* and reused (another seed, object or target is a new solve, not a new build);
2. retimes every moving phase with TOPPRA (:func:`~lgp_binpick.motion.retime.retime`), rest to rest, at the
   phase's speed (the limit scale: slow near contact), re-checked on the exact meshes;
3. assembles a :class:`~lgp_binpick.types.RoundPlan`: one segment per phase, the phases that do not move held
   for ``hold_time`` [s] while the gripper acts, each segment carrying the goal's gripper commands;
4. given the problem, checks the timed motion against the objects on the table, and the carried object against
   them (:func:`~lgp_binpick.goals.objects.check_objects`: Coal, exact link meshes; the optimiser does not
   model the objects), a hit failing the plan with status ``object_collision`` and the pair named
   (``phase 'transfer': collision/a0-object1 (...)``).

A failure at any step is a failed :class:`GoalPlan` whose message names the step and, for the optimiser,
every violated constraint *with its phase* (``phase 'hover': round0/a0/above_plane (0.2)``). Nothing here
imports MuJoCo: :func:`~lgp_binpick.goals.run.execute_goal` executes and scores the plan.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace
from enum import StrEnum

import numpy as np

from lgp_binpick.collision import CollisionChecker
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.goals.skeletons import GoalSkeleton
from lgp_binpick.motion.optimize import OptimizeConfig, OptimizeResult, TrajectoryOptimizer
from lgp_binpick.motion.retime import RetimeConfig, retime
from lgp_binpick.types import JointPath, JointTrajectory, MotionSegment, RoundPlan

log = logging.getLogger(__name__)


def _goal_optimizer() -> OptimizeConfig:
    # the goal kinds' phases; the contact phases are short straight lines
    return OptimizeConfig(intervals={"approach": 8, "descend": 3, "lift": 3, "transfer": 8, "lower": 3, "retreat": 3,
                                     "home": 6, "meet": 8, "take": 3, "separate": 3}, default_intervals=6,
                          margin_arms=0.01)


class GoalPlanStatus(StrEnum):
    """Outcome of :meth:`GoalPlanner.plan`."""

    SUCCESS = "success"
    SETUP_FAILED = "setup_failed"  # the goal has no skeleton (no reachable grasp or pose)
    OPTIMISE_FAILED = "optimise_failed"  # the optimiser found no motion satisfying every named constraint
    RETIME_FAILED = "retime_failed"  # TOPPRA found no timing within the limits, or the timed motion collides
    OBJECT_COLLISION = "object_collision"  # the timed motion hits an object on the table (goals/objects.py)


@dataclass(frozen=True)
class GoalPlanConfig:
    """Settings of the :class:`GoalPlanner`.

    Attributes:
        optimizer: the optimiser's settings (default: the goal phases' intervals, 8 for free motions, 3 for the
            vertical ones).
        speed: limit scale of the retiming of phases the goal gives no speed [-].
        hold_time: duration of a phase that does not move (the gripper acts) [s].
        check_resolution: joint step of the exact-mesh re-check of the timed motion [rad].
        straight_step: largest TCP step between the IK points of a straight phase [m]
            (:meth:`GoalPlanner.straight_path`).
        limit_overshoot: largest excursion of a retimed phase beyond a joint limit that is clipped [rad]
            (a larger one fails the plan; the spline through knots at a limit overshoots it by about 1 mrad).
        object_tolerance: penetration depth of an arm or a carried object into an object on the table that the
            object check lets pass [m] (settled objects rest against each other).
    """

    optimizer: OptimizeConfig = field(default_factory=_goal_optimizer)
    speed: float = 0.5
    hold_time: float = 1.0
    check_resolution: float = 0.02
    straight_step: float = 0.01
    limit_overshoot: float = 0.01
    object_tolerance: float = 0.001

    def __post_init__(self):
        if not (np.isfinite(self.speed) and 0 < self.speed <= 1):
            raise InvalidInputError(f"GoalPlanConfig.speed must be in (0, 1], got {self.speed}")
        if not (np.isfinite(self.hold_time) and self.hold_time > 0):
            raise InvalidInputError(f"GoalPlanConfig.hold_time must be > 0 [s], got {self.hold_time}")
        if not (np.isfinite(self.check_resolution) and self.check_resolution > 0):
            raise InvalidInputError(f"GoalPlanConfig.check_resolution must be > 0 [rad], got {self.check_resolution}")
        if not (np.isfinite(self.object_tolerance) and self.object_tolerance >= 0):
            raise InvalidInputError(f"GoalPlanConfig.object_tolerance must be >= 0 [m], got {self.object_tolerance}")


@dataclass(frozen=True)
class GoalPlan:
    """An executable plan of a goal, or why there is none.

    Attributes:
        success: every step succeeded; ``plan`` is executable.
        status: :class:`GoalPlanStatus`.
        plan: the round (None on failure).
        goal: the goal skeleton it realises.
        optimized: the optimiser's result (None when the set-up failed).
        violated: (constraint name, phase, violation [m or rad]) of every violated constraint of a failed solve.
        message: what happened, naming the phase of a failure.
        timings_ms: ``setup`` (building the goal skeleton, when measured by the caller), ``optimise``,
            ``retime``, ``objects`` (the object check) [ms]; ``iterations`` of the solver [-].
    """

    success: bool
    status: GoalPlanStatus
    plan: RoundPlan | None
    goal: GoalSkeleton
    optimized: OptimizeResult | None = None
    violated: tuple[tuple[str, str, float], ...] = ()
    message: str = ""
    timings_ms: dict = field(default_factory=dict, compare=False)

    @property
    def duration(self) -> float:
        """Execution time of the plan [s] (inf without one)."""
        return self.plan.duration if self.plan is not None else float("inf")


class GoalPlanner:
    """Optimises, retimes and assembles goal skeletons on one workcell (the programs are built once).

    Args:
        workcell: the cell.
        config: settings.
        checker: collision checker of the retiming (the workcell's by default).
    """

    def __init__(self, workcell, config: GoalPlanConfig | None = None, checker=None):
        self.workcell = workcell
        self.config = config or GoalPlanConfig()
        self.checker = checker or CollisionChecker(workcell)
        self.optimizer = TrajectoryOptimizer(workcell, self.config.optimizer)

    def seed(self, goal: GoalSkeleton) -> dict[str, JointPath]:
        """The optimiser's seed: per moving phase, the straight joint motion between the goal's waypoints."""
        sk = goal.skeleton
        prev = np.asarray(goal.q_start, float)
        out = {}
        for name in sk.moving_phases:
            q = np.asarray(goal.waypoints[name], float)
            out[name] = JointPath(sk.arms, np.vstack([prev, q]))
            prev = q
        return out

    def plan(self, goal: GoalSkeleton, q_rest=None, problem=None) -> GoalPlan:
        """Optimise, retime, assemble and check ``goal`` (see the module docstring).

        Args:
            goal: the goal skeleton.
            q_rest: full configuration of the cell at the start, giving the arms the skeleton does not move [rad]
                (home by default).
            problem: the objects on the table at the start, checked against the timed motion (None: not checked;
                :func:`~lgp_binpick.goals.run.run_goal` passes its problem).
        """
        gp = self._plan(goal, q_rest)
        if problem is None or not gp.success:
            return gp
        from lgp_binpick.goals.objects import check_objects

        cfg, w = self.config, self.workcell
        q_full = self._q_full(goal, q_rest)
        timings = dict(gp.timings_ms)
        t2 = time.perf_counter()
        hit = check_objects(w, problem, gp.plan, q_full, cfg.check_resolution, cfg.object_tolerance)
        timings["objects"] = 1e3 * (time.perf_counter() - t2)
        if hit is None:
            return replace(gp, timings_ms=timings)
        msg = f"object check: {hit.message}"
        return GoalPlan(False, GoalPlanStatus.OBJECT_COLLISION, None, goal, gp.optimized,
                        ((hit.name, hit.phase, hit.depth),), msg, timings)

    def _q_full(self, goal: GoalSkeleton, q_rest) -> np.ndarray:
        w = self.workcell
        q_full = w.q_home.copy() if q_rest is None else w.check_q(q_rest, "q_rest")
        q_full[w.arm_indices(goal.skeleton.arms)] = goal.q_start
        return q_full

    def _plan(self, goal: GoalSkeleton, q_rest=None) -> GoalPlan:
        """Optimise, retime and assemble (steps 1-3)."""
        cfg, w = self.config, self.workcell
        if not goal.success:
            return GoalPlan(False, GoalPlanStatus.SETUP_FAILED, None, goal, message=f"no skeleton: {goal.reason}")
        sk = goal.skeleton
        q_full = self._q_full(goal, q_rest)
        t0 = time.perf_counter()
        res = self.optimizer.solve(sk, self.seed(goal), q_full)
        t_opt = 1e3 * (time.perf_counter() - t0)
        timings = {"optimise": t_opt, "iterations": int(res.timings_ms.get("iterations", res.iterations)),
                   "build": float(res.timings_ms.get("build", 0.0))}
        if not res.success:
            violated = tuple((v.name, v.phase, float(v.value)) for v in res.violations if v.phase)
            where = "; ".join(f"phase {p!r}: {n} ({v:.2g})" for n, p, v in violated[:5])
            msg = f"optimiser: {res.status.value}: {where or res.message}"
            return GoalPlan(False, GoalPlanStatus.OPTIMISE_FAILED, None, goal, res, violated, msg, timings)
        t1 = time.perf_counter()
        segments = []
        q_end = np.asarray(goal.q_start, float)
        for p in sk.phases:
            grip = goal.gripper.get(p.name, ())
            if p.moves:
                knots = res.phase_path(p.name)
                speed = float(goal.speeds.get(p.name, cfg.speed))
                # a straight phase runs along its TCP line; if that fails (IK, limits) the optimiser's knots
                paths = [self.straight_path(knots, q_full), knots] if p.name in goal.straight else [knots]
                traj, why = None, ""
                for path in paths:
                    if path is None:
                        why = "no IK along its straight TCP line"
                        continue
                    rt = retime(w, path, config=RetimeConfig(limit_scale=speed, check_resolution=cfg.check_resolution),
                                checker=self.checker, q_rest=q_full)
                    traj = self._within_limits(rt.trajectory) if rt.success else None
                    if traj is not None:
                        break
                    why = rt.message if not rt.success else (
                        f"the spline leaves the joint limits by more than {cfg.limit_overshoot} rad")
                if traj is None:
                    timings["retime"] = 1e3 * (time.perf_counter() - t1)
                    return GoalPlan(False, GoalPlanStatus.RETIME_FAILED, None, goal, res, (),
                                    f"retiming of phase {p.name!r}: {why}", timings)
                q_end = traj.q[-1]
            else:
                traj = JointTrajectory.hold(q_end, cfg.hold_time, sk.arms)
            segments.append(MotionSegment(p.name, traj, tuple(grip)))
        timings["retime"] = 1e3 * (time.perf_counter() - t1)
        plan = RoundPlan(sk.action, tuple(segments), dict(timings))
        msg = f"planned {len(segments)} phases, {plan.duration:.2f} s; optimiser: {res.message}"
        log.info("goal %s: %s", goal.info.get("goal", "?"), msg)
        return GoalPlan(True, GoalPlanStatus.SUCCESS, plan, goal, res, (), msg, timings)

    def _within_limits(self, traj: JointTrajectory) -> JointTrajectory | None:
        """The trajectory with its positions clipped to the joint limits where the cubic spline through knots at
        a limit overshoots it by at most ``limit_overshoot`` [rad] (the executor rejects any excursion); None
        for a larger one."""
        idx = self.workcell.arm_indices(traj.arms)
        lo, hi = self.workcell.lower[idx], self.workcell.upper[idx]
        over = float(np.max(np.maximum(lo - traj.q, traj.q - hi)))
        if over <= 0.0:
            return traj
        if over > self.config.limit_overshoot:
            return None
        return JointTrajectory(traj.arms, traj.t, np.clip(traj.q, lo, hi), traj.qd, traj.qdd, traj.phases)

    def straight_path(self, path: JointPath, q_full: np.ndarray) -> JointPath | None:
        """The phase's motion as straight TCP lines: every arm's TCP pose interpolated along the SE(3) geodesic
        between the optimised first and last knots, at most ``straight_step`` [m] apart, each solved by IK from
        the point of the straight joint line between the knots at the same fraction (None if an IK fails). Seeded
        from the previous point instead, the IK kept the first knot's posture of the redundant arm and the last
        step swung to the last knot's: the retimed lowering of ``tray_case(0)``'s second slot dipped 21 mm below
        its end (found by the object check: the fingers in the tray's floor). The optimiser's knots of a short vertical phase lie on its line,
        but the spline through three intervals swings between them (a 2.5 mm dip of the fingers back onto a
        released object, seen on ``bench goals`` seed 3)."""
        import pinocchio as pin

        from lgp_binpick.kinematics import IKConfig, solve_ik

        w, cfg = self.workcell, self.config
        q0, q1 = path.q[0], path.q[-1]
        poses = []
        for i, a in enumerate(path.arms):
            sl = slice(7 * i, 7 * i + 7)
            poses.append((w.tcp_pose(w.compose(q0[sl], [a], q_full), a), w.tcp_pose(w.compose(q1[sl], [a], q_full), a)))
        dist = max(float(np.linalg.norm(b.translation - c.translation)) for c, b in poses)
        n = max(2, int(np.ceil(dist / cfg.straight_step)))
        out = [q0]
        cur = q0.copy()
        ikc = IKConfig(restarts=0)
        for s in np.linspace(0.0, 1.0, n + 1)[1:-1]:
            nxt = cur.copy()
            for i, a in enumerate(path.arms):
                sl = slice(7 * i, 7 * i + 7)
                seed = (1.0 - s) * q0[sl] + s * q1[sl]  # the joint line: the redundancy drifts from q0's to q1's
                r = solve_ik(w, a, pin.SE3.Interpolate(poses[i][0], poses[i][1], float(s)), seed, ikc)
                if not r.success:
                    return None
                nxt[sl] = r.q
            out.append(nxt)
            cur = nxt
        out.append(q1)
        return JointPath(path.arms, np.array(out))

    def with_config(self, **changes) -> GoalPlanner:
        """A planner with some settings changed (sharing nothing built)."""
        return GoalPlanner(self.workcell, replace(self.config, **changes), self.checker)
