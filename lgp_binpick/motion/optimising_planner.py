"""The optimisation stage of the IMAPIP loop: sampled segments of a round refined by the CasADi optimiser.

:class:`OptimisingRoundPlanner` (``MotionConfig(planner="optimised")``) wraps the result of
:class:`~lgp_binpick.motion.linear.LinearRoundPlanner` with a sampler (the ``sampling`` planner): every moving
segment whose straight joint motion collided, i.e. the segments OMPL planned and TOPPRA timed, is handed to
:class:`~lgp_binpick.motion.optimize.TrajectoryOptimizer` as a one-phase skeleton (phase ``move``,
per active arm ``JOINT_STATE`` at the segment's first configuration, ``where="start"``, and at its last,
``where="end"``), seeded by the sampled segment *with its TOPPRA timing* (the time-optimal formulation's timed
seed). The optimised knots are retimed by TOPPRA at the limit scale the linear planner uses (``speed`` times
the velocity and acceleration limits), checked against those scaled limits on the trajectory's samples and on
the exact meshes with the pipeline's checker (the arm-arm safety margin included, the fingers at the grasp
openings, as the linear planner checks), and replace the sampled segment only if

* the solve succeeded, the retiming succeeded, the scaled limits hold within ``limit_tolerance`` and the
  whole trajectory is collision-free, and
* the optimised segment is not slower than the sampled one (``max_ratio``).

Otherwise the sampled segment is kept: the documented fallback, counted per round with its reason.

Segments that did not collide are straight min-jerk motions and are kept as they are (the optimiser cannot
shorten a straight rest-to-rest motion below the linear planner's bang-bang-like timing much, and the
sampling planner was not involved). The optimiser's programs depend only on the arm set (one phase, the same
constraint structure), so at most one program per arm set is built, and the planners of one process share them
(``share_programs``); :meth:`OptimisingRoundPlanner.warm_up` builds them outside the timed rounds and records the
build times in ``build_ms``. Building the programs at the loop's scaled limits (a second workcell with 0.5 times
the limits) was tried: no shorter motions, and more results colliding on the exact check with the arm margin.

Per round the planner adds to ``RoundPlanResult.timings_ms`` (the record's ``motion_stages_ms``): ``optimise``
(optimiser solves [ms]; the retiming and checks of the optimised segments are added to ``retime`` and
``check``), ``optimise_build`` (program builds inside the round [ms], 0 after the warm-up),
``segments_optimised`` and ``segments_fallback`` (counts [-]) and ``exec_saved_s`` (execution time saved
against the sampled plan [s]). The fallback reasons are counted in :attr:`OptimisingRoundPlanner.stats`.
"""

from __future__ import annotations

import itertools
import logging
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from lgp_binpick.collision import CollisionChecker
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.motion.linear import LinearRoundPlanner, RoundPlanResult
from lgp_binpick.task import ActionSpace
from lgp_binpick.task.actions import grasp_opening
from lgp_binpick.types import Grasp, JointAction, JointPath, JointTrajectory, MotionSegment, RoundPlan
from lgp_binpick.workcell import Workcell

log = logging.getLogger(__name__)

#: name of the one phase of a segment skeleton
SEGMENT_PHASE = "move"

#: optimisers shared by the planners of one process, by (cell, optimiser settings)
_SHARED: dict[tuple[str, str], object] = {}


def _default_optimizer():
    from lgp_binpick.motion.optimize import OptimizeConfig

    # one phase of 8 intervals (the optimiser's approach / transfer / retreat default); no second formulation:
    # the sampled segment is the fallback
    return OptimizeConfig(intervals={SEGMENT_PHASE: 8}, fallback="")


