"""Contracts of the OMPL sampling planner on the real workcell (real Pinocchio, Coal and OMPL).

The truths are independent of the planner: every returned path is re-walked here with the collision
checker at the planner's resolution, its ends compared with the query, its waypoints with the joint limits.
The queries are made hard on purpose (the straight motion is in collision) so that OMPL really searches.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import pytest

from lgp_binpick.collision import CollisionChecker
from lgp_binpick.errors import CollisionError, InvalidInputError, JointLimitError, UnknownNameError
from lgp_binpick.motion.sampling import ALGORITHMS, PlannerConfig, PlanStatus, SamplingPlanner
from lgp_binpick.types import JointPath
from lgp_binpick.workcell import Workcell

RES = 0.02


@pytest.fixture(scope="module")
def dual():
    w = Workcell.load("panda_dual")
    return w, CollisionChecker(w)


def _hard_query(w, checker, arms, seed: int):
    """A valid start/goal pair of ``arms`` whose straight motion collides (found by seeded rejection)."""
    rng = np.random.default_rng(seed)
    for _ in range(5000):
        a = w.random_configuration(rng, arms)
        b = w.random_configuration(rng, arms)
        qa, qb = w.compose(a, arms), w.compose(b, arms)
        if checker.is_valid(qa) and checker.is_valid(qb) and not checker.motion_valid(qa, qb, RES):
            return a, b
    raise AssertionError("no hard query found")


def _walk_ok(w, checker, path: JointPath, arms, start, goal, q_rest=None):
    q_rest = w.q_home if q_rest is None else q_rest
    assert path.arms == tuple(arms)
    np.testing.assert_allclose(path.q[0], start, atol=1e-12)
    np.testing.assert_allclose(path.q[-1], goal, atol=1e-12)
    idx = w.arm_indices(arms)
    assert np.all(path.q >= w.lower[idx] - 1e-9) and np.all(path.q <= w.upper[idx] + 1e-9)
    # independent re-walk: every state at most RES apart on every joint, each checked
    for a, b in zip(path.q[:-1], path.q[1:], strict=True):
        n = max(1, int(np.ceil(np.max(np.abs(b - a)) / RES)))
        for s in np.linspace(0.0, 1.0, n + 1):
            assert checker.is_valid(w.compose(a + s * (b - a), arms, q_rest))


@pytest.mark.parametrize("algorithm", ["RRTConnect", "BITstar", "AORRTC"])
def test_paths_are_valid_and_reach_the_query(dual, algorithm):
    w, checker = dual
    start, goal = _hard_query(w, checker, (0,), seed=1)
    planner = SamplingPlanner(w, checker)
    r = planner.plan(start, goal, (0,), config=PlannerConfig(algorithm=algorithm, seed=3))
    assert r.success and r.status is PlanStatus.EXACT, r.message
    assert r.algorithm == algorithm and 0 < r.time_first <= r.time_total and r.checks > 0 and not r.capped
    assert 0 < r.checks_first <= r.checks and r.improvements[0][1] == r.time_first
    _walk_ok(w, checker, r.path, (0,), start, goal)
    _walk_ok(w, checker, r.path_raw, (0,), start, goal)
    assert r.length <= r.length_raw + 1e-9
    assert r.length >= np.linalg.norm(goal - start) - 1e-9  # no path is shorter than the straight line


def test_two_arms_composite_with_third_fixed():
    w = Workcell.load("panda_quad")
    checker = CollisionChecker(w)
    arms = (1, 0)  # any order of any subset
    start, goal = _hard_query(w, checker, arms, seed=2)
    rng = np.random.default_rng(5)
    q_rest = w.q_home.copy()
    q_rest[w.arm_slice(2)] += rng.uniform(-0.2, 0.2, 7)  # the fixed arms need not be at home
    assert checker.is_valid(w.compose(start, arms, q_rest)) and checker.is_valid(w.compose(goal, arms, q_rest))
    r = SamplingPlanner(w, checker).plan(start, goal, arms, q_rest, PlannerConfig(seed=1))
    assert r.success, r.message
    _walk_ok(w, checker, r.path, arms, start, goal, q_rest)


def test_straight_motion_is_returned_when_valid(dual):
    w, checker = dual
    start = w.q_home[w.arm_indices((0, 1))]
    goal = start + 0.05
    r = SamplingPlanner(w, checker).plan(start, goal, (0, 1))
    assert r.status is PlanStatus.STRAIGHT and len(r.path) == 2
    _walk_ok(w, checker, r.path, (0, 1), start, goal)
    s = SamplingPlanner(w, checker).plan_straight(start, goal, (0, 1))
    assert s.status is PlanStatus.STRAIGHT
    a, b = _hard_query(w, checker, (0,), seed=1)
    assert SamplingPlanner(w, checker).plan_straight(a, b, (0,)).status is PlanStatus.NOT_STRAIGHT


@pytest.mark.parametrize("algorithm", ["RRTConnect", "BITstar"])
def test_same_seed_same_path(dual, algorithm):
    w, checker = dual
    start, goal = _hard_query(w, checker, (0,), seed=4)
    planner = SamplingPlanner(w, checker)
    cfg = PlannerConfig(algorithm=algorithm, seed=11)
    r1 = planner.plan(start, goal, (0,), config=cfg)
    planner.plan(start, goal, (0,), config=replace(cfg, seed=12))  # another query in between
    r2 = planner.plan(start, goal, (0,), config=cfg)
    assert r1.success and r2.success
    np.testing.assert_array_equal(r1.path_raw.q, r2.path_raw.q)
    np.testing.assert_array_equal(r1.path.q, r2.path.q)


def test_simplification_off_returns_raw(dual):
    w, checker = dual
    start, goal = _hard_query(w, checker, (0,), seed=1)
    r = SamplingPlanner(w, checker).plan(start, goal, (0,), config=PlannerConfig(simplify=False, seed=2))
    assert r.success and r.time_simplify == 0.0
    np.testing.assert_array_equal(r.path.q, r.path_raw.q)


def test_a_coarser_search_returns_paths_valid_at_the_resolution(dual):
    """PlannerConfig.search_resolution: the search and its shortcuts check coarser steps, but every path
    returned walks clean at the 0.02 rad resolution (re-walked here state by state), also when the search's
    steps are so coarse that its paths cut through obstacles and the query is simplified or searched again
    at the resolution; over the queries the coarse search checks fewer states than the fine one."""
    w, checker = dual
    planner = SamplingPlanner(w, checker)
    checks = {None: 0, 0.05: 0, 0.5: 0}
    redone = 0
    for seed in range(6):
        arms = (0,) if seed % 2 == 0 else (0, 1)
        start, goal = _hard_query(w, checker, arms, seed=20 + seed)
        for sr in checks:
            r = planner.plan(start, goal, arms, config=PlannerConfig(seed=seed, search_resolution=sr, resolution=RES))
            assert r.success, (seed, sr, r.status, r.message)
            assert 0 < r.checks_first <= r.checks and 0 < r.time_first <= r.time_total  # searched again: from the query's start
            _walk_ok(w, checker, r.path, arms, start, goal)
            if sr is None:  # with a coarser search the raw path is the search's, checked at its steps
                _walk_ok(w, checker, r.path_raw, arms, start, goal)
            checks[sr] += r.checks
            redone += "again" in r.message
    assert checks[0.05] < checks[None], checks
    assert redone >= 1  # at 0.5 rad some search passed what 0.02 rad does not
    with pytest.raises(InvalidInputError, match="search_resolution"):
        PlannerConfig(search_resolution=0.0)


def test_a_spent_budget_is_a_failed_result(dual):
    w, checker = dual
    # a two-arm query whose straight motion collides cannot be solved in the 50 checks OMPL is given
    start, goal = _hard_query(w, checker, (0, 1), seed=6)
    r = SamplingPlanner(w, checker).plan(start, goal, (0, 1), config=PlannerConfig(algorithm="RRTstar", max_checks=50, seed=0))
    assert not r.success and r.status is PlanStatus.BUDGET and r.path is None and r.path_raw is None
    assert r.time_first == float("inf") and r.length == float("inf") and not r.capped
    assert r.improvements == () and r.checks_first is None
    # the budget stops the search between iterations: it is overshot by at most one iteration's checks
    assert 50 <= r.checks < 50 + 200 and "budget of 50 checks" in r.message


def test_bad_inputs_raise_with_names(dual):
    w, checker = dual
    p = SamplingPlanner(w, checker)
    home = w.q_home[w.arm_slice(1)]
    with pytest.raises(InvalidInputError, match="14"):
        p.plan(home, home, (0, 1))  # wrong size
    bad = home.copy()
    bad[3] = 5.0
    with pytest.raises(JointLimitError, match=r"a1/panda_joint4.*arm a1"):
        p.plan(home, bad, (1,))
    with pytest.raises(UnknownNameError, match="arm"):
        p.plan(home, home, (7,))
    with pytest.raises(InvalidInputError):
        p.plan(np.concatenate([home, home]), np.concatenate([home, home]), (1, 1))
    # arm 0 folded into the table
    q = w.q_home[w.arm_slice(0)].copy()
    q[1] = 1.7
    q[3] = -0.2
    assert not checker.is_valid(w.compose(q, (0,)))
    with pytest.raises(CollisionError, match="goal of arms a0 is in collision: .*a0/"):
        p.plan(w.q_home[w.arm_slice(0)], q, (0,))
    with pytest.raises(UnknownNameError, match="planner"):
        PlannerConfig(algorithm="FMT*")
    with pytest.raises(InvalidInputError):
        PlannerConfig(time_limit=0.0)
    for bad in (0, -5, 2.5):
        with pytest.raises(InvalidInputError, match="max_checks"):
            PlannerConfig(max_checks=bad)


def test_every_algorithm_solves_an_easy_query(dual):
    w, checker = dual
    start = w.q_home[w.arm_slice(0)]
    goal = start.copy()
    goal[0] += 1.0
    goal[3] += 0.4
    p = SamplingPlanner(w, checker)
    for a in ALGORITHMS:
        r = p.plan(start, goal, (0,), config=PlannerConfig(algorithm=a, try_straight=False, seed=1))
        assert r.success, (a, r.status, r.message)
        _walk_ok(w, checker, r.path, (0,), start, goal)


class SlowChecker(CollisionChecker):
    """The library's collision checker (real Coal), made slower: every state check first sleeps ``delay`` [s]."""

    def __init__(self, workcell, delay: float):
        super().__init__(workcell)
        self.delay = delay

    def is_valid(self, q) -> bool:
        time.sleep(self.delay)
        return super().is_valid(q)


