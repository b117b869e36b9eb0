"""Executing trajectories and pick rounds in MuJoCo, and measuring what happened.

The :class:`Executor` owns a :class:`~lgp_binpick.sim.scene.Scene` and keeps its state from call to call
(the bin-clearing loop executes round after round in the same physics). It

- **tracks** a timed :class:`~lgp_binpick.types.JointTrajectory` of any set of arms: every step the arm
  joints get ``ctrl_pos = q_des(t)``, ``ctrl_vel = qd_des(t)`` (PD with velocity feed-forward, see
  :mod:`~lgp_binpick.sim.scene`) and, optionally, the acceleration feed-forward ``M(q) qdd_des(t)`` in
  ``qfrc_applied``; the other arms hold their last command;
- **runs** a :class:`~lgp_binpick.types.RoundPlan`: segment by segment, applying each segment's gripper
  commands at its start (a segment that moves a gripper lasts at least ``gripper_time``);
- **measures**: per arm, whether its object was lifted (it rose ``lift_threshold`` [m] while touching
  both fingers) and released in the arm's drop zone (it rests there, untouched by the fingers, after the
  round); the tracking error; every contact between two arms or between an arm and the table or the bin
  walls, as :class:`Contact` events with times and bodies; and the fate of every object (in the bin,
  picked = in a drop zone, elsewhere), whose counts always add up to the number of objects;
- **defers** the release judgement on request (``execute(..., defer_release=True)``): the round ends with its
  last segment, its outcome is *pending*, and the release is judged after ``settle_time`` of simulated time,
  during the next round's steps (:attr:`RoundResult.judged`) or in :meth:`Executor.settle_pending`, exactly
  as the settle would have judged it if nothing else moved.

Bad input raises before the first step (:class:`~lgp_binpick.errors.InvalidInputError`,
:class:`~lgp_binpick.errors.JointLimitError`); an unstable simulation raises
:class:`~lgp_binpick.errors.SimulationError` naming the step and body. Everything else, including a failed
pick, is a result.
"""

from __future__ import annotations

import enum
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import mujoco
import numpy as np

from lgp_binpick.errors import InvalidInputError, JointLimitError, SimulationError
from lgp_binpick.sim.scene import Scene, SceneConfig, arm_velocity_limits, scene_from_problem
from lgp_binpick.types import SET_DOWN_PHASES, JointTrajectory, RoundPlan

log = logging.getLogger(__name__)

#: contacts of the same body pair less than this far apart in time are one collision [s].
_MERGE_GAP = 0.05

_BAD_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_CONTACTFULL,
    mujoco.mjtWarning.mjWARN_CNSTRFULL,
    mujoco.mjtWarning.mjWARN_INERTIA,
)


def check_state(scene: Scene, step: int) -> None:
    """Raise :class:`SimulationError` naming the step and body if the state is NaN or MuJoCo warned.

    Args:
        scene: the scene after ``step`` steps.
        step: step counter (for the message).
    """
    m, d = scene.model, scene.data
    for w in _BAD_WARNINGS:
        if d.warning[w].number > 0:
            idx = int(d.warning[w].lastinfo)
            body = (
                _dof_body(m, idx)
                if w in (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQVEL)
                else ""
            )
            d.warning[w].number = 0
            raise SimulationError(
                f"unstable simulation at step {step} (t = {d.time:.3f} s): MuJoCo warning {w.name} (info {idx}){body}"
            )
    bad = ~np.isfinite(d.qvel) | ~np.isfinite(d.qacc)
    if bad.any() or not np.all(np.isfinite(d.qpos)):
        dof = int(np.flatnonzero(bad)[0]) if bad.any() else 0
        raise SimulationError(
            f"unstable simulation at step {step} (t = {d.time:.3f} s): NaN state{_dof_body(m, dof)}"
        )


def _dof_body(m: mujoco.MjModel, dof: int) -> str:
    if 0 <= dof < m.nv:
        return f" at body {m.body(int(m.dof_bodyid[dof])).name!r}"
    return ""


# ----------------------------------------------------------------------------------------- results


@dataclass(frozen=True)
class ExecutorConfig:
    """Settings of the :class:`Executor`.

    Attributes:
        acceleration_feedforward: add ``M(q) qdd_des`` to the PD torques.
        start_tolerance: largest distance between a trajectory's first state and the arms' state [rad].
        limit_tolerance: allowed excursion beyond the joint position limits [rad].
        velocity_scale: trajectory velocities may reach this times the URDF velocity limits [-].
        gripper_time: least duration of a segment that moves a gripper [s] (held still if shorter): the
            fingers touch an object 0.146-0.152 s after a close command (the five stand-ins, seeds 0-7,
            :func:`lgp_binpick.sim.gripper_timing.grip_survey`); 0.2 s.
        lift_threshold: rise of an object that counts as lifted [m].
        settle_time: simulated time after a round before the release is judged [s].
        release_still: with ``execute(..., defer_release=True)``, the time the arms hold still after the last
            segment before the round ends and the next may start [s] (part of the settle: the release is
            still judged ``settle_time`` after the last segment). 0.3 s, measured (``bench throughput``'s
            episodes, ``panda_dual``, ``centred`` seeds 0-5, the round planner, docs/loop.md): leaving at once
            after the round planner's 0.3 s open hold, the releasing arm's fingers touched a released object
            still leaning on them in 3 rounds (an adjustable wrench dragged out of its tray in one); after
            0.2 s still in 1 (a knife, delivered); after 0.3 s in none.
        check_every: steps between stability and lift checks.
        frame_every: seconds between recorded frames (None: only key frames at segment ends, if asked).
        open_speed: rate [m/s] at which an opening command moves each finger's set point to the new
            opening, as the Panda hand's ``move(width, speed)``, from where the grip's squeeze stops being
            force-limited (or from the set point before, if higher); None: a step, as before. A step
            turns the grip's force from squeezing to opening within one time step, and the pads'
            contacts, compressed by the grip, throw a light object out of the opening hand (the YCB large
            clamp at 2 m/s, out of its tray and off the table). Closing stays a step (the force-limited
            squeeze).
    """

    acceleration_feedforward: bool = True
    start_tolerance: float = 0.05
    limit_tolerance: float = 1e-6
    velocity_scale: float = 1.0
    gripper_time: float = 0.2
    lift_threshold: float = 0.03
    settle_time: float = 0.6
    release_still: float = 0.3
    check_every: int = 10
    frame_every: float | None = None
    open_speed: float | None = 0.05

    def __post_init__(self):
        if self.open_speed is not None and not (np.isfinite(self.open_speed) and self.open_speed > 0):
            raise InvalidInputError(f"open_speed must be a finger speed > 0 [m/s] or None (a step), got {self.open_speed}")
        if (
            self.start_tolerance < 0
            or self.gripper_time < 0
            or self.lift_threshold <= 0
            or self.check_every < 1
            or not (np.isfinite(self.settle_time) and self.settle_time >= 0)
            or not (np.isfinite(self.release_still) and 0 <= self.release_still <= self.settle_time)
        ):
            raise InvalidInputError(f"invalid executor config {self}")


