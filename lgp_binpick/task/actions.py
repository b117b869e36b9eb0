"""The reachability-filtered action space of one grasp round: the paper's n_1 x ... x n_N set.

Every proposed grasp is checked for every arm by IK first (pre-grasp and grasp configuration, each
collision-free with the other arms at home). The grasps that pass for arm ``k`` are its *candidates*
(``n_k`` of them); a joint action picks one candidate or nothing per arm. Joint feasibility (the paper's
kinematic-feasibility cost ``phi(a)``) asks in addition that the grasp configurations of all active arms be
collision-free *together* (and the pre-grasp configurations too), that no two arms take the same object,
and that their grasps stand at least ``min_separation`` [m] apart. With ``check_segments`` (the default) it
also asks that the lift configurations (``gripper.lift_height`` [m] above the grasp, along its ``lift_direction``) be
collision-free together, and the straight joint-space segments the arms move along together, pre-grasp ->
grasp (descend) and grasp -> lift (lift): the motion planner moves all active arms on one straight joint
segment with one time scaling, so arm ``a`` at path parameter ``s`` meets arm ``b`` at the same ``s``, and
since every collision pair involves at most two arms, checking every pair of arms (and every arm alone with
the others at home) decides the whole joint segment.

IK is where the task level spends its time (the paper's four-arm task planning took 547 ms), so:

* grasps are thinned to a few per object before IK (:func:`select_grasps`);
* a cheap reach test (TCP target farther than the Panda's reach from the shoulder) rejects without IK;
* the yaw branch nearest the arm's home orientation is solved first, the half-turn twin only if it fails;
* results are cached per (arm, grasp pose) in a :class:`ReachabilityCache` that lives for an episode, so an
  object that did not move between rounds costs nothing the next time. The IK restarts of a key are seeded
  from the key itself, so a cache hit returns exactly what a recomputation would.
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import logging
import math
import time
import zlib
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from lgp_binpick.collision import CollisionChecker, SubsetChecker
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.kinematics import IKConfig, flip_yaw, solve_ik
from lgp_binpick.skeleton import lift_displacement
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


def _lift_key(grasp: Grasp) -> tuple | None:
    """The part of the episode caches' keys that tells a grasp's lift (its ``lift_direction``, None: straight up):
    a lift configuration and the lift segment's verdicts hold for one direction."""
    d = grasp.lift_direction
    return None if d is None else tuple(np.round(np.asarray(d) / 1e-4).astype(int).tolist())


def grasp_opening(workcell: Workcell, grasp: Grasp) -> float:
    """Finger opening [m] of the hand coming down to ``grasp``: its own ``opening`` where it has one, else its
    width plus :data:`GRASP_OPEN_MARGIN`; at most the hand's largest opening."""
    o = float(grasp.width) + GRASP_OPEN_MARGIN if grasp.opening is None else float(grasp.opening)
    return min(workcell.spec.gripper.max_opening, o)


@contextlib.contextmanager
def fingers_open_for(workcell: Workcell, arm: int, grasp: Grasp):
    """Within the block, ``arm``'s fingers are open as the pick round opens them for ``grasp``
    (:func:`grasp_opening`); afterwards at the hand's largest opening, the conservative state joint
    feasibility is checked in."""
    workcell.set_gripper(arm, grasp_opening(workcell, grasp))
    try:
        yield
    finally:
        workcell.set_gripper(arm, workcell.spec.gripper.max_opening)


def _local_corners(geometry) -> np.ndarray:
    """The 8 corners (8, 3) [m] of a Coal geometry's bounding box in its own frame (a box's own corners)."""
    geometry.computeLocalAABB()
    lo, hi = np.asarray(geometry.aabb_local.min_, float), np.asarray(geometry.aabb_local.max_, float)
    return np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]] for i, j, k in itertools.product((0, 1), repeat=3)])


@dataclass(frozen=True)
class _FingerSweep:
    """What the closing sweep of one arm's fingers is tested against (see :func:`fingers_close_free`).

    Attributes:
        fingers: the arm's finger geometry ids (F,), in the order of ``Workcell._finger_geoms``.
        corners: each finger geometry's bounding-box corners in its own frame (F, 8, 3) [m].
        pair_finger, pair_cell: per active pair of ``checker`` between a finger and a cell geometry (P,),
            the finger's index into ``fingers`` and the cell geometry's id.
        margin: each pair's security margin (P,) [m].
        cell_lo, cell_hi: each pair's cell geometry's world bounding box, grown by the margin (P, 3) [m]
            (the cell's geometries do not move).
    """

    fingers: np.ndarray
    corners: np.ndarray
    pair_finger: np.ndarray
    pair_cell: np.ndarray
    margin: np.ndarray
    cell_lo: np.ndarray
    cell_hi: np.ndarray


def _finger_sweep(checker: CollisionChecker, arm: int) -> _FingerSweep:
    """The active collision pairs of ``checker`` between ``arm``'s finger geometries and the cell's own
    geometries (those of no arm: table, bin walls, trays, free obstacles), with their margins; cached on
    ``checker``."""
    cache = checker.__dict__.setdefault("_task_finger_sweeps", {})
    if arm not in cache:
        w = checker.workcell
        gos = w.geom_model.geometryObjects
        fingers = [gid for gid, _, _ in w._finger_geoms[arm]]
        index = {gid: i for i, gid in enumerate(fingers)}
        pf, pc, pm = [], [], []
        for k, cp in enumerate(w.geom_model.collisionPairs):
            if not checker.geom_data.activeCollisionPairs[k]:
                continue
            for f, e in ((cp.first, cp.second), (cp.second, cp.first)):
                if f in index and w.geometry_arm(e) is None:
                    if gos[e].parentJoint != 0:
                        raise InvalidInputError(f"cell geometry {gos[e].name} moves with joint {gos[e].parentJoint}; "
                                                "the closing sweep expects the cell's geometries fixed in the world")
                    pf.append(index[f])
                    pc.append(e)
                    pm.append(float(checker.geom_data.collisionRequests[k].security_margin))
        lo, hi = np.zeros((len(pc), 3)), np.zeros((len(pc), 3))
        for i, (e, m) in enumerate(zip(pc, pm, strict=True)):
            M = gos[e].placement
            c = _local_corners(gos[e].geometry) @ np.asarray(M.rotation).T + np.asarray(M.translation)
            lo[i], hi[i] = c.min(0) - m, c.max(0) + m
        cache[arm] = _FingerSweep(np.array(fingers, int),
                                  np.array([_local_corners(gos[g].geometry) for g in fingers]).reshape(len(fingers), 8, 3),
                                  np.array(pf, int), np.array(pc, int), np.array(pm), lo, hi)
    return cache[arm]


