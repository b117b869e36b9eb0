"""The loop's round planner: the pick motions of one joint action as straight joint-space segments.

:class:`LinearRoundPlanner` plans a round (home, pre-grasp, grasp, lift, drop, home per arm) as straight
segments between IK waypoints, collision-checked with Coal and timed on the min-jerk profile
(:func:`min_jerk_segment`, :func:`path_trajectory`); with a sampler, OMPL plans the segments whose straight
motion collides and TOPPRA times them. Its result is a :class:`RoundPlanResult` with a
:class:`RoundPlanStatus`. The checks of its settings (:func:`check_sampling_budget`,
:func:`check_sampling_resolution`, :func:`check_carry_speed`, :func:`check_sampled_carriers`) are shared with
:class:`~lgp_binpick.loop.config.MotionConfig`.
"""

from __future__ import annotations

import logging
import time
import weakref
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from types import EllipsisType

import numpy as np

from lgp_binpick.collision import CapsuleFit, CollisionChecker
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.motion.checkers import (
    carrying_checker,
    fit_carried,
    set_carried,
    set_carried_bound,
    set_carried_reference,
)
from lgp_binpick.task import ActionSpace
from lgp_binpick.task.actions import grasp_opening
from lgp_binpick.types import PICK_PHASES, Grasp, JointAction, JointTrajectory, MotionSegment, RoundPlan
from lgp_binpick.workcell import Workcell

log = logging.getLogger(__name__)


class RoundPlanStatus(StrEnum):
    """How planning one joint action's round ended (:class:`RoundPlanResult`)."""

    SUCCESS = "success"
    IK_FAILED = "ik_failed"
    COLLISION = "collision"
    PLANNER_FAILED = "planner_failed"


@dataclass(frozen=True)
class RoundPlanResult:
    """Result of planning one joint action.

    Attributes:
        success, status: outcome; phase: the phase that failed ('' on success).
        plan: the round plan on success.
        timings_ms: compute time per stage [ms]; a staggered plan adds ``waves``, its number of waves [-].
    """

    success: bool
    status: RoundPlanStatus
    plan: RoundPlan | None = None
    phase: str = ""
    timings_ms: dict = field(default_factory=dict)


def min_jerk_segment(q0: np.ndarray, q1: np.ndarray, vmax: np.ndarray, amax: np.ndarray, dt: float = 0.02,
                     min_duration: float = 0.0, arms: Sequence[int] = ()) -> JointTrajectory:
    """A rest-to-rest straight joint motion q0 -> q1 on the min-jerk profile s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5.

    Its duration T is the smallest for which every joint stays within ``vmax`` [rad/s] and ``amax``
    [rad/s^2]: peak velocity 15/8 |dq| / T and peak acceleration 10 / sqrt(3) |dq| / T^2.
    """
    dq = np.asarray(q1, float) - np.asarray(q0, float)
    a = np.abs(dq)
    T = max(min_duration, float(np.max(1.875 * a / vmax)), float(np.sqrt(np.max(5.7735 * a / amax))), 1e-3)
    n = max(2, int(np.ceil(T / dt)) + 1)
    t = np.linspace(0.0, T, n)
    tau = t / T
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    sd = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / T
    sdd = (60 * tau - 180 * tau**2 + 120 * tau**3) / T**2
    return JointTrajectory(tuple(arms), t, q0 + s[:, None] * dq, sd[:, None] * dq, sdd[:, None] * dq)


