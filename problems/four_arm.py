"""``four_arm``: the paper's four-arm scenario on ``panda_quad``: four objects, each of which at least three of
the four robots can grasp (an IK- and collision-checked top-down grasp), and each of which some arm can grasp
where placed and once settled as the loop's task level decides it (:mod:`lgp_binpick.graspable`); placements
that miss either are drawn again from the seed.

Layouts: ``quadrants`` (default) draws one object around the centre of each quarter of the bin (standard
deviation ``spread``), so that four hands fit over the bin at once, as with the paper's objects spread on the
table; ``centre`` draws all four around the bin centre (a harder, crowded variant where four simultaneous
grasp configurations mostly collide).
"""

import numpy as np

from lgp_binpick.cell import CellSpec, load_cell
from lgp_binpick.collision import CollisionChecker
from lgp_binpick.errors import ProblemError
from lgp_binpick.graspable import ungraspable
from lgp_binpick.kinematics import reachable_arms
from lgp_binpick.problem import Problem, make_bin_problem, register
from lgp_binpick.workcell import Workcell

_WORKCELLS: dict[CellSpec, tuple[Workcell, object]] = {}


def _workcell(cell) -> tuple[Workcell, object]:
    """The cell's workcell and exact collision checker (built once per cell; neither keeps state between checks)."""
    spec = cell if isinstance(cell, CellSpec) else load_cell(cell)
    if spec not in _WORKCELLS:
        w = Workcell.load(spec)
        _WORKCELLS[spec] = (w, CollisionChecker(w))
    return _WORKCELLS[spec]


def _reached_by(workcell, checker, problem, obj, min_arms: int) -> bool:
    """Whether some top-down grasp of ``obj`` (3 cm apart) is reached by ``min_arms`` arms
    (:func:`~lgp_binpick.kinematics.reachable_arms`, one arm at a time: a grasp is left as soon as it has
    ``min_arms`` arms, or too few arms left to test; each arm's verdict is its own, so the answer is the one
    of testing them all)."""
    n = workcell.n_arms
    for g in problem.spec(obj).grasps(obj.T_world_object, spacing=0.03, object_id=obj.id):
        found = 0
        for k in range(n):
            if found + (n - k) < min_arms:
                break
            found += bool(reachable_arms(workcell, g, checker, arms=[k]))
            if found >= min_arms:
                return True
    return False


@register("four_arm")
def four_arm(seed: int = 0, cell="panda_quad", objects_dir=None, n_objects: int = 4, min_arms: int = 3,
             spread: float | None = None, layout: str = "quadrants") -> Problem:
    """Four objects, one per bin quarter (``layout="quadrants"``, spread 0.03 m) or around the centre
    (``layout="centre"``, spread 0.04 m); ``spread`` is the standard deviation of the positions [m]."""
    if layout not in ("quadrants", "centre"):
        raise ProblemError(f"four_arm: unknown layout {layout!r}; valid: quadrants, centre")
    workcell, checker = _workcell(cell)
    if workcell.n_arms < min_arms:
        raise ProblemError(f"four_arm needs a cell with at least {min_arms} arms; {workcell.name} has {workcell.n_arms}")
    rng = np.random.default_rng(seed)
    lx, ly, _ = workcell.spec.bin.inner_size
    quarters = [(sx * lx / 4, sy * ly / 4) for sx in (-1, 1) for sy in (-1, 1)]
    for _ in range(50):
        sub = int(rng.integers(1 << 31))
        centers = None
        if layout == "quadrants":
            order = rng.permutation(len(quarters))
            centers = [quarters[order[i % len(quarters)]] for i in range(n_objects)]
        sd = spread if spread is not None else (0.03 if layout == "quadrants" else 0.04)
        p = make_bin_problem("four_arm", workcell.spec, sub, n_objects, "four_arm", spread=sd, objects_dir=objects_dir,
                             centers_xy=centers)
        if all(_reached_by(workcell, checker, p, o, min_arms) for o in p.objects) and not ungraspable(p):
            return Problem("four_arm", p.cell, p.objects, p.library, "four_arm", seed, p.objects_dir)
    raise ProblemError(f"four_arm: no placement with every object reachable by {min_arms} arms found for seed {seed}")
