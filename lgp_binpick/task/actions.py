"""The reachability-filtered action space of one grasp round: the paper's n_1 x ... x n_N set.

Every proposed grasp is checked for every arm by IK first (pre-grasp and grasp configuration, each
collision-free with the other arms at home). The grasps that pass for arm ``k`` are its *candidates*
(``n_k`` of them); a joint action picks one candidate or nothing per arm. Joint feasibility (the paper's
kinematic-feasibility cost ``phi(a)``) asks in addition that the grasp configurations of all active arms be
collision-free *together* (and the pre-grasp configurations too), that no two arms take the same object,
and that their grasps stand at least ``min_separation`` [m] apart.

IK is where the task level spends its time (the paper's four-arm task planning took 547 ms), so:

* grasps are thinned to a few per object before IK (:func:`select_grasps`);
* a cheap reach test (TCP target farther than the Panda's reach from the shoulder) rejects without IK;
* the yaw branch nearest the arm's home orientation is solved first, the half-turn twin only if it fails;
* results are cached per (arm, grasp pose) in a :class:`ReachabilityCache` that lives for an episode, so an
  object that did not move between rounds costs nothing the next time. The IK restarts of a key are seeded
  from the key itself, so a cache hit returns exactly what a recomputation would.
"""

from __future__ import annotations

import itertools
import logging
import time
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from lgp_binpick.collision import CollisionChecker
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.kinematics import IKConfig, flip_yaw, solve_ik
from lgp_binpick.types import Grasp, JointAction
from lgp_binpick.workcell import Workcell

log = logging.getLogger(__name__)

#: Distance from a Panda's base to its shoulder joint (joint 2 axis) [m].
PANDA_SHOULDER_HEIGHT = 0.333
#: Farthest TCP distance from the shoulder a Panda reaches (flange 0.855 m, plus the hand) [m].
PANDA_REACH = 0.95
#: The fingers open this much wider than the grasp's width before they come down [m] (the pick rounds, the
#: reachability test and the perception's hand model all use it).
GRASP_OPEN_MARGIN = 0.03


def grasp_opening(workcell: Workcell, grasp: Grasp) -> float:
    """Finger opening [m] of the hand coming down to ``grasp``: its width plus :data:`GRASP_OPEN_MARGIN`, at
    most the hand's largest opening."""
    return min(workcell.spec.gripper.max_opening, float(grasp.width) + GRASP_OPEN_MARGIN)


@dataclass(frozen=True)
class ActionSpaceConfig:
    """Settings of the reachability filter and of joint feasibility.

    Attributes:
        grasps_per_object: at most this many grasps per object go to IK [-] (best quality first, spread out).
        grasp_spacing: smallest distance between two kept grasps of one object [m].
        min_separation: smallest distance between the grasps of two arms in one joint action [m].
        ik: IK settings of the reachability test (few restarts: failing fast matters more than rescuing).
        reach: TCP targets farther than this from an arm's shoulder are rejected without IK [m].
        cache_resolution: grasp poses closer than this share a cache entry [m] (and [rad] for the yaw / 10).
    """

    grasps_per_object: int = 3
    grasp_spacing: float = 0.025
    min_separation: float = 0.08
    ik: IKConfig = IKConfig(position_tol=1e-4, rotation_tol=1e-3, max_iterations=40, restarts=0)
    reach: float = PANDA_REACH
    cache_resolution: float = 5e-4

    def __post_init__(self):
        if self.grasps_per_object < 1 or self.grasp_spacing < 0 or self.min_separation < 0 or self.reach <= 0:
            raise InvalidInputError(f"invalid action space config {self}")


@dataclass(frozen=True)
class Candidate:
    """One reachable grasp of one arm.

    Attributes:
        arm: arm index.
        grasp: the grasp.
        q_pregrasp: the arm's pre-grasp configuration (7,) [rad].
        q_grasp: the arm's grasp configuration (7,) [rad].
        object_key: the object the grasp is on (its id, or a cluster id for detections without one).
    """

    arm: int
    grasp: Grasp
    q_pregrasp: np.ndarray
    q_grasp: np.ndarray
    object_key: int


