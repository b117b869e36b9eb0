"""The round planner's limit on sampled detours of carrying arms (``RoundStageConfig.sampled_carriers``), the
linear planner's rule applied with the stage's limit, checked against Coal directly: on ``panda_tri``, a two-arm
joint action whose straight transfer (lift -> drop configurations) collides is not planned with the default limit
of 1 (it fails at the transfer without an OMPL query), and is planned on a sampled, not straight, transfer without
a limit; the linear planner the round planner shares keeps its own rule for its other callers; an action whose
straight transfer is free gets the same round either way."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.loop.config import MotionConfig, PipelineConfig
from lgp_binpick.motion.checkers import planning_checker
from lgp_binpick.motion.linear import LinearRoundPlanner, RoundPlanStatus
from lgp_binpick.motion.optimising_planner import is_straight
from lgp_binpick.motion.round_planner import OptimisedRoundPlanner, RoundStageConfig, round_stage_config
from lgp_binpick.motion.sampling import SamplingPlanner
from lgp_binpick.task import ActionSpace
from lgp_binpick.types import Grasp
from lgp_binpick.workcell import Workcell


def test_the_limit_is_validated_and_read_from_the_loop_config():
    assert RoundStageConfig().sampled_carriers == 1
    assert round_stage_config(PipelineConfig()).sampled_carriers == 1
    cfg = PipelineConfig(motion=MotionConfig(sampled_carriers=2))
    assert round_stage_config(cfg).sampled_carriers == 2
    for bad in (-1, True, 1.5):
        with pytest.raises(InvalidInputError, match="sampled_carriers"):
            RoundStageConfig(sampled_carriers=bad)


def test_two_carrying_arms_on_a_sampled_detour_fail_at_the_transfer(straight_transfers):
    w = Workcell.load("panda_tri")
    chk = planning_checker(w)
    grasps = [Grasp((x, y, 0.03), yaw, 0.03, object_id=i) for i, (x, y, yaw) in
              enumerate(itertools.product((-0.1, 0.0, 0.1), (-0.12, 0.0, 0.12), (0.0, 1.57)))]
    sp = ActionSpace.build(w, chk, grasps)
    pairs = (cs for a, b in itertools.combinations(range(w.n_arms), 2)
             for cs in itertools.product(sp.candidates[a], sp.candidates[b]) if cs[0].object_key != cs[1].object_key)
    free, colliding = straight_transfers(w, chk, sp, pairs, valid_ends=True)
    assert free and colliding

    # one linear planner with its own rule (no limit, the second look's and the sampling planner's default),
    # shared by both round planners as the loop shares it
    linear = LinearRoundPlanner(w, chk, sampler=SamplingPlanner(w, chk))
    limited, unlimited = (OptimisedRoundPlanner(w, chk, linear, RoundStageConfig(sampled_carriers=n)) for n in (1, None))
    r = limited.plan(sp.action(colliding), sp)
    assert not r.success and r.status == RoundPlanStatus.COLLISION and r.phase == "transfer"
    # declined by the linear planner before sampling: no OMPL query, one step counted
    assert r.timings_ms["sample"] == 0.0
    assert linear.stats["sampled_carriers"] == 1
    # without a limit the sampler plans a detour for it: the linear plan's transfer is not straight
    assert unlimited.plan(sp.action(colliding), sp).success
    base = linear.plan(sp.action(colliding), sp)  # the planner's own rule, as the second look calls it
    assert base.success and base.timings_ms["sample"] > 0.0
    assert not is_straight(next(s for s in base.plan.segments if s.phase == "transfer").trajectory, 1e-6)
    assert linear.stats["sampled_carriers"] == 1
    r = linear.plan(sp.action(colliding), sp, sampled_carriers=1)
    assert not r.success and r.phase == "transfer" and linear.stats["sampled_carriers"] == 2
    a, b = (p.plan(sp.action(free), sp) for p in (limited, unlimited))
    assert a.success and b.success
    for sa, sb in zip(a.plan.segments, b.plan.segments, strict=True):
        assert sa.phase == sb.phase and np.allclose(sa.trajectory.q, sb.trajectory.q)
    assert linear.stats["sampled_carriers"] == 2
    for bad in (-1, True, 1.5):
        with pytest.raises(InvalidInputError, match="sampled_carriers"):
            linear.plan(sp.action(free), sp, sampled_carriers=bad)


def test_the_loop_gives_the_round_stage_its_limit_and_keeps_the_linear_planners_own():
    """The loop's one linear planner keeps ``motion.sampled_carriers`` as its own rule (the ``sampling`` planner's
    and the second look's: no limit by default), while the ``round`` planner that shares it plans with its stage's
    limit (1 by default, ``motion.sampled_carriers`` where set)."""
    from lgp_binpick.loop.config import ExecutionConfig, PerceptionConfig
    from lgp_binpick.loop.pipeline import Pipeline
    from lgp_binpick.problem_catalog import load_sized_problem

    prob = load_sized_problem("centred", 0, "panda_tri", None, None)

    def pipeline(**motion):
        return Pipeline(prob, PipelineConfig(perception=PerceptionConfig(grasps="oracle"), motion=MotionConfig(**motion),
                                             execution=ExecutionConfig(executor="kinematic")))

    for motion, own, stage in (({}, None, 1), ({"sampled_carriers": 2}, 2, 2)):
        pipe = pipeline(**motion)
        rp = pipe.planner.__self__
        assert isinstance(rp, OptimisedRoundPlanner) and rp.linear is pipe._linear
        assert pipe._linear.sampled_carriers == own and rp.config.sampled_carriers == stage
    pipe = pipeline(planner="sampling")
    assert pipe.planner.__self__ is pipe._linear and pipe._linear.sampled_carriers is None
