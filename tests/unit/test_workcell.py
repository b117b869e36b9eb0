"""The composite workcell against independent models: the Panda's published DH parameters and the plain URDF."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from lgp_binpick import assets
from lgp_binpick.errors import InvalidInputError, JointLimitError, UnknownNameError
from lgp_binpick.workcell import Workcell

# Franka Emika Panda, modified (Craig) DH parameters from Franka's documentation: (a [m], d [m], alpha [rad])
PANDA_MDH = [
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -math.pi / 2),
    (0.0, 0.316, math.pi / 2),
    (0.0825, 0.0, math.pi / 2),
    (-0.0825, 0.384, -math.pi / 2),
    (0.0, 0.0, math.pi / 2),
    (0.088, 0.0, math.pi / 2),
]
FLANGE_D = 0.107  # flange along joint 7's axis [m]
HAND_YAW = -math.pi / 4  # hand mounted at -45 deg about the flange axis
TCP_D = 0.1034  # TCP (between the fingertips) along the hand's z axis [m]


def _mdh(a, d, alpha, theta) -> np.ndarray:
    ca, sa, ct, st = math.cos(alpha), math.sin(alpha), math.cos(theta), math.sin(theta)
    return np.array([[ct, -st, 0, a], [st * ca, ct * ca, -sa, -d * sa], [st * sa, ct * sa, ca, d * ca], [0, 0, 0, 1]])


def dh_tcp(q7, T_world_base: np.ndarray) -> np.ndarray:
    """T_world_tcp of one Panda from the published DH table, independent of Pinocchio and the URDF."""
    T = T_world_base.copy()
    for (a, d, alpha), th in zip(PANDA_MDH, q7, strict=True):
        T = T @ _mdh(a, d, alpha, th)
    T = T @ _mdh(0.0, FLANGE_D, 0.0, HAND_YAW)
    T = T @ _mdh(0.0, TCP_D, 0.0, 0.0)
    return T


@pytest.mark.parametrize("cell", ["dual", "quad"])
def test_tcp_forward_kinematics_matches_published_dh(cell, request, rng):
    w: Workcell = request.getfixturevalue(cell)
    for _ in range(25):
        q = w.random_configuration(rng)
        for a in w.arms:
            T = w.tcp_pose(q, a.index).homogeneous
            T_dh = dh_tcp(q[a.q_slice], a.T_world_base.homogeneous)
            assert np.allclose(T, T_dh, atol=1e-9), (a.name, T - T_dh)
            assert np.allclose(w.tcp_poses(q)[a.index].homogeneous, T_dh, atol=1e-9)


def test_tcp_matches_pinocchio_frames_of_the_plain_urdf(quad, rng):
    """Each arm of the composite model = the unmodified URDF model (fingers unlocked) placed at its base."""
    m = pin.buildModelFromUrdf(str(assets.urdf_path()))
    d = m.createData()
    fid = m.getFrameId("panda_hand_tcp")
    for _ in range(20):
        q = quad.random_configuration(rng)
        for a in quad.arms:
            q1 = np.concatenate([q[a.q_slice], [0.02, 0.02]]) if m.nq == 9 else q[a.q_slice]
            pin.framesForwardKinematics(m, d, q1)
            expected = a.T_world_base * d.oMf[fid]
            assert np.allclose(quad.tcp_pose(q, a.index).homogeneous, expected.homogeneous, atol=1e-10)


def test_structure_names_and_index_groups(dual, quad):
    for w, n in ((dual, 2), (quad, 4)):
        assert w.n_arms == n and w.nq == 7 * n
        assert np.array_equal(w.arm_indices(range(n)), np.arange(w.nq))
        for a in w.arms:
            assert a.q_slice == slice(7 * a.index, 7 * a.index + 7)
            assert all(j.startswith(a.name + "/") for j in a.joint_names)
        for go in w.geom_model.geometryObjects:
            assert go.name.split("/")[0] in [a.name for a in w.arms] + ["env"]
    assert np.array_equal(quad.arm_indices([2, 0]), np.r_[14:21, 0:7])
    q_sub = np.full(14, 0.1)
    q = quad.compose(q_sub, [3, 1])
    assert np.allclose(q[21:28], 0.1) and np.allclose(q[7:14], 0.1)
    assert np.allclose(q[0:7], quad.q_home[0:7]) and np.allclose(q[14:21], quad.q_home[14:21])
    with pytest.raises(UnknownNameError, match="a0"):
        dual.arm(5)
    assert dual.arm("a1").index == 1


def test_collision_pairs_follow_the_srdf(dual):
    from lgp_binpick.workcell import _srdf_disabled_pairs

    disabled = {frozenset(p) for p in _srdf_disabled_pairs(assets.srdf_path())}
    assert disabled
    per_arm = [sum(1 for g in range(dual.geom_model.ngeoms) if dual.geometry_arm(g) == k) for k in range(2)]
    n_arm_arm = 0
    pairs = set()
    for cp in dual.geom_model.collisionPairs:
        i, j = cp.first, cp.second
        ai, aj = dual.geometry_arm(i), dual.geometry_arm(j)
        li, lj = dual.geometry_link(i), dual.geometry_link(j)
        pairs.add(frozenset((dual.geom_model.geometryObjects[i].name, dual.geom_model.geometryObjects[j].name)))
        assert not (ai is None and aj is None)
        if ai is not None and ai == aj:
            assert frozenset((li, lj)) not in disabled and li != lj
        if ai is not None and aj is not None and ai != aj:
            n_arm_arm += 1
        if {li, lj} == {"panda_link0", "table"}:
            pytest.fail("a base stands on the table: base-table pairs must be filtered")
    assert n_arm_arm == per_arm[0] * per_arm[1]  # every arm-arm pair is kept
    # each arm geometry against each bin wall is kept
    assert frozenset(("a0/panda_hand_0", "env/wall_xneg")) in pairs
    assert frozenset(("a1/panda_link7_0", "env/table")) in pairs


def _finger_world_positions(w: Workcell, q, arm: int) -> dict[str, np.ndarray]:
    w.forward(q)
    out = {}
    for gid, go in enumerate(w.geom_model.geometryObjects):
        if go.name.startswith(w.arms[arm].name + "/") and "finger" in go.name:
            out[go.name] = w.geom_data.oMg[gid].translation.copy()
    return out


def test_set_gripper_moves_the_fingers_like_the_urdf_finger_joints(rng):
    """Finger geometries at opening o == the plain URDF model's finger geometries with both joints at o/2."""
    w = Workcell.load("panda_dual")  # own copy: this test changes the gripper
    m = pin.buildModelFromUrdf(str(assets.urdf_path()))
    g = pin.buildGeomFromUrdf(m, str(assets.urdf_path()), pin.GeometryType.COLLISION, package_dirs=[str(assets.erd_share_dir())])
    d, gd = m.createData(), pin.GeometryData(g)
    q = w.random_configuration(rng)
    a = w.arms[1]
    hand_y = None
    ref = None
    for opening in (0.0, 0.03, 0.08):
        w.set_gripper(1, opening)
        assert w.gripper_opening(1) == pytest.approx(opening)
        pos = _finger_world_positions(w, q, 1)
        pin.framesForwardKinematics(m, d, np.concatenate([q[a.q_slice], [opening / 2, opening / 2]]))
        pin.updateGeometryPlacements(m, d, g, gd)
        for gid, go in enumerate(g.geometryObjects):
            if "finger" in go.name:
                expected = (a.T_world_base * gd.oMg[gid]).translation
                assert np.allclose(pos[f"{a.name}/{go.name}"], expected, atol=1e-9), (opening, go.name)
        hand_y = w.tcp_pose(q, 1).rotation[:, 1]
        if ref is None:
            ref = pos
        else:  # each finger slid opening/2 along the hand's y axis, in opposite directions
            for name, p in pos.items():
                sign = 1.0 if "leftfinger" in name else -1.0
                assert np.allclose(p - ref[name], sign * opening / 2 * hand_y, atol=1e-9)
    # arm 0 untouched
    assert w.gripper_opening(0) == pytest.approx(w.spec.gripper.max_opening)
    for bad in (-0.01, 0.09, float("nan")):
        with pytest.raises(InvalidInputError, match="gripper opening of arm a0"):
            w.set_gripper(0, bad)
    # open_grippers: every arm back at the largest opening (0.08 m), arm 1's fingers where the URDF put them above
    assert opening == w.spec.gripper.max_opening
    w.set_gripper(0, 0.01)
    w.set_gripper(1, 0.0)
    w.open_grippers()
    assert [w.gripper_opening(k) for k in range(w.n_arms)] == pytest.approx([w.spec.gripper.max_opening] * w.n_arms)
    for name, p in _finger_world_positions(w, q, 1).items():
        assert np.allclose(p, pos[name], atol=1e-9)


def test_bad_configurations_raise(dual):
    q = dual.q_home.copy()
    q[3] = 0.5  # joint 4 upper limit is -0.0698
    with pytest.raises(JointLimitError, match=r"a0/panda_joint4.*outside"):
        dual.check_limits(q)
    q = dual.q_home.copy()
    q[9] = np.nan
    with pytest.raises(InvalidInputError, match="a1/panda_joint3"):
        dual.check_q(q)
    with pytest.raises(InvalidInputError, match="13 entries; expected 14"):
        dual.check_q(np.zeros(13))
    assert np.all(dual.acceleration_limit > 0) and dual.jerk_limit.shape == (14,)
    assert np.all(dual.lower < dual.upper) and np.allclose(dual.velocity_limit[:4], 2.175)