@dataclass(frozen=True)
class OptimiseStageConfig:
    """Settings of the optimisation stage of the loop.

    Attributes:
        optimizer: the optimiser's settings (:class:`~lgp_binpick.motion.optimize.OptimizeConfig`; default: one
            phase ``move`` of 8 intervals, no fallback formulation).
        check_resolution: largest joint step between states of the exact-mesh re-check [rad].
        limit_tolerance: allowed overshoot of the scaled velocity and acceleration limits on the trajectory's
            samples [-] (0.02 = 2 %).
        limit_repairs: re-timings with limits scaled down by the overshoot [-].
        max_ratio: the optimised segment replaces the sampled one only if its duration is at most this times
            the sampled one's [-].
        end_tolerance: largest distance of the optimised end knots from the segment's configurations [rad];
            within it they are set to them exactly.
        share_programs: planners of the same cell and optimiser settings in one process share one optimiser
            and its built programs (the episodes of an experiment worker build them once).
        warm_up_max_arms: :meth:`OptimisingRoundPlanner.warm_up` builds the programs of every arm set of at
            most this many arms [-] (None: every arm set of the cell; larger sets are built when first needed,
            timed as ``optimise_build``).
    """

    optimizer: object = field(default_factory=_default_optimizer)
    check_resolution: float = 0.02
    limit_tolerance: float = 0.02
    limit_repairs: int = 2
    max_ratio: float = 1.0
    end_tolerance: float = 2e-3
    warm_up_max_arms: int | None = None
    share_programs: bool = True

    def __post_init__(self):
        for k in ("check_resolution", "max_ratio", "end_tolerance"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v > 0):
                raise InvalidInputError(f"OptimiseStageConfig.{k} must be finite and > 0, got {v}")
        if not (np.isfinite(self.limit_tolerance) and self.limit_tolerance >= 0) or self.limit_repairs < 0:
            raise InvalidInputError("OptimiseStageConfig.limit_tolerance and limit_repairs must be >= 0")
        if self.warm_up_max_arms is not None and self.warm_up_max_arms < 0:
            raise InvalidInputError(
                f"OptimiseStageConfig.warm_up_max_arms must be >= 0, got {self.warm_up_max_arms}"
            )


@dataclass(frozen=True)
class SegmentOutcome:
    """What the optimisation stage did with one sampled segment.

    Attributes:
        phase: the segment's phase name.
        replaced: the optimised segment replaced the sampled one.
        reason: ``optimised`` or the fallback reason (``solve:<status>``, ``retime:<status>``, ``limits``,
            ``collision``, ``slower``).
        sampled_s, optimised_s: execution times [s] (``optimised_s`` is NaN when nothing was retimed).
        solve_ms, retime_ms, check_ms, build_ms: compute times [ms].
    """

    phase: str
    replaced: bool
    reason: str
    sampled_s: float
    optimised_s: float = float("nan")
    solve_ms: float = 0.0
    retime_ms: float = 0.0
    check_ms: float = 0.0
    build_ms: float = 0.0


def is_straight(traj: JointTrajectory, tol: float = 1e-7) -> bool:
    """Whether a trajectory moves along the straight joint segment between its ends (a min-jerk segment of
    the linear planner) [tol: rad]; a sampled, TOPPRA-timed segment is not."""
    q = np.asarray(traj.q, float)
    d = q[-1] - q[0]
    n = float(np.linalg.norm(d))
    if n < 1e-12:
        return bool(np.max(np.abs(q - q[0])) <= tol)
    u = d / n
    r = q - q[0]
    off = r - np.outer(r @ u, u)
    return bool(np.max(np.linalg.norm(off, axis=1)) <= tol)


def limit_ratio(workcell: Workcell, traj: JointTrajectory, scale: float) -> float:
    """Largest ``|q̇| / (scale v_max)`` and ``|q̈| / (scale a_max)`` over the trajectory's samples [-]."""
    idx = workcell.arm_indices(traj.arms)
    v = scale * workcell.velocity_limit[idx]
    a = scale * workcell.acceleration_limit[idx]
    return float(max(np.max(np.abs(traj.qd) / v), np.max(np.abs(traj.qdd) / a)))


def segment_skeleton(
    action: JointAction,
    workcell: Workcell,
    q_first: np.ndarray,
    q_last: np.ndarray,
    arms: Sequence[int],
    round_index: int = 0,
    end_tolerance: float = 1e-3,
):
    """The one-phase skeleton of a segment: per active arm, the joints at ``q_first`` (``where="start"``) and
    at ``q_last`` (``where="end"``) (both (7 * len(arms),) [rad], arms in ``arms`` order)."""
    from lgp_binpick.skeleton import ConstraintKind, PhaseSpec, Skeleton

    arms = tuple(arms)
    first = {k: np.asarray(q_first[7 * i : 7 * i + 7], float) for i, k in enumerate(arms)}
    last = {k: np.asarray(q_last[7 * i : 7 * i + 7], float) for i, k in enumerate(arms)}

    def joints(ctx):
        return [
            ctx.spec(f"{SEGMENT_PHASE}_start", ConstraintKind.JOINT_STATE, first[ctx.arm], where="start"),
            ctx.spec(
                f"{SEGMENT_PHASE}_end",
                ConstraintKind.JOINT_STATE,
                last[ctx.arm],
                where="end",
                tolerance=end_tolerance,
            ),
        ]

    return Skeleton.from_action(
        action, workcell, q_start=first, round_index=round_index, phases=[PhaseSpec(SEGMENT_PHASE, joints)]
    )


