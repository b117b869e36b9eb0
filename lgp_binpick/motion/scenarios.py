"""Hard motion problems: families of joint-space queries in which the arms are in each other's way.

On random pick scenarios the straight joint-space line from start to goal is collision-free about 99 % of
the time, so every planner "solves" them without planning. The families here put the arms in each other's
way by construction; each problem is one joint motion of all arms together, ``q_start -> q_goal``, both
collision-free, and records whether the straight joint line between them is (:attr:`MotionScenario.
straight_valid`; the families are built so that it rarely is, and the share is reported, not filtered).

The arms are taken in pairs ``(k, k ^ 1)``: ``(a0, a1)`` in a two-arm cell; ``(a0, a1)`` and ``(a2, a3)`` in
``panda_quad``, each pair working in its half of the bin (along x). The *side* of an arm is the sign of its
base's y offset from the bin centre; its *partner* is the other arm of its pair. TCP poses are top-down
(approach ``-z``) unless said otherwise; every pose goes through IK (:func:`~lgp_binpick.kinematics.
solve_grasp_ik`), and a draw whose IK fails or whose start or goal is closer than :data:`MIN_END_CLEARANCE`
(1 cm) to a collision on the exact meshes is drawn again.

* ``crossing``: from home, each arm goes to a pose on its partner's side of the bin (0.06-0.16 m past the
  centre line), one low (0.06-0.12 m over the table) and one high (0.20-0.28 m), at x positions 0.1 m apart
  or more: the arms must pass each other.
* ``swap``: the two hands start over the bin, each on its own side (0.06-0.16 m from the centre line), one
  low and one high (as in ``crossing``), and exchange their TCP positions (the hands keep their yaw).
* ``reach_around``: one arm of the pair (drawn) is parked low (0.05-0.08 m) at the far end of the pair's x
  range (away from their bases), 0.02-0.06 m onto its own side of the centre line, and stays; the other
  starts low (0.05-0.10 m) beside it on its own side (0.09-0.15 m from the centre line) and reaches past
  it to low on the parked arm's side (0.09-0.15 m) at the near end, under the parked arm's wrist and
  forearm, which rise from its hand towards its base.
* ``narrow``: the mover goes low (TCP 0.06-0.08 m over the table) along its side wall, fingers along x and
  0.5-2 cm off the wall, from one end of the pair's x range to the other (3 cm past it); the partner's hand
  is parked at the same height in the mover's half of the bin, fingers along x, 1.5-4 cm from the mover's hand:
  the mover's fingers pass between the wall and the parked hand (over a 4 cm wall the hand bodies are
  above the wall's top at any grasp height; the fingers are not).
* ``handover_meet``: from crossed starts (the ``crossing`` goals), both hands move to meet above the bin
  (0.20-0.30 m), approach axes horizontal and facing each other, TCPs 0.06-0.10 m apart.

Straight line valid (seed 0; ``lgp-binpick bench motion --family NAME`` reports it as
``straight_valid_rate``): ``panda_dual``, 20 problems each: crossing 5 %, swap 0 %, reach_around 2.5 % (of 40),
narrow 0 %, handover_meet 0 %; ``panda_quad``, 10 each (before the 1 cm end clearance): crossing, swap,
narrow, handover_meet 0 %. ``reach_around`` has no valid draw in ``panda_quad`` (2000 draws: with both pairs
in their halves of the bin the parked hands and the movers' wrists always collide): it raises :class:`~lgp_binpick.errors.
InvalidInputError` there.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from lgp_binpick.collision import CollisionChecker
from lgp_binpick.errors import InvalidInputError, UnknownNameError
from lgp_binpick.workcell import Workcell

#: The families, in report order.
FAMILIES = ("crossing", "swap", "reach_around", "narrow", "handover_meet")
#: Draws of one pair before the pairs drawn before it are drawn again (cells of more than one pair).
PAIR_DRAWS = 60
#: Resolution of the straight-line check [rad] (the planners' default).
STRAIGHT_RESOLUTION = 0.02
#: Smallest clearance of a problem's start and goal on the exact meshes [m] (the optimiser's environment margin):
#: ends closer than this would make every method's clearance that of the ends.
MIN_END_CLEARANCE = 0.01
#: Half thickness of the Panda hand across its fingers' plane [m] (hand.stl: |x| <= 0.0316).
HAND_HALF_THICKNESS = 0.0316
#: Half width of a Panda finger across the fingers' plane [m] (the URDF's widest finger box: 22 mm).
FINGER_HALF_WIDTH = 0.011


@dataclass(frozen=True)
class MotionScenario:
    """One hard motion problem.

    Attributes:
        family: its family (:data:`FAMILIES`).
        index: its index in the family's draw.
        q_start, q_goal: full configurations (nq,) [rad], both at least :data:`MIN_END_CLEARANCE` clear.
        moving: the arms whose start and goal differ (parked arms have equal ones).
        straight_valid: whether the straight joint line start -> goal is collision-free (checked at
            :data:`STRAIGHT_RESOLUTION`).
        draws: draws it took (rejected ones included).
    """

    family: str
    index: int
    q_start: np.ndarray
    q_goal: np.ndarray
    moving: tuple[int, ...]
    straight_valid: bool
    draws: int


def _top_down(yaw: float) -> np.ndarray:
    from lgp_binpick.transforms import grasp_rotation

    return grasp_rotation([0.0, 0.0, -1.0], yaw)


def _pose(R: np.ndarray, p) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


class _Geometry:
    """The bin and the arms' pairs, sides and x ranges."""

    def __init__(self, workcell: Workcell):
        spec = workcell.spec
        spec.require("bin", "the motion scenarios (drawn around the bin)")
        self.cx, self.cy = spec.bin.center
        self.lx, self.ly, _ = spec.bin.inner_size
        n = workcell.n_arms
        if n < 2 or n % 2:
            raise InvalidInputError(f"motion scenario families need an even number of arms >= 2; cell {workcell.name} has {n}")
        self.side = [float(np.sign(a.T_world_base.translation[1] - self.cy)) or 1.0 for a in workcell.arms]
        self.pairs = [(k, k + 1) for k in range(0, n, 2)]
        self.base_x = [float(a.T_world_base.translation[0]) for a in workcell.arms]
        for a, b in self.pairs:
            if self.side[a] == self.side[b]:
                raise InvalidInputError(f"arms {a} and {b} of cell {workcell.name} stand on the same side of the bin")
        inset = 0.08
        x0, x1 = self.cx - self.lx / 2 + inset, self.cx + self.lx / 2 - inset
        self.xrange = {}
        for a, b in self.pairs:
            if len(self.pairs) == 1:
                self.xrange[a] = self.xrange[b] = (x0, x1)
            else:  # each pair in the half of the bin on its bases' side, 3 cm off the end wall, 6 cm off the middle
                bx = workcell.arms[a].T_world_base.translation[0]
                e0, e1 = self.cx - self.lx / 2 + 0.03, self.cx + self.lx / 2 - 0.03
                self.xrange[a] = self.xrange[b] = (e0, self.cx - 0.06) if bx < self.cx else (self.cx + 0.06, e1)

    def ends(self, arm: int) -> tuple[float, float]:
        """The x ends of the arm's range: (nearer the arm's base, farther from it) [m]."""
        lo, hi = self.xrange[arm]
        return (lo, hi) if self.inward(arm) > 0 else (hi, lo)

    def inward(self, arm: int) -> float:
        """+1 if the arm's base stands at smaller x than the bin centre, else -1."""
        return 1.0 if self.base_x[arm] < self.cx else -1.0

    def y(self, arm: int, u: float) -> float:
        """The y coordinate ``u`` [m] from the centre line on the arm's own side (negative: the other side)."""
        return self.cy + self.side[arm] * u