@dataclass(frozen=True)
class Contact:
    """A contact the plan must not have: two arms, an arm and the table or a bin wall, or a carried object.

    Attributes:
        kind: ``"arm_arm"``, ``"arm_env"``, ``"arm_object"`` (an arm of the round touched an object released by
            an earlier round whose release is still pending, :meth:`Executor.execute` with ``defer_release``: the object
            was still settling in its tray) or ``"carried_object"`` (an object carried by an arm of the round, lifted
            and not yet released nor lost, touched another arm, another carried object, or the table, a bin wall
            or another arm's tray; not its own arm, its own tray, the table in the phases that put it back
            (:data:`~lgp_binpick.types.SET_DOWN_PHASES`), nor an object lying in the bin; an arm whose grasp
            targets that object, as in a handover, is not "another arm"). Carried-object contacts are kept apart
            from the others (:attr:`RoundResult.carried_contacts`, not :attr:`RoundResult.collisions`): a goal that
            puts an object down or hands it over touches on purpose, and the round's status ignores them.
        body1, body2: MuJoCo body names (``a0/panda_link5``, ``a1/panda_hand``, ``world``).
        geom1, geom2: geom names (``env/table``, ``env/wall_xpos`` for the environment).
        t_start, t_end: first and last time of contact [s] (simulation time).
        max_depth: deepest penetration [m].
        phase: the plan's phase at first contact ('' outside a round).
    """

    kind: str
    body1: str
    body2: str
    geom1: str
    geom2: str
    t_start: float
    t_end: float
    max_depth: float
    phase: str = ""


class ObjectFate(enum.Enum):
    IN_BIN = "in_bin"
    PICKED = "picked"  # resting in a drop zone
    ELSEWHERE = "elsewhere"  # on the table outside bin and zones, off the table, or still in a gripper


@dataclass(frozen=True)
class ObjectCounts:
    """How many objects are where; ``in_bin + picked + elsewhere == total`` always."""

    in_bin: int
    picked: int
    elsewhere: int
    total: int


@dataclass(frozen=True)
class TrackingResult:
    """Outcome of tracking one trajectory.

    Attributes:
        success: finished without collisions.
        arms: the tracked arms.
        rms_error: RMS joint error over all tracked joints and steps [rad].
        max_error: largest joint error [rad].
        final_error: largest joint error at the end [rad].
        collisions: arm-arm and arm-environment contacts.
        sim_time: simulated duration [s]; wall_time: compute time [s].
    """

    success: bool
    arms: tuple[int, ...]
    rms_error: float
    max_error: float
    final_error: float
    collisions: tuple[Contact, ...]
    sim_time: float
    wall_time: float


@dataclass(frozen=True)
class ArmOutcome:
    """What one arm achieved in a round.

    Attributes:
        arm: arm index.
        object_id: the object it was to pick (the grasp's ``object_id``) or, without one, the object it held.
        lifted: the object rose at least ``lift_threshold`` while between both fingers.
        released_in_zone: at the end it rests in this arm's drop zone, free of the fingers.
        rms_error, max_error: tracking error of this arm's joints [rad].
        lost_phase: for an object lifted and not released in the zone, the phase of the round (the
            segment's :attr:`~lgp_binpick.types.MotionSegment.phase`) in which it last left the fingers before
            the arm's gripper was commanded open; None if it stayed between them until then (it was
            released, and then did not come to rest in the zone), and for every other outcome.
        aimed_at: the object the grasp was aimed at, as the simulator has it when the round starts: the first
            object a ray along the approach axis meets, cast from 15 cm before the grasp point to 5 cm past
            it (None: it meets the floor or a wall first, or nothing; or the plan names no grasp).
        closed_on: ids of the objects that were between both fingers at some time from the first command
            to close the gripper (narrower than before) until it was commanded open again, sorted; empty if
            none was, or it never closed.
        touched_open: ids of the objects either finger touched before the gripper was commanded to close
            (on the way down with the fingers open), sorted. Both contact sets are sampled every
            :attr:`ExecutorConfig.check_every` steps, as the lift is.
        pending: the release is not judged yet (``defer_release``): ``released_in_zone`` is False and
            ``lost_phase`` what the round saw so far; the judged outcome comes in a :class:`ReleaseJudgement`.
    """

    arm: int
    object_id: int | None
    lifted: bool
    released_in_zone: bool
    rms_error: float
    max_error: float
    lost_phase: str | None = None
    aimed_at: int | None = None
    closed_on: tuple[int, ...] = ()
    touched_open: tuple[int, ...] = ()
    pending: bool = False

    @property
    def success(self) -> bool:
        return self.lifted and self.released_in_zone and not self.pending

    @property
    def failure(self) -> str | None:
        """Why the pick failed, as the simulator saw it (None for a success), the first that applies:

        * ``lost_after_lift``: lifted, not delivered (see :attr:`lost_phase`);
        * ``closed_empty``: the fingers closed on no object;
        * ``closed_several``: they closed on two or more objects, none of which rose;
        * ``closed_other``: on one object, not the one aimed at;
        * ``slipped``: on the object aimed at (or the only one, the aim unknown), which did not rise.

        None too while the release is pending (:attr:`pending`).
        """
        if self.success or self.pending:
            return None
        if self.lifted:
            return "lost_after_lift"
        if not self.closed_on:
            return "closed_empty"
        if len(self.closed_on) > 1:
            return "closed_several"
        if self.aimed_at is not None and self.closed_on[0] != self.aimed_at:
            return "closed_other"
        return "slipped"


#: :attr:`ArmOutcome.failure` values, in their order of precedence
FAILURE_KINDS = ("lost_after_lift", "closed_empty", "closed_several", "closed_other", "slipped")


class ExecutionStatus(enum.Enum):
    """How one executed round ended in the simulator (:attr:`RoundResult.status`)."""

    SUCCESS = "success"
    PICK_FAILED = "pick_failed"  # some arm did not lift or release its object
    COLLISION = "collision"  # every pick worked but arms collided
    PENDING = "pending"  # the release is judged later (``defer_release``)