@dataclass(frozen=True)
class Reach:
    """Outcome of the reachability test of one (arm, grasp): configurations or the reason it failed."""

    success: bool
    q_pregrasp: np.ndarray | None = None
    q_grasp: np.ndarray | None = None
    reason: str = ""


class ReachabilityCache:
    """IK results per (arm, grasp pose), kept across the rounds of an episode.

    Attributes:
        hits, misses: counters [-].
        ik_ms: time spent in IK and collision checks of misses [ms].
    """

    def __init__(self, resolution: float = 5e-4):
        self.resolution = float(resolution)
        self._store: dict[tuple, Reach] = {}
        self.hits = 0
        self.misses = 0
        self.ik_ms = 0.0
        #: per arm, solved (pre-grasp TCP pose, q_pregrasp) pairs: warm starts for nearby grasps
        self.seeds: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}

    def nearest_seed(self, arm: int, T_world_tcp: np.ndarray, max_distance: float = 0.15) -> np.ndarray | None:
        """The pre-grasp configuration solved for the TCP pose nearest ``T_world_tcp`` (position [m] plus
        0.1 m per radian of rotation), None if none is within ``max_distance``."""
        best, best_d = None, max_distance
        for T, q in self.seeds.get(arm, ()):
            d = float(np.linalg.norm(T[:3, 3] - T_world_tcp[:3, 3])) + 0.05 * float(np.linalg.norm(T[:3, :2] - T_world_tcp[:3, :2]))
            if d < best_d:
                best, best_d = q, d
        return best

    def key(self, arm: int, grasp: Grasp) -> tuple:
        r = self.resolution
        yaw = float(np.mod(grasp.yaw, np.pi))  # a parallel-jaw grasp is symmetric under a half turn
        return (arm, *np.round(np.asarray(grasp.position) / r).astype(int).tolist(), int(round(yaw / (10 * r))),
                *np.round(np.asarray(grasp.approach) / 0.01).astype(int).tolist(), int(round(float(grasp.width) / 0.002)))

    def get(self, k: tuple) -> Reach | None:
        out = self._store.get(k)
        if out is not None:
            self.hits += 1
        return out

    def put(self, k: tuple, value: Reach) -> None:
        self.misses += 1
        self._store[k] = value

    def __len__(self) -> int:
        return len(self._store)


def select_grasps(grasps: Sequence[Grasp], per_object: int = 3, spacing: float = 0.025, cluster_radius: float = 0.04) -> list[tuple[Grasp, int]]:
    """Thin grasps to at most ``per_object`` per object, best quality first, ``spacing`` [m] apart.

    Grasps without an ``object_id`` (detections) are clustered greedily: a grasp within ``cluster_radius``
    [m] of a cluster's best grasp joins it. Returns ``(grasp, object_key)`` pairs; the order is
    deterministic (quality descending, then input order).
    """
    order = sorted(range(len(grasps)), key=lambda i: (-float(grasps[i].quality), i))
    centres: list[tuple[np.ndarray, int]] = []
    kept: dict[int, list[Grasp]] = {}
    out: list[tuple[Grasp, int]] = []
    for i in order:
        g = grasps[i]
        if g.object_id is not None:
            key = int(g.object_id)
        else:
            key = None
            for c, k in centres:
                if float(np.linalg.norm(c - g.position)) < cluster_radius:
                    key = k
                    break
            if key is None:
                key = 1_000_000 + len(centres)
                centres.append((np.asarray(g.position), key))
        mine = kept.setdefault(key, [])
        if len(mine) >= per_object or any(float(np.linalg.norm(h.position - g.position)) < spacing for h in mine):
            continue
        mine.append(g)
        out.append((g, key))
    return out