def fingers_close_free(workcell: Workcell, checker: CollisionChecker, arm: int, q_grasp, grasp: Grasp,
                       step: float = 0.005) -> bool:
    """Whether ``arm``'s fingers close at ``q_grasp`` (7,) from the pick round's opening
    (:func:`grasp_opening`) all the way to closed without meeting the cell (table, bin walls, trays, free
    obstacles): each finger geometry, slid along the hand's closing axis every ``step`` [m] of opening, is
    tested in Coal against each cell geometry it has an active pair with in ``checker`` (with that pair's
    security margin), where the bounding box of the finger's sweep meets that geometry's. The other arms
    are not in the sweep (the reachability test checks them at the opening; a finger moves 4 cm at most).

    The sweep goes to closed, not to the grasp's width: the simulated (and the real) hand closes until its
    pads squeeze something, and the object is where the depth image saw it only to a few millimetres. A
    wall standing *between* the pads at the grasp's width touches neither pad there, and a sweep that stops
    at that width passes it; the fingers then close on the wall. So the whole closing volume between the
    pads must hold no part of the cell (objects are not in it). ``panda_dual`` ``centred`` bin 3, round 2:
    a knife's tip against the bin's +y wall, the grasp's centre 5 mm inside the 1 cm wall, its width
    19.3 mm; the pads at that width stand either side of the wall, the sweep meets it below 15 mm, and
    MuJoCo saw both fingers on the wall, 6.7 mm deep. Each finger moves ``step / 2`` per step, which must
    stay below the thinnest wall plus the finger's own thickness (5 mm steps against the bins' 1 cm walls).
    """
    import coal
    import pinocchio as pin

    sw = _finger_sweep(checker, arm)
    if not len(sw.pair_cell):
        return True
    hi = grasp_opening(workcell, grasp)
    model, gos = workcell.model, workcell.geom_model.geometryObjects
    data = checker.__dict__.get("_task_sweep_data")  # its own: the workcell's data is left as it is
    if data is None:
        data = checker.__dict__["_task_sweep_data"] = model.createData()
    pin.forwardKinematics(model, data, workcell.compose(q_grasp, [arm]))
    y = workcell._hand_y_in_joint(workcell.arm(arm))
    Rs, ts, slides = [], [], []
    signs = [sign for _, _, sign in workcell._finger_geoms[arm]]
    for (gid, M_joint), sign in zip(workcell.finger_placements(arm, hi), signs, strict=True):  # sw.fingers' order
        oMi = data.oMi[gos[gid].parentJoint]
        M = oMi * M_joint  # the finger's placement at opening ``hi``, in the world
        Rs.append(np.asarray(M.rotation))
        ts.append(np.asarray(M.translation))
        slides.append(-0.5 * sign * (np.asarray(oMi.rotation) @ y))  # per metre of closing
    R, t, slide = np.array(Rs), np.array(ts), np.array(slides)
    c = np.einsum("fij,fkj->fki", R, sw.corners) + t[:, None, :]  # (F, 8, 3) at the opening
    lo = np.minimum(c.min(1), (c + hi * slide[:, None, :]).min(1))
    up = np.maximum(c.max(1), (c + hi * slide[:, None, :]).max(1))
    near = np.all((lo[sw.pair_finger] <= sw.cell_hi) & (sw.cell_lo <= up[sw.pair_finger]), axis=1)
    if not near.any():
        return True
    ws = np.linspace(hi, 0.0, max(1, int(math.ceil(hi / step))) + 1)
    for i in np.flatnonzero(near):
        fi, e = int(sw.pair_finger[i]), int(sw.pair_cell[i])
        req = coal.CollisionRequest()
        req.security_margin = float(sw.margin[i])
        tf_e = coal.Transform3s(gos[e].placement.rotation, gos[e].placement.translation)
        geom_f = gos[int(sw.fingers[fi])].geometry
        for w in ws:
            res = coal.CollisionResult()
            if coal.collide(geom_f, coal.Transform3s(R[fi], t[fi] + (hi - w) * slide[fi]), gos[e].geometry, tf_e, req, res):
                return False
    return True


