"""Prioritised planning in configuration-time space: the composite motion never collides at any time.

The truth is the collision checker on the *composite* configuration of all arms, sampled densely in time
from the returned trajectory (``JointTrajectory.sample``), independently of how the planner checked it.
"""

from __future__ import annotations

import numpy as np
import pytest

from lgp_binpick.collision import CollisionChecker
from lgp_binpick.errors import CollisionError, InvalidInputError, JointLimitError
from lgp_binpick.motion.pick import choose_joint_grasp
from lgp_binpick.motion.prioritized import PrioritizedConfig, PrioritizedPlanner
from lgp_binpick.motion.sampling import PlanStatus
from lgp_binpick.problem import make_bin_problem
from lgp_binpick.workcell import Workcell


@pytest.fixture(scope="module")
def dual():
    w = Workcell.load("panda_dual")
    return w, CollisionChecker(w)


def _crossing_query(w, checker, seed: int):
    """Two-arm start/goal, both valid, whose straight composite motion collides."""
    rng = np.random.default_rng(seed)
    arms = (0, 1)
    for _ in range(5000):
        a, b = w.random_configuration(rng, arms), w.random_configuration(rng, arms)
        qa, qb = w.compose(a, arms), w.compose(b, arms)
        if checker.is_valid(qa) and checker.is_valid(qb) and not checker.motion_valid(qa, qb, 0.02):
            return a, b
    raise AssertionError("no query")


def _check_trajectory(w, checker, r, arms, start, goal, max_speed):
    traj = r.trajectory
    assert traj.arms == tuple(arms)
    np.testing.assert_allclose(traj.q[0], start, atol=1e-12)
    np.testing.assert_allclose(traj.q[-1], goal, atol=1e-12)
    idx = w.arm_indices(arms)
    assert np.all(traj.q >= w.lower[idx] - 1e-9) and np.all(traj.q <= w.upper[idx] + 1e-9)
    # every arm respects the nominal speed between samples (piecewise-linear timing)
    dq = np.abs(np.diff(traj.q, axis=0)) / np.diff(traj.t)[:, None] if len(traj.t) > 1 else np.zeros((0, 1))
    assert np.all(dq <= max_speed * (1 + 1e-6))
    # dense time samples of the composite motion are all collision-free
    t = np.linspace(0.0, traj.duration, 600)
    q, _ = traj.sample(t)
    for x in q:
        assert checker.is_valid(w.compose(x, arms))
    for ti, x in zip(traj.t, traj.q, strict=True):
        np.testing.assert_allclose(traj.sample(ti)[0], x, atol=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_prioritized_two_arms_never_collide(dual, seed):
    w, checker = dual
    start, goal = _crossing_query(w, checker, seed)
    cfg = PrioritizedConfig(seed=seed, max_speed=1.0)
    r = PrioritizedPlanner(w, checker).plan(start, goal, (0, 1), config=cfg)
    assert r.success and r.status is PlanStatus.EXACT, r.message
    _check_trajectory(w, checker, r, (0, 1), start, goal, cfg.max_speed)
    assert len(r.paths) == 2 and len(r.arm_times) == 2 and r.failed_arm is None
    for times in r.arm_times:
        assert np.all(np.diff(times) > 0)


def test_prioritized_priority_order_three_arms_quad():
    """Three of the four arms go from home to the pre-grasps of a feasible joint grasp, arm a2 first."""
    w = Workcell.load("panda_quad")
    checker = CollisionChecker(w)
    arms = (2, 0, 3)
    for seed in range(20):
        problem = make_bin_problem("t", w.spec, seed=seed, n_objects=10, spread=0.15)
        found = choose_joint_grasp(w, problem.grasps(spacing=0.03), arms, checker, np.random.default_rng(seed))
        if found is not None:
            break
    assert found is not None
    goal = np.concatenate([found[1][k].q_pregrasp for k in arms])
    start = w.q_home[w.arm_indices(arms)]
    r = PrioritizedPlanner(w, checker).plan(start, goal, arms, config=PrioritizedConfig(seed=0))
    assert r.success, r.message
    _check_trajectory(w, checker, r, arms, start, goal, 1.0)


def test_prioritized_deterministic(dual):
    w, checker = dual
    start, goal = _crossing_query(w, checker, 1)
    p = PrioritizedPlanner(w, checker)
    cfg = PrioritizedConfig(seed=4)
    r1, r2 = p.plan(start, goal, (0, 1), config=cfg), p.plan(start, goal, (0, 1), config=cfg)
    assert r1.success and r2.success
    np.testing.assert_array_equal(r1.trajectory.q, r2.trajectory.q)
    np.testing.assert_array_equal(r1.trajectory.t, r2.trajectory.t)


def test_prioritized_bad_inputs_and_timeout(dual):
    w, checker = dual
    p = PrioritizedPlanner(w, checker)
    home = w.q_home[w.arm_indices((0, 1))]
    with pytest.raises(InvalidInputError):
        p.plan(home[:7], home, (0, 1))
    bad = home.copy()
    bad[12] = 9.0
    with pytest.raises(JointLimitError, match="a1/panda_joint6"):
        p.plan(home, bad, (0, 1))
    coll = home.copy()
    coll[1], coll[3] = 1.7, -0.2
    with pytest.raises(CollisionError):
        p.plan(coll, home, (0, 1))
    with pytest.raises(InvalidInputError):
        PrioritizedConfig(max_speed=0.0)
    start, goal = _crossing_query(w, checker, 0)
    r = p.plan(start, goal, (0, 1), config=PrioritizedConfig(max_checks=20))
    assert not r.success and r.trajectory is None and r.status is PlanStatus.BUDGET and not r.capped
    with pytest.raises(InvalidInputError, match="max_checks"):
        PrioritizedConfig(max_checks=0)


def test_prioritized_budget_not_clock_decides(dual):
    """The budget counts checks: with a checker slowed by 0.2 ms per state (real Coal, every check slower)
    the same query and seed give the same trajectory and the same count; a 0.1 ms wall-clock cap stops
    the query early and marks it capped."""
    from test_motion_sampling import SlowChecker

    w, checker = dual
    start, goal = _crossing_query(w, checker, 1)
    cfg = PrioritizedConfig(seed=4)
    fast = PrioritizedPlanner(w, checker).plan(start, goal, (0, 1), config=cfg)
    slow = PrioritizedPlanner(w, SlowChecker(w, 2e-4)).plan(start, goal, (0, 1), config=cfg)
    assert fast.success and slow.success and not fast.capped and not slow.capped
    assert slow.checks == fast.checks and slow.time_total > fast.time_total
    np.testing.assert_array_equal(slow.trajectory.q, fast.trajectory.q)
    np.testing.assert_array_equal(slow.trajectory.t, fast.trajectory.t)
    start, goal = _crossing_query(w, checker, 0)
    r = PrioritizedPlanner(w, checker).plan(start, goal, (0, 1), config=PrioritizedConfig(time_limit=1e-4, seed=4))
    assert r.capped and (r.success or r.status is PlanStatus.BUDGET)
