"""Sampling-based motion planning in the composite joint space of several arms, with OMPL.

The arms of ``arms`` are planned together as one composite robot (the second-level problem P2 of the
IMAPIP paper); every other arm is frozen at ``q_rest`` and is an obstacle like the table and the bin.
The state space is OMPL's ``RealVectorStateSpace`` over the ``7 * len(arms)`` joints, bounded by the joint
limits. The validity of a state is :meth:`CollisionChecker.is_valid` of the composed full configuration;
the validity of a straight motion is :meth:`CollisionChecker.motion_valid` at ``resolution`` [rad] (the
largest single-joint step between checked states), installed as OMPL's motion validator, so that OMPL and
the final re-check test exactly the same states.

Planners (``PlannerConfig.algorithm``): ``BITstar`` (Gammell et al. 2015; the paper's choice), ``RRT``,
``RRTstar``, ``RRTConnect``, ``InformedRRTstar``, ``AORRTC`` and ``PRMstar``. The straight start-goal motion
is tested first and returned when valid (AORRTC cannot solve a problem whose straight motion is valid).
By default the search stops at the first exact solution (the path is a seed for trajectory optimisation);
``stop_on_first=False`` lets the asymptotically optimal planners improve it until the budget is spent.

Budget: a query's search stops after ``PlannerConfig.max_checks`` collision checks of single states
(:attr:`CollisionChecker.checks`, counted from the start of the query, the straight test included; states
answered from the query's memory are not counted), through an OMPL ``PlannerTerminationCondition`` on a
Python callable that OMPL evaluates between iterations. The count, unlike elapsed time, is the same on
every machine, so a seed decides the path. ``PlannerConfig.time_limit`` is only a wall-clock safety cap
of the search (and ``simplify_time`` of the simplification): a query stopped by it is marked
``PlanResult.capped`` (its outcome may not reproduce elsewhere).

Anytime record: the same callable reads the planner's best cost (``bestCost()``: BIT*, AORRTC, RRT*,
Informed RRT*) each time OMPL evaluates it and keeps every improvement as ``(checks, seconds, cost)`` in
``PlanResult.improvements`` (OMPL's intermediate-solution callback cannot be set from these bindings:
they do not convert a Python function to its ``std::function`` type). For the other planners (and for a
search that ends in the iteration that found its solution) the solution found is recorded when the
search ends.

Determinism: ``ompl.util.RNG.setSeed`` is called with the configured seed before any OMPL object that
samples is built, so a seed gives the same path (PRM* grows its roadmap in a second thread and is the
exception; its budget is read between 10 ms slices of its search, :func:`_solve_in_slices`). Every returned path is re-checked with the library's checker; a spent budget or a path
that fails the re-check is a failed :class:`PlanResult`, never an exception and never an unchecked path.

No OMPL object leaves this module: results are :class:`~lgp_binpick.types.JointPath`.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import ompl.base as ob
import ompl.geometric as og
import ompl.util as ou

from lgp_binpick.collision import CollisionChecker
from lgp_binpick.errors import CollisionError, InvalidInputError, UnknownNameError
from lgp_binpick.types import JointPath
from lgp_binpick.workcell import Workcell

log = logging.getLogger(__name__)

ou.setLogLevel(ou.LOG_WARN)

#: Planner names accepted by :class:`PlannerConfig`.
ALGORITHMS = ("BITstar", "RRT", "RRTstar", "RRTConnect", "InformedRRTstar", "AORRTC", "PRMstar")
#: The default planner (see the README's planner benchmark for why it is not BIT*).
DEFAULT_ALGORITHM = "RRTConnect"
#: Planners that keep improving a solution until the budget is spent when ``stop_on_first`` is False.
ASYMPTOTICALLY_OPTIMAL = ("BITstar", "RRTstar", "InformedRRTstar", "AORRTC", "PRMstar")
#: The default search budget of a query [collision checks of single states] (:attr:`PlannerConfig.max_checks`).
#: Chosen on ``lgp-binpick bench planners`` (30 scenarios, seed 0, 1 s time limit, before the budget): the
#: successful queries of every planner used at most 22,033 checks (PRM* on ``panda_quad``; RRT-Connect
#: at most 1,585), so none of them fails at this budget; about 1.2-1.8 s of RRT-Connect or BIT* on
#: ``panda_quad`` on an unloaded 2-core machine. Re-run at this budget (10 s cap, the machine 5x as loaded):
#: the same success rate for every planner on both cells, no query capped, and every query of a
#: reproducible planner that the time limit had not ended gave the same path and check count.
DEFAULT_MAX_CHECKS = 25_000


class PlanStatus(enum.Enum):
    """Outcome of a planning query."""

    STRAIGHT = "straight"  # the straight start-goal motion is valid and was returned
    EXACT = "exact"  # the planner found a path that reaches the goal
    BUDGET = "budget"  # no exact solution within the budget of checks (or the wall-clock cap: ``capped``)
    INVALID_PATH = "invalid_path"  # the planner's path failed the library's re-check (never returned)
    NOT_STRAIGHT = "not_straight"  # a straight-only query whose straight motion is in collision
    PLANNER_ERROR = "planner_error"  # OMPL reported an error (invalid start/goal state for it, crash)

    @property
    def success(self) -> bool:
        return self in (PlanStatus.STRAIGHT, PlanStatus.EXACT)


@dataclass(frozen=True)
class BITstarConfig:
    """Settings of OMPL's BIT* (Gammell, Srinivasa, Barfoot 2015).

    Tuning on 20 four-arm pick scenarios (``panda_quad``, 28 DOF, home -> pre-grasp of all arms, the
    straight motion invalid in all of them), 3 s limit, no simplification. The machine was shared with
    other jobs (load 5-15 on 2 cores), so the cost is counted in collision checks of single states to the
    first solution, which does not depend on the load (failures count as infinite):

    ==========================================  ======  ====================  =================
    planner and setting                         solved  median checks, first  75th percentile
    ==========================================  ======  ====================  =================
    BIT* 50 samples/batch, rewire 1.1           14/20   9920                  inf
    BIT* 100 samples/batch, rewire 1.1 (OMPL)   13/20   5472                  inf
    BIT* 200 samples/batch, rewire 0.7          16/20   3457                  9435
    BIT* 200 samples/batch, rewire 1.5          16/20   2584                  9261
    BIT* 300 samples/batch, rewire 1.1          17/20   2374                  9628
    BIT* 300 samples/batch, rewire 1.5          16/20   2296                  11164
    BIT* 500 samples/batch, rewire 1.1          17/20   3924                  12117
    BIT* 1000 samples/batch, rewire 1.1         17/20   3819                  11100
    RRT-Connect, range 1 rad                    20/20   824                   1431
    RRT-Connect, range 2 rad                    20/20   843                   2264
    RRT-Connect, range 3 rad                    18/20   706                   3282
    RRT-Connect, OMPL's range (5.6 rad)         16/20   1974                  4844
    AORRTC, range 2 rad                         20/20   1554                  1998
    ==========================================  ======  ====================  =================

    (An earlier wall-clock sweep with a 1 s limit agreed: r-disc neighbourhoods with just-in-time
    sampling solved 9/20, turning pruning off changed nothing measurable: pruning only acts after a first
    solution.) Small batches make BIT* re-sample and re-check too often in 28 DOF; very large ones spend
    the time on the first batch's edge queue; the rewiring factor matters little. We keep 300 samples per
    batch and OMPL's rewiring factor 1.1 (best success, fewest checks). Even so BIT* needs about three
    times the checks of RRT-Connect and fails a sixth of the four-arm queries, so it cannot meet the
    issue's four-arm target (95 % within 1 s, median under 150 ms): the default planner is RRT-Connect
    with a range of 1 rad (:data:`DEFAULT_ALGORITHM`) and BIT* stays selectable (``algorithm="BITstar"``).
    OMPL 2's BIT* has no range and ignores the "delay rewiring" and "strict queue ordering" options, so
    they are not offered.

    Attributes:
        samples_per_batch: states sampled per batch [-] (OMPL default 100).
        rewire_factor: multiplier of the k-nearest / r-disc connection count or radius [-] (OMPL 1.1).
        use_k_nearest: k-nearest instead of r-disc neighbourhoods (OMPL default True).
        pruning: prune the graph with the solution cost after each improvement.
        prune_threshold_fraction: relative cost change that triggers pruning [-].
        just_in_time_sampling: sample only inside the current cost bound (only with r-disc).
    """

    samples_per_batch: int = 300
    rewire_factor: float = 1.1
    use_k_nearest: bool = True
    pruning: bool = True
    prune_threshold_fraction: float = 0.05
    just_in_time_sampling: bool = False

    def __post_init__(self):
        if self.samples_per_batch < 1 or self.rewire_factor <= 0 or not 0 <= self.prune_threshold_fraction <= 1:
            raise InvalidInputError(f"invalid BIT* settings {self}")


@dataclass(frozen=True)
class PlannerConfig:
    """Settings of :class:`SamplingPlanner`.

    Attributes:
        algorithm: one of :data:`ALGORITHMS`.
        max_checks: the search's budget [collision checks of single states, ``CollisionChecker.checks``]:
            it stops (status BUDGET, unless it has a solution) once the query has checked this many states,
            the straight test included (the simplification and the re-check are not budgeted: fixed work).
        time_limit: wall-clock safety cap of the search [s]; a search stopped by it is marked
            ``PlanResult.capped`` (the budget, not this, should end a search).
        range: longest edge the tree planners add [rad] (joint-space Euclidean); 0 lets OMPL choose
            (a fifth of the space's extent: about 4 rad for two arms, 5.6 rad for four, too long in the
            crowded four-arm bin). Not used by BIT* and PRM*.
        resolution: largest single-joint step between checked states of a motion [rad]: the returned path
            is collision-free at it.
        search_resolution: the resolution the search checks its edges and the simplifier its shortcuts at
            [rad] (None: ``resolution``). With a coarser one the query checks fewer states; its path is then
            re-checked at ``resolution``: the simplified path first, else the raw path (whose shortcuts are
            then taken again at ``resolution``), and the query is searched again at ``resolution`` where the
            raw path fails too. ``PlanResult.path_raw`` is then the search's path, checked at its steps.
        seed: seed of OMPL's random number generator (every sample of a query comes from it).
        simplify: shortcut the first path with OMPL's ``PathSimplifier`` (vertex reduction, partial
            shortcuts, collapsing close vertices: four rounds of fixed work, so the result does not depend on
            the machine's speed; OMPL's time-budgeted ``simplify`` overran a 0.1 s budget by 2-5x on four
            arms and is not deterministic).
        simplify_time: wall-clock safety cap of the simplification [s] (it stops early there and the result
            is marked ``capped``).
        try_straight: test the straight start-goal motion first and return it when valid.
        stop_on_first: stop at the first exact solution (otherwise search until ``max_checks``).
        goal_bias: probability of sampling the goal (RRT, RRT*, Informed RRT*) [-].
        bitstar: BIT* settings.
    """

    algorithm: str = DEFAULT_ALGORITHM
    max_checks: int = DEFAULT_MAX_CHECKS
    time_limit: float = 10.0
    range: float = 1.0
    resolution: float = 0.02
    search_resolution: float | None = None
    seed: int = 0
    simplify: bool = True
    simplify_time: float = 0.5
    try_straight: bool = True
    stop_on_first: bool = True
    goal_bias: float = 0.05
    bitstar: BITstarConfig = field(default_factory=BITstarConfig)

    def __post_init__(self):
        if self.algorithm not in ALGORITHMS:
            raise UnknownNameError("planner", self.algorithm, ALGORITHMS)
        if not isinstance(self.max_checks, int | np.integer) or self.max_checks < 1:
            raise InvalidInputError(f"planner max_checks must be a positive integer count of collision checks, got {self.max_checks!r}")
        if not (self.time_limit > 0 and np.isfinite(self.time_limit)):
            raise InvalidInputError(f"planner time_limit (the wall-clock cap) must be a positive number of seconds, got {self.time_limit}")
        if not self.resolution > 0:
            raise InvalidInputError(f"planner resolution must be > 0 rad, got {self.resolution}")
        if self.search_resolution is not None and not (np.isfinite(self.search_resolution) and self.search_resolution > 0):
            raise InvalidInputError(f"planner search_resolution must be > 0 rad or None, got {self.search_resolution}")
        if self.range < 0 or self.simplify_time < 0 or not 0 <= self.goal_bias <= 1:
            raise InvalidInputError(f"invalid planner settings: range={self.range}, simplify_time={self.simplify_time}, goal_bias={self.goal_bias}")
        if not isinstance(self.seed, int | np.integer) or self.seed < 0:
            raise InvalidInputError(f"planner seed must be a non-negative integer, got {self.seed!r}")


@dataclass(frozen=True)
class PlanResult:
    """Result of :meth:`SamplingPlanner.plan`.

    Attributes:
        success: a valid path was found (``status`` is STRAIGHT or EXACT).
        status: the outcome.
        path: the (simplified) path from start to goal, re-checked; None on failure.
        path_raw: the planner's path before simplification (re-checked), None on failure.
        algorithm: the planner that ran.
        time_first: wall time from the start of the query to the first exact solution [s] (inf on failure).
        time_total: wall time of the whole query, simplification and re-check included [s].
        time_simplify: time spent simplifying [s].
        checks: collision checks of single states during the query [-].
        length_raw, length: joint-space lengths of ``path_raw`` and ``path`` [rad] (inf on failure).
        message: human-readable detail.
        capped: the wall-clock cap (``time_limit`` or ``simplify_time``) stopped the search or the
            simplification: the result may differ on another machine. False normally.
        improvements: each solution the search found that was better than the last, as (checks since the
            start of the query [-], wall time since it [s], path length [rad]), in order; the first is the
            first solution (``checks_first``, ``time_first``). Empty on failure. Read when OMPL evaluates
            the stop condition (between iterations) or when the search ends.
    """

    success: bool
    status: PlanStatus
    path: JointPath | None
    path_raw: JointPath | None
    algorithm: str
    time_first: float
    time_total: float
    time_simplify: float = 0.0
    checks: int = 0
    length_raw: float = float("inf")
    length: float = float("inf")
    message: str = ""
    capped: bool = False
    improvements: tuple[tuple[int, float, float], ...] = ()

    @property
    def checks_first(self) -> int | None:
        """Collision checks from the start of the query to the first exact solution [-] (None on failure)."""
        return self.improvements[0][0] if self.success and self.improvements else None

    @property
    def checks_per_s(self) -> float:
        """Collision checks per second of query time [1/s]."""
        return self.checks / self.time_total if self.time_total > 0 else 0.0


def seed_ompl(seed: int) -> None:
    """Seed OMPL's global random number generator (it must be > 0; OMPL complains when re-seeded)."""
    prev = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)  # "random number generation already started": expected, we re-seed per query
    try:
        ou.RNG.setSeed(int(seed) % 2_147_483_646 + 1)
    finally:
        ou.setLogLevel(prev)


