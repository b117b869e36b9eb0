"""Task policies (the paper's problem P1): which robot takes which grasp this round.

Every policy is a small class with one verb, ``choose(context) -> list[JointAction]``, that returns joint
actions *ranked best first*, all drawn from the reachability-filtered action space (each grasp reachable by
its arm by IK) and all jointly feasible (:meth:`ActionSpace.feasible`). The pipeline tries them in order
with the motion planner and falls back to :class:`Sequential` when none can be planned, as in the paper.

Paper policies (Toumi et al., IMAPIP, Sec. IV):

* ``sequential``: one robot at a time, chosen at random, the others at home (the baseline).
* ``split_space``: each robot takes grasps from its own Voronoi region around its base (the workspace
  separation of Schwarz et al. 2018); grasps of different robots closer than ``min_distance`` [m] are not
  taken together (those objects end up picked sequentially).
* ``kinematic``: sample joint actions a in n_1 x ... x n_N until phi(a) = 0, i.e. the grasp configurations
  are collision-free together.
* ``quality``: the feasible joint action of largest sum of grasp qualities, sum_r q(a_r).
* ``distance``: the feasible joint action of largest sum of pairwise grasp distances,
  sum_{r<s} ||p(a_r) - p(a_s)||.

Beyond the paper:

* ``weighted``: w * Q(a)/Q_max + (1 - w) * D(a)/D_max, the trade-off the paper's conclusion proposes.
* ``clearance``: the feasible joint action whose arms stay farthest apart at their pre-grasp and grasp
  configurations, min over both of the Coal convex-hull distance between different arms [m].

With more than two arms the geometry-aware policies use as many arms as they can: all of them, and
if no such joint action is feasible, subsets of one arm fewer, down to two.

A user policy is a subclass with a ``choose`` method, registered with :func:`register_policy`::

    @register_policy("nearest_first")
    class NearestFirst(GeometryAware):
        def score(self, choice):
            return -sum(np.linalg.norm(c.grasp.position) for c in choice)
"""

from __future__ import annotations

import itertools
import logging
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from lgp_binpick.errors import InvalidInputError, UnknownNameError
from lgp_binpick.task.actions import ActionSpace, Candidate
from lgp_binpick.types import Grasp, JointAction

log = logging.getLogger(__name__)


def check_together(min_object_gap: float, min_quality: float) -> None:
    """Raise :class:`~lgp_binpick.errors.InvalidInputError` unless ``min_object_gap`` is a finite distance >= 0 [m]
    and ``min_quality`` a grasp quality in [0, 1] [-] (:class:`TaskContext`, ``TogetherConfig``)."""
    if not (np.isfinite(min_object_gap) and min_object_gap >= 0):
        raise InvalidInputError(f"min_object_gap must be a distance >= 0 [m], got {min_object_gap}")
    if not (np.isfinite(min_quality) and 0.0 <= min_quality <= 1.0):
        raise InvalidInputError(f"min_quality must be a grasp quality in [0, 1], got {min_quality}")


