"""Generated problems are solvable: every object a built-in problem spawns is graspable by some arm of the
cell it was made for, where it was placed (the kinematic world's state) and once the MuJoCo world has settled
the bin, as round 0 of the loop decides it on a bin holding only that object (the loop's oracle proposals and
action space, not :mod:`lgp_binpick.graspable`'s verdict that the generators draw again by)."""

from __future__ import annotations

import numpy as np
import pytest

from lgp_binpick.motion.checkers import planning_checker
from lgp_binpick.problem import load_problem
from lgp_binpick.sim.settle import settle
from lgp_binpick.workcell import Workcell

SEEDS = range(50)
#: the seeds in parts, so that the suite's workers (pytest -n) share them
PARTS = 2


@pytest.mark.parametrize("part", range(PARTS))
@pytest.mark.parametrize("name", ["centred", "excentred", "four_arm"])
def test_every_spawned_object_is_graspable_where_placed_and_once_settled(name, part, loop_arms):
    workcell = Workcell.load(load_problem(name, 0).cell)
    checker = planning_checker(workcell)
    ungraspable, outside = [], []
    for seed in SEEDS[part::PARTS]:
        placed = load_problem(name, seed)
        res = settle(placed)  # as the MuJoCo world settles it
        if seed < 3:  # the settled state the generator judged is the one the world starts from
            again = settle(placed).problem
            assert all(np.array_equal(a.T_world_object, b.T_world_object) for a, b in zip(again.objects, res.problem.objects, strict=True))
        outside += [(seed, o.id) for o, inside in zip(placed.objects, res.inside, strict=True) if not inside]
        for state, p in (("placed", placed), ("settled", res.problem)):
            for o in p.objects:
                if not loop_arms(p.with_poses([o.T_world_object], ids=[o.id]), workcell, checker, first=True):
                    ungraspable.append((seed, state, o.id, o.kind))
    assert not outside
    assert not ungraspable
