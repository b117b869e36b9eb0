"""The IMAPIP loop: the one place that wires all stages.

One *round*: observe (object poses, or the depth image of the cell camera) -> propose grasps (the oracle
or the GR-ConvNet detector) -> build the reachability-filtered action space -> the task policy ranks joint
actions -> the motion planner realises the best one it can (the policy's next best on failure, then the
sequential fallback) -> execute -> record. Rounds repeat until the bin is empty, or until no grasp could be
executed for ``max_idle_rounds`` rounds in a row, or ``max_rounds``.

Stages are chosen by name in :class:`~lgp_binpick.loop.config.PipelineConfig`:

* grasps: ``oracle`` (the stand-ins' analytic grasps at the simulator's current object poses, visible
  ones only) or ``detector`` (GR-ConvNet on the depth image, :mod:`lgp_binpick.perception`);
* planner: ``linear`` (straight joint-space segments between IK waypoints, collision-checked with Coal,
  min-jerk timing: :class:`~lgp_binpick.motion.linear.LinearRoundPlanner`), ``sampling`` (the same, with OMPL and TOPPRA for the
  segments whose straight motion collides), or ``optimised`` (``sampling``, then those segments optimised by
  the CasADi trajectory optimiser and retimed: :mod:`lgp_binpick.motion.optimising_planner`), or ``round`` (``sampling``,
  then the whole round one time-optimal CasADi NLP of all active arms, the sampling plan its fallback:
  :mod:`lgp_binpick.motion.round_planner`);
* executor: ``mujoco`` (:mod:`lgp_binpick.sim`, physics decides success) or ``kinematic`` (no physics:
  a planned grasp of a present object counts as a pick; for fast task-level studies only, and always
  recorded as such).

Every random choice comes from ``seed``; the same seed gives the same record.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from lgp_binpick.collision import CollisionChecker
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.loop.config import PipelineConfig
from lgp_binpick.loop.records import Collision, EpisodeRecord, RoundRecord
from lgp_binpick.loop.world import RESTING_HEIGHT, KinematicWorld, World, final_states, make_world
from lgp_binpick.motion.checkers import planning_checker
from lgp_binpick.motion.linear import LinearRoundPlanner, RoundPlanResult, min_jerk_segment
from lgp_binpick.motion.put_back import put_back_plan
from lgp_binpick.perception.oracle import oracle_grasps, raised_grasps, visible
from lgp_binpick.problem import Problem
from lgp_binpick.task import (
    ActionSpace,
    ReachabilityCache,
    Selection,
    TaskContext,
    choose_and_plan,
    make_policy,
    reach,
)
from lgp_binpick.task.actions import Candidate, grasp_opening
from lgp_binpick.task.policies import Policy
from lgp_binpick.types import PICK_PHASES, Grasp, JointAction, RoundPlan
from lgp_binpick.workcell import Workcell

log = logging.getLogger(__name__)

#: object keys of the second look's grasps on the new image's segments start here (``segment_objects``;
#: the first image's keys are simulator ids, from 0, and detection clusters, from 1_000_000)
LOOK_SEGMENT_KEY = 3_000_000
#: object keys of the grasps on the table's regions beside the bin (``perception.table_margin``) start here
TABLE_SEGMENT_KEY = 4_000_000


def _grasp_pose(g: Grasp) -> tuple[float, float, float, float, float]:
    """(x, y, z [m], yaw [rad], tilt [rad]) of a grasp for the round record, rounded (0.1 mm, 1 mrad)."""
    tilt = float(np.arccos(np.clip(-g.approach[2], -1.0, 1.0)))
    return (*(round(float(v), 4) for v in g.position), round(float(g.yaw), 3), round(tilt, 3))





class Pipeline:
    """The IMAPIP loop on one problem.

    Args:
        problem: the bin.
        config: stage choices and limits.
        seed: episode seed (policy choices).
        policy: a policy instance overriding ``config.task.policy`` (for user-defined policies).
        workcell, checker: reuse these (they are built from the problem's cell otherwise).
        world: reuse this execution world (built from ``config.execution.executor`` otherwise).
    """

    def __init__(self, problem: Problem, config: PipelineConfig = PipelineConfig(), seed: int = 0,
                 policy: Policy | None = None, workcell: Workcell | None = None,
                 checker: CollisionChecker | None = None, world: World | None = None):
        self.problem = problem
        self.config = config
        self.seed = int(seed)
        for section in ("bin", "camera", "drop_zone"):  # the loop picks from the bin, looks, drops in the zones
            problem.cell.require(section, "the bin-picking loop")
        self.policy = make_policy(config.task.policy) if policy is None else policy
        self.workcell = Workcell.load(problem.cell) if workcell is None else workcell
        self.checker = (planning_checker(self.workcell, config.motion.arm_margin, config.motion.wall_margin) if checker is None
                        else checker)
        if world is None:
            self.world, self.executor_name = make_world(problem, config.execution.executor, self.seed)
        else:
            self.world, self.executor_name = world, type(world).__name__
        if config.perception.grasps == "detector" and isinstance(self.world, KinematicWorld):
            raise InvalidInputError("grasps='detector' needs the camera's depth image, which the kinematic world (no "
                                    "physics, no rendering) does not have; use grasps='oracle' with executor='kinematic', "
                                    "or executor='mujoco'")
        self.rng = np.random.default_rng(self.seed)
        m = config.perception.table_margin
        #: the strip of table beside the bin's walls the loop clears as well [m] (``perception.table_margin``, or
        #: the cell's ``[bin] table_margin``)
        self.table_margin = float(problem.cell.bin.table_margin if m is None else m)
        self.arm_checker = None  # the planning checker carries the arm-arm margin
        self.cache = ReachabilityCache(config.task.action_space.cache_resolution)
        self.planner = self._make_planner()
        self._detector = None
        # this round's depth image, its surface points and its object segments (detector grasps)
        self._image = self._points = self._labels = None
        self._shapes: dict[tuple, Any] = {}
        # this round's grasps from the table's regions of the image (:meth:`_table_grasps`), by (x, y) (0.1 mm):
        # their region, the object key of :meth:`_object_of` (where a grasp's object lay is :meth:`origin`'s)
        self._table_regions: dict[tuple[int, int], int] = {}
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
        # the next round's depth image, taken during this round's execution (``execution.early_image``), and
        # the execution time left after its instant [s] (what ``execution.overlap`` may hide planning in)
        self._next_image = None
        self._hidden_budget_s = 0.0
        # rounds whose release is still to be judged (``execution.defer_release``), by the world's round index
        self._awaiting: dict[int, RoundRecord] = {}
        self._last_index = -1  # the world's index of the last round executed
        self._pushed: set[tuple[int, int]] = set()  # wall-push starts tried (1 cm cells)
        self._n_pushes = 0  # wall pushes executed
        self._warm_up()
        self.record = EpisodeRecord(problem.cell.name, problem.name, self.policy.name or type(self.policy).__name__,
                                    self.seed, len(problem.objects), config.perception.grasps, config.motion.planner, self.executor_name)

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
        if self.config.task.action_space.check_segments and self.workcell.n_arms > 1:
            import itertools

            from lgp_binpick.task.actions import pair_checker

            for a, b in itertools.combinations(range(self.workcell.n_arms), 2):
                pair_checker(self.checker, a, b)
        if self.config.motion.planner in ("sampling", "round"):
            import lgp_binpick.motion.retime  # noqa: F401  (TOPPRA's first import takes about a second)

    def _make_planner(self) -> Callable[[JointAction, ActionSpace], RoundPlanResult]:
        sampler = None
        if self.config.motion.planner in ("sampling", "optimised", "round"):
            from lgp_binpick.motion.sampling import SamplingPlanner

            sampler = SamplingPlanner(self.workcell, self.checker)
        linear = LinearRoundPlanner(self.workcell, self.checker, sampler=sampler, sampling_checks=self.config.motion.sampling_checks,
                                    sampling_time_limit=self.config.motion.sampling_time_limit,
                                    arm_checker=self.arm_checker, carry=self.config.motion.carry_capsule,
                                    arm_margin=self.config.motion.arm_margin, wall_margin=self.config.motion.wall_margin,
                                    carry_shape=self._carried_shape if self.config.motion.carry_from_image else None,
                                    fit_carried=self.config.motion.fit_carried, carry_speed=self.config.motion.carry_speed,
                                    sampling_resolution=self.config.motion.sampling_resolution,
                                    sampled_carriers=self.config.motion.sampled_carriers,
                                    carry_between=self.config.motion.carry_between,
                                    carry_bound=None if self.config.task.together.carried_bounds is None else self._carried_bound,
                                    bound_margin=self.config.task.together.carried_bounds or 0.0)
        # ``motion.sampled_carriers`` is the linear planner's own rule: the ``sampling`` planner's and the second
        # look's (None: no limit); the ``round`` planner plans with its stage's limit instead (round_stage_config)
        self._linear = linear  # re-plans the rest of a staggered round (second_look)
        if self.config.motion.planner == "optimised":
            from lgp_binpick.motion.optimising_planner import OptimisingRoundPlanner

            return OptimisingRoundPlanner(self.workcell, self.checker, linear).plan
        if self.config.motion.planner == "round":
            from lgp_binpick.motion.round_planner import OptimisedRoundPlanner, round_stage_config

            return OptimisedRoundPlanner(self.workcell, self.checker, linear, round_stage_config(self.config)).plan
        return linear.plan

    def remaining(self) -> dict[int, np.ndarray]:
        """Poses (4, 4) of the objects the loop still has to pick, by id: those in the bin and, with
        ``perception.table_margin``, those resting on the table beside it (:meth:`World.table_poses`)."""
        poses = dict(self.world.object_poses())
        m = self.table_margin
        if m > 0 and hasattr(self.world, "table_poses"):
            poses.update(self.world.table_poses(m))
        return poses

    def propose(self) -> list[Grasp]:
        """Grasp proposals of this round, raised where needed so the finger pads stay off the table."""
        self._image = self._points = self._labels = None  # a new round: a new observation
        self._shapes = {}
        self._table_regions = {}
        poses = self.remaining()
        if self.config.perception.grasps == "oracle":
            gs = oracle_grasps(self.problem, poses)
        else:
            if self._detector is None:
                from lgp_binpick.perception.proposals import make_detector

                self._detector = make_detector(self.problem, tilt=self.config.perception.tilt_grasps, tilt_window=self.config.perception.tilt_window,
                                               narrow_margins=self.config.perception.narrow_openings,
                                               threads=self.config.perception.threads, dtype=self.config.perception.dtype)
            image = self._take_image()
            gs = self._detector(image)
            self._image = image
            gs = self._discount_off_floor(gs)
            gs = self._discount_unbalanced(gs)
            gs = gs + self._table_grasps()
            gs = self._lift_directions(gs)
        return self._usable(gs)

    def _lift_directions(self, gs: Sequence[Grasp]) -> list[Grasp]:
        """``gs`` with their lifts tilted away from the bin walls this round's depth image shows their objects
        against (:func:`~lgp_binpick.perception.lift.lift_direction`; the cell's ``gripper.lift_shift``, 0: ``gs``)."""
        cell = self.problem.cell
        if cell.gripper.lift_shift <= 0.0 or cell.bin is None or self._round_image() is None:
            return list(gs)
        from lgp_binpick.perception.lift import lift_direction

        return [lift_direction(g, self._points, self._image.camera, cell.table_top, cell.bin, cell.gripper,
                               inside=self._bin_floor()) for g in gs]

    def _table_grasps(self) -> list[Grasp]:
        """Principal-axis grasps (:func:`~lgp_binpick.perception.proposals.segment_grasps`) on the objects this
        round's depth image shows on the table beside the bin (:func:`~lgp_binpick.perception.proposals.table_segments`
        within ``perception.table_margin`` of the bin's outer walls, the walls and the drop zones left out),
        which the detector's window, the bin's, does not hold; none with ``table_margin`` 0 or without an image."""
        from lgp_binpick.perception.proposals import segment_grasps, table_segments

        m = self.table_margin
        if m <= 0 or self._round_image() is None:
            return []
        cell = self.problem.cell
        b = cell.bin
        t = b.wall_thickness
        zones = tuple((z.center[0] - z.size[0] / 2 - t, z.center[0] + z.size[0] / 2 + t,
                       z.center[1] - z.size[1] / 2 - t, z.center[1] + z.size[1] / 2 + t)
                      for z in (a.drop_zone for a in cell.arms) if z is not None)
        # the walls' footprint and 5 mm beyond it are left out: a wall's top is no object
        labels = table_segments(self._points, cell.table_top, b.floor_bounds(-(t + m)),
                                (b.floor_bounds(-(t + 0.005)), *zones), max_height=RESTING_HEIGHT)
        out = []
        for region in range(1, int(labels.max()) + 1):  # region by region: its grasps are on one object (:meth:`_object_of`)
            gs = segment_grasps(self._points, (labels == region).astype(np.int32), self._image.camera, self._hand,
                                cell.table_top, self._z_min, margins=self.config.perception.narrow_openings)
            for g in gs:
                self._table_regions[self._xy_key(g)] = region
            out += gs
        return out

    @staticmethod
    def _xy_key(g: Grasp) -> tuple[int, int]:
        return tuple(np.round(np.asarray(g.position[:2]) / 1e-4).astype(int).tolist())

    def _object_of(self, g: Grasp, by_segment: bool) -> int | None:
        """The object key :func:`~lgp_binpick.task.actions.select_grasps` merges clusters by: a grasp on the
        table beside the bin, its region's (from :data:`TABLE_SEGMENT_KEY`); with ``segment_objects`` or
        ``by_segment``, a grasp in the bin, its depth-image segment's; None otherwise."""
        region = self._table_regions.get(self._xy_key(g))
        if region is not None:
            return TABLE_SEGMENT_KEY + region
        return self._segment_of(g) if (self.config.perception.segment_objects or by_segment) else None

    def origin(self, grasp: Grasp) -> str:
        """Where the object of ``grasp`` lay: ``bin`` (the grasp point over the bin's floor,
        :meth:`~lgp_binpick.cell.BinSpec.over_floor`) or ``table``, as the world tells the objects beside the bin
        (:func:`~lgp_binpick.loop.world.beside_bin`). Not whether the grasp came from the table's regions
        (``_table_regions``): the detector's window, the bin's, also proposes grasps on an object lying over a
        wall's top, which the world has beside the bin."""
        return "bin" if self.problem.cell.bin.over_floor(np.asarray(grasp.position, float)) else "table"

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
        (:func:`~lgp_binpick.perception.proposals.lowest_tcp`)."""
        from lgp_binpick.perception.proposals import lowest_tcp

        return lowest_tcp(self.problem.cell.table_top, self._hand)

    def _raised(self, gs: Sequence[Grasp]) -> list[Grasp]:
        """``gs`` raised where needed so the finger pads stay off the table (:attr:`_z_min`)."""
        return raised_grasps(gs, self._z_min)

    def _usable(self, gs: Sequence[Grasp]) -> list[Grasp]:
        """Proposals raised where needed so the finger pads stay off the table, without those that failed."""
        gs = [g for g in self._raised(gs) if self._grasp_key(g) not in self._failed
              and self._object_failures.get(g.object_id, 0) < self.config.task.max_object_failures]
        r = self.config.task.failed_radius
        if r > 0 and len(self._failed_before):
            F = self._failed_before[:, :2]
            gs = [g for g in gs if np.min(np.linalg.norm(F - np.asarray(g.position)[:2], axis=1)) >= r]
        return gs

    def _carried_shape(self, grasp: Grasp) -> tuple[float, float, float] | None:
        """The capsule of the object ``grasp`` would carry, from this round's depth image
        (:func:`~lgp_binpick.perception.proposals.carried_extent`, once per grasp); None without an image."""
        if self.config.perception.grasps != "detector" or self._round_image() is None:
            return None
        key = self._pose_key(grasp)
        if key not in self._shapes:
            from lgp_binpick.perception.proposals import carried_extent

            self._shapes[key] = carried_extent(grasp, self._points, self._image.camera, self.problem.cell.table_top,
                                               inside=self._bin_floor())
        return self._shapes[key]

    def _carried_bound(self, grasp: Grasp):
        """The bound of the object ``grasp`` would carry, a :class:`~lgp_binpick.collision.CapsuleFit` in its TCP
        frame holding the object's seen points and the space under them
        (:func:`~lgp_binpick.perception.proposals.carried_points`, once per grasp); None without an image or
        where the grasp is on no seen object."""
        if self.config.perception.grasps != "detector" or self._round_image() is None:
            return None
        key = ("bound",) + self._pose_key(grasp)
        if key not in self._shapes:
            from lgp_binpick.collision import fit_capsule
            from lgp_binpick.perception.proposals import carried_points

            V = carried_points(grasp, self._points, self._image.camera, self.problem.cell.table_top, inside=self._bin_floor())
            self._shapes[key] = None if V is None else fit_capsule(V)
        return self._shapes[key]

    def _carried_apart(self, a: Grasp, b: Grasp) -> bool:
        """Whether the bounds of the objects grasps ``a`` and ``b`` would carry lie at least
        ``task.together.carried_bounds`` apart where they are grasped (:meth:`_carried_bound`,
        :func:`~lgp_binpick.motion.checkers.bound_distance`; True where either has no bound; once per pair)."""

        def apart() -> bool:
            fa, fb = self._carried_bound(a), self._carried_bound(b)
            if fa is None or fb is None:
                return True
            from lgp_binpick.motion.checkers import bound_distance

            return bound_distance(fa, a.T_world_tcp(), fb, b.T_world_tcp()) >= float(self.config.task.together.carried_bounds)

        return self._per_pair("apart", a, b, apart)

    def _per_pair(self, tag: str, a: Grasp, b: Grasp, compute: Callable[[], Any]) -> Any:
        """``compute()`` for the pair of grasps ``a``, ``b`` under ``tag``, once per pair in the round: keyed by
        identity (the task level asks for the same pairs many times); the entry holds the two grasps, so that
        their ids are not reused within the round."""
        key = (tag, min(id(a), id(b)), max(id(a), id(b)))
        hit = self._shapes.get(key)
        if hit is None:
            hit = self._shapes[key] = (a, b, compute())
        return hit[2]

    def _one_object(self, a: Grasp, b: Grasp) -> bool:
        """Whether grasps ``a`` and ``b`` may be on one object: at most ``max_object_length`` apart, with no
        floor seen between them in this round's depth image
        (:func:`~lgp_binpick.perception.proposals.floor_between`, once per pair; False without an image)."""
        def same() -> bool:
            if (float(np.linalg.norm(np.asarray(a.position) - np.asarray(b.position))) > self.config.task.max_object_length
                    or self._round_image() is None):
                return False
            from lgp_binpick.perception.proposals import floor_between

            return not floor_between(a, b, self._points, self._image.camera, self.problem.cell.table_top)

        return self._per_pair("floor", a, b, same)

    def _object_gap(self, a: Grasp, b: Grasp) -> float:
        """The clearance in the table plane between the objects under grasps ``a`` and ``b`` in this round's
        depth image [m] (:func:`~lgp_binpick.perception.proposals.regions_gap` of their
        :func:`~lgp_binpick.perception.proposals.seen_region` regions: 0 where one holds both grasps); a
        grasp on no seen object counts as its grasp point. Once per pair (:meth:`_per_pair`)."""

        def gap() -> float:
            from lgp_binpick.perception.proposals import region_points, regions_gap

            ra, rb = self._region(a), self._region(b)
            if ra is not None and rb is not None:
                return regions_gap(ra, rb, self._points)
            # the grasp point of a grasp on no seen object, against the other's region or point
            pts = [np.asarray(region_points(r, self._points)[:, :2]) if r is not None
                   else np.asarray(g.position, float)[None, :2] for r, g in ((ra, a), (rb, b))]
            return float(np.min(np.linalg.norm(pts[0][:, None] - pts[1][None], axis=-1)))

        return self._per_pair("gap", a, b, gap)

    def _touching(self, a: Grasp, b: Grasp) -> bool:
        """Whether the objects under grasps ``a`` and ``b`` touch in this round's depth image (False where
        either is not seen on an object, or without an image)."""
        ra, rb = self._region(a), self._region(b)
        if ra is None or rb is None:
            return False
        from lgp_binpick.perception.proposals import regions_touch

        return regions_touch(ra, rb)

    def _region(self, grasp: Grasp):
        """:func:`~lgp_binpick.perception.proposals.seen_region` of ``grasp`` in this round's image (once per
        grasp), None without an image."""
        image = self._round_image()
        if image is None:
            return None
        key = ("region",) + self._pose_key(grasp)
        if key not in self._shapes:
            from lgp_binpick.perception.proposals import seen_region

            self._shapes[key] = seen_region(grasp, self._points, image.camera, self.problem.cell.table_top,
                                            inside=self._bin_floor())
        return self._shapes[key]

    def _round_image(self):
        """This round's depth image, its surface points computed once; None if the round has none (the
        oracle's grasps read no image: it is taken here then, from the world, if it has a camera)."""
        if self._image is None:
            if not hasattr(self.world, "depth_image") or isinstance(self.world, KinematicWorld):
                return None
            self._image = self._take_image()
        if self._points is None:
            from lgp_binpick.perception.postprocess import surface_points

            self._points = surface_points(self._image.depth, self._image.camera)
        return self._image

    def _segment_of(self, grasp: Grasp) -> int | None:
        """The depth-image segment (:func:`~lgp_binpick.perception.proposals.object_segments`, computed once
        per image) that ``grasp`` is on; None without an image or off every object."""
        from lgp_binpick.perception.proposals import segment_of

        labels = self._round_labels()
        return None if labels is None else segment_of(grasp, labels, self._image.camera)

    def _round_labels(self) -> np.ndarray | None:
        """This round's depth-image segments (:func:`~lgp_binpick.perception.proposals.object_segments` over
        the bin floor, computed once per image); None without an image."""
        from lgp_binpick.perception.proposals import object_segments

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
        """The executor's ``revise`` callback of a staggered ``plan`` (``PipelineConfig.perception.second_look.enabled``), None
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
        if not (self.config.perception.second_look.enabled and self.config.perception.grasps == "detector" and plan.delays and len(set(plan.delays)) > 1):
            return None
        from lgp_binpick.perception.postprocess import surface_points
        from lgp_binpick.perception.proposals import surface_change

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
                     > self.config.perception.second_look.tolerance]
            if not moved:
                look["perception_ms"] = (time.perf_counter() - t0) * 1e3
                return None
            new = self._usable(self._detector(image))
            t1, c1 = time.perf_counter(), time.thread_time()
            look["perception_ms"] = (t1 - t0) * 1e3
            # this round's image is the new one now: the re-planned second wave's carried objects are sized
            # from it (the first wave's are memoised from the first image)
            self._image, self._points, self._labels = image, points, None

            options = self._look_options(moved, new)
            out = self._look_replan(plan, space, choice, options, start, look) if any(options.values()) else None
            look["revise_ms"] = (time.perf_counter() - t1) * 1e3
            look["revise_cpu_ms"] = (time.thread_time() - c1) * 1e3
            log.debug("second look at step %d: arms %s moved, %s options, revised %s", start, [c.arm for c in moved],
                      {k: len(v) for k, v in options.items()}, look["revised"])
            return out

        return revise

    def _look_key(self, g: Grasp, fallback: int) -> int:
        """The object key of a grasp in the second look's re-planning: with ``segment_objects``, the grasp's
        segment of the new image (a range of its own, from :data:`LOOK_SEGMENT_KEY`: the first image's segments
        are other numbers), else ``fallback``."""
        seg = self._segment_of(g) if self.config.perception.segment_objects else None
        return fallback if seg is None else LOOK_SEGMENT_KEY + seg

    def _look_options(self, moved: Sequence[Candidate], new: Sequence[Grasp]) -> dict[int, list[Candidate]]:
        """Per arm of the ``moved`` second-wave candidates: up to three of the new image's detections ``new``
        within ``second_look.radius`` [m] of its grasp in the table plane, nearest first, that the arm reaches."""
        options: dict[int, list[Candidate]] = {}
        for j, c in enumerate(moved):
            near = sorted((float(np.linalg.norm(g.position[:2] - c.grasp.position[:2])), n, g) for n, g in enumerate(new))
            opts = []
            for dist, n, g in near:
                if dist > self.config.perception.second_look.radius or len(opts) == 3:
                    break
                r = reach(self.workcell, self.checker, c.arm, g, self.config.task.action_space, self.cache)
                if r.success:
                    opts.append(Candidate(c.arm, g, r.q_pregrasp, r.q_grasp, self._look_key(g, -1 - 1000 * j - n)))
            options[c.arm] = opts
        return options

    def _look_replan(self, plan: RoundPlan, space: ActionSpace, choice: Sequence[Candidate],
                     options: dict[int, list[Candidate]], start: int, look: dict) -> RoundPlan | None:
        """The rest of ``plan`` from segment ``start`` on, planned again with the second look's ``options``
        (the first joint action whose schedule is feasible for the round's delays and whose rest plans, at most
        three re-plans), or None (the plan is kept). Per arm the new options come nearest first, then its first
        grasp (kept if no new one fits with the others); the arms that did not move keep theirs. ``look``
        receives ``revised`` (the arms whose grasp was replaced) and ``plan`` (the round as executed)."""
        per_arm: list[list[Candidate]] = [[] for _ in range(self.workcell.n_arms)]
        for c, d in zip(choice, plan.delays, strict=True):
            kept = replace(c, object_key=self._look_key(c.grasp, c.object_key)) if d > 0 else c
            per_arm[c.arm] = options.get(c.arm, []) + [kept]
        sub = ActionSpace(self.workcell, self.checker, per_arm, self.config.task.action_space)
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
                    look["revised"] = tuple(a.arm for a, b in zip(combo, choice, strict=True) if a.grasp is not b.grasp)
                    look["plan"] = RoundPlan(r.plan.action, plan.segments[:start] + r.plan.segments, plan.timings_ms,
                                             delays=plan.delays)
                    return r.plan
        return None

    def _choose(self, grasps: Sequence[Grasp], index: int, by_segment: bool = False) -> tuple[ActionSpace, Selection]:
        """The round's action space over ``grasps`` and the policy's choice, planned (with its fallbacks).
        ``by_segment``: grasps on one depth-image segment count as one object (as with ``segment_objects``)."""
        keyed = self.config.perception.segment_objects or by_segment or self._table_regions
        space = ActionSpace.build(self.workcell, self.checker, grasps, self.config.task.action_space, self.cache,
                                  arm_checker=self.arm_checker,
                                  object_of=(lambda g: self._object_of(g, by_segment)) if keyed else None)
        if self.config.task.touching_same_wave:
            space.touching = self._touching
        if self.config.task.floor_between:
            space.one_object = self._one_object
        rules = self.config.task.together
        if rules.carried_bounds is not None:
            space.carried_apart = self._carried_apart
        gap = rules.min_object_gap if rules.min_object_gap > 0 and self._round_image() is not None else 0.0
        ctx = TaskContext(space, self.rng, index, self.config.task.max_actions,
                          object_gap=self._object_gap if gap > 0 else None, min_object_gap=gap,
                          min_quality=rules.min_quality)
        sel = choose_and_plan(self.policy, ctx, lambda a: self.planner(a, space),
                              self.config.task.max_attempts, max_fallback_attempts=self.config.task.max_fallback_attempts)
        return space, sel

    def _discount_unbalanced(self, grasps: Sequence[Grasp]) -> list[Grasp]:
        """``grasps`` with each quality divided by ``1 + (d / balance_length)^2``, ``d`` the lever of the
        grasp's depth-image region about its closing axis (:func:`~lgp_binpick.perception.proposals.lever_arm`
        to the region's :func:`~lgp_binpick.perception.proposals.segment_centroids`), and, for each grasp
        with a lever over ``balance_slide`` [m], one slid along the object towards its centroid
        (:meth:`_slide_to_centroid`) where the image shows the hand can take it there. Unchanged with
        ``balance_length`` 0, without an image, or for a grasp on no region."""
        from lgp_binpick.perception.proposals import lever_arm, segment_centroids

        L = self.config.perception.balance_length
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
            if d > self.config.perception.balance_slide:
                s = self._slide_to_centroid(g, seg, centroids[seg])
                if s is not None and all(np.linalg.norm(s.position - x.position) > 0.005 for x in slid):
                    slid.append(ranked(s, lever_arm(s, centroids[seg])))
        return out + slid

    def _slide_to_centroid(self, grasp: Grasp, segment: int, centroid: np.ndarray,
                           fractions: tuple[float, ...] = (1.0, 0.75, 0.5)) -> Grasp | None:
        """``grasp`` moved along the horizontal axis across its closing direction by ``fractions`` of the way
        to where its closing axis passes through ``centroid``, the first that stays on the grasp's
        depth-image ``segment``, where the object seen along the closing line is as wide as the grasp
        (within 1 cm: :func:`~lgp_binpick.perception.proposals.seen_width`) and the hand model gives it a
        height with grip (:func:`~lgp_binpick.perception.proposals.grasp_height`, tilted to the surface with
        ``tilt_grasps``); None where none does."""
        from lgp_binpick.perception.proposals import across_closing, grasp_height, seen_width, tilt_to_surface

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
                                   margins=self.config.perception.narrow_openings)
            if grip < shape.min_grip:
                continue
            return tilt_to_surface(g, self._points, cam, window=self.config.perception.tilt_window) if self.config.perception.tilt_grasps else g
        return None

    def _discount_off_floor(self, grasps: Sequence[Grasp]) -> list[Grasp]:
        """``grasps`` with the quality of those whose finger pads would not come down on floor seen in this
        round's depth image multiplied by ``off_floor_quality`` (:func:`~lgp_binpick.perception.proposals.pads_on_floor`)."""
        from lgp_binpick.perception.proposals import pads_on_floor

        w = self.config.perception.off_floor_quality
        if w == 1.0 or self._round_image() is None:
            return list(grasps)
        heights = self._points[..., 2]
        floor = self.problem.cell.table_top
        return [g if pads_on_floor(g, heights, self._image.camera, self._hand, floor) else replace(g, quality=g.quality * w)
                for g in grasps]

    def _segment_grasps(self) -> list[Grasp]:
        """Principal-axis grasps on this round's depth-image regions
        (:func:`~lgp_binpick.perception.proposals.segment_grasps`); none without an image."""
        from lgp_binpick.perception.proposals import segment_grasps

        labels = self._round_labels()
        if labels is None:
            return []
        return segment_grasps(self._points, labels, self._image.camera, self._hand, self.problem.cell.table_top, self._z_min,
                              margins=self.config.perception.narrow_openings)

    def _wall_push(self, common: dict) -> RoundRecord | None:
        """A push round (``PipelineConfig.task.wall_push``): the first of this round's
        :func:`~lgp_binpick.motion.push.wall_pushes` not tried before in the episode that an arm can
        plan (:func:`~lgp_binpick.motion.push.plan_wall_push`), executed; None if there is none. The
        search's time is added to the round's motion planning in ``common`` (the round's record fields)."""
        from lgp_binpick.motion.push import plan_wall_push, wall_pushes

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
        out = self._execute(found, None, defer=False)
        self.plans.append(found)
        self._n_pushes += 1
        return RoundRecord(status="pushed", arms=found.arms, exec_s=out.duration, collisions=tuple(out.collisions),
                           in_bin=len(self.world.object_poses()), elsewhere=out.elsewhere, **common)

    def _take_image(self):
        """This round's depth image: the one taken during the round before (``execution.early_image``), or
        the world's now."""
        image, self._next_image = self._next_image, None
        return self.world.depth_image() if image is None else image

    def lift_check(self, plan: RoundPlan, revise, state: dict):
        """The ``revise`` callable of a round with ``execution.lift_check.enabled`` (``revise`` as it is where the
        check does not apply: a staggered round, or a world that cannot tell).

        Before the transfer it asks the world which objects rose with the arms' own
        (:meth:`~lgp_binpick.loop.world.MujocoWorld.lifted_along`); where any did, the rest of the round becomes
        :func:`~lgp_binpick.motion.put_back.put_back_plan` and ``state`` receives ``along`` (arm -> the objects
        lifted along by it) and ``plan`` (the round as executed); else ``revise`` decides."""
        cfg = self.config.execution.lift_check
        if (not cfg.enabled or plan.delays or tuple(s.phase for s in plan.segments) != PICK_PHASES
                or not hasattr(self.world, "lifted_along")):
            return revise
        at = PICK_PHASES.index("transfer")
        amax = self.workcell.acceleration_limit[self.workcell.arm_indices(plan.arms)]

        def wrapped(i: int):
            if i == at:
                along = self.world.lifted_along(cfg.rise, cfg.speed)
                if along:
                    rest = put_back_plan(plan, amax)
                    state["along"] = along
                    state["plan"] = replace(plan, segments=plan.segments[:i] + rest.segments)
                    log.debug("lift check: arms %s lifted %s along; putting back", list(along), along)
                    return rest
            return None if revise is None else revise(i)

        return wrapped

    def _early_capture(self, plan: RoundPlan, revise, capture: dict):
        """The ``revise`` callable of an execution that also takes the next round's depth image at the first
        segment boundary after the lift at which no arm is in the camera's view (``execution.early_image``),
        noting the simulation's clock then (``capture``: ``image``, ``t`` [s])."""
        after = 1 + max((i for i, s in enumerate(plan.segments) if "lift" in s.phase.split("+")),
                        default=len(plan.segments) - 1)

        def wrapped(i: int):
            if "image" not in capture and i > after - 1:
                image = self.world.clear_view_image()
                if image is not None:
                    capture["image"], capture["t"] = image, self.world.sim_time
            return None if revise is None else revise(i)

        return wrapped

    def step(self, index: int) -> RoundRecord:
        """One round; its record counts the OMPL queries the wall-clock cap stopped (``capped``) and, with
        ``execution.overlap``, the part of its planning hidden in the round before's execution (``hidden_ms``)."""
        n_capped = self._linear.capped
        budget, self._hidden_budget_s = self._hidden_budget_s, 0.0
        overlapped = self.config.execution.overlap and self._next_image is not None
        r = self._step(index)
        hidden = min(r.perception_ms + r.cycle_ms, budget * 1e3) if overlapped else 0.0
        r = replace(r, capped=self._linear.capped - n_capped, hidden_ms=hidden)
        if r.release == "pending":
            self._awaiting[self._last_index] = r
        return r

    def _step(self, index: int) -> RoundRecord:
        t0 = time.perf_counter()
        self._linear.state = self.arm_state  # every arm starts its round where its last one ended
        grasps = self.propose()
        t1 = time.perf_counter()
        c1 = time.thread_time()
        space, sel = self._choose(grasps, index)
        task_ms, ik_ms, plan_ms, attempts = space.build_ms + sel.task_ms, space.ik_ms, sel.plan_ms, list(sel.attempts)
        n_segment = 0
        if not sel.success and self.config.perception.segment_fallback and self._detector is not None:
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
            if self.config.task.wall_push and self._n_pushes < self.config.task.max_pushes:
                pushed = self._wall_push(common)
                if pushed is not None:
                    return pushed
            status = "no_grasp" if space.empty else "planning_failed"
            return RoundRecord(status=status, in_bin=len(self.world.object_poses()), **common)
        plan: RoundPlan = sel.outcome.plan
        look: dict = {}
        revise = self.second_look(plan, space, look)
        revise = self.lift_check(plan, revise, look)
        capture: dict = {}
        if self.config.execution.early_image and hasattr(self.world, "clear_view_image"):
            t_start = self.world.sim_time
            revise = self._early_capture(plan, revise, capture)
        out = self._execute(plan, revise)
        self._last_index = out.index
        if "image" in capture:
            self._next_image = capture["image"]
            self._hidden_budget_s = max(0.0, out.duration - (capture["t"] - t_start))
        plan = look.get("plan", plan)  # as executed (the second look or the lift check may have replaced its rest)
        along = look.get("along", {})
        self.arm_state = self.arm_state.copy()
        self.arm_state[self.workcell.arm_indices(plan.arms)] = plan.segments[-1].trajectory.q[-1]
        common["perception_ms"] += look.get("perception_ms", 0.0)
        common["cycle_cpu_ms"] += look.get("revise_cpu_ms", 0.0)
        self.plans.append(plan)
        arms = plan.arms
        r = RoundRecord(
            status="executed", arms=arms, objects=tuple(plan.action.grasps[k].object_id for k in arms),
            success=tuple(bool(out.success.get(k, False)) for k in arms),
            openings=tuple(round(grasp_opening(self.workcell, plan.action.grasps[k]), 4) for k in arms),
            widths=tuple(round(float(plan.action.grasps[k].width), 4) for k in arms),
            qualities=tuple(round(float(plan.action.grasps[k].quality), 4) for k in arms),
            poses=tuple(_grasp_pose(plan.action.grasps[k]) for k in arms),
            origins=tuple(self.origin(plan.action.grasps[k]) for k in arms),
            lifted=tuple(bool(out.lifted[k]) for k in arms) if out.lifted else (), picked=tuple(out.picked),
            lost_phase=tuple(out.lost_phase.get(k) for k in arms) if out.lost_phase else (),
            **{key: tuple(getattr(out, key).get(k) for k in arms) if getattr(out, key) else ()
               for key in ("aimed_at", "closed_on", "touched_open")},
            # a round put back: every arm that lifted its object put it back; the others failed as they did
            failure=tuple("put_back" if along and out.lifted.get(k) else out.failure.get(k) for k in arms)
            if out.failure else (),
            lifted_along=tuple(along.get(k, ()) for k in arms) if along else (),
            fell_back=sel.fell_back, motion_stages_ms=dict(sel.outcome.timings_ms), exec_s=out.duration,
            collisions=tuple(out.collisions), carried_contacts=tuple(out.carried_contacts),
            in_bin=len(self.world.object_poses()), elsewhere=out.elsewhere, delays=plan.delays,
            looked=look.get("looked", False), revised=look.get("revised", ()),
            revise_ms=look.get("revise_ms", 0.0), release="pending" if out.pending else "settled", **common)
        # a pending release: what the gripper knew at the open command (RoundRecord.held), never the landing
        delivered = set(r.held) if out.pending else {k for k, ok in zip(arms, r.success, strict=True) if ok}
        if along:  # a round put back: the arms that lifted others along failed, and those that lifted nothing
            failed = [plan.action.grasps[k] for k in arms if k in along or not out.lifted.get(k, False)]
        else:
            failed = [plan.action.grasps[k] for k in arms if k not in delivered]
        self._failed_before = np.array([g.position for g in failed], float).reshape(-1, 3)
        for g in failed:
            self._failed.add(self._grasp_key(g))
            if g.object_id is not None:
                self._object_failures[g.object_id] = self._object_failures.get(g.object_id, 0) + 1
        return r

    def _execute(self, plan: RoundPlan, revise, defer: bool = True):
        """``plan`` executed by the world (its release deferred with ``execution.defer_release`` and ``defer``);
        the earlier rounds' releases judged meanwhile completed in the record (:meth:`_judged`)."""
        kw = {} if revise is None else {"revise": revise}
        if defer and self.config.execution.defer_release:
            kw["defer_release"] = True
        out = self.world.execute(plan, **kw)
        for j in out.judged:
            self._judged(j, "next_round")
        return out

    def _judged(self, out, when: str) -> RoundRecord | None:
        """Complete the pending round whose release ``out`` (an
        :class:`~lgp_binpick.loop.records.ExecutionOutcome` of the world's round ``out.index``) judged: its
        success, picks and the simulator's view of the grasps become the judged ones, the final settle's
        contacts and time (``when`` ``final_settle``) are added to its own, and ``release`` says ``when``. The
        record in :attr:`record` is replaced; returns the completed record (None for a round not awaited)."""
        r = self._awaiting.pop(out.index, None)
        if r is None:
            return None
        arms = r.arms
        new = replace(
            r, success=tuple(bool(out.success.get(k, False)) for k in arms), picked=tuple(out.picked),
            lifted=tuple(bool(out.lifted[k]) for k in arms) if out.lifted else r.lifted,
            lost_phase=tuple(out.lost_phase.get(k) for k in arms) if out.lost_phase else r.lost_phase,
            **{key: tuple(getattr(out, key).get(k) for k in arms) if getattr(out, key) else getattr(r, key)
               for key in ("aimed_at", "closed_on", "touched_open", "failure")},
            collisions=tuple(r.collisions) + tuple(out.collisions), exec_s=r.exec_s + out.duration,
            elsewhere=out.elsewhere, release=when)
        rounds = self.record.rounds_detail
        for i, x in enumerate(rounds):
            if x is r:
                rounds[i] = new
        return new

    def finish(self) -> tuple[RoundRecord, ...]:
        """Judge the releases still pending (``execution.defer_release``) in a final settle of the world
        (:meth:`~lgp_binpick.loop.world.World.finish`): the completed records (``release`` ``final_settle``,
        the settle's time in ``exec_s``), also replaced in :attr:`record`; none without pending rounds.
        :meth:`run` calls it before the arms go home."""
        finish = getattr(self.world, "finish", None)
        if finish is None or not self._awaiting:
            return ()
        return tuple(x for x in (self._judged(o, "final_settle") for o in finish()) if x is not None)

    def return_home(self) -> tuple[float, tuple[Collision, ...]]:
        """The arms not at home (parked, ``motion.park``) go home together: one straight min-jerk motion at the
        full joint limits (the parked arms carry nothing), checked on the exact meshes and executed by the world (the kinematic world only
        times it). Returns its duration [s] and the contacts the world saw (none if every arm is home)."""
        w = self.workcell
        arms = tuple(k for k in range(w.n_arms)
                     if not np.array_equal(self.arm_state[w.arm_indices((k,))], w.arm(k).home))
        if not arms:
            return 0.0, ()
        idx = w.arm_indices(arms)
        vmax, amax = w.velocity_limit[idx], w.acceleration_limit[idx]
        a, b = self.arm_state[idx], w.q_home[idx]
        traj = min_jerk_segment(a, b, vmax, amax, arms=arms)
        if not self.checker.motion_valid(w.compose(a, arms, self.arm_state), w.q_home, self._linear.resolution):
            log.warning("the straight return home of arms %s collides on the exact meshes; executed anyway", arms)
        self.arm_state = w.q_home.copy()
        self._linear.state = self.arm_state
        if hasattr(self.world, "move"):
            return self.world.move(traj)
        return float(traj.duration), ()

    def left_reasons(self) -> dict[int, str]:
        """Why each object still in the bin (or on the table beside it, ``perception.table_margin``) was not picked, judged on the oracle's analytic grasps at its
        pose now: ``no_top_grasp`` (tilted or standing), ``covered`` (another object lies over all its
        grasps), ``failed`` (its grasps failed ``max_object_failures`` times), ``unreachable`` (no arm
        reaches any of its visible grasps without collision, :func:`~lgp_binpick.task.reach`, the fingers
        closing onto it checked as well, ``ActionSpaceConfig.check_closing``, whatever the loop used),
        ``missed`` (some arm reaches one: the loop's grasps did not get it)."""
        poses = self.remaining()
        judge = dataclasses.replace(self.config.task.action_space, check_closing=True)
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
            elif self._object_failures.get(o.id, 0) >= self.config.task.max_object_failures:
                out[o.id] = "failed"
            else:
                ok = any(reach(self.workcell, self.checker, k, g, judge, cache).success
                         for g in seen for k in range(self.workcell.n_arms))
                out[o.id] = "missed" if ok else "unreachable"
        return out

    def run(self, progress: Callable[[RoundRecord], None] | None = None) -> EpisodeRecord:
        """Rounds until the bin is empty (and the table beside it, ``perception.table_margin``), nothing was executed ``max_idle_rounds`` times in a row, or
        ``max_rounds``. ``progress`` is called after every round. A round the lift check put back
        (``execution.lift_check``) neither counts towards the idle rounds nor ends a run of them."""
        t0 = time.perf_counter()
        idle = 0
        rec = self.record
        for i in range(self.config.max_rounds):
            if not self.remaining():
                rec.stop_reason = "bin_empty"
                break
            r = self.step(i)
            rec.rounds_detail.append(r)
            if progress is not None:
                progress(r)
            # a pending round (``execution.defer_release``) made progress if the gripper held an object to the open
            progress_made = bool(r.held) if r.release == "pending" else bool(r.picked)
            if r.lifted_along and not progress_made:
                continue  # a round put back (execution.lift_check) is neither idle nor progress
            idle = idle + 1 if (r.status != "executed" or not progress_made) else 0
            if idle >= self.config.max_idle_rounds:
                rec.stop_reason = "no_grasp" if r.status == "no_grasp" else "no_progress"
                break
        else:
            rec.stop_reason = "max_rounds"
        if not rec.stop_reason:
            rec.stop_reason = "bin_empty"
        if not self.remaining():
            rec.stop_reason = "bin_empty"
        self.finish()
        rec.home_s, rec.home_collisions = self.return_home()
        rec.left = self.left_reasons()
        rec.final, rec.final_positions = final_states(self.world, [o.id for o in self.problem.objects],
                                                      {i for r in rec.rounds_detail for i in r.picked})
        rec.wall_s = time.perf_counter() - t0
        log.info("%s/%s seed %d: %d/%d picked in %d rounds (%s)", rec.problem, rec.policy, rec.seed, rec.picked,
                 rec.objects, rec.rounds, rec.stop_reason)
        return rec


def clear_bin(problem: Problem, config: PipelineConfig = PipelineConfig(), seed: int = 0, policy: Policy | None = None,
              progress: Callable[[RoundRecord], None] | None = None, **kwargs) -> EpisodeRecord:
    """Clear one bin with the IMAPIP loop and return its record."""
    return Pipeline(problem, config, seed, policy, **kwargs).run(progress)