@dataclass
class TaskContext:
    """What a policy sees in one round.

    Attributes:
        space: the reachability-filtered candidates of every arm.
        rng: the episode's generator (every random choice of a policy comes from it).
        round: round index [-].
        max_actions: length of the ranked list a policy returns (the pipeline tries them in order) [-].
        object_gap: optional clearance between the objects under two grasps as the round's observation shows
            them [m] (0 where they touch or lie in one pile); with ``min_object_gap`` > 0 a
            :class:`MultiArm` policy gives two arms grasps together only where it is at least that.
        min_object_gap: smallest ``object_gap`` between the grasps of two arms in one joint action [m]
            (0: off). A closer pair is left to rounds of fewer arms (down to the sequential fallback).
        min_quality: smallest grasp quality (the detector's score) of any grasp in a joint action of two or
            more arms [-] (0: off); a weaker grasp is left to rounds of fewer arms, where the sequential
            fallback takes the best grasps first.
    """

    space: ActionSpace
    rng: np.random.Generator
    round: int = 0
    max_actions: int = 4
    object_gap: Callable[[Grasp, Grasp], float] | None = None
    min_object_gap: float = 0.0
    min_quality: float = 0.0

    def __post_init__(self):
        if self.max_actions < 1:
            raise InvalidInputError(f"max_actions must be >= 1, got {self.max_actions}")
        check_together(self.min_object_gap, self.min_quality)
        if self.min_object_gap > 0 and self.object_gap is None:
            raise InvalidInputError("min_object_gap > 0 needs object_gap (the clearance between two grasps' objects)")

    def together(self, choice: Sequence[Candidate]) -> bool:
        """Whether the arms of ``choice`` may act together: each grasp's quality at least ``min_quality`` and
        every pair's objects at least ``min_object_gap`` apart (True for one arm, or with both off)."""
        if len(choice) < 2:
            return True
        if any(float(c.grasp.quality) < self.min_quality for c in choice):
            return False
        if self.min_object_gap <= 0:
            return True
        return all(self.object_gap(a.grasp, b.grasp) >= self.min_object_gap
                   for a, b in itertools.combinations(choice, 2))


class Policy(ABC):
    """A task policy: ranks joint actions of the current round, best first."""

    #: registry name (set by :func:`register_policy`).
    name: ClassVar[str] = ""

    @abstractmethod
    def choose(self, context: TaskContext) -> list[JointAction]:
        """Joint actions, best first, each reachability-filtered and jointly feasible ([] if none)."""

    def describe(self) -> dict:
        return {"policy": self.name, **{k: v for k, v in vars(self).items() if not k.startswith("_")}}


_REGISTRY: dict[str, type[Policy]] = {}


def register_policy(name: str) -> Callable[[type[Policy]], type[Policy]]:
    """Class decorator: register a :class:`Policy` subclass under ``name``."""

    def deco(cls: type[Policy]) -> type[Policy]:
        if not (isinstance(cls, type) and issubclass(cls, Policy)):
            raise InvalidInputError(f"register_policy({name!r}) needs a Policy subclass, got {cls!r}")
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return deco


def policy_names() -> list[str]:
    """The names of the registered policies (the shipped ones and those added by :func:`register_policy`)."""
    return sorted(_REGISTRY)


def make_policy(name: str | Policy, **kwargs) -> Policy:
    """A policy by registry name (``-`` and ``_`` are interchangeable), or the instance itself.

    Raises:
        UnknownNameError: listing the registered policies.
    """
    if isinstance(name, Policy):
        return name
    key = str(name).replace("-", "_")
    if key not in _REGISTRY:
        raise UnknownNameError("policy", str(name), _REGISTRY)
    return _REGISTRY[key](**kwargs)


# ------------------------------------------------------------------------------------------- helpers


def _single(space: ActionSpace, arm: int, rng: np.random.Generator) -> list[Candidate]:
    """Candidates of one arm, best quality first, ties in random order."""
    cands = list(space.candidates[arm])
    perm = rng.permutation(len(cands))
    return [cands[i] for i in sorted(range(len(cands)), key=lambda i: (-float(cands[i].grasp.quality), perm[i]))]


@register_policy("sequential")
class Sequential(Policy):
    """One robot at a time, chosen at random among those with a reachable grasp; the others stay home.

    The ranked list holds the chosen robot's grasps (best quality first), then the other robots' grasps.
    """

    def choose(self, context: TaskContext) -> list[JointAction]:
        space = context.space
        arms = space.arms_with_candidates()
        if not arms:
            return []
        first = arms[int(context.rng.integers(len(arms)))]
        order = [first] + [a for a in arms if a != first]
        out: list[JointAction] = []
        for a in order:
            for c in _single(space, a, context.rng):
                out.append(space.action([c]))
                if len(out) >= context.max_actions:
                    return out
        return out


