"""TOPPRA retiming: rest at both ends, limits on a dense grid, endpoints, the collision re-check, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.motion.retime import RetimeConfig, RetimeStatus, retime, trajectory_metrics
from lgp_binpick.types import JointPath


def _polyline(dual, rng, n=5):
    """A collision-free polyline of both arms: small random detours around the straight home -> goal line."""
    from lgp_binpick.collision import CollisionChecker

    chk = CollisionChecker(dual)
    home = dual.q_home
    goal = home + np.tile([0.5, 0.3, -0.2, 0.4, 0.3, -0.3, 0.5], 2) * np.array([1] * 7 + [-1] * 7)
    s = np.linspace(0, 1, n)[:, None]
    q = (1 - s) * home + s * goal
    q[1:-1] += rng.uniform(-0.15, 0.15, (n - 2, dual.nq))
    assert chk.path_valid(q, 0.02)
    return JointPath((0, 1), q)


def test_retimed_trajectory_starts_and_ends_at_rest_and_respects_limits(dual, rng):
    path = _polyline(dual, rng)
    r = retime(dual, path)
    assert r.success, r.message
    tr = r.trajectory
    assert np.abs(tr.qd[0]).max() < 1e-6 and np.abs(tr.qd[-1]).max() < 1e-6
    np.testing.assert_allclose(tr.q[0], path.q[0], atol=1e-9)
    np.testing.assert_allclose(tr.q[-1], path.q[-1], atol=1e-9)
    # independent check on the output samples: velocities from finite differences of the positions
    v = np.diff(tr.q, axis=0) / np.diff(tr.t)[:, None]
    assert np.max(np.abs(v) / dual.velocity_limit) <= 1.02
    assert np.max(np.abs(tr.qd) / dual.velocity_limit) <= 1.02
    assert np.max(np.abs(tr.qdd) / dual.acceleration_limit) <= 1.02
    assert r.worst_overshoot <= 0.02
    # it is time-optimal-ish: some joint reaches (nearly) a limit
    assert max(r.worst_velocity_ratio, r.worst_acceleration_ratio) > 0.9
    m = trajectory_metrics(dual, tr)
    assert m["duration_s"] == pytest.approx(tr.duration)
    assert m["joint_length_rad"] >= path.length * 0.9


def test_rest_waypoints_stop_the_motion(dual, rng):
    path = _polyline(dual, rng)
    r = retime(dual, path, rest=[2], phases=[("a", 0), ("b", 2)])
    assert r.success, r.message
    tr = r.trajectory
    i = int(np.argmin(np.linalg.norm(tr.q - path.q[2], axis=1)))
    assert np.linalg.norm(tr.q[i] - path.q[2]) < 1e-6
    assert np.abs(tr.qd[i]).max() < 1e-6
    assert tr.phases[1][0] == "b" and tr.phases[1][1] == pytest.approx(tr.t[i], abs=0.02)


def test_a_colliding_path_fails_with_the_pairs(dual):
    # arm 0 swings its elbow through the table: the middle waypoint is in collision
    q0 = dual.q_home.copy()
    q1 = q0.copy()
    q1[1], q1[3] = 1.6, -0.2
    path = JointPath((0, 1), np.array([q0, q1, q0 + 0.01]))
    r = retime(dual, path, config=RetimeConfig(densify_repairs=1))
    assert not r.success and r.status == RetimeStatus.COLLISION
    assert r.colliding_pairs and r.densified == 1


def test_bad_input_raises(dual, rng):
    path = _polyline(dual, rng)
    with pytest.raises(InvalidInputError):
        retime(dual, path, s=np.linspace(1, 0, len(path)))
    with pytest.raises(InvalidInputError):
        retime(dual, path, rest=[99])
    with pytest.raises(InvalidInputError):
        JointPath((0, 1), np.full((3, 14), np.nan))
    with pytest.raises(InvalidInputError):
        RetimeConfig(limit_scale=1.5)