@dataclass(frozen=True)
class RoundResult:
    """Outcome of one pick round, all measured in the simulator.

    Attributes:
        success: every active arm lifted its object and released it in its zone, without collisions.
        status: see :class:`ExecutionStatus`.
        arms: per active arm, an :class:`ArmOutcome`.
        collisions: arm-arm and arm-environment contacts during the round (and ``arm_object`` ones).
        carried_contacts: the ``carried_object`` contacts during the round (:class:`Contact`): a carried object
            touching another arm, another carried object, or the world other than its tray; the round's planner
            checks did not model them.
        fates: object id -> :class:`ObjectFate` after the round.
        counts: the fates counted.
        poses: object id -> T_world_object (4, 4) after the round.
        rms_error: tracking error over all arms and segments [rad].
        sim_time: simulated duration [s] (with ``defer_release`` the segments only, no settle); wall_time:
            compute time [s].
        frames: recorded RGB frames (uint8) with their times [s], when asked for.
        index: the executor's number of this round (its :meth:`Executor.execute` calls, from 0) [-].
        judged: the releases of earlier rounds (``defer_release``) judged during this round's steps.
    """

    success: bool
    status: ExecutionStatus
    arms: tuple[ArmOutcome, ...]
    collisions: tuple[Contact, ...]
    fates: dict[int, ObjectFate]
    counts: ObjectCounts
    poses: dict[int, np.ndarray] = field(repr=False)
    rms_error: float = 0.0
    sim_time: float = 0.0
    wall_time: float = 0.0
    frames: tuple[tuple[float, np.ndarray], ...] = field(default=(), repr=False)
    index: int = 0
    judged: tuple[ReleaseJudgement, ...] = ()
    carried_contacts: tuple[Contact, ...] = ()

    @property
    def pending(self) -> bool:
        """Whether this round's release awaits judgement (``defer_release``)."""
        return self.status is ExecutionStatus.PENDING

    @property
    def n_picked(self) -> int:
        return sum(a.success for a in self.arms)

    @property
    def bin_ids(self) -> list[int]:
        """Ids of the objects still in the bin."""
        return sorted(i for i, f in self.fates.items() if f is ObjectFate.IN_BIN)


@dataclass(frozen=True)
class ReleaseJudgement:
    """The judged outcome of a round executed with ``defer_release`` (:meth:`Executor.execute`).

    Judged once the round has had ``settle_time`` [s] of simulated time after its last segment, by the same
    rules as the settle of a round that is not deferred (lifted; at rest in the arm's drop zone, free of its
    fingers), during a later round's steps or in :meth:`Executor.settle_pending`.

    Attributes:
        index: the judged round's :attr:`RoundResult.index` [-].
        success: every arm of the round lifted its object and released it in its zone (its own contacts are
            in its :class:`RoundResult`; those of a final settle in :attr:`collisions`).
        arms: per arm of the round, its judged :class:`ArmOutcome`.
        fates, counts, poses: every object's fate and pose at the judgement, as in :class:`RoundResult`.
        time: the simulation's clock at the judgement [s].
        during: the :attr:`RoundResult.index` of the round whose steps judged it; None: a final settle
            (:meth:`Executor.settle_pending`).
        collisions: contacts during the final settle that judged it (empty when a round's steps judged it:
            those are that round's contacts).
    """

    index: int
    success: bool
    arms: tuple[ArmOutcome, ...]
    fates: dict[int, ObjectFate]
    counts: ObjectCounts
    poses: dict[int, np.ndarray] = field(repr=False)
    time: float = 0.0
    during: int | None = None
    collisions: tuple[Contact, ...] = ()


@dataclass
class _PendingRelease:
    """A deferred round's state until its release is judged."""

    index: int
    rec: _Recorder
    arms: tuple[int, ...]
    targets: dict[int, int | None]
    aims: dict[int, int | None]
    due_step: int  # the step after which it is judged (the round's last step + the settle's steps)
    objects: frozenset  # the ids of the objects its arms lifted (an arm touching them is an ``arm_object`` contact)


# ----------------------------------------------------------------------------------------- executor


class _Recorder:
    """Per-step bookkeeping: errors, collisions, lifts, frames."""

    def __init__(self, ex: Executor, arms: Sequence[int], targets: dict[int, int | None], phase: str = ""):
        self.ex = ex
        self.arms = list(arms)
        self.sq = {k: 0.0 for k in arms}
        self.n = 0
        self.max_err = {k: 0.0 for k in arms}
        self.targets = targets  # arm -> object id (None: whatever it holds)
        self.held: dict[int, int | None] = {k: None for k in arms}
        self.lifted = {k: False for k in arms}
        self.phase = phase
        self.grip: dict[int, float | None] = {k: None for k in arms}  # the last gripper command [m]
        self.opened = {k: False for k in arms}  # commanded open after the lift (the release)
        self.lost_phase: dict[int, str | None] = {k: None for k in arms}
        self.closing = {k: False for k in arms}  # the gripper has been commanded to close
        self.reopened = {k: False for k in arms}  # commanded open again after closing
        self.closed_on: dict[int, set[int]] = {k: set() for k in arms}
        self.touched_open: dict[int, set[int]] = {k: set() for k in arms}
        self.z_start: dict[int, float] = ex._z_start  # the objects' heights at the round's start [m]