class MultiArm(Policy):
    """Base of the policies that choose one grasp per robot for several robots at once.

    Subclasses implement :meth:`ranked` for a given set of arms. The base maximises the number of active
    arms first: joint actions of all arms with candidates rank first, then those of the subsets one arm
    smaller, and so on down to ``min_arms``, until ``max_actions`` are found (so that the next best the
    pipeline tries after a motion-planning failure still uses as many arms as possible). If no joint action
    of all arms is feasible, the action space's configuration variants are added once
    (:meth:`~lgp_binpick.task.actions.ActionSpace.expand_variants`, when configured) and the search repeated;
    if there is still none and the space allows staggered timing (``ActionSpaceConfig.stagger``), the search
    is repeated accepting joint actions whose arms act in two waves (:meth:`ActionSpace.schedule`).
    With ``TaskContext.min_object_gap`` or ``min_quality`` only the joint actions whose objects stand that far
    apart and whose grasps are that good are kept (:meth:`TaskContext.together`): objects that touch or share
    a pile, and weak grasps, are picked by fewer arms.
    """

    def __init__(self, min_arms: int = 2):
        self.min_arms = int(min_arms)

    @abstractmethod
    def ranked(self, context: TaskContext, arms: Sequence[int], limit: int) -> list[tuple[float, tuple[Candidate, ...]]]:
        """Up to ``limit`` feasible ``(score, choice)`` pairs (one candidate per arm of ``arms``), best first.

        Scores of different arm subsets of one size are compared when merging (higher is better)."""

    def choose(self, context: TaskContext) -> list[JointAction]:
        """Ranked joint actions, most arms first; for each size simultaneous ones, or, if there are none and
        the action space allows it (``ActionSpaceConfig.stagger``), staggered ones."""
        space = context.space
        arms = space.arms_with_candidates()
        out: list[JointAction] = []
        for n in range(len(arms), self.min_arms - 1, -1):
            need = context.max_actions - len(out)
            found = self._of_size(context, arms, n, need)
            if not found and n == len(arms) and space.expand_variants():
                found = self._of_size(context, arms, n, need)
            if not found and space.config.stagger:
                # no simultaneous joint action of n arms: the same search, accepting staggered ones
                space.stagger_enabled = True
                try:
                    found = self._of_size(context, arms, n, need)
                finally:
                    space.stagger_enabled = False
            out += [space.action(x[3]) for x in found[:need]]
            if len(out) >= context.max_actions:
                break
        return out

    def _of_size(self, context: TaskContext, arms: Sequence[int], n: int, limit: int) -> list[tuple]:
        """Feasible choices of every ``n``-arm subset of ``arms``, best first (score, rank, subset order)."""
        found: list[tuple[float, int, int, tuple[Candidate, ...]]] = []
        # with the rules of TaskContext.together some ranked choices are dropped: rank more of them
        wanted = limit if context.min_object_gap <= 0 and context.min_quality <= 0 else 4 * limit
        for si, sub in enumerate(itertools.combinations(arms, n)):
            for rank, (score, ch) in enumerate(self.ranked(context, sub, wanted)):
                if context.together(ch):
                    found.append((-score, rank, si, ch))
        found.sort(key=lambda x: x[:3])
        return found


@register_policy("split_space")
class SplitSpace(MultiArm):
    """Each robot picks in its own Voronoi region around its base (xy distance of the grasp position).

    Args:
        min_distance: grasps of two robots closer than this are never taken together [m]; such objects are
            left to sequential picking.
    """

    def __init__(self, min_distance: float = 0.10, min_arms: int = 2):
        super().__init__(min_arms)
        self.min_distance = float(min_distance)

    @staticmethod
    def region(space: ActionSpace, position: np.ndarray) -> int:
        """Index of the arm whose base is nearest to ``position`` in the table plane."""
        bases = np.array([np.asarray(a.T_world_base.translation)[:2] for a in space.workcell.arms])
        return int(np.argmin(np.linalg.norm(bases - np.asarray(position)[:2], axis=1)))

    def ranked(self, context, arms, limit):
        space = context.space
        own = [[c for c in space.candidates[a] if self.region(space, c.grasp.position) == a] for a in arms]
        if not all(own):
            return []
        combos = list(itertools.product(*own))
        out = []
        for i in context.rng.permutation(len(combos)):
            ch = combos[int(i)]
            P = np.array([c.grasp.position for c in ch])
            d = np.linalg.norm(P[:, None] - P[None], axis=-1)[np.triu_indices(len(ch), 1)]
            if np.all(d >= self.min_distance) and space.feasible(ch):
                out.append((0.0, ch))
                if len(out) >= limit:
                    break
        return out