class FunctionMotionValidator(ob.MotionValidator):
    """OMPL motion validator that calls the library's :meth:`CollisionChecker.motion_valid`."""

    def __init__(self, si, fn):
        super().__init__(si)
        self._fn = fn

    def checkMotion(self, s1, s2):  # noqa: N802 (OMPL's name)
        return self._fn(s1, s2)


class StopRule:
    """The stop condition of one OMPL search, as a callable for ``ob.PlannerTerminationCondition``.

    It is true once ``checker`` has checked ``max_checks`` states since ``t0``'s query began (the budget:
    deterministic) or once the wall clock passes ``t0 + time_limit`` (the safety cap: sets ``capped``).
    Each evaluation also reads the planner's best cost (``best_cost``, when set) and records every
    improvement as (checks, seconds since ``t0``, cost) in ``improvements``.

    Args:
        checker: the collision checker whose ``checks`` counter is the budget's unit.
        max_checks: the budget [collision checks of single states].
        time_limit: the cap [s] from ``t0``.
        t0: the ``time.perf_counter()`` instant the query started [s].
    """

    def __init__(self, checker: CollisionChecker, max_checks: int, time_limit: float, t0: float):
        self.checker = checker
        self.checks0 = checker.checks
        self.max_checks = int(max_checks)
        self.t0 = float(t0)
        self.t_cap = self.t0 + float(time_limit)
        self.capped = False
        self.best_cost: Callable[[], float] | None = None
        self.improvements: list[tuple[int, float, float]] = []

    @property
    def used(self) -> int:
        """Checks since the query began [-]."""
        return self.checker.checks - self.checks0

    def _record(self, cost: float, t: float) -> None:
        if np.isfinite(cost) and (not self.improvements or cost < self.improvements[-1][2] * (1 - 1e-12)):
            self.improvements.append((self.used, t - self.t0, float(cost)))

    def solved(self, cost: float, t: float) -> None:
        """The search ended with a solution of ``cost`` at ``t`` [s]: record it if the polls missed it (it
        was found in the last iteration) or it is better than their last."""
        self._record(cost, t)

    def __call__(self) -> bool:
        now = time.perf_counter()
        if self.best_cost is not None:
            self._record(self.best_cost(), now)
        if self.used >= self.max_checks:
            return True
        if now >= self.t_cap:
            self.capped = True
            return True
        return False


