"""The optimisation stage of the loop: sampled segments refined by the CasADi optimiser, checked, never worse."""

from __future__ import annotations

import numpy as np
import pytest

from lgp_binpick.errors import InvalidInputError, UnknownNameError
from lgp_binpick.loop.config import (
    ExecutionConfig,
    MotionConfig,
    PerceptionConfig,
    PipelineConfig,
    TaskConfig,
)
from lgp_binpick.loop.pipeline import Pipeline
from lgp_binpick.motion.checkers import planning_checker
from lgp_binpick.motion.linear import LinearRoundPlanner, min_jerk_segment
from lgp_binpick.motion.optimising_planner import (
    OptimiseStageConfig,
    OptimisingRoundPlanner,
    is_straight,
    segment_skeleton,
)
from lgp_binpick.problem_sizes import load_sized_problem
from lgp_binpick.task import ActionSpace, ActionSpaceConfig
from lgp_binpick.task.actions import grasp_opening
from lgp_binpick.types import Grasp, JointTrajectory
from lgp_binpick.workcell import Workcell

#: a hand-made two-arm round: a0 grasps at the bin centre, a1 on a0's side of the centre line, higher up; the
#: straight approach of both arms from home and the straight transfer to the drop zones collide (arm-arm)
GRASPS = ((0.489, 0.016, 0.048, 0.664), (0.304, -0.012, 0.082, 0.511))


@pytest.fixture(scope="module")
def cell():
    w = Workcell.load("panda_dual")
    chk = planning_checker(w, 0.01)
    from lgp_binpick.motion.sampling import SamplingPlanner

    lin = LinearRoundPlanner(w, chk, sampler=SamplingPlanner(w, chk))
    opt = OptimisingRoundPlanner(w, chk, lin)
    builds = opt.warm_up()
    grasps = [Grasp(g[:3], g[3], 0.04) for g in GRASPS]
    space = ActionSpace.build(w, chk, grasps, ActionSpaceConfig())
    choice = next(
        (c0, c1) for c0 in space.candidates[0] for c1 in space.candidates[1] if space.feasible([c0, c1])
    )
    return w, chk, opt, builds, space, space.action(choice)


def _states(traj: JointTrajectory, dt: float = 0.005) -> np.ndarray:
    t = np.arange(0.0, traj.duration, dt)
    return traj.sample(np.append(t, traj.duration))[0]


def test_optimised_round_keeps_the_ends_is_collision_free_within_limits_and_not_slower(cell):
    w, chk, opt, builds, space, action = cell
    assert set(builds) == {(0,), (1,), (0, 1)} and all(v > 0 for v in builds.values())
    res = opt.plan(action, space)
    assert res.success, res.status
    sampled, plan = opt.last_sampled, res.plan
    arms = plan.arms
    assert arms == (0, 1)
    bent = [i for i, s in enumerate(sampled.segments) if not is_straight(s.trajectory)]
    assert bent, "the hand-made case must need the sampling planner"
    for i in bent:  # the independent truth: the straight motion between the segment's ends collides
        s = sampled.segments[i].trajectory
        for k, c in zip(arms, space.choice_of(action), strict=True):
            w.set_gripper(k, grasp_opening(w, c.grasp))
        assert not chk.motion_valid(w.compose(s.q[0], arms), w.compose(s.q[-1], arms), 0.05)
    t = res.timings_ms
    assert t["segments_optimised"] + t["segments_fallback"] == len(bent)
    assert (
        t["segments_optimised"] >= 1 and t["optimise"] > 0 and t["optimise_build"] == 0.0
    )  # built in warm_up
    assert [s.phase for s in plan.segments] == [s.phase for s in sampled.segments]
    vmax, amax = (
        opt.speed * w.velocity_limit[w.arm_indices(arms)],
        opt.speed * w.acceleration_limit[w.arm_indices(arms)],
    )
    try:
        for k, c in zip(arms, space.choice_of(action), strict=True):
            w.set_gripper(k, grasp_opening(w, c.grasp))
        for a, b in zip(sampled.segments, plan.segments, strict=True):
            np.testing.assert_allclose(b.trajectory.q[0], a.trajectory.q[0], atol=1e-6)
            np.testing.assert_allclose(b.trajectory.q[-1], a.trajectory.q[-1], atol=1e-6)
            assert b.gripper == a.gripper
            assert b.trajectory.duration <= a.trajectory.duration + 1e-9
            if b is a:
                continue
            tr = b.trajectory
            assert np.max(np.abs(tr.qd[[0, -1]])) < 1e-3  # rest to rest, as the neighbours expect
            assert np.max(np.abs(tr.qd) / vmax) <= 1.02 and np.max(np.abs(tr.qdd) / amax) <= 1.02
            # exact meshes, arm-arm margin: every state of the executed trajectory, 5 ms apart
            assert all(chk.is_valid(w.compose(x, arms)) for x in _states(tr))
    finally:
        for k in arms:
            w.set_gripper(k, w.spec.gripper.max_opening)
    saved = sampled.duration - plan.duration
    assert saved > 0 and t["exec_saved_s"] == pytest.approx(saved, abs=1e-9)
    assert len(opt.outcomes) >= len(bent) and opt.stats["segments"] >= len(bent)


def test_segment_skeleton_pins_both_ends_of_every_arm(cell):
    w, _, _, _, _, action = cell
    q0, q1 = np.zeros(14), np.full(14, 0.1)
    sk = segment_skeleton(action, w, q0, q1, (0, 1))
    assert sk.moving_phases == ("move",)
    assert [(c.arm, c.where) for c in sk.constraints] == [(0, "start"), (0, "end"), (1, "start"), (1, "end")]
    np.testing.assert_array_equal(sk.constraint("round0/a1/move_end").target, q1[7:])


def test_is_straight_tells_min_jerk_segments_from_bent_paths():
    v, a = np.ones(7), np.ones(7)
    s = min_jerk_segment(np.zeros(7), np.linspace(0.1, 0.7, 7), v, a, arms=(0,))
    assert is_straight(s)
    q = s.q.copy()
    q[len(q) // 2, 3] += 0.01
    assert not is_straight(JointTrajectory((0,), s.t, q, s.qd, s.qdd))


def test_bad_configuration_is_refused():
    with pytest.raises(InvalidInputError, match="max_ratio"):
        OptimiseStageConfig(max_ratio=0.0)
    with pytest.raises(UnknownNameError, match="optimised"):
        PipelineConfig(motion=MotionConfig(planner="optimized-typo"))


def test_pipeline_with_the_optimised_planner_runs_an_episode():
    p = load_sized_problem("centred", 1, n_objects=3)
    pipe = Pipeline(
        p,
        PipelineConfig(perception=PerceptionConfig(grasps="oracle"), task=TaskConfig(policy="distance"), motion=MotionConfig(planner="optimised"), execution=ExecutionConfig(executor="kinematic"), max_rounds=3),
        seed=1,
    )
    assert isinstance(pipe.planner.__self__, OptimisingRoundPlanner)
    rec = pipe.run()
    d = rec.to_dict()
    assert d["planner"] == "optimised" and d["rounds"] >= 1 and d["picked"] >= 1
    assert d["picked"] + len(pipe.world.object_poses()) == 3
    for r in rec.executed:
        st = r.motion_stages_ms
        assert {"ik", "check", "sample", "retime", "optimise", "segments_optimised", "exec_saved_s"} <= set(
            st
        )
        assert st["optimise_build"] == 0.0 and st["exec_saved_s"] >= 0.0