@register_policy("kinematic")
class KinematicFeasibility(MultiArm):
    """Sample joint actions uniformly until the grasp configurations are collision-free together.

    Args:
        max_samples: samples per arm subset before giving up [-].
    """

    def __init__(self, max_samples: int = 200, min_arms: int = 2):
        super().__init__(min_arms)
        self.max_samples = int(max_samples)

    def ranked(self, context, arms, limit):
        space, rng = context.space, context.rng
        sizes = [len(space.candidates[a]) for a in arms]
        out, seen = [], set()
        total = math.prod(sizes)
        for _ in range(min(self.max_samples, 4 * total)):
            idx = tuple(int(rng.integers(n)) for n in sizes)
            if idx in seen:
                continue
            seen.add(idx)
            ch = tuple(space.candidates[a][i] for a, i in zip(arms, idx, strict=True))
            if space.feasible(ch):
                out.append((0.0, ch))
                if len(out) >= limit:
                    break
            if len(seen) >= total:
                break
        return out


@register_policy("kinematic_search")
class KinematicSearch(MultiArm):
    """Beyond the paper: the kinematic-feasibility criterion found by a randomised backtracking search.

    Arms are assigned one after the other, each trying its candidates in a random order (from the
    context's seed); a candidate is kept only if it is feasible with every candidate already assigned
    (distinct objects, separation, the pairwise grasp and pre-grasp configurations collision-free, all
    cached by :class:`~lgp_binpick.task.actions.ActionSpace`). Because every collision pair involves at most
    two arms, a complete assignment is feasible exactly when all its pairs are, so the search returns only
    joint actions that :class:`KinematicFeasibility` would accept, but finds them where uniform sampling
    of the n_1 x ... x n_N set rarely hits one (four arms over one bin: about 1 % of the combinations).

    Args:
        max_nodes: partial assignments expanded per arm subset before giving up [-].
    """

    def __init__(self, max_nodes: int = 5000, min_arms: int = 2):
        super().__init__(min_arms)
        self.max_nodes = int(max_nodes)

    def ranked(self, context, arms, limit):
        space, rng = context.space, context.rng
        orders = [[space.candidates[a][i] for i in rng.permutation(len(space.candidates[a]))] for a in arms]
        out: list[tuple[float, tuple]] = []
        nodes = 0

        def extend(depth: int, chosen: list) -> bool:
            nonlocal nodes
            if depth == len(arms):
                # pairs passing does not decide a staggered schedule (it is checked as a whole)
                if space.feasible(tuple(chosen)):
                    out.append((0.0, tuple(chosen)))
                return len(out) >= limit
            for cand in orders[depth]:
                nodes += 1
                if nodes > self.max_nodes:
                    return True
                if all(space.feasible((prev, cand)) for prev in chosen):
                    chosen.append(cand)
                    if extend(depth + 1, chosen):
                        return True
                    chosen.pop()
            return False

        extend(0, [])
        return out


