"""Prioritised planning of several arms in configuration-time space (the role ST-RRT* plays in the paper).

The arms are planned one after another in priority order (the order of ``arms``):

* the first arm is planned in its own configuration space with :class:`SamplingPlanner`, the other arms
  standing at their start configurations, and timed at the nominal joint speed ``max_speed`` [rad/s] (the
  fastest joint moves at that speed, the others proportionally slower);
* each further arm is planned by OMPL in its configuration space augmented with time, ``(q, tau)`` with
  ``tau = max_speed * t`` [rad] (time scaled to joint units, so that the Euclidean metric of OMPL's
  ``RealVectorStateSpace`` mixes them sensibly), against the timed trajectories of the arms planned before
  it (later arms stand at their start). A motion ``(q1, tau1) -> (q2, tau2)`` is valid when time moves
  forward, no joint is faster than ``max_speed`` (``max|q2 - q1| <= tau2 - tau1``), and the composed
  configuration is collision-free at every step of ``resolution`` [rad] of the moving arm *and* of the
  earlier arms (they move at most ``max_speed * dt``). The goal is ``(q_goal, tau_goal)`` for a few goal
  times tried in turn (tight first, then waiting for the earlier arms to finish); the arm must also be able
  to wait at its goal while the earlier arms are still moving.

Budget: the whole query stops after ``PrioritizedConfig.max_checks`` collision checks of single states
(:attr:`CollisionChecker.checks`); the first arm gets half of it when there are others, each further arm
what is left, shared evenly by the goal times still to try. ``time_limit`` is only a wall-clock safety
cap of the query: a query it stopped is marked ``PrioritizedResult.capped``.

The result is one :class:`~lgp_binpick.types.JointTrajectory` of all the arms on the union of their
waypoint times, so that between two samples every arm moves on a straight segment; it is re-checked as a
composite path with the library's checker before it is returned. Its velocities are zero at the samples:
``JointTrajectory.sample`` then traverses exactly the checked straight composite segments (smoothstep in
time). Retime it (TOPPRA) before execution.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import ompl.base as ob
import ompl.geometric as og

from lgp_binpick.collision import CollisionChecker
from lgp_binpick.errors import InvalidInputError, UnknownNameError
from lgp_binpick.motion.sampling import (
    DEFAULT_MAX_CHECKS,
    FunctionMotionValidator,
    PlannerConfig,
    PlanStatus,
    SamplingPlanner,
    StopRule,
    seed_ompl,
)
from lgp_binpick.types import JointPath, JointTrajectory
from lgp_binpick.workcell import Workcell

log = logging.getLogger(__name__)

#: OMPL planners that respect the direction of motions (needed in configuration-time space).
TIME_ALGORITHMS = ("RRTConnect", "RRT")


@dataclass(frozen=True)
class PrioritizedConfig:
    """Settings of :class:`PrioritizedPlanner`.

    Attributes:
        algorithm: OMPL planner of the configuration-time searches (one of :data:`TIME_ALGORITHMS`).
        first: settings of the first arm's plan (a :class:`PlannerConfig`; its seed and resolution are
            overridden by the ones below).
        max_checks: the budget of the whole query [collision checks of single states,
            ``CollisionChecker.checks``] (the first arm's ``first.max_checks`` is overridden by its share).
        time_limit: wall-clock safety cap of the whole query [s]; a query stopped by it is marked ``capped``.
        max_speed: nominal speed of the fastest joint [rad/s].
        resolution: largest joint step between checked states [rad].
        range: longest edge of the configuration-time trees [rad] (0: OMPL's default).
        slack_factors: goal times tried, as multiples of the arm's shortest duration [-]; after them the
            goal time "when the earlier arms are done plus the shortest duration" is tried.
        seed: seed of OMPL's random numbers.
    """

    algorithm: str = "RRTConnect"
    first: PlannerConfig = field(default_factory=PlannerConfig)
    max_checks: int = DEFAULT_MAX_CHECKS
    time_limit: float = 10.0
    max_speed: float = 1.0
    resolution: float = 0.02
    range: float = 2.0
    slack_factors: tuple[float, ...] = (1.5, 3.0)
    seed: int = 0

    def __post_init__(self):
        if self.algorithm not in TIME_ALGORITHMS:
            raise UnknownNameError("configuration-time planner", self.algorithm, TIME_ALGORITHMS)
        if not (self.time_limit > 0 and self.max_speed > 0 and self.resolution > 0 and self.range >= 0):
            raise InvalidInputError(f"invalid prioritised planner settings {self}")
        if not isinstance(self.max_checks, int | np.integer) or self.max_checks < 1:
            raise InvalidInputError(f"prioritised max_checks must be a positive integer count of collision checks, got {self.max_checks!r}")
        if any(f < 1 for f in self.slack_factors):
            raise InvalidInputError(f"slack factors must be >= 1, got {self.slack_factors}")


@dataclass(frozen=True)
class PrioritizedResult:
    """Result of :meth:`PrioritizedPlanner.plan`.

    Attributes:
        success: every arm has a trajectory and the composite motion passed the re-check.
        status: EXACT on success; otherwise BUDGET (an arm found no path within the budget or the cap),
            INVALID_PATH (the composite re-check failed) or the first arm's planner status.
        trajectory: the motion of all ``arms`` (columns in ``arms`` order), None on failure.
        paths: per arm (in priority order), its timed waypoints as a path (times in ``arm_times``).
        arm_times: per arm, the times of its waypoints [s].
        failed_arm: the arm that could not be planned (None on success).
        time_first: wall time to the (first and only) solution [s] (inf on failure).
        time_total: wall time of the query [s].
        checks: collision checks of single states [-].
        length: joint-space length of the composite path [rad] (inf on failure).
        message: detail.
        capped: the wall-clock cap stopped a search of the query (the result may differ on another machine).
    """

    success: bool
    status: PlanStatus
    trajectory: JointTrajectory | None
    paths: tuple[JointPath, ...]
    arm_times: tuple[np.ndarray, ...]
    failed_arm: int | None
    time_first: float
    time_total: float
    checks: int = 0
    length: float = float("inf")
    message: str = ""
    capped: bool = False

    @property
    def duration(self) -> float:
        """Duration of the motion at the nominal speed [s] (inf on failure)."""
        return self.trajectory.duration if self.trajectory is not None else float("inf")


def _timed_path(q: np.ndarray, max_speed: float) -> np.ndarray:
    """Waypoint times [s] of a path whose fastest joint moves at ``max_speed`` [rad/s]."""
    steps = np.max(np.abs(np.diff(q, axis=0)), axis=1) if len(q) > 1 else np.zeros(0)
    return np.concatenate([[0.0], np.cumsum(steps / max_speed)])


def _interp(t_knots: np.ndarray, q: np.ndarray, t: float) -> np.ndarray:
    """Piecewise-linear q(t), held at the ends."""
    if t <= t_knots[0]:
        return q[0]
    if t >= t_knots[-1]:
        return q[-1]
    i = int(np.searchsorted(t_knots, t, side="right") - 1)
    s = (t - t_knots[i]) / (t_knots[i + 1] - t_knots[i])
    return q[i] + s * (q[i + 1] - q[i])


class PrioritizedPlanner:
    """Plan the arms one after another, each against the timed trajectories of the arms before it.

    Args:
        workcell: the cell.
        checker: collision checker (new one by default).
        config: settings.
    """

    def __init__(self, workcell: Workcell, checker: CollisionChecker | None = None, config: PrioritizedConfig | None = None):
        self.workcell = workcell
        self.checker = checker if checker is not None else CollisionChecker(workcell)
        self.config = config if config is not None else PrioritizedConfig()
        self._sampling = SamplingPlanner(workcell, self.checker)

    def plan(self, start, goal, arms: Sequence[int], q_rest=None, config: PrioritizedConfig | None = None) -> PrioritizedResult:
        """Timed motions of ``arms`` from ``start`` to ``goal`` (composite vectors, arms in priority order).

        Args:
            start, goal: configurations of ``arms`` stacked (7 * len(arms),) [rad].
            arms: the arms, highest priority first.
            q_rest: full configuration of the other arms (default: home).
            config: per-query settings.

        Raises:
            InvalidInputError, JointLimitError, CollisionError: bad input (as :meth:`SamplingPlanner.validate_query`).
        """
        cfg = config if config is not None else self.config
        w, chk = self.workcell, self.checker
        start, goal, arms, q_rest = self._sampling.validate_query(start, goal, arms, q_rest)
        t0 = time.perf_counter()
        c0 = chk.checks
        cap = t0 + cfg.time_limit  # the wall-clock safety cap (an instant of time.perf_counter() [s])
        capped = False
        n_arms = len(arms)
        starts = [start[7 * i: 7 * i + 7] for i in range(n_arms)]
        goals = [goal[7 * i: 7 * i + 7] for i in range(n_arms)]
        base = w.compose(start, arms, q_rest)  # every arm at its start
        slices = [w.arm_slice(a) for a in arms]
        vmax = cfg.max_speed
        planned: list[tuple[np.ndarray, np.ndarray]] = []  # (times [s], q (K, 7)) per planned arm

        def fail(status, k, msg) -> PrioritizedResult:
            return PrioritizedResult(False, status, None, tuple(JointPath((arms[i],), p[1]) for i, p in enumerate(planned)),
                                     tuple(p[0] for p in planned), arms[k], float("inf"), time.perf_counter() - t0,
                                     chk.checks - c0, message=msg, capped=capped)

        # ---- arm 1: plain configuration-space planning, the others at their start
        first_cfg = replace(cfg.first, seed=cfg.seed, resolution=cfg.resolution,
                            max_checks=max(cfg.max_checks // 2 if n_arms > 1 else cfg.max_checks, 1),
                            time_limit=cfg.time_limit)
        r = self._sampling.plan(starts[0], goals[0], (arms[0],), base, first_cfg)
        capped = r.capped
        if not r.success:
            return fail(r.status, 0, f"arm {w.arms[arms[0]].name}: {r.message}")
        planned.append((_timed_path(r.path.q, vmax), r.path.q))

        # ---- further arms in configuration-time space
        for k in range(1, n_arms):
            left = cfg.max_checks - (chk.checks - c0)
            if left <= 0 or time.perf_counter() >= cap:
                capped |= left > 0
                why = "the budget was spent" if left <= 0 else "the wall-clock cap was reached"
                return fail(PlanStatus.BUDGET, k, f"{why} before arm {w.arms[arms[k]].name}")
            out, hit_cap = self._plan_timed(k, starts, goals, arms, slices, base, planned, cfg, left, cap)
            capped |= hit_cap
            if out is None:
                return fail(PlanStatus.BUDGET, k, f"arm {w.arms[arms[k]].name}: no configuration-time path within the budget"
                            + (" (the wall-clock cap was reached)" if hit_cap else ""))
            planned.append(out)

        # ---- the composite trajectory on the union of the waypoint times, re-checked
        grid = np.unique(np.concatenate([p[0] for p in planned]))
        Q = np.array([np.concatenate([_interp(tk, qk, t) for tk, qk in planned]) for t in grid])
        full = np.array([w.compose(q, arms, base) for q in Q])
        if not chk.path_valid(full, cfg.resolution):
            return fail(PlanStatus.INVALID_PATH, n_arms - 1, "the composite trajectory failed the re-check")
        if len(grid) == 1:  # nothing moves: a single sample
            grid, Q = np.array([0.0]), Q[:1]
        zeros = np.zeros_like(Q)
        traj = JointTrajectory(arms, grid, Q, zeros, zeros)
        t_total = time.perf_counter() - t0
        return PrioritizedResult(True, PlanStatus.EXACT, traj, tuple(JointPath((arms[i],), p[1]) for i, p in enumerate(planned)),
                                 tuple(p[0] for p in planned), None, t_total, t_total, chk.checks - c0,
                                 JointPath(arms, Q).length, capped=capped)

    # ------------------------------------------------------------------------------------------------
    def _plan_timed(self, k, starts, goals, arms, slices, base, planned, cfg: PrioritizedConfig, budget: int, cap: float):
        """OMPL search of arm ``k`` in (q, tau) within ``budget`` checks and the wall-clock ``cap`` (a
        ``time.perf_counter()`` instant [s]); returns ((times [s], q (K, 7)) or None, whether the cap stopped it)."""
        w, chk = self.workcell, self.checker
        vmax, res = cfg.max_speed, cfg.resolution
        sl = slices[k]
        lo, hi = w.lower[sl], w.upper[sl]
        tau_end = max(float(p[0][-1]) for p in planned) * vmax  # earlier arms all done [rad]
        tau_min = float(np.max(np.abs(goals[k] - starts[k])))

        def compose(q, tau) -> np.ndarray:
            full = base.copy()
            t = tau / vmax
            for (tk, qk), s in zip(planned, slices[: len(planned)], strict=True):
                full[s] = _interp(tk, qk, t)
            full[sl] = q
            return full

        def valid_xt(x) -> bool:
            return chk.is_valid(compose(x[:7], x[7]))

        def motion_xt(x1, x2) -> bool:
            d_tau = x2[7] - x1[7]
            dq = np.max(np.abs(x2[:7] - x1[:7]))
            if d_tau <= 0 or dq > d_tau + 1e-12:
                return False
            moving = max(0.0, min(x2[7], tau_end) - x1[7])  # time during which earlier arms may move
            n = max(1, int(np.ceil(max(dq, moving) / res)))
            for i in range(1, n + 1):
                s = i / n
                if not valid_xt(x1 + s * (x2 - x1)):
                    return False
            return True

        taus = [tau_min * f for f in cfg.slack_factors] + [tau_end + tau_min * cfg.slack_factors[0]]
        c_start = chk.checks
        for j, tau_goal in enumerate(taus):
            left = budget - (chk.checks - c_start)
            if left <= 0:
                return None, False
            if time.perf_counter() >= cap:
                return None, True
            xg = np.concatenate([goals[k], [tau_goal]])
            # the arm must be able to wait at its goal while the earlier arms still move
            if not valid_xt(xg) or (tau_goal < tau_end and not motion_xt(xg, np.concatenate([goals[k], [tau_end + 1e-6]]))):
                continue
            x0 = np.concatenate([starts[k], [0.0]])
            if motion_xt(x0, xg):  # straight in configuration-time
                return (np.array([0.0, tau_goal / vmax]), np.stack([starts[k], goals[k]])), False
            stop = StopRule(chk, max(left // (len(taus) - j), 1), cap - time.perf_counter(), time.perf_counter())
            path = self._ompl_search(x0, xg, lo, hi, tau_goal, valid_xt, motion_xt, cfg, seed=cfg.seed + 7919 * k + j, stop=stop)
            if path is not None:
                # hold the start until the path leaves it; times from the scaled time coordinate
                return (path[:, 7] / vmax, path[:, :7]), stop.capped
            if stop.capped:
                return None, True
        return None, False

    @staticmethod
    def _ompl_search(x0, xg, lo, hi, tau_goal, valid_xt, motion_xt, cfg: PrioritizedConfig, seed: int, stop: StopRule):
        seed_ompl(seed)
        space = ob.RealVectorStateSpace(8)
        b = ob.RealVectorBounds(8)
        for i in range(7):
            b.setLow(i, float(lo[i]))
            b.setHigh(i, float(hi[i]))
        b.setLow(7, 0.0)
        b.setHigh(7, float(tau_goal))
        space.setBounds(b)
        si = ob.SpaceInformation(space)
        si.setStateValidityChecker(lambda s: valid_xt(np.array(s[0:8])))
        mv = FunctionMotionValidator(si, lambda s1, s2: motion_xt(np.array(s1[0:8]), np.array(s2[0:8])))
        si.setMotionValidator(mv)
        si.setup()
        s0, sg = si.allocState(), si.allocState()
        for i in range(8):
            s0[i] = float(x0[i])
            sg[i] = float(xg[i])
        pdef = ob.ProblemDefinition(si)
        pdef.setStartAndGoalStates(s0, sg, 1e-6)
        planner = og.RRTConnect(si) if cfg.algorithm == "RRTConnect" else og.RRT(si)
        if cfg.range > 0:
            planner.setRange(cfg.range)
        planner.setProblemDefinition(pdef)
        planner.setup()
        ptc = ob.plannerOrTerminationCondition(ob.PlannerTerminationCondition(stop), ob.exactSolnPlannerTerminationCondition(pdef))
        try:
            planner.solve(ptc)
        except Exception as exc:  # noqa: BLE001 - an OMPL error is a failed search
            log.warning("configuration-time search failed: %s", exc)
            return None
        if not pdef.hasExactSolution():
            return None
        p = pdef.getSolutionPath()
        simp = og.PathSimplifier(si)
        simp.reduceVertices(p)
        x = np.array([s[0:8] for s in p.getStates()], dtype=float)
        x[0], x[-1] = x0, xg
        if np.any(np.diff(x[:, 7]) <= 0):  # never happens with a directed validator; refuse rather than trust
            return None
        return x
