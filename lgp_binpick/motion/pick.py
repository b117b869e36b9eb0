"""Pick motions of a joint action: the joint paths of one pick round of several arms.

For a :class:`~lgp_binpick.types.JointAction` (one grasp per active arm) the round is, for all active arms
together (the other arms stay where ``q_rest`` holds them):

1. ``approach``: home -> pre-grasp (planned in the composite space of the active arms),
2. ``descend``: pre-grasp -> grasp (a straight joint motion; IK solves the grasp from the pre-grasp),
3. ``lift``: grasp -> lift, the TCP ``lift_height`` [m] above the grasp (straight),
4. ``transfer``: lift -> drop, the TCP ``transfer_height`` [m] above each arm's drop-zone centre (planned),
5. ``retreat``: drop -> home (planned).

Every motion is first tried as a straight joint-space segment and kept when valid (the planner does
this); the ``descend`` and ``lift`` motions must be straight. While the object is carried (lift, transfer)
the fingers are closed to the grasp width. Gripper closing and opening (``grasp``, ``place``) are not
motions and have no path here.

:func:`choose_joint_grasp` picks a kinematically feasible joint grasp: every active arm reaches its
grasp (pre-grasp and grasp IK), on different objects, and all grasp configurations are collision-free
together.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from lgp_binpick.collision import CollisionChecker
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.kinematics import GraspConfigurations, IKConfig, grasp_configurations, solve_ik
from lgp_binpick.motion.sampling import PlannerConfig, PlanResult, PlanStatus, SamplingPlanner
from lgp_binpick.types import Grasp, JointAction, JointPath
from lgp_binpick.workcell import Workcell

log = logging.getLogger(__name__)

#: The motion phases of a pick round that have a joint path, in order.
MOTION_PHASES = ("approach", "descend", "lift", "transfer", "retreat")


@dataclass(frozen=True)
class PickConfig:
    """Settings of :class:`PickPlanner`.

    Attributes:
        planner: settings of the sampling planner used for every planned motion.
        lift_height: TCP rise after grasping [m]; None: the cell's ``gripper.lift_height``.
        transfer_height: TCP height above the table at the drop zone [m]; None: the cell's.
        ik: IK settings for the lift and drop configurations.
        include_return: also plan the way back with the object (lift, transfer, retreat).
    """

    planner: PlannerConfig = field(default_factory=PlannerConfig)
    lift_height: float | None = None
    transfer_height: float | None = None
    ik: IKConfig = field(default_factory=lambda: IKConfig(restarts=3))
    include_return: bool = True

    def __post_init__(self):
        for name in ("lift_height", "transfer_height"):
            v = getattr(self, name)
            if v is not None and not (np.isfinite(v) and v >= 0):
                raise InvalidInputError(f"pick {name} must be >= 0 m, got {v}")


@dataclass(frozen=True)
class PickResult:
    """Result of :meth:`PickPlanner.plan`.

    Attributes:
        success: every phase has a valid path.
        action: the joint action.
        arms: the active arms (the columns of every path).
        paths: (phase, path) of the phases planned so far, in order.
        results: (phase, planner result) for the same phases.
        failed_phase: the first phase that failed ('' on success).
        status: the status of the failed phase (or of the last one on success).
        configurations: named configurations of the active arms ('home', 'pregrasp', 'grasp', 'lift', 'drop') [rad].
        time_total: wall time [s].
        message: detail of a failure.
    """

    success: bool
    action: JointAction
    arms: tuple[int, ...]
    paths: tuple[tuple[str, JointPath], ...]
    results: tuple[tuple[str, PlanResult], ...]
    failed_phase: str = ""
    status: PlanStatus | None = None
    configurations: dict = field(default_factory=dict, compare=False)
    time_total: float = 0.0
    message: str = ""

    def path(self, phase: str) -> JointPath:
        """The path of one phase (KeyError naming the planned phases if absent)."""
        for p, path in self.paths:
            if p == phase:
                return path
        raise KeyError(f"phase {phase!r} has no path; planned phases: {[p for p, _ in self.paths]}")


def _top_down_at(workcell: Workcell, R_world_tcp: np.ndarray, xyz) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R_world_tcp
    T[:3, 3] = xyz
    return T


def choose_joint_grasp(
    workcell: Workcell,
    grasps: Sequence[Grasp],
    arms: Sequence[int],
    checker: CollisionChecker,
    rng: np.random.Generator,
    q_rest=None,
    max_candidates: int = 40,
    jitter_m: float = 0.15,
) -> tuple[JointAction, dict[int, GraspConfigurations]] | None:
    """A kinematically feasible joint grasp for ``arms`` (the paper's first-level choice), or None.

    Each arm tries the grasps nearest its base first, the distances perturbed by a uniform random
    ``jitter_m`` [m] (from ``rng``), so that the arms take objects on their own side of the bin; it takes
    the first grasp it reaches
    (pre-grasp and grasp IK, collision-free with the other arms at ``q_rest``) on an object no other arm
    has taken, such that the pre-grasp and the grasp configurations of all arms chosen so far are
    collision-free together.

    Args:
        workcell: the cell.
        grasps: candidate grasps (with ``object_id`` set, to keep the arms on different objects).
        arms: the arms that must all grasp.
        checker: collision checker.
        rng: random generator (seeded by the caller).
        q_rest: full configuration of the arms at rest (default: home).
        max_candidates: per arm, the number of grasps tried [-].
        jitter_m: random perturbation of the grasp-to-base distances that order the candidates [m].
    """
    q_rest = workcell.q_home if q_rest is None else np.asarray(q_rest, float)
    if not grasps:
        return None
    pos = np.array([g.position[:2] for g in grasps])
    jitter = rng.uniform(0.0, jitter_m, len(grasps))
    chosen: dict[int, tuple[Grasp, GraspConfigurations]] = {}
    for arm in arms:
        taken = {g.object_id for g, _ in chosen.values()}
        tried = 0
        base = workcell.arms[arm].T_world_base.translation[:2]
        order = np.argsort(np.linalg.norm(pos - base, axis=1) + jitter)
        for i in order:
            g = grasps[int(i)]
            if g.object_id is not None and g.object_id in taken:
                continue
            tried += 1
            if tried > max_candidates:
                break
            gc = grasp_configurations(workcell, arm, g, checker, q_rest)
            if not gc.success:
                continue
            trial = {**chosen, arm: (g, gc)}
            ks = list(trial)
            q_pre = workcell.compose(np.concatenate([trial[k][1].q_pregrasp for k in ks]), ks, q_rest)
            q_g = workcell.compose(np.concatenate([trial[k][1].q_grasp for k in ks]), ks, q_rest)
            if checker.is_valid(q_pre) and checker.is_valid(q_g):
                chosen[arm] = (g, gc)
                break
        if arm not in chosen:
            return None
    action = JointAction(tuple(chosen[k][0] if k in chosen else None for k in range(workcell.n_arms)))
    return action, {k: v[1] for k, v in chosen.items()}


class PickPlanner:
    """Plan the joint paths of a pick round for a joint action.

    Args:
        workcell: the cell.
        checker: collision checker (new one by default).
        config: settings.
    """

    def __init__(self, workcell: Workcell, checker: CollisionChecker | None = None, config: PickConfig | None = None):
        self.workcell = workcell
        self.checker = checker if checker is not None else CollisionChecker(workcell)
        self.config = config if config is not None else PickConfig()
        self.planner = SamplingPlanner(workcell, self.checker, self.config.planner)

    def configurations(self, action: JointAction, q_rest=None,
                       grasp_configs: dict[int, GraspConfigurations] | None = None) -> dict[str, np.ndarray] | str:
        """The named configurations of the active arms, or the reason (a string) why there are none."""
        w = self.workcell
        cfg = self.config
        arms = action.active_arms
        if not arms:
            raise InvalidInputError("joint action has no active arm")
        w.spec.require("drop_zone", "the pick round's configurations (the drop above the arm's zone)")
        if len(action.grasps) != w.n_arms:
            raise InvalidInputError(f"joint action has {len(action.grasps)} entries; cell {w.name} has {w.n_arms} arms")
        q_rest = w.q_home if q_rest is None else q_rest
        lift_h = w.spec.gripper.lift_height if cfg.lift_height is None else cfg.lift_height
        transfer_h = w.spec.gripper.transfer_height if cfg.transfer_height is None else cfg.transfer_height
        out: dict[str, list[np.ndarray]] = {k: [] for k in ("home", "pregrasp", "grasp", "lift", "drop")}
        rng = np.random.default_rng(0)
        for a in arms:
            g = action.grasps[a]
            gc = grasp_configs[a] if grasp_configs and a in grasp_configs else grasp_configurations(w, a, g, self.checker, q_rest, cfg.ik, rng)
            if not gc.success:
                return f"arm {w.arms[a].name}: {gc.reason}"
            R = w.tcp_pose(w.compose(gc.q_grasp, [a], q_rest), a).rotation
            lift = solve_ik(w, a, _top_down_at(w, R, g.position + np.array([0.0, 0.0, lift_h])), gc.q_grasp, cfg.ik, rng)
            if not lift.success:
                return f"arm {w.arms[a].name}: ik_lift"
            dz = w.spec.arms[a].drop_zone
            drop_xyz = (dz.center[0], dz.center[1], w.spec.table_top + transfer_h)
            drop = solve_ik(w, a, _top_down_at(w, R, drop_xyz), lift.q, cfg.ik, rng)
            if not drop.success:
                return f"arm {w.arms[a].name}: ik_drop"
            out["home"].append(np.asarray(q_rest)[w.arm_slice(a)])
            out["pregrasp"].append(gc.q_pregrasp)
            out["grasp"].append(gc.q_grasp)
            out["lift"].append(lift.q)
            out["drop"].append(drop.q)
        return {k: np.concatenate(v) for k, v in out.items()}

    def plan(self, action: JointAction, q_rest=None, grasp_configs: dict[int, GraspConfigurations] | None = None) -> PickResult:
        """Plan the pick round of ``action`` (see the module docstring for the phases).

        Args:
            action: one grasp per arm (None for arms that stay).
            q_rest: full configuration of the arms (default: home); the active arms start at theirs.
            grasp_configs: pre-computed grasp configurations per arm (e.g. from :func:`choose_joint_grasp`).

        Returns:
            A :class:`PickResult`; a phase that cannot be planned makes a failed result naming it.
        """
        t0 = time.perf_counter()
        w = self.workcell
        arms = action.active_arms
        q_rest = np.array(w.q_home if q_rest is None else w.check_limits(q_rest, "q_rest"), float)
        confs = self.configurations(action, q_rest, grasp_configs)
        if isinstance(confs, str):
            return PickResult(False, action, arms, (), (), "configurations", None, {}, time.perf_counter() - t0, confs)
        legs = [("approach", "home", "pregrasp", False), ("descend", "pregrasp", "grasp", True)]
        if self.config.include_return:
            legs += [("lift", "grasp", "lift", True), ("transfer", "lift", "drop", False), ("retreat", "drop", "home", False)]
        paths: list[tuple[str, JointPath]] = []
        results: list[tuple[str, PlanResult]] = []
        openings = {a: w.gripper_opening(a) for a in arms}
        try:
            for phase, a, b, straight in legs:
                if phase == "lift":  # fingers closed on the object from here on
                    for k in arms:
                        w.set_gripper(k, min(action.grasps[k].width, w.spec.gripper.max_opening))
                if phase == "retreat":
                    for k in arms:
                        w.set_gripper(k, openings[k])
                try:
                    if straight:
                        r = self.planner.plan_straight(confs[a], confs[b], arms, q_rest)
                    else:
                        r = self.planner.plan(confs[a], confs[b], arms, q_rest)
                except InvalidInputError as exc:  # e.g. the lift configuration collides
                    return PickResult(False, action, arms, tuple(paths), tuple(results), phase, None, confs,
                                      time.perf_counter() - t0, str(exc))
                results.append((phase, r))
                if not r.success:
                    return PickResult(False, action, arms, tuple(paths), tuple(results), phase, r.status, confs,
                                      time.perf_counter() - t0, f"{phase}: {r.message}")
                paths.append((phase, r.path))
        finally:
            for k, o in openings.items():
                w.set_gripper(k, o)
        return PickResult(True, action, arms, tuple(paths), tuple(results), "", results[-1][1].status, confs,
                          time.perf_counter() - t0)
