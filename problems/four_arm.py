"""``four_arm``: the paper's four-arm scenario on ``panda_quad``: four objects, each of which at least three of
the four robots can grasp (an IK- and collision-checked top-down grasp), and each of which some arm can grasp
where placed and once settled as the loop's task level decides it (:mod:`lgp_binpick.graspable`; the others are
drawn again from the seed).

Layouts: ``quadrants`` (default) draws one object around the centre of each quarter of the bin (standard
deviation ``spread``), so that four hands fit over the bin at once, as with the paper's objects spread on the
table; ``centre`` draws all four around the bin centre (a harder, crowded variant where four simultaneous
grasp configurations mostly collide).
"""

import numpy as np

from lgp_binpick.errors import ProblemError
from lgp_binpick.graspable import ungraspable
from lgp_binpick.kinematics import reachable_arms
from lgp_binpick.problem import Problem, make_bin_problem, register
from lgp_binpick.workcell import Workcell


def _reach_count(workcell, checker, problem, obj) -> int:
    best = 0
    spec = problem.spec(obj)
    for g in spec.grasps(obj.T_world_object, spacing=0.03, object_id=obj.id):
        best = max(best, len(reachable_arms(workcell, g, checker)))
        if best >= 3:
            break
    return best


@register("four_arm")
def four_arm(seed: int = 0, cell="panda_quad", objects_dir=None, n_objects: int = 4, min_arms: int = 3,
             spread: float | None = None, layout: str = "quadrants") -> Problem:
    """Four objects, one per bin quarter (``layout="quadrants"``, spread 0.03 m) or around the centre
    (``layout="centre"``, spread 0.04 m); ``spread`` is the standard deviation of the positions [m]."""
    if layout not in ("quadrants", "centre"):
        raise ProblemError(f"four_arm: unknown layout {layout!r}; valid: quadrants, centre")
    workcell = Workcell.load(cell)
    if workcell.n_arms < min_arms:
        raise ProblemError(f"four_arm needs a cell with at least {min_arms} arms; {workcell.name} has {workcell.n_arms}")
    checker = workcell.collision_checker()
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
                             centers_xy=centers, redraw=ungraspable)
        if all(_reach_count(workcell, checker, p, o) >= min_arms for o in p.objects):
            return Problem("four_arm", p.cell, p.objects, p.library, "four_arm", seed, p.objects_dir)
    raise ProblemError(f"four_arm: no placement with every object reachable by {min_arms} arms found for seed {seed}")
