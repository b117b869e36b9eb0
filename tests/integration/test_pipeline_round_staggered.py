"""The round planner on staggered (two-wave) rounds of the four-arm cell: optimised as one NLP over the
linear plan's steps, checked independently on the exact meshes, or a fallback with its reason."""

from __future__ import annotations

import numpy as np

from lgp_binpick.loop.config import ExecutionConfig, MotionConfig, PerceptionConfig, PipelineConfig
from lgp_binpick.loop.pipeline import Pipeline
from lgp_binpick.motion.checkers import planning_checker
from lgp_binpick.motion.round_optimizer import MOVING_PHASES, RoundSchedule
from lgp_binpick.motion.round_planner import FALLBACK_REASONS
from lgp_binpick.problem_catalog import load_sized_problem
from lgp_binpick.task.actions import grasp_opening


def test_staggered_rounds_are_optimised_collision_free_and_still_outside_their_phases():
    """First rounds of ``four_arm`` bins 1 and 2 with ``stagger`` (oracle grasps, kinematic executor): every
    staggered round is the optimised one or a fallback with exactly one reason; an optimised one keeps the
    linear plan's steps and delays, is continuous from step to step, has each arm still before its own
    approach, is collision-free on a fresh exact-mesh checker at 5 ms steps (fingers at the grasp
    openings), and ends with the last wave parked over its drop zones; at least one is optimised."""
    n_opt = 0
    for seed in (1, 2):
        prob = load_sized_problem("four_arm", seed, "panda_quad", None, None)
        cfg = PipelineConfig(perception=PerceptionConfig(grasps="oracle"), motion=MotionConfig(planner="round"),
                             execution=ExecutionConfig("kinematic"), max_rounds=1).with_overrides(
            {"task.action_space.stagger": True})
        pipe = Pipeline(prob, cfg, seed * 1000)
        rec = pipe.run()
        w = pipe.workcell
        chk = planning_checker(w, cfg.motion.arm_margin, cfg.motion.wall_margin)
        for r, plan in zip(rec.executed, pipe.plans, strict=True):
            if not (plan.delays and any(plan.delays)):
                continue
            m = r.motion_stages_ms
            reasons = [x for x in FALLBACK_REASONS if m.get(f"round_fallback_{x}")]
            assert (m["round_optimised"] == 1.0 and not reasons) or (m["round_optimised"] == 0.0 and len(reasons) == 1)
            if m["round_optimised"] != 1.0:
                continue
            n_opt += 1
            sch = RoundSchedule(plan.delays)
            assert len(plan.segments) == sch.n_steps
            assert [s.phase for s in plan.segments] == [sch.name(t) for t in range(sch.n_steps)]
            for a, b in zip(plan.segments, plan.segments[1:], strict=False):
                assert np.allclose(a.trajectory.q[-1], b.trajectory.q[0], atol=1e-9)
            for k in plan.arms:
                w.set_gripper(k, grasp_opening(w, plan.action.grasps[k]))
            for t, s in enumerate(plan.segments):
                q_s = s.trajectory.q
                for j, d in enumerate(sch.delays):
                    if t < d:  # waiting at home for its wave
                        assert np.allclose(q_s[:, 7 * j:7 * j + 7], w.arm(plan.arms[j]).home, atol=1e-6), (seed, t, j)
                if not any(p in MOVING_PHASES for p in sch.phases(t)):
                    continue
                ts = np.append(np.arange(0.0, s.trajectory.duration, 0.005), s.trajectory.duration)
                for q in s.trajectory.sample(ts)[0]:
                    assert chk.is_valid(w.compose(q, plan.arms)), (seed, t, s.phase)
            w.open_grippers()
            end = plan.segments[-1].trajectory.q[-1]
            transfer = plan.segments[max(sch.delays) + 4].trajectory.q[-1]
            for j, d in enumerate(sch.delays):
                c = slice(7 * j, 7 * j + 7)
                target = transfer[c] if d == max(sch.delays) else w.arm(plan.arms[j]).home
                assert np.allclose(end[c], target, atol=1e-6), (seed, j)
        assert rec.collisions == 0
    assert n_opt >= 1