def _crossing_poses(g: _Geometry, a: int, b: int, rng: np.random.Generator) -> dict[int, np.ndarray]:
    lo, hi = g.xrange[a]
    xa, xb = rng.uniform(lo, hi), rng.uniform(lo, hi)
    while abs(xa - xb) < min(0.1, 0.8 * (hi - lo)):
        xa, xb = rng.uniform(lo, hi), rng.uniform(lo, hi)
    low = [a, b][int(rng.integers(2))]
    out = {}
    for k, x in ((a, xa), (b, xb)):
        z = rng.uniform(0.06, 0.12) if k == low else rng.uniform(0.20, 0.28)
        out[k] = _pose(_top_down(rng.uniform(-np.pi / 2, np.pi / 2)), [x, g.y(k, -rng.uniform(0.06, 0.16)), z])
    return out


def _draw_crossing(g, a, b, rng):
    return None, _crossing_poses(g, a, b, rng), ()


def _draw_swap(g, a, b, rng):
    # a crossing goal and its mirror: the hands exchange positions (the low one goes high, and back)
    cross = _crossing_poses(g, a, b, rng)
    p = {a: cross[b][:3, 3].copy(), b: cross[a][:3, 3].copy()}  # the start of a is where b goes
    yaw = {k: rng.uniform(-np.pi / 2, np.pi / 2) for k in (a, b)}
    start = {k: _pose(_top_down(yaw[k]), p[k]) for k in (a, b)}
    goal = {a: _pose(_top_down(yaw[a]), p[b]), b: _pose(_top_down(yaw[b]), p[a])}
    return start, goal, ()


