"""Putting a lifted object back, in MuJoCo (``PipelineConfig.execution.lift_check``; docs/cells.md, "Objects
that ride along").

A knife lies on a banana (or across a large clamp) on ``panda_dual``'s bin floor, outside the pads of a grasp
of the object under it. Arm 0 picks that object: without the check, the knife rides along into the tray. With
it, :meth:`~lgp_binpick.sim.executor.Executor.lifted_along` names the knife when the lift ends, the rest of the
round becomes :func:`~lgp_binpick.motion.put_back.put_back_plan`, and both objects end in the bin, without a
contact that MuJoCo counts, the arm back where the round began. A lone banana is never put back.
"""

from __future__ import annotations

import numpy as np
import pytest

import lgp_binpick.sim  # noqa: F401  (sets MUJOCO_GL before mujoco's renderer is used)
from lgp_binpick import PipelineConfig
from lgp_binpick.loop.pipeline import Pipeline
from lgp_binpick.motion.put_back import put_back_plan
from lgp_binpick.objects import STANDINS
from lgp_binpick.problem import ObjectInstance, Problem
from lgp_binpick.sim.executor import Executor, ObjectFate
from lgp_binpick.sim.settle import settle
from lgp_binpick.sim.simple_plan import choose_grasp, simple_pick_round
from lgp_binpick.transforms import rot_z
from lgp_binpick.types import PICK_PHASES

RISE, SPEED = 0.05, 0.2  # LiftCheckConfig's defaults [m], [m/s]


def _stack(dual, bottom: str, top: str | None, dx: float, yaw: float) -> Problem:
    """``bottom`` lying along x at the bin's centre, ``top`` (if any) on it, ``dx`` along x, turned ``yaw``; settled."""
    b, table = dual.spec.bin, dual.spec.table_top
    hb = STANDINS[bottom].half_height()
    T1 = np.eye(4)
    T1[:3, 3] = [b.center[0], b.center[1], table + hb + 0.002]
    objs = [ObjectInstance(bottom, T1, 0)]
    if top is not None:
        T2 = np.eye(4)
        T2[:3, :3] = rot_z(yaw)
        T2[:3, 3] = [b.center[0] + dx, b.center[1], table + 2 * hb + STANDINS[top].half_height() + 0.004]
        objs.append(ObjectInstance(top, T2, 1))
    return settle(Problem("stack", dual.spec, tuple(objs), dict(STANDINS))).problem


def _pick(dual, p: Problem, check: bool):
    """Arm 0's pick of object 0; with ``check``, put back where anything rose along. Returns the result, what the
    check saw when the lift ended, and the arm's state before and after."""
    ex = Executor.from_problem(p)
    g, w = choose_grasp(ex.scene, [g for g in p.grasps() if g.object_id == 0])
    plan = simple_pick_round(dual, {0: g}, widths={0: w}).plan
    assert tuple(s.phase for s in plan.segments) == PICK_PHASES
    seen = {}

    def revise(i):
        if i == PICK_PHASES.index("transfer"):
            seen["along"] = ex.lifted_along(RISE, SPEED)
            if check and seen["along"]:
                return put_back_plan(plan, dual.acceleration_limit[:7])
        return None

    q0 = ex.scene.arm_q((0,)).copy()
    res = ex.execute(plan, revise=revise)
    return res, seen["along"], q0, ex.scene.arm_q((0,))


@pytest.mark.parametrize("bottom, dx, yaw", [("banana", 0.095, 0.0), ("large_clamp", 0.05, np.pi / 2)])
def test_a_knife_lifted_along_is_put_back_with_its_carrier(dual, bottom, dx, yaw):
    p = _stack(dual, bottom, "knife", dx, yaw)
    res, along, _, _ = _pick(dual, p, check=False)
    assert along == {0: (1,)}
    assert res.fates[1] is ObjectFate.PICKED  # the knife rode into the tray: what the check is for

    res, along, q0, q1 = _pick(dual, p, check=True)
    assert along == {0: (1,)}
    assert res.fates == {0: ObjectFate.IN_BIN, 1: ObjectFate.IN_BIN}
    assert res.arms[0].lifted and not res.arms[0].success
    assert res.collisions == () and res.carried_contacts == ()  # the put-down on the table is no collision
    np.testing.assert_allclose(q1, q0, atol=0.02)  # back where the round began


def test_a_lone_object_is_not_put_back(dual):
    res, along, _, _ = _pick(dual, _stack(dual, "banana", None, 0.0, 0.0), check=True)
    assert along == {}
    assert res.success and res.fates[0] is ObjectFate.PICKED


def test_the_loop_records_a_put_back_round_and_does_not_retry_its_grasp(dual):
    """The loop on the clamp with a knife across it (oracle grasps, the round planner): the first round lifts
    the knife along, is put back and recorded so; the next round's grasp is another."""
    p = _stack(dual, "large_clamp", "knife", 0.05, np.pi / 2)
    cfg = PipelineConfig().with_overrides({"perception.grasps": "oracle", "execution.lift_check.enabled": True})
    pipe = Pipeline(p, cfg, 0)
    start = pipe.arm_state.copy()
    first = pipe.step(0)
    assert first.status == "executed" and first.arms == (0,)
    assert first.lifted_along == ((1,),) and first.failure == ("put_back",) and first.picked == ()
    assert first.success == (False,) and first.lifted == (True,)
    np.testing.assert_allclose(pipe.arm_state, start, atol=1e-9)  # the put-back ends where the round began
    second = pipe.step(1)
    assert second.status == "executed"
    gap = np.linalg.norm(np.subtract(second.poses[0][:2], first.poses[0][:2]))
    assert gap > cfg.task.failed_radius  # the grasp that lifted the knife along is not proposed again


def test_a_round_put_back_is_not_an_idle_round(dual):
    """With ``max_idle_rounds = 1`` any round without a pick ends the episode, but the put-back does not: the
    loop goes on to the next round."""
    p = _stack(dual, "large_clamp", "knife", 0.05, np.pi / 2)
    cfg = PipelineConfig().with_overrides({"perception.grasps": "oracle", "execution.lift_check.enabled": True,
                                           "max_idle_rounds": 1})
    rec = Pipeline(p, cfg, 0).run()
    assert rec.rounds_detail[0].lifted_along == ((1,),) and rec.rounds_detail[0].picked == ()
    assert len(rec.rounds_detail) >= 2
