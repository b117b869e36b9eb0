"""A motion-only problem on a cell file with obstacles: the joint-to-joint skeleton optimised through a TCP
via-point passes it (Pinocchio forward kinematics, outside CasADi), reaches the goal joints and is
collision-free on the exact meshes; the optimiser's sphere model covers the obstacles."""

from __future__ import annotations

import numpy as np
import pytest

from lgp_binpick import CollisionChecker, TrajectoryOptimizer, Workcell, joint_to_joint
from lgp_binpick.kinematics import solve_ik
from lgp_binpick.motion.spheres import fit_sphere_model


def point_in_capsules(pts: np.ndarray, caps) -> np.ndarray:
    """Whether each point (N, 3) [m] lies within some capsule (distance to its segment <= its radius)."""
    inside = np.zeros(len(pts), bool)
    for c in caps:
        d = c.p1 - c.p0
        t = np.clip((pts - c.p0) @ d / max(float(d @ d), 1e-12), 0.0, 1.0)
        inside |= np.linalg.norm(pts - (c.p0 + t[:, None] * d), axis=1) <= c.radius + 1e-12
    return inside


@pytest.fixture(scope="module")
def post():
    w = Workcell.load("panda_post")
    return w, CollisionChecker(w), TrajectoryOptimizer(w)


def _state(w, xyz):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = np.diag([1.0, -1.0, -1.0]), xyz
    r = solve_ik(w, 0, T, w.arms[0].home, rng=np.random.default_rng(0))
    assert r.success
    return r.q


def test_the_sphere_model_covers_every_obstacle(post):
    """Points sampled inside each obstacle (a box and a cylinder, at their poses) lie inside its capsules."""
    w = post[0]
    sm = fit_sphere_model(w)
    rng = np.random.default_rng(0)
    for ob in w.spec.obstacles:
        caps = [c for c in sm.capsules if c.name.startswith(f"obstacle_{ob.name}_")]
        assert caps
        T = ob.T_world_obstacle
        if ob.shape == "box":
            local = (rng.uniform(-0.5, 0.5, (500, 3))) * np.asarray(ob.size)
        else:
            r, h = ob.size
            a, rho = rng.uniform(0, 2 * np.pi, 500), r * np.sqrt(rng.uniform(0, 1, 500))
            local = np.column_stack([rho * np.cos(a), rho * np.sin(a), rng.uniform(-h / 2, h / 2, 500)])
        pts = local @ T[:3, :3].T + T[:3, 3]
        assert point_in_capsules(pts, caps).all(), ob.name


@pytest.mark.parametrize("via", [(0.32, 0.0, 0.35), (0.3, 0.1, 0.45)])
def test_the_optimised_motion_passes_its_via_point_and_misses_the_obstacles(post, via):
    w, checker, opt = post
    start, goal = _state(w, (0.5, -0.25, 0.2)), _state(w, (0.5, 0.25, 0.2))
    assert not checker.motion_valid(start, goal, 0.02)  # the straight motion hits the post
    sk = joint_to_joint(w, start, goal, (0,), tcp_waypoints=[via])
    res = opt.solve(sk)
    assert res.success, res.message
    knot = dict((n, b) for n, _, b in res.phase_knots)["move0"]
    tcp = w.tcp_pose(w.compose(res.path.q[knot], (0,)), 0).translation
    assert np.linalg.norm(tcp - np.asarray(via)) <= 1e-3
    assert np.abs(res.path.q[0] - start).max() <= 1e-6 and np.abs(res.path.q[-1] - goal).max() <= 1e-3
    lo, hi = w.lower[:7], w.upper[:7]
    assert np.all(res.path.q >= lo - 1e-6) and np.all(res.path.q <= hi + 1e-6)
    assert checker.path_valid(np.array([w.compose(q, (0,)) for q in res.path.q]), 0.005)