class ActionSpace:
    """The candidates of every arm for one round, and joint feasibility of their combinations.

    Build it with :meth:`build`. ``candidates[k]`` is the tuple of arm ``k``'s reachable grasps.

    Attributes:
        workcell, checker: the cell and its collision checker.
        candidates: per arm, its candidates.
        build_ms: time to build [ms]; ik_ms: of which IK and collision checks [ms].
        rejected: per arm, a count of rejection reasons.
    """

    def __init__(self, workcell: Workcell, checker: CollisionChecker, candidates: Sequence[Sequence[Candidate]],
                 config: ActionSpaceConfig = ActionSpaceConfig()):
        self.workcell = workcell
        self.checker = checker
        self.config = config
        self.candidates: tuple[tuple[Candidate, ...], ...] = tuple(tuple(c) for c in candidates)
        self.build_ms = 0.0
        self.ik_ms = 0.0
        self.rejected: list[dict[str, int]] = [{} for _ in self.candidates]
        self._feasible: dict[tuple, bool] = {}
        self._pairs: dict[tuple, bool] = {}
        self.feasibility_checks = 0
        #: optional second checker for joint feasibility (e.g. arm-arm pairs with a safety margin)
        self.arm_checker: CollisionChecker | None = None

    # ------------------------------------------------------------------------------------------ build
    @classmethod
    def build(
        cls,
        workcell: Workcell,
        checker: CollisionChecker,
        grasps: Sequence[Grasp],
        config: ActionSpaceConfig = ActionSpaceConfig(),
        cache: ReachabilityCache | None = None,
        arms: Iterable[int] | None = None,
        arm_checker: CollisionChecker | None = None,
    ) -> ActionSpace:
        """IK-filter ``grasps`` for every arm (or only ``arms``) and return the action space.

        ``arm_checker``: a second checker that joint actions must also pass (e.g. one that tests only the
        pairs between different arms, with a safety margin)."""
        t0 = time.perf_counter()
        cache = ReachabilityCache(config.cache_resolution) if cache is None else cache
        ik_before = cache.ik_ms
        arm_list = list(range(workcell.n_arms)) if arms is None else [int(a) for a in arms]
        for k in range(workcell.n_arms):
            workcell.set_gripper(k, workcell.spec.gripper.max_opening)
        per_arm: list[list[Candidate]] = [[] for _ in range(workcell.n_arms)]
        rejected: list[dict[str, int]] = [{} for _ in range(workcell.n_arms)]
        for g, key in select_grasps(grasps, config.grasps_per_object, config.grasp_spacing):
            for k in arm_list:
                r = reach(workcell, checker, k, g, config, cache)
                if r.success:
                    per_arm[k].append(Candidate(k, g, r.q_pregrasp, r.q_grasp, key))
                else:
                    rejected[k][r.reason] = rejected[k].get(r.reason, 0) + 1
        space = cls(workcell, checker, per_arm, config)
        space.arm_checker = arm_checker
        space.rejected = rejected
        space.ik_ms = cache.ik_ms - ik_before
        space.build_ms = (time.perf_counter() - t0) * 1e3
        return space

    # ---------------------------------------------------------------------------------------- queries
    @property
    def n_arms(self) -> int:
        return len(self.candidates)

    @property
    def sizes(self) -> tuple[int, ...]:
        """``(n_1, ..., n_N)``: candidates per arm."""
        return tuple(len(c) for c in self.candidates)

    @property
    def empty(self) -> bool:
        return not any(self.candidates)

    def arms_with_candidates(self) -> list[int]:
        return [k for k, c in enumerate(self.candidates) if c]

    def joint_configuration(self, choice: Sequence[Candidate | None], which: str = "grasp") -> np.ndarray:
        """Full configuration with each active arm at its ``which`` ('grasp' or 'pregrasp') configuration."""
        q = np.array(self.workcell.q_home, float, copy=True)
        for c in choice:
            if c is not None:
                q[self.workcell.arm(c.arm).q_slice] = c.q_grasp if which == "grasp" else c.q_pregrasp
        return q

    def feasible(self, choice: Sequence[Candidate | None]) -> bool:
        """The paper's kinematic feasibility: distinct objects, grasps ``min_separation`` apart, and the
        grasp and pre-grasp configurations of all active arms collision-free together (cached)."""
        act = [c for c in choice if c is not None]
        if len(act) <= 1:
            return True  # each candidate is collision-free alone with the others at home
        key = tuple(sorted((c.arm, id(c)) for c in act))
        if key in self._feasible:
            return self._feasible[key]
        ok = len({c.object_key for c in act}) == len(act) and len({c.arm for c in act}) == len(act)
        if ok:
            sep = self.config.min_separation
            ok = all(float(np.linalg.norm(a.grasp.position - b.grasp.position)) >= sep for a, b in itertools.combinations(act, 2))
        if ok:
            ok = all(self._pair_feasible(a, b) for a, b in itertools.combinations(act, 2))
        self._feasible[key] = ok
        return ok

    def _pair_feasible(self, a: Candidate, b: Candidate) -> bool:
        """Two arms at their grasp (and pre-grasp) configurations, the others at home, collision-free.

        Every collision pair involves at most two arms, and each candidate was checked alone against the
        environment and itself, so a joint action is feasible exactly when all its pairs are (cached)."""
        key = (id(a), id(b)) if a.arm < b.arm else (id(b), id(a))
        ok = self._pairs.get(key)
        if ok is None:
            self.feasibility_checks += 1
            ok = True
            # the arm-arm checker (with its margin) covers every pair the two arms add to their single checks
            chk = self.checker if self.arm_checker is None else self.arm_checker
            for which in ("grasp", "pregrasp"):
                ok = ok and chk.is_valid(self.joint_configuration((a, b), which))
            self._pairs[key] = ok
        return ok

    def action(self, choice: Sequence[Candidate | None]) -> JointAction:
        """The :class:`JointAction` of a choice (one candidate or None per arm, in any order)."""
        grasps: list[Grasp | None] = [None] * self.n_arms
        for c in choice:
            if c is not None:
                grasps[c.arm] = c.grasp
        return JointAction(tuple(grasps))

    def candidate_of(self, arm: int, grasp: Grasp) -> Candidate | None:
        """The candidate of ``arm`` for ``grasp`` (identity first, then equal pose), None if not reachable."""
        for c in self.candidates[arm]:
            if c.grasp is grasp:
                return c
        for c in self.candidates[arm]:
            if np.allclose(c.grasp.position, grasp.position) and abs(c.grasp.yaw - grasp.yaw) < 1e-9:
                return c
        return None

    def choice_of(self, action: JointAction) -> list[Candidate]:
        """The candidates of a joint action's active arms (raises if one is not in the space)."""
        out = []
        for k in action.active_arms:
            c = self.candidate_of(k, action.grasps[k])
            if c is None:
                raise InvalidInputError(f"grasp of arm {k} in {action} is not a reachable candidate of this round")
            out.append(c)
        return out

    def describe(self) -> dict:
        return {"candidates": list(self.sizes), "rejected": self.rejected, "build_ms": round(self.build_ms, 3),
                "ik_ms": round(self.ik_ms, 3), "feasibility_checks": self.feasibility_checks}


