"""Trajectory optimisation of a skeleton (the paper's Eq. 1) in CasADi, with IPOPT.

The motion of all active arms over the moving phases of a :class:`~lgp_binpick.skeleton.Skeleton` is one
nonlinear program over knots ``q_0 ... q_N`` (the arms' joints stacked) and one duration ``T_p`` per moving
phase (phase ``p`` has ``n_p`` intervals of ``h_p = T_p / n_p``). Two formulations share every constraint
except the dynamics rows (``OptimizeConfig.formulation``).

**Time-optimal (default, ``"time_optimal"``).** The durations are variables and the program minimises the
execution time, so the *shape* of the path is optimised for how fast it can be traversed (the final timing is
TOPPRA's, :mod:`lgp_binpick.motion.retime`, at the same limits)::

    min   w_time Σ_p T_p  +  w_smooth Σ_k ||Δ²q_k / a_max||²                        (costs "duration", "smoothness")
    s.t.  lower <= q_k <= upper                                                     (bounds "joint_limits")
          |q_{k+1} - q_k| <= v_max h_k                                              ("velocity/k{k}")
          |q_{k+1} - 2 q_k + q_{k-1}| <= a_max h²        inside a phase              ("acceleration/k{k}")
          |2 (h⁻ Δq⁺ - h⁺ Δq⁻) / (h⁻ + h⁺)| <= a_max h⁻ h⁺   at a phase boundary      ("acceleration/k{k}")
          |2 (q_{k±1} - q_k)| <= a_max h²               at a rest knot               ("acceleration/k{k}")
          h(q) = 0  for every equality ConstraintSpec of the skeleton               (by its name)
          g(q) <= 0 for every inequality ConstraintSpec                             (by its name)
          d(sphere_i(q_k), sphere_j(q_k)) >= margin_arms  for the selected pairs     ("collision/a0-a1/k{k}")
          d(sphere_i(q_k), table or wall) >= margin_env   for the selected items     ("collision/a0-env/k{k}")
          T_min <= T_p <= T_max                                                     (bounds "duration")

The velocity rows are linear in ``(q, T)`` and the acceleration rows polynomial (the finite-difference
acceleration multiplied out by ``h²``, so no row divides by a variable); ``Δ²q_k`` in the smoothness term is
the left-hand side of the knot's acceleration row (a small regulariser in [s⁴], ``w_smooth = 0.1``: it only
picks a smooth path among the nearly time-optimal ones). A *rest knot* is the start, the end and the end of a
phase followed by a phase that does not move (``grasp``): the motion starts and stops there. On one joint
between rest states the program reproduces the analytic bang-coast-bang time ``D/v + v/a`` to 0.1 % with 8
intervals (tested). The warm start is the sampled path *with its TOPPRA timing* (a
:class:`~lgp_binpick.types.JointTrajectory` seed with phase start times: knots at uniform times per phase,
durations from the trajectory, :meth:`TrajectoryOptimizer.trajectory_seed`), which satisfies the velocity and
acceleration rows up to the finite-difference error; path seeds get durations 1.5 times their
velocity/acceleration-limited time. With a timed seed each phase duration is bounded by
``seed_time_factor`` (1.1) times the seed's: without this bound IPOPT settled, in 2 of 100 bench scenarios,
in a slow local optimum where a wrist joint swung 0.9 rad out and back during the descend (the TCP stays in
its tube, the orientation is only fixed at the grasp), and the motion took twice the sampled one's time. If the time-optimal solve fails after its repairs, the result of the
smooth formulation from the same seed is returned (``fallback``; ``timings_ms["fallback"] = 1``, the times add
up).

**Smooth (``"smooth"``, the first formulation).** Durations fixed from the seed (parameters), every velocity
and acceleration row linear, the cost ``w_acc Σ_k h_k ||a_k||² + w_len Σ ||Δq||²/h + w_time Σ_k τ_k`` (costs
"acceleration", "length", "duration") with slacks ``τ_k >= |Δq_kj| / v_max_j`` (rows ``speed/k{k}``), the
bottleneck joint's time per interval at full speed. With ``free_time=True`` the durations are variables and
the cost ``w_acc Σ h ||a||² + w_time Σ T_p``.

**What was tried for the execution time** (on ``lgp-binpick bench motion``, ratio = optimised / simplified
sampled, both retimed by TOPPRA; the smaller experiments on 24 cached scenarios, 12 of them hard):

* the smooth formulation: median ratio 0.824 where the straight motion collides, 0.956 overall (6 cm bin
  walls); sweeps of its weights and knot counts moved it by at most 0.02;
* the time-optimal formulation with the optimised path retimed with its knot times as the spline
  parameter: no gain (hard median 0.86 against 0.85 for the smooth one). TOPPRA then needed about 9 % more
  than the program's own duration, because a cubic spline through bang-bang knots overshoots the
  accelerations between them, and its limit repairs scaled the limits down by 3-10 %;
* what helped: retiming *both* paths with the chord-length parameter (as the sampled paths always were)
  and the same TOPPRA grid of at least 200 points per piece (the grid had been 10 per waypoint segment, i.e.
  finer for the 11-segment optimised path than for a 3-segment sampled one, which also made the comparison
  slightly unfair to the sampled path), the timed seed, and the seed-time bound on the durations;
* no help: 16 approach intervals instead of 8 (no shorter motions, solves 3-4 times slower), 10 (worse), a
  descend of 2 intervals (worse); ``w_smooth`` 0.3-10 (more failures and fallbacks, no shorter motions); a
  ``path`` cost (``w_path`` 0.1: longer motions); a seed-time factor of 1.0 instead of 1.1 (better on some
  scenarios, worse on others); more collision slots per knot (6/4 instead of 4/3: more time per iteration
  than the re-selections they saved, measured before a pair left inside its margin failed the result; with that
  rule, 6 arm slots save iterations, see ``arm_slots``); a 2 mm smaller relaxation at the pinned knots (``relax_tolerance`` 0:
  iteration limits).

The target ratio of 0.75 on the hard scenarios is below what any motion can reach on this benchmark: the
per-scenario lower bound ``joint_bound_ik_s`` of the bench (every joint alone at its velocity and
acceleration limits, from rest at the start to rest at the best of 17 IK solutions of each arm's grasp pose)
is 0.774 of the sampled duration in the median of the 40 hard scenarios, because the shoulder joint
(a_max 7.5 rad/s²) travels about 1 rad in most of them, which alone takes 0.8-1.0 s.

Distances come from :mod:`lgp_binpick.motion.spheres` (arm
spheres, table plane, wall capsules). To keep the program small, each knot has a fixed number of collision
*slots* per arm pair (``arm_slots``) and per arm against the environment (``env_slots``); the sphere pair of a
slot is a parameter (one-hot selection weights), chosen at solve time as the closest gated pairs of the
current knots and their neighbours (below ``activation`` [m]). After a solve the distances of *all* gated
pairs are evaluated at the knots; if an unselected pair is closer than its margin, the slots are re-selected
and the program re-solved from the result (at most ``reselect`` times). Arms that are not active are fixed
obstacles at ``q_rest`` (their sphere centres are parameters).

**Build once, solve often.** :meth:`TrajectoryOptimizer.build` returns a :class:`Program` (the CasADi
``nlpsol`` with every row of ``g`` named) cached by the skeleton's *structure* (phases, constraint names and
kinds, arms) and the config; targets, the start state and the inactive arms' spheres are parameters, so
another grasp is a new solve, not a new build. Inspect ``program.nlp`` / ``program.row_names``, change the
config, rebuild.

**Solver.** IPOPT (MUMPS) is the default, with the exact Hessian of the cost and of the skeleton
constraints and the collision rows linearised (``collision_curvature=False``). Also tried, on the bench's
two-arm motions: IPOPT with a limited-memory Hessian (without collision rows: 19 instead of 7 iterations and
about 25 times slower); IPOPT with the collision rows' curvature (about 8 times slower per iteration);
CasADi's JIT compilation of the program (a 40 MB C file that gcc had not compiled after minutes); CasADi's
``sqpmethod`` with ``qrqp`` (0.1-4 minutes per solve with its exact Hessian, and one failure in three).
Any ``nlpsol`` plugin name can be given in :class:`OptimizeConfig` (``solver``). The re-solves after a slot
re-selection or a repair use a second IPOPT instance of the same program that warm-starts from the previous
primal-dual point (``warm_resolve``; they then take 0-3 iterations instead of about 10), and the tolerance is
1e-4 (1e-6 gave the same motions for about 25 % more time). IPOPT's SPRAL linear solver (4 times slower than
MUMPS here), the monotone barrier strategy (twice the iterations), other ``mu_init`` and no NLP scaling were
tried and did not help; about 70 % of IPOPT's time is its own linear algebra, 30 % the CasADi functions.

**Verification.** After the solve, every named constraint is evaluated and compared with its tolerance, and
the knots, joined linearly, are checked densely on the exact meshes with
:class:`~lgp_binpick.collision.CollisionChecker`; the minimum clearance (the sphere model at the knots, or the exact meshes with ``clearance_samples``) is reported. A
collision triggers the documented repair: the margins grow by ``repair_margin`` [m] and the program is
re-solved from the result; if it still collides, it is re-solved once more with the knots the skeleton pins
(pre-grasp, descend, grasp) held at the seed's configurations (where those are collision-free); if it still
collides the result fails with status ``COLLISION`` and the colliding geometry pairs. A gated sphere pair
inside its margin at a knot (after the slot re-selections) or at the midpoint of two knots fails the result
with that pair's collision row named and runs the same repairs. A result never passes silently.

**First valid iterate.** An IPOPT intermediate callback checks every iterate with the same verification (the
margins at the knots only) and keeps the first that passes (``OptimizeResult.first_valid``, with its
iteration count and time); it is returned if the converged solve fails. Until it is found, the first solve
stops at an iterate that holds every row but leaves a pair that no slot watches inside its margin, and the
slots are re-selected there (``stale_stops``). Every stop counts iterations, never time.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from enum import StrEnum

import casadi as cs
import numpy as np

from lgp_binpick.collision import CollisionChecker
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.kinematics import IKConfig, solve_grasp_ik, solve_ik
from lgp_binpick.motion.casadi_kinematics import SymbolicKinematics
from lgp_binpick.motion.nlp_call import solve
from lgp_binpick.motion.spheres import (
    SphereModel,
    arm_slot_distance,
    arm_slot_size,
    arm_slot_values,
    closest_slots,
    env_distances,
    env_slot_distance,
    env_slot_size,
    env_slot_values,
    fit_sphere_model,
    knot_neighbour_min,
    pair_distances,
)
from lgp_binpick.motion.user_terms import Knot, user_rows
from lgp_binpick.skeleton import ConstraintKind, ConstraintSpec, CostSpec, Skeleton
from lgp_binpick.transforms import grasp_rotation
from lgp_binpick.types import JointPath, JointTrajectory
from lgp_binpick.workcell import Workcell

log = logging.getLogger(__name__)


class OptimizeStatus(StrEnum):
    """Outcome of :meth:`TrajectoryOptimizer.solve`."""

    SUCCESS = "success"
    SOLVER_FAILED = "solver_failed"  # IPOPT did not converge (infeasible or iteration limit)
    CONSTRAINT_VIOLATION = "constraint_violation"  # converged, but a named constraint is out of tolerance
    COLLISION = "collision"  # the exact-mesh check found a collision (after the repairs)
    SEED_FAILED = "seed_failed"  # no seed could be built (an unreachable pose in the skeleton)


FORMULATIONS = ("time_optimal", "smooth")


@dataclass(frozen=True)
class OptimizeConfig:
    """Settings of the trajectory optimiser.

    Attributes:
        intervals: knot intervals per moving phase name; phases not listed get ``default_intervals``.
        default_intervals: intervals of an unlisted moving phase.
        w_acc: weight of the integrated squared acceleration ``Σ h ||a||²`` (cost ``acceleration``).
        w_len: weight of the length term ``Σ ||Δq||² / h`` (= ∫ ||q̇||² dt; cost ``length``, fixed time only).
        w_time: weight of the duration term (cost ``duration``): with free time ``Σ T_p``; with fixed time
            ``Σ_k τ_k``, where the slack ``τ_k >= |Δq_kj| / v_max_j`` (rows ``speed/k{k}``) is the time of
            interval ``k`` at the bottleneck joint's full speed, so the term is the velocity-limited execution
            time of the path (a smooth L∞ length), the quantity TOPPRA's timing follows.
        formulation: ``"time_optimal"`` (minimum time, the default) or ``"smooth"`` (see the module docstring).
        w_smooth: weight of the time-optimal program's regulariser ``Σ ||Δ²q / a_max||²`` [1/s⁴] (cost
            ``smoothness``).
        w_path: weight of ``Σ ||Δq / v_max||²`` [1/s²] in the time-optimal program (cost ``path``; 0 by default:
            0.1 lengthened the motions, 0.01 did not prevent the slow local optima that ``seed_time_factor``
            prevents).
        seed_time_factor: with a timed seed, each phase duration is bounded by this times the seed's [-] (0:
            no bound), so that the optimised motion is never much slower than the seed it starts from.
        fallback: formulation solved from the same seed when the first one fails ('' for none).
        hold_box: in the second repair the pinned knots stay within this of the seed's joints [rad] (0: held
            exactly).
        warm_resolve: re-solves (slot re-selections, repairs) warm-start IPOPT from the previous primal-dual
            point.
        free_time: phase durations are variables (paper-style minimum time) instead of parameters fixed from
            the seed (the default: every velocity and acceleration row is then linear, the cost quadratic,
            and the final timing is TOPPRA's anyway).
        collision_curvature: include the second derivatives of the collision rows in IPOPT's Hessian (off:
            they are linearised each iteration, which is several times cheaper per iteration; CasADi's JIT of
            the full Hessian was tried and gives a 40 MB C file that takes minutes to compile).
        t_min, t_max: bounds of each phase duration [s].
        margin_arms: clearance between spheres of different arms [m].
        margin_env: clearance between arm spheres and table / bin walls [m].
        gate: sphere pairs that cannot come within this distance are left out [m].
        arm_slots: collision slots per knot and arm pair (6: on 12 crossings and 12 swaps, 6 instead of 4 slots
            and 6 re-selections instead of 2 took 16 / 24 IPOPT iterations instead of 45 / 41 in the median,
            fewer re-selections, no pair left inside its margin; ``docs/benchmarks.md``).
        env_slots: collision slots per knot and arm against table and walls.
        activation: pairs closer than this at a knot or its neighbours are candidates for a slot [m].
        reselect: re-selections of the slots after a solve whose knots bring unselected pairs too close. If a
            gated pair is still inside its margin after the last one, at a knot or at the midpoint of two knots
            joined linearly, the result fails with that pair's collision row named (``collision/a0-a1/k6``,
            ``collision/a0-env/k5-k6`` between knots) and the repairs run, as for a collision. The midpoints
            matter: on 40 two-arm swaps, 4 of 200 optimised trajectories came 0.2-3.3 mm closer to a bin wall
            than the 10 mm margin between two knots that held it. (Before, the
            result passed: on 12 two-arm swaps from the straight line, 5 ended with a sphere pair 2-39 mm inside
            its margin at a knot after 2 re-selections, and a BIT*-seeded swap came within 1.1 mm of the table on
            the exact meshes.)
        relax_tolerance: at knots pinned by the skeleton, a pair closer than its margin in the seed must stay
            within this of the seed's distance [m] (see :meth:`TrajectoryOptimizer._margin_tables`).
        max_overlap: the largest sphere overlap allowed there [m].
        collisions: add the collision rows (off: only limits and skeleton constraints).
        solver: nlpsol plugin (``"ipopt"`` default; ``"sqpmethod"`` works too).
        max_iter, tol: solver iteration limit and tolerance. ``max_iter`` is the solve's only budget: no
            ``max_cpu_time`` or ``max_wall_time`` is set (IPOPT's defaults, 1e6 s and 1e20 s, never bind), so
            where a solve stops does not depend on the machine's speed.
        hessian: ``"exact"`` or ``"limited-memory"`` (IPOPT).
        check_resolution: joint step of the exact-mesh check of the result [rad].
        clearance_samples: states along the result (knots joined linearly) at which the exact-mesh clearance
            ``min_clearance`` is measured (:func:`clearance`, about 4 ms a state); 0 (the default): the sphere
            model's clearance at the knots instead (:meth:`TrajectoryOptimizer.sphere_clearance`, a lower bound
            of the exact one there, computed with the slot check at no cost).
        repair_attempts: re-solves after a detected collision: the first with margins grown by
            ``repair_margin``, the second also holding the pinned knots (pre-grasp, descend, grasp) at the seed
            where the seed is collision-free there.
        repair_margin: margin increase per repair [m].
        ik_restarts: random restarts of the IK that builds the waypoint seed.
        refine_factor: if the repairs leave a collision, the program is solved once more with every phase's
            intervals multiplied by this factor, warm-started from the last solution (1: never). The
            collision rows hold at the knots only, and the exact check joins the knots linearly: with 8
            intervals a long motion can cut a corner between two knots (``lgp-binpick bench motion --family
            swap``, 15 two-arm swaps, seeded by 4 planners and the straight line: 2 of 75 solves ended in a
            collision; with the refinement, see docs/benchmarks.md).
        first_valid: check IPOPT's iterates as the solve runs (an intermediate callback) and keep the first one
            that passes the verification (every named constraint within tolerance, every gated sphere pair at
            its margin at the knots, the knots joined linearly free on the exact meshes; the converged result
            must also hold the margins at the midpoints between the knots, which the rows do not): the result's
            ``first_valid`` path, reached after ``timings_ms["first_valid_iteration"]`` iterations in
            ``timings_ms["first_valid"]`` [ms]. The solve goes on to convergence; if its result fails (after
            the repairs and the refinement), the first valid iterate is returned instead (``solver_status``
            ``First_Valid_Iterate``). Counted in iterations: which iterate is first does not depend on the
            machine.
        stale_stops: with ``first_valid``, the first this many solves (each a re-selection) stop, before the
            first valid iterate, at an iterate that holds every row but brings a gated pair that no slot watches
            inside its margin; the slots are re-selected there and the program solved again from that iterate
            (cold: IPOPT's multipliers of an unconverged iterate made the warm re-solve slower). A swap's
            iterates held every row from the second iteration on while pairs the straight line had not brought
            close stayed 30-150 mm inside their margins until the solve converged. On 12 two-arm swaps from the
            straight line, first valid iterate / converged after 9 / 23.5 iterations (median) with 0 stops,
            7 / 22.5 with 1, 5.5 / 55 with 2.
    """

    intervals: Mapping[str, int] = field(default_factory=lambda: {"approach": 8, "descend": 3, "lift": 3,
                                                                  "transfer": 8, "retreat": 8})
    default_intervals: int = 6
    w_acc: float = 0.1
    w_len: float = 0.05
    w_time: float = 1.0
    free_time: bool = False
    formulation: str = "time_optimal"
    w_smooth: float = 0.1
    w_path: float = 0.0
    seed_time_factor: float = 1.1
    hold_box: float = 0.03
    fallback: str = "smooth"
    warm_resolve: bool = True
    collision_curvature: bool = False
    t_min: float = 0.05
    t_max: float = 20.0
    margin_arms: float = 0.02
    margin_env: float = 0.01
    gate: float = 0.1
    arm_slots: int = 6
    env_slots: int = 3
    activation: float = 0.2
    reselect: int = 6
    relax_tolerance: float = 0.002
    max_overlap: float = float("inf")
    collisions: bool = True
    solver: str = "ipopt"
    max_iter: int = 150
    tol: float = 1e-4
    hessian: str = "exact"
    check_resolution: float = 0.02
    clearance_samples: int = 0
    repair_attempts: int = 2
    repair_margin: float = 0.02
    ik_restarts: int = 4
    refine_factor: int = 2
    first_valid: bool = True
    stale_stops: int = 1

    def __post_init__(self):
        if self.fallback not in (*FORMULATIONS, ""):
            raise InvalidInputError(f"OptimizeConfig.fallback must be one of {FORMULATIONS} or '', got {self.fallback!r}")
        if self.formulation not in FORMULATIONS:
            raise InvalidInputError(f"OptimizeConfig.formulation must be one of {FORMULATIONS}, got {self.formulation!r}")
        vals = {"w_smooth": self.w_smooth, "w_path": self.w_path, "seed_time_factor": self.seed_time_factor, "hold_box": self.hold_box, "w_acc": self.w_acc, "w_len": self.w_len, "w_time": self.w_time, "t_min": self.t_min, "t_max": self.t_max,
                "margin_arms": self.margin_arms, "margin_env": self.margin_env, "gate": self.gate,
                "activation": self.activation, "tol": self.tol,
                "check_resolution": self.check_resolution, "repair_margin": self.repair_margin}
        for k, v in vals.items():
            if not np.isfinite(v) or v < 0:
                raise InvalidInputError(f"OptimizeConfig.{k} must be finite and >= 0, got {v}")
        if not 0 < self.t_min < self.t_max:
            raise InvalidInputError(f"OptimizeConfig needs 0 < t_min < t_max, got {self.t_min}, {self.t_max}")
        if self.default_intervals < 1 or any(int(n) < 1 for n in self.intervals.values()):
            raise InvalidInputError("OptimizeConfig intervals must be >= 1")
        if self.hessian not in ("exact", "limited-memory"):
            raise InvalidInputError(f"OptimizeConfig.hessian must be 'exact' or 'limited-memory', got {self.hessian!r}")
        if self.stale_stops < 0:
            raise InvalidInputError(f"OptimizeConfig.stale_stops must be >= 0, got {self.stale_stops}")
        if self.arm_slots < 1 or self.env_slots < 1 or self.reselect < 0:
            raise InvalidInputError("OptimizeConfig arm_slots, env_slots must be >= 1 and reselect >= 0")
        if int(self.refine_factor) < 1:
            raise InvalidInputError(f"OptimizeConfig.refine_factor must be an integer >= 1, got {self.refine_factor}")
        if self.max_iter < 1 or self.repair_attempts < 0 or self.clearance_samples < 0:
            raise InvalidInputError("OptimizeConfig max_iter must be >= 1, clearance_samples and repair_attempts >= 0")

    def key(self) -> tuple:
        """The settings that change the built program."""
        return (tuple(sorted(self.intervals.items())), self.default_intervals, self.formulation, self.w_smooth, self.w_path, self.w_acc, self.w_len,
                self.w_time, self.free_time, self.t_min,
                self.t_max, self.gate, self.arm_slots, self.env_slots, self.collisions, self.collision_curvature, self.solver, self.max_iter,
                self.tol, self.hessian, self.warm_resolve, self.first_valid)


@dataclass(frozen=True)
class Violation:
    """A named constraint out of tolerance: the largest violation of its rows [m, rad], the knot, and the
    skeleton phase it belongs to ('' for the program's own rows: limits, collisions)."""

    name: str
    value: float
    knot: int
    phase: str = ""


@dataclass(frozen=True)
class OptimizeResult:
    """Result of one solve.

    Attributes:
        success: every named constraint within tolerance and collision-free on the exact meshes, with IPOPT
            converged or stopped at its iteration limit (then ``solver_status`` says
            ``Maximum_Iterations_Exceeded``: feasible, perhaps not optimal).
        status: :class:`OptimizeStatus`.
        path: the knots (N+1, 7 * len(arms)) of the active arms [rad].
        times: knot times [s] from the optimised phase durations.
        phase_knots: (phase name, first knot, last knot) of each moving phase.
        rest_knots: knots where the motion is at rest (start, end, before gripper phases).
        cost: objective value; solver_status: the solver's return status; iterations: solver iterations.
        violations: named constraints out of tolerance (empty on success).
        colliding_pairs: geometry pairs found in collision by the exact check.
        min_clearance: smallest distance [m]: of the sphere model at the knots (``clearance_samples`` 0, the
            default), or on the exact meshes along the knots joined linearly; clearance_pair: its geometries.
        max_position_error: largest error of any TCP_POSITION constraint [m].
        margins: the (arm, env) margins of the final solve [m] (larger after a repair).
        timings_ms: ``build``, ``seed``, ``solve`` (wall), ``solve_cpu`` (process time), ``select`` (choosing the
            collision slots between solves), ``check`` [ms] (``build`` is 0 when the program was cached),
            ``solves`` (slot re-selections + 1), ``iterations`` (over all solves), ``repairs``, and
            ``fallback`` = 1 when the result is the fallback formulation's (the times then add up).
        message: human-readable summary.
        first_valid: the first IPOPT iterate that passed the whole verification (``OptimizeConfig.first_valid``;
            None if none did or the watch is off); ``timings_ms["first_valid"]`` [ms] (wall, from the start of
            the solve, the slot selection and its checks included), ``first_valid_cpu`` [ms] (the same in
            process time, which a loaded machine inflates less) and ``first_valid_iteration`` (IPOPT iterations over the solves) say when.
    """

    success: bool
    status: OptimizeStatus
    arms: tuple[int, ...]
    path: JointPath | None
    times: np.ndarray
    phase_knots: tuple[tuple[str, int, int], ...]
    rest_knots: tuple[int, ...]
    cost: float
    solver_status: str
    iterations: int
    violations: tuple[Violation, ...]
    colliding_pairs: tuple[tuple[str, str], ...]
    min_clearance: float
    clearance_pair: tuple[str, str]
    max_position_error: float
    margins: tuple[float, float]
    timings_ms: dict = field(default_factory=dict, compare=False)
    message: str = ""
    first_valid: JointPath | None = field(default=None, compare=False)

    @property
    def refine_ms(self) -> float:
        """Solve time plus verification [ms] (excludes the one-off build)."""
        return float(self.timings_ms.get("solve", 0.0) + self.timings_ms.get("check", 0.0))

    def phase_path(self, phase: str) -> JointPath:
        """The knots of one moving phase."""
        for name, a, b in self.phase_knots:
            if name == phase:
                return JointPath(self.arms, self.path.q[a: b + 1])
        raise InvalidInputError(f"phase {phase!r} is not a moving phase of the result: {[p[0] for p in self.phase_knots]}")


@dataclass
class Program:
    """A built, inspectable program: the CasADi NLP and the names and layout of its rows.

    Attributes:
        nlp: ``{"x", "p", "f", "g"}`` SX expressions.
        solver: the ``nlpsol`` Function.
        row_names: name of every row of ``g`` (``round0/a1/grasp_position``, ``velocity/k3``, ``collision/a0-a1/k5``...).
        row_knots: knot of every row (-1 when not tied to one knot).
        row_constraint: index of the skeleton constraint of every row (-1 for limits and collisions); a
            structurally equal skeleton of another round maps its own names through it.
        lbg, ubg: bounds of ``g``.
        lbx, ubx: bounds of ``x`` (joint limits, durations).
        n_knots, dof, arms, phase_knots, rest_knots: the layout of ``x = [q_0 ... q_N, T_1 ... T_m]``.
        param_slices: name -> (slice of ``p``, shape) for every parameter (constraint targets,
            ``obstacles/a{k}`` sphere centres of inactive arms, ``margins``).
        cost_terms: name -> SX expression of each cost term.
    """

    nlp: dict
    solver: cs.Function
    row_names: list[str]
    row_knots: np.ndarray
    row_constraint: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    lbx: np.ndarray
    ubx: np.ndarray
    n_knots: int
    dof: int
    arms: tuple[int, ...]
    inactive: tuple[int, ...]
    phase_knots: tuple[tuple[str, int, int], ...]
    rest_knots: tuple[int, ...]
    param_slices: dict
    cost_terms: dict
    margin_rows: dict
    pinned_knots: tuple[int, ...] = ()
    vmax: np.ndarray = None
    g_fn: cs.Function = None
    jac_fn: cs.Function = None
    solver_warm: cs.Function | None = None
    watch: _IterateWatch | None = None

    @property
    def n_x(self) -> int:
        return int(self.nlp["x"].shape[0])

    @property
    def n_g(self) -> int:
        return int(self.nlp["g"].shape[0])

    def rows(self, name: str) -> np.ndarray:
        """Row indices of a named constraint."""
        return np.array([i for i, n in enumerate(self.row_names) if n == name], int)

    def describe(self) -> dict:
        """Sizes and the count of rows per constraint family."""
        fam: dict[str, int] = {}
        for n in self.row_names:
            key = n.split("/k")[0] if n.startswith(("velocity", "acceleration", "collision")) else n
            fam[key] = fam.get(key, 0) + 1
        return {"variables": self.n_x, "constraints": self.n_g, "parameters": int(self.nlp["p"].shape[0]),
                "knots": self.n_knots, "arms": list(self.arms), "rows": fam, "costs": list(self.cost_terms)}

    @property
    def free_time(self) -> bool:
        return "durations" not in self.param_slices

    def pack_x(self, q: np.ndarray, T: np.ndarray) -> np.ndarray:
        Q = np.asarray(q, float).reshape(self.n_knots, self.dof)
        if self.free_time:
            return np.concatenate([Q.reshape(-1), np.asarray(T, float)])
        tau = np.max(np.abs(np.diff(Q, axis=0)) / self.vmax, axis=1)
        return np.concatenate([Q.reshape(-1), tau])

    def unpack_x(self, x, T=None) -> tuple[np.ndarray, np.ndarray]:
        """Knots (K, dof) and phase durations [s] (from ``x`` when free, else ``T``)."""
        x = np.asarray(x, float).reshape(-1)
        nq = self.n_knots * self.dof
        return x[:nq].reshape(self.n_knots, self.dof), (x[nq:] if self.free_time else np.asarray(T, float))


def _tcp_rows(c: ConstraintSpec, R, p, P):
    """Residual rows of one TCP constraint (equality: = 0; inequality: <= 0)."""
    k = c.kind
    if k == ConstraintKind.TCP_POSITION:
        return p - P
    if k == ConstraintKind.TCP_HEIGHT:
        return p[2] - P[0]
    if k in (ConstraintKind.TCP_AXIS, ConstraintKind.TCP_YAW):
        Rt = cs.reshape(P, 3, 3)  # column-major: columns of the target rotation
        if k == ConstraintKind.TCP_AXIS:
            return cs.vertcat(cs.dot(R[:, 2], Rt[:, 0]), cs.dot(R[:, 2], Rt[:, 1]))
        return cs.dot(R[:, 1], Rt[:, 0])
    if k == ConstraintKind.TCP_XY_BOX:
        dx, dy = p[0] - P[0], p[1] - P[1]
        return cs.vertcat(dx - P[2], -dx - P[2], dy - P[3], -dy - P[3])
    if k == ConstraintKind.TCP_LINE:
        v = p - P[0:3]
        d = P[3:6]
        w = v - cs.dot(v, d) * d
        return cs.sumsqr(w) - c.tolerance**2
    raise InvalidInputError(f"constraint {c.name}: kind {k} is not a TCP constraint")


def _target_vector(c: ConstraintSpec) -> np.ndarray:
    t = np.asarray(c.target, float)
    return t.reshape(-1, order="F") if t.ndim == 2 else t.reshape(-1)


class _IterateWatch(cs.Callback):
    """IPOPT's intermediate callback: hands every iterate ``x`` to ``handler`` (set per solve), which returns
    whether to stop the solve there (IPOPT then ends with ``User_Requested_Stop``)."""

    def __init__(self, n_x: int, n_g: int):
        cs.Callback.__init__(self)
        self.n_x, self.n_g = n_x, n_g
        self.handler = None
        self.construct("iterate_watch", {})

    def get_n_in(self):
        return cs.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return cs.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        n = cs.nlpsol_out(i)
        if n == "f":
            return cs.Sparsity.scalar()
        if n in ("x", "lam_x"):
            return cs.Sparsity.dense(self.n_x)
        if n in ("g", "lam_g"):
            return cs.Sparsity.dense(self.n_g)
        return cs.Sparsity(0, 0)

    def eval(self, arg):
        stop = self.handler is not None and bool(self.handler(np.array(arg[0], float).reshape(-1)))
        return [1 if stop else 0]


class TrajectoryOptimizer:
    """Builds and solves the trajectory program of skeletons on one workcell.

    Args:
        workcell: the cell.
        config: settings (see :class:`OptimizeConfig`).
    """

    def __init__(self, workcell: Workcell, config: OptimizeConfig | None = None, _share: TrajectoryOptimizer | None = None):
        self.workcell = workcell
        self.config = config or OptimizeConfig()
        self.kin = _share.kin if _share else SymbolicKinematics(workcell)
        self.spheres: SphereModel = _share.spheres if _share else fit_sphere_model(workcell)
        self.checker = _share.checker if _share else CollisionChecker(workcell)
        self._programs: dict[tuple, Program] = {}
        self._gating: dict[tuple, list] = {}
        self._fallback: TrajectoryOptimizer | None = None
        self._refined: TrajectoryOptimizer | None = None
        self.builds = 0

    # ------------------------------------------------------------------------------------------ build
    def _layout(self, skeleton: Skeleton):
        cfg = self.config
        moving = [p for p in skeleton.phases if p.moves]
        if not moving:
            raise InvalidInputError(f"skeleton has no moving phase: {skeleton.phase_names}")
        phase_knots, rest = [], {0}
        k = 0
        end_of: dict[str, int] = {}
        start_of: dict[str, int] = {}
        last_moving_end = 0
        for p in skeleton.phases:
            if p.moves:
                n = int(cfg.intervals.get(p.name, cfg.default_intervals))
                phase_knots.append((p.name, k, k + n))
                start_of[p.name], end_of[p.name] = k, k + n
                k += n
                last_moving_end = k
            else:
                start_of[p.name] = end_of[p.name] = last_moving_end
                rest.add(last_moving_end)
        rest.add(k)
        return tuple(phase_knots), tuple(sorted(rest)), k + 1, start_of, end_of

    def build(self, skeleton: Skeleton, q_rest=None) -> Program:
        """The program of a skeleton's structure (cached: equal structures share one program).

        Args:
            skeleton: what to optimise (its numbers only matter at solve time).
            q_rest: unused for the structure (inactive arms are parameters); accepted for symmetry.
        """
        key = (skeleton.structure, self.config.key())
        if key in self._programs:
            return self._programs[key]
        t0 = time.perf_counter()
        prog = self._build(skeleton)
        self._programs[key] = prog
        self.builds += 1
        log.info("built program %s in %.0f ms", prog.describe(), 1e3 * (time.perf_counter() - t0))
        return prog

    def _build(self, skeleton: Skeleton) -> Program:
        cfg, w = self.config, self.workcell
        arms = skeleton.arms
        inactive = tuple(k for k in range(w.n_arms) if k not in arms)
        phase_knots, rest, K, start_of, end_of = self._layout(skeleton)
        m = len(phase_knots)
        dof = 7 * len(arms)
        Q = cs.SX.sym("q", K, dof)
        p_parts, param_slices, off = [], {}, 0

        def param(name: str, n: int, shape):
            nonlocal off
            s = cs.SX.sym(name.replace("/", "_"), n)
            p_parts.append(s)
            param_slices[name] = (slice(off, off + n), shape)
            off += n
            return s

        time_opt = cfg.formulation == "time_optimal"
        if cfg.free_time or time_opt:
            T = cs.SX.sym("T", m)
            x = cs.vertcat(cs.reshape(Q.T, -1, 1), T)
        else:
            T = param("durations", m, (m,))
            tau = cs.SX.sym("tau", K - 1)  # per interval, the bottleneck joint's time at full speed [s]
            x = cs.vertcat(cs.reshape(Q.T, -1, 1), tau)
        idx = w.arm_indices(arms)
        lo, hi = w.lower[idx], w.upper[idx]
        vmax, amax = w.velocity_limit[idx], w.acceleration_limit[idx]


        # interval lengths
        h = []
        for i, (_, a, b) in enumerate(phase_knots):
            h += [T[i] / (b - a)] * (b - a)
        rows, names, knots, lb, ub, cidx = [], [], [], [], [], []

        def add(expr, name, knot, lo_, hi_, ci=-1):
            n = expr.shape[0]
            rows.append(expr)
            names.extend([name] * n)
            cidx.extend([ci] * n)
            knots.extend([knot] * n)
            lb.extend(np.broadcast_to(lo_, (n,)).tolist())
            ub.extend(np.broadcast_to(hi_, (n,)).tolist())

        # velocity rows: |dq| - vmax h <= 0 (two-sided)
        for k in range(K - 1):
            dq = (Q[k + 1, :] - Q[k, :]).T
            add(cs.vertcat(dq - vmax * h[k], -dq - vmax * h[k]), f"velocity/k{k}", k, -np.inf, 0.0)
        # accelerations
        acc_cost = 0
        restset = set(rest)
        if time_opt:
            # polynomial rows in [rad]: |Δ²q| <= a_max h² (uniform h), |2 Δq| <= a_max h² at a rest knot, and
            # |2 (h⁻ Δq⁺ - h⁺ Δq⁻) / (h⁻ + h⁺)| <= a_max h⁻ h⁺ where the interval changes (a phase boundary)
            smooth = 0
            boundary = {b for _, _, b in phase_knots[:-1]}  # knots where the interval length changes
            for k in range(K):
                terms = []
                if k in restset:
                    if k > 0:
                        terms.append((2 * (Q[k - 1, :] - Q[k, :]).T, amax * h[k - 1] ** 2))
                    if k < K - 1:
                        terms.append((2 * (Q[k + 1, :] - Q[k, :]).T, amax * h[k] ** 2))
                else:
                    hm, hp = h[k - 1], h[k]
                    dp, dm = (Q[k + 1, :] - Q[k, :]).T, (Q[k, :] - Q[k - 1, :]).T
                    if k in boundary:
                        terms.append((2 * (hm * dp - hp * dm) / (hm + hp), amax * hm * hp))
                    else:
                        terms.append((dp - dm, amax * hp**2))
                for d2, bound in terms:
                    add(cs.vertcat(d2 - bound, -d2 - bound), f"acceleration/k{k}", k, -np.inf, 0.0)
                    smooth += cs.sumsqr(d2 / amax) / len(terms)
            path = sum(cs.sumsqr((Q[k + 1, :] - Q[k, :]).T / vmax) for k in range(K - 1))
            cost_terms = {"duration": cfg.w_time * cs.sum1(T), "smoothness": cfg.w_smooth * smooth,
                          "path": cfg.w_path * path}
        if not time_opt:  # the smooth formulation's acceleration rows and costs
            for k in range(K):
                terms = []
                if k in restset:
                    if k > 0:
                        terms.append(2 * (Q[k - 1, :] - Q[k, :]).T / h[k - 1] ** 2)
                    if k < K - 1:
                        terms.append(2 * (Q[k + 1, :] - Q[k, :]).T / h[k] ** 2)
                else:
                    hm, hp = h[k - 1], h[k]
                    terms.append(2 / (hm + hp) * ((Q[k + 1, :] - Q[k, :]).T / hp - (Q[k, :] - Q[k - 1, :]).T / hm))
                for a_k in terms:
                    add(cs.vertcat(a_k / amax), f"acceleration/k{k}", k, -1.0, 1.0)
                    dt = 0.5 * ((h[k - 1] if k > 0 else 0) + (h[k] if k < K - 1 else 0))
                    acc_cost += dt * cs.sumsqr(a_k) / len(terms)
            if cfg.free_time:
                cost_terms = {"acceleration": cfg.w_acc * acc_cost}
                cost_terms["duration"] = cfg.w_time * cs.sum1(T)
            else:
                cost_terms = {"acceleration": cfg.w_acc * acc_cost}
                cost_terms["length"] = cfg.w_len * sum(cs.sumsqr(Q[k + 1, :] - Q[k, :]) / h[k] for k in range(K - 1))
                for k in range(K - 1):
                    dqv = (Q[k + 1, :] - Q[k, :]).T / vmax
                    add(cs.vertcat(dqv - tau[k], -dqv - tau[k]), f"speed/k{k}", k, -np.inf, 0.0)
                cost_terms["duration"] = cfg.w_time * cs.sum1(tau)

        # skeleton constraints
        arm_pos = {k: i for i, k in enumerate(arms)}
        tcp_cache: dict[tuple[int, int], tuple] = {}
        place_cache: dict[tuple[int, int], dict] = {}

        def q_arm(knot: int, arm: int):
            i = arm_pos[arm]
            return Q[knot, 7 * i: 7 * i + 7].T

        def placements(knot: int, arm: int):
            if (knot, arm) not in place_cache:
                place_cache[(knot, arm)] = self.kin.arm_placements(q_arm(knot, arm), arm)
            return place_cache[(knot, arm)]

        def tcp(knot: int, arm: int):
            if (knot, arm) not in tcp_cache:
                f = w.model.frames[w.arm(arm).tcp_frame_id]
                tcp_cache[(knot, arm)] = self.kin.compose(placements(knot, arm)[f.parentJoint], f.placement.rotation,
                                                          f.placement.translation)
            return tcp_cache[(knot, arm)]

        for ci, c in enumerate(skeleton.constraints):
            P = param(f"constraint/{ci}", int(c.target.size), c.target.shape)
            if c.where == "start":
                ks = [start_of[c.phase]]
            elif c.where == "end":
                ks = [end_of[c.phase]]
            else:
                ks = list(range(start_of[c.phase], end_of[c.phase] + 1))
            if isinstance(c, CostSpec):  # a user's cost term: no rows, a named term of the cost
                cost_terms[c.name] = c.weight * sum(
                    cs.sumsqr(user_rows(c, Knot(kk, c.arm, arms, q_arm, tcp, "", start_of[c.phase], end_of[c.phase]), P))
                    for kk in ks)
                continue
            for kk in ks:
                if c.kind == ConstraintKind.JOINT_STATE:
                    e = q_arm(kk, c.arm) - P
                elif c.kind == ConstraintKind.USER:  # the user's CasADi expression (motion/user_terms.py)
                    e = user_rows(c, Knot(kk, c.arm, arms, q_arm, tcp, "", start_of[c.phase], end_of[c.phase]), P)
                else:
                    R, pp = tcp(kk, c.arm)
                    e = _tcp_rows(c, R, pp, P)
                if c.is_equality:
                    add(e, c.name, kk, 0.0, 0.0, ci)
                else:
                    add(e, c.name, kk, -np.inf, 0.0, ci)

        # collisions: per knot, a fixed number of slots whose sphere pair is chosen at solve time (parameters)
        sm = self.spheres
        obstacles = {k: param(f"obstacles/{w.arm(k).name}", 3 * len(sm.arm_spheres(k)), (len(sm.arm_spheres(k)), 3))
                     for k in inactive}
        slots: dict = {"arms": [], "env": []}
        if cfg.collisions:
            def centers(knot: int, arm: int):
                pl = placements(knot, arm)
                cols = []
                for i in sm.arm_spheres(arm):
                    s = sm.spheres[i]
                    R, pj = pl[s.joint_id] if s.joint_id else (cs.DM.eye(3), cs.DM.zeros(3, 1))
                    cols.append(pj + cs.mtimes(R, cs.DM(s.center.reshape(3, 1))))
                return cs.horzcat(*cols)  # 3 x n_spheres(arm)

            arm_pairs = [(a, b) for ia, a in enumerate(arms) for b in list(arms[ia + 1:]) + list(inactive)]
            for kk in range(1, K):
                cen = {a: centers(kk, a) for a in arms}
                for o in inactive:
                    cen[o] = cs.reshape(obstacles[o], 3, -1)
                for a, b in arm_pairs:
                    na, nb = len(sm.arm_spheres(a)), len(sm.arm_spheres(b))
                    for si in range(cfg.arm_slots):
                        nm = f"slot/{w.arm(a).name}-{w.arm(b).name}/k{kk}/s{si}"
                        P = param(nm, arm_slot_size(na, nb), (arm_slot_size(na, nb),))
                        slots["arms"].append((nm, kk, a, b, len(names)))
                        add(arm_slot_distance(cen[a], cen[b], P, na, nb), f"collision/{w.arm(a).name}-{w.arm(b).name}/k{kk}",
                            kk, 0.0, np.inf)
                for a in arms:
                    na = len(sm.arm_spheres(a))
                    for si in range(cfg.env_slots):
                        nm = f"slot/{w.arm(a).name}-env/k{kk}/s{si}"
                        P = param(nm, env_slot_size(na), (env_slot_size(na),))
                        slots["env"].append((nm, kk, a, None, len(names)))
                        add(env_slot_distance(cen[a], P, na), f"collision/{w.arm(a).name}-env/k{kk}", kk, 0.0, np.inf)
        margin_rows = slots

        g = cs.vertcat(*rows)
        p = cs.vertcat(*p_parts)
        f = sum(cost_terms.values())
        nlp = {"x": x, "p": p, "f": f, "g": g}
        opts: dict = {"expand": True, "print_time": False, "error_on_fail": False}
        if cfg.solver == "ipopt" and cfg.hessian == "exact" and not cfg.collision_curvature:
            # Lagrangian Hessian without the collision rows' curvature (they enter linearised, as in SQP with a
            # Gauss-Newton model): much cheaper, since those rows carry every sphere's forward kinematics
            lam_f = cs.SX.sym("lam_f")
            lam_g = cs.SX.sym("lam_g", g.shape[0])
            keep = np.array([not n.startswith("collision") for n in names], float)
            lag = lam_f * f + cs.dot(lam_g * cs.DM(keep), g)
            H = cs.triu(cs.hessian(lag, x)[0])
            opts["hess_lag"] = cs.Function("nlp_hess_l", [x, p, lam_f, lam_g], [H],
                                           ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        if cfg.solver == "ipopt":
            opts["ipopt"] = {"print_level": 0, "sb": "yes", "max_iter": cfg.max_iter, "tol": cfg.tol,
                             "acceptable_tol": 1e-4, "acceptable_iter": 5, "hessian_approximation": cfg.hessian,
                             "mu_strategy": "adaptive", "warm_start_init_point": "no"}
        elif cfg.solver == "sqpmethod":
            opts.update({"qpsol": "qrqp", "qpsol_options": {"print_iter": False, "error_on_fail": False},
                         "print_header": False, "print_iteration": False, "max_iter": cfg.max_iter})
        watch = None
        if cfg.solver == "ipopt" and cfg.first_valid:
            watch = _IterateWatch(int(x.shape[0]), int(g.shape[0]))
            opts.update(iteration_callback=watch, iteration_callback_step=1)
        solver = cs.nlpsol("trajopt", cfg.solver, nlp, opts)
        solver_warm = None
        if cfg.solver == "ipopt" and cfg.warm_resolve:
            # re-solves after a slot re-selection or a repair start from the previous primal-dual point
            wopts = dict(opts)
            wopts["ipopt"] = dict(opts["ipopt"], warm_start_init_point="yes", warm_start_bound_push=1e-6,
                                  warm_start_mult_bound_push=1e-6, warm_start_slack_bound_push=1e-6, mu_init=1e-5)
            solver_warm = cs.nlpsol("trajopt_warm", cfg.solver, nlp, wopts)
        if cfg.free_time or time_opt:
            lbx = np.concatenate([np.tile(lo, K), np.full(m, cfg.t_min)])
            ubx = np.concatenate([np.tile(hi, K), np.full(m, cfg.t_max)])
        else:
            lbx = np.concatenate([np.tile(lo, K), np.zeros(K - 1)])
            ubx = np.concatenate([np.tile(hi, K), np.full(K - 1, np.inf)])
        g_fn = cs.Function("g", [x, p], [g])
        jac_fn = cs.Function("jac_g", [x, p], [cs.jacobian(g, x)])
        return Program(nlp, solver, names, np.array(knots), np.array(cidx), np.array(lb), np.array(ub), lbx, ubx, K, dof, arms,
                       inactive, phase_knots, rest, param_slices, cost_terms, margin_rows,
                       self._pinned(skeleton, knots, cidx), vmax,
                       g_fn, jac_fn, solver_warm, watch)

    @staticmethod
    def _pinned(skeleton: Skeleton, knots, cidx) -> tuple[int, ...]:
        """Knots where the skeleton fixes the TCP position or the joints, or holds the TCP on a line."""
        out = set()
        for k, c in zip(knots, cidx, strict=True):
            if c >= 0 and k > 0:
                spec = skeleton.constraints[c]
                if spec.kind in (ConstraintKind.TCP_POSITION, ConstraintKind.JOINT_STATE, ConstraintKind.TCP_LINE):
                    out.add(int(k))
        return tuple(sorted(out))

    # ------------------------------------------------------------------------------------- parameters
    def parameters(self, program: Program, skeleton: Skeleton, q_rest=None, margins=None, knots=None,
                   durations=None, seed_distances=None) -> np.ndarray:
        """The parameter vector of a skeleton's numbers on a built program.

        Args:
            program: the built program.
            skeleton: gives the constraint targets.
            q_rest: full configuration of the inactive arms [rad] (home by default).
            margins: (arms, env) clearances [m] (the config's by default).
            knots: current knots (K, dof) [rad] from which the collision slots are selected.
            durations: phase durations [s] (fixed-time programs; from the knots when not given).
            seed_distances: :meth:`sphere_distances` of the seed (for the relaxed margins at pinned knots;
                from ``knots`` when not given).
        """
        w, cfg = self.workcell, self.config
        q_full = w.q_home.copy() if q_rest is None else w.check_q(q_rest, "q_rest")
        p = np.zeros(program.nlp["p"].shape[0])
        margins = (cfg.margin_arms, cfg.margin_env) if margins is None else margins
        if not program.free_time:
            if durations is None:
                if knots is None:
                    raise InvalidInputError("a fixed-time program needs durations or knots to derive them from")
                durations = self._seed_durations(program, np.asarray(knots, float))
            p[program.param_slices["durations"][0]] = durations
        for ci, c in enumerate(skeleton.constraints):
            key = f"constraint/{ci}"
            if key not in program.param_slices:
                raise InvalidInputError(f"constraint {c.name!r} is not in the program (build it for this skeleton)")
            p[program.param_slices[key][0]] = _target_vector(c)
        if cfg.collisions and knots is not None and seed_distances is None:
            seed_distances = self.sphere_distances(program, knots, q_full)
        if program.inactive:
            C = self.spheres.centers(w, q_full)
            for k in program.inactive:
                p[program.param_slices[f"obstacles/{w.arm(k).name}"][0]] = C[self.spheres.arm_spheres(k)].reshape(-1)
        if cfg.collisions and knots is not None:
            self._fill_slots(program, p, knots, q_full, self._margin_tables(program, margins, seed_distances))
        return p

    def _margin_tables(self, program: Program, margins, seed_distances) -> tuple[dict, dict]:
        """Per pair and knot, the clearance [m] a collision row demands.

        ``margins`` everywhere, except at the knots where the skeleton fixes the TCP position or the joints,
        or holds the TCP on a line (pre-grasp, descend, grasp): there a pair that the seed already brings closer than its margin (the spheres are larger than
        the meshes, and the task puts the hands close together) must only stay at the seed's distance minus
        ``relax_tolerance``, and never overlap by more than ``max_overlap`` [m].
        """
        cfg = self.config
        if seed_distances is None:
            return None
        aa, env = seed_distances
        pinned = np.zeros(program.n_knots, bool)
        pinned[list(program.pinned_knots)] = True
        def table(D, margin):
            M = np.full(D.shape, margin)
            relaxed = np.maximum(np.minimum(margin, D - cfg.relax_tolerance), -cfg.max_overlap)
            M[pinned] = relaxed[pinned]
            return M

        return ({key: table(D, margins[0]) for key, D in aa.items()},
                {a: table(D, margins[1]) for a, D in env.items()})

    def sphere_distances(self, program: Program, knots, q_rest=None) -> tuple[dict, dict]:
        """Distances [m] of every gated sphere pair at every knot (numeric, through Pinocchio).

        Returns:
            ``(arm_arm, env)``: ``arm_arm[(a, b)]`` is (K, n_pairs) with the pair list
            ``spheres.arm_arm_pairs(a, b, gate)``; ``env[a]`` is (K, n_items) for ``spheres.env_items(a, gate)``.
        """
        w, sm = self.workcell, self.spheres
        q_full = w.q_home if q_rest is None else q_rest
        key = (id(program), np.asarray(knots, float).tobytes(), np.asarray(q_full, float).tobytes())
        memo = self.__dict__.setdefault("_distance_memo", [])
        for k, v in memo:  # the slot selection asks for the same knots twice per solve
            if k == key:
                return v
        C = np.array([sm.centers(w, w.compose(q, program.arms, q_full)) for q in knots])  # K x n x 3
        arm_arm, env = {}, {}
        arms, inactive = program.arms, program.inactive
        for ia, a in enumerate(arms):
            for b in list(arms[ia + 1:]) + list(inactive):
                arm_arm[(a, b)] = pair_distances(sm, C, self._pairs(a, b))
            env[a] = env_distances(sm, C, self._env(a))
        memo.append((key, (arm_arm, env)))
        del memo[:-2]
        return arm_arm, env

    def _pairs(self, a: int, b: int) -> list[tuple[int, int]]:
        key = ("pairs", a, b)
        if key not in self._gating:
            self._gating[key] = self.spheres.arm_arm_pairs(a, b, self.config.gate)
        return self._gating[key]

    def _env(self, a: int) -> list[tuple[int, str]]:
        key = ("env", a)
        if key not in self._gating:
            self._gating[key] = self.spheres.env_items(a, self.config.gate)
        return self._gating[key]

    def _fill_slots(self, program: Program, p: np.ndarray, knots, q_full, tables) -> None:
        w, sm, cfg = self.workcell, self.spheres, self.config
        arm_arm, env = self.sphere_distances(program, knots, q_full)
        m_aa, m_env = tables

        local = {k: {i: j for j, i in enumerate(sm.arm_spheres(k))} for k in range(w.n_arms)}
        rad = np.array([s.radius for s in sm.spheres])
        M_aa = {key: knot_neighbour_min(D) for key, D in arm_arm.items()}
        M_env = {a: knot_neighbour_min(D) for a, D in env.items()}
        by_knot: dict[tuple, list] = {}
        for nm, kk, a, b, _ in program.margin_rows["arms"]:
            by_knot.setdefault((kk, a, b), []).append(nm)
        for (kk, a, b), names in by_knot.items():
            pr = self._pairs(a, b)
            na, nb = len(local[a]), len(local[b])
            chosen = closest_slots(M_aa[(a, b)][kk], len(names), cfg.activation) if pr else []
            for si, nm in enumerate(names):
                if si < len(chosen):
                    i, j = pr[chosen[si]]
                    v = arm_slot_values(na, nb, (local[a][i], local[b][j]), rad[i] + rad[j], m_aa[(a, b)][kk, chosen[si]])
                else:
                    v = arm_slot_values(na, nb)
                p[program.param_slices[nm][0]] = v
        by_knot = {}
        for nm, kk, a, _, _ in program.margin_rows["env"]:
            by_knot.setdefault((kk, a), []).append(nm)
        for (kk, a), names in by_knot.items():
            items = self._env(a)
            na = len(local[a])
            chosen = closest_slots(M_env[a][kk], len(names), cfg.activation) if items else []
            for si, nm in enumerate(names):
                if si < len(chosen):
                    i, e = items[chosen[si]]
                    v = env_slot_values(sm, na, local[a][i], i, e, m_env[a][kk, chosen[si]])
                else:
                    v = env_slot_values(sm, na)
                p[program.param_slices[nm][0]] = v

    def unselected_too_close(self, program: Program, knots, q_rest, margins, seed_distances=None) -> float:
        """Smallest (distance - demanded margin) [m] over all gated pairs at the knots (negative: too close)."""
        return self.margin_gap(program, knots, q_rest, margins, seed_distances)[0]

    def margin_gap(self, program: Program, knots, q_rest, margins, seed_distances=None,
                   midpoints: bool = False) -> tuple[float, str, int]:
        """Smallest (distance - demanded margin) [m] over all gated sphere pairs at the knots after the first,
        the name of the collision rows of that pair (``collision/a0-a1/k5``, ``collision/a0-env/k3``) and its knot.

        With ``midpoints``, also at the midpoints of the knots joined linearly (``collision/a0-env/k5-k6``:
        no row holds them), each demanding the smaller margin of its two knots (the start's, fixed, as at a
        pinned knot: its own distance less ``relax_tolerance``)."""
        w = self.workcell
        arm_arm, env = self.sphere_distances(program, knots, q_rest)
        tables = self._margin_tables(program, margins, seed_distances)
        worst, name, knot = np.inf, "", -1
        groups = [(f"{w.arm(a).name}-{w.arm(b).name}", D, tables[0][(a, b)] if tables else margins[0], (a, b))
                  for (a, b), D in arm_arm.items()]
        groups += [(f"{w.arm(a).name}-env", D, tables[1][a] if tables else margins[1], a) for a, D in env.items()]
        for label, D, M, _ in groups:
            if D.size:
                G = (D - M)[1:]
                if G.min() < worst:
                    worst, knot = float(G.min()), int(np.unravel_index(np.argmin(G), G.shape)[0]) + 1
                    name = f"collision/{label}/k{knot}"
        if midpoints and len(knots) > 1:
            Kq = np.asarray(knots, float)
            mid_aa, mid_env = self.sphere_distances(program, 0.5 * (Kq[:-1] + Kq[1:]), q_rest)
            for label, D, M, key in groups:
                if not D.size:
                    continue
                Dm = mid_aa[key] if isinstance(key, tuple) else mid_env[key]
                M = np.broadcast_to(M, D.shape).copy()
                M[0] = np.minimum(M[0], D[0] - self.config.relax_tolerance)
                G = Dm - np.minimum(M[:-1], M[1:])
                if G.min() < worst:
                    worst, knot = float(G.min()), int(np.unravel_index(np.argmin(G), G.shape)[0])
                    name = f"collision/{label}/k{knot}-k{knot + 1}"
        return worst, name, knot

    # ------------------------------------------------------------------------------------------ seeds
    def waypoint_seed(self, skeleton: Skeleton, q_rest=None) -> np.ndarray | None:
        """Joint waypoints (n_moving_phases + 1, dof) at the phase ends, from the skeleton's targets by IK.

        A phase end with a JOINT_STATE target takes it; one with TCP targets is solved by IK from the previous
        waypoint (position from TCP_POSITION, or the centre of TCP_XY_BOX at TCP_HEIGHT; orientation from
        TCP_YAW/TCP_AXIS, or the previous orientation). Returns None if an IK fails.
        """
        w = self.workcell
        ikc = IKConfig(restarts=self.config.ik_restarts)
        program_layout = self._layout(skeleton)
        phase_knots, _, _, _, end_of = program_layout
        wps = []
        cur = {}
        for a in skeleton.arms:
            st = [c for c in skeleton.constraints if c.arm == a and c.kind == ConstraintKind.JOINT_STATE and c.where == "start"]
            cur[a] = np.asarray(st[0].target if st else (w.arm(a).home if q_rest is None else np.asarray(q_rest)[w.arm_slice(a)]), float)
        wps.append(np.concatenate([cur[a] for a in skeleton.arms]))
        for name, _, b in phase_knots:
            for a in skeleton.arms:
                cs_end = [c for c in skeleton.constraints if c.arm == a and c.where == "end" and end_of[c.phase] == b]
                kinds = {c.kind: c for c in cs_end}
                if ConstraintKind.JOINT_STATE in kinds:
                    cur[a] = np.asarray(kinds[ConstraintKind.JOINT_STATE].target, float)
                    continue
                T_prev = w.tcp_pose(w.compose(cur[a], [a]), a)
                if ConstraintKind.TCP_POSITION in kinds:
                    pos = kinds[ConstraintKind.TCP_POSITION].target
                elif ConstraintKind.TCP_XY_BOX in kinds:
                    bx = kinds[ConstraintKind.TCP_XY_BOX].target
                    z = kinds[ConstraintKind.TCP_HEIGHT].target[0] if ConstraintKind.TCP_HEIGHT in kinds else T_prev.translation[2]
                    pos = np.array([bx[0], bx[1], z])
                else:
                    continue  # free phase end: keep the arm where it is
                if ConstraintKind.TCP_YAW in kinds:
                    R = np.asarray(kinds[ConstraintKind.TCP_YAW].target)
                elif ConstraintKind.TCP_AXIS in kinds:
                    ax = np.asarray(kinds[ConstraintKind.TCP_AXIS].target)[:, 2]
                    y = T_prev.rotation[:, 1]
                    R = grasp_rotation(ax, float(np.arctan2(y[1], y[0])))
                else:
                    R = T_prev.rotation
                Tt = np.eye(4)
                Tt[:3, :3], Tt[:3, 3] = R, pos
                has_yaw = ConstraintKind.TCP_YAW in kinds or ConstraintKind.TCP_AXIS in kinds
                r = (solve_grasp_ik if has_yaw else solve_ik)(w, a, Tt, cur[a], ikc, np.random.default_rng(0))
                if not r.success:
                    log.info("waypoint seed: IK failed for arm %d at the end of %s", a, name)
                    return None
                cur[a] = r.q
            wps.append(np.concatenate([cur[a] for a in skeleton.arms]))
        return np.array(wps)

    def _seed_knots(self, program: Program, skeleton: Skeleton, seed, q_rest) -> np.ndarray | None:
        dof = program.dof
        wps = None
        missing = seed is None or (isinstance(seed, Mapping) and any(seed.get(n) is None for n, _, _ in program.phase_knots))
        if missing:
            wps = self.waypoint_seed(skeleton, q_rest)
            if wps is None:
                return None
        if seed is not None and not isinstance(seed, Mapping):
            q = seed.q if isinstance(seed, JointPath) else np.asarray(seed, float)
            if isinstance(seed, JointPath) and tuple(seed.arms) != tuple(program.arms):
                raise InvalidInputError(f"seed path is for arms {seed.arms}; the skeleton moves arms {program.arms}")
            if q.ndim != 2 or q.shape[1] != dof:
                raise InvalidInputError(f"seed must have shape (K, {dof}) for arms {program.arms}, got {q.shape}")
            if q.shape[0] == program.n_knots and not isinstance(seed, JointPath):
                return q.copy()
            return JointPath(program.arms, q).resample(program.n_knots)
        out = np.zeros((program.n_knots, dof))
        for i, (name, a, b) in enumerate(program.phase_knots):
            sp = seed.get(name) if isinstance(seed, Mapping) else None
            if sp is not None:
                qq = sp.q if isinstance(sp, JointPath) else np.asarray(sp, float)
                if qq.ndim != 2 or qq.shape[1] != dof:
                    raise InvalidInputError(f"seed of phase {name!r} must have shape (K, {dof}), got {qq.shape}")
                out[a: b + 1] = JointPath(program.arms, qq).resample(b - a + 1)
            else:
                s = np.linspace(0, 1, b - a + 1)[:, None]
                out[a: b + 1] = (1 - s) * wps[i] + s * wps[i + 1]
        return out

    def trajectory_seed(self, program: Program, trajectory: JointTrajectory) -> tuple[np.ndarray, np.ndarray]:
        """Knots and phase durations [s] of a timed seed: each moving phase sampled at uniform times.

        The phase boundaries come from ``trajectory.phases`` (name, start time [s]); a phase ends where the
        next listed one starts (the last at the end of the trajectory). A retimed feasible trajectory gives a
        seed that satisfies the velocity and acceleration rows of the time-optimal program up to the
        finite-difference error (the differences are averages of the continuous velocity and acceleration).

        Raises:
            InvalidInputError: other arms than the program's, or a moving phase without a start time
                (a single moving phase needs none).
        """
        if tuple(trajectory.arms) != tuple(program.arms):
            raise InvalidInputError(f"seed trajectory is for arms {trajectory.arms}; the skeleton moves arms {program.arms}")
        starts = dict(trajectory.phases)
        names = [n for n, _, _ in program.phase_knots]
        if len(names) == 1:
            bounds = [(float(trajectory.t[0]), float(trajectory.t[-1]))]
        else:
            missing = [n for n in names if n not in starts]
            if missing:
                raise InvalidInputError(f"seed trajectory has no start time for phases {missing}; its phases: "
                                        f"{[n for n, _ in trajectory.phases]}")
            t_start = [float(starts[n]) for n in names]
            bounds = list(zip(t_start, t_start[1:] + [float(trajectory.t[-1])], strict=True))
        Q = np.zeros((program.n_knots, program.dof))
        T = np.zeros(len(names))
        for i, ((_, a, b), (t0, t1)) in enumerate(zip(program.phase_knots, bounds, strict=True)):
            if not t1 > t0:
                raise InvalidInputError(f"seed trajectory: phase {names[i]!r} has no duration ({t0:.3f}-{t1:.3f} s)")
            Q[a: b + 1] = trajectory.sample(np.linspace(t0, t1, b - a + 1))[0]
            T[i] = t1 - t0
        return Q, np.clip(T, self.config.t_min, self.config.t_max)

    def _seed_durations(self, program: Program, Q: np.ndarray) -> np.ndarray:
        idx = self.workcell.arm_indices(program.arms)
        v, acc = self.workcell.velocity_limit[idx], self.workcell.acceleration_limit[idx]
        T = []
        for _, a, b in program.phase_knots:
            d = np.abs(np.diff(Q[a: b + 1], axis=0))
            n = b - a
            # fast enough for the velocity and the rest-knot acceleration rows of the seed
            t = max(float(np.max(d / v)) * n * 1.5, float(np.sqrt(np.max(2 * d[[0, -1]] / acc))) * n * 1.5, 0.2)
            T.append(min(t, self.config.t_max * 0.9))
        return np.array(T)

    # ------------------------------------------------------------------------------------------ solve
    def solve(self, skeleton: Skeleton, seed: JointPath | np.ndarray | Mapping | None = None, q_rest=None,
              program: Program | None = None) -> OptimizeResult:
        """Optimise the motion of a skeleton.

        Args:
            skeleton: phases and named constraints (its arms are the active arms).
            seed: warm start: a :class:`JointPath` of the active arms over the whole motion (resampled to the
                knots by arc length), an array (K, dof), a mapping phase -> path (other phases: straight lines
                between IK waypoints), or None (straight lines between IK waypoints).
            q_rest: full configuration giving the inactive arms' joints [rad] (home by default).
            program: a program from :meth:`build` (built or taken from the cache otherwise).

        Returns:
            An :class:`OptimizeResult`; failures are results (never exceptions) except for bad input.
        """
        cfg, w = self.config, self.workcell
        t0 = time.perf_counter()
        builds = self.builds
        prog = program or self.build(skeleton)
        t_build = 1e3 * (time.perf_counter() - t0) if self.builds > builds else 0.0
        if q_rest is not None:
            q_rest = w.check_limits(q_rest, "q_rest")
        t1 = time.perf_counter()
        T0 = None
        timed_seed = isinstance(seed, JointTrajectory)
        if timed_seed:
            Q0, T0 = self.trajectory_seed(prog, seed)
        else:
            Q0 = self._seed_knots(prog, skeleton, seed, q_rest)
        if Q0 is None:
            return self._failed(prog, OptimizeStatus.SEED_FAILED, "no seed: a pose of the skeleton is unreachable by IK",
                                {"build": t_build, "seed": 1e3 * (time.perf_counter() - t1), "solve": 0.0,
                                 "solve_cpu": 0.0, "check": 0.0, "repairs": 0, "solves": 0})
        if T0 is None or not prog.free_time:
            T0 = self._seed_durations(prog, Q0)
        margins = base_margins = (cfg.margin_arms, cfg.margin_env)
        x0 = prog.pack_x(np.clip(Q0, prog.lbx[: Q0.size].reshape(Q0.shape), prog.ubx[: Q0.size].reshape(Q0.shape)), T0)
        attempt = 0
        t_solve = t_check = t_solve_cpu = t_select = 0.0
        ts, cpu0 = time.perf_counter(), time.process_time()
        solves = 0
        seed_d = self.sphere_distances(prog, Q0, q_rest) if cfg.collisions else None
        lbx, ubx = prog.lbx, prog.ubx
        if timed_seed and prog.free_time and cfg.seed_time_factor > 0:
            # never slower than the timed seed (which is nearly feasible): bounds "duration" T_p <= f T0_p, so
            # that IPOPT cannot settle in a slow local optimum (e.g. a wrist swinging to and fro in the descend)
            ubx = prog.ubx.copy()
            ubx[prog.n_knots * prog.dof:] = np.clip(cfg.seed_time_factor * T0, cfg.t_min * 1.01, cfg.t_max)
        warm = None
        iters = 0
        first: dict = {}
        calls = [0]
        tol = self._row_tolerances(prog, skeleton)

        def on_iterate(xk) -> bool:
            """IPOPT's intermediate callback, until the first valid iterate: keep it; stop the solve at an
            iterate that holds every row but brings a pair that no slot watches inside its margin (the slots
            are stale: re-selecting them there beats converging with them), while re-selections remain."""
            calls[0] += 1
            if first:
                return False
            stage = self._iterate_stage(prog, xk, p, lbx, ubx, tol, T0, q_rest, base_margins, seed_d)
            if stage == "valid":
                first.update(x=xk.copy(), p=p.copy(), iteration=iters + calls[0] - 1, ms=1e3 * (time.perf_counter() - ts),
                             cpu=1e3 * (time.process_time() - cpu0))
            return stage == "margin" and sel < min(cfg.stale_stops, cfg.reselect) and margins == base_margins

        if prog.watch is not None:
            prog.watch.handler = on_iterate
        while True:
            for sel in range(cfg.reselect + 1):
                knots, _ = prog.unpack_x(x0, T0)
                tsel = time.perf_counter()
                p = self.parameters(prog, skeleton, q_rest, margins, knots, T0, seed_d)
                t_select += 1e3 * (time.perf_counter() - tsel)
                calls[0] = 0
                tsv, tcpu = time.perf_counter(), time.process_time()
                if warm is not None and prog.solver_warm is not None:
                    fn = prog.solver_warm
                    sol = solve(fn, x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=prog.lbg, ubg=prog.ubg, lam_x0=warm["lam_x"],
                               lam_g0=warm["lam_g"])
                else:
                    fn = prog.solver
                    sol = solve(fn, x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=prog.lbg, ubg=prog.ubg)
                t_solve += 1e3 * (time.perf_counter() - tsv)
                t_solve_cpu += 1e3 * (time.process_time() - tcpu)
                solves += 1
                stats = fn.stats()
                iters += int(stats.get("iter_count", 0))
                warm = sol if _converged(stats) else None
                x = np.array(sol["x"]).reshape(-1)
                if not cfg.collisions:
                    break
                tsel = time.perf_counter()
                gap = self.unselected_too_close(prog, prog.unpack_x(x, T0)[0], q_rest, margins, seed_d)
                t_select += 1e3 * (time.perf_counter() - tsel)
                if gap > -1e-4 and stats.get("return_status") != "User_Requested_Stop":
                    break
                log.info("slot re-selection %d: a gated pair is %.1f mm inside its margin", sel + 1, -gap * 1e3)
                x0 = x
            tc = time.perf_counter()
            res = self._verify(prog, skeleton, x, T0, np.array(sol["g"]).reshape(-1), float(sol["f"]), stats, q_rest,
                               margins)
            g_, name, k_ = (self.margin_gap(prog, prog.unpack_x(x, T0)[0], q_rest, base_margins, seed_d, midpoints=True)
                            if cfg.collisions and res.success else (0.0, "", -1))
            if g_ <= -1e-4:
                # the re-selections left a gated sphere pair inside its (unrepaired) margin at a knot: its row
                # is violated
                res = replace(res, success=False, status=OptimizeStatus.CONSTRAINT_VIOLATION,
                              violations=(Violation(name, -g_, k_),),
                              message=f"violated: {name} ({-g_:.2g}), a sphere pair inside its margin (at the knots after "
                                      f"{cfg.reselect} slot re-selections, or between them)")
            t_check += 1e3 * (time.perf_counter() - tc)
            margin_violated = bool(res.violations) and res.violations[0].name.startswith("collision/")
            if (res.status != OptimizeStatus.COLLISION and not margin_violated) or attempt >= cfg.repair_attempts:
                break
            attempt += 1
            if attempt == 1:
                margins = (margins[0] + cfg.repair_margin, margins[1] + cfg.repair_margin)
                log.info("repair %d: collision %s, margins -> %s", attempt, res.colliding_pairs[:3], margins)
                x0 = x
            else:
                # hold the knots the skeleton pins (pre-grasp, descend, grasp) at the seed where the seed is
                # collision-free there: the relaxed margins at those knots are what let the hands come too close
                lbx, ubx = prog.lbx.copy(), ubx.copy()
                held = []
                for k in prog.pinned_knots:
                    if self.checker.is_valid(w.compose(Q0[k], prog.arms, q_rest)):
                        sl = slice(k * prog.dof, (k + 1) * prog.dof)
                        # held within hold_box of the seed: a timed seed's phase-boundary knots are only as
                        # exact as its phase start times, so pinning them exactly can make the program infeasible
                        lbx[sl] = np.clip(Q0[k] - cfg.hold_box, prog.lbx[sl], prog.ubx[sl])
                        ubx[sl] = np.clip(Q0[k] + cfg.hold_box, prog.lbx[sl], prog.ubx[sl])
                        held.append(k)
                log.info("repair %d: collision %s, holding knots %s at the seed", attempt, res.colliding_pairs[:3], held)
                x0 = prog.pack_x(np.where(np.isin(np.arange(prog.n_knots), held)[:, None], Q0, prog.unpack_x(x, T0)[0]), T0)
                warm = None
        if prog.watch is not None:
            prog.watch.handler = None
        timings = {"build": t_build, "seed": 1e3 * (ts - t1), "solve": t_solve, "solve_cpu": t_solve_cpu, "check": t_check,
                   "repairs": attempt, "solves": solves, "iterations": iters, "select": t_select}
        if first:
            timings.update(first_valid=first["ms"], first_valid_cpu=first["cpu"], first_valid_iteration=first["iteration"])
            if not res.success:  # the converged solve failed; its first valid iterate did not
                xf = first["x"]
                pf = first["p"]  # the slots and margins it was verified with
                res = self._verify(prog, skeleton, xf, T0, np.array(prog.g_fn(xf, pf)).reshape(-1),
                                   float(cs.Function("f", [prog.nlp["x"], prog.nlp["p"]], [prog.nlp["f"]])(xf, pf)),
                                   {"success": True, "return_status": "First_Valid_Iterate",
                                    "iter_count": first["iteration"]}, q_rest, base_margins)
                res = replace(res, message=f"{res.message} (the first valid iterate, after {first['iteration']} iterations)")
            res = replace(res, first_valid=JointPath(prog.arms, prog.unpack_x(first["x"], T0)[0]))
        res = replace(res, timings_ms=timings)
        if res.status == OptimizeStatus.COLLISION and cfg.refine_factor > 1 and program is None:
            res = self._refine(skeleton, res, seed, q_rest)
        if res.success or not cfg.fallback or cfg.formulation == cfg.fallback or program is not None:
            return res
        # fall back to the other formulation (a program of its own, built once), from the same seed
        if self._fallback is None:
            self._fallback = TrajectoryOptimizer(self.workcell, replace(cfg, formulation=cfg.fallback, fallback=""),
                                                 _share=self)
        fb_seed = seed
        if isinstance(seed, JointTrajectory):
            fb_seed = self.trajectory_seed(prog, seed)[0]
        log.info("%s formulation failed (%s); falling back to %s", cfg.formulation, res.message, cfg.fallback)
        fb = self._fallback.solve(skeleton, fb_seed, q_rest)
        t = dict(fb.timings_ms)
        _offset_first_valid(t, timings)
        for k in ("solve", "solve_cpu", "check", "seed", "select", "iterations"):
            t[k] = t.get(k, 0.0) + timings.get(k, 0.0)
        t["build"] = t.get("build", 0.0) + timings["build"]
        t["solves"] = t.get("solves", 0) + timings["solves"]
        t["fallback"] = 1
        return replace(fb, timings_ms=t, message=f"{fb.message} (after {cfg.formulation}: {res.message})",
                       solver_status=f"{fb.solver_status} (fallback {cfg.fallback})")

    def _refine(self, skeleton: Skeleton, res: OptimizeResult, seed, q_rest) -> OptimizeResult:
        """Solve again with ``refine_factor`` times the intervals (a program of its own, built once), from the
        colliding result's path (the seed if it has none); the times of both solves add up
        (``timings_ms["refined"] = 1``)."""
        cfg = self.config
        if self._refined is None:
            f = int(cfg.refine_factor)
            fine = replace(cfg, intervals={k: f * int(n) for k, n in cfg.intervals.items()},
                           default_intervals=f * cfg.default_intervals, refine_factor=1, fallback="")
            self._refined = TrajectoryOptimizer(self.workcell, fine, _share=self)
        log.info("collision after the repairs (%s); solving again with %d times the intervals",
                 res.colliding_pairs[:3], cfg.refine_factor)
        r = self._refined.solve(skeleton, res.path if res.path is not None else seed, q_rest)
        t = dict(r.timings_ms)
        _offset_first_valid(t, res.timings_ms)
        for k in ("solve", "solve_cpu", "check", "seed", "select", "iterations", "build", "solves", "repairs"):
            t[k] = t.get(k, 0.0) + res.timings_ms.get(k, 0.0)
        t["refined"] = 1
        return replace(r, timings_ms=t, message=f"{r.message} (refined after: {res.message})")

    def _failed(self, prog: Program, status: OptimizeStatus, msg: str, timings: dict) -> OptimizeResult:
        return OptimizeResult(False, status, prog.arms, None, np.zeros(0), prog.phase_knots, prog.rest_knots, np.inf,
                              "", 0, (), (), np.nan, ("", ""), np.inf, (self.config.margin_arms, self.config.margin_env),
                              timings, msg)

    def _iterate_stage(self, prog: Program, x, p, lbx, ubx, tol, T0, q_rest, margins, seed_d) -> str:
        """How far an iterate gets through the verification of a successful result, the cheap tests first:
        ``"bounds"`` (a variable out of its bounds), ``"rows"`` (a row of ``g`` out of its tolerance ``tol``,
        :meth:`_row_tolerances`), ``"margin"`` (a gated sphere pair inside its demanded margin at a knot),
        ``"mesh"`` (the knots joined linearly collide on the exact meshes) or ``"valid"``."""
        if np.any(x < lbx - 1e-6) or np.any(x > ubx + 1e-6):
            return "bounds"
        g = np.array(prog.g_fn(x, p)).reshape(-1)
        if np.any(np.maximum(prog.lbg - g, g - prog.ubg) > tol):
            return "rows"
        Q, _ = prog.unpack_x(x, T0)
        if self.config.collisions and self.unselected_too_close(prog, Q, q_rest, margins, seed_d) < -1e-4:
            return "margin"
        full = [self.workcell.compose(q, prog.arms, q_rest) for q in Q]
        ok = all(self.checker.motion_valid(a, b, self.config.check_resolution) for a, b in zip(full[:-1], full[1:], strict=True))
        return "valid" if ok else "mesh"

    @staticmethod
    def _row_tolerances(prog: Program, skeleton: Skeleton) -> np.ndarray:
        """Per row of ``g``, the violation [m, rad] above which its named constraint is out of tolerance: a
        skeleton constraint's own tolerance (1e-4 for a TCP line, whose tube radius is in the row), 1e-3 for
        the velocity and acceleration rows, 1e-4 for the others."""
        key = "_tolerance_base"
        if getattr(prog, key, None) is None:
            setattr(prog, key, np.array([1e-3 if n.startswith(("velocity", "acceleration")) else 1e-4
                                         for n in prog.row_names]))
        tol = getattr(prog, key).copy()
        for ci, c in enumerate(skeleton.constraints):
            if c.kind != ConstraintKind.TCP_LINE:
                tol[prog.row_constraint == ci] = c.tolerance
        return tol

    def sphere_clearance(self, program: Program, knots, q_rest=None) -> tuple[float, tuple[str, str]]:
        """Smallest distance [m] of the sphere model over every gated pair at the knots, and its two links
        (``a0/panda_hand``, ``a1/panda_link7``, ``a0/table``, a wall capsule's name). The spheres contain the
        meshes (:mod:`lgp_binpick.motion.model_check`), so this is a lower bound of the exact-mesh clearance
        at the knots (to the model check's 2 mm grid)."""
        w, sm = self.workcell, self.spheres
        q_full = w.q_home if q_rest is None else q_rest
        arm_arm, env = self.sphere_distances(program, knots, q_full)
        best, pair = np.inf, ("", "")

        def label(i):
            return f"{w.arm(sm.spheres[i].arm).name}/{sm.spheres[i].link}"

        for (a, b), D in arm_arm.items():
            if D.size and D.min() < best:
                j = int(np.argmin(D.min(axis=0)))
                i1, i2 = self._pairs(a, b)[j]
                best, pair = float(D.min()), (label(i1), label(i2))
        for a, D in env.items():
            if D.size and D.min() < best:
                i, e = self._env(a)[int(np.argmin(D.min(axis=0)))]
                best, pair = float(D.min()), (label(i), e if e != "table" else f"{w.arm(a).name}/table")
        return best, pair

    def _verify(self, prog: Program, skeleton: Skeleton, x, T0, gval, cost, stats, q_rest, margins) -> OptimizeResult:
        cfg, w = self.config, self.workcell
        Q, T = prog.unpack_x(x, T0)
        solver_ok = bool(stats.get("success", False)) or stats.get("return_status") in ("Solve_Succeeded",
                                                                                         "Solved_To_Acceptable_Level")
        # named violations
        worst: dict[str, tuple[float, int]] = {}
        phase_of: dict[str, str] = {}
        viol = np.maximum(prog.lbg - gval, gval - prog.ubg)
        for i in np.flatnonzero(viol > self._row_tolerances(prog, skeleton)):
            ci = int(prog.row_constraint[i])
            if ci >= 0:
                c = skeleton.constraints[ci]
                name = c.name
                phase_of[name] = c.phase
            else:
                name = prog.row_names[i]
            if viol[i] > worst.get(name, (0, 0))[0]:
                worst[name] = (float(viol[i]), int(prog.row_knots[i]))
        violations = tuple(Violation(n, v, k, phase_of.get(n, "")) for n, (v, k) in sorted(worst.items(),
                                                                                         key=lambda t: -t[1][0]))
        # TCP position errors (the "< 1 mm" contract)
        pos_err = 0.0
        for ci, c in enumerate(skeleton.constraints):
            if c.kind == ConstraintKind.TCP_POSITION:
                r = np.flatnonzero(prog.row_constraint == ci)
                pos_err = max(pos_err, float(np.linalg.norm(gval[r])))
        # exact-mesh check of the knots joined linearly
        full = np.array([w.compose(q, prog.arms, q_rest) for q in Q])
        bad: list[tuple[str, str]] = []
        for a, b in zip(full[:-1], full[1:], strict=True):
            if not self.checker.motion_valid(a, b, cfg.check_resolution):
                n = max(1, int(np.ceil(np.max(np.abs(b - a)) / cfg.check_resolution)))
                for s in np.linspace(0, 1, n + 1):
                    pairs = self.checker.colliding_pairs(a + s * (b - a))
                    if pairs:
                        bad.extend(p for p in pairs if p not in bad)
                        break
        if cfg.clearance_samples > 0:
            clear, pair = clearance(self.checker, full, cfg.clearance_samples)
        else:
            clear, pair = self.sphere_clearance(prog, Q, q_rest)
        times = np.concatenate([[0.0], np.cumsum(np.concatenate([[T[i] / (b - a)] * (b - a)
                                                                 for i, (_, a, b) in enumerate(prog.phase_knots)]))])
        path = JointPath(prog.arms, Q)
        feasible_at_limit = (not solver_ok and stats.get("return_status") == "Maximum_Iterations_Exceeded"
                             and not violations and not bad)
        if feasible_at_limit:  # every named constraint holds and the meshes are free: feasible, maybe not optimal
            status, msg = OptimizeStatus.SUCCESS, f"feasible at the iteration limit, clearance {clear * 1e3:.1f} mm"
        elif not solver_ok:
            status, msg = OptimizeStatus.SOLVER_FAILED, f"solver: {stats.get('return_status')}"
        elif violations:
            status, msg = OptimizeStatus.CONSTRAINT_VIOLATION, "violated: " + ", ".join(f"{v.name} ({v.value:.2g})" for v in violations[:5])
        elif bad:
            status, msg = OptimizeStatus.COLLISION, "collision on the exact meshes: " + ", ".join(f"{a}-{b}" for a, b in bad[:5])
        else:
            status, msg = OptimizeStatus.SUCCESS, f"ok, {stats.get('iter_count', 0)} iterations, clearance {clear * 1e3:.1f} mm"
        if not solver_ok and not violations and not feasible_at_limit:
            msg += " (no named constraint out of tolerance)"
        elif not solver_ok and not feasible_at_limit:
            msg += "; violated: " + ", ".join(f"{v.name} ({v.value:.2g})" for v in violations[:5])
        return OptimizeResult(status == OptimizeStatus.SUCCESS, status, prog.arms, path, times, prog.phase_knots,
                              prog.rest_knots, cost, str(stats.get("return_status", "")), int(stats.get("iter_count", 0)),
                              violations, tuple(bad), clear, pair, pos_err, tuple(margins), {}, msg)


def _offset_first_valid(t: dict, before: dict) -> None:
    """A later solve's first valid iterate, counted from the start of the solve before it (``before``: the
    earlier solve's timings, which found none)."""
    if "first_valid" in t:
        t["first_valid"] += sum(before.get(k, 0.0) for k in ("solve", "select", "check"))
        t["first_valid_cpu"] += before.get("solve_cpu", 0.0) + before.get("select", 0.0) + before.get("check", 0.0)
        t["first_valid_iteration"] += before.get("iterations", 0)


def _converged(stats: dict) -> bool:
    return bool(stats.get("success", False)) or stats.get("return_status") in ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def clearance(checker: CollisionChecker, full_path: np.ndarray, samples: int = 30) -> tuple[float, tuple[str, str]]:
    """Smallest exact-mesh distance [m] of the active pairs at ``samples`` states spread along a path
    (:meth:`~lgp_binpick.collision.CollisionChecker.exact_min_distance`: Coal on the STL meshes and finger boxes).

    Args:
        checker: the collision checker.
        full_path: piecewise-linear path of full configurations (K, nq).
        samples: states evaluated, evenly spaced by arc length (always including the knots' ends).
    """
    P = JointPath(tuple(range(full_path.shape[1] // 7)), full_path).resample(max(2, samples))
    best, pair = np.inf, ("", "")
    for q in P:
        d = checker.exact_min_distance(q)
        if d.distance < best:
            best, pair = d.distance, (d.name1, d.name2)
    return float(best), pair


_OPTIMIZERS: dict[tuple[int, tuple], TrajectoryOptimizer] = {}


def optimize(workcell: Workcell, skeleton: Skeleton, seed=None, q_rest=None,
             config: OptimizeConfig | None = None) -> OptimizeResult:
    """Optimise a skeleton with a cached :class:`TrajectoryOptimizer` (one per workcell and config)."""
    cfg = config or OptimizeConfig()
    key = (id(workcell), repr(cfg))
    if key not in _OPTIMIZERS:
        _OPTIMIZERS[key] = TrajectoryOptimizer(workcell, cfg)
    return _OPTIMIZERS[key].solve(skeleton, seed, q_rest)


def phase_times(result: OptimizeResult) -> Sequence[tuple[str, float]]:
    """(phase name, start time [s]) of each moving phase of a result."""
    return tuple((name, float(result.times[a])) for name, a, _ in result.phase_knots)
