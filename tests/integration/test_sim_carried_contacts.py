"""Contacts of a carried object in MuJoCo (``carried_object``, :class:`~lgp_binpick.sim.executor.Contact`).

A scripted two-arm round on ``panda_dual``: arm 0 picks a screwdriver and lifts it; in the transfer arm 1 (no
grasp) brings its hand to the screwdriver's end, or to a point 0.3 m further along the same line. MuJoCo
decides whether they touch; the executor must report the touch as a ``carried_object`` contact of the
object's body and arm 1's hand, apart from the arms' collisions, and nothing when the hand stays away.
"""

from __future__ import annotations

import numpy as np
import pytest

import lgp_binpick.sim  # noqa: F401  (sets MUJOCO_GL before mujoco's renderer is used)
from lgp_binpick.kinematics import IKConfig, solve_ik
from lgp_binpick.objects import STANDINS
from lgp_binpick.sim.executor import Executor
from lgp_binpick.sim.settle import single_object_problem
from lgp_binpick.sim.simple_plan import choose_grasp, hold, quintic, simple_pick_round
from lgp_binpick.types import MotionSegment, RoundPlan


def _round(dual, reach: float):
    """Arm 0 picks and lifts the screwdriver; in the transfer arm 1's TCP goes ``reach`` [m] from arm 0's TCP
    along the object's long axis (towards arm 1) and 4 cm lower, its hand turned as arm 0's. Returns the
    round's result."""
    p = single_object_problem(dual.spec, "screwdriver", dict(STANDINS), 0)
    ex = Executor.from_problem(p)
    g, w = choose_grasp(ex.scene, p.grasps())
    plan = simple_pick_round(dual, {0: g}, widths={0: w}).plan
    home1 = dual.q_home[7:]
    segs = []
    for s in plan.segments[: [x.phase for x in plan.segments].index("transfer")]:
        q0, q1 = np.r_[s.trajectory.q[0], home1], np.r_[s.trajectory.q[-1], home1]
        traj = hold(q0, s.trajectory.duration, (0, 1)) if s.phase == "grasp" else quintic(
            q0, q1, s.trajectory.duration, 30, (0, 1))
        segs.append(MotionSegment(s.phase, traj, (s.gripper[0], None) if s.gripper else ()))
    q_lift = segs[-1].trajectory.q[-1][:7]
    axis = ex.scene.object_pose(0)[:3, 0]  # the stand-in's x: its longest axis (0.216 m)
    axis = axis if axis[1] > 0 else -axis  # towards arm 1 (at y = +0.5)
    T = dual.tcp_pose(dual.compose(q_lift, [0]), 0).homogeneous.copy()
    T[:3, 3] += reach * axis + np.array([0.0, 0.0, -0.04])
    ik = solve_ik(dual, 1, T, home1, IKConfig(restarts=5), np.random.default_rng(0))
    assert ik.success
    q_meet = np.r_[q_lift, ik.q]
    segs += [MotionSegment("transfer", quintic(np.r_[q_lift, home1], q_meet, 2.0, 30, (0, 1))),
             MotionSegment("place", hold(q_meet, 0.5, (0, 1)))]
    return ex.execute(RoundPlan(plan.action, tuple(segs)))


@pytest.mark.parametrize("reach, touches", [(0.13, True), (0.43, False)])
def test_a_carried_object_driven_into_another_arm_is_a_carried_object_contact(dual, reach, touches):
    res = _round(dual, reach)
    assert res.arms[0].lifted and res.arms[0].lost_phase is None  # carried all the way
    assert not res.collisions  # the arms themselves never touch
    if not touches:
        assert res.carried_contacts == ()
        return
    assert res.carried_contacts
    for c in res.carried_contacts:
        assert c.kind == "carried_object" and c.phase == "transfer"
        assert {c.body1.split("/")[0], c.body2.split("/")[0]} == {"o0", "a1"}
        assert 0 < c.t_start <= c.t_end and c.max_depth > 0


def test_a_delivered_pick_has_no_carried_object_contact(dual):
    """Arm 0's pick of the same screwdriver into its own tray: picked, no contact of any kind (the tray and
    the fingers that carry it are not counted)."""
    p = single_object_problem(dual.spec, "screwdriver", dict(STANDINS), 0)
    ex = Executor.from_problem(p)
    g, w = choose_grasp(ex.scene, p.grasps())
    res = ex.execute(simple_pick_round(dual, {0: g}, widths={0: w}).plan)
    assert res.arms[0].success
    assert res.collisions == () and res.carried_contacts == ()