@dataclass(frozen=True)
class ActionSpaceConfig:
    """Settings of the reachability filter and of joint feasibility.

    Attributes:
        grasps_per_object: at most this many grasps per object go to IK [-] (best quality first, spread out).
        grasp_spacing: smallest distance between two kept grasps of one object [m].
        min_separation: smallest distance between the grasps of two arms in one joint action [m].
        ik: IK settings of the reachability test (few restarts: failing fast matters more than rescuing;
            an attempt that stalls is given up after 12 iterations, :attr:`IKConfig.stall_after`).
        reach: TCP targets farther than this from an arm's shoulder are rejected without IK [m].
        cache_resolution: grasp poses closer than this share a cache entry [m] (and [rad] for the yaw / 10).
        check_segments: joint feasibility also checks the lift configurations and the descend and lift
            segments of every pair of arms (see the module docstring).
        segment_resolution: largest joint step between checked states of those segments [rad] (the linear
            planner's; the planner re-checks the whole joint segment).
        configuration_variants: extra IK solutions per candidate (the other yaw branch, other redundancy
            branches from seeded random starts), each a candidate of its own [-], computed only when a policy
            finds no joint action of all arms (:meth:`ActionSpace.expand_variants`); 0: one per grasp. More
            arms over one bin need them: their links, more often than their hands, are what collide.
        lift_ik: IK settings of the lift and drop configurations (stalled attempts given up as in ``ik``).
        stagger: a joint action whose arms cannot descend, grasp and lift together may still be feasible
            with the arms in two waves: the second wave starts its approach ``stagger_steps`` phases after
            the first (:meth:`ActionSpace.schedule`). Off by default; policies try simultaneous actions first.
        stagger_steps: delay of the second wave [phases]; 5: the second wave approaches while the first
            opens its grippers over the drop zones, and descends while the first returns home (4: approaches
            while the first transfers, which mostly has to be sampled for all arms at once).
        check_closing: the reachability test also checks the grasp configuration with the fingers closing
            from the round's opening to closed, every ``closing_step`` [m] (:func:`fingers_close_free`,
            reason ``collision_closing``): no part of the cell may stand between the pads. Without it, a
            finger that comes down open on the far side of a bin wall thinner than its gap to the object
            passes (the bin's walls are 1 cm thick, the fingers open 3 cm wider than the grasp) and closes
            onto the wall. On by default since the sweep goes to closed: the fingers' contacts with a bin
            wall while they close (``panda_dual`` ``centred`` bins 0-5, both planners) were all such grasps
            (docs/loop.md, "Fingers closing on a wall or on two objects").
        closing_step: largest opening step between checked finger states when closing [m].
    """

    grasps_per_object: int = 3
    grasp_spacing: float = 0.025
    min_separation: float = 0.08
    ik: IKConfig = IKConfig(position_tol=1e-4, rotation_tol=1e-3, max_iterations=40, restarts=0, stall_after=12)
    reach: float = PANDA_REACH
    cache_resolution: float = 5e-4
    check_segments: bool = True
    segment_resolution: float = 0.05
    configuration_variants: int = 0
    lift_ik: IKConfig = IKConfig(position_tol=1e-4, rotation_tol=1e-3, max_iterations=60, restarts=2, stall_after=12)
    stagger: bool = False
    stagger_steps: int = 5
    check_closing: bool = True
    closing_step: float = 0.005

    def __post_init__(self):
        if self.grasps_per_object < 1 or self.grasp_spacing < 0 or self.min_separation < 0 or self.reach <= 0:
            raise InvalidInputError(f"invalid action space config {self}")
        if self.segment_resolution <= 0 or self.configuration_variants < 0 or self.stagger_steps < 1:
            raise InvalidInputError(f"invalid action space config {self}: segment_resolution must be > 0 [rad] and "
                                    f"configuration_variants >= 0, stagger_steps >= 1")
        if not self.closing_step > 0:
            raise InvalidInputError(f"invalid action space config: closing_step must be > 0 [m], got {self.closing_step}")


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
        #: lift configurations per (arm, q_grasp bytes) (None: IK failed), see :meth:`ActionSpace.lift_configuration`
        self.lifts: dict[tuple, np.ndarray | None] = {}
        #: configuration variants per reach key, see :func:`configuration_variants`
        self.variants: dict[tuple, list[tuple[bool, np.ndarray, np.ndarray]]] = {}
        #: joint-feasibility verdicts of single arms and of pairs of arms, by their configurations: objects
        #: that did not move between rounds keep their candidates' configurations, so these are reused
        self.verdicts: dict[tuple, tuple[bool, str]] = {}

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