def _shoulder(workcell: Workcell, arm: int) -> np.ndarray:
    cache = workcell.__dict__.setdefault("_task_shoulders", {})
    if arm not in cache:
        T = workcell.arm(arm).T_world_base
        cache[arm] = np.asarray(T.translation) + np.asarray(T.rotation)[:, 2] * PANDA_SHOULDER_HEIGHT
    return cache[arm]


def _home_tcp(workcell: Workcell, arm: int) -> np.ndarray:
    cache = workcell.__dict__.setdefault("_task_home_tcp", {})
    if arm not in cache:
        cache[arm] = np.asarray(workcell.tcp_pose(workcell.q_home, arm).rotation)
    return cache[arm]


def reach(
    workcell: Workcell,
    checker: CollisionChecker,
    arm: int,
    grasp: Grasp,
    config: ActionSpaceConfig = ActionSpaceConfig(),
    cache: ReachabilityCache | None = None,
) -> Reach:
    """Reachability test of ``grasp`` for ``arm``: pre-grasp and grasp IK, each collision-free alone, with
    the fingers open as the pick round opens them (:func:`grasp_opening`; they are left at the hand's
    largest opening afterwards, the conservative state joint feasibility is checked in).

    The pre-grasp pose stands ``gripper.pregrasp_offset`` [m] back along the approach axis. The yaw branch
    whose TCP x axis is closer to the home TCP's is solved first. Failure reasons: ``reach`` (beyond the
    arm's reach, no IK run), ``ik_pregrasp``, ``ik_grasp``, ``collision_pregrasp``, ``collision_grasp``.
    """
    key = None
    if cache is not None:
        key = cache.key(arm, grasp)
        hit = cache.get(key)
        if hit is not None:
            return hit
    t0 = time.perf_counter()
    out = _reach(workcell, checker, arm, grasp, config, cache)
    if cache is not None:
        cache.ik_ms += (time.perf_counter() - t0) * 1e3
        cache.put(key, out)
    return out