class SamplingPlanner:
    """Plan collision-free joint paths for a subset of the workcell's arms.

    Args:
        workcell: the cell.
        checker: the collision checker (a new one on ``workcell`` by default).
        config: planner settings; ``plan`` also takes a per-query config.

    Example:
        >>> planner = SamplingPlanner(Workcell.load("panda_dual"))
        >>> result = planner.plan(q_start, q_goal, arms=(0, 1))
        >>> result.success, result.status, result.path.q.shape
    """

    def __init__(self, workcell: Workcell, checker: CollisionChecker | None = None, config: PlannerConfig | None = None):
        self.workcell = workcell
        self.checker = checker if checker is not None else CollisionChecker(workcell)
        self.config = config if config is not None else PlannerConfig()

    # ------------------------------------------------------------------------------------- validation
    def validate_query(self, start, goal, arms: Sequence[int], q_rest=None) -> tuple[np.ndarray, np.ndarray, tuple[int, ...], np.ndarray]:
        """Check the sizes, limits and collisions of a query; return (start, goal, arms, q_rest) as arrays.

        Raises:
            UnknownNameError: an arm that does not exist.
            InvalidInputError: wrong size, NaN, repeated arms.
            JointLimitError: a joint outside its limits (names the arm and the joint).
            CollisionError: start or goal in collision (names the colliding bodies).
        """
        w = self.workcell
        arms = tuple(w.arm(a).index for a in arms)
        if not arms or len(set(arms)) != len(arms):
            raise InvalidInputError(f"arms must be a non-empty list of distinct arm indices, got {arms}")
        names = "+".join(w.arms[a].name for a in arms)
        q_rest = w.check_limits(w.q_home if q_rest is None else q_rest, what="q_rest (the configuration of the other arms)")
        start = w.check_limits(start, what=f"start of arms {names}", arms=arms)
        goal = w.check_limits(goal, what=f"goal of arms {names}", arms=arms)
        for what, q in (("start", start), ("goal", goal)):
            full = w.compose(q, arms, q_rest)
            if not self.checker.is_valid(full):
                pairs = self.checker.colliding_pairs(full)
                raise CollisionError(f"{what} of arms {names} is in collision: {', '.join(f'{a} - {b}' for a, b in pairs[:6]) or '(broadphase only)'}")
        return start, goal, arms, q_rest

    # ---------------------------------------------------------------------------------------- planning
    def plan(self, start, goal, arms: Sequence[int] = (0,), q_rest=None, config: PlannerConfig | None = None) -> PlanResult:
        """A collision-free joint path of ``arms`` from ``start`` to ``goal``.

        Args:
            start, goal: joint configurations of ``arms`` (7 * len(arms),) [rad], arm order as in ``arms``.
            arms: indices of the arms to move.
            q_rest: full configuration (nq,) [rad] whose other arms stay fixed (default: home).
            config: per-query settings (default: the planner's).

        Returns:
            A :class:`PlanResult`; expected failures (timeout) are failed results, not exceptions.

        Raises:
            InvalidInputError, JointLimitError, CollisionError: bad input (see :meth:`validate_query`).

        The checker remembers its verdicts for the query (:meth:`CollisionChecker.remembering`): the
        re-check of the path and the shortcuts' segments repeat states the planner has checked.
        """
        with self.checker.remembering():
            return self._query(start, goal, arms, q_rest, config)

    def _query(self, start, goal, arms, q_rest, config) -> PlanResult:
        cfg = config if config is not None else self.config
        start, goal, arms, q_rest = self.validate_query(start, goal, arms, q_rest)
        w, chk = self.workcell, self.checker
        idx = w.arm_indices(arms)
        res = cfg.resolution
        full = np.array(q_rest, float, copy=True)
        checks0 = chk.checks
        t0 = time.perf_counter()
        stop = StopRule(chk, cfg.max_checks, cfg.time_limit, t0)

        def compose(x) -> np.ndarray:
            q = full.copy()
            q[idx] = x
            return q

        def done(status, raw, path, t_simp=0.0, msg="", capped=False) -> PlanResult:
            t_total = time.perf_counter() - t0
            ok = status.success
            return PlanResult(ok, status, path if ok else None, raw if ok else None, cfg.algorithm,
                              stop.improvements[0][1] if ok else float("inf"), t_total, t_simp, chk.checks - checks0,
                              raw.length if ok else float("inf"), path.length if ok else float("inf"), msg,
                              stop.capped or capped, tuple(stop.improvements) if ok else ())

        # 1. the straight motion
        if cfg.try_straight and chk.motion_valid(compose(start), compose(goal), res, check_ends=False):
            p = JointPath(arms, np.stack([start, goal]))
            stop.improvements.append((chk.checks - checks0, time.perf_counter() - t0, p.length))
            return done(PlanStatus.STRAIGHT, p, p, msg="straight motion is valid")

        # 2. OMPL
        n = len(idx)
        res_search = res if cfg.search_resolution is None else cfg.search_resolution
        res_now = [res_search]  # the motion validator's resolution (the search's, then for a re-simplification)
        si, pdef, planner, ptc = self._ompl_problem(start, goal, idx, compose, res_search, res_now, cfg, stop)
        try:
            if cfg.algorithm == "PRMstar":
                status = _solve_in_slices(planner, pdef, stop, cfg.stop_on_first)
            else:
                status = planner.solve(ptc)
        except Exception as exc:  # an OMPL error must not escape as an exception  # noqa: BLE001
            log.warning("%s failed: %s", cfg.algorithm, exc)
            return done(PlanStatus.PLANNER_ERROR, None, None, msg=str(exc))
        t_solve = time.perf_counter() - t0
        exact = pdef.hasExactSolution()
        if not exact:
            why = f"the wall-clock cap of {cfg.time_limit:g} s" if stop.capped else f"the budget of {cfg.max_checks} checks"
            return done(PlanStatus.BUDGET, None, None,
                        msg=f"OMPL status {status.asString()}: no exact solution within {why} ({stop.used} checks, {t_solve:.3f} s)")
        og_path = pdef.getSolutionPath()
        stop.solved(og_path.length(), time.perf_counter())
        raw_q = self._path_to_array(og_path, n)
        t_simp = 0.0
        q_final = raw_q
        raw_og = None
        simp_capped = False
        if cfg.simplify and len(raw_q) > 2:
            ts = time.perf_counter()
            simp = og.PathSimplifier(si, pdef.getGoal(), pdef.getOptimizationObjective())
            if res_search != res:
                raw_og = og.PathGeometric(og_path)  # kept to simplify again at the resolution (below)
            simp_capped = _simplify_fixed(simp, og_path, ts + cfg.simplify_time)
            t_simp = time.perf_counter() - ts
            q_final = self._path_to_array(og_path, n)
        # endpoints exactly as requested
        for q in (raw_q, q_final):
            q[0], q[-1] = start, goal
        raw = JointPath(arms, raw_q)
        path = JointPath(arms, q_final) if q_final is not raw_q else raw
        # 3. re-check with the library's checker at the configured resolution
        def valid(p: JointPath) -> bool:
            return chk.path_valid(np.stack([compose(x) for x in p.q]), res)

        if res_search != res:
            # searched at coarser steps: what is returned must pass the resolution. The simplified path first
            # (then the raw one is not re-checked: ``path_raw`` is the search's, checked at its steps)
            if path is not raw and valid(path):
                return done(PlanStatus.EXACT, raw, path, t_simp, capped=simp_capped)
            if not valid(raw):
                log.info("%s: the path of the search at %.3f rad fails the re-check at %.3f rad; searching again at it",
                         cfg.algorithm, res_search, res)
                again = self._query(start, goal, arms, q_rest, dataclasses.replace(cfg, search_resolution=None))
                return _counted_from(again, chk.checks - checks0, t0, stop.capped or simp_capped)
            msg = ""
            if raw_og is not None:
                # its shortcuts were checked at the coarser steps: shortcut the raw path again at the resolution
                ts = time.perf_counter()
                res_now[0] = res
                simp_capped |= _simplify_fixed(simp, raw_og, ts + cfg.simplify_time)
                t_simp += time.perf_counter() - ts
                q_again = self._path_to_array(raw_og, n)
                q_again[0], q_again[-1] = start, goal
                log.info("%s: the path simplified at %.3f rad fails the re-check at %.3f rad; simplified again at it",
                         cfg.algorithm, res_search, res)
                resimplified = JointPath(arms, q_again)
                if valid(resimplified):
                    return done(PlanStatus.EXACT, raw, resimplified, t_simp, msg="the path was simplified again at the resolution",
                                capped=simp_capped)
                msg = "the simplified paths failed the re-check; the unsimplified path is returned"
            return done(PlanStatus.EXACT, raw, raw, t_simp, msg, capped=simp_capped)
        if not valid(raw):
            log.warning("%s returned a path that fails the re-check", cfg.algorithm)
            return done(PlanStatus.INVALID_PATH, None, None, t_simp, msg="the planner's path failed the re-check")
        msg = ""
        if path is not raw and not valid(path):
            # the shortcuts interpolate new vertices between checked states; one of them may collide
            log.info("%s: the simplified path fails the re-check; returning the unsimplified one", cfg.algorithm)
            path, msg = raw, "the simplified path failed the re-check; the unsimplified path is returned"
        return done(PlanStatus.EXACT, raw, path, t_simp, msg, capped=simp_capped)

    def _ompl_problem(self, start, goal, idx, compose, res_search: float, res_now: list[float], cfg: PlannerConfig,
                      stop: StopRule):
        """The OMPL problem of a query, after seeding OMPL with ``cfg.seed``: the arms' joint box [rad], state
        and motion validity through the library's checker (motions at ``res_now[0]`` [rad], which the caller
        may lower for a re-simplification), start and goal, the path-length objective and the planner.

        Returns:
            the space information, the problem definition, the set-up planner and its termination condition
            (``stop``, or the first exact solution for a planner that is not asymptotically optimal).
        """
        w, chk = self.workcell, self.checker
        seed_ompl(cfg.seed)
        n = len(idx)
        space = ob.RealVectorStateSpace(n)
        bounds = ob.RealVectorBounds(n)
        for i, j in enumerate(idx):
            bounds.setLow(i, float(w.lower[j]))
            bounds.setHigh(i, float(w.upper[j]))
        space.setBounds(bounds)
        si = ob.SpaceInformation(space)

        def state_valid(s) -> bool:
            return chk.is_valid(compose(s[0:n]))

        def motion_valid(s1, s2) -> bool:
            return chk.motion_valid(compose(s1[0:n]), compose(s2[0:n]), res_now[0], check_ends=False) and chk.is_valid(compose(s2[0:n]))

        si.setStateValidityChecker(state_valid)
        mv = FunctionMotionValidator(si, motion_valid)
        si.setMotionValidator(mv)
        # informs planners that reason about the segment resolution (not used for checking: mv does it)
        space.setLongestValidSegmentFraction(min(1.0, res_search / max(space.getMaximumExtent(), 1e-9)))
        si.setup()
        s_start, s_goal = si.allocState(), si.allocState()
        for i in range(n):
            s_start[i] = float(start[i])
            s_goal[i] = float(goal[i])
        pdef = ob.ProblemDefinition(si)
        pdef.setStartAndGoalStates(s_start, s_goal, 1e-6)
        objective = ob.PathLengthOptimizationObjective(si)
        if cfg.stop_on_first:
            # any finite cost satisfies the objective: RRT*, Informed RRT*, PRM* and BIT* return at the first
            # solution (they add it to the problem only when solve() ends, so the exact-solution condition
            # alone would not stop them)
            objective.setCostThreshold(ob.Cost(float("inf")))
        pdef.setOptimizationObjective(objective)
        planner = self._make_planner(si, cfg)
        planner.setProblemDefinition(pdef)
        planner.setup()
        if hasattr(planner, "bestCost"):
            stop.best_cost = lambda: planner.bestCost().value()
        ptc = ob.PlannerTerminationCondition(stop)
        if cfg.stop_on_first or cfg.algorithm not in ASYMPTOTICALLY_OPTIMAL:
            ptc = ob.plannerOrTerminationCondition(ptc, ob.exactSolnPlannerTerminationCondition(pdef))
        return si, pdef, planner, ptc

    def plan_straight(self, start, goal, arms: Sequence[int] = (0,), q_rest=None, resolution: float | None = None) -> PlanResult:
        """The straight joint motion start -> goal if it is collision-free (status STRAIGHT), else NOT_STRAIGHT.

        Args: as :meth:`plan`; ``resolution`` [rad] defaults to the config's.
        """
        res = self.config.resolution if resolution is None else float(resolution)
        start, goal, arms, q_rest = self.validate_query(start, goal, arms, q_rest)
        w, chk = self.workcell, self.checker
        c0, t0 = chk.checks, time.perf_counter()
        ok = chk.motion_valid(w.compose(start, arms, q_rest), w.compose(goal, arms, q_rest), res, check_ends=False)
        dt = time.perf_counter() - t0
        p = JointPath(arms, np.stack([start, goal]))
        if ok:
            return PlanResult(True, PlanStatus.STRAIGHT, p, p, "straight", dt, dt, 0.0, chk.checks - c0, p.length, p.length,
                              improvements=((chk.checks - c0, dt, p.length),))
        return PlanResult(False, PlanStatus.NOT_STRAIGHT, None, None, "straight", float("inf"), dt, 0.0, chk.checks - c0,
                          message="the straight motion is in collision")

    # ------------------------------------------------------------------------------------------ helpers
    @staticmethod
    def _path_to_array(p, n: int) -> np.ndarray:
        return np.array([s[0:n] for s in p.getStates()], dtype=float)

    @staticmethod
    def _make_planner(si, cfg: PlannerConfig):
        a = cfg.algorithm
        if a == "BITstar":
            p = og.BITstar(si)
            b = cfg.bitstar
            p.setSamplesPerBatch(b.samples_per_batch)
            p.setRewireFactor(b.rewire_factor)
            p.setUseKNearest(b.use_k_nearest)
            p.setPruning(b.pruning)
            p.setPruneThresholdFraction(b.prune_threshold_fraction)
            if b.just_in_time_sampling and not b.use_k_nearest:
                p.setJustInTimeSampling(True)
            p.setStopOnSolnImprovement(cfg.stop_on_first)
            return p
        if a == "PRMstar":
            return og.PRMstar(si)
        cls = {"RRT": og.RRT, "RRTstar": og.RRTstar, "RRTConnect": og.RRTConnect,
               "InformedRRTstar": og.InformedRRTstar, "AORRTC": og.AORRTC}[a]
        p = cls(si)
        if cfg.range > 0:
            p.setRange(cfg.range)
        if a in ("RRT", "RRTstar", "InformedRRTstar"):
            p.setGoalBias(cfg.goal_bias)
        return p