def path_trajectory(path: np.ndarray, vmax: np.ndarray, amax: np.ndarray, dt: float = 0.02,
                    arms: Sequence[int] = ()) -> JointTrajectory:
    """Time a piecewise-linear joint path (K, dof) rest to rest with one min-jerk profile of its arc length.

    The arc length sigma is measured per segment as max_j |dq_j| / vmax_j [s at full speed], so that
    |dq_j/dsigma| <= vmax_j; the profile sigma(t) has peak rate 1.875 L / T <= 1 and peak acceleration
    5.77 L / T^2 <= min_j(amax_j / vmax_j). Corners of the path are passed at speed (the PD tracking
    rounds them); velocities are exact, accelerations are finite differences.
    """
    P = np.asarray(path, float)
    if len(P) == 2:
        return min_jerk_segment(P[0], P[1], vmax, amax, dt, arms=arms)
    seg = np.max(np.abs(np.diff(P, axis=0)) / vmax, axis=1)
    u = np.concatenate([[0.0], np.cumsum(seg)])
    L = float(u[-1])
    if L <= 0:
        return min_jerk_segment(P[0], P[-1], vmax, amax, dt, arms=arms)
    a_rate = float(np.min(amax / vmax))
    T = max(1.875 * L, float(np.sqrt(5.7735 * L / a_rate)), 1e-3)
    n = max(2, int(np.ceil(T / dt)) + 1)
    t = np.linspace(0.0, T, n)
    tau = t / T
    sig = L * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    sigd = L * (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / T
    q = np.column_stack([np.interp(sig, u, P[:, j]) for j in range(P.shape[1])])
    k = np.clip(np.searchsorted(u, sig, side="right") - 1, 0, len(seg) - 1)
    slope = np.diff(P, axis=0) / np.where(seg > 0, seg, 1.0)[:, None]
    qd = slope[k] * sigd[:, None]
    qd[0] = qd[-1] = 0.0
    qdd = np.gradient(qd, t, axis=0)
    return JointTrajectory(tuple(arms), t, q, qd, qdd)


def check_sampled_carriers(n: int | None) -> None:
    """Raise :class:`~lgp_binpick.errors.InvalidInputError` unless ``n`` is None or an arm count >= 0
    (``MotionConfig.sampled_carriers``, ``LinearRoundPlanner(sampled_carriers=...)``)."""
    if n is not None and (not isinstance(n, int | np.integer) or isinstance(n, bool) or n < 0):
        raise InvalidInputError(f"sampled_carriers must be a count of arms >= 0 or None (no limit), got {n!r}")


def check_sampling_budget(checks: int, time_limit: float) -> None:
    """Raise unless ``checks`` is a positive integer [collision checks] and ``time_limit`` a positive number
    of seconds (``MotionConfig.sampling_checks``, ``sampling_time_limit``)."""
    if not isinstance(checks, int | np.integer) or isinstance(checks, bool) or checks < 1:
        raise InvalidInputError(f"sampling_checks must be a positive integer count of collision checks, got {checks!r}")
    if not (np.isfinite(time_limit) and time_limit > 0):
        raise InvalidInputError(f"sampling_time_limit must be a positive number of seconds (the wall-clock cap), got {time_limit}")


def check_sampling_resolution(resolution: float | None) -> None:
    """Raise :class:`~lgp_binpick.errors.InvalidInputError` unless ``resolution`` is None or a joint step > 0
    [rad] (``MotionConfig.sampling_resolution``, ``LinearRoundPlanner(sampling_resolution=...)``)."""
    if resolution is not None and not (np.isfinite(resolution) and resolution > 0):
        raise InvalidInputError(f"sampling_resolution must be a joint step > 0 [rad] or None, got {resolution}")


def check_carry_speed(carry_speed: float | None) -> None:
    """Raise :class:`~lgp_binpick.errors.InvalidInputError` unless ``carry_speed`` is None or a fraction of
    the joint limits in (0, 1] (``MotionConfig.carry_speed``, ``LinearRoundPlanner(carry_speed=...)``)."""
    if carry_speed is not None and not (np.isfinite(carry_speed) and 0.0 < carry_speed <= 1.0):
        raise InvalidInputError(f"carry_speed must be a fraction of the limits in (0, 1] or None, got {carry_speed}")


#: the :func:`carrying_checker` of each workcell, arm set and capsule setting, shared by the planners of one
#: process: building one copies the geometry model and its broadphase (about 7 ms), once per cell, not per episode
_CARRYING: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


class LinearRoundPlanner:
    """Straight joint-space motions between IK waypoints for all active arms at once.

    Waypoints per arm: home -> pre-grasp -> grasp -> lift (``gripper.lift_height`` [m] straight up) ->
    above its drop zone (``gripper.transfer_height`` [m]) -> home. All active arms move together, segment
    by segment, each segment timed by the slowest joint (min-jerk, ``speed`` times the joint limits). Every
    segment is checked for collision with Coal at ``resolution`` [rad]; a colliding segment fails the plan
    with the phase's name. This is the library's fast baseline planner.

    Args:
        workcell, checker: the cell.
        speed: fraction of the velocity and acceleration limits [-].
        resolution: collision-check resolution [rad].
        hold: duration of the gripper close and open phases [s].
        sampling_resolution: the resolution the sampled steps' OMPL queries search at [rad] (their
            ``PlannerConfig.search_resolution``; None: the planner's resolution).
        sampling_checks, sampling_time_limit: each OMPL query's budget [collision checks] and wall-clock
            cap [s] (``PlannerConfig.max_checks``, ``time_limit``); ``capped`` counts the queries the cap
            stopped, over the planner's life.
        carry_speed: fraction of the limits for the segments in which an arm holds its object off the
            floor (``lift``, ``transfer``; in a staggered round, every step in which some arm lifts or
            transfers); None: ``speed``. A pinched object swings about the closing axis under the hand's
            acceleration, which only the pads' friction resists (:meth:`phase_speed`).
        arm_margin, wall_margin: the margins [m] of the checkers built for the carrying steps
            (:func:`carrying_checker`); ``checker`` has its own.
        sampled_carriers: a step in which more than this many arms transfer their objects is not sampled
            where its straight motion collides: the plan fails there (``collision``, phase ``transfer``) and
            the loop tries its next joint action (``MotionConfig.sampled_carriers``); None: no limit. This is
            the rule of :meth:`plan` and :meth:`plan_rest` unless a call gives its own (the ``round`` planner
            gives its stage's, :attr:`~lgp_binpick.motion.round_planner.RoundStageConfig.sampled_carriers`);
            :attr:`stats` ``["sampled_carriers"]`` counts the steps the rule left unsampled.
        carry_between: with ``carry`` or ``carry_shape``, the carried capsules are checked in the lift as well
            as in the transfer, and against each other as well as against the other arms
            (``carrying_checker(between=True)``), each pair of a capsule judged at the round's grasp state,
            where the objects lie as they lay (:func:`~lgp_binpick.motion.checkers.set_carried_reference`: it
            keeps its margin, may come 5 mm closer than it is there, or is off where it is closer than that
            there). A lift is never sampled, so a round whose lift brings a carried object into another arm or another
            carried object fails there (``collision``, phase ``lift``). False: the transfer only, against the
            other arms (``MotionConfig.carry_between``).
        carry_bound: with ``carry`` or ``carry_shape``, the bound of the object each grasp would carry: a
            capsule in the TCP frame holding the whole seen object (:class:`~lgp_binpick.collision.CapsuleFit`;
            None where the image shows none), checked against the other carried objects' bounds, with
            ``bound_margin`` [m], in the phases of :meth:`carried_phases`, never turned off
            (``carrying_checker(bound_margin=...)``, :func:`~lgp_binpick.motion.checkers.set_carried_bound`);
            the capsules of ``carry_shape`` are then checked against the other arms only
            (``TogetherConfig.carried_bounds``). None: no bounds.
    """

    def __init__(self, workcell: Workcell, checker: CollisionChecker, speed: float = 0.5, resolution: float = 0.05,
                 hold: float = 0.5, sampler=None, sampling_checks: int = 15_000, arm_checker: CollisionChecker | None = None,
                 carry: tuple[float, float] | None = None, arm_margin: float = 0.01,
                 carry_shape: Callable[[Grasp], tuple[float, float, float] | None] | None = None,
                 fit_carried: bool = False, carry_speed: float | None = None, sampling_resolution: float | None = None,
                 wall_margin: float = 0.0, sampling_time_limit: float = 5.0, sampled_carriers: int | None = None,
                 carry_between: bool = False, carry_bound: Callable[[Grasp], CapsuleFit | None] | None = None,
                 bound_margin: float = 0.005):
        check_carry_speed(carry_speed)
        check_sampled_carriers(sampled_carriers)
        self.sampled_carriers = None if sampled_carriers is None else int(sampled_carriers)
        check_sampling_budget(sampling_checks, sampling_time_limit)
        check_sampling_resolution(sampling_resolution)
        self.sampling_resolution = None if sampling_resolution is None else float(sampling_resolution)
        self.carry_speed = None if carry_speed is None else float(carry_speed)
        self.carry = carry
        self.carry_shape = carry_shape
        self.fit_carried = bool(fit_carried)
        self.carry_between = bool(carry_between)
        self.carry_bound = carry_bound
        self.bound_margin = float(bound_margin)
        self.arm_margin = float(arm_margin)
        self.wall_margin = float(wall_margin)
        self._carrying_cache: dict[tuple[int, ...], tuple] = {}
        self.sampler = sampler
        self.arm_checker = arm_checker
        self.sampling_checks = int(sampling_checks)
        self.sampling_time_limit = float(sampling_time_limit)
        self.capped = 0
        #: over the planner's life: ``sampled_carriers``, the steps not sampled because more arms than the
        #: call's limit carried their objects in them (each failed its plan at the transfer)
        self.stats: Counter = Counter()
        self.workcell = workcell
        self.checker = checker
        self.speed = float(speed)
        self.resolution = float(resolution)
        self.hold = float(hold)
        #: the configuration (nq,) [rad] of all arms at the start of the next round (None: home): an arm of
        #: the round starts there, and the others are obstacles there (the loop sets it, ``Pipeline``)
        self.state: np.ndarray | None = None

    def start_configuration(self) -> np.ndarray:
        """The configuration (nq,) [rad] the next round starts from (:attr:`state`, or home)."""
        return np.array(self.workcell.q_home if self.state is None else self.state, float)

    def sampling_config(self, seed: int):
        """The :class:`~lgp_binpick.motion.sampling.PlannerConfig` of one OMPL query of this planner."""
        from lgp_binpick.motion.sampling import PlannerConfig

        return PlannerConfig(max_checks=self.sampling_checks, time_limit=self.sampling_time_limit, seed=seed,
                             search_resolution=self.sampling_resolution)

    def _limit(self, sampled_carriers: int | None | EllipsisType) -> int | None:
        """The limit of one call: ``sampled_carriers`` (checked), or the planner's own where it is ``...``."""
        if sampled_carriers is ...:
            return self.sampled_carriers
        check_sampled_carriers(sampled_carriers)
        return None if sampled_carriers is None else int(sampled_carriers)

    def _may_sample_carrying(self, n_carrying: int, limit: int | None) -> bool:
        """Whether a step in which ``n_carrying`` arms transfer their objects may be sampled where its
        straight motion collides (``limit``: the call's ``sampled_carriers``); a step it may not is counted
        in :attr:`stats`."""
        if limit is None or n_carrying <= limit:
            return True
        self.stats["sampled_carriers"] += 1
        log.info("step of %d carrying arms not sampled (sampled_carriers %d): the plan fails at the transfer",
                 n_carrying, limit)
        return False

    #: the phases in which an arm holds its object off the floor
    CARRY_PHASES = ("lift", "transfer")

    def phase_speed(self, name: str) -> float:
        """The fraction of the limits a segment named ``name`` is timed at: ``carry_speed`` where one of its
        phases (``transfer+approach``: each arm's) is in :data:`CARRY_PHASES` and ``carry_speed`` is set,
        else ``speed``."""
        if self.carry_speed is not None and any(p in self.CARRY_PHASES for p in name.split("+")):
            return self.carry_speed
        return self.speed

    def _limits(self, name: str, idx) -> tuple[np.ndarray, np.ndarray, float]:
        """(velocity limits, acceleration limits, fraction) a segment named ``name`` of the joints ``idx``
        is timed at (:meth:`phase_speed`)."""
        f = self.phase_speed(name)
        return f * self.workcell.velocity_limit[idx], f * self.workcell.acceleration_limit[idx], f

    def carried_phases(self) -> tuple[str, ...]:
        """The phases in which the carried objects are modelled: ``lift`` and ``transfer`` with
        ``carry_between``, else ``transfer`` (none without ``carry`` or ``carry_shape``)."""
        if self.carry is None and self.carry_shape is None:
            return ()
        return self.CARRY_PHASES if self.carry_between else ("transfer",)

    def _checkers(self, carrying: Sequence[int], grasps: dict[int, Grasp] | None = None,
                  start: np.ndarray | None = None, reference: np.ndarray | None = None) -> tuple:
        """The (checker, sampler) of a step in which the arms ``carrying`` carry their objects (``grasps``:
        the grasp of each arm): with ``carry`` or ``carry_shape`` set, a :func:`carrying_checker` and a
        sampler on it (built once per arm set), each capsule sized by ``carry_shape`` of the arm's grasp
        where it gives a size, else ``carry``'s (length, radius) centred at the TCP; the arms with neither
        carry a capsule too small to touch anything. With ``fit_carried``, the capsules that make the step's
        ``start`` state collide are shrunk (:func:`fit_carried`). With ``carry_between`` the capsules are
        checked against each other too, each pair judged at ``reference`` (the round's grasp state, full
        configuration [rad]; :func:`set_carried_reference`). Otherwise, or when no arm carries,
        the planner's own."""
        if (self.carry is None and self.carry_shape is None) or not carrying:
            return self.checker, self.sampler
        key = tuple(sorted(carrying))
        # without ``carry``, a capsule too small to matter (the margin pairs make even a point reach 1 cm)
        length, radius = self.carry if self.carry is not None else (1e-4, 1e-4)
        if key not in self._carrying_cache:
            # the checkers are shared by the planners of one workcell (resized ones apart from fixed ones)
            shared = _CARRYING.setdefault(self.workcell, {})
            ck = (key, float(length), float(radius), self.arm_margin, self.wall_margin,
                  self.carry_shape is not None or self.fit_carried or self.carry_between, self.carry_between,
                  None if self.carry_bound is None else self.bound_margin)
            if ck not in shared:
                shared[ck] = carrying_checker(self.workcell, key, length, radius, arm_margin=self.arm_margin,
                                              wall_margin=self.wall_margin, between=self.carry_between,
                                              bound_margin=ck[-1])
            chk = shared[ck]
            smp = None if self.sampler is None else type(self.sampler)(self.workcell, chk, self.sampler.config)
            self._carrying_cache[key] = (chk, smp)
        chk, smp = self._carrying_cache[key]
        if self.carry_shape is not None or self.fit_carried:
            sizes = {}
            for k in key:
                g = (grasps or {}).get(k)
                shape = None if g is None or self.carry_shape is None else self.carry_shape(g)
                sizes[k] = tuple(shape or (-0.5 * length, 0.5 * length, radius))
                set_carried(chk, self.workcell, k, *sizes[k])
            if self.fit_carried and start is not None and not chk.is_valid(start):
                fit_carried(chk, self.workcell, start, sizes)
        if self.carry_between:  # without a reference every pair at full margin (not the last round's)
            set_carried_reference(chk, reference)
        if self.carry_bound is not None:  # the bounds' pairs: never off (the task level refused touching ones)
            for k in key:
                g = (grasps or {}).get(k)
                set_carried_bound(chk, self.workcell, k, None if g is None else self.carry_bound(g))
        return chk, smp

    def _retime(self, path: np.ndarray, vmax: np.ndarray, amax: np.ndarray, arms: tuple[int, ...],
                checker: CollisionChecker | None = None, speed: float | None = None) -> JointTrajectory:
        """A sampled path retimed by TOPPRA (:func:`lgp_binpick.motion.retime.retime`) at ``speed`` times
        the limits, or, if that fails, by :func:`path_trajectory`.

        TOPPRA's spline through the path's waypoints cuts its corners, and in MuJoCo such cut corners made
        arms touch (in five of the six four-arm bins with arm contacts, 80 bins × 2). So the spline is
        checked with ``checker`` (the one the path was checked with; the planner's by default) at the
        planner's ``resolution``, its waypoints densified where it collides (``retime``'s repairs), and
        timed along the path itself where it still does."""
        try:
            from lgp_binpick.motion.retime import RetimeConfig, retime
        except ImportError:  # pragma: no cover - the motion package without retiming
            return path_trajectory(path, vmax, amax, arms=arms)
        from lgp_binpick.types import JointPath

        r = retime(self.workcell, JointPath(arms, path),
                   config=RetimeConfig(limit_scale=self.speed if speed is None else speed, check_collisions=True,
                                       check_resolution=self.resolution),
                   checker=self.checker if checker is None else checker, q_rest=self.state)
        if r.success and r.trajectory is not None:
            idx = self.workcell.arm_indices(arms)
            q = np.asarray(r.trajectory.q)
            if np.all(q >= self.workcell.lower[idx] - 1e-9) and np.all(q <= self.workcell.upper[idx] + 1e-9):
                return r.trajectory
            # the spline through the path's waypoints can overshoot a joint limit the waypoints respect
            log.info("TOPPRA spline leaves the joint limits; min-jerk timing of the path instead")
        else:
            log.info("TOPPRA retiming failed (%s: %s); the path timed along itself instead", r.status, r.message)
        return path_trajectory(path, vmax, amax, arms=arms)

    def plan(self, action: JointAction, space: ActionSpace,
             sampled_carriers: int | None | EllipsisType = ...) -> RoundPlanResult:
        """Plan ``action`` (its candidates in ``space``): all arms simultaneously, or in the staggered
        schedule the task level found for it (:meth:`ActionSpace.schedule`, when ``stagger`` is on). The
        fingers are left at the hand's largest opening (the state the task level checks joint feasibility in).
        ``sampled_carriers``: this call's limit on the carrying arms of a sampled step (None: no limit; ``...``:
        the planner's own, :attr:`sampled_carriers`)."""
        limit = self._limit(sampled_carriers)
        try:
            return self._plan(action, space, limit)
        finally:
            self.workcell.open_grippers()

    def _plan(self, action: JointAction, space: ActionSpace, limit: int | None) -> RoundPlanResult:
        t0 = time.perf_counter()
        w = self.workcell
        choice = space.choice_of(action)
        arms = tuple(c.arm for c in choice)
        q_now = self.start_configuration()
        home = np.concatenate([w.arm(k).home for k in arms])
        start = q_now[w.arm_indices(arms)]
        # a staggered schedule starts every arm at home (the task level's arm states)
        if len(choice) > 1 and space.config.stagger and np.array_equal(start, home):
            delays = space.schedule(choice)
            if delays is not None and any(delays):
                return self._plan_staggered(action, space, choice, delays, t0, limit=limit)
        q_pre = np.concatenate([c.q_pregrasp for c in choice])
        q_g = np.concatenate([c.q_grasp for c in choice])
        lifts, drops = [], []
        for c in choice:
            # the lift configuration the task level checked (one IK per candidate, cached for the episode)
            q_lift = space.lift_configuration(c)
            # above the drop zone with the grasp's orientation: no wrist turn while carrying
            d = None if q_lift is None else space.drop_configuration(c)
            if q_lift is None or d is None:
                return RoundPlanResult(False, RoundPlanStatus.IK_FAILED, phase="lift" if q_lift is None else "transfer",
                                  timings_ms={"ik": (time.perf_counter() - t0) * 1e3})
            lifts.append(q_lift)
            drops.append(d)
        q_lift, q_drop = np.concatenate(lifts), np.concatenate(drops)
        t_ik = time.perf_counter()
        idx = w.arm_indices(arms)
        opening = [grasp_opening(w, c.grasp) for c in choice]
        moves = [("approach", start, q_pre, opening), ("descend", q_pre, q_g, None), ("grasp", q_g, q_g, [0.0] * len(arms)),
                 ("lift", q_g, q_lift, None), ("transfer", q_lift, q_drop, None),
                 ("place", q_drop, q_drop, [w.spec.gripper.max_opening] * len(arms)), ("retreat", q_drop, home, None)]
        assert tuple(m[0] for m in moves) == PICK_PHASES
        # the segments are checked with the fingers open as they come down (wider than when carrying)
        for k, o in zip(arms, opening, strict=True):
            w.set_gripper(k, o)
        paths: dict[str, np.ndarray] = {}
        path_checkers: dict[str, CollisionChecker] = {}  # each sampled path with the checker that passed it
        t_sample = 0.0
        grasps = {c.arm: c.grasp for c in choice}
        modelled = self.carried_phases()
        reference = space.joint_configuration(choice, q_rest=q_now)  # where the objects lie (set_carried_reference)
        for name, a, b, _ in moves:
            if name in ("grasp", "place"):
                continue  # holds
            qa, qb = w.compose(a, arms, q_now), w.compose(b, arms, q_now)
            checker, sampler = self._checkers(arms if name in modelled else (), grasps, start=qa, reference=reference)
            with checker.remembering():  # the step's geometry is set; see _plan_staggered
                if checker.motion_valid(qa, qb, self.resolution) and (
                        self.arm_checker is None or len(arms) < 2 or self.arm_checker.motion_valid(qa, qb, self.resolution)):
                    continue
                if sampler is None or name in ("descend", "lift") or not (checker.is_valid(qa) and checker.is_valid(qb)) or (
                        name == "transfer" and not self._may_sample_carrying(len(arms), limit)):
                    return RoundPlanResult(False, RoundPlanStatus.COLLISION, phase=name,
                                      timings_ms={"ik": (t_ik - t0) * 1e3, "check": (time.perf_counter() - t_ik) * 1e3 - t_sample,
                                                  "sample": t_sample})
                ts = time.perf_counter()
                r = sampler.plan(a, b, arms, q_now, self.sampling_config(len(paths)))
                t_sample += (time.perf_counter() - ts) * 1e3
                self.capped += r.capped
            if not r.success:
                return RoundPlanResult(False, RoundPlanStatus.PLANNER_FAILED, phase=name,
                                  timings_ms={"ik": (t_ik - t0) * 1e3, "check": (time.perf_counter() - t_ik) * 1e3 - t_sample,
                                              "sample": t_sample})
            paths[name] = np.asarray(r.path.q)
            path_checkers[name] = checker
        t_chk = time.perf_counter()
        segs = []
        for name, a, b, grip in moves:
            vmax, amax, f = self._limits(name, idx)
            if name in paths:
                traj = self._retime(paths[name], vmax, amax, arms, path_checkers[name], speed=f)
            else:
                traj = min_jerk_segment(a, b, vmax, amax, min_duration=self.hold if name in ("grasp", "place") else 0.0, arms=arms)
            segs.append(MotionSegment(name, traj, tuple(grip) if grip is not None else ()))
        t_end = time.perf_counter()
        timings = {"ik": (t_ik - t0) * 1e3, "check": (t_chk - t_ik) * 1e3 - t_sample, "sample": t_sample,
                   "retime": (t_end - t_chk) * 1e3}
        return RoundPlanResult(True, RoundPlanStatus.SUCCESS, RoundPlan(action, tuple(segs), timings), timings_ms=timings)


    def plan_rest(self, action: JointAction, space: ActionSpace, delays: Sequence[int], start: int,
                  sampled_carriers: int | None | EllipsisType = ...) -> RoundPlanResult:
        """The steps from ``start`` on of ``action`` in the staggered schedule ``delays`` (per active arm):
        the rest of a round whose first ``start`` steps ran as planned. Its plan holds those steps' segments
        only (step ``t`` is segment ``t`` of the whole round). The caller checks the schedule first
        (:meth:`ActionSpace.schedule_feasible`). ``sampled_carriers``: as in :meth:`plan`."""
        t0 = time.perf_counter()
        limit = self._limit(sampled_carriers)
        try:
            return self._plan_staggered(action, space, space.choice_of(action), delays, t0, start=start, limit=limit)
        finally:
            self.workcell.open_grippers()

    def _plan_staggered(self, action: JointAction, space: ActionSpace, choice, delays: Sequence[int], t0: float,
                        start: int = 0, limit: int | None = None) -> RoundPlanResult:
        """Plan a joint action whose arms act in waves: arm ``k`` runs its pick (states
        :meth:`ActionSpace.arm_states`, phases approach ... retreat) ``delays[k]`` phases late, waiting at
        home before and after. Each step of the round is one straight joint segment of all active arms
        (min-jerk, timed by the slowest joint); a step in which some arm descends or lifts must be straight
        (a collision fails the plan); in the others, where the straight segment collides, the arms that move
        are sampled with the others as obstacles (an arm closing or opening its gripper holds still), and the
        sampled path is timed along itself (:func:`path_trajectory`). A step's phase name joins the phases of
        its arms (``transfer+approach``). With ``start`` > 0 only the steps from ``start`` on are checked and
        returned (:meth:`plan_rest`). ``limit``: the call's ``sampled_carriers`` (:meth:`plan`)."""
        w = self.workcell
        arms = tuple(c.arm for c in choice)
        states = [space.arm_states(c) for c in choice]
        if any(S is None for S in states):
            return RoundPlanResult(False, RoundPlanStatus.IK_FAILED, phase="lift", timings_ms={"ik": (time.perf_counter() - t0) * 1e3})
        t_ik = time.perf_counter()
        idx = w.arm_indices(arms)
        g = w.spec.gripper
        opening = [grasp_opening(w, c.grasp) for c in choice]
        # checked with the fingers open as they come down (wider than when carrying), as the simultaneous plan
        for k, o in zip(arms, opening, strict=True):
            w.set_gripper(k, o)
        moves = []
        modelled = self.carried_phases()
        n_phases = len(space.PHASES)
        for t in range(n_phases + max(delays)):
            phases = [space.PHASES[t - d] if 0 <= t - d < n_phases else "" for d in delays]
            a = np.concatenate([S[space.state_index(t, d)] for S, d in zip(states, delays, strict=True)])
            b = np.concatenate([S[space.state_index(t + 1, d)] for S, d in zip(states, delays, strict=True)])
            grip = [opening[j] if p == "approach" else 0.0 if p == "grasp" else g.max_opening if p == "place" else None
                    for j, p in enumerate(phases)]
            name = "+".join(dict.fromkeys(p for p in phases if p)) or "wait"
            fixed = any(p in ("descend", "lift") for p in phases)
            hold = any(p in ("grasp", "place") for p in phases)
            carrying = tuple(arms[j] for j, p in enumerate(phases) if p == "transfer")
            held = tuple(arms[j] for j, p in enumerate(phases) if p in modelled)  # the capsules of the step
            moves.append((name, a, b, grip if any(x is not None for x in grip) else None, fixed, hold, carrying, held))
        paths: dict[int, np.ndarray] = {}
        t_sample = 0.0
        grasps = {c.arm: c.grasp for c in choice}
        reference = space.joint_configuration(choice)  # set_carried_reference; the others at home, as in every step

        def failed(status: RoundPlanStatus, name: str) -> RoundPlanResult:
            return RoundPlanResult(False, status, phase=name, timings_ms={
                "ik": (t_ik - t0) * 1e3, "check": (time.perf_counter() - t_ik) * 1e3 - t_sample, "sample": t_sample})

        for i, (name, a, b, _, fixed, _, carrying, held) in enumerate(moves):
            if i < start:
                continue
            qa, qb = w.compose(a, arms), w.compose(b, arms)
            checker, sampler = self._checkers(held, grasps, start=qa, reference=reference)
            if np.array_equal(a, b):
                if not checker.is_valid(qa):
                    return failed(RoundPlanStatus.COLLISION, name)
                continue
            # the step's geometry is set: the sampler repeats the straight segment's and the ends' checks
            with checker.remembering():
                if checker.motion_valid(qa, qb, self.resolution) and (
                        self.arm_checker is None or self.arm_checker.motion_valid(qa, qb, self.resolution)):
                    continue
                if sampler is None or fixed or not (checker.is_valid(qa) and checker.is_valid(qb)) or (
                        not self._may_sample_carrying(len(carrying), limit)):
                    return failed(RoundPlanStatus.COLLISION, name)
                # only the arms that move are sampled; the others (waiting, closing or opening) are obstacles
                moving = [j for j in range(len(arms)) if not np.array_equal(a[7 * j:7 * j + 7], b[7 * j:7 * j + 7])]
                sub = tuple(arms[j] for j in moving)
                cols = np.concatenate([np.arange(7 * j, 7 * j + 7) for j in moving])
                ts = time.perf_counter()
                r = sampler.plan(a[cols], b[cols], sub, qa, self.sampling_config(len(paths)))
                t_sample += (time.perf_counter() - ts) * 1e3
                self.capped += r.capped
            log.debug("staggered step %d (%s) sampled for arms %s: %s", i, name, sub, r.status)
            if not r.success:
                return failed(RoundPlanStatus.PLANNER_FAILED, name)
            P = np.repeat(a[None], len(r.path.q), axis=0)
            P[:, cols] = np.asarray(r.path.q)
            paths[i] = P
        t_chk = time.perf_counter()
        segs = []
        for i, (name, a, b, grip, _, hold, _, _) in enumerate(moves):
            if i < start:
                continue
            vmax, amax, _ = self._limits(name, idx)
            if i in paths:
                # timed along the checked path itself: a TOPPRA spline through its waypoints cuts the corners
                # (into the table or another arm, seen in MuJoCo). Retimed and re-checked as in the
                # simultaneous plan (`_retime`), four-arm rounds ran 1.8 s faster (staggered, median) but the
                # cycle median rose from 176 to 198 ms (80 bins x 2, /carry/seen/look/fit; see the README)
                traj = path_trajectory(paths[i], vmax, amax, arms=arms)
            else:
                traj = min_jerk_segment(a, b, vmax, amax, min_duration=self.hold if hold else 0.0, arms=arms)
            segs.append(MotionSegment(name, traj, tuple(grip) if grip is not None else ()))
        t_end = time.perf_counter()
        timings = {"ik": (t_ik - t0) * 1e3, "check": (t_chk - t_ik) * 1e3 - t_sample, "sample": t_sample,
                   "retime": (t_end - t_chk) * 1e3, "waves": float(len(set(delays)))}
        plan = RoundPlan(action, tuple(segs), timings, delays=tuple(int(d) for d in delays))
        return RoundPlanResult(True, RoundPlanStatus.SUCCESS, plan, timings_ms=timings)