def _reach(workcell, checker, arm, grasp, config, cache) -> Reach:
    off = workcell.spec.gripper.pregrasp_offset
    T_pre = grasp.T_world_tcp(off)
    sh = _shoulder(workcell, arm)
    if max(np.linalg.norm(T_pre[:3, 3] - sh), np.linalg.norm(grasp.position - sh)) > config.reach:
        return Reach(False, reason="reach")
    seed_bytes = repr((arm, np.round(grasp.position, 6).tolist(), round(float(grasp.yaw), 6))).encode()
    rng = np.random.default_rng(zlib.crc32(seed_bytes))
    R_home = _home_tcp(workcell, arm)
    T_alt = flip_yaw(T_pre)
    branches = [T_pre, T_alt] if float(T_pre[:3, 0] @ R_home[:, 0]) >= float(T_alt[:3, 0] @ R_home[:, 0]) else [T_alt, T_pre]
    home = workcell.arm(arm).home
    r_pre = None
    flipped = False
    for T in branches:
        seed = cache.nearest_seed(arm, T) if cache is not None else None
        r = solve_ik(workcell, arm, T, home if seed is None else seed, config.ik, rng)
        if r.success:
            r_pre, flipped = r, (T is T_alt)
            if cache is not None:
                cache.seeds.setdefault(arm, []).append((T, np.array(r.q)))
            break
    if r_pre is None:
        return Reach(False, reason="ik_pregrasp")
    T_g = grasp.T_world_tcp(0.0)
    if flipped:
        T_g = flip_yaw(T_g)
    r_g = solve_ik(workcell, arm, T_g, r_pre.q, config.ik, rng)
    if not r_g.success:
        return Reach(False, reason="ik_grasp")
    workcell.set_gripper(arm, grasp_opening(workcell, grasp))
    try:
        if not checker.is_valid(workcell.compose(r_pre.q, [arm])):
            return Reach(False, reason="collision_pregrasp")
        if not checker.is_valid(workcell.compose(r_g.q, [arm])):
            return Reach(False, reason="collision_grasp")
    finally:
        workcell.set_gripper(arm, workcell.spec.gripper.max_opening)
    q_pre, q_g = np.array(r_pre.q), np.array(r_g.q)
    q_pre.setflags(write=False)
    q_g.setflags(write=False)
    return Reach(True, q_pre, q_g)