class GeometryAware(MultiArm):
    """Scores every joint action of the filtered space (n_1 x ... x n_N) and returns the feasible ones with
    the highest score. Subclasses define :meth:`score` (or the vectorised :meth:`scores`).

    Args:
        max_enumeration: beyond this many combinations per arm subset, a random sample of that many is
            scored instead of all [-].
    """

    def __init__(self, max_enumeration: int = 20000, min_arms: int = 2):
        super().__init__(min_arms)
        self.max_enumeration = int(max_enumeration)

    def score(self, choice: Sequence[Candidate]) -> float:
        raise NotImplementedError

    def scores(self, context: TaskContext, arms: Sequence[int], idx: np.ndarray) -> np.ndarray:
        """Scores of the combinations ``idx`` (M, len(arms)) of candidate indices (higher is better)."""
        space = context.space
        return np.array([self.score([space.candidates[a][i] for a, i in zip(arms, row, strict=True)]) for row in idx])

    def _combinations(self, context: TaskContext, arms: Sequence[int]) -> np.ndarray:
        sizes = [len(context.space.candidates[a]) for a in arms]
        total = math.prod(sizes)
        if total <= self.max_enumeration:
            return np.array(list(itertools.product(*[range(n) for n in sizes])), dtype=int).reshape(-1, len(arms))
        return np.column_stack([context.rng.integers(n, size=self.max_enumeration) for n in sizes])

    def ranked(self, context, arms, limit):
        space = context.space
        idx = self._combinations(context, arms)
        if len(idx) == 0:
            return []
        idx = idx[_separated(space, arms, idx)]
        if len(idx) == 0:
            return []
        s = np.asarray(self.scores(context, arms, idx), float)
        tie = context.rng.random(len(idx))
        order = np.lexsort((tie, -s))
        out = []
        for i in order:
            ch = tuple(space.candidates[a][j] for a, j in zip(arms, idx[i], strict=True))
            if space.feasible(ch):
                out.append((float(s[i]), ch))
                if len(out) >= limit:
                    break
        return out


def _separated(space: ActionSpace, arms: Sequence[int], idx: np.ndarray) -> np.ndarray:
    """Mask of the combinations whose grasps are on distinct objects and ``min_separation`` apart."""
    keys = [np.array([c.object_key for c in space.candidates[a]]) for a in arms]
    P = _positions(space, arms)
    ok = np.ones(len(idx), bool)
    for i, j in itertools.combinations(range(len(arms)), 2):
        ok &= keys[i][idx[:, i]] != keys[j][idx[:, j]]
        ok &= np.linalg.norm(P[i][idx[:, i]] - P[j][idx[:, j]], axis=1) >= space.config.min_separation
    return ok


def _positions(space: ActionSpace, arms: Sequence[int]) -> list[np.ndarray]:
    return [np.array([c.grasp.position for c in space.candidates[a]]).reshape(-1, 3) for a in arms]


def _quality_sum(space, arms, idx, f=None) -> np.ndarray:
    """Per combination of ``idx``, the sum over its arms of the grasp qualities (or of ``f`` of them)."""
    qs = [np.array([c.grasp.quality for c in space.candidates[a]], float) for a in arms]
    if f is not None:
        qs = [f(q) for q in qs]
    return sum(q[idx[:, j]] for j, q in enumerate(qs))


def _distance_sum(space, arms, idx) -> np.ndarray:
    P = _positions(space, arms)
    out = np.zeros(len(idx))
    for i, j in itertools.combinations(range(len(arms)), 2):
        out += np.linalg.norm(P[i][idx[:, i]] - P[j][idx[:, j]], axis=1)
    return out


@register_policy("quality")
class GraspQuality(GeometryAware):
    """Largest sum of grasp qualities (the detector's scores) among the feasible joint actions."""

    def scores(self, context, arms, idx):
        return _quality_sum(context.space, arms, idx)


@register_policy("joint_quality")
class JointQuality(GeometryAware):
    """Largest product of grasp qualities among the feasible joint actions (ours): were the detector's
    scores independent success probabilities, the joint action most likely to succeed with every arm.
    Unlike the sum (``quality``), one weak grasp cannot be bought with a strong one."""

    #: qualities are clipped to this before the logarithm (a zero score would rank every action equal)
    floor = 1e-3

    def scores(self, context, arms, idx):
        return _quality_sum(context.space, arms, idx, lambda q: np.log(np.maximum(q, self.floor)))


