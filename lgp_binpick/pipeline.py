"""The IMAPIP loop: the one place that wires all stages.

One *round*: observe (object poses, or the depth image of the cell camera) -> propose grasps (the oracle
or the GR-ConvNet detector) -> build the reachability-filtered action space -> the task policy ranks joint
actions -> the motion planner realises the best one it can (the policy's next best on failure, then the
sequential fallback) -> execute -> record. Rounds repeat until the bin is empty, or until no grasp could be
executed for ``max_idle_rounds`` rounds in a row, or ``max_rounds``.

Stages are chosen by name in :class:`PipelineConfig`:

* grasps: ``oracle`` (the stand-ins' analytic grasps at the simulator's current object poses, visible
  ones only) or ``detector`` (GR-ConvNet on the depth image, :mod:`lgp_binpick.perception`);
* planner: ``linear`` (straight joint-space segments between IK waypoints, collision-checked with Coal,
  min-jerk timing: :class:`LinearRoundPlanner`), ``sampling`` (the same, with OMPL and TOPPRA for the
  segments whose straight motion collides), or ``optimised`` (``sampling``, then those segments optimised by
  the CasADi trajectory optimiser and retimed: :mod:`lgp_binpick.pipeline_optimise`), or ``round`` (``sampling``,
  then the whole round one time-optimal CasADi NLP of all active arms, the sampling plan its fallback:
  :mod:`lgp_binpick.pipeline_round`);
* executor: ``mujoco`` (:mod:`lgp_binpick.sim`, physics decides success) or ``kinematic`` (no physics:
  a planned grasp of a present object counts as a pick; for fast task-level studies only, and always
  recorded as such).

Every random choice comes from ``seed``; the same seed gives the same record.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import logging
import time
import weakref
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from enum import StrEnum
from typing import Any, Protocol

import numpy as np

from lgp_binpick.collision import CollisionChecker
from lgp_binpick.errors import InvalidInputError, UnknownNameError
from lgp_binpick.problem import Problem
from lgp_binpick.task import (
    ActionSpace,
    ActionSpaceConfig,
    ReachabilityCache,
    Selection,
    TaskContext,
    choose_and_plan,
    make_policy,
    reach,
)
from lgp_binpick.task.actions import GRASP_OPEN_MARGIN, grasp_opening
from lgp_binpick.task.policies import Policy
from lgp_binpick.types import PICK_PHASES, Grasp, JointAction, JointTrajectory, MotionSegment, RoundPlan
from lgp_binpick.workcell import Workcell

log = logging.getLogger(__name__)

GRASP_SOURCES = ("oracle", "detector")
#: ``linear``: straight joint motions only; ``sampling``: straight first, OMPL (BIT*) where it collides;
#: ``optimised``: ``sampling``, then the sampled segments refined by the CasADi optimiser
#: (:mod:`lgp_binpick.pipeline_optimise`); ``round``: ``sampling``, then the whole round optimised as one
#: time-optimal NLP of all active arms, the sampling plan its fallback (:mod:`lgp_binpick.pipeline_round`)
PLANNERS = ("sampling", "linear", "optimised", "round")
EXECUTORS = ("mujoco", "kinematic", "auto")

#: object keys of the second look's grasps on the new image's segments start here (``segment_objects``;
#: the first image's keys are simulator ids, from 0, and detection clusters, from 1_000_000)
LOOK_SEGMENT_KEY = 3_000_000

#: the policy the demo and ``clear`` use when none is given
DEFAULT_POLICY = "kinematic"


@dataclass(frozen=True)
class PipelineConfig:
    """Settings of a bin-clearing episode.

    Attributes:
        policy: task policy name (see :func:`lgp_binpick.task.policy_names`).
        grasps: grasp source, ``oracle`` or ``detector``.
        threads: torch CPU threads of the detector's forward pass [-] (set for each pass, the process's own
            count given back; :class:`~lgp_binpick.perception.detector.GraspDetector`).
        dtype: number format of the detector's forward pass, ``fp32`` or ``bf16`` autocast (only when asked
            for, never chosen from the CPU; :data:`~lgp_binpick.perception.DTYPES`).
        planner: motion planner, ``sampling`` (straight segments, OMPL BIT* for those that collide),
            ``linear`` (straight segments only) or ``optimised`` (``sampling``, then every sampled segment
            optimised by :class:`~lgp_binpick.motion.optimize.TrajectoryOptimizer` and retimed; kept only if
            valid and not slower, see :mod:`lgp_binpick.pipeline_optimise`) or ``round`` (``sampling``, then the
            whole round one time-optimal NLP of all active arms, checked densely, the sampling plan where it
            fails: :mod:`lgp_binpick.pipeline_round`).
        sampling_checks: the budget of one OMPL query [collision checks of single states]
            (``PlannerConfig.max_checks``): it decides when a query gives up, the same on every machine.
            It replaced a 0.25 s time limit: 15,000 is about what 0.25 s checked at the fastest rate
            measured (56,000 checks/s, ``bench planners`` on ``panda_dual``); the loop's queries that
            succeeded under that limit used at most 2,224 (18 queries, ``four_arm`` bins 0-11 and ``centred``
            bins 0-2, oracle grasps, kinematic world).
        sampling_time_limit: wall-clock safety cap of one OMPL query [s] (``PlannerConfig.time_limit``); a
            query it stops is counted in ``RoundRecord.capped``.
        sampling_resolution: the resolution the OMPL queries search at [rad] (their edges and shortcuts,
            ``PlannerConfig.search_resolution``); the paths they return stay collision-free at the planner's
            0.02 rad (re-checked there, searched again there where they fail). None: the search at 0.02 rad
            too. ``/coarse``: 0.05, the resolution the round's straight segments are checked at.
        arm_margin: safety margin between different arms in joint feasibility and motion checks [m].
        wall_margin: safety margin between an arm and a bin or tray wall in the same checks [m] (not the
            table: the fingertips reach the bin floor). 0 by default, exact: at 0 the IK and the optimiser
            may put a finger at a wall's surface, which MuJoCo then records as a contact, but 1 mm
            (``/wallmargin``) halved those contacts of kinematic feasibility and left 8-13 more objects
            of 1000 by the walls, 10-12 % fewer bins emptied (README, "A millimetre off the walls").
        max_object_failures: an object whose grasps failed this many times is no longer proposed [-]. It
            needs grasps that name their object (the oracle's); the detector's carry no object id, so for
            them only a grasp that failed (its 5 mm cell, :meth:`Pipeline._grasp_key`) is not proposed
            again, and a neighbouring detection on the same object still is.
        failed_radius: a grasp proposal within this distance [m] in the table plane of a grasp that failed in
            the round before is not proposed in this round (0: off). A failed grasp mostly leaves the detector
            scoring the same spot of its object a few millimetres away, and such a retry rarely works; one
            round later it is proposed again (the failed grasp's own 5 mm cell stays out for the episode).
            2 cm by default (measured in the README; variant ``/noavoid`` turns it off, as the README's
            earlier tables ran).
        carry_capsule: (length, radius) [m] of a capsule that stands in for the object each arm carries,
            in the collision checks (and sampling) of the transfer phase (:func:`carrying_checker`; not
            in the lift, where the straight-up motion is fixed and the neighbours' hands are close); None:
            carried objects are not modelled.
        carry_from_image: each carried object's capsule is sized from the round's depth image instead
            (:func:`~lgp_binpick.pipeline_perception.carried_extent`: the seen object's extent along the
            TCP's x axis and its radius), for the detector's grasps; ``carry_capsule`` (if set) stands in
            where the image gives none (the oracle's grasps, a grasp pixel off every object).
        width_from_image: the detector's grasp may open to the object's width seen in the depth image
            instead of the network's, where the hand then goes deeper
            (:func:`~lgp_binpick.pipeline_perception.make_detector`). Off by default: at the paper's size
            it left kinematic feasibility's picking rate as it was (README).
        touching_same_wave: in a staggered joint action, grasps whose objects touch in the round's depth image
            (:func:`~lgp_binpick.pipeline_perception.regions_touch`) go in the same wave: the first wave's
            pick moves what touches its object, and the second wave's grasp, planned from the same image,
            then misses (:attr:`~lgp_binpick.task.ActionSpace.touching`). Needs an image (the MuJoCo world).
        fit_carried: with ``carry_capsule`` or ``carry_from_image``, a capsule that collides with another arm
            where the transfer starts (the objects lifted together, straight up from where they lay apart) is
            shrunk about its TCP until it does not (:func:`fit_carried`): the real object does not touch that
            arm there, so the capsule is larger than its object.
        second_look: in a staggered round, the bin is observed again when the second wave is about to set out
            (the first wave over its drop zones): each second-wave grasp under which the seen surface changed
            by more than ``look_tolerance`` [m] (within 3 cm, :func:`~lgp_binpick.pipeline_perception.surface_change`;
            the first wave's pick moved its object or a neighbour) is replaced by the new image's nearest
            detection within ``look_radius`` [m] that keeps the round's schedule feasible, and the rest of
            the round is re-planned (:meth:`Pipeline.second_look`). The first image's grasp is kept where no
            such detection exists. Needs the detector and the MuJoCo world.
        segment_objects: which object a detection is on is read from the round's depth image
            (:func:`~lgp_binpick.pipeline_perception.object_segments`: its connected regions, outlined by
            jumps in depth) as well as from the 4 cm clusters of the detections: clusters on one region
            within 12 cm count as one object (:func:`~lgp_binpick.task.actions.select_grasps`), so fewer
            joint actions send two arms to the two ends of one long object. Touching objects of one
            height can count as one. The second look keys its new detections by the new image's regions.
            Needs an image (the MuJoCo world). Off by default: it did not raise the four-arm rate (README).
        segment_fallback: in a round in which the detector's grasps give no action to execute, principal-axis
            grasps on the depth image's object regions are proposed as well
            (:func:`~lgp_binpick.pipeline_perception.segment_grasps`, along each object's whole length) and
            the round is chosen again, with the grasps on one region counted as one object: objects the
            network scores near zero (in clutter, by a wall) get grasps. Needs the detector and an image.
        floor_between: two arms' grasps in one joint action must have the floor seen between them in the
            round's depth image (:func:`~lgp_binpick.pipeline_perception.floor_between`, for grasps less
            than ``max_object_length`` apart): without it they may be on one long object, whose two ends
            the detections' 4 cm clusters take for two objects, or on two that touch. Needs an image.
        max_object_length: grasps farther apart than this [m] are on two objects (``floor_between``; the
            paper's objects are at most 21.6 cm long).
        off_floor_quality: the detector's grasps whose finger pads would not come down on floor seen in the
            depth image (:func:`~lgp_binpick.pipeline_perception.pads_on_floor`: a pad over a neighbour or
            the object's flank) have their quality multiplied by this [-] (1: unchanged), so that the
            policies that rank by quality, and the sequential fallback, take them after the others of a
            like quality: a pad that lands on a neighbour fails the grasp about half of the time.
        narrow_openings: finger-opening margins [m] over a detection's width, each under the usual 3 cm
            (:data:`~lgp_binpick.task.actions.GRASP_OPEN_MARGIN`), that the detector's grasps and the
            principal-axis ones (``segment_fallback``) try where the usual opening would bring a pad down on
            a neighbour or a finger on a bin wall in the depth image
            (:func:`~lgp_binpick.pipeline_perception.grasp_height`): a narrower one is kept, as the grasp's
            own :attr:`~lgp_binpick.types.Grasp.opening`, only where the hand model leaves the pads more of
            the object's side with it. The reachability test, the planners and the executor all open the
            fingers to it. Empty: every grasp opens to its width + 3 cm. Needs the detector.
        wall_push: in a round in which no grasp gives an action to execute (after ``segment_fallback``'s,
            if on), one arm pushes an object that the depth image shows lying along a bin wall off it
            (:mod:`lgp_binpick.pipeline_push`: the closed fingers pressed against one end, moved back along
            it and away from the wall), a round of its own (status ``pushed``, counted in the rounds, no
            grasp attempted), at most ``max_pushes`` per episode, each push start once. Needs an image (the
            MuJoCo world). Off by default: a push frees a flush knife, rarely a screwdriver or a wrench
            (README).
        max_pushes: wall pushes per episode at most [-].
        tilt_grasps: detector grasps on a tilted flat surface approach along its normal
            (:func:`~lgp_binpick.pipeline_perception.tilt_to_surface`); off: every grasp is top-down.
        tilt_window: with ``tilt_grasps``, (along, across) [m] of the strip along the object that the
            surface's plane is fitted to (``tilt_to_surface``'s ``window``); None: the 8 mm disk around the
            grasp point, which on a wrench rolled onto its edge fits a plane flatter than its handle's face.
        executor: ``mujoco``, ``kinematic`` or ``auto`` (MuJoCo when :mod:`lgp_binpick.sim` is installed).
        balance_length: the detector's grasps have their quality divided by ``1 + (d / balance_length)^2``
            [m], ``d`` the lever of the object's seen mass about the grasp's closing axis (the horizontal
            distance from that axis to the seen-volume centroid of the grasp's depth-image region,
            :func:`~lgp_binpick.pipeline_perception.segment_centroids`): the pads hold an object against
            turning about that axis by their friction alone, and a wrench pinched by its handle's end
            turns between them as it is lifted and falls in the transfer. 0: unchanged. Needs an image.
        balance_slide: with ``balance_length``, a grasp whose lever is over this [m] is proposed once more,
            slid along its object towards the centroid where the image shows the hand can take it there
            (:meth:`Pipeline._slide_to_centroid`).
        carry_speed: fraction of the joint limits the lift and the transfer are timed at (None: the
            planner's, half the limits); see :class:`LinearRoundPlanner`. With ``planner="round"`` it is also
            the round optimiser's ``carry_scale`` (None: its own phase limits,
            :class:`~lgp_binpick.motion.round_optimizer.RoundOptimizerConfig`).
        max_rounds: hard limit on rounds [-].
        max_idle_rounds: stop after this many rounds in a row without an executed grasp [-].
        max_attempts: policy actions handed to the planner per round before the sequential fallback [-].
        max_fallback_attempts: sequential actions tried after that [-].
        max_actions: length of the policy's ranked list [-].
        action_space: reachability filter and joint-feasibility settings.
    """

    policy: str = DEFAULT_POLICY
    grasps: str = "detector"
    threads: int = 1
    dtype: str = "fp32"
    planner: str = "sampling"
    executor: str = "auto"
    max_rounds: int = 40
    max_idle_rounds: int = 4
    max_attempts: int = 3
    max_fallback_attempts: int = 3
    max_actions: int = 4
    sampling_checks: int = 15_000
    sampling_time_limit: float = 5.0
    sampling_resolution: float | None = None
    arm_margin: float = 0.01
    wall_margin: float = 0.0
    max_object_failures: int = 2
    failed_radius: float = 0.02
    tilt_grasps: bool = False
    tilt_window: tuple[float, float] | None = None
    width_from_image: bool = False
    touching_same_wave: bool = False
    carry_capsule: tuple[float, float] | None = None
    carry_from_image: bool = False
    fit_carried: bool = False
    second_look: bool = False
    segment_objects: bool = False
    segment_fallback: bool = False
    floor_between: bool = False
    wall_push: bool = False
    max_pushes: int = 2
    off_floor_quality: float = 1.0
    narrow_openings: tuple[float, ...] = ()
    max_object_length: float = 0.25
    look_tolerance: float = 0.005
    look_radius: float = 0.10
    carry_speed: float | None = None
    balance_length: float = 0.0
    balance_slide: float = 0.03
    action_space: ActionSpaceConfig = ActionSpaceConfig()

    def __post_init__(self):
        for what, val, valid in (("grasps", self.grasps, GRASP_SOURCES), ("planner", self.planner, PLANNERS),
                                 ("executor", self.executor, EXECUTORS)):
            if val not in valid:
                raise UnknownNameError(f"{what} option", val, valid)
        from lgp_binpick.perception import check_torch_settings
        from lgp_binpick.pipeline_perception import check_window

        check_torch_settings(self.threads, self.dtype)
        check_window(self.tilt_window, "tilt_window")
        if self.max_pushes < 0:
            raise InvalidInputError(f"max_pushes must be >= 0, got {self.max_pushes}")
        if not (np.isfinite(self.balance_length) and self.balance_length >= 0):
            raise InvalidInputError(f"balance_length must be a length >= 0 [m] (0: off), got {self.balance_length}")
        if not (np.isfinite(self.balance_slide) and self.balance_slide >= 0):
            raise InvalidInputError(f"balance_slide must be a lever >= 0 [m], got {self.balance_slide}")
        check_carry_speed(self.carry_speed)
        check_sampling_resolution(self.sampling_resolution)
        check_sampling_budget(self.sampling_checks, self.sampling_time_limit)
        check_margins(self.arm_margin, self.wall_margin)
        if not 0.0 <= self.off_floor_quality <= 1.0:
            raise InvalidInputError(f"off_floor_quality must be in [0, 1], got {self.off_floor_quality}")
        if not all(np.isfinite(m) and 0.0 < m < GRASP_OPEN_MARGIN for m in self.narrow_openings):
            raise InvalidInputError(f"narrow_openings must be margins in (0, {GRASP_OPEN_MARGIN}) [m], got {self.narrow_openings}")
        for name in ("max_rounds", "max_idle_rounds", "max_attempts", "max_actions"):
            if getattr(self, name) < 1:
                raise InvalidInputError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.carry_capsule is not None and (len(self.carry_capsule) != 2 or not all(
                np.isfinite(v) and v > 0 for v in self.carry_capsule)):
            raise InvalidInputError(f"carry_capsule must be (length, radius) > 0 [m] or None, got {self.carry_capsule}")
        if not (np.isfinite(self.max_object_length) and self.max_object_length > 0):
            raise InvalidInputError(f"max_object_length must be a length > 0 [m], got {self.max_object_length}")
        if not (np.isfinite(self.failed_radius) and self.failed_radius >= 0):
            raise InvalidInputError(f"failed_radius must be a distance >= 0 [m], got {self.failed_radius}")
        if not (self.look_tolerance > 0 and self.look_radius > 0):
            raise InvalidInputError(f"look_tolerance ({self.look_tolerance}) and look_radius ({self.look_radius}) must be > 0 [m]")


# ------------------------------------------------------------------------------------------ records


@dataclass(frozen=True)
class Collision:
    """A contact between two arms, or an arm and the table / bin, during execution.

    Attributes:
        time: since the start of the round [s]; body1, body2: names.
    """

    time: float
    body1: str
    body2: str


@dataclass(frozen=True)
class ExecutionOutcome:
    """What the executor saw in one round.

    Attributes:
        success: per active arm, whether its object was lifted and released in its drop zone.
        picked: ids of the objects delivered.
        collisions: contacts between arms or arm and environment.
        duration: simulated time of the round [s].
        wall_s: wall-clock time the execution took [s].
        lifted: per active arm, whether its object rose between the fingers (a failed pick that lifted
            lost the object afterwards); empty if the world does not tell.
        elsewhere: objects neither in the bin nor in a drop zone after the round (knocked out, dropped in
            transit or beside a zone, or still held), counted over the whole episode [-].
        lost_phase: per active arm whose object was lifted and not delivered, the phase in which it left the
            fingers before the release (None: it was released and did not come to rest in the zone); empty
            if the world does not tell (:attr:`~lgp_binpick.sim.executor.ArmOutcome.lost_phase`).
        aimed_at, closed_on, touched_open, failure: per active arm, what the simulator saw of its grasp
            (:class:`~lgp_binpick.sim.executor.ArmOutcome`: the object it was aimed at, those between the
            fingers when they had closed, those the open fingers touched on the way down, and why a failed
            pick failed); empty if the world does not tell.
    """

    success: dict[int, bool]
    picked: tuple[int, ...]
    collisions: tuple[Collision, ...] = ()
    duration: float = 0.0
    wall_s: float = 0.0
    lifted: dict[int, bool] = field(default_factory=dict)
    elsewhere: int = 0
    lost_phase: dict[int, str | None] = field(default_factory=dict)
    aimed_at: dict[int, int | None] = field(default_factory=dict)
    closed_on: dict[int, tuple[int, ...]] = field(default_factory=dict)
    touched_open: dict[int, tuple[int, ...]] = field(default_factory=dict)
    failure: dict[int, str | None] = field(default_factory=dict)


#: round statuses in which an arm moved (the others: ``no_grasp``, ``planning_failed``)
MOVED = ("executed", "pushed")


@dataclass(frozen=True)
class RoundRecord:
    """One round of the loop.

    Attributes:
        index: round number [-].
        status: ``executed``, ``no_grasp`` (no reachable grasp), ``planning_failed``, ``pushed`` (an arm
            pushed an object off a bin wall, ``PipelineConfig.wall_push``; ``arms`` names it, nothing was
            grasped).
        arms: robots used [-].
        objects: per used arm, the object id of its grasp (None if unknown).
        success: per used arm, success of its pick.
        lifted: per used arm, whether it lifted its object (True with success False: lost after the lift);
            empty if the world does not tell.
        lost_phase: per used arm, for an object lost after the lift the phase in which it left the fingers
            (None otherwise, and where it left them only at the release); empty if the world does not tell.
        aimed_at, closed_on, touched_open, failure: per used arm, the simulator's view of its grasp (see
            :class:`ExecutionOutcome`); ``failure`` is one of
            :data:`~lgp_binpick.sim.executor.FAILURE_KINDS` or None for a success. Empty if the world does
            not tell.
        openings: per used arm, the finger opening [m] its hand came down with
            (:func:`~lgp_binpick.task.actions.grasp_opening`: the grasp's own, or its width + 3 cm).
        widths: per used arm, its grasp's width [m] (an opening narrower than width + 3 cm was narrowed,
            ``PipelineConfig.narrow_openings``).
        qualities: per used arm, its grasp's quality (the detector's score, scaled by the pipeline's rules).
        poses: per used arm, its grasp as (x, y, z [m], yaw [rad], tilt [rad]): the TCP position, the
            closing direction about the approach axis and the approach's angle from straight down.
        picked: object ids delivered.
        fell_back: the sequential fallback was used.
        grasps: grasps proposed; candidates: reachable grasps per arm.
        task_ms: task planning (action space + policy) [ms]; ik_ms: of which IK [ms].
        motion_ms: motion planning of all attempts [ms]; motion_stages_ms: the planned action's split by stage.
        perception_ms: grasp proposal [ms].
        cycle_cpu_ms: CPU time of this thread for task and motion planning [ms] (wall-clock times grow with
            the machine's load; this does not).
        exec_s: simulated execution time of the round [s].
        collisions: the contacts the world saw between arms, or an arm and the table / bin (time since the
            round's start [s] and the two bodies, :class:`Collision`); attempts: planner attempts (arms, status).
        in_bin: objects left in the bin after the round.
        elsewhere: objects neither in the bin nor in a drop zone after the round, over the episode so far.
        delays: per used arm, phases its pick started late in a staggered round (empty: simultaneous).
        looked: the bin was observed again before the second wave (``PipelineConfig.second_look``).
        revised: the arms whose grasp that second look replaced.
        revise_ms: task and motion planning of that replacement [ms] (part of :attr:`cycle_ms`; the second
            image's detection is in ``perception_ms``).
        segment_grasps: principal-axis grasps added because the detector's gave nothing to execute
            (``PipelineConfig.segment_fallback``; 0: none were needed or proposed).
        capped: OMPL queries of the round stopped by the wall-clock cap instead of their budget
            (``PipelineConfig.sampling_time_limit``; 0 normally): a round with some may not reproduce.
    """

    index: int
    status: str
    arms: tuple[int, ...] = ()
    objects: tuple[int | None, ...] = ()
    success: tuple[bool, ...] = ()
    lifted: tuple[bool, ...] = ()
    lost_phase: tuple[str | None, ...] = ()
    aimed_at: tuple[int | None, ...] = ()
    closed_on: tuple[tuple[int, ...], ...] = ()
    touched_open: tuple[tuple[int, ...], ...] = ()
    failure: tuple[str | None, ...] = ()
    openings: tuple[float, ...] = ()
    widths: tuple[float, ...] = ()
    qualities: tuple[float, ...] = ()
    poses: tuple[tuple[float, float, float, float, float], ...] = ()
    picked: tuple[int, ...] = ()
    fell_back: bool = False
    grasps: int = 0
    candidates: tuple[int, ...] = ()
    task_ms: float = 0.0
    ik_ms: float = 0.0
    motion_ms: float = 0.0
    motion_stages_ms: dict = field(default_factory=dict)
    perception_ms: float = 0.0
    cycle_cpu_ms: float = 0.0
    exec_s: float = 0.0
    collisions: tuple[Collision, ...] = ()
    attempts: tuple[tuple[tuple[int, ...], str], ...] = ()
    in_bin: int = 0
    elsewhere: int = 0
    delays: tuple[int, ...] = ()
    looked: bool = False
    revised: tuple[int, ...] = ()
    revise_ms: float = 0.0
    segment_grasps: int = 0
    capped: int = 0

    @property
    def cycle_ms(self) -> float:
        """Task and motion planning of the round [ms], the second look's re-planning included."""
        return self.task_ms + self.motion_ms + self.revise_ms


def _json_default(x):
    """JSON form of the record's numpy scalars, arrays and enums (for :meth:`EpisodeRecord.fingerprint`)."""
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, StrEnum):
        return str(x)
    raise TypeError(f"not JSON-serialisable in a record: {type(x).__name__}")


def _grasp_pose(g: Grasp) -> tuple[float, float, float, float, float]:
    """(x, y, z [m], yaw [rad], tilt [rad]) of a grasp for the round record, rounded (0.1 mm, 1 mrad)."""
    tilt = float(np.arccos(np.clip(-g.approach[2], -1.0, 1.0)))
    return (*(round(float(v), 4) for v in g.position), round(float(g.yaw), 3), round(tilt, 3))


#: what became of each object at the end of an episode (:attr:`EpisodeRecord.final`): ``picked`` (delivered to a
#: drop zone by a pick the simulator confirmed), ``carried`` (in a drop zone without a pick of its own: carried
#: along with another object or pushed in), ``in_bin`` (left in the bin), ``elsewhere`` (dropped beside a zone,
#: knocked out of the bin, or still held); every object is in exactly one of them
FINAL_STATES = ("picked", "carried", "in_bin", "elsewhere")

#: the fields of a round that the fingerprint covers (:meth:`EpisodeRecord.fingerprint`): what was decided and
#: what happened, never how long it took
DECISION_FIELDS = ("index", "status", "arms", "objects", "poses", "openings", "success", "lifted", "picked",
                   "failure", "delays", "revised")


@dataclass
class EpisodeRecord:
    """A whole bin (the ``clear --json`` output contract).

    Attributes:
        cell, problem, policy, seed, objects, grasps_source, planner, executor: what ran [-].
        rounds_detail: every round, those in which nothing moved included (``idle_rounds``).
        stop_reason: ``bin_empty``, ``no_grasp``, ``no_progress`` or ``max_rounds``.
        wall_s: wall-clock time of the episode [s] (a timing, outside the fingerprint).
        left: why each object left in the bin was not picked (:meth:`Pipeline.left_reasons`).
        final: per object id, its state at the end (one of :data:`FINAL_STATES`).
        final_positions: per object id, its position at the end, rounded to a millimetre [m] (None where the
            world does not tell, e.g. the kinematic world's delivered objects).
    """

    cell: str
    problem: str
    policy: str
    seed: int
    objects: int
    grasps_source: str = "oracle"
    planner: str = "linear"
    executor: str = "kinematic"
    rounds_detail: list[RoundRecord] = field(default_factory=list)
    stop_reason: str = ""
    wall_s: float = 0.0
    left: dict = field(default_factory=dict)
    final: dict[int, str] = field(default_factory=dict)
    final_positions: dict[int, tuple[float, float, float] | None] = field(default_factory=dict)

    @property
    def executed(self) -> list[RoundRecord]:
        """The grasp rounds executed."""
        return [r for r in self.rounds_detail if r.status == "executed"]

    @property
    def moved(self) -> list[RoundRecord]:
        """The rounds in which an arm moved: grasp rounds and push rounds (``PipelineConfig.wall_push``)."""
        return [r for r in self.rounds_detail if r.status in MOVED]

    @property
    def picked(self) -> int:
        return sum(len(r.picked) for r in self.rounds_detail)

    @property
    def rounds(self) -> int:
        """Rounds executed [-]: grasp rounds, and push rounds where there were any."""
        return len(self.moved)

    @property
    def idle_rounds(self) -> int:
        """Rounds in which no arm moved (``no_grasp``, ``planning_failed``) [-]: ``rounds + idle_rounds`` is the
        length of :attr:`rounds_detail`."""
        return len(self.rounds_detail) - self.rounds

    @property
    def final_counts(self) -> dict[str, int]:
        """How many objects ended in each of :data:`FINAL_STATES` (they add up to :attr:`objects`)."""
        vals = list(self.final.values())
        return {k: vals.count(k) for k in FINAL_STATES}

    def summary(self) -> str:
        """One line that tells the episode in the record's own counts, e.g. ``picked 8/10 in 5 rounds (2 idle);
        final: 8 picked, 1 carried, 1 in_bin, 0 elsewhere; ...``; the final counts add up to the objects."""
        c = self.final_counts
        final = ", ".join(f"{c[k]} {k}" for k in FINAL_STATES)
        return (f"picked {self.picked}/{self.objects} in {self.rounds} rounds ({self.idle_rounds} idle); final: {final}; "
                f"{self.grasp_attempts} grasp attempts, {self.collisions} collisions; {self.stop_reason}; "
                f"fingerprint {self.fingerprint()}")

    def fingerprint(self) -> str:
        """A hash of the record's decisions and outcomes, for comparing runs with one ``diff``.

        It covers what the loop decided and what happened — per round the fields of :data:`DECISION_FIELDS`
        and the bodies of every contact; the stop reason; every object's final state and position (rounded to a
        millimetre) — and no timing (wall-clock, planning or simulated durations). The same seed gives the same
        fingerprint on any machine; a different fingerprint means a different episode.
        """
        rounds = []
        for r in self.rounds_detail:
            d = {k: getattr(r, k) for k in DECISION_FIELDS}
            d["collisions"] = sorted((c.body1, c.body2) for c in r.collisions)
            rounds.append(d)
        data = {"cell": self.cell, "problem": self.problem, "policy": self.policy, "seed": self.seed,
                "objects": self.objects, "grasps": self.grasps_source, "planner": self.planner,
                "executor": self.executor, "rounds": rounds, "stop_reason": self.stop_reason,
                "final": sorted((int(k), v) for k, v in self.final.items()),
                "final_positions": sorted((int(k), v) for k, v in self.final_positions.items())}
        text = json.dumps(data, sort_keys=True, default=_json_default, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @property
    def grasp_attempts(self) -> int:
        return sum(len(r.arms) for r in self.executed)

    @property
    def collisions(self) -> int:
        """Contacts the world saw over the episode [-] (each with its bodies and time in its round)."""
        return sum(len(r.collisions) for r in self.rounds_detail)

    @property
    def cleared(self) -> bool:
        return self.picked == self.objects

    def to_dict(self, timings: bool = True) -> dict:
        """The record as JSON-ready data; ``timings=False`` drops wall-clock times (for comparisons)."""
        rd = []
        for r in self.rounds_detail:
            d = asdict(r)
            d["cycle_ms"] = r.cycle_ms
            if not timings:
                for k in ("task_ms", "ik_ms", "motion_ms", "motion_stages_ms", "perception_ms", "cycle_ms", "cycle_cpu_ms", "revise_ms"):
                    d.pop(k)
            rd.append(d)
        out = {
            "cell": self.cell, "problem": self.problem, "policy": self.policy, "seed": self.seed,
            "objects": self.objects, "picked": self.picked, "rounds": self.rounds,
            "idle_rounds": self.idle_rounds,
            "grasp_attempts": self.grasp_attempts, "collisions": self.collisions, "cleared": self.cleared,
            "final": self.final_counts,
            "final_objects": {str(k): {"state": self.final[k], "position": self.final_positions.get(k)}
                              for k in sorted(self.final)},
            "fingerprint": self.fingerprint(),
            "stop_reason": self.stop_reason, "left_in_bin": {str(k): v for k, v in sorted(self.left.items())},
            "grasps_source": self.grasps_source, "planner": self.planner,
            "executor": self.executor,
            "exec_s": [r.exec_s for r in self.moved],
            "capped": sum(r.capped for r in self.rounds_detail),
            "rounds_detail": rd,
        }
        if timings:
            out["task_ms"] = [round(r.task_ms, 3) for r in self.executed]
            out["motion_ms"] = [round(r.motion_ms, 3) for r in self.executed]
            out["wall_s"] = round(self.wall_s, 3)
        return out


# ------------------------------------------------------------------------------------------ motion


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


def planning_checker(workcell: Workcell, arm_margin: float = 0.01, wall_margin: float = 0.0) -> CollisionChecker:
    """A checker of every pair, exact for self pairs and an arm against the table, with a safety margin
    ``arm_margin`` [m] between different arms (MuJoCo collides the links' convex hulls, a few millimetres
    proud of the meshes that Coal checks) and ``wall_margin`` [m] between an arm and a bin or tray wall
    (:attr:`PipelineConfig.wall_margin`)."""
    owner = [workcell.geometry_arm(g) for g in range(len(workcell.geom_model.geometryObjects))]
    return _with_margins(CollisionChecker(workcell, margin=0.0), owner, arm_margin,
                            _wall_ids(workcell), wall_margin)


def _wall_ids(workcell: Workcell) -> frozenset[int]:
    """The geometry ids of the bin's and the trays' walls (every environment geometry but the table)."""
    return frozenset(g for name, g in workcell.env_geometry_ids.items() if name != "table")


def _with_margins(chk: CollisionChecker, owner: Sequence[int | None], arm_margin: float,
                     walls: frozenset[int] = frozenset(), wall_margin: float = 0.0) -> CollisionChecker:
    """``chk`` with the security margin ``arm_margin`` [m] on every pair of geometries of two different arms
    (``owner``: the arm of each geometry of its model, None for the environment) and ``wall_margin`` [m] on
    every pair of an arm's geometry and one of ``walls`` (geometry ids), its broadphase rebuilt for the new
    margins."""
    check_margins(arm_margin, wall_margin)
    for k, cp in enumerate(chk.geom_model.collisionPairs):
        a1, a2 = owner[cp.first], owner[cp.second]
        if a1 is not None and a2 is not None and a1 != a2:
            chk.geom_data.collisionRequests[k].security_margin = float(arm_margin)
        elif (cp.first in walls and a2 is not None) or (cp.second in walls and a1 is not None):  # walls: no arm's
            chk.geom_data.collisionRequests[k].security_margin = float(wall_margin)
    chk.rebuild_broadphase()
    return chk


#: name of the capsule standing in for the object an arm carries (after the arm's prefix, ``a0/``)
CARRIED = "carried_object"

#: the :func:`carrying_checker` of each workcell, arm set and capsule setting, shared by the planners of one
#: process: building one copies the geometry model and its broadphase (about 7 ms), once per cell, not per episode
_CARRYING: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def carrying_checker(workcell: Workcell, arms: Sequence[int], length: float, radius: float,
                     arm_margin: float = 0.01, wall_margin: float = 0.0) -> CollisionChecker:
    """:func:`planning_checker` plus, for each arm of ``arms``, a capsule for the object it carries.

    The planner does not know the shape of a detected object. The capsule is a stand-in of ``length`` x
    ``radius`` [m], centred at the arm's TCP, along the TCP's x axis: across the jaws and the approach, as
    an elongated object gripped across its width lies. It is checked against every geometry of the other
    arms, with ``arm_margin`` [m]. Not against the table or the bin (the object leaves the bin floor during
    the lift), its own arm, or the other capsules: at the start of the transfer the objects hang where
    they lay in the bin, apart, and capsules that overlap there are false alarms (with those pairs, four
    arms over one bin acted together in 40 % of the rounds instead of 57.5 %). The fingers of the copy
    stand at the hand's largest opening. :func:`set_carried` resizes a capsule in place.
    """
    import coal
    import pinocchio as pin

    arms = sorted({int(a) for a in arms})
    if not (np.isfinite(length) and np.isfinite(radius) and length > 0 and radius > 0):
        raise InvalidInputError(f"the carried-object capsule needs length > 0 and radius > 0 [m], got {length}, {radius}")
    saved = [workcell.gripper_opening(k) for k in range(workcell.n_arms)]
    try:
        workcell.open_grippers()
        gm = workcell.geom_model.copy()
    finally:
        for k, o in enumerate(saved):
            workcell.set_gripper(k, o)
    n0 = len(gm.geometryObjects)
    owner = [workcell.geometry_arm(g) for g in range(n0)]
    for k in arms:
        f = workcell.model.frames[workcell.arm(k).tcp_frame_id]
        T = f.placement * pin.SE3(pin.utils.rpyToMatrix(0.0, np.pi / 2, 0.0), np.zeros(3))  # capsule z = TCP x
        gm.addGeometryObject(pin.GeometryObject(f"{workcell.arm(k).name}/{CARRIED}", f.parentJoint, f.parentFrame, T,
                                                coal.Capsule(float(radius), float(length))))
        owner.append(k)
    for i in range(n0, len(owner)):  # each capsule against the geometries of the other arms
        for g in range(n0):
            if owner[g] is not None and owner[g] != owner[i]:
                gm.addCollisionPair(pin.CollisionPair(g, i))
    return _with_margins(CollisionChecker(workcell, margin=0.0, geom_model=gm), owner, arm_margin,
                            _wall_ids(workcell), wall_margin)


def set_carried(checker: CollisionChecker, workcell: Workcell, arm: int, x_lo: float, x_hi: float,
                radius: float) -> None:
    """Resize the capsule of ``arm`` in a :func:`carrying_checker` in place: the segment from ``x_lo`` to
    ``x_hi`` [m] along the TCP's x axis, of ``radius`` [m] (as :func:`~lgp_binpick.pipeline_perception.
    carried_extent` measures it). The checker's broadphase sees the change at its next query."""
    import pinocchio as pin

    if not (np.isfinite([x_lo, x_hi, radius]).all() and x_hi >= x_lo and radius > 0):
        raise InvalidInputError(f"a carried capsule needs x_lo <= x_hi and radius > 0 [m], got {x_lo}, {x_hi}, {radius}")
    name = f"{workcell.arm(arm).name}/{CARRIED}"
    if not checker.geom_model.existGeometryName(name):
        raise InvalidInputError(f"the checker has no carried capsule for arm {arm} (it was built for other arms)")
    go = checker.geom_model.geometryObjects[checker.geom_model.getGeometryId(name)]
    f = workcell.model.frames[workcell.arm(arm).tcp_frame_id]
    go.placement = f.placement * pin.SE3(pin.utils.rpyToMatrix(0.0, np.pi / 2, 0.0), np.array([0.5 * (x_lo + x_hi), 0.0, 0.0]))
    cap = go.geometry
    cap.radius = float(radius)
    cap.halfLength = max(1e-4, 0.5 * float(x_hi - x_lo))
    cap.computeLocalAABB()


def fit_carried(checker: CollisionChecker, workcell: Workcell, q: np.ndarray, shapes: dict[int, tuple[float, float, float]],
                shrink: float = 0.8, steps: int = 8) -> dict[int, tuple[float, float, float]]:
    """Shrink, about each TCP, the carried capsules that collide at ``q`` until ``q`` is valid (``shapes``: arm
    -> its capsule (x_lo, x_hi, radius) [m] as set now). ``q`` is where the objects were lifted together,
    straight up from where they lay apart in the bin: the real objects do not touch the other hands there,
    so a capsule that does is larger than its object. Each step scales the offending capsules by ``shrink``;
    after ``steps`` they are left at the last size. Returns the sizes set."""
    names = {k: f"{workcell.arm(k).name}/{CARRIED}" for k in shapes}
    hits = checker.colliding_pairs(q, involving=list(names.values()))  # only the capsules' pairs
    bad = [k for k in shapes if any(names[k] in pair for pair in hits)]
    out = dict(shapes)
    for i in range(1, steps + 1):
        if not bad or checker.is_valid(q):
            break
        for k in bad:
            lo, hi, r = shapes[k]
            out[k] = (lo * shrink ** i, hi * shrink ** i, max(r * shrink ** i, 1e-4))
            set_carried(checker, workcell, k, *out[k])
    return out


def arm_arm_checker(workcell: Workcell, margin: float = 0.01) -> CollisionChecker:
    """A checker of the pairs between different arms only, with a safety ``margin`` [m].

    MuJoCo collides the convex hulls of the link meshes, which stand a few millimetres proud of the meshes
    Coal checks exactly; two arms that pass within the margin are treated as colliding.
    """
    chk = CollisionChecker(workcell, margin=margin)
    for cp_k, cp in enumerate(workcell.geom_model.collisionPairs):
        a1, a2 = workcell.geometry_arm(cp.first), workcell.geometry_arm(cp.second)
        if a1 is None or a2 is None or a1 == a2:
            chk.geom_data.deactivateCollisionPair(cp_k)
    return chk


def check_margins(arm_margin: float, wall_margin: float) -> None:
    """Raise :class:`~lgp_binpick.errors.InvalidInputError` unless both safety margins are finite distances
    >= 0 [m] (``PipelineConfig``, :func:`planning_checker`, :func:`carrying_checker`)."""
    for name, m in (("arm_margin", arm_margin), ("wall_margin", wall_margin)):
        if not (np.isfinite(m) and m >= 0):
            raise InvalidInputError(f"{name} must be a finite distance >= 0 [m], got {m}")


def check_sampling_budget(checks: int, time_limit: float) -> None:
    """Raise unless ``checks`` is a positive integer [collision checks] and ``time_limit`` a positive number
    of seconds (``PipelineConfig.sampling_checks``, ``sampling_time_limit``)."""
    if not isinstance(checks, int | np.integer) or isinstance(checks, bool) or checks < 1:
        raise InvalidInputError(f"sampling_checks must be a positive integer count of collision checks, got {checks!r}")
    if not (np.isfinite(time_limit) and time_limit > 0):
        raise InvalidInputError(f"sampling_time_limit must be a positive number of seconds (the wall-clock cap), got {time_limit}")


def check_sampling_resolution(resolution: float | None) -> None:
    """Raise :class:`~lgp_binpick.errors.InvalidInputError` unless ``resolution`` is None or a joint step > 0
    [rad] (``PipelineConfig.sampling_resolution``, ``LinearRoundPlanner(sampling_resolution=...)``)."""
    if resolution is not None and not (np.isfinite(resolution) and resolution > 0):
        raise InvalidInputError(f"sampling_resolution must be a joint step > 0 [rad] or None, got {resolution}")


def check_carry_speed(carry_speed: float | None) -> None:
    """Raise :class:`~lgp_binpick.errors.InvalidInputError` unless ``carry_speed`` is None or a fraction of
    the joint limits in (0, 1] (``PipelineConfig.carry_speed``, ``LinearRoundPlanner(carry_speed=...)``)."""
    if carry_speed is not None and not (np.isfinite(carry_speed) and 0.0 < carry_speed <= 1.0):
        raise InvalidInputError(f"carry_speed must be a fraction of the limits in (0, 1] or None, got {carry_speed}")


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
    """

    def __init__(self, workcell: Workcell, checker: CollisionChecker, speed: float = 0.5, resolution: float = 0.05,
                 hold: float = 0.5, sampler=None, sampling_checks: int = 15_000, arm_checker: CollisionChecker | None = None,
                 carry: tuple[float, float] | None = None, arm_margin: float = 0.01,
                 carry_shape: Callable[[Grasp], tuple[float, float, float] | None] | None = None,
                 fit_carried: bool = False, carry_speed: float | None = None, sampling_resolution: float | None = None,
                 wall_margin: float = 0.0, sampling_time_limit: float = 5.0):
        check_carry_speed(carry_speed)
        check_sampling_budget(sampling_checks, sampling_time_limit)
        check_sampling_resolution(sampling_resolution)
        self.sampling_resolution = None if sampling_resolution is None else float(sampling_resolution)
        self.carry_speed = None if carry_speed is None else float(carry_speed)
        self.carry = carry
        self.carry_shape = carry_shape
        self.fit_carried = bool(fit_carried)
        self.arm_margin = float(arm_margin)
        self.wall_margin = float(wall_margin)
        self._carrying_cache: dict[tuple[int, ...], tuple] = {}
        self.sampler = sampler
        self.arm_checker = arm_checker
        self.sampling_checks = int(sampling_checks)
        self.sampling_time_limit = float(sampling_time_limit)
        self.capped = 0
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

    def _checkers(self, carrying: Sequence[int], grasps: dict[int, Grasp] | None = None,
                  start: np.ndarray | None = None) -> tuple:
        """The (checker, sampler) of a step in which the arms ``carrying`` carry their objects (``grasps``:
        the grasp of each arm): with ``carry`` or ``carry_shape`` set, a :func:`carrying_checker` and a
        sampler on it (built once per arm set), each capsule sized by ``carry_shape`` of the arm's grasp
        where it gives a size, else ``carry``'s (length, radius) centred at the TCP; the arms with neither
        carry a capsule too small to touch anything. With ``fit_carried``, the capsules that make the step's
        ``start`` state collide are shrunk (:func:`fit_carried`). Otherwise, or when no arm carries, the
        planner's own."""
        if (self.carry is None and self.carry_shape is None) or not carrying:
            return self.checker, self.sampler
        key = tuple(sorted(carrying))
        # without ``carry``, a capsule too small to matter (the margin pairs make even a point reach 1 cm)
        length, radius = self.carry if self.carry is not None else (1e-4, 1e-4)
        if key not in self._carrying_cache:
            # the checkers are shared by the planners of one workcell (resized ones apart from fixed ones)
            shared = _CARRYING.setdefault(self.workcell, {})
            ck = (key, float(length), float(radius), self.arm_margin, self.wall_margin,
                  self.carry_shape is not None or self.fit_carried)
            if ck not in shared:
                shared[ck] = carrying_checker(self.workcell, key, length, radius, arm_margin=self.arm_margin,
                                              wall_margin=self.wall_margin)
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

    def plan(self, action: JointAction, space: ActionSpace) -> RoundPlanResult:
        """Plan ``action`` (its candidates in ``space``): all arms simultaneously, or in the staggered
        schedule the task level found for it (:meth:`ActionSpace.schedule`, when ``stagger`` is on). The
        fingers are left at the hand's largest opening (the state the task level checks joint feasibility in)."""
        try:
            return self._plan(action, space)
        finally:
            self.workcell.open_grippers()

    def _plan(self, action: JointAction, space: ActionSpace) -> RoundPlanResult:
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
                return self._plan_staggered(action, space, choice, delays, t0)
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
        for name, a, b, _ in moves:
            if name in ("grasp", "place"):
                continue  # holds
            qa, qb = w.compose(a, arms, q_now), w.compose(b, arms, q_now)
            checker, sampler = self._checkers(arms if name == "transfer" else (), grasps, start=qa)
            with checker.remembering():  # the step's geometry is set; see _plan_staggered
                if checker.motion_valid(qa, qb, self.resolution) and (
                        self.arm_checker is None or len(arms) < 2 or self.arm_checker.motion_valid(qa, qb, self.resolution)):
                    continue
                if sampler is None or name in ("descend", "lift") or not (checker.is_valid(qa) and checker.is_valid(qb)):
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


    def plan_rest(self, action: JointAction, space: ActionSpace, delays: Sequence[int], start: int) -> RoundPlanResult:
        """The steps from ``start`` on of ``action`` in the staggered schedule ``delays`` (per active arm):
        the rest of a round whose first ``start`` steps ran as planned. Its plan holds those steps' segments
        only (step ``t`` is segment ``t`` of the whole round). The caller checks the schedule first
        (:meth:`ActionSpace.schedule_feasible`)."""
        t0 = time.perf_counter()
        try:
            return self._plan_staggered(action, space, space.choice_of(action), delays, t0, start=start)
        finally:
            self.workcell.open_grippers()

    def _plan_staggered(self, action: JointAction, space: ActionSpace, choice, delays: Sequence[int], t0: float,
                        start: int = 0) -> RoundPlanResult:
        """Plan a joint action whose arms act in waves: arm ``k`` runs its pick (states
        :meth:`ActionSpace.arm_states`, phases approach ... retreat) ``delays[k]`` phases late, waiting at
        home before and after. Each step of the round is one straight joint segment of all active arms
        (min-jerk, timed by the slowest joint); a step in which some arm descends or lifts must be straight
        (a collision fails the plan); in the others, where the straight segment collides, the arms that move
        are sampled with the others as obstacles (an arm closing or opening its gripper holds still), and the
        sampled path is timed along itself (:func:`path_trajectory`). A step's phase name joins the phases of
        its arms (``transfer+approach``). With ``start`` > 0 only the steps from ``start`` on are checked and
        returned (:meth:`plan_rest`)."""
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
            moves.append((name, a, b, grip if any(x is not None for x in grip) else None, fixed, hold, carrying))
        paths: dict[int, np.ndarray] = {}
        t_sample = 0.0
        grasps = {c.arm: c.grasp for c in choice}

        def failed(status: RoundPlanStatus, name: str) -> RoundPlanResult:
            return RoundPlanResult(False, status, phase=name, timings_ms={
                "ik": (t_ik - t0) * 1e3, "check": (time.perf_counter() - t_ik) * 1e3 - t_sample, "sample": t_sample})

        for i, (name, a, b, _, fixed, _, carrying) in enumerate(moves):
            if i < start:
                continue
            qa, qb = w.compose(a, arms), w.compose(b, arms)
            checker, sampler = self._checkers(carrying, grasps, start=qa)
            if np.array_equal(a, b):
                if not checker.is_valid(qa):
                    return failed(RoundPlanStatus.COLLISION, name)
                continue
            # the step's geometry is set: the sampler repeats the straight segment's and the ends' checks
            with checker.remembering():
                if checker.motion_valid(qa, qb, self.resolution) and (
                        self.arm_checker is None or self.arm_checker.motion_valid(qa, qb, self.resolution)):
                    continue
                if sampler is None or fixed or not (checker.is_valid(qa) and checker.is_valid(qb)):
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
        for i, (name, a, b, grip, _, hold, _) in enumerate(moves):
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


# ------------------------------------------------------------------------------------------ world


class World(Protocol):
    """Where rounds are executed: the simulator, or the kinematic stand-in."""

    def object_poses(self) -> dict[int, np.ndarray]:
        """Poses (4, 4) of the objects still in the bin, by object id."""

    def depth_image(self) -> Any:
        """The cell camera's :class:`~lgp_binpick.camera.DepthImage`."""

    def execute(self, plan: RoundPlan, revise: Callable[[int], RoundPlan | None] | None = None) -> ExecutionOutcome:
        """Run a planned round; ``revise(i)``, if given, is called before every segment ``i`` > 0 and may
        return a plan for the rest of the round (see :meth:`~lgp_binpick.sim.executor.Executor.execute`)."""

    def object_fates(self) -> dict[int, tuple[str, np.ndarray | None]]:
        """Every object's place now, by object id: ``in_bin``, ``in_zone`` (resting in a drop zone) or
        ``elsewhere``, and its position (3,) [m] (None where the world does not know it)."""


class KinematicWorld:
    """No physics: a planned grasp of an object still in the bin delivers it; nothing else moves.

    Plans were collision-checked against the arms, table and bin by the planner, so the world reports no
    collisions. Use it for fast task-level studies; success rates from it are upper bounds, not results.
    """

    def __init__(self, problem: Problem):
        self.problem = problem
        self._poses = {o.id: np.array(o.T_world_object) for o in problem.objects}

    def object_poses(self) -> dict[int, np.ndarray]:
        return dict(self._poses)

    def depth_image(self):
        return None

    def object_fates(self) -> dict[int, tuple[str, np.ndarray | None]]:
        """Objects still in the bin at their poses; the delivered ones in a zone at no known position."""
        return {o.id: ("in_bin", self._poses[o.id][:3, 3].copy()) if o.id in self._poses else ("in_zone", None)
                for o in self.problem.objects}

    def execute(self, plan: RoundPlan, revise: Callable[[int], RoundPlan | None] | None = None) -> ExecutionOutcome:
        """Deliver the planned grasps' objects; ``revise`` is not called (nothing moves that a second look
        could see)."""
        succ, picked = {}, []
        for k in plan.arms:
            oid = plan.action.grasps[k].object_id
            ok = oid is not None and oid in self._poses
            succ[k] = ok
            if ok:
                picked.append(oid)
                del self._poses[oid]
        return ExecutionOutcome(succ, tuple(picked), (), plan.duration, 0.0, lifted=dict(succ))


def _sim_available() -> bool:
    import importlib.util

    return importlib.util.find_spec("lgp_binpick.sim") is not None and importlib.util.find_spec("lgp_binpick.sim.executor") is not None


def make_world(problem: Problem, executor: str = "auto", seed: int = 0) -> tuple[World, str]:
    """The execution world for ``problem`` and its name (``auto``: MuJoCo when available)."""
    if executor == "auto":
        executor = "mujoco" if _sim_available() else "kinematic"
    if executor == "kinematic":
        return KinematicWorld(problem), "kinematic"
    if not _sim_available():
        raise UnknownNameError("executor", "mujoco (lgp_binpick.sim is not installed)", ["kinematic"])
    from lgp_binpick.pipeline_sim import MujocoWorld

    return MujocoWorld(problem, seed=seed), "mujoco"


# ------------------------------------------------------------------------------------------ grasps


def visible(problem: Problem, oid: int, poses: dict[int, np.ndarray], grasp: Grasp, radius: float = 0.03) -> bool:
    """Whether nothing lies over ``grasp``: no other object's centre within ``radius`` [m] in the table
    plane and higher than the grasp (the gripper would land on it)."""
    for j, T in poses.items():
        if j == oid:
            continue
        if T[2, 3] > grasp.position[2] + 0.005 and np.linalg.norm(T[:2, 3] - grasp.position[:2]) < radius + 0.02:
            return False
    return True


def raised_grasps(grasps: Sequence[Grasp], z_min: float) -> list[Grasp]:
    """``grasps`` with every TCP below ``z_min`` [m] raised to it (the lowest TCP height that keeps the finger
    pads off the table, :func:`~lgp_binpick.pipeline_perception.lowest_tcp`)."""
    return [g if g.position[2] >= z_min else replace(g, position=(g.position[0], g.position[1], z_min)) for g in grasps]


def oracle_grasps(problem: Problem, poses: dict[int, np.ndarray], spacing: float = 0.01) -> list[Grasp]:
    """Oracle grasp proposals: each object's analytic top-down grasps at its current pose, visible ones."""
    out = []
    for o in problem.objects:
        if o.id not in poses:
            continue
        T = poses[o.id]
        # an object lying flat upside down is grasped from the top like one lying flat
        tilt = np.pi if T[2, 2] < -np.cos(np.radians(35)) else np.radians(35)
        for g in problem.spec(o).grasps(T, spacing, max_tilt=tilt, object_id=o.id):
            if visible(problem, o.id, poses, g):
                out.append(g)
    return out


# ------------------------------------------------------------------------------------------ the loop


class Pipeline:
    """The IMAPIP loop on one problem.

    Args:
        problem: the bin.
        config: stage choices and limits.
        seed: episode seed (policy choices).
        policy: a policy instance overriding ``config.policy`` (for user-defined policies).
        workcell, checker: reuse these (they are built from the problem's cell otherwise).
        world: reuse this execution world (built from ``config.executor`` otherwise).
    """

    def __init__(self, problem: Problem, config: PipelineConfig = PipelineConfig(), seed: int = 0,
                 policy: Policy | None = None, workcell: Workcell | None = None,
                 checker: CollisionChecker | None = None, world: World | None = None):
        self.problem = problem
        self.config = config
        self.seed = int(seed)
        self.policy = make_policy(config.policy) if policy is None else policy
        self.workcell = Workcell.load(problem.cell) if workcell is None else workcell
        self.checker = (planning_checker(self.workcell, config.arm_margin, config.wall_margin) if checker is None
                        else checker)
        if world is None:
            self.world, self.executor_name = make_world(problem, config.executor, self.seed)
        else:
            self.world, self.executor_name = world, type(world).__name__
        if config.grasps == "detector" and isinstance(self.world, KinematicWorld):
            raise InvalidInputError("grasps='detector' needs the camera's depth image, which the kinematic world (no "
                                    "physics, no rendering) does not have; use grasps='oracle' with executor='kinematic', "
                                    "or executor='mujoco'")
        self.rng = np.random.default_rng(self.seed)
        self.arm_checker = None  # the planning checker carries the arm-arm margin
        self.cache = ReachabilityCache(config.action_space.cache_resolution)
        self.planner = self._make_planner()
        self._detector = None
        # this round's depth image, its surface points and its object segments (detector grasps)
        self._image = self._points = self._labels = None
        self._shapes: dict[tuple, Any] = {}
        self._hand_shape = None  # the hand model of the perception stages (:attr:`_hand`)
        self._failed: set[tuple] = set()
        self._object_failures: dict[int, int] = {}
        # positions of the grasps that failed in the round before (``failed_radius``)
        self._failed_before = np.zeros((0, 3))
        #: the round plans handed to the world, in order (``motion_file.episode_trajectory`` joins them)
        self.plans: list[RoundPlan] = []
        #: the planned configuration (nq,) [rad] of all arms now: where the last round of each arm ended (its
        #: park pose, or home); the next round starts there
        self.arm_state = self.workcell.q_home.copy()
        self._pushed: set[tuple[int, int]] = set()  # wall-push starts tried (1 cm cells)
        self._n_pushes = 0  # wall pushes executed
        self._warm_up()
        self.record = EpisodeRecord(problem.cell.name, problem.name, self.policy.name or type(self.policy).__name__,
                                    self.seed, len(problem.objects), config.grasps, config.planner, self.executor_name)

    def _warm_up(self) -> None:
        """Build the per-arm IK models and caches once, outside the timed rounds."""
        from lgp_binpick.kinematics import arm_model
        from lgp_binpick.task.actions import _home_tcp, _shoulder

        for k in range(self.workcell.n_arms):
            arm_model(self.workcell, k)
            _home_tcp(self.workcell, k)
            _shoulder(self.workcell, k)
        if hasattr(getattr(self.planner, "__self__", None), "warm_up"):
            self.planner.__self__.warm_up()  # the optimiser's programs, outside the timed rounds
        if self.policy.name == "clearance":
            self.checker.convex_geometry_model()
        if self.config.action_space.check_segments and self.workcell.n_arms > 1:
            import itertools

            from lgp_binpick.task.actions import pair_checker

            for a, b in itertools.combinations(range(self.workcell.n_arms), 2):
                pair_checker(self.checker, a, b)
        if self.config.planner in ("sampling", "round"):
            import lgp_binpick.motion.retime  # noqa: F401  (TOPPRA's first import takes about a second)

    def _make_planner(self) -> Callable[[JointAction, ActionSpace], RoundPlanResult]:
        sampler = None
        if self.config.planner in ("sampling", "optimised", "round"):
            from lgp_binpick.motion.sampling import SamplingPlanner

            sampler = SamplingPlanner(self.workcell, self.checker)
        linear = LinearRoundPlanner(self.workcell, self.checker, sampler=sampler, sampling_checks=self.config.sampling_checks,
                                    sampling_time_limit=self.config.sampling_time_limit,
                                    arm_checker=self.arm_checker, carry=self.config.carry_capsule,
                                    arm_margin=self.config.arm_margin, wall_margin=self.config.wall_margin,
                                    carry_shape=self._carried_shape if self.config.carry_from_image else None,
                                    fit_carried=self.config.fit_carried, carry_speed=self.config.carry_speed,
                                    sampling_resolution=self.config.sampling_resolution)
        self._linear = linear  # re-plans the rest of a staggered round (second_look)
        if self.config.planner == "optimised":
            from lgp_binpick.pipeline_optimise import OptimisingRoundPlanner

            return OptimisingRoundPlanner(self.workcell, self.checker, linear).plan
        if self.config.planner == "round":
            from lgp_binpick.pipeline_round import OptimisedRoundPlanner, round_stage_config

            return OptimisedRoundPlanner(self.workcell, self.checker, linear, round_stage_config(self.config)).plan
        return linear.plan

    def propose(self) -> list[Grasp]:
        """Grasp proposals of this round, raised where needed so the finger pads stay off the table."""
        self._image = self._points = self._labels = None  # a new round: a new observation
        self._shapes = {}
        poses = self.world.object_poses()
        if self.config.grasps == "oracle":
            gs = oracle_grasps(self.problem, poses)
        else:
            if self._detector is None:
                from lgp_binpick.pipeline_perception import make_detector

                self._detector = make_detector(self.problem, tilt=self.config.tilt_grasps, tilt_window=self.config.tilt_window,
                                               width_from_image=self.config.width_from_image,
                                               narrow_margins=self.config.narrow_openings,
                                               threads=self.config.threads, dtype=self.config.dtype)
            image = self.world.depth_image()
            gs = self._detector(image)
            self._image = image
            gs = self._discount_off_floor(gs)
            gs = self._discount_unbalanced(gs)
        return self._usable(gs)

    @property
    def _hand(self):
        """The cell's hand as the perception stages model it
        (:class:`~lgp_binpick.perception.postprocess.GripperShape`, once)."""
        if self._hand_shape is None:
            from lgp_binpick.perception.postprocess import GripperShape

            self._hand_shape = GripperShape(max_opening=self.problem.cell.gripper.max_opening)
        return self._hand_shape

    @property
    def _z_min(self) -> float:
        """The lowest TCP height [m] of a top-down grasp over the table
        (:func:`~lgp_binpick.pipeline_perception.lowest_tcp`)."""
        from lgp_binpick.pipeline_perception import lowest_tcp

        return lowest_tcp(self.problem.cell.table_top, self._hand)

    def _raised(self, gs: Sequence[Grasp]) -> list[Grasp]:
        """``gs`` raised where needed so the finger pads stay off the table (:attr:`_z_min`)."""
        return raised_grasps(gs, self._z_min)

    def _usable(self, gs: Sequence[Grasp]) -> list[Grasp]:
        """Proposals raised where needed so the finger pads stay off the table, without those that failed."""
        gs = [g for g in self._raised(gs) if self._grasp_key(g) not in self._failed
              and self._object_failures.get(g.object_id, 0) < self.config.max_object_failures]
        r = self.config.failed_radius
        if r > 0 and len(self._failed_before):
            F = self._failed_before[:, :2]
            gs = [g for g in gs if np.min(np.linalg.norm(F - np.asarray(g.position)[:2], axis=1)) >= r]
        return gs

    def _carried_shape(self, grasp: Grasp) -> tuple[float, float, float] | None:
        """The capsule of the object ``grasp`` would carry, from this round's depth image
        (:func:`~lgp_binpick.pipeline_perception.carried_extent`, once per grasp); None without an image."""
        if self.config.grasps != "detector" or self._round_image() is None:
            return None
        key = self._pose_key(grasp)
        if key not in self._shapes:
            from lgp_binpick.pipeline_perception import carried_extent

            self._shapes[key] = carried_extent(grasp, self._points, self._image.camera, self.problem.cell.table_top,
                                               inside=self._bin_floor())
        return self._shapes[key]

    def _one_object(self, a: Grasp, b: Grasp) -> bool:
        """Whether grasps ``a`` and ``b`` may be on one object: at most ``max_object_length`` apart, with no
        floor seen between them in this round's depth image
        (:func:`~lgp_binpick.pipeline_perception.floor_between`, once per pair; False without an image)."""
        # keyed by identity (the task level asks for the same pairs many times); the entry holds the two
        # grasps, so that their ids are not reused within the round
        key = ("floor", min(id(a), id(b)), max(id(a), id(b)))
        hit = self._shapes.get(key)
        if hit is None:
            same = False
            if (float(np.linalg.norm(np.asarray(a.position) - np.asarray(b.position))) <= self.config.max_object_length
                    and self._round_image() is not None):
                from lgp_binpick.pipeline_perception import floor_between

                same = not floor_between(a, b, self._points, self._image.camera, self.problem.cell.table_top)
            hit = (a, b, same)
            self._shapes[key] = hit
        return hit[2]

    def _touching(self, a: Grasp, b: Grasp) -> bool:
        """Whether the objects under grasps ``a`` and ``b`` touch in this round's depth image (False where
        either is not seen on an object, or without an image)."""
        ra, rb = self._region(a), self._region(b)
        if ra is None or rb is None:
            return False
        from lgp_binpick.pipeline_perception import regions_touch

        return regions_touch(ra, rb)

    def _region(self, grasp: Grasp):
        """:func:`~lgp_binpick.pipeline_perception.seen_region` of ``grasp`` in this round's image (once per
        grasp), None without an image."""
        image = self._round_image()
        if image is None:
            return None
        key = ("region",) + self._pose_key(grasp)
        if key not in self._shapes:
            from lgp_binpick.pipeline_perception import seen_region

            self._shapes[key] = seen_region(grasp, self._points, image.camera, self.problem.cell.table_top,
                                            inside=self._bin_floor())
        return self._shapes[key]

    def _round_image(self):
        """This round's depth image, its surface points computed once; None if the round has none (the
        oracle's grasps read no image: it is taken here then, from the world, if it has a camera)."""
        if self._image is None:
            if not hasattr(self.world, "depth_image") or isinstance(self.world, KinematicWorld):
                return None
            self._image = self.world.depth_image()
        if self._points is None:
            from lgp_binpick.perception.postprocess import surface_points

            self._points = surface_points(self._image.depth, self._image.camera)
        return self._image

    def _segment_of(self, grasp: Grasp) -> int | None:
        """The depth-image segment (:func:`~lgp_binpick.pipeline_perception.object_segments`, computed once
        per image) that ``grasp`` is on; None without an image or off every object."""
        from lgp_binpick.pipeline_perception import segment_of

        labels = self._round_labels()
        return None if labels is None else segment_of(grasp, labels, self._image.camera)

    def _round_labels(self) -> np.ndarray | None:
        """This round's depth-image segments (:func:`~lgp_binpick.pipeline_perception.object_segments` over
        the bin floor, computed once per image); None without an image."""
        from lgp_binpick.pipeline_perception import object_segments

        if self._round_image() is None:
            return None
        if self._labels is None:
            self._labels = object_segments(self._points, self.problem.cell.table_top, inside=self._bin_floor())
        return self._labels

    def _bin_floor(self, inset: float = 0.003) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) [m] of the bin's floor, ``inset`` in from the walls."""
        return self.problem.cell.bin.floor_bounds(inset)

    @staticmethod
    def _pose_key(grasp: Grasp) -> tuple:
        return (tuple(np.asarray(grasp.position).tolist()), float(grasp.yaw), tuple(np.asarray(grasp.approach).tolist()))

    @staticmethod
    def _grasp_key(g: Grasp) -> tuple:
        """Grasps within 5 mm share a key: a grasp that failed is not proposed again while its object stays."""
        return tuple(np.round(np.asarray(g.position) / 0.005).astype(int).tolist())

    def second_look(self, plan: RoundPlan, space: ActionSpace, look: dict) -> Callable[[int], RoundPlan | None] | None:
        """The executor's ``revise`` callback of a staggered ``plan`` (``PipelineConfig.second_look``), None
        where there is nothing to look for (a simultaneous round, or no detector).

        Before the segment in which the second wave sets out (the first wave is then over its drop zones,
        still holding its objects), it takes a new depth image. A second-wave grasp under which the seen
        surface changed by more than ``look_tolerance`` is replaced: by one of the new image's detections
        nearest to it (within ``look_radius``, up to three per arm, nearest first) that its arm reaches and
        with which the whole joint action still passes :meth:`ActionSpace.schedule_feasible` for the round's
        delays; the rest of the round is then planned again from that segment on
        (:meth:`LinearRoundPlanner.plan_rest`, at most three times). An arm for which no detection fits keeps
        its grasp; where none fits at all, the plan is kept. ``look`` receives what
        happened: ``looked``, ``revised`` (arms), ``revise_ms``, ``perception_ms`` and ``plan`` (the round as
        executed, first part and re-planned rest joined)."""
        if not (self.config.second_look and self.config.grasps == "detector" and plan.delays and len(set(plan.delays)) > 1):
            return None
        from lgp_binpick.perception.postprocess import surface_points
        from lgp_binpick.pipeline_perception import surface_change
        from lgp_binpick.task.actions import Candidate

        start = min(d for d in plan.delays if d > 0)  # step t of the round is segment t
        image0 = self._round_image()
        heights0 = self._points[..., 2]
        choice = space.choice_of(plan.action)
        late = [c for c, d in zip(choice, plan.delays, strict=True) if d > 0]
        look.update(looked=False, revised=(), revise_ms=0.0, perception_ms=0.0)

        def revise(i: int) -> RoundPlan | None:
            if i != start:
                return None
            t0 = time.perf_counter()
            image = self.world.depth_image()
            points = surface_points(image.depth, image.camera)
            look["looked"] = True
            moved = [c for c in late if surface_change(c.grasp, heights0, points[..., 2], image0.camera)
                     > self.config.look_tolerance]
            if not moved:
                look["perception_ms"] = (time.perf_counter() - t0) * 1e3
                return None
            new = self._usable(self._detector(image))
            t1, c1 = time.perf_counter(), time.thread_time()
            look["perception_ms"] = (t1 - t0) * 1e3
            # this round's image is the new one now: the re-planned second wave's carried objects are sized
            # from it (the first wave's are memoised from the first image)
            self._image, self._points, self._labels = image, points, None

            def key(g: Grasp, fallback: int) -> int:
                # with segment_objects, the object a second-wave grasp is on is its segment of the new image
                # (a range of its own: the first image's segments are other numbers)
                seg = self._segment_of(g) if self.config.segment_objects else None
                return fallback if seg is None else LOOK_SEGMENT_KEY + seg

            options: dict[int, list[Candidate]] = {}
            for j, c in enumerate(moved):
                near = sorted((float(np.linalg.norm(g.position[:2] - c.grasp.position[:2])), n, g) for n, g in enumerate(new))
                opts = []
                for dist, n, g in near:
                    if dist > self.config.look_radius or len(opts) == 3:
                        break
                    r = reach(self.workcell, self.checker, c.arm, g, self.config.action_space, self.cache)
                    if r.success:
                        opts.append(Candidate(c.arm, g, r.q_pregrasp, r.q_grasp, key(g, -1 - 1000 * j - n)))
                options[c.arm] = opts
            # per arm: the new options nearest first, then its first grasp (kept if no new one fits with the
            # others); the arms that did not move keep theirs
            per_arm: list[list[Candidate]] = [[] for _ in range(self.workcell.n_arms)]
            for c, d in zip(choice, plan.delays, strict=True):
                kept = replace(c, object_key=key(c.grasp, c.object_key)) if d > 0 else c
                per_arm[c.arm] = options.get(c.arm, []) + [kept]
            out = None
            if any(options.values()):
                sub = ActionSpace(self.workcell, self.checker, per_arm, self.config.action_space)
                sub.arm_checker, sub.cache = space.arm_checker, self.cache
                tries = 0
                for combo in itertools.product(*(per_arm[c.arm] for c in choice)):
                    if all(a.grasp is b.grasp for a, b in zip(combo, choice, strict=True)) or tries == 3:
                        break  # back at the first plan, or three re-plans failed
                    if sub.schedule_feasible(combo, plan.delays):
                        tries += 1
                        r = self._linear.plan_rest(sub.action(combo), sub, plan.delays, start)
                        log.debug("second look: re-planned rest %s (%s)", r.status, r.phase)
                        if r.success:
                            out = r.plan
                            look["revised"] = tuple(a.arm for a, b in zip(combo, choice, strict=True) if a.grasp is not b.grasp)
                            look["plan"] = RoundPlan(out.action, plan.segments[:start] + out.segments, plan.timings_ms,
                                                     delays=plan.delays)
                            break
            look["revise_ms"] = (time.perf_counter() - t1) * 1e3
            look["revise_cpu_ms"] = (time.thread_time() - c1) * 1e3
            log.debug("second look at step %d: arms %s moved, %s options, revised %s", start, [c.arm for c in moved],
                      {k: len(v) for k, v in options.items()}, look["revised"])
            return out

        return revise

    def _choose(self, grasps: Sequence[Grasp], index: int, by_segment: bool = False) -> tuple[ActionSpace, Selection]:
        """The round's action space over ``grasps`` and the policy's choice, planned (with its fallbacks).
        ``by_segment``: grasps on one depth-image segment count as one object (as with ``segment_objects``)."""
        space = ActionSpace.build(self.workcell, self.checker, grasps, self.config.action_space, self.cache,
                                  arm_checker=self.arm_checker,
                                  object_of=self._segment_of if (self.config.segment_objects or by_segment) else None)
        if self.config.touching_same_wave:
            space.touching = self._touching
        if self.config.floor_between:
            space.one_object = self._one_object
        ctx = TaskContext(space, self.rng, index, self.config.max_actions)
        sel = choose_and_plan(self.policy, ctx, lambda a: self.planner(a, space),
                              self.config.max_attempts, max_fallback_attempts=self.config.max_fallback_attempts)
        return space, sel

    def _discount_unbalanced(self, grasps: Sequence[Grasp]) -> list[Grasp]:
        """``grasps`` with each quality divided by ``1 + (d / balance_length)^2``, ``d`` the lever of the
        grasp's depth-image region about its closing axis (:func:`~lgp_binpick.pipeline_perception.lever_arm`
        to the region's :func:`~lgp_binpick.pipeline_perception.segment_centroids`), and, for each grasp
        with a lever over ``balance_slide`` [m], one slid along the object towards its centroid
        (:meth:`_slide_to_centroid`) where the image shows the hand can take it there. Unchanged with
        ``balance_length`` 0, without an image, or for a grasp on no region."""
        from lgp_binpick.pipeline_perception import lever_arm, segment_centroids

        L = self.config.balance_length
        labels = self._round_labels() if L > 0 else None
        if labels is None:
            return list(grasps)
        centroids = segment_centroids(self._points, labels, self._image.camera, self.problem.cell.table_top)
        def ranked(g: Grasp, d: float) -> Grasp:  # a slid grasp keeps its source's quality
            return replace(g, quality=g.quality / (1.0 + (d / L) ** 2))

        out: list[Grasp] = []
        slid: list[Grasp] = []
        for g in grasps:
            seg = self._segment_of(g)
            d = lever_arm(g, centroids[seg]) if seg is not None else float("nan")
            if not np.isfinite(d):
                out.append(g)
                continue
            out.append(ranked(g, d))
            if d > self.config.balance_slide:
                s = self._slide_to_centroid(g, seg, centroids[seg])
                if s is not None and all(np.linalg.norm(s.position - x.position) > 0.005 for x in slid):
                    slid.append(ranked(s, lever_arm(s, centroids[seg])))
        return out + slid

    def _slide_to_centroid(self, grasp: Grasp, segment: int, centroid: np.ndarray,
                           fractions: tuple[float, ...] = (1.0, 0.75, 0.5)) -> Grasp | None:
        """``grasp`` moved along the horizontal axis across its closing direction by ``fractions`` of the way
        to where its closing axis passes through ``centroid``, the first that stays on the grasp's
        depth-image ``segment``, where the object seen along the closing line is as wide as the grasp
        (within 1 cm: :func:`~lgp_binpick.pipeline_perception.seen_width`) and the hand model gives it a
        height with grip (:func:`~lgp_binpick.pipeline_perception.grasp_height`, tilted to the surface with
        ``tilt_grasps``); None where none does."""
        from lgp_binpick.pipeline_perception import across_closing, grasp_height, seen_width, tilt_to_surface

        heights, cam, floor = self._points[..., 2], self._image.camera, self.problem.cell.table_top
        shape = self._hand
        a = across_closing(grasp)
        p = np.asarray(grasp.position, float)
        shift = float((np.asarray(centroid, float) - p[:2]) @ a)
        for f in fractions:
            q = p.copy()
            q[:2] += f * shift * a
            g = replace(grasp, position=q, approach=np.array([0.0, 0.0, -1.0]), opening=None)
            if self._segment_of(g) != segment:
                continue
            w = seen_width(g, heights, cam, floor, shape.max_opening)
            if w is None or abs(w - float(grasp.width)) > 0.01:
                continue
            g, grip = grasp_height(replace(g, width=min(w, shape.max_width)), heights, cam, shape, floor, self._z_min,
                                   margins=self.config.narrow_openings)
            if grip < shape.min_grip:
                continue
            return tilt_to_surface(g, self._points, cam, window=self.config.tilt_window) if self.config.tilt_grasps else g
        return None

    def _discount_off_floor(self, grasps: Sequence[Grasp]) -> list[Grasp]:
        """``grasps`` with the quality of those whose finger pads would not come down on floor seen in this
        round's depth image multiplied by ``off_floor_quality`` (:func:`~lgp_binpick.pipeline_perception.pads_on_floor`)."""
        from lgp_binpick.pipeline_perception import pads_on_floor

        w = self.config.off_floor_quality
        if w == 1.0 or self._round_image() is None:
            return list(grasps)
        heights = self._points[..., 2]
        floor = self.problem.cell.table_top
        return [g if pads_on_floor(g, heights, self._image.camera, self._hand, floor) else replace(g, quality=g.quality * w)
                for g in grasps]

    def _segment_grasps(self) -> list[Grasp]:
        """Principal-axis grasps on this round's depth-image regions
        (:func:`~lgp_binpick.pipeline_perception.segment_grasps`); none without an image."""
        from lgp_binpick.pipeline_perception import segment_grasps

        labels = self._round_labels()
        if labels is None:
            return []
        return segment_grasps(self._points, labels, self._image.camera, self._hand, self.problem.cell.table_top, self._z_min,
                              margins=self.config.narrow_openings)

    def _wall_push(self, common: dict) -> RoundRecord | None:
        """A push round (``PipelineConfig.wall_push``): the first of this round's
        :func:`~lgp_binpick.pipeline_push.wall_pushes` not tried before in the episode that an arm can
        plan (:func:`~lgp_binpick.pipeline_push.plan_wall_push`), executed; None if there is none. The
        search's time is added to the round's motion planning in ``common`` (the round's record fields)."""
        from lgp_binpick.pipeline_push import plan_wall_push, wall_pushes

        t0, c0 = time.perf_counter(), time.thread_time()
        labels = self._round_labels()
        if labels is None:
            return None
        pushes = wall_pushes(self._points, labels, self.problem.cell.bin, self.problem.cell.table_top, self._z_min)
        found = None
        for push in pushes:
            key = tuple(np.round(np.asarray(push.start) / 0.01).astype(int).tolist())
            if key in self._pushed:
                continue
            self._pushed.add(key)
            for k in range(self.workcell.n_arms):
                if not np.array_equal(self.arm_state, self.workcell.q_home):
                    break  # a push starts with every arm at home (the arms' park poses are not its start)
                r = plan_wall_push(self._linear, k, push, self.rng)
                log.debug("wall push at %s by arm %d: %s", push.start, k, r.reason or "planned")
                if r.success:
                    found = r.plan
                    break
            if found is not None:
                break
        common.update(motion_ms=common["motion_ms"] + (time.perf_counter() - t0) * 1e3,
                      cycle_cpu_ms=common["cycle_cpu_ms"] + (time.thread_time() - c0) * 1e3)
        if found is None:
            return None
        out = self.world.execute(found)
        self.plans.append(found)
        self._n_pushes += 1
        return RoundRecord(status="pushed", arms=found.arms, exec_s=out.duration, collisions=tuple(out.collisions),
                           in_bin=len(self.world.object_poses()), elsewhere=out.elsewhere, **common)

    def step(self, index: int) -> RoundRecord:
        """One round; its record counts the OMPL queries the wall-clock cap stopped (``capped``)."""
        n_capped = self._linear.capped
        r = self._step(index)
        return replace(r, capped=self._linear.capped - n_capped)

    def _step(self, index: int) -> RoundRecord:
        t0 = time.perf_counter()
        self._linear.state = self.arm_state  # every arm starts its round where its last one ended
        grasps = self.propose()
        t1 = time.perf_counter()
        c1 = time.thread_time()
        space, sel = self._choose(grasps, index)
        task_ms, ik_ms, plan_ms, attempts = space.build_ms + sel.task_ms, space.ik_ms, sel.plan_ms, list(sel.attempts)
        n_segment = 0
        if not sel.success and self.config.segment_fallback and self._detector is not None:
            t2, c2 = time.perf_counter(), time.thread_time()
            extra = self._usable(self._segment_grasps())
            t1 += time.perf_counter() - t2  # perception, not planning
            c1 += time.thread_time() - c2
            if extra:
                n_segment = len(extra)
                grasps = list(grasps) + extra
                # the fallback's grasps run along whole objects: those on one segment are one object, so two
                # arms are not sent to the two ends of one
                space, sel = self._choose(grasps, index, by_segment=True)
                task_ms += space.build_ms + sel.task_ms
                ik_ms += space.ik_ms
                plan_ms += sel.plan_ms
                attempts += list(sel.attempts)
        cycle_cpu_ms = (time.thread_time() - c1) * 1e3
        common = dict(index=index, grasps=len(grasps), candidates=space.sizes, task_ms=task_ms, ik_ms=ik_ms,
                      motion_ms=plan_ms, cycle_cpu_ms=cycle_cpu_ms, perception_ms=(t1 - t0) * 1e3,
                      attempts=tuple((a.action.active_arms, a.status) for a in attempts), segment_grasps=n_segment)
        if not sel.success:
            self._failed_before = np.zeros((0, 3))  # no grasp failed in this round
            if self.config.wall_push and self._n_pushes < self.config.max_pushes:
                pushed = self._wall_push(common)
                if pushed is not None:
                    return pushed
            status = "no_grasp" if space.empty else "planning_failed"
            return RoundRecord(status=status, in_bin=len(self.world.object_poses()), **common)
        plan: RoundPlan = sel.outcome.plan
        look: dict = {}
        revise = self.second_look(plan, space, look)
        out = self.world.execute(plan) if revise is None else self.world.execute(plan, revise=revise)
        plan = look.get("plan", plan)  # as executed (the second look may have re-planned its rest)
        self.arm_state = self.arm_state.copy()
        self.arm_state[self.workcell.arm_indices(plan.arms)] = plan.segments[-1].trajectory.q[-1]
        common["perception_ms"] += look.get("perception_ms", 0.0)
        common["cycle_cpu_ms"] += look.get("revise_cpu_ms", 0.0)
        self.plans.append(plan)
        arms = plan.arms
        failed = [plan.action.grasps[k] for k in arms if not out.success.get(k, False)]
        self._failed_before = np.array([g.position for g in failed], float).reshape(-1, 3)
        for g in failed:
            self._failed.add(self._grasp_key(g))
            if g.object_id is not None:
                self._object_failures[g.object_id] = self._object_failures.get(g.object_id, 0) + 1
        return RoundRecord(
            status="executed", arms=arms, objects=tuple(plan.action.grasps[k].object_id for k in arms),
            success=tuple(bool(out.success.get(k, False)) for k in arms),
            openings=tuple(round(grasp_opening(self.workcell, plan.action.grasps[k]), 4) for k in arms),
            widths=tuple(round(float(plan.action.grasps[k].width), 4) for k in arms),
            qualities=tuple(round(float(plan.action.grasps[k].quality), 4) for k in arms),
            poses=tuple(_grasp_pose(plan.action.grasps[k]) for k in arms),
            lifted=tuple(bool(out.lifted[k]) for k in arms) if out.lifted else (), picked=tuple(out.picked),
            lost_phase=tuple(out.lost_phase.get(k) for k in arms) if out.lost_phase else (),
            **{key: tuple(getattr(out, key).get(k) for k in arms) if getattr(out, key) else ()
               for key in ("aimed_at", "closed_on", "touched_open", "failure")},
            fell_back=sel.fell_back, motion_stages_ms=dict(sel.outcome.timings_ms), exec_s=out.duration,
            collisions=tuple(out.collisions), in_bin=len(self.world.object_poses()), elsewhere=out.elsewhere,
            delays=plan.delays, looked=look.get("looked", False), revised=look.get("revised", ()),
            revise_ms=look.get("revise_ms", 0.0), **common)

    def left_reasons(self) -> dict[int, str]:
        """Why each object still in the bin was not picked, judged on the oracle's analytic grasps at its
        pose now: ``no_top_grasp`` (tilted or standing), ``covered`` (another object lies over all its
        grasps), ``failed`` (its grasps failed ``max_object_failures`` times), ``unreachable`` (no arm
        reaches any of its visible grasps without collision, :func:`~lgp_binpick.task.reach`, the fingers
        closing onto it checked as well, ``ActionSpaceConfig.check_closing``, whatever the loop used),
        ``missed`` (some arm reaches one: the loop's grasps did not get it)."""
        poses = self.world.object_poses()
        judge = dataclasses.replace(self.config.action_space, check_closing=True)
        cache = ReachabilityCache(judge.cache_resolution)  # the loop's cache holds verdicts without that check
        out = {}
        for o in self.problem.objects:
            if o.id not in poses:
                continue
            T = poses[o.id]
            tilt = np.pi if T[2, 2] < -np.cos(np.radians(35)) else np.radians(35)
            gs = self.problem.spec(o).grasps(T, 0.01, max_tilt=tilt, object_id=o.id)
            # raised as the loop raises its proposals: a flat object's grasp at its own height puts the pads in the table
            seen = self._raised([g for g in gs if visible(self.problem, o.id, poses, g)])
            if not gs:
                out[o.id] = "no_top_grasp"
            elif not seen:
                out[o.id] = "covered"
            elif self._object_failures.get(o.id, 0) >= self.config.max_object_failures:
                out[o.id] = "failed"
            else:
                ok = any(reach(self.workcell, self.checker, k, g, judge, cache).success
                         for g in seen for k in range(self.workcell.n_arms))
                out[o.id] = "missed" if ok else "unreachable"
        return out

    def run(self, progress: Callable[[RoundRecord], None] | None = None) -> EpisodeRecord:
        """Rounds until the bin is empty, nothing was executed ``max_idle_rounds`` times in a row, or
        ``max_rounds``. ``progress`` is called after every round."""
        t0 = time.perf_counter()
        idle = 0
        rec = self.record
        for i in range(self.config.max_rounds):
            if not self.world.object_poses():
                rec.stop_reason = "bin_empty"
                break
            r = self.step(i)
            rec.rounds_detail.append(r)
            if progress is not None:
                progress(r)
            idle = idle + 1 if (r.status != "executed" or not r.picked) else 0
            if idle >= self.config.max_idle_rounds:
                rec.stop_reason = "no_grasp" if r.status == "no_grasp" else "no_progress"
                break
        else:
            rec.stop_reason = "max_rounds"
        if not rec.stop_reason:
            rec.stop_reason = "bin_empty"
        if not self.world.object_poses():
            rec.stop_reason = "bin_empty"
        rec.left = self.left_reasons()
        rec.final, rec.final_positions = final_states(self.world, [o.id for o in self.problem.objects],
                                                      {i for r in rec.rounds_detail for i in r.picked})
        rec.wall_s = time.perf_counter() - t0
        log.info("%s/%s seed %d: %d/%d picked in %d rounds (%s)", rec.problem, rec.policy, rec.seed, rec.picked,
                 rec.objects, rec.rounds, rec.stop_reason)
        return rec


def final_states(world: World, ids: Sequence[int], picked: set[int]) -> tuple[dict[int, str], dict[int, tuple[float, float, float] | None]]:
    """Each object's (``ids``) :data:`FINAL_STATES` entry and its position rounded to a millimetre [m].

    ``picked`` are the objects whose pick the world confirmed; an object in a zone that was not picked was
    ``carried`` there. A world without :meth:`World.object_fates` tells only which objects are in the bin:
    the others are then ``picked`` or, not knowing where they are, ``elsewhere``.
    """
    if hasattr(world, "object_fates"):
        fates = world.object_fates()
    else:
        poses = world.object_poses()
        fates = {i: ("in_bin", poses[i][:3, 3]) if i in poses else ("elsewhere", None) for i in ids}
    states, positions = {}, {}
    for i, (where, p) in sorted(fates.items()):
        if i in picked:
            states[i] = "picked"
        else:
            states[i] = {"in_zone": "carried", "in_bin": "in_bin"}.get(where, "elsewhere")
        positions[i] = None if p is None else tuple(round(float(v), 3) for v in p)
    return states, positions


def clear_bin(problem: Problem, config: PipelineConfig = PipelineConfig(), seed: int = 0, policy: Policy | None = None,
              progress: Callable[[RoundRecord], None] | None = None, **kwargs) -> EpisodeRecord:
    """Clear one bin with the IMAPIP loop and return its record."""
    return Pipeline(problem, config, seed, policy, **kwargs).run(progress)