def select_grasps(grasps: Sequence[Grasp], per_object: int = 3, spacing: float = 0.025, cluster_radius: float = 0.04,
                  object_of: Callable[[Grasp], int | None] | None = None, merge_radius: float = 0.12
                  ) -> list[tuple[Grasp, int]]:
    """Thin grasps to at most ``per_object`` per object, best quality first, ``spacing`` [m] apart.

    Grasps without an ``object_id`` (detections) are clustered greedily: a grasp within ``cluster_radius``
    [m] of a cluster's best grasp joins it. ``object_of`` (optional) tells which object a detection is on
    where it can (e.g. its segment of the depth image): clusters whose kept grasps share an answer and
    whose best grasps lie within ``merge_radius`` [m] (in the table plane) are then one object, so two
    detections on the two ends of one long object count as one (the thinning stays per cluster). The
    radius keeps touching objects that one segment joins apart where their grasps are far: on the
    detections of four-arm bins 0-79 (the simulator's truth) 12 cm merges 3 of 969 two-object pairs
    instead of 13 without it, and keys as many same-object pairs as one (128 of 154). Returns ``(grasp,
    object_key)`` pairs; the order is deterministic (quality descending, then input order).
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
    if object_of is None:
        return out
    # clusters on one object_of answer, their best grasps within merge_radius, are one object: each group
    # takes its smallest key
    centre = {k: c for c, k in centres}
    parent: dict[int, int] = {}

    def root(k: int) -> int:
        while parent.get(k, k) != k:
            k = parent[k]
        return k

    on: dict[int, list[int]] = {}
    for g, key in out:
        seen = object_of(g) if g.object_id is None else None  # (a grasp with an object_id keeps its key)
        if seen is None:
            continue
        keys = on.setdefault(int(seen), [])
        if key in keys:
            continue
        for other in keys:
            a, b = root(key), root(other)
            if a != b and float(np.linalg.norm(centre[key][:2] - centre[other][:2])) <= merge_radius:
                parent[max(a, b)] = min(a, b)
        keys.append(key)
    return [(g, root(key)) for g, key in out]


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
        self._singles: dict[int, bool] = {}
        self._lifts: dict[int, np.ndarray | None] = {}
        self._drops: dict[int, np.ndarray | None] = {}
        self._schedules: dict[tuple, tuple[int, ...] | None] = {}
        self._staggered_pairs: dict[tuple, bool] = {}
        #: whether :meth:`feasible` accepts staggered joint actions now (policies switch it on when no
        #: simultaneous joint action is found, if ``config.stagger``)
        self.stagger_enabled = False
        self.feasibility_checks = 0
        #: time spent adding configuration variants [ms] (part of the policy's time)
        self.variants_ms = 0.0
        #: why pairs were rejected: ``configuration`` (grasp / pre-grasp), ``single_segments`` (one arm's own
        #: lift or segments), ``lift_configuration``, ``descend``, ``lift`` (the segments), ``staggered``,
        #: counted per checked pair [-]
        self.pair_rejections: dict[str, int] = {}
        #: optional second checker for joint feasibility (e.g. arm-arm pairs with a safety margin)
        self.arm_checker: CollisionChecker | None = None
        #: the episode's reachability cache (lift configurations are kept there too), if any
        self.cache: ReachabilityCache | None = None
        #: optional test whether two grasps' objects touch (one lies on or against the other); a staggered
        #: schedule keeps such grasps in one wave, since the first wave's pick moves what touches its object
        #: and the second wave's grasp, planned from the same observation, would miss
        self.touching: Callable[[Grasp, Grasp], bool] | None = None
        #: optional test whether two grasps may lie on one object although their object keys differ (e.g.
        #: no floor seen between them); two arms are never given such grasps together
        self.one_object: Callable[[Grasp, Grasp], bool] | None = None
        #: optional test whether the objects two grasps would carry lie apart where they are grasped (their
        #: bounds, e.g. ``TogetherConfig.carried_bounds``); two arms are never given grasps whose objects do not:
        #: carried together, nothing would keep them apart (such objects go in different rounds)
        self.carried_apart: Callable[[Grasp, Grasp], bool] | None = None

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
        object_of: Callable[[Grasp], int | None] | None = None,
    ) -> ActionSpace:
        """IK-filter ``grasps`` for every arm (or only ``arms``) and return the action space.

        ``arm_checker``: a second checker that joint actions must also pass (e.g. one that tests only the
        pairs between different arms, with a safety margin). ``object_of``: which object a detection is
        on, where it can be told (:func:`select_grasps`)."""
        t0 = time.perf_counter()
        cache = ReachabilityCache(config.cache_resolution) if cache is None else cache
        ik_before = cache.ik_ms
        arm_list = list(range(workcell.n_arms)) if arms is None else [int(a) for a in arms]
        workcell.open_grippers()
        per_arm: list[list[Candidate]] = [[] for _ in range(workcell.n_arms)]
        rejected: list[dict[str, int]] = [{} for _ in range(workcell.n_arms)]
        for g, key in select_grasps(grasps, config.grasps_per_object, config.grasp_spacing, object_of=object_of):
            for k in arm_list:
                r = reach(workcell, checker, k, g, config, cache)
                if r.success:
                    per_arm[k].append(Candidate(k, g, r.q_pregrasp, r.q_grasp, key))
                else:
                    rejected[k][r.reason] = rejected[k].get(r.reason, 0) + 1
        space = cls(workcell, checker, per_arm, config)
        space.arm_checker = arm_checker
        space.cache = cache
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

    def expand_variants(self) -> bool:
        """Add ``config.configuration_variants`` other IK solutions of every candidate (once per space;
        :func:`configuration_variants`), after the existing candidates of each arm. Returns whether any was
        added. Policies call it when no joint action of all arms is feasible."""
        if self.config.configuration_variants <= 0 or getattr(self, "_expanded", False):
            return False
        self._expanded = True
        t0 = time.perf_counter()
        added = 0
        out = []
        for cands in self.candidates:
            extra = [v for c in cands for v in configuration_variants(self.workcell, self.checker, c, self.config, self.cache)]
            added += len(extra)
            out.append(tuple(cands) + tuple(extra))
        self.candidates = tuple(out)
        dt = (time.perf_counter() - t0) * 1e3
        self.variants_ms = dt
        self.ik_ms += dt
        log.debug("configuration variants: %d added in %.1f ms", added, dt)
        return added > 0

    def joint_configuration(self, choice: Sequence[Candidate | None], which: str = "grasp",
                            q_rest: np.ndarray | None = None) -> np.ndarray:
        """Full configuration (nq,) [rad] with each active arm at its ``which`` ('grasp' or 'pregrasp')
        configuration and the others at ``q_rest`` (nq,) [rad] (None: home). At the grasps it is the round's
        grasp state, where the objects lie as they lay: the reference the motion planners judge the carried
        capsules' pairs against (:func:`~lgp_binpick.motion.checkers.set_carried_reference`)."""
        q = np.array(self.workcell.q_home if q_rest is None else q_rest, float, copy=True)
        for c in choice:
            if c is not None:
                q[self.workcell.arm(c.arm).q_slice] = c.q_grasp if which == "grasp" else c.q_pregrasp
        return q

    def feasible(self, choice: Sequence[Candidate | None]) -> bool:
        """The paper's kinematic feasibility: distinct objects, grasps ``min_separation`` apart, and the
        grasp and pre-grasp configurations of all active arms collision-free together; with
        ``config.check_segments`` also the lift configurations and the descend and lift segments (cached).
        With ``config.stagger`` and :attr:`stagger_enabled`, a joint action is also feasible if it has a
        staggered schedule (:meth:`schedule`).

        A single candidate is feasible by construction (its grasp and pre-grasp were checked alone); its
        segments are left to the motion planner."""
        act = [c for c in choice if c is not None]
        if len(act) <= 1:
            return True  # each candidate is collision-free alone with the others at home
        if self.stagger_enabled and self.config.stagger:
            return self.schedule(act) is not None
        return self._simultaneous(act)

    def _simultaneous(self, act: Sequence[Candidate]) -> bool:
        key = tuple(sorted((c.arm, id(c)) for c in act))
        if key in self._feasible:
            return self._feasible[key]
        ok = self._distinct_and_apart(act)
        if ok:  # each pair checks its two arms alone first (their segments), see _pair_feasible
            ok = all(self._pair_feasible(a, b) for a, b in itertools.combinations(act, 2))
        self._feasible[key] = ok
        return ok

    @staticmethod
    def _distinct(act: Sequence[Candidate]) -> bool:
        """Distinct arms on distinct objects."""
        return len({c.object_key for c in act}) == len(act) and len({c.arm for c in act}) == len(act)

    def _distinct_and_apart(self, act: Sequence[Candidate]) -> bool:
        """Distinct arms on distinct objects (and, with :attr:`one_object`, not maybe on one), their grasps
        ``min_separation`` apart (and, with :attr:`carried_apart`, their objects apart)."""
        if not self._distinct(act):
            return False
        sep = self.config.min_separation
        pairs = list(itertools.combinations(act, 2))
        if not all(float(np.linalg.norm(a.grasp.position - b.grasp.position)) >= sep for a, b in pairs):
            return False
        if self.one_object is not None and any(self.one_object(a.grasp, b.grasp) for a, b in pairs):
            return False
        return self.carried_apart is None or all(self.carried_apart(a.grasp, b.grasp) for a, b in pairs)

    def _pair_feasible(self, a: Candidate, b: Candidate) -> bool:
        """Two arms at their grasp (and pre-grasp) configurations, the others at home, collision-free; with
        ``check_segments`` also at their lift configurations and along the descend and lift segments.

        Every collision pair involves at most two arms, and each candidate was checked alone against the
        environment and itself, so a joint action is feasible exactly when all its pairs are (cached)."""
        key = (id(a), id(b)) if a.arm < b.arm else (id(b), id(a))
        ok = self._pairs.get(key)
        lo, hi = (a, b) if a.arm < b.arm else (b, a)
        store = self.cache.verdicts if self.cache is not None else {}
        ekey = ("pair", self.config.check_segments, lo.arm, hi.arm,
                *(np.asarray(q).tobytes() for q in (lo.q_pregrasp, lo.q_grasp, hi.q_pregrasp, hi.q_grasp)),
                round(grasp_opening(self.workcell, lo.grasp), 5), round(grasp_opening(self.workcell, hi.grasp), 5),
                _lift_key(lo.grasp), _lift_key(hi.grasp))
        if ok is None and ekey in store:
            ok = store[ekey][0]
            self._pairs[key] = ok
        if ok is None:
            self.feasibility_checks += 1
            ok = True
            # the arm-arm checker (with its margin) covers every pair the two arms add to their single checks
            chk = self.checker if self.arm_checker is None else self.arm_checker
            for which in ("grasp", "pregrasp"):
                ok = ok and chk.is_valid(self.joint_configuration((a, b), which))
            reason = "configuration"
            if ok and self.config.check_segments:
                # cheapest first: the configurations together, then each arm's own segments, then the pair's
                ok, reason = self._single_segments_feasible(a) and self._single_segments_feasible(b), "single_segments"
                if ok:
                    ok, reason = self._pair_segments_feasible(a, b)
            if not ok:
                self.pair_rejections[reason] = self.pair_rejections.get(reason, 0) + 1
            self._pairs[key] = ok
            store[ekey] = (ok, reason)
        return ok

    # ------------------------------------------------------------------------------- lift and segments
    def lift_configuration(self, c: Candidate) -> np.ndarray | None:
        """Arm configuration (7,) [rad] with the TCP at the grasp configuration's TCP plus the lift's
        displacement (:func:`~lgp_binpick.skeleton.lift_displacement`: ``gripper.lift_height`` [m] up, along
        the grasp's ``lift_direction``, straight up where it has none), same orientation, by IK from
        ``q_grasp``; None if IK fails.

        Deterministic per candidate (the IK restarts are seeded from ``q_grasp``) and cached for the episode,
        so the task level and the motion planner use the same lift."""
        out = self._lifts.get(id(c), False)
        if out is not False:
            return out
        key = (c.arm, np.asarray(c.q_grasp, float).tobytes(), _lift_key(c.grasp))

        def solve():
            w = self.workcell
            T = np.array(w.tcp_pose(w.compose(c.q_grasp, [c.arm]), c.arm).homogeneous)
            T[:3, 3] += lift_displacement(w.spec, c.grasp)
            rng = np.random.default_rng(zlib.crc32(key[1]) + c.arm)  # the same restarts whatever the direction
            return solve_ik(w, c.arm, T, np.asarray(c.q_grasp, float), self.config.lift_ik, rng)

        out = self._lifts[id(c)] = self._episode_ik(key, solve)
        return out

    def _episode_ik(self, key: tuple, solve) -> np.ndarray | None:
        """The read-only configuration of ``solve()``'s IK result (None if it failed), kept for the episode
        under ``key`` in the cache's lifts (solved once per key)."""
        store = self.cache.lifts if self.cache is not None else {}
        if key not in store:
            r = solve()
            out = None
            if r.success:
                out = np.array(r.q)
                out.setflags(write=False)
            store[key] = out
        return store[key]

    def _single_segments_feasible(self, c: Candidate) -> bool:
        """One arm's lift configuration exists and is collision-free, and its descend and lift segments
        are, with the other arms at home and the arm's fingers at :func:`grasp_opening` (cached per candidate;
        pairs of arms are checked with the fingers at the hand's largest opening, the conservative state)."""
        ok = self._singles.get(id(c))
        store = self.cache.verdicts if self.cache is not None else {}
        ekey = ("single", c.arm, np.asarray(c.q_pregrasp).tobytes(), np.asarray(c.q_grasp).tobytes(),
                round(grasp_opening(self.workcell, c.grasp), 5), _lift_key(c.grasp))
        if ok is None and ekey in store:
            ok = store[ekey][0]
            self._singles[id(c)] = ok
        if ok is None:
            q_lift = self.lift_configuration(c)
            ok = q_lift is not None
            if ok:
                w, res = self.workcell, self.config.segment_resolution
                pre, g, li = (w.compose(q, [c.arm]) for q in (c.q_pregrasp, c.q_grasp, q_lift))
                # the fingers open as the round opens them, as in the reachability test
                with fingers_open_for(w, c.arm, c.grasp):
                    ok = (self.checker.is_valid(li) and self.checker.motion_valid(pre, g, res, check_ends=False)
                          and self.checker.motion_valid(g, li, res, check_ends=False))
            self._singles[id(c)] = ok
            store[ekey] = (ok, "")
        return ok

    def _pair_segments_feasible(self, a: Candidate, b: Candidate) -> tuple[bool, str]:
        """The pairs between arms ``a.arm`` and ``b.arm`` only, at the lift configurations and along the
        descend and lift segments (``segment_resolution``); returns (verdict, failed part)."""
        la, lb = self.lift_configuration(a), self.lift_configuration(b)
        if la is None or lb is None:
            return False, "lift_configuration"
        chk = pair_checker(self.checker if self.arm_checker is None else self.arm_checker, a.arm, b.arm)
        w, res = self.workcell, self.config.segment_resolution
        arms = [a.arm, b.arm]
        pre = w.compose(np.concatenate([a.q_pregrasp, b.q_pregrasp]), arms)
        g = w.compose(np.concatenate([a.q_grasp, b.q_grasp]), arms)
        li = w.compose(np.concatenate([la, lb]), arms)
        if not chk.is_valid(li):
            return False, "lift_configuration"
        if not chk.motion_valid(pre, g, res, check_ends=False):
            return False, "descend"
        if not chk.motion_valid(g, li, res, check_ends=False):
            return False, "lift"
        return True, ""

    # ------------------------------------------------------------------------------ staggered timing
    #: phases of one arm's pick, as moves between its states (see :meth:`arm_states`)
    PHASES = ("approach", "descend", "grasp", "lift", "transfer", "place", "retreat")
    #: the moves that must be straight joint segments (the hand moves along its approach axis, or holds)
    FIXED = ("descend", "grasp", "lift")

    def drop_configuration(self, c: Candidate) -> np.ndarray | None:
        """Arm configuration (7,) [rad] above the arm's drop zone centre at ``gripper.transfer_height`` [m]
        (or the lift height, if higher) with the lift's TCP orientation (no wrist turn while carrying), by IK
        from the lift configuration; if that fails, the TCP orientation of home, from home. None if neither
        IK succeeds. Cached for the episode."""
        out = self._drops.get(id(c), False)
        if out is not False:
            return out
        q_lift = self.lift_configuration(c)

        def solve():
            w = self.workcell
            g = w.spec.gripper
            dz = w.spec.arms[c.arm].drop_zone
            T = np.array(w.tcp_pose(w.compose(q_lift, [c.arm]), c.arm).homogeneous)
            T[:3, 3] = (dz.center[0], dz.center[1], max(w.spec.table_top + g.transfer_height, T[2, 3]))
            r = solve_ik(w, c.arm, T, q_lift, self.config.lift_ik, np.random.default_rng(c.arm))
            if not r.success:
                T = np.array(w.tcp_pose(w.q_home, c.arm).homogeneous)
                T[:3, 3] = (dz.center[0], dz.center[1], w.spec.table_top + g.transfer_height)
                r = solve_ik(w, c.arm, T, w.arm(c.arm).home, self.config.lift_ik, np.random.default_rng(c.arm))
            return r

        out = None if q_lift is None else self._episode_ik(("drop", c.arm, np.asarray(q_lift).tobytes()), solve)
        self._drops[id(c)] = out
        return out

    def arm_states(self, c: Candidate) -> list[np.ndarray] | None:
        """The eight states (7,) [rad] one arm passes through in a pick: home, pre-grasp, grasp, grasp
        (gripper closed), lift, drop, drop (gripper open), home; move ``i`` goes from state ``i`` to
        ``i + 1`` and is phase :attr:`PHASES` ``[i]``. None if the lift or drop IK fails."""
        li, dr = self.lift_configuration(c), self.drop_configuration(c)
        if li is None or dr is None:
            return None
        home = np.asarray(self.workcell.arm(c.arm).home, float)
        return [home, np.asarray(c.q_pregrasp), np.asarray(c.q_grasp), np.asarray(c.q_grasp), li, dr, dr, home]

    @staticmethod
    def state_index(t: int, delay: int) -> int:
        """Index into :meth:`arm_states` of an arm with ``delay`` [phases] at step ``t`` of a round."""
        return min(max(t - delay, 0), 7)

    @classmethod
    def fixed_steps(cls, delays: Iterable[int]) -> frozenset[int]:
        """Steps of a round with these per-arm delays in which some arm descends, grasps or lifts: those
        must be straight joint segments of all arms, so joint feasibility checks them."""
        fixed = [i for i, p in enumerate(cls.PHASES) if p in cls.FIXED]
        return frozenset(d + i for d in set(delays) for i in fixed)

    def schedule(self, choice: Sequence[Candidate | None]) -> tuple[int, ...] | None:
        """Per-arm delays [phases] (in the order of the active candidates of ``choice``) of a feasible
        timing of the joint action, None if there is none.

        All zeros when the arms can act simultaneously (:meth:`feasible` without staggering). Otherwise,
        with ``config.stagger``, the arms are split into two waves, the second delayed by
        ``config.stagger_steps`` phases; a split is feasible when, in every step of the round in which some
        arm descends, grasps or lifts (the straight steps), every arm alone (the others at home) and every
        pair of arms (the pairs between them only) are collision-free along the straight joint segment of
        that step. As for simultaneous actions this is exact for synchronised straight segments, since every
        collision pair involves at most two arms; steps in which all arms move freely (approach, transfer,
        retreat) are left to the motion planner, which samples them where they collide. Two grasps whose
        objects touch (:attr:`touching`, when set) stay in one wave. Splits are tried
        in a fixed order (fewest arms in the second wave first); cached.
        """
        act = [c for c in choice if c is not None]
        if len(act) <= 1 or self._simultaneous(act):
            return (0,) * len(act)
        if not self.config.stagger:
            return None
        key = tuple((c.arm, id(c)) for c in act)
        if key in self._schedules:
            return self._schedules[key]
        out = None
        ok = self._distinct_and_apart(act) and all(self.arm_states(c) is not None for c in act)
        # each arm's own descend, grasp and lift, alone (the others at home): the steps the checks below skip
        ok = ok and (not self.config.check_segments or all(self._single_segments_feasible(c) for c in act))
        if ok:
            n, D = len(act), self.config.stagger_steps
            # two arms that cannot descend, grasp and lift together must be in different waves (a wave's
            # arms do exactly that together), which rules out most splits before any segment is checked
            apart = [(i, j) for i, j in itertools.combinations(range(n), 2) if not self._simultaneous((act[i], act[j]))]
            # two grasps whose objects touch must be in the same wave (:attr:`touching`)
            together = [] if self.touching is None else [
                (i, j) for i, j in itertools.combinations(range(n), 2) if self.touching(act[i].grasp, act[j].grasp)]
            splits = [m for m in range(1, (1 << n) - 1) if all(((m >> i) ^ (m >> j)) & 1 for i, j in apart)
                      and not any(((m >> i) ^ (m >> j)) & 1 for i, j in together)]
            splits.sort(key=lambda m: (bin(m).count("1"), m))
            for m in splits:
                delays = tuple(D if (m >> i) & 1 else 0 for i in range(n))
                if self._split_feasible(act, delays):
                    out = delays
                    break
        self._schedules[key] = out
        return out

    def _split_feasible(self, act: Sequence[Candidate], delays: Sequence[int]) -> bool:
        """The straight steps of the schedule ``delays`` for ``act``: every arm alone, every pair."""
        F = self.fixed_steps(delays)
        return all(self._staggered_single(c, d, F) for c, d in zip(act, delays, strict=True)) and all(
            self._staggered_pair(act[i], delays[i], act[j], delays[j], F) for i, j in itertools.combinations(range(len(act)), 2))

    def schedule_feasible(self, choice: Sequence[Candidate | None], delays: Sequence[int]) -> bool:
        """Whether the joint action ``choice`` is feasible with the given per-arm ``delays`` (in the order of
        its active candidates): the checks of :meth:`schedule` for that one timing, with the arms of one
        wave checked as a simultaneous action. Used to re-plan part of a round with the timing it already
        has (e.g. the second wave after a second look at the bin); :attr:`touching` is not applied, and the
        grasps of different waves need not be ``min_separation`` apart (the first wave's objects have left
        the bin when the second comes down; the straight steps are checked all the same)."""
        act = [c for c in choice if c is not None]
        if len(delays) != len(act):
            raise InvalidInputError(f"{len(delays)} delays for {len(act)} active arms")
        if not self._distinct(act) or any(self.arm_states(c) is None for c in act):
            return False
        if self.config.check_segments and not all(self._single_segments_feasible(c) for c in act):
            return False
        # the pairs of one wave as simultaneous actions (which holds them ``min_separation`` apart)
        if not all(self._simultaneous((act[i], act[j])) for i, j in itertools.combinations(range(len(act)), 2)
                   if delays[i] == delays[j]):
            return False
        return len(set(delays)) == 1 or self._split_feasible(act, tuple(int(d) for d in delays))

    def _own(self, t: int, d: int) -> bool:
        """Whether step ``t`` is one of the descend, grasp and lift steps of an arm with delay ``d``."""
        return self.config.check_segments and self.PHASES[min(max(t - d, 0), len(self.PHASES) - 1)] in self.FIXED and 0 <= t - d

    def _staggered_single(self, c: Candidate, d: int, F: frozenset[int]) -> bool:
        """One arm alone (the others at home) on the straight steps ``F`` of a schedule in which it has delay
        ``d``; its own descend, grasp and lift are :meth:`_single_segments_feasible` (checked before)."""
        key = (id(c), d, F)
        ok = self._staggered_pairs.get(key)
        if ok is None:
            S, w, ok = self.arm_states(c), self.workcell, True
            for t in sorted(F):
                i0, i1 = self.state_index(t, d), self.state_index(t + 1, d)
                if (i0 == i1 and i0 in (0, 7)) or self._own(t, d):
                    continue  # at home, or checked already
                q0, q1 = w.compose(S[i0], [c.arm]), w.compose(S[i1], [c.arm])
                if not (self.checker.is_valid(q0) if i0 == i1 or np.array_equal(S[i0], S[i1])
                        else self.checker.motion_valid(q0, q1, self.config.segment_resolution)):
                    ok = False
                    break
            self._staggered_pairs[key] = ok
        return ok

    def _staggered_pair(self, a: Candidate, da: int, b: Candidate, db: int, F: frozenset[int]) -> bool:
        """The pairs between two arms (delays ``da``, ``db``) on the straight steps ``F``. Skipped: steps in
        which one of them stays at home (its partner's single check covers them) and, for two arms of one
        wave, that wave's descend, grasp and lift (exactly the simultaneous pair check, which
        :meth:`schedule` requires of arms in one wave)."""
        key = (id(a), da, id(b), db, F) if a.arm < b.arm else (id(b), db, id(a), da, F)
        ok = self._staggered_pairs.get(key)
        if ok is None:
            self.feasibility_checks += 1
            chk = pair_checker(self.checker if self.arm_checker is None else self.arm_checker, a.arm, b.arm)
            Sa, Sb, w, ok = self.arm_states(a), self.arm_states(b), self.workcell, True
            for t in sorted(F):
                ia0, ia1, ib0, ib1 = (self.state_index(t, da), self.state_index(t + 1, da),
                                      self.state_index(t, db), self.state_index(t + 1, db))
                if ia0 == ia1 in (0, 7) or ib0 == ib1 in (0, 7) or (da == db and self._own(t, da)):
                    continue  # one of them at home, or the simultaneous check of one wave
                q0 = w.compose(np.concatenate([Sa[ia0], Sb[ib0]]), [a.arm, b.arm])
                q1 = w.compose(np.concatenate([Sa[ia1], Sb[ib1]]), [a.arm, b.arm])
                if not (chk.is_valid(q0) if np.array_equal(q0, q1) else chk.motion_valid(q0, q1, self.config.segment_resolution)):
                    ok = False
                    self.pair_rejections["staggered"] = self.pair_rejections.get("staggered", 0) + 1
                    break
            self._staggered_pairs[key] = ok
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
                "ik_ms": round(self.ik_ms, 3), "feasibility_checks": self.feasibility_checks,
                "pair_rejections": dict(self.pair_rejections), "variants_ms": round(self.variants_ms, 3)}


