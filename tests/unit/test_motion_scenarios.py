"""The hard motion families: valid ends (pairwise exact check), parked arms, the straight-line verdict
against a dense pairwise sweep, seeds, bad input."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from lgp_binpick.collision import CollisionChecker
from lgp_binpick.errors import InvalidInputError, UnknownNameError
from lgp_binpick.motion.scenarios import (
    FAMILIES,
    MIN_END_CLEARANCE,
    STRAIGHT_RESOLUTION,
    draw_scenario,
    scenarios,
)


def _straight_pairwise(checker, q0, q1) -> bool:
    n = int(np.ceil(np.max(np.abs(q1 - q0)) / STRAIGHT_RESOLUTION))
    return all(checker.is_valid_pairwise(q0 + (q1 - q0) * (i / n)) for i in range(n + 1))


@pytest.mark.parametrize("family", FAMILIES)
def test_family_problems_have_valid_ends_and_an_honest_straight_verdict(dual, family):
    checker = CollisionChecker(dual)
    problems = scenarios(dual, family, 2, seed=5, checker=checker)
    for i, p in enumerate(problems):
        assert p.family == family and p.index == i and p.draws >= 1
        assert checker.is_valid_pairwise(p.q_start) and checker.is_valid_pairwise(p.q_goal)
        for q in (p.q_start, p.q_goal):  # the ends' clearance on the exact meshes, every pair (independent)
            gd = pin.GeometryData(dual.geom_model)
            pin.computeDistances(dual.model, dual.model.createData(), dual.geom_model, gd, q)
            assert min(r.min_distance for r in gd.distanceResults) >= MIN_END_CLEARANCE
        dual.check_limits(p.q_start)
        dual.check_limits(p.q_goal)
        for k in range(dual.n_arms):
            same = np.array_equal(p.q_start[dual.arm_slice(k)], p.q_goal[dual.arm_slice(k)])
            assert same == (k not in p.moving)
        assert p.straight_valid == _straight_pairwise(checker, p.q_start, p.q_goal)
        if family in ("reach_around", "narrow"):
            assert len(p.moving) == 1  # one arm parked
        else:
            assert p.moving == (0, 1)
    again = scenarios(dual, family, 2, seed=5, checker=checker)
    assert all(np.array_equal(a.q_start, b.q_start) and np.array_equal(a.q_goal, b.q_goal) for a, b in zip(problems, again, strict=True))


def test_the_swap_exchanges_the_hands(dual):
    p = scenarios(dual, "swap", 1, seed=2)[0]
    start = [dual.tcp_pose(p.q_start, k).translation for k in (0, 1)]
    goal = [dual.tcp_pose(p.q_goal, k).translation for k in (0, 1)]
    np.testing.assert_allclose(goal[0], start[1], atol=1e-4)
    np.testing.assert_allclose(goal[1], start[0], atol=1e-4)


def test_bad_family_and_cells_are_named():
    from lgp_binpick.workcell import Workcell

    with pytest.raises(UnknownNameError, match="crossing"):
        draw_scenario(Workcell.load("panda_dual"), "slalom", np.random.default_rng(0))
    with pytest.raises(InvalidInputError, match="even number of arms"):
        draw_scenario(Workcell.load("panda_single"), "swap", np.random.default_rng(0))
    with pytest.raises(InvalidInputError, match=">= 1"):
        scenarios(Workcell.load("panda_dual"), "swap", 0)