#: wall-clock length of one PRM* slice [s] (:func:`_solve_in_slices`)
PRM_SLICE = 0.01


def _counted_from(again: PlanResult, checks: int, t0: float, capped: bool) -> PlanResult:
    """The result of the second search of a query (at the full resolution), its checks and its improvements'
    times [s] counted from the start ``t0`` of the query (``checks`` by then); ``capped``: the first search's."""
    shift = checks - again.checks
    dt = (time.perf_counter() - t0) - again.time_total
    imp = tuple((c + shift, t + dt, cost) for c, t, cost in again.improvements)
    return dataclasses.replace(again, time_total=time.perf_counter() - t0, checks=checks,
                               time_first=imp[0][1] if imp else again.time_first, improvements=imp,
                               capped=again.capped or capped,
                               message="searched again at the resolution: " + (again.message or again.status.value))


def _solve_in_slices(planner, pdef, stop: StopRule, stop_on_first: bool):
    """PRM*'s search, stopped by ``stop`` between slices of :data:`PRM_SLICE` seconds.

    OMPL's PRM* grows its roadmap in a second thread that also evaluates the stop condition, and a Python
    condition there deadlocks these bindings (seen with a trivial 2-D problem); so PRM* gets OMPL's timed
    condition for short slices and its roadmap, which persists between ``solve`` calls, grows slice by
    slice until the budget, the cap or (``stop_on_first``) a solution ends it. The budget is then
    overshot by up to one slice's checks, and PRM* stays what it was: not reproducible from its seed.
    """
    status = planner.solve(ob.timedPlannerTerminationCondition(PRM_SLICE))
    while not stop():
        if pdef.hasExactSolution():
            stop.solved(pdef.getSolutionPath().length(), time.perf_counter())
            if stop_on_first:
                break
        status = planner.solve(ob.timedPlannerTerminationCondition(PRM_SLICE))
    return status


def _simplify_fixed(simp, path, cap: float, rounds: int = 4) -> bool:
    """Shortcut a path with a fixed amount of work (deterministic): ``rounds`` rounds, fewer when a round
    changes nothing. The wall clock ``cap`` (a ``time.perf_counter()`` instant [s]) only stops it early;
    returns whether it did (then the result depends on the machine)."""
    for _ in range(rounds):
        changed = simp.reduceVertices(path, 0, 0, 0.33)
        if time.perf_counter() > cap:
            return True
        changed |= simp.partialShortcutPath(path, 0, 0, 0.33, 0.005)
        if time.perf_counter() > cap:
            return True
        changed |= simp.reduceVertices(path, 0, 0, 0.33)
        changed |= simp.collapseCloseVertices(path, 0, 0)
        if not changed:
            break
        if time.perf_counter() > cap:
            return True
    return False
