"""Symbolic kinematics (CasADi, built from the Pinocchio model) against Pinocchio itself."""

from __future__ import annotations

import casadi as cs
import numpy as np
import pinocchio as pin
import pytest

from lgp_binpick.motion.casadi_kinematics import SymbolicKinematics


@pytest.fixture(scope="module")
def kin(dual):
    return SymbolicKinematics(dual)


def test_tcp_equals_pinocchio_on_random_states(dual, kin, rng):
    for arm in range(dual.n_arms):
        f = kin.function("tcp", arm)
        for _ in range(25):
            q = dual.random_configuration(rng)
            R, p = f(q[dual.arm_slice(arm)])
            T = dual.tcp_pose(q, arm)
            assert np.abs(np.array(R) - T.rotation).max() < 1e-9
            assert np.abs(np.array(p).ravel() - T.translation).max() < 1e-9


def test_every_joint_and_frame_placement_equals_pinocchio(dual, kin, rng):
    q_sym = cs.SX.sym("q", dual.nq)
    oMi = kin.joint_placements(q_sym)
    f = cs.Function("all", [q_sym], [v for j in range(1, dual.model.njoints) for v in oMi[j]])
    frames = [dual.model.getFrameId(n) for n in ("a0/panda_link5", "a1/panda_hand", "a1/panda_leftfinger")]
    ff = [kin.full_function(fid) for fid in frames]
    data = dual.model.createData()
    for _ in range(10):
        q = dual.random_configuration(rng)
        pin.framesForwardKinematics(dual.model, data, q)
        out = f(q)
        for j in range(1, dual.model.njoints):
            R, p = np.array(out[2 * (j - 1)]), np.array(out[2 * (j - 1) + 1]).ravel()
            assert np.abs(R - data.oMi[j].rotation).max() < 1e-9
            assert np.abs(p - data.oMi[j].translation).max() < 1e-9
        for fid, fn in zip(frames, ff, strict=True):
            R, p = fn(q)
            assert np.abs(np.array(p).ravel() - data.oMf[fid].translation).max() < 1e-9
            assert np.abs(np.array(R) - data.oMf[fid].rotation).max() < 1e-9


def test_symbolic_tcp_jacobian_equals_pinocchio(dual, kin, rng):
    arm = 1
    q7 = cs.SX.sym("q", 7)
    _, p = kin.tcp(q7, arm)
    J = cs.Function("J", [q7], [cs.jacobian(p, q7)])
    data = dual.model.createData()
    fid = dual.arm(arm).tcp_frame_id
    for _ in range(5):
        q = dual.random_configuration(rng)
        Jp = pin.computeFrameJacobian(dual.model, data, q, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3, dual.arm_slice(arm)]
        assert np.abs(np.array(J(q[dual.arm_slice(arm)])) - Jp).max() < 1e-9