@register_policy("distance")
class DistanceAware(GeometryAware):
    """Largest sum of pairwise Euclidean distances between the grasps [m] among the feasible ones."""

    def scores(self, context, arms, idx):
        return _distance_sum(context.space, arms, idx)


@register_policy("weighted")
class WeightedQualityDistance(GeometryAware):
    """w * Q / Q_max + (1 - w) * D / D_max: quality and distance traded off by ``weight`` in [0, 1].

    Q is the sum of grasp qualities and D the sum of pairwise grasp distances of a joint action; both are
    normalised by their maximum over the scored combinations of the round.
    """

    def __init__(self, weight: float = 0.5, max_enumeration: int = 20000, min_arms: int = 2):
        super().__init__(max_enumeration, min_arms)
        if not 0.0 <= weight <= 1.0:
            raise InvalidInputError(f"weighted policy: weight must be in [0, 1], got {weight}")
        self.weight = float(weight)

    def scores(self, context, arms, idx):
        q = _quality_sum(context.space, arms, idx)
        d = _distance_sum(context.space, arms, idx)
        qn = q / q.max() if q.max() > 0 else q
        dn = d / d.max() if d.max() > 0 else d
        return self.weight * qn + (1.0 - self.weight) * dn


@register_policy("clearance")
class ClearanceAware(GeometryAware):
    """The feasible joint action whose arms keep the largest clearance at their targets.

    Clearance of a joint action = min over its pre-grasp and grasp configurations of the Coal convex-hull
    distance between two different arms (``CollisionChecker.arm_arm_distance``) [m]. Coal distances cost
    about a millisecond each, so only the ``pool`` feasible joint actions with the largest grasp distances
    are evaluated.

    Args:
        pool: feasible joint actions whose clearance is computed [-].
    """

    def __init__(self, pool: int = 12, max_enumeration: int = 20000, min_arms: int = 2):
        super().__init__(max_enumeration, min_arms)
        self.pool = int(pool)

    def scores(self, context, arms, idx):
        return _distance_sum(context.space, arms, idx)

    #: links whose distances count (the arms come close with their distal links over a shared bin)
    DISTAL = ("panda_link5", "panda_link6", "panda_link7", "panda_hand", "panda_leftfinger", "panda_rightfinger")

    @classmethod
    def pairs(cls, space: ActionSpace, arms: Sequence[int]) -> list[int]:
        """Indices of the collision pairs between distal links of two different arms of ``arms``."""
        cache = space.__dict__.setdefault("_clearance_pairs", {})
        key = tuple(sorted(arms))
        if key not in cache:
            w, gm = space.workcell, space.checker.geom_model
            out = []
            for k, cp in enumerate(gm.collisionPairs):
                a1, a2 = w.geometry_arm(cp.first), w.geometry_arm(cp.second)
                if a1 is None or a2 is None or a1 == a2 or a1 not in key or a2 not in key:
                    continue
                n1, n2 = gm.geometryObjects[cp.first].name, gm.geometryObjects[cp.second].name
                if any(d in n1 for d in cls.DISTAL) and any(d in n2 for d in cls.DISTAL):
                    out.append(k)
            cache[key] = out
        return cache[key]

    def clearance(self, space: ActionSpace, choice: Sequence[Candidate]) -> float:
        """Min distance between distal links of different active arms over the pre-grasp and grasp
        configurations of ``choice`` (Coal, convex hulls) [m]."""
        idx = self.pairs(space, [c.arm for c in choice])
        out = float("inf")
        for which in ("pregrasp", "grasp"):
            ds = space.checker.distances(space.joint_configuration(choice, which), pairs=idx)
            out = min(out, min((d.distance for d in ds), default=float("inf")))
        return out

    def ranked(self, context, arms, limit):
        pool = super().ranked(context, arms, max(self.pool, limit))
        scored = [(self.clearance(context.space, ch), k, ch) for k, (_, ch) in enumerate(pool)]
        scored.sort(key=lambda x: (-x[0], x[1]))
        return [(c, ch) for c, _, ch in scored[:limit]]