def _signature(r) -> tuple:
    """What a query decided: its status, paths, budget count and anytime record without the times."""
    return (r.status, r.checks, None if r.path is None else r.path.q.tobytes(), None if r.path_raw is None else r.path_raw.q.tobytes(),
            tuple((c, cost) for c, _, cost in r.improvements))


@pytest.mark.parametrize("algorithm, stop_on_first", [("RRTConnect", True), ("BITstar", False)])
def test_a_slow_checker_gives_the_same_paths(dual, algorithm, stop_on_first):
    """The budget counts checks, not seconds: with every check 0.2 ms slower (a query takes several times
    as long) the same query and seed give the same paths, the same count and the same improvements; BIT*
    searching on after its first solution is stopped by the budget, where a time limit would cut it
    elsewhere."""
    w, checker = dual
    start, goal = _hard_query(w, checker, (0,), seed=4)
    cfg = PlannerConfig(algorithm=algorithm, seed=11, stop_on_first=stop_on_first, max_checks=3000)
    fast = SamplingPlanner(w, checker).plan(start, goal, (0,), config=cfg)
    slow = SamplingPlanner(w, SlowChecker(w, 2e-4)).plan(start, goal, (0,), config=cfg)
    assert fast.success and not fast.capped and not slow.capped
    assert slow.time_total > fast.time_total + 1e-4 * slow.checks  # it really was slower
    assert _signature(slow) == _signature(fast)
    if not stop_on_first:
        assert fast.checks >= cfg.max_checks  # searched until the budget, not until a solution