class Executor:
    """Runs trajectories and pick rounds in one MuJoCo scene and measures the outcome.

    Args:
        scene: the MuJoCo cell (its state carries over between calls).
        config: executor settings.
    """

    def __init__(self, scene: Scene, config: ExecutorConfig | None = None):
        self.scene = scene
        self.config = config or ExecutorConfig()
        m = scene.model
        self._vlim = arm_velocity_limits(scene)
        self._lo = np.concatenate([m.jnt_range[a.joint_ids, 0] for a in scene.arms])
        self._hi = np.concatenate([m.jnt_range[a.joint_ids, 1] for a in scene.arms])
        # geom classes: 0 env (static world), 1 arm, 2 object; arm index per geom
        kind = np.zeros(m.ngeom, dtype=np.int8)
        arm = np.full(m.ngeom, -1, dtype=np.int32)
        obj = np.full(m.ngeom, -1, dtype=np.int32)
        for g in range(m.ngeom):
            what, who = scene.geom_owner(g)
            if what == "arm":
                kind[g], arm[g] = 1, who
            elif what == "object":
                kind[g], obj[g] = 2, who
        self._gkind, self._garm, self._gobj = kind, arm, obj
        self._carrier_of = np.full(max([o.id for o in scene.objects], default=-1) + 2, -1, dtype=np.int64)
        self._gtable = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "env/table"))  # -1: no table
        # the arm whose tray a static geom is a wall of (-1: none), named env/<arm>_tray_...
        self._gtray = np.full(m.ngeom, -1, dtype=np.int32)
        for g in range(m.ngeom):
            if kind[g] == 0:
                for k, a in enumerate(scene.arms):
                    if (m.geom(g).name or "").startswith(f"env/{a.name}_tray"):
                        self._gtray[g] = k
        self._finger_bodies = {}
        for k, a in enumerate(scene.arms):
            self._finger_bodies[k] = (
                m.body(f"{a.name}/panda_leftfinger").id,
                m.body(f"{a.name}/panda_rightfinger").id,
            )
        self._obj_index = {o.id: i for i, o in enumerate(scene.objects)}
        self._opening: dict[int, float] = {}  # arm -> the finger set point an opening ramps to [m]
        self._open_collisions: dict[tuple[int, int], list] = {}
        self._collisions: list[Contact] = []
        self._carried: list[Contact] = []
        self._z_start: dict[int, float] = {}
        self._step = 0
        self._frames: list[tuple[float, np.ndarray]] = []
        #: segment indices at which the last :meth:`execute` replaced the rest of its plan
        self.revisions: list[int] = []
        self._renderer = None
        self._rounds = 0  # execute calls so far
        self._running: int | None = None  # the index of the round being executed
        self._rec: _Recorder | None = None  # its bookkeeping (for :meth:`lifted_along`)
        self._pending: list[_PendingRelease] = []  # deferred releases, due first first
        self._judged: list[ReleaseJudgement] = []  # judged, not yet returned
        self._settling = np.zeros(0, dtype=np.int64)  # ids of the pending rounds' lifted objects
        self._moving = np.zeros(0, dtype=np.int64)  # the arms of the round being executed

    @classmethod
    def from_problem(
        cls, problem, config: ExecutorConfig | None = None, scene_config: SceneConfig | None = None
    ) -> Executor:
        """An executor on the MuJoCo cell of ``problem`` (objects at the problem's poses)."""
        return cls(scene_from_problem(problem, scene_config), config)

    # ---------------------------------------------------------------------------------- validation
    def validate(self, traj: JointTrajectory, check_start: bool = True) -> None:
        """Reject a trajectory before stepping: wrong arms, NaNs, beyond limits, or a jump from the state.

        Raises:
            InvalidInputError: unknown/duplicate arms, wrong shape, NaN, too fast, far from the current state.
            JointLimitError: a position outside the joint limits (names the arm, joint, time and value).
        """
        sc, cfg = self.scene, self.config
        if not isinstance(traj, JointTrajectory):
            raise InvalidInputError(f"expected a JointTrajectory, got {type(traj).__name__}")
        arms = list(traj.arms)
        if not arms or len(set(arms)) != len(arms) or any(not 0 <= k < sc.n_arms for k in arms):
            raise InvalidInputError(
                f"trajectory arms {traj.arms} must be distinct indices in 0..{sc.n_arms - 1} (cell {sc.cell.name})"
            )
        if traj.q.shape[1] != 7 * len(arms):
            raise InvalidInputError(
                f"trajectory of arms {traj.arms} has {traj.q.shape[1]} joints; expected {7 * len(arms)}"
            )
        for name, a in (("t", traj.t), ("q", traj.q), ("qd", traj.qd), ("qdd", traj.qdd)):
            if not np.all(np.isfinite(a)):
                raise InvalidInputError(f"trajectory {name} contains NaN or infinite values")
        idx = np.concatenate([np.arange(7 * k, 7 * k + 7) for k in arms])
        names = [n for k in arms for n in sc.joint_names()[7 * k : 7 * k + 7]]
        lo, hi, vl = self._lo[idx], self._hi[idx], self._vlim[idx] * cfg.velocity_scale
        tol = cfg.limit_tolerance
        bad = np.argwhere((traj.q < lo - tol) | (traj.q > hi + tol))
        if bad.size:
            i, j = bad[0]
            raise JointLimitError(
                f"trajectory sample {i} (t = {traj.t[i]:.3f} s): joint {names[j]} = {traj.q[i, j]:.4f} rad is outside [{lo[j]:.4f}, {hi[j]:.4f}]"
            )
        badv = np.argwhere(np.abs(traj.qd) > vl * (1 + 1e-3) + 1e-9)  # time-optimal retiming rides the limits
        if badv.size:
            i, j = badv[0]
            raise InvalidInputError(
                f"trajectory sample {i} (t = {traj.t[i]:.3f} s): joint {names[j]} velocity {traj.qd[i, j]:.3f} rad/s exceeds the limit {vl[j]:.3f}"
            )
        jump = np.abs(traj.q[0] - sc.arm_q(arms))
        if check_start and jump.max() > cfg.start_tolerance:
            j = int(np.argmax(jump))
            raise InvalidInputError(
                f"trajectory starts {jump[j]:.3f} rad away from the current state at joint {names[j]} (tolerance {cfg.start_tolerance} rad)"
            )

    # ------------------------------------------------------------------------------------- stepping
    def _step_once(self, rec: _Recorder | None) -> None:
        sc = self.scene
        if self._opening:
            self._ramp_openings()
        mujoco.mj_step(sc.model, sc.data)
        self._step += 1
        self._contacts(rec)
        if self._step % self.config.check_every == 0:
            check_state(sc, self._step)
            if rec is not None:
                self._check_lifts(rec)
            for p in self._pending:  # as the settle would have, until the release is judged
                self._check_lifts(p.rec)
        while self._pending and self._step >= self._pending[0].due_step:
            self._judge(self._pending.pop(0))
        if self.config.frame_every and self._renderer is not None:
            if (
                sc.data.time + 1e-9
                >= (self._frames[-1][0] if self._frames else -1e9) + self.config.frame_every
            ):
                self._frames.append((float(sc.data.time), self._renderer()))

    def command_gripper(self, arm: int, opening: float) -> None:
        """Command the distance between the finger pads of ``arm`` [m]: a closing at once, an opening ramped
        at ``config.open_speed`` per finger (see :class:`ExecutorConfig`) while the simulation steps."""
        sc = self.scene
        m, d = sc.model, sc.data
        i = sc.arms[arm].act_gripper
        before = float(d.ctrl[i])
        sc.set_gripper(arm, opening)
        self._opening.pop(arm, None)
        if self.config.open_speed is not None and d.ctrl[i] > before:
            # below the set point at which the squeeze reaches the actuator's force limit, a ramp would only
            # wait: it starts there (the fingers' mean position less force limit / gain)
            saturated = float(d.actuator_length[i]) - float(m.actuator_forcerange[i, 1]) / float(m.actuator_gainprm[i, 0])
            self._opening[arm] = float(d.ctrl[i])
            d.ctrl[i] = min(self._opening[arm], max(before, saturated))

    def _ramp_openings(self) -> None:
        ctrl, step = self.scene.data.ctrl, self.config.open_speed * self.scene.model.opt.timestep
        for k, target in list(self._opening.items()):
            i = self.scene.arms[k].act_gripper
            ctrl[i] = min(target, ctrl[i] + step)
            if ctrl[i] >= target:
                del self._opening[k]

    @staticmethod
    def _carrying(rec: _Recorder | None) -> dict[int, int]:
        """Object id -> the arm carrying it now: lifted between its fingers, not yet commanded open, not lost."""
        if rec is None:
            return {}
        return {rec.held[k]: k for k in rec.arms
                if rec.lifted[k] and not rec.opened[k] and rec.held[k] is not None and rec.lost_phase[k] is None}

    def _carried_hits(self, g: np.ndarray, k1: np.ndarray, k2: np.ndarray, carried: dict[int, int],
                      targets: dict[int, int | None], setting_down: bool = False) -> np.ndarray:
        """Which of the contacts between geoms ``g`` (n, 2) are ``carried_object`` ones (see :class:`Contact`);
        ``setting_down``: the objects are being put back on the table (:data:`~lgp_binpick.types.SET_DOWN_PHASES`),
        whose contacts with them are then no collision."""
        o1, o2 = self._gobj[g[:, 0]], self._gobj[g[:, 1]]
        by_id = self._carrier_of  # object id -> carrying arm, -1 (the last entry: geoms of no object)
        by_id[:] = -1
        for oid, k in carried.items():
            by_id[oid] = k
        c1, c2 = by_id[o1] >= 0, by_id[o2] >= 0
        out = np.zeros(len(g), dtype=bool)
        for i in np.flatnonzero(c1 | c2):
            for mine, other, ko, carried_here in ((0, 1, k2, c1), (1, 0, k1, c2)):
                if not carried_here[i]:
                    continue
                oid = int(self._gobj[g[i, mine]])
                k, go = carried[oid], int(g[i, other])
                if ko[i] == 2:  # another carried object (one lying in the bin is not counted)
                    hit = int(self._gobj[go]) in carried and int(self._gobj[go]) != oid
                elif ko[i] == 1:  # another arm, unless its grasp targets this object (a handover)
                    j = int(self._garm[go])
                    hit = j != k and targets.get(j) != oid
                else:  # the world, but for the carrying arm's own tray (and the table an object is put back on)
                    hit = int(self._gtray[go]) != k and not (setting_down and go == self._gtable)
                out[i] |= hit
        return out

    def _contacts(self, rec: _Recorder | None) -> None:
        """Record arm-arm, arm-environment and carried-object contacts, merged per body pair (gaps <
        ``_MERGE_GAP`` s)."""
        d, m = self.scene.data, self.scene.model
        n = d.ncon
        if not n:
            return
        phase = rec.phase if rec else ""
        g = d.contact.geom[:n]
        k1, k2 = self._gkind[g[:, 0]], self._gkind[g[:, 1]]
        a1, a2 = self._garm[g[:, 0]], self._garm[g[:, 1]]
        arm_arm = (k1 == 1) & (k2 == 1) & (a1 != a2)
        arm_env = ((k1 == 1) & (k2 == 0)) | ((k1 == 0) & (k2 == 1))
        hits = arm_arm | arm_env
        arm_obj = np.zeros_like(hits)
        if self._settling.size and self._moving.size:  # an arm of a later round touching an object released
            # and still settling (not an idle arm, nor in a final settle: they hold still, as in a round's settle)
            o1, o2 = self._gobj[g[:, 0]], self._gobj[g[:, 1]]
            arm_obj = (((k1 == 1) & np.isin(a1, self._moving) & np.isin(o2, self._settling))
                       | ((k2 == 1) & np.isin(a2, self._moving) & np.isin(o1, self._settling)))
            hits = hits | arm_obj
        carried = self._carrying(rec)
        if carried:
            hits = hits | self._carried_hits(g, k1, k2, carried, rec.targets, phase in SET_DOWN_PHASES)
        t = float(d.time)
        for i in np.flatnonzero(hits):
            b1, b2 = int(m.geom_bodyid[g[i, 0]]), int(m.geom_bodyid[g[i, 1]])
            key = (b1, b2) if b1 < b2 else (b2, b1)
            gg = (int(g[i, 0]), int(g[i, 1])) if b1 < b2 else (int(g[i, 1]), int(g[i, 0]))
            depth = float(-d.contact.dist[i])
            ev = self._open_collisions.get(key)
            if ev is not None and t - ev[1] <= _MERGE_GAP:
                ev[1] = t
                ev[2] = max(ev[2], depth)
                continue
            if ev is not None:
                self._close_collision(key)
            kind = ("arm_arm" if arm_arm[i] else "arm_object" if arm_obj[i] else "arm_env" if arm_env[i]
                    else "carried_object")
            self._open_collisions[key] = [t, t, depth, kind, phase, gg]

    def _close_collision(self, key) -> None:
        t0, t1, depth, kind, phase, (g1, g2) = self._open_collisions.pop(key)
        m = self.scene.model

        def gname(gid):
            return m.geom(gid).name or f"{m.body(int(m.geom_bodyid[gid])).name}/geom{gid}"

        (self._carried if kind == "carried_object" else self._collisions).append(
            Contact(
                kind, m.body(key[0]).name, m.body(key[1]).name, gname(g1), gname(g2), t0, t1, depth, phase
            )
        )

    def _finger_objects(self, k: int) -> tuple[set[int], set[int]]:
        """Ids of the objects touching the left and the right finger of arm ``k``."""
        d, m = self.scene.data, self.scene.model
        n = d.ncon
        if not n:
            return set(), set()
        g = d.contact.geom[:n]
        b = m.geom_bodyid[g]
        o = self._gobj[g]
        out = []
        for fb in self._finger_bodies[k]:
            hit = ((b[:, 0] == fb) & (o[:, 1] >= 0)) | ((b[:, 1] == fb) & (o[:, 0] >= 0))
            out.append(set(np.where(b[hit, 0] == fb, o[hit, 1], o[hit, 0]).tolist()))
        return out[0], out[1]

    def _touching_fingers(self, k: int) -> set[int]:
        """Ids of objects touching both fingers of arm ``k``."""
        left, right = self._finger_objects(k)
        return left & right

    def aimed_at(self, grasp) -> int | None:
        """The object a ray along ``grasp``'s approach axis meets first, from 15 cm before the grasp point
        to 5 cm past it, in the scene now (robot geoms are passed through); None if the floor, a wall or
        nothing comes first."""
        m, d = self.scene.model, self.scene.data
        a = np.asarray(grasp.approach, float)
        p = np.asarray(grasp.position, float) - 0.15 * a
        gid = np.zeros(1, np.int32)
        travelled = 0.0
        for _ in range(8):  # at most a few robot geoms lie on the ray at the round's start
            dist = mujoco.mj_ray(m, d, p, a, None, 1, -1, gid)
            if dist < 0 or travelled + dist > 0.20:
                return None
            g = int(gid[0])
            if self._gkind[g] == 2:
                return int(self._gobj[g])
            if self._gkind[g] == 0:
                return None
            travelled += dist + 1e-4
            p = p + (dist + 1e-4) * a
        return None

    def lifted_along(self, rise: float, speed: float) -> dict[int, tuple[int, ...]]:
        """The objects lifted along with the arms' own, in the round being executed (from a ``revise``
        callback of :meth:`execute`; empty outside a round): every object that has risen more than ``rise`` [m]
        since the round began, is not the object an arm lifted (its target or not), and either touches that
        arm's fingers or its lifted object, directly or through other objects (a rider, an object pinched
        under it), or moves with its lifted object within ``speed`` [m/s] (not an object falling off, in free
        flight). What a cell would learn from a payload reading or a look at the lifted hand; here the
        simulator's state, so the reading is exact."""
        rec = self._rec
        if rec is None:
            return {}
        d, out = self.scene.data, {}
        lifted = {k: rec.held[k] for k in rec.arms if rec.lifted[k] and rec.held[k] is not None}
        if not lifted:
            return {}
        risen = [o.id for o in self.scene.objects if o.id not in lifted.values()
                 and float(d.qpos[o.qpos + 2]) - rec.z_start.get(o.id, np.inf) > rise]
        if not risen:
            return {}
        g = d.contact.geom[:d.ncon]
        o1, o2 = self._gobj[g[:, 0]], self._gobj[g[:, 1]]
        both = (o1 >= 0) & (o2 >= 0)
        touching: dict[int, set[int]] = {}
        for x, y in zip(o1[both].tolist(), o2[both].tolist(), strict=True):
            touching.setdefault(x, set()).add(y)
            touching.setdefault(y, set()).add(x)
        chain = {}
        for k, held in lifted.items():
            left, right = self._finger_objects(k)
            seen, todo = set(), [held, *(left | right)]
            while todo:
                x = todo.pop()
                if x not in seen:
                    seen.add(x)
                    todo.extend(touching.get(x, ()))
            chain[k] = seen
        def velocity(oid: int) -> np.ndarray:
            o = self.scene.objects[self._obj_index[oid]]
            return d.qvel[o.dof:o.dof + 3]

        vel = {k: velocity(o).copy() for k, o in lifted.items()}
        for oid in risen:
            k = next((k for k in lifted if oid in chain[k]), None)
            if k is None:
                v = velocity(oid)
                k = min(vel, key=lambda a: float(np.linalg.norm(vel[a] - v)))
                if np.linalg.norm(vel[k] - v) > speed:
                    continue
            out.setdefault(k, []).append(oid)
        return {k: tuple(sorted(v)) for k, v in sorted(out.items())}

    def _check_lifts(self, rec: _Recorder) -> None:
        for k in rec.arms:
            left, right = self._finger_objects(k)
            held = left & right
            if not rec.closing[k]:
                rec.touched_open[k] |= left | right
            if rec.closing[k] and not rec.reopened[k]:
                rec.closed_on[k] |= held
            if rec.lifted[k] and not rec.opened[k] and rec.held[k] is not None:
                # a lifted object between the fingers now, or since when it is not (the last time it left)
                if rec.held[k] in held:
                    rec.lost_phase[k] = None
                elif rec.lost_phase[k] is None:
                    rec.lost_phase[k] = rec.phase
            tgt = rec.targets.get(k)
            cand = [tgt] if tgt is not None else sorted(held)
            for oid in cand:
                if oid not in held or oid not in self._obj_index:
                    continue
                rec.held[k] = oid
                z = self.scene.data.qpos[self.scene.objects[self._obj_index[oid]].qpos + 2]
                if z - rec.z_start.get(oid, z) >= self.config.lift_threshold:
                    rec.lifted[k] = True

    def _track(self, traj: JointTrajectory, rec: _Recorder, extra_hold: float = 0.0) -> None:
        sc, cfg = self.scene, self.config
        m, d = sc.model, sc.data
        dt = m.opt.timestep
        n = int(np.ceil((traj.duration + extra_hold) / dt - 1e-9))
        ts = (np.arange(1, n + 1)) * dt
        q_des, qd_des = traj.sample(ts)
        qdd_des = np.gradient(qd_des, dt, axis=0) if len(ts) > 2 else np.zeros_like(qd_des)
        over = ts > traj.t[-1]
        qd_des[over] = 0.0
        qdd_des[over] = 0.0
        act_pos = np.concatenate([sc.arms[k].act_pos for k in traj.arms])
        act_vel = np.concatenate([sc.arms[k].act_vel for k in traj.arms])
        qadr = np.concatenate([sc.arms[k].qpos for k in traj.arms])
        dadr = np.concatenate([sc.arms[k].dof for k in traj.arms])
        ff = np.zeros(m.nv)
        acc = np.zeros(m.nv)
        for i in range(n):
            d.ctrl[act_pos] = q_des[i]
            d.ctrl[act_vel] = qd_des[i]
            if cfg.acceleration_feedforward:
                acc[:] = 0.0
                acc[dadr] = qdd_des[i]
                mujoco.mj_mulM(m, d, ff, acc)
                d.qfrc_applied[dadr] = ff[dadr]
            self._step_once(rec)
            e = d.qpos[qadr] - q_des[i]
            rec.n += 1
            for j, k in enumerate(traj.arms):
                ek = e[7 * j : 7 * j + 7]
                rec.sq[k] += float(ek @ ek)
                rec.max_err[k] = max(rec.max_err[k], float(np.abs(ek).max()))
        d.qfrc_applied[dadr] = 0.0
        d.ctrl[act_pos] = traj.q[-1]
        d.ctrl[act_vel] = 0.0

    def _begin(self, frames: bool) -> None:
        self._collisions: list[Contact] = []
        self._carried = []
        self._open_collisions = {}
        self._frames = []
        self._renderer = None
        if frames:
            from lgp_binpick.sim.render import frame_renderer

            self._renderer = frame_renderer(self.scene)
        self._z_start = {o.id: float(self.scene.data.qpos[o.qpos + 2]) for o in self.scene.objects}

    def _close_open(self) -> tuple[Contact, ...]:
        """Close the contacts still open; the arms' contacts recorded so far, by start time."""
        for key in list(self._open_collisions):
            self._close_collision(key)
        return tuple(sorted(self._collisions, key=lambda c: c.t_start))

    def _end(self) -> tuple[Contact, ...]:
        cols = self._close_open()
        if self._renderer is not None:
            close = getattr(self._renderer, "close", None)
            if close:
                close()
        return cols

    def _carried_sorted(self) -> tuple[Contact, ...]:
        return tuple(sorted(self._carried, key=lambda c: c.t_start))

    def _snapshot(self) -> None:
        if self._renderer is not None:
            self._frames.append((float(self.scene.data.time), self._renderer()))

    # ----------------------------------------------------------------------------------------- verbs
    def track(self, traj: JointTrajectory, frames: bool = False) -> TrackingResult:
        """Follow ``traj`` with its arms (the others hold still) and measure tracking and collisions."""
        self.validate(traj)
        t0 = time.perf_counter()
        sim0 = self.scene.data.time
        self._begin(frames)
        rec = _Recorder(self, traj.arms, {})
        self._track(traj, rec)
        cols = self._end()
        e_final = float(np.abs(self.scene.arm_q(traj.arms) - traj.q[-1]).max())
        rms = float(np.sqrt(sum(rec.sq.values()) / max(1, rec.n * 7 * len(traj.arms))))
        return TrackingResult(
            not cols,
            tuple(traj.arms),
            rms,
            max(rec.max_err.values()),
            e_final,
            cols,
            float(self.scene.data.time - sim0),
            time.perf_counter() - t0,
        )

    def _check_plan(self, plan: RoundPlan, start: np.ndarray | None = None) -> tuple[int, ...]:
        """Validate ``plan``'s segments before stepping; return its arms. Each segment must start where the
        previous one ends; the first where the arms are (``start`` None) or at the planned state ``start``."""
        if not isinstance(plan, RoundPlan) or not plan.segments:
            raise InvalidInputError("execute needs a RoundPlan with at least one segment")
        arms = tuple(plan.segments[0].trajectory.arms)
        for s in plan.segments:
            if tuple(s.trajectory.arms) != arms:
                raise InvalidInputError(
                    f"segment {s.phase!r} moves arms {s.trajectory.arms}, the round moves {arms}"
                )
            for k, g in zip(arms, s.gripper or (None,) * len(arms), strict=True):
                if g is not None and not (0.0 <= g <= self.scene.cell.gripper.max_opening + 1e-9):
                    raise InvalidInputError(
                        f"segment {s.phase!r}: gripper opening {g} of arm {k} outside [0, {self.scene.cell.gripper.max_opening}] m"
                    )
        # validate every segment against the state it will start from (the previous segment's end)
        self.validate(plan.segments[0].trajectory, check_start=start is None)
        if start is not None:
            jump = np.abs(plan.segments[0].trajectory.q[0] - start).max()
            if jump > self.config.start_tolerance:
                raise InvalidInputError(
                    f"revised segment {plan.segments[0].phase!r} starts {jump:.3f} rad away from the planned state "
                    f"(tolerance {self.config.start_tolerance} rad)"
                )
        for a, b in zip(plan.segments, plan.segments[1:], strict=False):
            jump = np.abs(b.trajectory.q[0] - a.trajectory.q[-1]).max()
            if jump > self.config.start_tolerance:
                raise InvalidInputError(
                    f"segment {b.phase!r} starts {jump:.3f} rad away from the end of {a.phase!r}"
                )
            self.validate(b.trajectory, check_start=False)
        return arms

    @staticmethod
    def _targets(plan: RoundPlan, arms: Sequence[int]) -> dict[int, int | None]:
        targets = {}
        for k in arms:
            g = plan.action.grasps[k] if k < len(plan.action.grasps) else None
            targets[k] = None if g is None else g.object_id
        return targets

    def execute(self, plan: RoundPlan, frames: bool = False,
                revise: Callable[[int], RoundPlan | None] | None = None, defer_release: bool = False) -> RoundResult:
        """Run a pick round and report what the simulator saw.

        Args:
            plan: segments (all moving ``plan.arms``) with gripper commands.
            frames: record an RGB key frame at the start and at the end of every segment (and every
                ``config.frame_every`` seconds if set).
            revise: called before every segment ``i`` > 0 with ``i``, in the state the round has reached
                (e.g. to look at the bin again); a :class:`RoundPlan` it returns replaces the rest of the
                round (its segments run from there on, the same arms, the first starting where segment ``i``
                would have; its action names the objects the arms now go for), None keeps the plan.
                :attr:`revisions` lists the segment indices at which the plan was replaced.
            defer_release: end the round with its last segment, without the settle: the result is
                :attr:`ExecutionStatus.PENDING` (every :class:`ArmOutcome` ``pending``, what the round saw of
                the grasps and the lift in it), and the release is judged once ``settle_time`` of simulated
                time has passed after the last segment, by the same rules, while later calls step the
                simulation: the :class:`ReleaseJudgement` comes in the :attr:`RoundResult.judged` of the round
                during which it falls, or from :meth:`settle_pending`. Contacts of any arm with the objects
                the round lifted are recorded until then (``arm_object`` :class:`Contact` s, in the round in
                which they happen). Releases still pending from earlier rounds are judged during this round's
                steps whichever way it is run.

        Raises:
            InvalidInputError: a malformed plan or revision (checked before it runs).
        """
        arms = self._check_plan(plan)
        targets = self._targets(plan, arms)
        aims = {k: self.aimed_at(plan.action.grasps[k]) if k < len(plan.action.grasps)
                and plan.action.grasps[k] is not None else None for k in arms}
        t0 = time.perf_counter()
        sim0 = self.scene.data.time
        index = self._rounds
        self._rounds += 1
        self._running = index
        self._moving = np.asarray(arms, dtype=np.int64)
        self._begin(frames)
        self._snapshot()
        rec = _Recorder(self, arms, targets)
        self._rec = rec
        self.revisions = []
        segments, i = list(plan.segments), 0
        while i < len(segments):
            s = segments[i]
            if revise is not None and i > 0:
                new_plan = revise(i)
                if new_plan is not None:
                    if self._check_plan(new_plan, start=s.trajectory.q[0]) != arms:
                        raise InvalidInputError(f"revised plan moves arms {new_plan.arms}, the round moves {arms}")
                    segments[i:] = new_plan.segments
                    targets.update(self._targets(new_plan, arms))
                    self.revisions.append(i)
                    s = segments[i]
            i += 1
            rec.phase = s.phase
            moved = False
            closes = []
            for k, g in zip(arms, s.gripper or (None,) * len(arms), strict=True):
                if g is not None:
                    self.command_gripper(k, g)
                    moved = True
                    if rec.lifted[k] and rec.grip[k] is not None and g > rec.grip[k]:
                        rec.opened[k] = True
                    if rec.grip[k] is not None and g < rec.grip[k] and not rec.closing[k]:
                        rec.closing[k] = True
                        closes.append(k)
                    elif rec.grip[k] is not None and g > rec.grip[k] and rec.closing[k]:
                        rec.reopened[k] = True
                    rec.grip[k] = g
            extra = max(0.0, self.config.gripper_time - s.trajectory.duration) if moved else 0.0
            self._track(s.trajectory, rec, extra)
            for k in closes:  # (as well as every check_every steps until it opens)
                rec.closed_on[k] |= self._touching_fingers(k)
            self._snapshot()
        n_settle = int(round(self.config.settle_time / self.scene.model.opt.timestep))
        if defer_release:
            due = self._step + n_settle
            rec.phase = "settle"
            for _ in range(min(n_settle, int(round(self.config.release_still / self.scene.model.opt.timestep)))):
                self._step_once(rec)
            self._snapshot()
            self._pending.append(_PendingRelease(index, rec, arms, dict(targets), aims, due,
                                                 frozenset(rec.held[k] for k in arms if rec.lifted[k] and rec.held[k] is not None)))
            self._pending.sort(key=lambda p: p.due_step)
            self._update_settling()
            while self._pending and self._step >= self._pending[0].due_step:  # a still as long as the settle
                self._judge(self._pending.pop(0))
            cols = self._end()
            self._running, self._moving, self._rec = None, self._moving[:0], None
            fates, poses = self.object_fates()
            outcomes = tuple(replace(o, released_in_zone=False, pending=True, lost_phase=o.lost_phase if o.lifted else None)
                             for o in self._outcomes(rec, arms, targets, aims, fates, judge=False))
            res = RoundResult(False, ExecutionStatus.PENDING, outcomes, cols, fates, self.counts(fates), poses,
                              self._rms(rec, arms), float(self.scene.data.time - sim0), time.perf_counter() - t0,
                              tuple(self._frames), index, self._take_judged(), self._carried_sorted())
            log.info("round %d of arms %s: release pending, %d collisions", index, arms, len(cols))
            return res
        # let things come to rest before judging where the objects are
        rec.phase = "settle"
        for _ in range(n_settle):
            self._step_once(rec)
        self._snapshot()
        cols = self._end()
        self._running, self._moving, self._rec = None, self._moving[:0], None
        fates, poses = self.object_fates()
        outcomes = self._outcomes(rec, arms, targets, aims, fates)
        status = self._status(outcomes, cols)
        rms = self._rms(rec, arms)
        res = RoundResult(
            status is ExecutionStatus.SUCCESS,
            status,
            tuple(outcomes),
            cols,
            fates,
            self.counts(fates),
            poses,
            rms,
            float(self.scene.data.time - sim0),
            time.perf_counter() - t0,
            tuple(self._frames),
            index,
            self._take_judged(),
            self._carried_sorted(),
        )
        log.info(
            "round of arms %s: %s, picked %d, %d collisions, rms %.4f rad",
            arms,
            status.value,
            res.n_picked,
            len(cols),
            rms,
        )
        return res

    @staticmethod
    def _rms(rec: _Recorder, arms: Sequence[int]) -> float:
        return float(np.sqrt(sum(rec.sq.values()) / max(1, rec.n * 7 * len(arms))))

    @staticmethod
    def _status(outcomes: Sequence[ArmOutcome], cols: Sequence[Contact]) -> ExecutionStatus:
        picks_ok = all(o.success for o in outcomes)
        if picks_ok and not cols:
            return ExecutionStatus.SUCCESS
        return ExecutionStatus.COLLISION if picks_ok else ExecutionStatus.PICK_FAILED

    def _outcomes(self, rec: _Recorder, arms: Sequence[int], targets: dict[int, int | None],
                  aims: dict[int, int | None], fates: dict[int, ObjectFate], judge: bool = True) -> list[ArmOutcome]:
        """Each arm's outcome in the state now (``judge``: its release judged: at rest in its zone, free of its
        fingers; else not released)."""
        outcomes = []
        for k in arms:
            oid = targets[k] if targets[k] is not None else rec.held[k]
            released = False
            if judge and oid is not None and oid in self._obj_index:
                released = (
                    fates[oid] is ObjectFate.PICKED
                    and self._in_zone(k, oid)
                    and oid not in self._touching_fingers(k)
                )
            n = max(1, rec.n)
            outcomes.append(
                ArmOutcome(
                    k, oid, rec.lifted[k], released, float(np.sqrt(rec.sq[k] / (7 * n))), rec.max_err[k],
                    rec.lost_phase[k] if rec.lifted[k] and not released else None,
                    aims[k], tuple(sorted(rec.closed_on[k])), tuple(sorted(rec.touched_open[k])),
                )
            )
        return outcomes

    def _update_settling(self) -> None:
        ids = sorted({i for p in self._pending for i in p.objects})
        self._settling = np.asarray(ids, dtype=np.int64)

    def _judge(self, p: _PendingRelease, collisions: tuple[Contact, ...] = ()) -> None:
        """Judge the pending release ``p`` in the state now (its settle time has passed)."""
        self._update_settling()
        fates, poses = self.object_fates()
        outcomes = tuple(self._outcomes(p.rec, p.arms, p.targets, p.aims, fates))
        self._judged.append(ReleaseJudgement(p.index, all(o.success for o in outcomes), outcomes, fates,
                                             self.counts(fates), poses, float(self.scene.data.time),
                                             self._running, collisions))
        log.info("round %d: release judged (%s), picked %d", p.index,
                 "final settle" if self._running is None else f"during round {self._running}",
                 sum(o.success for o in outcomes))

    def _take_judged(self) -> tuple[ReleaseJudgement, ...]:
        out, self._judged = tuple(self._judged), []
        return out

    @property
    def pending(self) -> tuple[int, ...]:
        """The indices of the rounds whose release awaits judgement (``defer_release``)."""
        return tuple(p.index for p in self._pending)

    def settle_pending(self) -> tuple[tuple[ReleaseJudgement, ...], float]:
        """Simulate, every arm holding its command, until every pending release is judged (its round's
        ``settle_time`` after its last segment): the judgements not yet returned (those of the final settle
        with its contacts, :attr:`ReleaseJudgement.collisions`, in the phase ``settle``) and the simulated
        time it took [s] (0 when nothing was pending)."""
        if not self._pending:
            return self._take_judged(), 0.0
        sim0 = float(self.scene.data.time)
        self._begin(False)
        rec = _Recorder(self, (), {}, "settle")
        last = self._pending[-1].due_step
        while self._step < last:
            # the judgement happens inside the step; the contacts up to it belong to it
            n_before = len(self._judged)
            self._step_once(rec)
            if len(self._judged) > n_before:
                cols = self._close_open()
                self._collisions = []
                self._judged[-1] = replace(self._judged[-1], collisions=cols)
        self._end()
        return self._take_judged(), float(self.scene.data.time) - sim0

    # ---------------------------------------------------------------------------------------- state
    def _in_zone(self, k: int, oid: int) -> bool:
        zone = self.scene.cell.arms[k].drop_zone  # an arm without a drop zone releases into none
        p = self.scene.object_pose(self._obj_index[oid])[:3, 3]
        return zone is not None and zone.holds(p, self.scene.cell.gripper.transfer_height)

    def object_fates(self) -> tuple[dict[int, ObjectFate], dict[int, np.ndarray]]:
        """Where every object is now: in the bin, picked (resting in a drop zone), or elsewhere.

        A cell without a bin has no object in it, a cell without drop zones none picked (a goal run on a
        motion-planning cell: every object is ``ELSEWHERE``); :meth:`problem_state`, which needs the bin, raises
        :class:`~lgp_binpick.errors.MissingSectionError` there.
        """
        sc = self.scene
        zones = [a.drop_zone for a in sc.cell.arms if a.drop_zone is not None]
        fates, poses = {}, {}
        held = set()
        for k in range(sc.n_arms):
            held |= self._touching_fingers(k)
        for i, o in enumerate(sc.objects):
            T = sc.object_pose(i)
            poses[o.id] = T
            p = T[:3, 3]
            if o.id in held:
                fates[o.id] = ObjectFate.ELSEWHERE
            elif any(z.holds(p, sc.cell.gripper.transfer_height) for z in zones):
                fates[o.id] = ObjectFate.PICKED
            elif sc.cell.bin is not None and sc.cell.bin.contains(p) and p[2] < sc.cell.table_top + sc.cell.bin.inner_size[2] + 0.1:
                fates[o.id] = ObjectFate.IN_BIN
            else:
                fates[o.id] = ObjectFate.ELSEWHERE
        return fates, poses

    @staticmethod
    def counts(fates: dict[int, ObjectFate]) -> ObjectCounts:
        vals = list(fates.values())
        c = ObjectCounts(
            vals.count(ObjectFate.IN_BIN),
            vals.count(ObjectFate.PICKED),
            vals.count(ObjectFate.ELSEWHERE),
            len(vals),
        )
        if c.in_bin + c.picked + c.elsewhere != c.total:  # pragma: no cover - by construction
            raise SimulationError(f"object counts do not add up: {c}")
        return c

    def problem_state(self, problem):
        """``problem`` with the objects still in the bin at their current poses (the next round's state).

        Raises:
            MissingSectionError: the cell has no bin.
        """
        self.scene.cell.require("bin", "Executor.problem_state (the next round's objects are those in the bin)")
        fates, poses = self.object_fates()
        ids = [o.id for o in problem.objects if fates.get(o.id) is ObjectFate.IN_BIN]
        return problem.with_poses([poses[i] for i in ids], ids)

    def run(self, seconds: float) -> None:
        """Simulate ``seconds`` [s] with every arm holding its command (e.g. to let objects settle)."""
        if not np.isfinite(seconds) or seconds < 0:
            raise InvalidInputError(f"seconds must be finite and >= 0, got {seconds}")
        for _ in range(int(round(seconds / self.scene.model.opt.timestep))):
            mujoco.mj_step(self.scene.model, self.scene.data)
            self._step += 1
            if self._step % self.config.check_every == 0:
                check_state(self.scene, self._step)