class OptimisingRoundPlanner:
    """The ``sampling`` round planner with its sampled segments refined by trajectory optimisation.

    Args:
        workcell, checker: the cell and the pipeline's planning checker (the exact-mesh re-check).
        linear: the wrapped planner (a :class:`~lgp_binpick.motion.linear.LinearRoundPlanner` with a sampler).
        config: settings of the stage.
    """

    def __init__(
        self,
        workcell: Workcell,
        checker: CollisionChecker,
        linear: LinearRoundPlanner,
        config: OptimiseStageConfig | None = None,
    ):
        from lgp_binpick.motion.optimize import TrajectoryOptimizer

        if linear.sampler is None:
            raise InvalidInputError(
                "OptimisingRoundPlanner wraps a LinearRoundPlanner with a sampler (planner='sampling')"
            )
        self.workcell = workcell
        self.checker = checker
        self.linear = linear
        self.config = config or OptimiseStageConfig()
        key = (repr(workcell.spec), repr(self.config.optimizer))
        opt = _SHARED.get(key) if self.config.share_programs else None
        if opt is None:
            # the programs depend on the cell's model and limits only, not on this Workcell instance
            opt = TrajectoryOptimizer(workcell, self.config.optimizer)
            if self.config.share_programs:
                _SHARED[key] = opt
        self.optimizer = opt
        #: program build times [ms] by arm set
        self.build_ms: dict[tuple[int, ...], float] = {}
        #: counts over all rounds: ``segments`` (sampled segments seen) and one entry per outcome reason
        self.stats: Counter = Counter()
        #: the outcome of every sampled segment, in order
        self.outcomes: list[SegmentOutcome] = []
        #: the wrapped planner's last successful plan (before optimisation), for inspection
        self.last_sampled: RoundPlan | None = None
        self._round = 0

    @property
    def speed(self) -> float:
        """The linear planner's fraction of the joint limits [-]."""
        return self.linear.speed

    # ------------------------------------------------------------------------------------------ build
    def _dummy_action(self, arms: Sequence[int]) -> JointAction:
        g = Grasp(np.zeros(3), 0.0, 0.0)
        return JointAction(tuple(g if k in arms else None for k in range(self.workcell.n_arms)))

    def build(self, arms: Sequence[int]) -> float:
        """Build (or take from the cache) the program of the arm set ``arms``; its build time [ms] (0 if cached)."""
        arms = tuple(sorted(arms))
        w = self.workcell
        q = np.concatenate([w.arm(k).home for k in arms])
        sk = segment_skeleton(self._dummy_action(arms), w, q, q, arms)
        n = self.optimizer.builds
        t0 = time.perf_counter()
        self.optimizer.build(sk)
        ms = 1e3 * (time.perf_counter() - t0) if self.optimizer.builds > n else 0.0
        if ms > 0:
            self.build_ms[arms] = ms
            log.info("optimiser program of arms %s built in %.0f ms", arms, ms)
        return ms

    def warm_up(self, max_arms: int | None = None) -> dict[tuple[int, ...], float]:
        """Build the programs of every arm set of at most ``max_arms`` arms (``config.warm_up_max_arms`` by
        default, every arm set of the cell if None) and the checker's convex hulls; returns the build times [ms]
        by arm set (of the programs this planner built: shared ones are built once per process)."""
        self.checker.convex_geometry_model()  # the optimiser reports convex-hull clearances with the checker
        m = self.config.warm_up_max_arms if max_arms is None else int(max_arms)
        m = self.workcell.n_arms if m is None else m
        for r in range(1, min(m, self.workcell.n_arms) + 1):
            for arms in itertools.combinations(range(self.workcell.n_arms), r):
                self.build(arms)
        return dict(self.build_ms)

    # ------------------------------------------------------------------------------------------ plan
    def plan(self, action: JointAction, space: ActionSpace) -> RoundPlanResult:
        """Plan ``action`` with the wrapped planner, then optimise its sampled segments (see the module doc)."""
        res = self.linear.plan(action, space)
        if not res.success or res.plan is None:
            return res
        w = self.workcell
        plan = res.plan
        self.last_sampled = plan
        arms = plan.arms
        choice = space.choice_of(action)
        openings = {c.arm: grasp_opening(w, c.grasp) for c in choice}
        timings = dict(res.timings_ms)
        for k in ("optimise", "optimise_build", "segments_optimised", "segments_fallback", "exec_saved_s"):
            timings[k] = 0.0
        segs = list(plan.segments)
        try:
            for k, o in openings.items():
                w.set_gripper(k, o)
            for i, seg in enumerate(segs):
                tr = seg.trajectory
                if len(tr.t) < 3 or is_straight(tr):
                    continue
                out, new = self._optimise_segment(action, seg, arms)
                self.outcomes.append(out)
                self.stats["segments"] += 1
                self.stats[out.reason] += 1
                timings["optimise"] += out.solve_ms
                timings["optimise_build"] += out.build_ms
                timings["retime"] = timings.get("retime", 0.0) + out.retime_ms
                timings["check"] = timings.get("check", 0.0) + out.check_ms
                if out.replaced:
                    segs[i] = new
                    timings["segments_optimised"] += 1
                    timings["exec_saved_s"] += out.sampled_s - out.optimised_s
                else:
                    timings["segments_fallback"] += 1
        finally:
            w.open_grippers()
        self._round += 1
        new_plan = RoundPlan(plan.action, tuple(segs), timings, delays=plan.delays)
        return replace(res, plan=new_plan, timings_ms=timings)

    def _optimise_segment(self, action: JointAction, seg: MotionSegment, arms: tuple[int, ...]):
        cfg, w = self.config, self.workcell
        tr = seg.trajectory
        q_a, q_b = np.array(tr.q[0]), np.array(tr.q[-1])
        T_s = tr.duration
        sk = segment_skeleton(
            action, w, q_a, q_b, arms, self._round, end_tolerance=min(1e-3, cfg.end_tolerance)
        )
        # the optimiser's exact-mesh check (and its repairs) use the pipeline's checker: its arm-arm margin, and
        # the fingers at this round's openings
        self.optimizer.checker = self.checker
        t0 = time.perf_counter()
        r = self.optimizer.solve(sk, seed=tr)
        solve_ms = 1e3 * (time.perf_counter() - t0)
        build_ms = float(r.timings_ms.get("build", 0.0))
        solve_ms -= build_ms
        if not r.success or r.path is None:
            return SegmentOutcome(
                seg.phase, False, f"solve:{r.status.value}", T_s, solve_ms=solve_ms, build_ms=build_ms
            ), None
        q = np.array(r.path.q)
        if max(np.max(np.abs(q[0] - q_a)), np.max(np.abs(q[-1] - q_b))) > cfg.end_tolerance:
            return SegmentOutcome(
                seg.phase, False, "solve:ends", T_s, solve_ms=solve_ms, build_ms=build_ms
            ), None
        q[0], q[-1] = q_a, q_b  # the neighbouring segments start and end exactly there
        retime_ms = check_ms = 0.0
        reason, best = "", None
        # the spline parameter: chord length (as the sampled paths), then the optimiser's knot times if that
        # spline is invalid or slower than the sampled segment
        for s_param in (None, np.asarray(r.times, float)):
            t1 = time.perf_counter()
            traj, why = self._retime(q, arms, s_param, self.linear.phase_speed(seg.phase))
            retime_ms += 1e3 * (time.perf_counter() - t1)
            if traj is not None:
                t2 = time.perf_counter()
                full = np.array([w.compose(x, arms) for x in traj.q])
                ok = self.checker.path_valid(full, cfg.check_resolution)
                check_ms += 1e3 * (time.perf_counter() - t2)
                why = "" if ok else "collision"
                if ok and traj.duration > cfg.max_ratio * T_s:
                    why = "slower"
                if ok and (best is None or traj.duration < best.duration):
                    best = traj
            if not why:
                break
            reason = reason or why
        times = dict(solve_ms=solve_ms, retime_ms=retime_ms, check_ms=check_ms, build_ms=build_ms)
        if best is None or best.duration > cfg.max_ratio * T_s:
            d = best.duration if best is not None else float("nan")
            return SegmentOutcome(
                seg.phase, False, reason if best is None else "slower", T_s, d, **times
            ), None
        traj = best
        return SegmentOutcome(seg.phase, True, "optimised", T_s, traj.duration, **times), MotionSegment(
            seg.phase, traj, seg.gripper
        )

    def _retime(self, q: np.ndarray, arms: tuple[int, ...], s: np.ndarray | None, speed: float | None = None):
        """TOPPRA at ``speed`` (the loop's limit scale by default: the segment's, with a ``carry_speed``),
        re-timed with smaller limits while the samples overshoot the scaled limits by more than
        ``limit_tolerance``; (trajectory, '') or (None, reason)."""
        from lgp_binpick.motion.retime import RetimeConfig, retime

        cfg, w = self.config, self.workcell
        speed = self.speed if speed is None else speed
        scale = speed
        for _ in range(cfg.limit_repairs + 1):
            rr = retime(
                w,
                JointPath(arms, q),
                s=s,
                config=RetimeConfig(limit_scale=scale, check_collisions=False),
                checker=self.checker,
            )
            if not rr.success or rr.trajectory is None:
                return None, f"retime:{rr.status.value}"
            ratio = limit_ratio(w, rr.trajectory, speed)
            if ratio <= 1 + cfg.limit_tolerance:
                return rr.trajectory, ""
            scale = scale / ratio * (1 - 0.25 * cfg.limit_tolerance)
        return None, "limits"