def pair_checker(checker: CollisionChecker, arm_a: int, arm_b: int) -> CollisionChecker:
    """A checker of only the collision pairs between arms ``arm_a`` and ``arm_b``, with the security
    margins of ``checker`` (built once per checker and pair of arms, then cached on ``checker``).

    With every arm checked alone against the environment and itself, these pairs are all that two arms
    add. The checker holds only the two arms' geometries (:class:`~lgp_binpick.collision.SubsetChecker`):
    a broadphase moves every geometry of its model, checked or not."""
    cache = checker.__dict__.setdefault("_task_pair_checkers", {})
    key = (min(arm_a, arm_b), max(arm_a, arm_b))
    if key not in cache:
        w = checker.workcell
        pairs = [k for k, cp in enumerate(w.geom_model.collisionPairs)
                 if {w.geometry_arm(cp.first), w.geometry_arm(cp.second)} == set(key) and checker.geom_data.activeCollisionPairs[k]]
        cache[key] = SubsetChecker(w, pairs, [checker.geom_data.collisionRequests[k].security_margin for k in pairs])
    return cache[key]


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
    with fingers_open_for(workcell, arm, grasp):
        if not checker.is_valid(workcell.compose(r_pre.q, [arm])):
            return Reach(False, reason="collision_pregrasp")
        if not checker.is_valid(workcell.compose(r_g.q, [arm])):
            return Reach(False, reason="collision_grasp")
    if config.check_closing and not fingers_close_free(workcell, checker, arm, r_g.q, grasp, config.closing_step):
        return Reach(False, reason="collision_closing")
    q_pre, q_g = np.array(r_pre.q), np.array(r_g.q)
    q_pre.setflags(write=False)
    q_g.setflags(write=False)
    return Reach(True, q_pre, q_g)


