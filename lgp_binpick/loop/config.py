"""The loop's configuration: :class:`PipelineConfig`, nested by stage.

A :class:`PipelineConfig` holds one small config per stage — :class:`PerceptionConfig` (where the grasps come
from and what the depth image is used for), :class:`TaskConfig` (the policy and the action space),
:class:`MotionConfig` (the planner, its budget, margins and carried-object model) and :class:`ExecutionConfig`
(the world that executes) — and the episode's limits (``max_rounds``, ``max_idle_rounds``) at the top level.
Every config is a frozen dataclass that validates in ``__post_init__``; units are in brackets.

Three methods read and write a config as data, for presets and the command line:

* :meth:`PipelineConfig.to_dict` / :meth:`PipelineConfig.from_dict`: nested dicts (JSON-ready), an unknown key
  an :class:`~lgp_binpick.errors.InvalidInputError` naming it and the valid keys;
* :meth:`PipelineConfig.with_overrides`: ``{"task.policy": "distance", "motion.arm_margin": "0.02"}``, dotted
  paths, values given as strings parsed to the field's type.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from lgp_binpick.errors import InvalidInputError, UnknownNameError
from lgp_binpick.motion.checkers import check_margins
from lgp_binpick.motion.linear import (
    check_carry_speed,
    check_sampled_carriers,
    check_sampling_budget,
    check_sampling_resolution,
)
from lgp_binpick.perception import check_torch_settings
from lgp_binpick.perception.proposals import check_window
from lgp_binpick.task import ActionSpaceConfig
from lgp_binpick.task.actions import GRASP_OPEN_MARGIN
from lgp_binpick.task.policies import check_together

#: grasp sources: ``oracle`` (the stand-ins' analytic grasps at the simulator's object poses) or ``detector``
#: (GR-ConvNet on the depth image)
GRASP_SOURCES = ("oracle", "detector")
#: ``linear``: straight joint motions only; ``sampling``: straight first, OMPL (BIT*) where it collides;
#: ``optimised``: ``sampling``, then the sampled segments refined by the CasADi optimiser
#: (:mod:`lgp_binpick.motion.optimising_planner`); ``round``: ``sampling``, then the whole round optimised as one
#: time-optimal NLP of all active arms, the sampling plan its fallback (:mod:`lgp_binpick.motion.round_planner`)
PLANNERS = ("sampling", "linear", "optimised", "round")
#: ``mujoco`` (physics decides success), ``kinematic`` (no physics) or ``auto`` (MuJoCo when installed)
EXECUTORS = ("mujoco", "kinematic", "auto")
#: the policy the demo and ``clear`` use when none is given
DEFAULT_POLICY = "kinematic"


def _check_length(name: str, value: float, strict: bool = False) -> None:
    ok = np.isfinite(value) and (value > 0 if strict else value >= 0)
    if not ok:
        raise InvalidInputError(f"{name} must be a finite length {'>' if strict else '>='} 0 [m], got {value}")


@dataclass(frozen=True)
class SecondLookConfig:
    """The second look of a staggered round (:meth:`~lgp_binpick.loop.pipeline.Pipeline.second_look`).

    Attributes:
        enabled: in a staggered round, the bin is observed again when the second wave is about to set out
            (the first wave over its drop zones): each second-wave grasp under which the seen surface changed
            by more than ``tolerance`` (within 3 cm, :func:`~lgp_binpick.perception.proposals.surface_change`;
            the first wave's pick moved its object or a neighbour) is replaced by the new image's nearest
            detection within ``radius`` that keeps the round's schedule feasible, and the rest of the round is
            re-planned. The first image's grasp is kept where no such detection exists. Needs the detector and
            the MuJoCo world.
        tolerance: change of the seen surface under a grasp that counts as moved [m].
        radius: the farthest a replacing detection may be from the grasp it replaces [m].
    """

    enabled: bool = False
    tolerance: float = 0.005
    radius: float = 0.10

    def __post_init__(self):
        if not (self.tolerance > 0 and self.radius > 0):
            raise InvalidInputError(f"second_look.tolerance ({self.tolerance}) and second_look.radius ({self.radius}) "
                                    "must be > 0 [m]")


@dataclass(frozen=True)
class PerceptionConfig:
    """Where the grasps come from, and what the depth image is used for.

    Attributes:
        grasps: grasp source, one of :data:`GRASP_SOURCES`.
        threads: torch CPU threads of the detector's forward pass [-] (set for each pass, the process's own
            count given back; :class:`~lgp_binpick.perception.detector.GraspDetector`).
        dtype: number format of the detector's forward pass, ``fp32`` or ``bf16`` autocast (only when asked
            for, never chosen from the CPU; :data:`~lgp_binpick.perception.DTYPES`).
        tilt_grasps: detector grasps on a tilted flat surface approach along its normal
            (:func:`~lgp_binpick.perception.proposals.tilt_to_surface`); off: every grasp is top-down.
        tilt_window: with ``tilt_grasps``, (along, across) [m] of the strip along the object that the
            surface's plane is fitted to (``tilt_to_surface``'s ``window``); None: the 8 mm disk around the
            grasp point, which on a wrench rolled onto its edge fits a plane flatter than its handle's face.
        narrow_openings: finger-opening margins [m] over a detection's width, each under the usual 3 cm
            (:data:`~lgp_binpick.task.actions.GRASP_OPEN_MARGIN`), that the detector's grasps and the
            principal-axis ones (``segment_fallback``) try where the usual opening would bring a pad down on
            a neighbour or a finger on a bin wall in the depth image
            (:func:`~lgp_binpick.perception.proposals.grasp_height`): a narrower one is kept, as the grasp's
            own :attr:`~lgp_binpick.types.Grasp.opening`, only where the hand model leaves the pads more of
            the object's side with it. The reachability test, the planners and the executor all open the
            fingers to it. Empty: every grasp opens to its width + 3 cm. Needs the detector.
        off_floor_quality: the detector's grasps whose finger pads would not come down on floor seen in the
            depth image (:func:`~lgp_binpick.perception.proposals.pads_on_floor`: a pad over a neighbour or
            the object's flank) have their quality multiplied by this [-] (1: unchanged), so that the
            policies that rank by quality, and the sequential fallback, take them after the others of a
            like quality: a pad that lands on a neighbour fails the grasp about half of the time.
        balance_length: the detector's grasps have their quality divided by ``1 + (d / balance_length)^2``
            [m], ``d`` the lever of the object's seen mass about the grasp's closing axis (the horizontal
            distance from that axis to the seen-volume centroid of the grasp's depth-image region,
            :func:`~lgp_binpick.perception.proposals.segment_centroids`): the pads hold an object against
            turning about that axis by their friction alone, and a wrench pinched by its handle's end
            turns between them as it is lifted and falls in the transfer. 0: unchanged. Needs an image.
        balance_slide: with ``balance_length``, a grasp whose lever is over this [m] is proposed once more,
            slid along its object towards the centroid where the image shows the hand can take it there
            (:meth:`~lgp_binpick.loop.pipeline.Pipeline._slide_to_centroid`).
        segment_objects: which object a detection is on is read from the round's depth image
            (:func:`~lgp_binpick.perception.proposals.object_segments`: its connected regions, outlined by
            jumps in depth) as well as from the 4 cm clusters of the detections: clusters on one region
            within 12 cm count as one object (:func:`~lgp_binpick.task.actions.select_grasps`), so fewer
            joint actions send two arms to the two ends of one long object. Touching objects of one
            height can count as one. The second look keys its new detections by the new image's regions.
            Needs an image (the MuJoCo world). Off by default: it did not raise the four-arm rate (README).
        segment_fallback: in a round in which the detector's grasps give no action to execute, principal-axis
            grasps on the depth image's object regions are proposed as well
            (:func:`~lgp_binpick.perception.proposals.segment_grasps`, along each object's whole length) and
            the round is chosen again, with the grasps on one region counted as one object: objects the
            network scores near zero (in clutter, by a wall) get grasps. Needs the detector and an image. It
            acts only in rounds that would otherwise execute nothing (``bench throughput`` on ``panda_dual``
            gives the same records with it and without; ``panda_tri`` picks the objects the network missed in
            two of 30 bins: docs/cells.md, "Objects that leave the bin"); off by default, as in the committed
            experiments (the presets ``segfall``, ``two-arm-best``, ``three-arm-best`` turn it on).
        second_look: the second look of a staggered round (:class:`SecondLookConfig`).
        table_margin: objects knocked out of the bin onto the table, resting within this distance of the
            bin's outer walls [m] (and outside the drop zones: :func:`~lgp_binpick.loop.world.beside_bin`);
            None (the default): the cell's (``[bin] table_margin``, :attr:`~lgp_binpick.cell.BinSpec.table_margin`,
            0 where the cell gives none; ``panda_tri`` 0.12). They
            are the loop's to pick as well: the oracle proposes grasps on them; with the detector, whose
            window is the bin's, the depth image's object regions there get principal-axis grasps
            (:func:`~lgp_binpick.perception.proposals.table_segments`,
            :func:`~lgp_binpick.perception.proposals.segment_grasps`); the episode goes on while any is left
            (stop reason ``bin_empty``: the bin and the table beside it), and each round's record says where
            its arms' objects lay (:attr:`~lgp_binpick.loop.records.RoundRecord.origins`). 0: the bin only.
            The strip must stay in the camera's view and the arms' reach to be of use
            (docs/cells.md, "Objects that leave the bin").
    """

    grasps: str = "detector"
    threads: int = 1
    dtype: str = "fp32"
    tilt_grasps: bool = False
    tilt_window: tuple[float, float] | None = None
    narrow_openings: tuple[float, ...] = ()
    off_floor_quality: float = 1.0
    balance_length: float = 0.0
    balance_slide: float = 0.03
    segment_objects: bool = False
    segment_fallback: bool = False
    second_look: SecondLookConfig = SecondLookConfig()
    table_margin: float | None = None

    def __post_init__(self):
        if self.grasps not in GRASP_SOURCES:
            raise UnknownNameError("grasps option", self.grasps, GRASP_SOURCES)
        check_torch_settings(self.threads, self.dtype)
        check_window(self.tilt_window, "tilt_window")
        if not (np.isfinite(self.balance_length) and self.balance_length >= 0):
            raise InvalidInputError(f"balance_length must be a length >= 0 [m] (0: off), got {self.balance_length}")
        if not (np.isfinite(self.balance_slide) and self.balance_slide >= 0):
            raise InvalidInputError(f"balance_slide must be a lever >= 0 [m], got {self.balance_slide}")
        if self.table_margin is not None:
            _check_length("table_margin", self.table_margin)
        if not 0.0 <= self.off_floor_quality <= 1.0:
            raise InvalidInputError(f"off_floor_quality must be in [0, 1], got {self.off_floor_quality}")
        if not all(np.isfinite(m) and 0.0 < m < GRASP_OPEN_MARGIN for m in self.narrow_openings):
            raise InvalidInputError(f"narrow_openings must be margins in (0, {GRASP_OPEN_MARGIN}) [m], got {self.narrow_openings}")


@dataclass(frozen=True)
class TogetherConfig:
    """Which grasps several arms may take in one round; the others go to rounds of fewer arms, down to one
    (the sequential fallback). All off by default (docs/cells.md, "One arm or several", "Two carried objects").

    Attributes:
        min_object_gap: two arms' grasps go in one joint action only where their objects, as the round's
            depth image shows them (:func:`~lgp_binpick.perception.proposals.seen_region`), stand at least
            this far apart in the table plane [m] (:func:`~lgp_binpick.perception.proposals.regions_gap`:
            0 where they touch or lie in one pile, which the image shows as one region). 0: off. Needs an
            image (the MuJoCo world); a grasp on no seen object counts as its grasp point.
        min_quality: every grasp of a joint action of two or more arms has at least this quality (the
            detector's score) [-]; a weaker one is taken by one arm, when the sequential fallback, which
            takes the best grasps first, comes to it. 0: off. On ``panda_tri`` the weak grasps were the ones
            that slipped: below 0.6, 18 % of single-arm and 15 % of two-arm grasps; above, 1 % and 0 %.
        carried_bounds: the margin [m] kept between two carried objects' bounds; None: off. Each object a
            detector's grasp would carry is bounded by a capsule holding its seen points and the space under
            them down to the floor (:func:`~lgp_binpick.perception.proposals.carried_points`,
            :func:`~lgp_binpick.collision.fit_capsule`; no radius cap, unlike ``motion.carry_from_image``'s).
            A joint action whose objects' bounds come within the margin where they are grasped is refused
            before it is planned (:attr:`~lgp_binpick.task.ActionSpace.carried_apart`: such objects go in
            different rounds), and with ``motion.carry_capsule`` or ``carry_from_image`` the bounds are
            checked against each other in the phases the carried objects are modelled in, with the margin,
            never turned off, instead of ``carry_between``'s capsule pairs (the capsules stay against the
            arms). Needs an image (the MuJoCo world); docs/cells.md, "Two carried objects".
    """

    min_object_gap: float = 0.0
    min_quality: float = 0.0
    carried_bounds: float | None = None

    def __post_init__(self):
        check_together(self.min_object_gap, self.min_quality)
        if self.carried_bounds is not None and not (np.isfinite(self.carried_bounds) and self.carried_bounds >= 0):
            raise InvalidInputError(f"carried_bounds must be a margin >= 0 [m] or None (off), got {self.carried_bounds}")


@dataclass(frozen=True)
class TaskConfig:
    """The task policy, the action space it ranks, and which grasps and joint actions it may propose.

    Attributes:
        policy: task policy name (see :func:`lgp_binpick.task.policy_names`).
        max_actions: length of the policy's ranked list [-].
        max_attempts: policy actions handed to the planner per round before the sequential fallback [-].
        max_fallback_attempts: sequential actions tried after that [-].
        action_space: reachability filter and joint-feasibility settings
            (:class:`~lgp_binpick.task.ActionSpaceConfig`).
        max_object_failures: an object whose grasps failed this many times is no longer proposed [-]. It
            needs grasps that name their object (the oracle's); the detector's carry no object id, so for
            them only a grasp that failed (its 5 mm cell, :meth:`~lgp_binpick.loop.pipeline.Pipeline._grasp_key`)
            is not proposed again, and a neighbouring detection on the same object still is.
        failed_radius: a grasp proposal within this distance [m] in the table plane of a grasp that failed in
            the round before is not proposed in this round (0: off). A failed grasp mostly leaves the detector
            scoring the same spot of its object a few millimetres away, and such a retry rarely works; one
            round later it is proposed again (the failed grasp's own 5 mm cell stays out for the episode).
            2 cm by default (measured in the README; ``--set task.failed_radius=0`` turns it off, as the preset ``paper`` does).
        floor_between: two arms' grasps in one joint action must have the floor seen between them in the
            round's depth image (:func:`~lgp_binpick.perception.proposals.floor_between`, for grasps less
            than ``max_object_length`` apart): without it they may be on one long object, whose two ends
            the detections' 4 cm clusters take for two objects, or on two that touch. Needs an image.
        max_object_length: grasps farther apart than this [m] are on two objects (``floor_between``; the
            paper's objects are at most 21.6 cm long).
        touching_same_wave: in a staggered joint action, grasps whose objects touch in the round's depth image
            (:func:`~lgp_binpick.perception.proposals.regions_touch`) go in the same wave: the first wave's
            pick moves what touches its object, and the second wave's grasp, planned from the same image,
            then misses (:attr:`~lgp_binpick.task.ActionSpace.touching`). Needs an image (the MuJoCo world).
        wall_push: in a round in which no grasp gives an action to execute (after ``segment_fallback``'s,
            if on), one arm pushes an object that the depth image shows lying along a bin wall off it
            (:mod:`lgp_binpick.motion.push`: the closed fingers pressed against one end, moved back along
            it and away from the wall), a round of its own (status ``pushed``, counted in the rounds, no
            grasp attempted), at most ``max_pushes`` per episode, each push start once. Needs an image (the
            MuJoCo world). Off by default: a push frees a flush knife, rarely a screwdriver or a wrench
            (README).
        max_pushes: wall pushes per episode at most [-].
        together: which grasps several arms may take in one round (:class:`TogetherConfig`); off by default.
    """

    policy: str = DEFAULT_POLICY
    max_actions: int = 4
    max_attempts: int = 3
    max_fallback_attempts: int = 3
    action_space: ActionSpaceConfig = ActionSpaceConfig()
    max_object_failures: int = 2
    failed_radius: float = 0.02
    floor_between: bool = False
    max_object_length: float = 0.25
    touching_same_wave: bool = False
    wall_push: bool = False
    max_pushes: int = 2
    together: TogetherConfig = TogetherConfig()

    def __post_init__(self):
        if not isinstance(self.policy, str) or not self.policy:
            raise InvalidInputError(f"policy must be a policy name (lgp_binpick.task.policy_names()), got {self.policy!r}")
        for name in ("max_attempts", "max_actions"):
            if getattr(self, name) < 1:
                raise InvalidInputError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.max_pushes < 0:
            raise InvalidInputError(f"max_pushes must be >= 0, got {self.max_pushes}")
        if not (np.isfinite(self.max_object_length) and self.max_object_length > 0):
            raise InvalidInputError(f"max_object_length must be a length > 0 [m], got {self.max_object_length}")
        if not (np.isfinite(self.failed_radius) and self.failed_radius >= 0):
            raise InvalidInputError(f"failed_radius must be a distance >= 0 [m], got {self.failed_radius}")


@dataclass(frozen=True)
class MotionConfig:
    """The motion planner, its budget, its safety margins and its model of the carried objects.

    Attributes:
        park: with ``planner="round"``, each optimised round ends at the arms' park poses (their drop
            configurations, out of the camera's view) instead of home, and the next round starts there
            (:attr:`~lgp_binpick.motion.round_planner.RoundStageConfig.park`); the other planners return home.
        planner: motion planner, one of :data:`PLANNERS`: ``round`` (the default: the whole round one
            time-optimal NLP of all active arms, checked densely, the ``sampling`` plan where it fails:
            :mod:`lgp_binpick.motion.round_planner`), ``sampling`` (the baseline: straight segments, OMPL BIT* for
            those that collide), ``linear`` (straight segments only), ``optimised`` (``sampling``, then every
            sampled segment optimised by :class:`~lgp_binpick.motion.optimize.TrajectoryOptimizer` and
            retimed; kept only if valid and not slower, see :mod:`lgp_binpick.motion.optimising_planner`).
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
            too. 0.05 (measured, no gain: docs/presets.md): the resolution the round's straight segments are checked at.
        arm_margin: safety margin between different arms in joint feasibility and motion checks [m].
        wall_margin: safety margin between an arm and a bin or tray wall in the same checks [m] (not the
            table: the fingertips reach the bin floor). 0 by default, exact: at 0 the IK and the optimiser
            may put a finger at a wall's surface, which MuJoCo then records as a contact, but 1 mm
            (measured, ``--set motion.wall_margin=0.001``) halved those contacts of kinematic feasibility and left 8-13 more objects
            of 1000 by the walls, 10-12 % fewer bins emptied (README, "A millimetre off the walls").
        carry_capsule: (length, radius) [m] of a capsule that stands in for the object each arm carries,
            in the collision checks (and sampling) of the transfer phase
            (:func:`~lgp_binpick.motion.checkers.carrying_checker`; not in the lift, where the straight-up motion is
            fixed and the neighbours' hands are close, unless ``carry_between``); None: carried objects are not
            modelled.
        carry_from_image: each carried object's capsule is sized from the round's depth image instead
            (:func:`~lgp_binpick.perception.proposals.carried_extent`: the seen object's extent along the
            TCP's x axis and its radius), for the detector's grasps; ``carry_capsule`` (if set) stands in
            where the image gives none (the oracle's grasps, a grasp pixel off every object).
        carry_between: with ``carry_capsule`` or ``carry_from_image``, the carried objects' capsules are also
            checked in the lift and against each other, each pair judged at the round's grasp state (kept,
            its margin narrowed, or off: :func:`~lgp_binpick.motion.checkers.set_carried_reference`) (:class:`~lgp_binpick.motion.linear.LinearRoundPlanner`'s ``carry_between``;
            docs/cells.md, "Carried objects in the round planner").
        fit_carried: with ``carry_capsule`` or ``carry_from_image``, a capsule that collides with another arm
            where the transfer starts (the objects lifted together, straight up from where they lay apart) is
            shrunk about its TCP until it does not (:func:`~lgp_binpick.motion.checkers.fit_carried`): the real
            object does not touch that arm there, so the capsule is larger than its object.
        sampled_carriers: a transfer step whose straight motion collides is sampled (OMPL) only when at most
            this many arms carry their objects in it; with more, the plan fails at the transfer and the loop
            tries the policy's next joint actions, then the sequential fallback (one arm). None: every such
            step is sampled (the default: the four-arm cell keeps its rate, below). 2 (a cell of two arms is unchanged): a sampled detour of three carrying arms
            swings their objects, which the checks do not model, through the bin or high above it; on
            ``panda_tri`` (``centred`` seeds 0-9) the limit of 2 leaves 1 of 100 objects out of the zones (no
            contact) against 4 (1 contact) with none, and a limit of 1 leaves 3 (2 contacts); ``four_arm``
            (seeds 0-4) picks 20 of 20 either way, in 14 rounds instead of 10 (docs/cells.md, "The
            three-arm cell"). This is the linear planner's own rule: the ``sampling`` planner's and the second
            look's re-plans of a staggered round's rest, with any planner. With ``planner="round"`` a set value
            is also the round stage's limit
            (:attr:`~lgp_binpick.motion.round_planner.RoundStageConfig.sampled_carriers`), with which the round
            planner makes its linear plans; None leaves the round stage its own, 1 (docs/cells.md, "The round
            planner on the three-arm cell"), and the second look none.
        carry_speed: fraction of the joint limits the lift and the transfer are timed at [-] (None: the
            planner's, half the limits); see :class:`~lgp_binpick.motion.linear.LinearRoundPlanner`. With
            ``planner="round"`` it is also the round optimiser's ``carry_scale`` (None: its own phase limits,
            :class:`~lgp_binpick.motion.round_optimizer.RoundOptimizerConfig`).
    """

    planner: str = "round"
    park: bool = True
    sampling_checks: int = 15_000
    sampling_time_limit: float = 5.0
    sampling_resolution: float | None = None
    arm_margin: float = 0.01
    wall_margin: float = 0.0
    carry_capsule: tuple[float, float] | None = None
    carry_from_image: bool = False
    carry_between: bool = False
    fit_carried: bool = False
    sampled_carriers: int | None = None
    carry_speed: float | None = None

    def __post_init__(self):
        if self.planner not in PLANNERS:
            raise UnknownNameError("planner option", self.planner, PLANNERS)
        check_carry_speed(self.carry_speed)
        check_sampled_carriers(self.sampled_carriers)
        check_sampling_resolution(self.sampling_resolution)
        check_sampling_budget(self.sampling_checks, self.sampling_time_limit)
        check_margins(self.arm_margin, self.wall_margin)
        if self.carry_capsule is not None and (len(self.carry_capsule) != 2 or not all(
                np.isfinite(v) and v > 0 for v in self.carry_capsule)):
            raise InvalidInputError(f"carry_capsule must be (length, radius) > 0 [m] or None, got {self.carry_capsule}")


@dataclass(frozen=True)
class LiftCheckConfig:
    """The check at the end of a round's lift (:meth:`~lgp_binpick.loop.pipeline.Pipeline.lift_check`).

    Attributes:
        enabled: when a simultaneous round's lift ends, the cell asks whether any arm lifted more than its own
            object (another lying on it, or pinched under it between the pads: the objects that otherwise ride
            into a tray or are flung out on the way, docs/cells.md "Objects that ride along"). If one did, the
            rest of the round is replaced by :func:`~lgp_binpick.motion.put_back.put_back_plan`: every arm of
            the round puts its object back where it grasped it and returns to the round's start; the arms that
            lifted the extra objects count their grasps as failed, the other arms that lifted theirs count
            nothing (each arm that lifted its object records ``failure`` ``put_back``; one that lifted nothing
            failed as it did). The reading is the simulator's (:meth:`~lgp_binpick.sim.executor.Executor.lifted_along`):
            an ideal double-pick sensor, standing in for a payload reading or a look at the lifted hand, which
            this cell does not model. Needs the MuJoCo world; staggered rounds are not checked.
        rise: how far an object must have risen since the round began to count as lifted along [m] (the lift
            raises the hand 10 cm or more; a neighbour tipped by the pick rises less).
        speed: an object risen by ``rise`` counts as lifted along where it touches an arm's fingers or lifted
            object (directly or through other objects: a rider, an object pinched under it), or else where its
            velocity is within this of a lifted object's [m/s] (one falling off, in free flight, is not).
    """

    enabled: bool = False
    rise: float = 0.05
    speed: float = 0.2

    def __post_init__(self):
        _check_length("lift_check.rise", self.rise, strict=True)
        if not (np.isfinite(self.speed) and self.speed > 0):
            raise InvalidInputError(f"lift_check.speed must be a finite speed > 0 [m/s], got {self.speed}")


@dataclass(frozen=True)
class ExecutionConfig:
    """The world that executes the rounds.

    Attributes:
        executor: one of :data:`EXECUTORS`: ``mujoco`` (:mod:`lgp_binpick.sim`, physics decides success),
            ``kinematic`` (no physics: a planned grasp of a present object counts as a pick; for fast
            task-level studies only, and always recorded as such) or ``auto`` (MuJoCo when
            :mod:`lgp_binpick.sim` is installed).
        early_image: the next round's depth image is taken during this round's execution, at the first segment
            boundary after the lift at which no robot geom is in the camera's view (the arms over their drop
            zones, before the place: measured, docs/loop.md), instead of after the round; needs the MuJoCo world
            (the kinematic world has no image, and nothing in it moves after the lift). The objects in the bin
            are at rest there (the arms have left it); what the settle after the release changes is in the
            drop zones, outside the view. Lets ``overlap`` hide the planning.
        overlap: the next round's perception, task and motion planning run while this round executes, from
            the depth image taken during it (``early_image``, required) and the arms' planned end
            states: the record's ``hidden_ms`` is the part of that planning that fits in the execution time
            left after the image's instant (:attr:`~lgp_binpick.loop.records.RoundRecord.critical_ms` the
            rest). It changes no decision (the image's instant and the planned states do not depend on it):
            the same seed gives the same record's fingerprint with or without it.
        defer_release: the executor's settle after a round (``ExecutorConfig.settle_time``, 0.6 s: the
            released objects come to rest before the release is judged) overlaps the next round: the next
            round starts right after this one's last segment, and this round's release is judged (in the
            zone, at rest, free of the fingers) once its settle time of simulated time has passed, during the
            next round's execution or, after the last round, in a final settle before the arms go home. Its
            record is completed then (``RoundRecord.release``: ``next_round`` or ``final_settle``); the next
            round is planned from what the gripper knew at the open command (an object lifted and not lost
            counts as delivered for the failed-grasp rules and the idle rounds), never from the landing. An
            object counts as picked only once judged; an arm touching an object still settling is a contact
            of the round it happens in. MuJoCo only (the kinematic world knows every release at once).
        lift_check: the check for objects lifted along at the end of a round's lift, and putting them back
            (:class:`LiftCheckConfig`).
    """

    executor: str = "auto"
    early_image: bool = False
    overlap: bool = False
    defer_release: bool = False
    lift_check: LiftCheckConfig = LiftCheckConfig()

    def __post_init__(self):
        if self.executor not in EXECUTORS:
            raise UnknownNameError("executor option", self.executor, EXECUTORS)


@dataclass(frozen=True)
class PipelineConfig:
    """Settings of a bin-clearing episode, one config per stage and the episode's limits.

    Attributes:
        perception: grasp source and the uses of the depth image (:class:`PerceptionConfig`).
        task: policy, action space and the proposals it may make (:class:`TaskConfig`).
        motion: planner, budget, margins, carried objects (:class:`MotionConfig`).
        execution: the world that executes (:class:`ExecutionConfig`).
        max_rounds: hard limit on rounds of the episode [-].
        max_idle_rounds: stop after this many rounds in a row without an executed grasp [-] (a round the lift
            check put back, ``execution.lift_check``, does not count nor break the run).

    Example::

        PipelineConfig(perception=PerceptionConfig(grasps="oracle"), execution=ExecutionConfig("kinematic"))
        PipelineConfig().with_overrides({"task.policy": "distance", "max_rounds": "10"})
    """

    perception: PerceptionConfig = PerceptionConfig()
    task: TaskConfig = TaskConfig()
    motion: MotionConfig = MotionConfig()
    execution: ExecutionConfig = ExecutionConfig()
    max_rounds: int = 40
    max_idle_rounds: int = 4

    def __post_init__(self):
        for name, cls in (("perception", PerceptionConfig), ("task", TaskConfig), ("motion", MotionConfig),
                          ("execution", ExecutionConfig)):
            if not isinstance(getattr(self, name), cls):
                raise InvalidInputError(f"PipelineConfig.{name} must be a {cls.__name__}, got {getattr(self, name)!r}")
        for name in ("max_rounds", "max_idle_rounds"):
            if getattr(self, name) < 1:
                raise InvalidInputError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.execution.lift_check.enabled and self.execution.defer_release:
            raise InvalidInputError("execution.lift_check and execution.defer_release cannot both be on: a round whose "
                                    "objects are put back has no release to defer (turn one of them off)")
        if self.execution.overlap and not self.execution.early_image:
            raise InvalidInputError("execution.overlap needs execution.early_image: the next round can only be planned "
                                    "during this one from an image taken during it")

    def to_dict(self) -> dict[str, Any]:
        """The config as nested dicts of plain values (tuples as lists): JSON-ready, and read back by
        :meth:`from_dict` to an equal config."""
        return _to_data(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PipelineConfig:
        """The config of nested dicts ``data`` (as :meth:`to_dict` writes them); an absent key keeps its default.

        Raises:
            InvalidInputError: an unknown key (named, with the valid keys at its level), or a value of the
                wrong type or out of range (named by its dotted path).
        """
        return _from_data(cls, data, "")

    def with_overrides(self, overrides: Mapping[str, Any]) -> PipelineConfig:
        """A copy with the fields at the dotted paths of ``overrides`` set, e.g.
        ``{"task.policy": "distance", "motion.carry_capsule": "0.22,0.025", "max_rounds": 10}``.

        A value given as a string is parsed to the field's type: ``true``/``false`` (also ``1``/``0``,
        ``yes``/``no``, ``on``/``off``) for a flag, a number, ``none`` for an optional field that is off,
        comma-separated values for a tuple (``""`` the empty tuple). Other values are taken as they are
        (a list for a tuple).

        Raises:
            InvalidInputError: an unknown path (named, with the valid paths at its level) or a value the field
                does not take (named by its path, with the field's type).
        """
        out = self
        for path, value in overrides.items():
            out = _set_path(out, str(path).split("."), value, str(path))
        return out

    @staticmethod
    def paths() -> tuple[str, ...]:
        """Every dotted path :meth:`with_overrides` takes, e.g. ``task.action_space.stagger``."""
        return tuple(_paths(PipelineConfig, ""))


# ---------------------------------------------------------------------------- reading and writing as data


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _paths(cls: type, prefix: str) -> list[str]:
    out = []
    hints = _hints(cls)
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            out.extend(_paths(hints[f.name], f"{prefix}{f.name}."))
        else:
            out.append(prefix + f.name)
    return out


def _to_data(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj):
        return {f.name: _to_data(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [_to_data(v) for v in obj]
    return obj


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _bad(path: str, tp: Any, value: Any) -> InvalidInputError:
    return InvalidInputError(f"{path}: {value!r} is not a valid {_type_name(tp)}")


_TRUE = ("true", "1", "yes", "on")
_FALSE = ("false", "0", "no", "off")


def _coerce(value: Any, tp: Any, path: str) -> Any:
    """``value`` as a value of type ``tp`` (a string parsed, a list made a tuple), or InvalidInputError."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        return _coerce_union(value, tp, path)
    if origin is tuple:
        return _coerce_tuple(value, tp, path)
    if tp in _SCALARS:
        return _SCALARS[tp](value, path)
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if isinstance(value, Mapping):
            return _from_data(tp, value, path + ".")
        raise InvalidInputError(f"{path}: {value!r} is not a {tp.__name__} (nor a dict of its fields)")
    raise InvalidInputError(f"{path}: fields of type {_type_name(tp)} cannot be set from data")


def _coerce_union(value: Any, tp: Any, path: str) -> Any:
    """An optional field (``X | None``: ``none`` is None) or a union, its members tried in order."""
    args = typing.get_args(tp)
    if type(None) in args and (value is None or (isinstance(value, str) and value.strip().lower() == "none")):
        return None
    rest = [a for a in args if a is not type(None)]
    if len(rest) == 1:
        return _coerce(value, rest[0], path)
    for a in rest:
        try:
            return _coerce(value, a, path)
        except InvalidInputError:
            continue
    raise _bad(path, tp, value)


def _coerce_tuple(value: Any, tp: Any, path: str) -> tuple:
    """A tuple field from a tuple, a list or comma-separated text; ``tuple[X, ...]`` of any length."""
    args = typing.get_args(tp)
    if isinstance(value, str):
        items = [v for v in (s.strip() for s in value.strip().strip("()[]").split(",")) if v]
    elif isinstance(value, tuple | list):
        items = list(value)
    else:
        raise _bad(path, tp, value)
    if len(args) == 2 and args[1] is Ellipsis:
        return tuple(_coerce(v, args[0], path) for v in items)
    if len(items) != len(args):
        raise InvalidInputError(f"{path}: {value!r} is not a valid {_type_name(tp)} ({len(args)} values)")
    return tuple(_coerce(v, a, path) for v, a in zip(items, args, strict=True))


def _coerce_bool(value: Any, path: str) -> bool:
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, str) and value.strip().lower() in _TRUE + _FALSE:
        return value.strip().lower() in _TRUE
    raise InvalidInputError(f"{path}: {value!r} is not a flag (true/false)")


def _coerce_int(value: Any, path: str) -> int:
    if isinstance(value, int | np.integer) and not isinstance(value, bool):
        return int(value)
    if isinstance(value, str):
        try:
            return int(value.strip().replace("_", ""))
        except ValueError:
            pass
    raise InvalidInputError(f"{path}: {value!r} is not an integer")


def _coerce_float(value: Any, path: str) -> float:
    if isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool):
        return float(value)
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            pass
    raise InvalidInputError(f"{path}: {value!r} is not a number")


def _coerce_str(value: Any, path: str) -> str:
    if isinstance(value, str):
        return value
    raise InvalidInputError(f"{path}: {value!r} is not a name (a string)")


#: the parser of each scalar field type
_SCALARS = {bool: _coerce_bool, int: _coerce_int, float: _coerce_float, str: _coerce_str}


def _construct(cls: type, kwargs: dict[str, Any], prefix: str) -> Any:
    try:
        return cls(**kwargs)
    except (InvalidInputError, UnknownNameError) as exc:
        where = prefix.rstrip(".") or cls.__name__
        raise InvalidInputError(f"{where}: {exc}") from exc


def _from_data(cls: type, data: Mapping[str, Any], prefix: str) -> Any:
    if not isinstance(data, Mapping):
        raise InvalidInputError(f"{prefix.rstrip('.') or cls.__name__}: expected a dict of {cls.__name__}'s fields, got {data!r}")
    hints = _hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    kwargs = {}
    for key, value in data.items():
        if key not in names:
            raise InvalidInputError(f"unknown key {prefix + str(key)!r} of {cls.__name__}; valid keys: {', '.join(names)}")
        kwargs[key] = _coerce(value, hints[key], prefix + key)
    return _construct(cls, kwargs, prefix)


def _set_path(obj: Any, parts: list[str], value: Any, path: str) -> Any:
    cls = type(obj)
    hints = _hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    key = parts[0]
    if key not in names:
        done = path[: len(path) - len(".".join(parts))]
        valid = ", ".join(done + n for n in names)
        raise InvalidInputError(f"unknown config path {path!r}: no field {key!r} in {cls.__name__}; valid: {valid}")
    tp = hints[key]
    if len(parts) > 1:
        if not dataclasses.is_dataclass(tp):
            raise InvalidInputError(f"unknown config path {path!r}: {key!r} is a {_type_name(tp)}, not a config with fields")
        new = _set_path(getattr(obj, key), parts[1:], value, path)
    else:
        new = _coerce(value, tp, path)
    try:
        return dataclasses.replace(obj, **{key: new})
    except (InvalidInputError, UnknownNameError) as exc:
        raise InvalidInputError(f"{path}: {exc}") from exc