def _draw_reach_around(g, a, b, rng):
    near, far = g.ends(a)
    parked, mover = (a, b) if rng.random() < 0.5 else (b, a)

    def x(t):  # fraction t of the way from the near end to the far end, jittered by 8 % of the range
        return near + (far - near) * float(np.clip(t + rng.uniform(-0.08, 0.08), 0.0, 1.0))

    T_park = _pose(_top_down(rng.uniform(-np.pi / 2, np.pi / 2)),
                   [x(1.0), g.y(mover, -rng.uniform(0.02, 0.06)), rng.uniform(0.05, 0.08)])
    start = {parked: T_park, mover: _pose(_top_down(rng.uniform(-np.pi / 2, np.pi / 2)),
                                          [x(1.0), g.y(mover, rng.uniform(0.09, 0.15)), rng.uniform(0.05, 0.10)])}
    goal = {parked: T_park, mover: _pose(_top_down(rng.uniform(-np.pi / 2, np.pi / 2)),
                                         [x(0.0), g.y(mover, -rng.uniform(0.09, 0.15)), rng.uniform(0.05, 0.10)])}
    return start, goal, (parked,)


def _draw_narrow(g, a, b, rng):
    lo, hi = g.xrange[a]
    mover, parked = (a, b) if rng.random() < 0.5 else (b, a)
    wall = g.ly / 2  # the inner face of the mover's side wall, from the centre line
    y_mover = wall - FINGER_HALF_WIDTH - rng.uniform(0.005, 0.02)  # fingers 0.5-2 cm off the wall
    y_park = y_mover - 2 * HAND_HALF_THICKNESS - rng.uniform(0.015, 0.04)  # hands 1.5-4 cm apart
    xm = 0.5 * (lo + hi)
    fingers_x = 0.0  # yaw 0: the closing direction (the hand's long axis) along x
    T_park = _pose(_top_down(fingers_x), [xm + rng.uniform(-0.02, 0.02), g.y(mover, y_park), rng.uniform(0.06, 0.08)])
    ends = [lo - 0.03, hi + 0.03]
    if rng.random() < 0.5:
        ends.reverse()
    z = rng.uniform(0.06, 0.08)
    start = {parked: T_park, mover: _pose(_top_down(fingers_x), [ends[0], g.y(mover, y_mover), z])}
    goal = {parked: T_park, mover: _pose(_top_down(fingers_x), [ends[1], g.y(mover, y_mover), z])}
    return start, goal, (parked,)


def _draw_handover_meet(g, a, b, rng):
    from lgp_binpick.transforms import grasp_rotation

    lo, hi = g.xrange[a]
    start = _crossing_poses(g, a, b, rng)
    x, z, gap = rng.uniform(lo, hi), rng.uniform(0.20, 0.30), rng.uniform(0.06, 0.10)
    goal = {}
    for k in (a, b):
        R = grasp_rotation([0.0, -g.side[k], 0.0], np.pi / 2 * rng.choice([-1.0, 1.0]))  # facing the partner
        goal[k] = _pose(R, [x, g.cy + g.side[k] * gap / 2, z])
    return start, goal, ()


