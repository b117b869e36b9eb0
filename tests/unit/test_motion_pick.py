"""Pick motions of a joint action on the two-arm cell: phases chain up, reach the poses, never collide.

Truths: forward kinematics (Pinocchio) of the path ends against the grasp, lift and drop poses; the
collision checker on a dense re-walk of every path with the gripper opening of its phase.
"""

from __future__ import annotations

import numpy as np
import pytest

from lgp_binpick.collision import CollisionChecker
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.motion.pick import MOTION_PHASES, PickConfig, PickPlanner, choose_joint_grasp
from lgp_binpick.motion.sampling import PlannerConfig, PlanStatus
from lgp_binpick.problem import make_bin_problem
from lgp_binpick.types import JointAction
from lgp_binpick.workcell import Workcell

RES = 0.02


@pytest.fixture(scope="module")
def scene():
    w = Workcell.load("panda_dual")
    checker = CollisionChecker(w)
    problem = make_bin_problem("t", w.spec, seed=3, n_objects=10, spread=0.12)
    found = choose_joint_grasp(w, problem.grasps(spacing=0.02), (0, 1), checker, np.random.default_rng(0))
    assert found is not None
    return w, checker, found


def _rewalk(w, checker, path, arms):
    for a, b in zip(path.q[:-1], path.q[1:], strict=True):
        n = max(1, int(np.ceil(np.max(np.abs(b - a)) / RES)))
        for s in np.linspace(0, 1, n + 1):
            assert checker.is_valid(w.compose(a + s * (b - a), arms))


def test_joint_grasp_is_feasible_together(scene):
    w, checker, (action, gcs) = scene
    assert action.active_arms == (0, 1)
    assert action.grasps[0].object_id != action.grasps[1].object_id
    for key in ("q_pregrasp", "q_grasp"):
        q = w.compose(np.concatenate([getattr(gcs[k], key) for k in (0, 1)]), (0, 1))
        assert checker.is_valid(q)
    for k in (0, 1):  # the grasp configuration puts the TCP on the grasp (FK truth)
        T = w.tcp_pose(w.compose(gcs[k].q_grasp, [k]), k)
        np.testing.assert_allclose(T.translation, action.grasps[k].position, atol=1e-4)


def test_pick_round_phases(scene):
    w, checker, (action, gcs) = scene
    cfg = PickConfig(planner=PlannerConfig(seed=0))
    r = PickPlanner(w, checker, cfg).plan(action, grasp_configs=gcs)
    assert r.success, (r.failed_phase, r.message)
    assert [p for p, _ in r.paths] == list(MOTION_PHASES)
    arms = (0, 1)
    # phases chain up and start/end at home
    np.testing.assert_allclose(r.path("approach").q[0], w.q_home[w.arm_indices(arms)])
    np.testing.assert_allclose(r.path("retreat").q[-1], w.q_home[w.arm_indices(arms)])
    for (_, a), (_, b) in zip(r.paths[:-1], r.paths[1:], strict=True):
        np.testing.assert_allclose(a.q[-1], b.q[0], atol=1e-12)
    # descend and lift are straight
    for phase in ("descend", "lift"):
        assert len(r.path(phase)) == 2
        assert dict(r.results)[phase].status is PlanStatus.STRAIGHT
    lift_h = w.spec.gripper.lift_height
    z0 = w.spec.table_top + w.spec.gripper.transfer_height
    for i, k in enumerate(arms):
        qs = lambda phase, end, i=i: r.path(phase).q[end][7 * i: 7 * i + 7]  # noqa: E731
        g = action.grasps[k]
        T_grasp = w.tcp_pose(w.compose(qs("descend", -1), [k]), k)
        np.testing.assert_allclose(T_grasp.translation, g.position, atol=1e-4)
        T_lift = w.tcp_pose(w.compose(qs("lift", -1), [k]), k)
        np.testing.assert_allclose(T_lift.translation, g.position + [0, 0, lift_h], atol=1e-4)
        np.testing.assert_allclose(T_lift.rotation, T_grasp.rotation, atol=1e-4)
        T_drop = w.tcp_pose(w.compose(qs("transfer", -1), [k]), k)
        dz = w.spec.arms[k].drop_zone
        np.testing.assert_allclose(T_drop.translation, [dz.center[0], dz.center[1], z0], atol=1e-4)
    # collision-free re-walk with the gripper of each phase (closed on the object while carrying it)
    opening = {k: w.gripper_opening(k) for k in arms}
    try:
        for phase, path in r.paths:
            for k in arms:
                w.set_gripper(k, action.grasps[k].width if phase in ("lift", "transfer") else opening[k])
            _rewalk(w, checker, path, arms)
    finally:
        for k in arms:
            w.set_gripper(k, opening[k])
    assert all(w.gripper_opening(k) == opening[k] for k in arms)  # the planner restored the gripper too


def test_pick_approach_only_and_bad_action(scene):
    w, checker, (action, gcs) = scene
    r = PickPlanner(w, checker, PickConfig(include_return=False)).plan(action, grasp_configs=gcs)
    assert r.success and [p for p, _ in r.paths] == ["approach", "descend"]
    p = PickPlanner(w, checker)
    with pytest.raises(InvalidInputError):
        p.plan(JointAction((None, None)))
    with pytest.raises(InvalidInputError):
        p.plan(JointAction((action.grasps[0],)))  # one entry for two arms


def test_unreachable_grasp_is_a_failed_result(scene):
    w, checker, (action, _) = scene
    from lgp_binpick.types import Grasp

    far = Grasp(position=np.array([3.0, 0.0, 0.02]), yaw=0.0, width=0.03)
    r = PickPlanner(w, checker).plan(JointAction((action.grasps[0], far)))
    assert not r.success and r.failed_phase == "configurations" and "a1" in r.message and r.paths == ()


def test_example_02_runs(capsys):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "examples" / "02_plan_joint_motion.py"
    spec = importlib.util.spec_from_file_location("example_02", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main(["--test"]) == 0
    out = capsys.readouterr().out
    assert "RRTConnect" in out and "BITstar" in out and "exact" in out
