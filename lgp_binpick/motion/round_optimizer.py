"""The round optimiser: one time-optimal CasADi NLP for all active arms over a whole pick round.

A pick round of the arms ``A`` visits, per arm, the IK waypoints of its joint action (Eq. 1's skeleton,
:data:`~lgp_binpick.types.PICK_PHASES`)::

    start -> pre-grasp -> grasp | close | -> lift -> drop | open | -> end

The arms pass the pre-grasp and lift waypoints **at speed** (position and velocity continuous across the
phase boundary) and stop only where the gripper closes (grasp) or opens (drop), and at the end. The holds
(``close_hold``, ``open_hold`` [s]) are the MuJoCo gripper's measured times (:class:`RoundOptimizerConfig`); the five moving phases ``approach, descend, lift, transfer,
retreat`` each have one duration ``T_p`` [s] shared by all active arms (the executor runs a round segment by
segment, every segment moving all of the round's arms).

**Steps (staggered rounds).** In general the round is a sequence of *steps* with shared durations
(:class:`RoundSchedule`): arm ``j``'s seven phases occupy steps ``d_j ... d_j + 6`` (``d_j`` its delay, the
task level's two waves, :meth:`lgp_binpick.task.actions.ActionSpace.schedule`), and outside them the arm
stands still at its start (before) or end (after). A step in which some arm moves has ``max`` of its moving
phases' intervals and one duration ``T_s`` (at least the hold of an arm that closes or opens in it, the arm
still meanwhile); a step in which no arm moves is a hold of fixed duration outside the program. A still
arm has no dynamics rows in a step: its knots are fixed by ``still/<before|grasp|place|after>`` rows
(position at the waypoint, zero velocity) and its accelerations bounded to 0. All delays equal is the
simultaneous round above (the steps are the phases, the same program).

**Transcription.** Phase ``p`` has ``N_p`` intervals of length ``h_p = T_p / N_p``; the state at a knot is
``(q, v)`` of all active arms and the acceleration ``a`` is constant over an interval (a double integrator,
integrated exactly)::

    q_{i+1} = q_i + h v_i + h^2 a_i / 2,    v_{i+1} = v_i + h a_i,

so the velocity is piecewise linear and the limits at the knots hold everywhere (``|v| <= s_p v_max`` at
knots, ``|a| <= s_p a_max`` per interval, ``s_p`` the phase's limit scale); the position between knots is a
parabola, bounded at the knots (its excursion inside an interval is checked densely after the solve).
The trajectory the executor gets is this piecewise-quadratic motion itself, sampled every ``sample_dt``:
**the NLP's own timing is used, no TOPPRA retiming** (TOPPRA retimes along a fixed path rest-to-rest; here the
path and its timing are optimised together and the limits already hold exactly).

**Objective.** ``sum_p T_p + w sum_i h_i |a_i / a_max|^2`` (round time plus a small smoothness term,
``smoothness`` = ``w``).

**Named constraints** (``round/<arm>/<name>``, reported on failure with their violation):

* ``dynamics/<phase>``: the double-integrator equations above;
* ``start``, ``pregrasp``, ``grasp``, ``lift``, ``drop``, ``end``: the configuration at the phase boundary
  equals the waypoint (parameters of the program); ``grasp`` is the grasp configuration at the grasp instant,
  so the TCP is at the grasp pose to the IK's precision;
* ``rest/<where>``: zero velocity at the start, the grasp, the drop and the end;
* ``still/<before|grasp|place|after>`` (staggered rounds): the arm at its start, grasp, drop or end
  configuration and at rest at every knot outside its own moving phases;
* ``vertical/descend``, ``vertical/lift``: at the interior knots and interval midpoints of these phases the
  TCP (CasADi forward
  kinematics built from the Pinocchio model, :mod:`~lgp_binpick.motion.casadi_kinematics`) stays within
  ``vertical_tolerance`` [m] of the vertical line through the grasp in the table plane (between those points
  the TCP can leave it by about 1 mm more, measured at the end of the lift, where the arm turns to the drop);
  in a cell whose ``gripper.lift_shift`` moves lifts away from the bin walls
  (:func:`lgp_binpick.skeleton.lift_displacement`), the lift's line runs through the TCP at the ``grasp`` and
  at the ``lift`` waypoint instead, and the row is the TCP's horizontal distance from it at the TCP's height,
  ``e_xy - (e_z / l_z) l_xy`` with ``e`` the TCP's and ``l`` the lift waypoint's offset from the grasp's TCP
  (in a cell without a lift shift the program keeps the vertical rows, the same program as before the lift
  direction: a tilted lift waypoint there fails ``vertical/lift``, and the loop falls back to its linear plan);
* bounds: joint positions, velocities, accelerations; phase durations in ``[min_phase, max_phase]``.

**Collision rows** (``collisions``, ``round/collision/<arm>-<arm>``, ``<arm>-idle<k>``, ``<arm>-env``): at
every interior knot of :data:`COLLISION_PHASES`, ``arm_slots`` rows per pair of arms (both active, or an
active arm and an idle one standing where it is, its sphere centres parameters) and ``env_slots`` rows per
active arm against the table plane and the bin walls' capsules, each ``d(sphere_i, sphere_j) >= margin``
on the sphere model of :mod:`lgp_binpick.motion.spheres` (spheres that contain the link meshes; the same
slot rows as :class:`~lgp_binpick.motion.optimize.TrajectoryOptimizer`'s). A slot's sphere pair is a
parameter (one-hot weights, :func:`~lgp_binpick.motion.spheres.arm_slot_values`): before the solve the
closest gated pairs of the warm start are chosen (closer than ``activation``, over the knot and its
neighbours); pairs whose reach balls cannot meet (``gate``) never get one. Where the warm start (the linear
plan's path, checked on the exact meshes) is closer than the margin, its own distance less 1 mm is
demanded, so the warm start stays feasible. After the solve, every gated pair is evaluated at the knots;
if one without a slot came too close, the slots are chosen again at the solution and the program re-solved
from it (``reselect`` times at most; then the result fails, naming ``round/collision/unselected``). The
descend and the lift have none (vertical, next to the objects and walls by design). The rows are
linearised in IPOPT's Hessian (their curvature left out, as in ``TrajectoryOptimizer``). After the solve the
caller still checks the round densely on the exact meshes (:mod:`lgp_binpick.motion.round_planner`) and falls
back to the linear plan where it collides.

**Build once, solve many.** The program depends only on the number of active arms, their delays (in
increasing order: the arms are permuted to match, which arm is which being a parameter) and the cell; it is
built on first use (:meth:`RoundOptimizer.program`) with the waypoints as parameters (``nlpsol``'s ``p``)
and the limits as variable bounds, and reused for every round with that many arms and waves. IPOPT stops on
``max_iter`` (never on CPU time: the record must not depend on the machine).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from enum import StrEnum

import casadi as cs
import numpy as np

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.motion.nlp_call import solve
from lgp_binpick.types import PICK_PHASES, JointTrajectory
from lgp_binpick.workcell import Workcell

log = logging.getLogger(__name__)

#: the moving phases of a round, in order, and the waypoint each ends at
MOVING_PHASES = ("approach", "descend", "lift", "transfer", "retreat")
#: waypoints of one arm, in order: the start of the round and the end of each moving phase
WAYPOINTS = ("start", "pregrasp", "grasp", "lift", "drop", "end")
#: the phases in which an arm carries its object (``carry_scale`` applies)
CARRY_PHASES = ("lift", "transfer")
#: phases whose TCP path must stay on the vertical line through the grasp
VERTICAL_PHASES = ("descend", "lift")
#: waypoints at which the arms are at rest (the gripper closes or opens there, or the round starts or ends)
REST_AT = ("start", "grasp", "drop", "end")
#: phases whose interior knots get collision rows (the descend and the lift are vertical and short, next to
#: the objects and the walls by design; the exact-mesh check covers them)
COLLISION_PHASES = ("approach", "transfer", "retreat")


class RoundStatus(StrEnum):
    SUCCESS = "success"
    SOLVER_FAILED = "solver_failed"  # IPOPT did not converge (max_iter, infeasible, restoration failed)
    CONSTRAINT_VIOLATED = "constraint_violated"  # IPOPT stopped with a named constraint violated


@dataclass(frozen=True)
class RoundOptimizerConfig:
    """Settings of :class:`RoundOptimizer`.

    Attributes:
        intervals: intervals per moving phase [-] (``approach, descend, lift, transfer, retreat``).
        velocity_scale, acceleration_scale: fractions of the workcell's joint velocity [rad/s] and
            acceleration [rad/s^2] limits the round may use, in (0, 1].
        carry_scale: further fraction of those limits in the carrying phases (``lift``, ``transfer``), in
            (0, 1] (the grasp's friction holds the object; see the README for the MuJoCo measurement).
        phase_scales: further fraction of the limits per moving phase (:data:`MOVING_PHASES` order), each in
            (0, 1]. Half in the descend by default (its stop before the close), the full limits elsewhere,
            the transfer included. Measured in MuJoCo, paired (the same image, joint action and MuJoCo state for
            every setting, docs/loop.md "A faster transfer, paired"): over the 36 rounds of ``bench
            throughput``'s ``panda_dual`` ``centred`` seeds 0-5 (63 grasps) and the first rounds of bins 10-39
            (60 grasps), the transfer at the full limits delivered 113 of 123 (1 released object not at rest in
            its tray), at half 111 (2), with its last 3 intervals at 0.35 of the acceleration limits
            (``drop_edge_scale``) 112 (1); the full-limit round is 0.71 s shorter (3.56 against 4.27 s of
            execution per round), its ratio to the rest-to-rest bound 0.93 against 1.16. (An earlier
            measurement, before the gripper's measured holds and the ramped opening, had thrown 2 of 60 at
            the full limits: the half-speed transfer was the default until then.)
        grip_edge_scale: fraction of the acceleration limits in the intervals next to a gripper event: the
            descend's last (before the fingers close), the lift's first (the object leaving the floor) and the
            transfer's last (before they open), in (0, 1]. The linear plan's min-jerk segments start and stop
            with zero acceleration; the NLP's may brake at the full limit up to the grasp and the drop, and
            the arm's tracking lags most there.
        drop_edge_scale: further fraction of the acceleration limits in the transfer's last
            ``drop_edge_intervals`` intervals (the final deceleration over the tray, before the open), in
            (0, 1]; 1: as the rest of the transfer.
        drop_edge_intervals: how many of the transfer's intervals ``drop_edge_scale`` applies to, at its end [-].
        drop_still: time the arms stand still at the drop configuration before the gripper opens [s] (a
            segment of the ``transfer`` phase with no motion, for the carried object to stop swinging in the hand
            after the transfer's stop); 0: the open follows the stop.
        close_hold, open_hold: durations of the gripper's close at the grasp and open at the drop [s], the arms
            at rest. Measured in MuJoCo (:func:`lgp_binpick.sim.gripper_timing.grip_survey`: the five stand-ins,
            seeds 0-7, arm 0 of ``panda_dual``, lift and transfer time-optimal at the full limits): both fingers
            touch the object 0.146-0.152 s after the close command, and a hold of 0.15, 0.2 or 0.3 s before
            the lift held 40 of 40 objects (0.25 and 0.4 s: 39 of 40, one adjustable wrench each, slipping in
            the carry whatever the hold); the released object leaves both fingers 0.14-0.28 s after the open
            command (median 0.24 s; banana 0.27 s, the slowest). So 0.2 s to close (the contact and 50 ms) and
            0.3 s to open (the slowest release and 25 ms). The executor holds a gripper segment at least
            ``ExecutorConfig.gripper_time``.
        smoothness: weight ``w`` of the acceleration term of the objective [s].
        vertical_tolerance: largest distance of the TCP from the grasp's vertical line (the descend) and from
            the lift's line (the lift) in the table plane [m].
        waypoint_tolerance: largest joint deviation from a waypoint accepted after the solve [rad].
        constraint_tolerance: largest violation of any constraint accepted after the solve [-].
        min_phase, max_phase: bounds of a moving phase's duration [s].
        max_iter: IPOPT's iteration limit [-] (the only stopping budget).
        position_margin: joint position bounds are the limits moved inwards by this [rad] (not past a
            waypoint: those are the IK's, inside the limits).
        hessian: ``exact`` or ``limited-memory`` (IPOPT's ``hessian_approximation``).
        sample_dt: period of the output trajectories' samples [s].
        collisions: add the collision rows (module docstring, "Collision rows"). Off by default: in ``bench
            throughput`` (machine loaded) they raised the NLP's median solve to 1061 ms on ``panda_dual``
            (``centred`` seeds 0-2) and to 2239 ms on ``panda_quad`` (``four_arm`` seeds 0-4, 4 of 10 solves
            failing), over the targets of 300 and 800 ms, while the rounds without them had no collision
            fallback there (docs/loop.md); the dense exact-mesh check after the solve stays either way.
        arm_slots: collision slots per knot and pair of arms (active-active and active-idle) [-].
        env_slots: collision slots per knot and active arm against the table and the bin walls [-].
        margin_arms, margin_env: distance the slots demand between spheres of two arms, and between an arm
            sphere and the table or a wall [m] (the spheres contain the link meshes, so the meshes are at least
            as far apart); where the warm start (the linear plan's path, checked on the exact meshes) is
            already closer, the slot demands the warm start's distance less 1 mm.
        gate: sphere pairs whose reach balls cannot come within this of touching get no slot [m].
        activation: a pair gets a slot at a knot only if it is closer than this there or at a neighbouring
            knot [m].
        reselect: re-solves with the slots chosen again, at most, when the solution brings a pair without a
            slot closer than its margin [-].
    """

    intervals: tuple[int, int, int, int, int] = (8, 4, 4, 8, 8)
    velocity_scale: float = 1.0
    acceleration_scale: float = 1.0
    carry_scale: float = 1.0
    phase_scales: tuple[float, float, float, float, float] = (1.0, 0.5, 1.0, 1.0, 1.0)
    grip_edge_scale: float = 1.0
    drop_edge_scale: float = 1.0
    drop_edge_intervals: int = 1
    drop_still: float = 0.0
    close_hold: float = 0.2
    open_hold: float = 0.3
    smoothness: float = 1e-3
    vertical_tolerance: float = 0.002
    waypoint_tolerance: float = 1e-4
    constraint_tolerance: float = 1e-5
    min_phase: float = 0.02
    max_phase: float = 10.0
    max_iter: int = 200
    position_margin: float = 1e-3
    hessian: str = "exact"
    sample_dt: float = 0.01
    collisions: bool = False
    arm_slots: int = 2
    env_slots: int = 1
    margin_arms: float = 0.01
    margin_env: float = 0.0
    gate: float = 0.05
    activation: float = 0.10
    reselect: int = 2

    def __post_init__(self):
        # tuples, so that the config is hashable (the loop shares optimisers by config), also from lists
        object.__setattr__(self, "intervals", tuple(int(n) for n in self.intervals))
        object.__setattr__(self, "phase_scales", tuple(float(v) for v in self.phase_scales))
        if len(self.intervals) != len(MOVING_PHASES) or any(int(n) < 1 for n in self.intervals):
            raise InvalidInputError(f"RoundOptimizerConfig.intervals must give >= 1 interval for each of "
                                    f"{MOVING_PHASES}, got {self.intervals}")
        for name in ("velocity_scale", "acceleration_scale", "carry_scale", "grip_edge_scale", "drop_edge_scale"):
            v = getattr(self, name)
            if not (np.isfinite(v) and 0.0 < v <= 1.0):
                phases = ("lift, transfer" if name == "carry_scale" else "descend, lift, transfer" if name == "grip_edge_scale"
                          else "transfer" if name == "drop_edge_scale" else ", ".join(MOVING_PHASES))
                raise InvalidInputError(f"RoundOptimizerConfig.{name} must be a fraction of the joint limits in (0, 1], "
                                        f"got {v}: the {name.split('_')[0]} limit constraint of phases {phases} "
                                        "would be infeasible")
        if len(self.phase_scales) != len(MOVING_PHASES):
            raise InvalidInputError(f"RoundOptimizerConfig.phase_scales must give one fraction for each of {MOVING_PHASES}, "
                                    f"got {self.phase_scales}")
        for phase, v in zip(MOVING_PHASES, self.phase_scales, strict=True):
            if not (np.isfinite(v) and 0.0 < v <= 1.0):
                raise InvalidInputError(f"RoundOptimizerConfig.phase_scales: phase {phase!r} has {v}, not a fraction of the "
                                        "joint limits in (0, 1]: its velocity and acceleration limit constraints would be "
                                        "infeasible")
        n_transfer = int(self.intervals[MOVING_PHASES.index("transfer")])
        if not 1 <= int(self.drop_edge_intervals) <= n_transfer:
            raise InvalidInputError(f"RoundOptimizerConfig.drop_edge_intervals must be in 1..{n_transfer} (the transfer's "
                                    f"intervals), got {self.drop_edge_intervals}")
        for name in ("close_hold", "open_hold", "drop_still", "smoothness", "position_margin"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0.0):
                raise InvalidInputError(f"RoundOptimizerConfig.{name} must be >= 0, got {v}")
        for name in ("vertical_tolerance", "waypoint_tolerance", "constraint_tolerance", "min_phase", "sample_dt"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0.0):
                raise InvalidInputError(f"RoundOptimizerConfig.{name} must be > 0, got {v}")
        if not self.max_phase > self.min_phase:
            raise InvalidInputError(f"RoundOptimizerConfig.max_phase {self.max_phase} must exceed min_phase {self.min_phase} [s]")
        if int(self.arm_slots) < 1 or int(self.env_slots) < 1 or int(self.reselect) < 0:
            raise InvalidInputError(f"RoundOptimizerConfig.arm_slots and env_slots must be >= 1 and reselect >= 0, got "
                                    f"{self.arm_slots}, {self.env_slots}, {self.reselect}")
        for name in ("margin_arms", "margin_env", "gate", "activation"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0.0):
                raise InvalidInputError(f"RoundOptimizerConfig.{name} must be a distance >= 0 [m], got {v}")
        if int(self.max_iter) < 1:
            raise InvalidInputError(f"RoundOptimizerConfig.max_iter must be >= 1, got {self.max_iter}")
        if self.hessian not in ("exact", "limited-memory"):
            raise InvalidInputError(f"RoundOptimizerConfig.hessian must be 'exact' or 'limited-memory', got {self.hessian!r}")


@dataclass(frozen=True)
class RoundWaypoints:
    """The waypoints of one round's active arms (each (7 * len(arms),) [rad], the arms' columns in order).

    Attributes:
        arms: the active arms, in order.
        start, pregrasp, grasp, lift, drop, end: configurations (see :data:`WAYPOINTS`).
    """

    arms: tuple[int, ...]
    start: np.ndarray
    pregrasp: np.ndarray
    grasp: np.ndarray
    lift: np.ndarray
    drop: np.ndarray
    end: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "arms", tuple(int(a) for a in self.arms))
        n = 7 * len(self.arms)
        if n == 0:
            raise InvalidInputError("RoundWaypoints needs at least one active arm")
        for name in WAYPOINTS:
            q = np.array(getattr(self, name), float).reshape(-1)
            if q.shape != (n,) or not np.all(np.isfinite(q)):
                raise InvalidInputError(f"waypoint {name!r} of arms {self.arms} must be {n} finite joint values, got shape {q.shape}")
            q.setflags(write=False)
            object.__setattr__(self, name, q)

    def stacked(self) -> np.ndarray:
        """The waypoints as one parameter vector, in :data:`WAYPOINTS` order."""
        return np.concatenate([getattr(self, n) for n in WAYPOINTS])

    def states(self, j: int) -> list[np.ndarray]:
        """The eight states (7,) [rad] of the ``j``-th active arm over :data:`~lgp_binpick.types.PICK_PHASES`:
        start, pre-grasp, grasp, grasp (closed), lift, drop, drop (open), end; phase ``i`` moves from state ``i``
        to ``i + 1`` (:meth:`lgp_binpick.task.actions.ActionSpace.arm_states`' order)."""
        c = slice(7 * j, 7 * j + 7)
        return [self.start[c], self.pregrasp[c], self.grasp[c], self.grasp[c], self.lift[c], self.drop[c],
                self.drop[c], self.end[c]]


@dataclass(frozen=True)
class RoundSchedule:
    """When each active arm runs its pick: the round is a sequence of *steps*; the ``j``-th active arm's seven
    phases (:data:`~lgp_binpick.types.PICK_PHASES`) occupy steps ``delays[j] ... delays[j] + 6``, one phase per
    step, and outside them the arm stands still at its start (before) or end configuration (after). Every
    step has one duration shared by the arms (the executor runs a round step by step). All delays equal: the
    simultaneous round (the steps are the phases). The task level's two-wave schedules
    (:meth:`lgp_binpick.task.actions.ActionSpace.schedule`) give the delays [phases]; they are made to start
    at 0 (``(5, 5)`` is ``(0, 0)``).

    Attributes:
        delays: per active arm, the step its approach starts at [steps] (each >= 0).
    """

    delays: tuple[int, ...]

    def __post_init__(self):
        d = tuple(int(x) for x in self.delays)
        if not d or min(d) < 0 or any(int(x) != x for x in self.delays):
            raise InvalidInputError(f"RoundSchedule.delays must give one whole number of steps >= 0 per active arm, "
                                    f"got {self.delays}")
        object.__setattr__(self, "delays", tuple(x - min(d) for x in d))

    @classmethod
    def simultaneous(cls, n_arms: int) -> RoundSchedule:
        """All ``n_arms`` arms in the same steps (no delay)."""
        return cls((0,) * int(n_arms))

    @property
    def staggered(self) -> bool:
        return any(self.delays)

    @property
    def n_steps(self) -> int:
        return len(PICK_PHASES) + max(self.delays)

    def phase(self, t: int, j: int) -> str:
        """The phase of the ``j``-th active arm in step ``t`` ('' while it stands still before or after)."""
        i = t - self.delays[j]
        return PICK_PHASES[i] if 0 <= i < len(PICK_PHASES) else ""

    def phases(self, t: int) -> tuple[str, ...]:
        return tuple(self.phase(t, j) for j in range(len(self.delays)))

    def name(self, t: int) -> str:
        """Step ``t``'s name: its arms' phases joined (``place+approach``), the linear plan's segment name."""
        return "+".join(dict.fromkeys(p for p in self.phases(t) if p)) or "wait"

    def moving(self, t: int) -> bool:
        """Whether some arm has a moving phase (:data:`MOVING_PHASES`) in step ``t`` (else every arm holds or
        stands still: the step is a hold of fixed duration, outside the program)."""
        return any(p in MOVING_PHASES for p in self.phases(t))

    @property
    def moving_steps(self) -> tuple[int, ...]:
        return tuple(t for t in range(self.n_steps) if self.moving(t))

    def step_of(self, j: int, phase: str) -> int:
        """The step in which the ``j``-th active arm runs ``phase``."""
        return self.delays[j] + PICK_PHASES.index(phase)


@dataclass(frozen=True)
class RoundOptimizeResult:
    """Result of :meth:`RoundOptimizer.optimize`.

    Attributes:
        success: IPOPT converged and every named constraint holds within tolerance.
        status: :class:`RoundStatus`.
        arms: the active arms.
        durations: per moving step of ``schedule`` (:attr:`RoundSchedule.moving_steps`; in a simultaneous
            round the moving phases, :data:`MOVING_PHASES`), its duration [s] (the warm start's on failure).
        trajectories: per moving step, the timed motion of the arms (empty on failure).
        duration: the round's time: moving steps plus the hold steps [s].
        solver_status: IPOPT's return status.
        iterations: IPOPT iterations [-].
        violated: the named constraint violated most (``round/a0/vertical/descend``) and by how much, or
            ('', 0.0).
        timings_ms: ``build`` (program built in this call, 0 when cached) and ``solve`` [ms] (all solves).
        reselections: re-solves after choosing the collision slots again [-].
        sphere_gap: smallest (sphere distance - demanded margin) over every gated pair at the collision knots
            of the result [m] (inf without collision rows; negative: a pair came too close).
        schedule: the round's steps (:class:`RoundSchedule`; None: simultaneous).
    """

    success: bool
    status: RoundStatus
    arms: tuple[int, ...]
    durations: tuple[float, ...]
    trajectories: tuple[JointTrajectory, ...] = ()
    duration: float = 0.0
    solver_status: str = ""
    iterations: int = 0
    violated: tuple[str, float] = ("", 0.0)
    timings_ms: dict = field(default_factory=dict, compare=False)
    reselections: int = 0
    sphere_gap: float = float("inf")
    schedule: RoundSchedule | None = None


@dataclass
class RoundProgram:
    """A built round NLP (inspectable: ``solver`` is the CasADi ``nlpsol``; ``x``, ``p``, ``f``, ``g`` its
    expressions; ``constraints`` the named constraint rows)."""

    n_arms: int
    solver: cs.Function
    x: cs.SX
    p: cs.SX
    f: cs.SX
    g: cs.SX
    lbg: np.ndarray
    ubg: np.ndarray
    constraints: list[tuple[str, slice]]
    build_ms: float
    knots: int  # knots of the whole round (sum of intervals + 1)
    #: collision slots: (kind "arms" | "env", knot, active slot j, partner: active slot l or idle index, p slice)
    slots: list = field(default_factory=list)
    #: where the idle arms' sphere centres sit in ``p``
    obstacles: slice = field(default_factory=lambda: slice(0, 0))
    #: where the active arms' base spheres (fixed in the world) sit in ``p``
    fixed: slice = field(default_factory=lambda: slice(0, 0))
    #: the steps the program is built for
    schedule: RoundSchedule | None = None

    def layout(self, dof: int) -> dict:
        """Where ``q``, ``v``, ``a`` and the step durations ``T`` (one per moving step of :attr:`schedule`) sit in
        ``x``."""
        nk = self.knots
        n_t = len(self.schedule.moving_steps) if self.schedule is not None else len(MOVING_PHASES)
        return {"q": slice(0, nk * dof), "v": slice(nk * dof, 2 * nk * dof),
                "a": slice(2 * nk * dof, 2 * nk * dof + (nk - 1) * dof),
                "T": slice(2 * nk * dof + (nk - 1) * dof, 2 * nk * dof + (nk - 1) * dof + n_t)}


class RoundOptimizer:
    """Builds (once per number of active arms) and solves the round NLP of a workcell.

    Args:
        workcell: the cell (limits, kinematics).
        config: settings.
    """

    def __init__(self, workcell: Workcell, config: RoundOptimizerConfig | None = None):
        self.workcell = workcell
        self.config = config or RoundOptimizerConfig()
        self._programs: dict[tuple[int, tuple[int, ...]], RoundProgram] = {}
        self._kin = None
        self._gating: dict = {}  # gated sphere pairs and environment items, per arm (pair)

    # ------------------------------------------------------------------------------------------ build
    def _kinematics(self):
        if self._kin is None:
            from lgp_binpick.motion.casadi_kinematics import SymbolicKinematics

            self._kin = SymbolicKinematics(self.workcell)
        return self._kin

    def program(self, arms: Sequence[int], schedule: RoundSchedule | None = None) -> RoundProgram:
        """The NLP of a round of ``len(arms)`` active arms in the steps of ``schedule`` (default simultaneous),
        built on first use, then cached by the number of arms and the delays in increasing order: which arms
        they are is a parameter (see :meth:`parameters`), so ``(5, 0)`` is the program of ``(0, 5)`` with the arms
        swapped (:meth:`optimize` permutes them)."""
        n = len(tuple(arms))
        if n < 1:
            raise InvalidInputError("a round needs at least one active arm")
        schedule = RoundSchedule(tuple(sorted(self._schedule(n, schedule).delays)))
        key = (n, schedule.delays)
        if key not in self._programs:
            self._programs[key] = self._build(n, schedule)
        return self._programs[key]

    @staticmethod
    def _schedule(n: int, schedule: RoundSchedule | None) -> RoundSchedule:
        if schedule is None:
            return RoundSchedule.simultaneous(n)
        if len(schedule.delays) != n:
            raise InvalidInputError(f"schedule {schedule.delays} gives {len(schedule.delays)} delays for {n} active arms")
        return schedule

    # ------------------------------------------------------------------------------------------ steps
    def step_intervals(self, schedule: RoundSchedule, t: int) -> int:
        """Intervals of moving step ``t``: the most ``intervals`` of its arms' moving phases [-]."""
        return max(int(self.config.intervals[MOVING_PHASES.index(p)]) for p in schedule.phases(t) if p in MOVING_PHASES)

    def step_knots(self, schedule: RoundSchedule) -> list[tuple[int, int]]:
        """(first knot, last knot) of every step; a hold step (no arm moving) has one knot (first == last)."""
        out, k = [], 0
        for t in range(schedule.n_steps):
            n = self.step_intervals(schedule, t) if schedule.moving(t) else 0
            out.append((k, k + n))
            k += n
        return out

    def hold_time(self, schedule: RoundSchedule, t: int) -> float:
        """The least duration of step ``t`` [s]: the longest hold (``close_hold`` in a grasp, ``open_hold`` in a
        place) of its arms, 0 if none holds."""
        ph = schedule.phases(t)
        return max([self.config.close_hold] * ("grasp" in ph) + [self.config.open_hold] * ("place" in ph) + [0.0])

    def waypoint_knots(self, schedule: RoundSchedule, j: int) -> dict[str, int]:
        """The knot of each waypoint (:data:`WAYPOINTS`) of the ``j``-th active arm."""
        sk = self.step_knots(schedule)
        first = {"start": ("approach", 0), "pregrasp": ("approach", 1), "grasp": ("descend", 1),
                 "lift": ("lift", 1), "drop": ("transfer", 1), "end": ("retreat", 1)}
        return {w: sk[schedule.step_of(j, ph)][e] for w, (ph, e) in first.items()}

    def still_knots(self, schedule: RoundSchedule, j: int) -> dict[str, tuple[list[int], str]]:
        """Knots at which the ``j``-th active arm stands still outside its waypoints, by what it does there:
        ``before`` (waiting at ``start``), ``grasp`` and ``place`` (holding while other arms move: at ``grasp``
        and ``drop``), ``after`` (at ``end``); each (knots, waypoint). Empty in a simultaneous round."""
        sk = self.step_knots(schedule)
        wk = self.waypoint_knots(schedule, j)
        nk = sk[-1][1] + 1
        out = {"before": (list(range(0, wk["start"])), "start")}
        for ph, wp in (("grasp", "grasp"), ("place", "drop")):
            k0, k1 = sk[schedule.step_of(j, ph)]
            out[ph] = (list(range(k0 + 1, k1 + 1)), wp)
        out["after"] = (list(range(wk["end"] + 1, nk)), "end")
        return {k: v for k, v in out.items() if v[0]}

    def _base_rotations(self, arms: Sequence[int]) -> np.ndarray:
        """Per arm, ``R_world_base(arm) R_world_base(0)^T`` (9 values, row-major): the TCP displacement of arm
        ``arm`` is this rotation of arm 0's at the same joint values (every arm is the same robot)."""
        R0 = self.workcell.arm(0).T_world_base.rotation
        return np.concatenate([(self.workcell.arm(a).T_world_base.rotation @ R0.T).reshape(-1) for a in arms])

    def _base_offsets(self, arms: Sequence[int]) -> np.ndarray:
        """Per arm, ``b(arm) - R b(0)`` (3 values; ``b`` the base positions [m], ``R`` the rotation of
        :meth:`_base_rotations`): a point of arm 0's chain at ``p`` is at ``R p + offset`` on arm ``arm``."""
        w = self.workcell
        R0, b0 = w.arm(0).T_world_base.rotation, w.arm(0).T_world_base.translation
        out = []
        for a in arms:
            R = w.arm(a).T_world_base.rotation @ R0.T
            out.append(w.arm(a).T_world_base.translation - R @ b0)
        return np.concatenate(out)

    def parameters(self, waypoints: RoundWaypoints, knots: np.ndarray | None = None, q_rest=None,
                   margins: dict | None = None, schedule: RoundSchedule | None = None) -> np.ndarray:
        """The program's parameter vector: the waypoints (:data:`WAYPOINTS` order), each arm's base rotation and
        offset relative to arm 0's, then (with ``collisions``) the idle arms' sphere centres at ``q_rest`` (full
        configuration [rad], home by default) and the collision slots chosen at ``knots`` ((knots, dof)
        [rad], the warm start's by default; :meth:`select_slots`); ``schedule``: the program's steps."""
        prog = self.program(waypoints.arms, schedule)
        base = np.concatenate([waypoints.stacked(), self._base_rotations(waypoints.arms),
                               self._base_offsets(waypoints.arms)])
        if not prog.slots and prog.obstacles.stop == prog.obstacles.start:
            return base
        p = np.zeros(prog.p.shape[0])
        p[:base.shape[0]] = base
        if knots is None:
            guess, _ = self.rest_to_rest_guess(waypoints, schedule)
            knots = guess[:prog.knots * 7 * len(waypoints.arms)].reshape(prog.knots, -1)
        self.select_slots(prog, p, waypoints.arms, knots, q_rest, margins)
        return p

    # ------------------------------------------------------------------------------------------ collisions
    def gated_pairs(self, a: int, b: int) -> list[tuple[int, int]]:
        """``spheres().arm_arm_pairs(a, b, gate)``, computed once."""
        key = ("pairs", a, b)
        if key not in self._gating:
            self._gating[key] = self.spheres().arm_arm_pairs(a, b, self.config.gate)
        return self._gating[key]

    def gated_items(self, a: int) -> list[tuple[int, str]]:
        """``spheres().env_items(a, gate)``, computed once."""
        key = ("env", a)
        if key not in self._gating:
            self._gating[key] = self.spheres().env_items(a, self.config.gate)
        return self._gating[key]

    def spheres(self):
        """The sphere model of the cell (:func:`~lgp_binpick.motion.spheres.fit_sphere_model`), checked to give
        every arm the spheres of arm 0 in the same order (the program places arm 0's on every arm)."""
        from lgp_binpick.motion.spheres import fit_sphere_model

        if "spheres" in self._gating:
            return self._gating["spheres"]
        sm = fit_sphere_model(self.workcell)
        t0 = [sm.spheres[i] for i in sm.arm_spheres(0)]

        # the spheres on the joints must agree (the base's, fixed in the world, are each arm's own: parameters)
        for k in range(1, self.workcell.n_arms):
            tk = [sm.spheres[i] for i in sm.arm_spheres(k)]
            if len(tk) != len(t0) or any(a.link != b.link or bool(a.joint_id) != bool(b.joint_id) or (a.joint_id and (
                    abs(a.radius - b.radius) > 1e-4 or np.abs(a.center - b.center).max() > 1e-4))
                    for a, b in zip(t0, tk, strict=True)):
                raise InvalidInputError(f"arm {k} of {self.workcell.name} has other collision spheres than arm 0; the round "
                                        "optimiser places arm 0's on every arm")
        self._gating["spheres"] = sm
        return sm

    def collision_knots(self, schedule: RoundSchedule | None = None) -> list[int]:
        """The knots with collision rows: the interior knots of the steps in which some arm is in a phase of
        :data:`COLLISION_PHASES` (the waypoints are fixed and checked by the plan that gave them); ``schedule``
        default: simultaneous."""
        sch = schedule or RoundSchedule((0,))
        out = []
        for t, (k0, k1) in enumerate(self.step_knots(sch)):
            if any(p in COLLISION_PHASES for p in sch.phases(t)):
                out += list(range(k0 + 1, k1))
        return out

    def _pairs(self, arms: Sequence[int]) -> tuple[list, list]:
        """(pairs of arms that get slots: (a, b) with b active or idle, and the idle arms) of a round of ``arms``."""
        arms = tuple(arms)
        idle = [k for k in range(self.workcell.n_arms) if k not in arms]
        return [(a, b) for i, a in enumerate(arms) for b in list(arms[i + 1:]) + idle], idle

    def sphere_distances(self, arms: Sequence[int], knots: np.ndarray, q_rest=None) -> tuple[dict, dict]:
        """Distances [m] of every gated sphere pair at every knot of ``knots`` ((K, dof) [rad]): ``arm_arm[(a,
        b)]`` (K, n_pairs) for ``spheres().arm_arm_pairs(a, b, gate)`` and ``env[a]`` (K, n_items) for
        ``env_items(a, gate)``; the idle arms at ``q_rest`` (home by default)."""
        from lgp_binpick.motion.spheres import env_distances, pair_distances

        w, sm = self.workcell, self.spheres()
        q_full = w.q_home if q_rest is None else np.asarray(q_rest, float)
        key = (tuple(arms), np.asarray(knots, float).tobytes(), q_full.tobytes())
        if self._gating.get("memo", (None,))[0] == key:  # the margins and the selection ask for the same knots
            return self._gating["memo"][1]
        C = np.array([sm.centers(w, w.compose(q, arms, q_full)) for q in knots])
        pairs, _ = self._pairs(arms)
        arm_arm = {(a, b): pair_distances(sm, C, self.gated_pairs(a, b)) for a, b in pairs}
        env = {a: env_distances(sm, C, self.gated_items(a)) for a in arms}
        self._gating["memo"] = (key, (arm_arm, env))
        return arm_arm, env

    def select_slots(self, prog: RoundProgram, p: np.ndarray, arms: Sequence[int], knots: np.ndarray, q_rest=None,
                     margins: dict | None = None) -> dict:
        """Fill ``p``'s idle-arm centres and collision slots: at each collision knot, the ``arm_slots`` closest
        gated sphere pairs of each pair of arms and the ``env_slots`` closest sphere-environment items of each
        arm (over the knot and its neighbours, closer than ``activation``), each demanding its margin
        (``margins``: the demanded margin per pair and item, from :meth:`demanded_margins`; the config's by
        default). Returns the selection ``{(kind, knot, a, b): [pair indices]}``."""
        from lgp_binpick.motion.spheres import (
            arm_slot_values,
            closest_slots,
            env_slot_values,
            knot_neighbour_min,
        )

        w, sm, cfg = self.workcell, self.spheres(), self.config
        arms = tuple(arms)
        q_full = w.q_home if q_rest is None else np.asarray(q_rest, float)
        _, idle = self._pairs(arms)
        if idle:
            C = sm.centers(w, q_full)
            p[prog.obstacles] = np.concatenate([C[sm.arm_spheres(o)].reshape(-1) for o in idle])
        if prog.fixed.stop > prog.fixed.start:
            p[prog.fixed] = np.concatenate([sm.spheres[i].center for a in arms for i in sm.arm_spheres(a)
                                            if not sm.spheres[i].joint_id])
        arm_arm, env = self.sphere_distances(arms, knots, q_full)
        margins = margins or self.demanded_margins(arms, knots, q_full)

        ns = len(sm.arm_spheres(0))
        local = {k: {i: j for j, i in enumerate(sm.arm_spheres(k))} for k in range(w.n_arms)}
        rad = np.array([x.radius for x in sm.spheres])
        chosen: dict = {}
        M_aa = {key: knot_neighbour_min(D) for key, D in arm_arm.items()}
        M_env = {a: knot_neighbour_min(D) for a, D in env.items()}
        by: dict = {}
        for kind, kk, j, b, sl in prog.slots:
            by.setdefault((kind, kk, j, b), []).append(sl)
        for (kind, kk, j, b), sls in by.items():
            a = arms[j]
            if kind == "arms":
                other = arms[b] if isinstance(b, int) and b >= 0 else idle[-b - 1]
                key = (a, other)
                pr = self.gated_pairs(a, other)
                order = closest_slots(M_aa[key][kk], len(sls), cfg.activation) if pr else []
                chosen[(kind, kk, a, other)] = order
                for si, sl in enumerate(sls):
                    if si < len(order):
                        i, jj = pr[order[si]]
                        p[sl] = arm_slot_values(ns, ns, (local[a][i], local[other][jj]), rad[i] + rad[jj],
                                                margins["arms"][key][kk, order[si]])
                    else:
                        p[sl] = arm_slot_values(ns, ns)
            else:
                items = self.gated_items(a)
                order = closest_slots(M_env[a][kk], len(sls), cfg.activation) if items else []
                chosen[(kind, kk, a, None)] = order
                for si, sl in enumerate(sls):
                    if si < len(order):
                        i, e = items[order[si]]
                        p[sl] = env_slot_values(sm, ns, local[a][i], i, e, margins["env"][a][kk, order[si]])
                    else:
                        p[sl] = env_slot_values(sm, ns)
        return chosen

    def demanded_margins(self, arms: Sequence[int], knots: np.ndarray, q_rest=None) -> dict:
        """Per pair and item, per knot, the distance a slot demands [m]: the config's margin, or the sphere
        distance at ``knots`` (the warm start, checked on the exact meshes) less 1 mm where that is smaller."""
        cfg = self.config
        arm_arm, env = self.sphere_distances(arms, knots, q_rest)
        return {"arms": {k: np.minimum(cfg.margin_arms, D - 1e-3) for k, D in arm_arm.items()},
                "env": {a: np.minimum(cfg.margin_env, D - 1e-3) for a, D in env.items()}}

    def unselected_too_close(self, arms: Sequence[int], knots: np.ndarray, q_rest, margins: dict,
                             schedule: RoundSchedule | None = None) -> float:
        """Smallest (sphere distance - demanded margin) [m] over every gated pair at the collision knots of
        ``knots`` (negative: a pair without a slot came too close)."""
        arm_arm, env = self.sphere_distances(arms, knots, q_rest)
        ck = self.collision_knots(schedule)
        worst = np.inf
        for key, D in arm_arm.items():
            if D.size:
                worst = min(worst, float((D - margins["arms"][key])[ck].min()))
        for a, D in env.items():
            if D.size:
                worst = min(worst, float((D - margins["env"][a])[ck].min()))
        return worst

    def _build(self, n: int, schedule: RoundSchedule | None = None) -> RoundProgram:
        t0 = time.perf_counter()
        cfg = self.config
        if n > self.workcell.n_arms:
            raise InvalidInputError(f"a round of {n} arms in cell {self.workcell.name} of {self.workcell.n_arms} arms")
        sch = self._schedule(n, schedule)
        dof = 7 * n
        moving = sch.moving_steps
        sk = self.step_knots(sch)
        N = [sk[t][1] - sk[t][0] for t in moving]  # intervals per moving step
        nk = sum(N) + 1
        Q = cs.SX.sym("q", dof, nk)
        V = cs.SX.sym("v", dof, nk)
        A = cs.SX.sym("a", dof, nk - 1)
        T = cs.SX.sym("T", len(N))
        n_base = dof * len(WAYPOINTS) + 12 * n
        slots: list = []
        obstacles = slice(n_base, n_base)
        if cfg.collisions:
            sm = self.spheres()
            ns = len(sm.arm_spheres(0))
            n_idle = self.workcell.n_arms - n
            obstacles = slice(n_base, n_base + 3 * ns * n_idle)
            fixed = [t for t, i in enumerate(sm.arm_spheres(0)) if not sm.spheres[i].joint_id]
            fixed_at = slice(obstacles.stop, obstacles.stop + 3 * len(fixed) * n)
            off = fixed_at.stop
            from lgp_binpick.motion.spheres import arm_slot_size, env_slot_size

            for kk in self.collision_knots(sch):
                for j in range(n):
                    for b in list(range(j + 1, n)) + [-(o + 1) for o in range(n_idle)]:
                        for _ in range(int(cfg.arm_slots)):
                            slots.append(("arms", kk, j, b, slice(off, off + arm_slot_size(ns, ns))))
                            off += arm_slot_size(ns, ns)
                    for _ in range(int(cfg.env_slots)):
                        slots.append(("env", kk, j, None, slice(off, off + env_slot_size(ns))))
                        off += env_slot_size(ns)
            n_p = off
        else:
            n_p = n_base
        P = cs.SX.sym("p", n_p)
        wp = {name: P[i * dof:(i + 1) * dof] for i, name in enumerate(WAYPOINTS)}
        rot = [cs.reshape(P[dof * len(WAYPOINTS) + 9 * j: dof * len(WAYPOINTS) + 9 * (j + 1)], 3, 3).T for j in range(n)]
        shift = [P[dof * len(WAYPOINTS) + 9 * n + 3 * j: dof * len(WAYPOINTS) + 9 * n + 3 * (j + 1)] for j in range(n)]
        arm_slots = [f"s{j}" for j in range(n)]  # the j-th active arm (a0 ... in the result's message)

        def slots_name(j: int) -> str:
            return arm_slots[j]
        amax = self.workcell.acceleration_limit[self.workcell.arm_indices(range(n))]
        g, lbg, ubg, names = [], [], [], []

        def add(name: str, expr, lo, hi):
            expr = cs.vec(expr)
            m = expr.shape[0]
            start = sum(int(e.shape[0]) for e in g)
            g.append(expr)
            lbg.append(np.broadcast_to(lo, (m,)).astype(float))
            ubg.append(np.broadcast_to(hi, (m,)).astype(float))
            names.append((name, slice(start, start + m)))

        f = cs.sum1(T)
        for p, t in enumerate(moving):
            k0, k1 = sk[t]
            h = T[p] / N[p]
            # the arms that move in the step (a still arm's knots are fixed by its still rows, its accelerations
            # by their bounds: with its dynamics rows too the program would be overconstrained)
            mv = [j for j, ph in enumerate(sch.phases(t)) if ph in MOVING_PHASES]
            r = slice(None) if len(mv) == n else np.concatenate([np.arange(7 * j, 7 * j + 7) for j in mv]).tolist()
            dq, dv = [], []
            for i in range(k0, k1):
                dq.append((Q[:, i + 1] - Q[:, i] - h * V[:, i] - 0.5 * h * h * A[:, i])[r])
                dv.append((V[:, i + 1] - V[:, i] - h * A[:, i])[r])
                f += cfg.smoothness * h * cs.sumsqr(A[:, i] / amax)
            step = sch.name(t) if not sch.staggered else f"step{t}/{sch.name(t)}"
            add(f"round/dynamics/{step}", cs.vertcat(*dq, *dv), 0.0, 0.0)
        # waypoints at each arm's phase boundaries (start, then the end of every moving phase)
        at = [self.waypoint_knots(sch, j) for j in range(n)]
        for name in WAYPOINTS:
            for j, arm in enumerate(arm_slots):
                rows = slice(7 * j, 7 * j + 7)
                k = at[j][name]
                add(f"round/{arm}/{name}", Q[rows, k] - wp[name][rows], 0.0, 0.0)
                if name in REST_AT:
                    add(f"round/{arm}/rest/{name}", V[rows, k], 0.0, 0.0)
        # a staggered round: each arm still outside its own phases and while it holds as other arms move
        for j, arm in enumerate(arm_slots):
            rows = slice(7 * j, 7 * j + 7)
            for what, (ks, name) in self.still_knots(sch, j).items():
                add(f"round/{arm}/still/{what}", cs.vertcat(*[Q[rows, k] - wp[name][rows] for k in ks],
                                                            *[V[rows, k] for k in ks]), 0.0, 0.0)
        # vertical descend and lift: the TCP within tolerance of the grasp's vertical line
        kin = self._kinematics()
        tol = cfg.vertical_tolerance
        for phase in VERTICAL_PHASES:
            for j, arm in enumerate(arm_slots):
                t = sch.step_of(j, phase)
                k0, k1 = sk[t]
                rows = slice(7 * j, 7 * j + 7)
                _, p_g = kin.tcp(wp["grasp"][rows], 0)
                h = T[moving.index(t)] / N[moving.index(t)]
                # the interior knots and every interval's midpoint (the parabola between knots)
                qs = [Q[rows, i] for i in range(k0 + 1, k1)]
                qs += [Q[rows, i] + 0.5 * h * V[rows, i] + 0.125 * h * h * A[rows, i] for i in range(k0, k1)]
                # arm 0's kinematics turned by the arm's base rotation (relative to arm 0's); the lift's line
                # runs through the TCP at the grasp and at the lift waypoint (skeleton.lift_displacement): the
                # deviation is the TCP's horizontal distance from the line at the TCP's height
                es = [cs.mtimes(rot[j], kin.tcp(q, 0)[1] - p_g) for q in qs]
                if phase == "lift" and self.workcell.spec.gripper.lift_shift > 0.0:
                    line = cs.mtimes(rot[j], kin.tcp(wp["lift"][rows], 0)[1] - p_g)
                    dev = [e[:2] - e[2] / line[2] * line[:2] for e in es]
                else:
                    dev = [e[:2] for e in es]
                if dev:
                    add(f"round/{arm}/vertical/{phase}", cs.vertcat(*dev), -tol, tol)
        # collision rows: per collision knot, slots whose sphere pair is a parameter (chosen per solve)
        if cfg.collisions:
            from lgp_binpick.motion.spheres import arm_slot_distance, env_slot_distance

            idx0 = sm.arm_spheres(0)
            joints = [sm.spheres[i].joint_id for i in idx0]
            centres = [sm.spheres[i].center for i in idx0]
            cen: dict = {}

            def centres_of(kk: int, j: int):  # 3 x ns: arm 0's spheres placed on the j-th active arm
                if (kk, j) not in cen:
                    c0 = cs.horzcat(*kin.points(Q[7 * j:7 * j + 7, kk], 0, joints, centres))
                    c = cs.mtimes(rot[j], c0) + cs.repmat(shift[j], 1, ns)
                    # the base's spheres (fixed in the world) at the arm's own centres, parameters
                    cols = [c[:, t] for t in range(ns)]
                    for m, t in enumerate(fixed):
                        s0 = fixed_at.start + 3 * (len(fixed) * j + m)
                        cols[t] = P[s0:s0 + 3]
                    cen[(kk, j)] = cs.horzcat(*cols)
                return cen[(kk, j)]

            obst = [cs.reshape(P[obstacles.start + 3 * ns * o: obstacles.start + 3 * ns * (o + 1)], 3, ns)
                    for o in range(self.workcell.n_arms - n)]
            rows: dict = {}
            for kind, kk, j, b, sl in slots:
                if kind == "arms":
                    cb = centres_of(kk, b) if b >= 0 else obst[-b - 1]
                    d = arm_slot_distance(centres_of(kk, j), cb, P[sl], ns, ns)
                    name = f"round/collision/{slots_name(j)}-{slots_name(b) if b >= 0 else f'idle{-b - 1}'}"
                else:
                    d = env_slot_distance(centres_of(kk, j), P[sl], ns)
                    name = f"round/collision/{slots_name(j)}-env"
                rows.setdefault(name, []).append(d)
            for name, ds in rows.items():
                add(name, cs.vertcat(*ds), 0.0, np.inf)
        x = cs.vertcat(cs.vec(Q), cs.vec(V), cs.vec(A), T)
        G = cs.vertcat(*g)
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                "ipopt.max_iter": int(cfg.max_iter), "ipopt.hessian_approximation": cfg.hessian,
                "ipopt.tol": 1e-6, "ipopt.acceptable_iter": 0, "expand": True}
        if cfg.collisions and cfg.hessian == "exact":
            # the Lagrangian's Hessian without the collision rows' curvature (they enter linearised, as in
            # TrajectoryOptimizer): their rows carry every sphere's forward kinematics
            lam_f = cs.SX.sym("lam_f")
            lam_g = cs.SX.sym("lam_g", G.shape[0])
            keep = np.ones(G.shape[0])
            for name, sl in names:
                if name.startswith("round/collision/"):
                    keep[sl] = 0.0
            lag = lam_f * f + cs.dot(lam_g * cs.DM(keep), G)
            H = cs.triu(cs.hessian(lag, x)[0])
            opts["hess_lag"] = cs.Function("nlp_hess_l", [x, P, lam_f, lam_g], [H],
                                           ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        tag = "" if not sch.staggered else "_d" + "_".join(str(d) for d in sch.delays)
        solver = cs.nlpsol(f"round_{n}arms{tag}", "ipopt", {"x": x, "p": P, "f": f, "g": G}, opts)
        prog = RoundProgram(n, solver, x, P, f, G, np.concatenate(lbg), np.concatenate(ubg), names,
                            (time.perf_counter() - t0) * 1e3, nk, slots, obstacles,
                            fixed_at if cfg.collisions else slice(0, 0), sch)
        log.info("round program of %d arms, delays %s, built in %.0f ms (%d variables, %d constraints)", n,
                 sch.delays, prog.build_ms, x.shape[0], G.shape[0])
        return prog

    # ------------------------------------------------------------------------------------------ solve
    def phase_scale(self, phase: str) -> float:
        """The fraction of the limits a moving phase may use: its ``phase_scales`` entry, times ``carry_scale``
        in the carrying phases."""
        s = self.config.phase_scales[MOVING_PHASES.index(phase)]
        return s * (self.config.carry_scale if phase in CARRY_PHASES else 1.0)

    def _limits(self, schedule: RoundSchedule) -> tuple[np.ndarray, np.ndarray]:
        """Per knot (nk, arms) and interval (nk - 1, arms) scale of each active arm's velocity and acceleration
        limits: its phase's (:meth:`phase_scale`), a knot between two intervals the smaller of their two,
        ``grip_edge_scale`` next to its gripper events; 0 for the acceleration where the arm stands still
        (its velocity there is held at 0 by its still rows)."""
        cfg = self.config
        n = len(schedule.delays)
        sk = self.step_knots(schedule)
        sc = np.ones((sk[-1][1], n))
        still = np.zeros(sc.shape, bool)
        for t in schedule.moving_steps:
            k0, k1 = sk[t]
            for j, phase in enumerate(schedule.phases(t)):
                sc[k0:k1, j] = self.phase_scale(phase) if phase in MOVING_PHASES else 1.0
                still[k0:k1, j] = phase not in MOVING_PHASES
        # a knot between two phases takes the smaller of the two scales
        vk = np.ones((sc.shape[0] + 1, n))
        vk[:-1] = sc
        vk[1:] = np.minimum(vk[1:], sc)
        vk[-1] = sc[-1]
        as_ = np.where(still, 0.0, sc)
        for j in range(n):
            as_[sk[schedule.step_of(j, "descend")][1] - 1, j] *= cfg.grip_edge_scale
            as_[sk[schedule.step_of(j, "lift")][0], j] *= cfg.grip_edge_scale
            as_[sk[schedule.step_of(j, "transfer")][1] - 1, j] *= cfg.grip_edge_scale
            t_end = sk[schedule.step_of(j, "transfer")][1]
            as_[t_end - int(cfg.drop_edge_intervals): t_end, j] *= cfg.drop_edge_scale
        return vk, as_

    def rest_to_rest_guess(self, wps: RoundWaypoints, schedule: RoundSchedule | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The warm start: in every moving step, each arm's state-to-state move a straight min-jerk motion at
        its phase's limits (the linear plan's shape, at full speed), the step as long as its slowest arm's (and
        its holds); returns (x0, moving step durations [s])."""
        cfg = self.config
        w = self.workcell
        sch = self._schedule(len(wps.arms), schedule)
        idx = w.arm_indices(wps.arms)
        vmax = w.velocity_limit[idx] * cfg.velocity_scale
        amax = w.acceleration_limit[idx] * cfg.acceleration_scale
        qs, vs, as_, Ts = [], [], [], []
        states = [wps.states(j) for j in range(len(wps.arms))]
        sk = self.step_knots(sch)
        for p, t in enumerate(sch.moving_steps):
            n = sk[t][1] - sk[t][0]
            ph = sch.phases(t)
            a0 = np.concatenate([S[min(max(t - d, 0), 7)] for S, d in zip(states, sch.delays, strict=True)])
            b0 = np.concatenate([S[min(max(t + 1 - d, 0), 7)] for S, d in zip(states, sch.delays, strict=True)])
            dq = b0 - a0
            s = np.repeat([self.phase_scale(x) if x in MOVING_PHASES else 1.0 for x in ph], 7)
            Tp = float(max(np.max(1.875 * np.abs(dq) / (s * vmax)), np.max(np.sqrt(5.7735 * np.abs(dq) / (s * amax))),
                           cfg.min_phase * 2, self.hold_time(sch, t)))
            Ts.append(min(Tp, cfg.max_phase * 0.99))
            tau = np.linspace(0.0, 1.0, int(n) + 1)
            sp = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
            dsp = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / Ts[-1]
            q = a0[None] + sp[:, None] * dq[None]
            v = dsp[:, None] * dq[None]
            a = np.diff(v, axis=0) / (Ts[-1] / int(n))
            first = 0 if p == 0 else 1
            qs.append(q[first:])
            vs.append(v[first:])
            as_.append(a)
        Q, V, A = np.vstack(qs), np.vstack(vs), np.vstack(as_)
        return np.concatenate([Q.reshape(-1), V.reshape(-1), A.reshape(-1), np.asarray(Ts)]), np.asarray(Ts)

    def optimize(self, waypoints: RoundWaypoints, x0: np.ndarray | None = None,
                 rest: Sequence[str] = (), q_rest=None, position_margin: float | None = None,
                 schedule: RoundSchedule | None = None, rest_steps: Sequence[int] = ()) -> RoundOptimizeResult:
        """Solve the round NLP for ``waypoints`` in the steps of ``schedule`` (default simultaneous; warm start
        ``x0``, default :meth:`rest_to_rest_guess`); the arms not in the round stand at ``q_rest`` (full
        configuration [rad], home by default) as obstacles; ``position_margin`` [rad] overrides the config's
        (the bounds only: the program is the same).

        ``rest`` names further waypoints of :data:`WAYPOINTS` at which every arm stops (``pregrasp`` or
        ``lift``: e.g. where the caller replaces a phase by a sampled motion that starts or ends at rest), and
        ``rest_steps`` steps at whose both ends every arm stops (a step the caller replaces); the velocity bounds
        of those knots are zero."""
        bad = [r for r in rest if r not in WAYPOINTS]
        if bad:
            raise InvalidInputError(f"rest waypoints {bad} unknown; valid: {WAYPOINTS}")
        cfg = self.config
        w = self.workcell
        arms = waypoints.arms
        sch = self._schedule(len(arms), schedule)
        order = sorted(range(len(arms)), key=lambda j: (sch.delays[j], j))
        if order != list(range(len(arms))):
            # the program of the delays in increasing order, the arms permuted to match (which arm is which is
            # a parameter): one program per wave sizes, not per assignment of arms to waves
            if x0 is not None:
                raise InvalidInputError(f"a warm start x0 needs the arms in the order of their delays, got delays "
                                        f"{sch.delays}")
            res = self.optimize(self._permuted(waypoints, order), None, rest, q_rest, position_margin,
                                RoundSchedule(tuple(sch.delays[j] for j in order)), rest_steps)
            cols = np.concatenate([np.arange(7 * order[i], 7 * order[i] + 7) for i in range(len(order))])
            back = np.argsort(cols)  # the permuted trajectory's columns back in the caller's arm order
            trajs = tuple(JointTrajectory(arms, tr.t, tr.q[:, back], tr.qd[:, back], tr.qdd[:, back], tr.phases)
                          for tr in res.trajectories)
            return replace(res, arms=tuple(arms), trajectories=trajs, schedule=sch)
        bad_steps = [t for t in rest_steps if not 0 <= int(t) < sch.n_steps]
        if bad_steps:
            raise InvalidInputError(f"rest steps {bad_steps} outside the schedule's steps 0..{sch.n_steps - 1}")
        built = (len(arms), sch.delays) not in self._programs
        prog = self.program(arms, sch)
        build_ms = prog.build_ms if built else 0.0
        dof = 7 * len(arms)
        idx = w.arm_indices(arms)
        nk = prog.knots
        lay = prog.layout(dof)
        guess, T_guess = self.rest_to_rest_guess(waypoints, sch)
        x0 = guess if x0 is None else np.asarray(x0, float)
        # CasADi's vec of a (dof, nk) matrix stacks its columns, knot after knot: the (nk, dof) rows' order
        vk, ak = (np.repeat(x, 7, axis=1) for x in self._limits(sch))
        vmax = w.velocity_limit[idx] * cfg.velocity_scale
        amax = w.acceleration_limit[idx] * cfg.acceleration_scale
        # the limits moved in by the margin, but never past a waypoint (IK may put one at a limit)
        W = waypoints.stacked().reshape(len(WAYPOINTS), dof)
        margin = cfg.position_margin if position_margin is None else float(position_margin)
        lo = np.minimum(w.lower[idx] + margin, np.maximum(W.min(axis=0), w.lower[idx]))
        hi = np.maximum(w.upper[idx] - margin, np.minimum(W.max(axis=0), w.upper[idx]))
        lbx, ubx = np.empty(x0.shape[0]), np.empty(x0.shape[0])
        lbx[lay["q"]], ubx[lay["q"]] = np.tile(lo, nk), np.tile(hi, nk)
        lbx[lay["v"]] = -(vk * vmax[None]).reshape(-1)
        ubx[lay["v"]] = (vk * vmax[None]).reshape(-1)
        lbx[lay["a"]] = -(ak * amax[None]).reshape(-1)
        ubx[lay["a"]] = (ak * amax[None]).reshape(-1)
        # a step in which some arms hold while others move lasts at least the hold
        lbx[lay["T"]] = [max(cfg.min_phase, self.hold_time(sch, t)) for t in sch.moving_steps]
        ubx[lay["T"]] = cfg.max_phase
        sk = self.step_knots(sch)
        stops = [(j, self.waypoint_knots(sch, j)[name]) for name in rest for j in range(len(arms))]
        stops += [(j, k) for t in rest_steps for k in sk[int(t)] for j in range(len(arms))]
        # knots whose velocity a named row holds at 0 already (a bound too would leave that row without variables)
        held = {(j, self.waypoint_knots(sch, j)[name]) for name in REST_AT for j in range(len(arms))}
        held |= {(j, k) for j in range(len(arms)) for ks, _ in self.still_knots(sch, j).values() for k in ks}
        for j, k in sorted(set(stops) - held):
            lbx[lay["v"].start + k * dof + 7 * j: lay["v"].start + k * dof + 7 * j + 7] = 0.0
            ubx[lay["v"].start + k * dof + 7 * j: lay["v"].start + k * dof + 7 * j + 7] = 0.0
        x0 = np.clip(x0, lbx, ubx)
        t0 = time.perf_counter()
        reselections, margins, iters = 0, None, 0
        knots0 = x0[lay["q"]].reshape(nk, dof)
        if cfg.collisions:
            margins = self.demanded_margins(arms, knots0, q_rest)
        params = self.parameters(waypoints, knots0, q_rest, margins, sch)
        while True:
            sol = solve(prog.solver, x0=x0, p=params, lbx=lbx, ubx=ubx, lbg=prog.lbg, ubg=prog.ubg)
            stats = prog.solver.stats()
            iters += int(stats.get("iter_count", 0))
            x = np.asarray(sol["x"]).reshape(-1)
            if not (cfg.collisions and stats.get("success", False) and reselections < cfg.reselect):
                break
            knots = x[lay["q"]].reshape(nk, dof)
            if self.unselected_too_close(arms, knots, q_rest, margins, sch) >= -1e-4:
                break
            # a pair without a slot came too close: choose the slots again at the solution and re-solve from it
            reselections += 1
            params = self.parameters(waypoints, knots, q_rest, margins, sch)
            x0 = x
        solve_ms = (time.perf_counter() - t0) * 1e3
        gv = np.asarray(sol["g"]).reshape(-1)
        viol = np.maximum(prog.lbg - gv, 0.0) + np.maximum(gv - prog.ubg, 0.0)
        worst = ("", 0.0)
        for name, sl in prog.constraints:
            v = float(viol[sl].max()) if sl.stop > sl.start else 0.0
            if v > worst[1]:
                worst = (name, v)
        if worst[0]:  # the slot's arm: s1 -> a<arm>
            parts = worst[0].split("/")
            if len(parts) > 1 and parts[1].startswith("s") and parts[1][1:].isdigit():
                parts[1] = f"a{arms[int(parts[1][1:])]}"
            worst = ("/".join(parts), worst[1])
        bviol = float(np.max(np.maximum(lbx - x, 0.0) + np.maximum(x - ubx, 0.0)))
        if bviol > worst[1]:
            worst = ("round/bounds", bviol)
        converged = bool(stats.get("success", False))
        gap = np.inf
        if cfg.collisions:
            gap = self.unselected_too_close(arms, x[lay["q"]].reshape(nk, dof), q_rest, margins, sch)
            if converged and gap < -1e-4 and -gap > worst[1]:
                worst = ("round/collision/unselected", -gap)
        timings = {"build": build_ms, "solve": solve_ms}
        ok_constraints = worst[1] <= cfg.constraint_tolerance
        durations = tuple(float(t) for t in x[lay["T"]])
        if not (converged and ok_constraints):
            status = RoundStatus.SOLVER_FAILED if not converged else RoundStatus.CONSTRAINT_VIOLATED
            log.info("round of arms %s: %s (%s), worst constraint %s %.2e", arms, status, stats.get("return_status"),
                     *worst)
            return RoundOptimizeResult(False, status, tuple(arms), tuple(float(t) for t in T_guess),
                                       solver_status=str(stats.get("return_status", "")),
                                       iterations=iters, violated=worst, timings_ms=timings,
                                       reselections=reselections, sphere_gap=float(gap), schedule=sch)
        Q = x[lay["q"]].reshape(nk, dof)
        V = x[lay["v"]].reshape(nk, dof)
        A = x[lay["a"]].reshape(nk - 1, dof)
        trajs = []
        for p, t in enumerate(sch.moving_steps):
            k0, k1 = sk[t]
            trajs.append(self._sample_phase(arms, Q[k0:k1 + 1], V[k0:k1 + 1], A[k0:k1], durations[p] / (k1 - k0)))
        holds = sum(self.hold_time(sch, t) for t in range(sch.n_steps) if not sch.moving(t))
        total = float(sum(durations) + holds)
        return RoundOptimizeResult(True, RoundStatus.SUCCESS, tuple(arms), durations, tuple(trajs), total,
                                   str(stats.get("return_status", "")), iters, worst, timings, reselections, float(gap),
                                   sch)

    @staticmethod
    def _permuted(wps: RoundWaypoints, order: Sequence[int]) -> RoundWaypoints:
        """``wps`` with the arms in ``order`` (indices into ``wps.arms``)."""
        cols = np.concatenate([np.arange(7 * j, 7 * j + 7) for j in order])
        return RoundWaypoints(tuple(wps.arms[j] for j in order), *[getattr(wps, n)[cols] for n in WAYPOINTS])

    def _sample_phase(self, arms, Q, V, A, h: float) -> JointTrajectory:
        """The exact piecewise-quadratic motion of one phase, sampled every ~``sample_dt`` [s] (each interval
        split evenly; the knots are samples)."""
        m = max(1, int(np.ceil(h / self.config.sample_dt - 1e-9)))
        ts, qs, vs, as_ = [], [], [], []
        for i in range(A.shape[0]):
            for j in range(m):
                tau = h * j / m
                ts.append(h * i + tau)
                qs.append(Q[i] + tau * V[i] + 0.5 * tau * tau * A[i])
                vs.append(V[i] + tau * A[i])
                as_.append(A[i])
        ts.append(h * A.shape[0])
        qs.append(Q[-1])
        vs.append(V[-1])
        as_.append(A[-1])
        return JointTrajectory(tuple(arms), np.asarray(ts), np.asarray(qs), np.asarray(vs), np.asarray(as_))

    def sample(self, result: RoundOptimizeResult, t: float) -> np.ndarray:
        """Positions of the arms at time ``t`` [s] into the concatenated moving phases of ``result``."""
        for tr in result.trajectories:
            if t <= tr.duration:
                return tr.sample(t)[0]
            t -= tr.duration
        return result.trajectories[-1].q[-1]
