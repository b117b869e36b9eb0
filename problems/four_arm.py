"""``four_arm``: the paper's four-arm scenario on ``panda_quad``: four objects near the bin centre, each of
which at least three of the four robots can grasp (an IK- and collision-checked top-down grasp)."""

import numpy as np

from lgp_binpick.errors import ProblemError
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
             spread: float = 0.04) -> Problem:
    """Four objects drawn around the bin centre with standard deviation ``spread`` [m]."""
    workcell = Workcell.load(cell)
    if workcell.n_arms < min_arms:
        raise ProblemError(f"four_arm needs a cell with at least {min_arms} arms; {workcell.name} has {workcell.n_arms}")
    checker = workcell.collision_checker()
    rng = np.random.default_rng(seed)
    for _ in range(50):
        sub = int(rng.integers(1 << 31))
        p = make_bin_problem("four_arm", workcell.spec, sub, n_objects, "four_arm", spread=spread, objects_dir=objects_dir)
        if all(_reach_count(workcell, checker, p, o) >= min_arms for o in p.objects):
            return Problem("four_arm", p.cell, p.objects, p.library, "four_arm", seed, p.objects_dir)
    raise ProblemError(f"four_arm: no placement with every object reachable by {min_arms} arms found for seed {seed}")