_DRAW: dict[str, Callable] = {"crossing": _draw_crossing, "swap": _draw_swap, "reach_around": _draw_reach_around,
                              "narrow": _draw_narrow, "handover_meet": _draw_handover_meet}


def _ik(workcell: Workcell, k: int, T: np.ndarray, seed, rng) -> np.ndarray | None:
    from lgp_binpick.kinematics import IKConfig, solve_grasp_ik

    r = solve_grasp_ik(workcell, k, T, seed, IKConfig(restarts=4), rng)
    return r.q if r.success else None


def draw_scenario(workcell: Workcell, family: str, rng: np.random.Generator, checker=None, index: int = 0,
                  max_draws: int = 2000) -> MotionScenario:
    """One problem of ``family`` (see the module docstring), drawn from ``rng``.

    Raises:
        UnknownNameError: an unknown family (lists the valid ones).
        InvalidInputError: a cell whose arms do not pair up, or no valid draw within ``max_draws``.
    """
    if family not in _DRAW:
        raise UnknownNameError("scenario family", family, FAMILIES)
    checker = CollisionChecker(workcell) if checker is None else checker
    g = _Geometry(workcell)
    draws = 0
    while draws < max_draws:
        # pair by pair, each drawn until it is valid with the pairs before it (the others at home); a pair
        # that does not fit in PAIR_DRAWS draws has all of them drawn again
        q_start, q_goal = workcell.q_home.copy(), workcell.q_home.copy()
        parked_all: list[int] = []
        complete = True
        for a, b in g.pairs:
            fitted = False
            for _ in range(PAIR_DRAWS):
                if draws >= max_draws:
                    break
                draws += 1
                drawn = _draw_pair(workcell, g, family, a, b, rng, q_start, q_goal)
                if drawn is not None and all(checker.is_valid(q) and checker.exact_min_distance(q).distance >= MIN_END_CLEARANCE
                                             for q in drawn[:2]):
                    q_start, q_goal = drawn[0], drawn[1]
                    parked_all += drawn[2]
                    fitted = True
                    break
            if not fitted:
                complete = False
                break
        if complete:
            moving = tuple(k for k in range(workcell.n_arms) if k not in parked_all)
            straight = checker.motion_valid(q_start, q_goal, STRAIGHT_RESOLUTION, check_ends=False)
            return MotionScenario(family, index, q_start, q_goal, moving, bool(straight), draws)
    raise InvalidInputError(f"no valid {family!r} scenario on cell {workcell.name} in {max_draws} draws")


def _draw_pair(workcell, g, family, a, b, rng, q_start, q_goal):
    """Start and goal with one more pair drawn (copies), and the pair's parked arms; None if an IK fails."""
    start, goal, parked = _DRAW[family](g, a, b, rng)
    q_start, q_goal = q_start.copy(), q_goal.copy()
    for k in (a, b):
        sl = workcell.arm_slice(k)
        if start is not None:
            q = _ik(workcell, k, start[k], None, rng)
            if q is None:
                return None
            q_start[sl] = q
        q = q_start[sl] if k in parked else _ik(workcell, k, goal[k], q_start[sl], rng)
        if q is None:
            return None
        q_goal[sl] = q
    return q_start, q_goal, list(parked)


def scenarios(workcell: Workcell, family: str, n: int, seed: int = 0, checker=None) -> list[MotionScenario]:
    """``n`` problems of ``family``, the ``i``-th drawn from ``np.random.default_rng([seed, i])`` (so a
    problem does not depend on how many come before it)."""
    if n < 1:
        raise InvalidInputError(f"the number of scenarios must be >= 1, got {n}")
    checker = CollisionChecker(workcell) if checker is None else checker
    return [draw_scenario(workcell, family, np.random.default_rng([int(seed), i]), checker, i) for i in range(n)]


def straight_valid_rate(problems: list[MotionScenario]) -> float:
    """Share of the problems whose straight joint line is collision-free."""
    return float(np.mean([p.straight_valid for p in problems])) if problems else float("nan")
