"""Inverse kinematics: round trips on poses of random configurations, limits, grasps, reachability."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lgp_binpick.collision import CollisionChecker
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.kinematics import (
    IKConfig,
    flip_yaw,
    grasp_configurations,
    reachable_arms,
    solve_grasp_ik,
    solve_ik,
)
from lgp_binpick.types import Grasp


def _axis_angle(a, b) -> float:
    return float(math.acos(np.clip(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)), -1.0, 1.0)))


def test_ik_round_trips_on_reachable_poses(dual, rng):
    """FK of random configurations -> IK -> FK: >= 99 % success, < 1e-4 m and < 1e-3 rad."""
    n, ok = 200, 0
    for i in range(n):
        k = i % 2
        T = dual.tcp_pose(dual.random_configuration(rng), k).homogeneous
        r = solve_ik(dual, k, T, rng=rng)
        lo, hi = dual.lower[dual.arms[k].q_slice], dual.upper[dual.arms[k].q_slice]
        assert np.all(r.q >= lo - 1e-12) and np.all(r.q <= hi + 1e-12)  # limits hold, also on failure
        if not r.success:
            continue
        ok += 1
        T2 = dual.tcp_pose(dual.compose(r.q, [k]), k).homogeneous
        assert np.linalg.norm(T2[:3, 3] - T[:3, 3]) < 1e-4
        assert _axis_angle(T2[:3, 2], T[:3, 2]) < 1e-3  # approach axis
        assert _axis_angle(T2[:3, 1], T[:3, 1]) < 1e-3  # yaw about it
        assert r.position_error < 1e-4 and r.rotation_error < 1e-3 and r.iterations >= 1
    assert ok / n >= 0.99, ok / n


def test_ik_of_an_unreachable_pose_is_a_failed_result_with_its_residual(dual):
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [1.5, -0.5, 0.3]  # 1.5 m in front of arm 0's base: beyond its 0.855 m reach
    r = solve_ik(dual, 0, T, config=IKConfig(restarts=2))
    assert not r.success
    assert r.position_error > 1.5 - 0.855 - 0.11 - 0.2  # at least the distance beyond reach (minus hand length)
    assert r.residual >= r.position_error > 0.3
    assert r.attempts == 3
    lo, hi = dual.lower[:7], dual.upper[:7]
    assert np.all(r.q >= lo) and np.all(r.q <= hi)


def test_the_stall_rule_gives_up_failing_attempts_early_and_keeps_the_solved_ones(dual):
    """IKConfig.stall_after on top-down poses over the bin, from home (the reachability test's case): an
    attempt is a prefix of the plain one, so every solve the rule lets succeed is the plain solve to the bit;
    it keeps at least 99 % of the plain successes, spends a quarter fewer iterations, and a pose out of
    reach fails after fewer than half the plain iterations."""
    from lgp_binpick.transforms import grasp_rotation

    plain = IKConfig(position_tol=1e-4, rotation_tol=1e-3, max_iterations=40, restarts=0)
    stall = IKConfig(position_tol=1e-4, rotation_tol=1e-3, max_iterations=40, restarts=0, stall_after=12)
    rng = np.random.default_rng(3)
    (cx, cy), (lx, ly, _) = dual.spec.bin.center, dual.spec.bin.inner_size
    solved = kept = it0 = it1 = 0
    for i in range(200):
        T = np.eye(4)
        T[:3, :3] = grasp_rotation([0, 0, -1], rng.uniform(-np.pi, np.pi))
        T[:3, 3] = (cx + rng.uniform(-lx / 2, lx / 2), cy + rng.uniform(-ly / 2, ly / 2), dual.spec.table_top + rng.uniform(0.02, 0.2))
        r0, r1 = solve_ik(dual, i % 2, T, None, plain), solve_ik(dual, i % 2, T, None, stall)
        it0, it1 = it0 + r0.iterations, it1 + r1.iterations
        assert r1.iterations <= r0.iterations
        if r1.success:
            assert r0.success and np.array_equal(r1.q, r0.q) and r1.iterations == r0.iterations
        solved, kept = solved + r0.success, kept + r1.success
    assert solved >= 100 and kept >= 0.99 * solved, (kept, solved)
    assert it1 < 0.75 * it0, (it1, it0)
    # 1.5 m in front of arm 0's base (reach 0.855 m): every attempt stalls short of it
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [1.5, -0.5, 0.3]
    with_restarts = {"restarts": 2}
    r0 = solve_ik(dual, 0, T, config=IKConfig(max_iterations=40, **with_restarts))
    r1 = solve_ik(dual, 0, T, config=IKConfig(max_iterations=40, stall_after=12, **with_restarts))
    assert not r0.success and not r1.success and r1.attempts == r0.attempts == 3
    assert r0.iterations == 3 * 40 and r1.iterations < r0.iterations / 2
    assert r1.position_error > 0.3
    for bad in ({"stall_after": 3}, {"stall_window": 0}, {"stall_ratio": 1.0}, {"stall_ratio": 0.0}):
        with pytest.raises(InvalidInputError, match="stall"):
            IKConfig(**bad)


def test_ik_rejects_nan_targets_and_bad_seeds(dual):
    T = np.eye(4)
    T[0, 3] = np.nan
    with pytest.raises(InvalidInputError, match="NaN"):
        solve_ik(dual, 0, T)
    with pytest.raises(InvalidInputError, match="IK seed of arm a1"):
        solve_ik(dual, 1, np.eye(4), q_seed=np.zeros(6))
    with pytest.raises(InvalidInputError, match="NaN"):
        Grasp([0.4, np.nan, 0.1], 0.0, 0.03)
    with pytest.raises(InvalidInputError):
        IKConfig(position_tol=-1.0)


def test_grasp_ik_is_top_down_and_uses_the_half_turn_symmetry(dual):
    g = Grasp([0.45, -0.05, 0.03], yaw=2.5, width=0.03)
    r = solve_grasp_ik(dual, 0, g.T_world_tcp())
    assert r.success
    T = dual.tcp_pose(dual.compose(r.q, [0]), 0).homogeneous
    assert np.allclose(T[:3, 3], g.position, atol=1e-4)
    assert _axis_angle(T[:3, 2], [0, 0, -1]) < 1e-3
    # the closing direction is +-(cos yaw, sin yaw, 0): a parallel jaw does not care about the sign
    assert abs(abs(T[:3, 1] @ [math.cos(2.5), math.sin(2.5), 0.0]) - 1.0) < 1e-6
    F = flip_yaw(g.T_world_tcp())
    assert np.allclose(F[:3, 1], -g.T_world_tcp()[:3, 1]) and np.allclose(F[:3, 2], g.T_world_tcp()[:3, 2])


def test_pregrasp_stands_back_along_the_approach_axis(dual):
    g = Grasp([0.42, 0.05, 0.02], yaw=0.3, width=0.03)
    gc = grasp_configurations(dual, 1, g, CollisionChecker(dual))
    assert gc.success and gc.reason == ""
    T_pre = dual.tcp_pose(dual.compose(gc.q_pregrasp, [1]), 1).homogeneous
    T_g = dual.tcp_pose(dual.compose(gc.q_grasp, [1]), 1).homogeneous
    off = dual.spec.gripper.pregrasp_offset
    assert np.allclose(T_pre[:3, 3] - T_g[:3, 3], [0, 0, off], atol=2e-4)
    # the same yaw branch for both: the final approach is a short joint motion
    assert T_pre[:3, 1] @ T_g[:3, 1] > 0.999
    assert np.max(np.abs(gc.q_pregrasp - gc.q_grasp)) < 1.0


def test_reachability(dual, quad):
    c = CollisionChecker(dual)
    centre = Grasp([0.45, 0.0, 0.02], yaw=0.0, width=0.03)
    assert sorted(reachable_arms(dual, centre, c)) == [0, 1]
    # 1.2 m in front of the bases: over the table but beyond reach
    far = Grasp([1.25, 0.0, 0.02], yaw=0.0, width=0.03)
    assert reachable_arms(dual, far, c) == {}
    # close to arm 0 and far from arm 1
    near0 = Grasp([0.35, -0.75, 0.02], yaw=0.0, width=0.03)
    assert sorted(reachable_arms(dual, near0, c)) == [0]
    # a grasp under the table top: IK may reach it, the collision check rejects it
    under = Grasp([0.45, 0.0, -0.02], yaw=0.0, width=0.03)
    gcs = [grasp_configurations(dual, k, under, c) for k in (0, 1)]
    assert all(not gc.success and gc.reason.startswith("collision") for gc in gcs)
    # the bin centre of panda_quad is reachable by all four arms
    assert sorted(reachable_arms(quad, Grasp([0.5, 0.0, 0.02], 0.7, 0.03), CollisionChecker(quad))) == [0, 1, 2, 3]