def configuration_variants(
    workcell: Workcell,
    checker: CollisionChecker,
    candidate: Candidate,
    config: ActionSpaceConfig = ActionSpaceConfig(),
    cache: ReachabilityCache | None = None,
    swivel: Sequence[float] = (0.7, -0.7, 1.4, -1.4),
) -> list[Candidate]:
    """Up to ``config.configuration_variants`` other IK solutions of ``candidate``'s grasp, as candidates.

    A Panda reaches a top-down grasp with a one-parameter family of configurations (seven joints, six
    constraints: the elbow swivels about the shoulder-wrist line) on two yaw branches (the jaws are
    symmetric under a half turn). Where several arms work over one bin their links collide more often than
    their hands, so other members of the family make more joint actions feasible. The pre-grasp IK is
    started from the candidate's pre-grasp configuration moved by ``swivel`` [rad] along the unit null-space
    direction of the arm's TCP Jacobian, then from the arm's home on the other yaw branch; the grasp is
    solved from each pre-grasp solution and must lie within 0.5 rad of it (a short descend); each variant is
    collision-free alone (others at home) and differs from the candidate and the other variants by more
    than 0.3 rad in some joint. Each variant carries its own copy of the grasp, so that a
    :class:`JointAction` names the variant it was built from. Deterministic; kept in ``cache.variants``.
    """
    import pinocchio as pin

    from lgp_binpick.kinematics import arm_model

    n = config.configuration_variants
    if n <= 0:
        return []
    arm, grasp = candidate.arm, candidate.grasp
    key = None
    found: list[tuple[np.ndarray, np.ndarray]] | None = None
    if cache is not None:
        key = ("variants", n, *cache.key(arm, grasp), np.asarray(candidate.q_grasp).round(4).tobytes())
        found = cache.variants.get(key)
    if found is None:
        found = []
        off = workcell.spec.gripper.pregrasp_offset
        T_pre0, T_g0 = grasp.T_world_tcp(off), grasp.T_world_tcp(0.0)
        T_now = np.array(workcell.tcp_pose(workcell.compose(candidate.q_pregrasp, [arm]), arm).homogeneous)
        # the candidate's yaw branch: the one whose x axis its pre-grasp TCP has
        flipped0 = float(T_now[:3, 0] @ T_pre0[:3, 0]) < 0
        m, d, fid = arm_model(workcell, arm)
        q0 = np.asarray(candidate.q_pregrasp, float)
        J = pin.computeFrameJacobian(m, d, q0, fid, pin.ReferenceFrame.LOCAL)
        null = np.linalg.svd(J)[2][-1]  # the unit joint direction that leaves the TCP pose unchanged (first order)
        lo, hi = workcell.lower[workcell.arm(arm).q_slice], workcell.upper[workcell.arm(arm).q_slice]
        starts = [(flipped0, np.clip(q0 + t * null, lo, hi)) for t in swivel]
        starts.append((not flipped0, np.array(workcell.arm(arm).home, float)))
        kept = [np.asarray(candidate.q_grasp, float)]
        rng = np.random.default_rng(0)  # restarts are off (config.ik); the generator is never drawn from
        for flipped, qs in starts:
            if len(found) >= n:
                break
            T_pre = flip_yaw(T_pre0) if flipped else T_pre0
            T_g = flip_yaw(T_g0) if flipped else T_g0
            r = solve_ik(workcell, arm, T_pre, qs, config.ik, rng)
            if not r.success:
                continue
            rg = solve_ik(workcell, arm, T_g, r.q, config.ik, rng)
            if not rg.success or float(np.max(np.abs(rg.q - r.q))) > 0.5:
                continue
            if any(float(np.max(np.abs(rg.q - q))) < 0.3 for q in kept):
                continue
            if not (checker.is_valid(workcell.compose(r.q, [arm])) and checker.is_valid(workcell.compose(rg.q, [arm]))):
                continue
            q_pre, q_g = np.array(r.q), np.array(rg.q)
            q_pre.setflags(write=False)
            q_g.setflags(write=False)
            kept.append(q_g)
            found.append((q_pre, q_g))
        if cache is not None:
            cache.variants[key] = found
    return [Candidate(arm, dataclasses.replace(grasp), q_pre, q_g, candidate.object_key) for q_pre, q_g in found]