_SUBPROCESS = """
import hashlib, sys, time
sys.path.insert(0, {tests!r})
from test_motion_sampling import SlowChecker, _hard_query, _signature
from lgp_binpick.motion.sampling import PlannerConfig, SamplingPlanner
from lgp_binpick.collision import CollisionChecker
from lgp_binpick.workcell import Workcell
w = Workcell.load("panda_dual")
start, goal = _hard_query(w, CollisionChecker(w), (0, 1), seed=6)
checker = SlowChecker(w, {delay}) if {delay} else CollisionChecker(w)
r = SamplingPlanner(w, checker).plan(start, goal, (0, 1), config=PlannerConfig(algorithm="BITstar", seed=2, max_checks=4000))
print(r.status.value, r.capped, hashlib.sha256(repr(_signature(r)).encode()).hexdigest())
"""


def test_the_same_query_in_processes_with_other_threads_and_speeds(dual):
    """A two-arm BIT* query in two fresh processes, one with one OpenMP/BLAS thread, the other with two
    and a checker slowed by 0.1 ms per state: the same status and the same decision signature."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    out = []
    for threads, delay in (("1", 0.0), ("2", 1e-4)):
        env = {**os.environ, "OMP_NUM_THREADS": threads, "OPENBLAS_NUM_THREADS": threads, "MKL_NUM_THREADS": threads}
        code = _SUBPROCESS.format(tests=str(Path(__file__).parent), delay=delay)
        p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300, check=True)
        out.append(p.stdout.strip().splitlines()[-1])
    assert out[0] == out[1], out
    assert out[0].split()[1] == "False"


def test_a_tiny_wall_clock_cap_marks_the_result_capped(dual):
    w, checker = dual
    start, goal = _hard_query(w, checker, (0, 1), seed=6)
    p = SamplingPlanner(w, checker)
    # the search: stopped by a 0.1 ms cap long before its budget; a failed result, marked
    r = p.plan(start, goal, (0, 1), config=PlannerConfig(algorithm="RRTstar", time_limit=1e-4, seed=0))
    assert not r.success and r.status is PlanStatus.BUDGET and r.capped and "cap" in r.message
    assert r.checks < PlannerConfig().max_checks
    # the simplification: capped at once, the path still valid and returned, marked
    start, goal = _hard_query(w, checker, (0,), seed=1)
    r = p.plan(start, goal, (0,), config=PlannerConfig(seed=3, simplify_time=1e-9))
    assert r.success and r.capped
    _walk_ok(w, checker, r.path, (0,), start, goal)
    assert not p.plan(start, goal, (0,), config=PlannerConfig(seed=3)).capped


@pytest.mark.parametrize("algorithm", ["BITstar", "AORRTC"])
def test_anytime_planners_report_each_improving_solution(dual, algorithm):
    """With ``stop_on_first=False`` BIT* and AORRTC improve their first solution on this single-arm query:
    every improvement is recorded with its check count, time and cost, the costs fall, the first is
    ``time_first`` (not the end of the search), and the last is the returned raw path's length, measured
    here on the path itself."""
    w, checker = dual
    start, goal = _hard_query(w, checker, (0,), seed=1)
    r = SamplingPlanner(w, checker).plan(start, goal, (0,), config=PlannerConfig(
        algorithm=algorithm, seed=3, stop_on_first=False, max_checks=20_000))
    assert r.success and r.status is PlanStatus.EXACT and not r.capped
    imp = r.improvements
    assert len(imp) >= 2, imp
    checks, times, costs = (np.array(x) for x in zip(*imp, strict=True))
    assert np.all(np.diff(checks) > 0) and np.all(np.diff(times) > 0) and np.all(np.diff(costs) < 0)
    assert r.checks_first == checks[0] < r.checks and r.time_first == times[0] < times[-1] <= r.time_total
    assert costs[-1] == pytest.approx(np.sum(np.linalg.norm(np.diff(r.path_raw.q, axis=0), axis=1)), rel=1e-9)
    assert costs[-1] >= np.linalg.norm(goal - start) - 1e-9
