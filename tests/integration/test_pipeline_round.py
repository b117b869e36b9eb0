"""The round planner in the loop: optimised rounds checked independently on the exact meshes, fallbacks
recorded, and MuJoCo's invariants over seeds."""

from __future__ import annotations

import numpy as np
import pytest

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.loop.config import ExecutionConfig, MotionConfig, PerceptionConfig, PipelineConfig
from lgp_binpick.loop.pipeline import Pipeline
from lgp_binpick.motion.checkers import planning_checker
from lgp_binpick.motion.linear import min_jerk_segment
from lgp_binpick.motion.round_optimizer import MOVING_PHASES, WAYPOINTS, RoundOptimizerConfig
from lgp_binpick.motion.round_planner import (
    FALLBACK_REASONS,
    OptimisedRoundPlanner,
    RoundStageConfig,
    round_waypoints,
)
from lgp_binpick.problem_catalog import load_sized_problem
from lgp_binpick.task.actions import grasp_opening


def _pipe(seed: int, **kw) -> Pipeline:
    prob = load_sized_problem("centred", seed, "panda_dual", None, None)
    cfg = PipelineConfig(perception=PerceptionConfig(grasps="oracle"), motion=MotionConfig(planner="round"),
                         execution=ExecutionConfig("kinematic"), **{"max_rounds": 3, **kw})
    return Pipeline(prob, cfg, seed * 1000)


def _flags(stages: dict) -> tuple[float, list[str]]:
    return stages.get("round_optimised", -1.0), [r for r in FALLBACK_REASONS if stages.get(f"round_fallback_{r}")]


@pytest.mark.parametrize("seed", [0, 1])
def test_optimised_rounds_are_collision_free_on_an_independent_dense_check(seed):
    """Every executed round is either the optimised one or a fallback with exactly one recorded reason; the
    optimised ones are faster than the linear plan through their waypoints and collision-free on a fresh exact-mesh checker
    at 5 ms steps (fingers at the grasp openings), continuous from segment to segment, and the record names
    the planner."""
    pipe = _pipe(seed)
    rec = pipe.run()
    assert rec.planner == "round" and rec.executed
    chk = planning_checker(pipe.workcell, pipe.config.motion.arm_margin, pipe.config.motion.wall_margin)
    w = pipe.workcell
    n_opt = 0
    state = w.q_home.copy()  # every arm where its last round ended (the idle arms stand there)
    for r, plan in zip(rec.executed, pipe.plans, strict=True):
        q_rest = state.copy()
        state[w.arm_indices(plan.arms)] = plan.segments[-1].trajectory.q[-1]
        opt, reasons = _flags(r.motion_stages_ms)
        assert (opt == 1.0 and not reasons) or (opt == 0.0 and len(reasons) == 1), r.motion_stages_ms
        if opt != 1.0:
            continue
        n_opt += 1
        # faster than the linear plan through the same waypoints (min-jerk at half the limits, 0.5 s holds)
        wps = round_waypoints(plan)
        idx = w.arm_indices(plan.arms)
        seq = [getattr(wps, n) for n in WAYPOINTS]
        linear = 1.0 + sum(min_jerk_segment(a, b, 0.5 * w.velocity_limit[idx], 0.5 * w.acceleration_limit[idx], arms=plan.arms).duration
                           for a, b in zip(seq, seq[1:], strict=False))
        assert plan.duration < 0.8 * linear
        for k in plan.arms:
            w.set_gripper(k, grasp_opening(w, plan.action.grasps[k]))
        for a, b in zip(plan.segments, plan.segments[1:], strict=False):
            assert np.allclose(a.trajectory.q[-1], b.trajectory.q[0], atol=1e-9)
        for s in plan.segments:
            if s.phase not in MOVING_PHASES:
                continue
            ts = np.append(np.arange(0.0, s.trajectory.duration, 0.005), s.trajectory.duration)
            for q in s.trajectory.sample(ts)[0]:
                assert chk.is_valid(w.compose(q, plan.arms, q_rest)), (r.index, s.phase)
        w.open_grippers()
    assert n_opt >= 1


def test_a_failing_nlp_falls_back_to_the_linear_plan_and_is_recorded():
    """IPOPT limited to one iteration really fails: every round is the linear plan, recorded as ``solver``."""
    pipe = _pipe(0, max_rounds=2)
    planner = OptimisedRoundPlanner(pipe.workcell, pipe.checker, pipe._linear,
                                    RoundStageConfig(optimizer=RoundOptimizerConfig(max_iter=1)))
    pipe.planner = planner.plan
    rec = pipe.run()
    assert rec.executed
    for r, plan in zip(rec.executed, pipe.plans, strict=True):
        opt, reasons = _flags(r.motion_stages_ms)
        assert opt == 0.0 and reasons == ["solver"]
        assert planner.last is not None and not planner.last.success
        # the linear plan: half speed, a return home (its retreat ends at home)
        assert np.allclose(plan.segments[-1].trajectory.q[-1], pipe.workcell.q_home[pipe.workcell.arm_indices(plan.arms)])
    assert planner.stats["solver"] == len(rec.executed)


@pytest.mark.parametrize("seed", [0, 1])
def test_round_planner_in_mujoco_keeps_objects_and_has_no_contacts(seed):
    """In MuJoCo with the detector: objects accounted for round by round, no arm contact, picks confirmed."""
    prob = load_sized_problem("centred", seed, "panda_dual", None, None)
    pipe = Pipeline(prob, PipelineConfig(perception=PerceptionConfig(grasps="detector"), motion=MotionConfig(planner="round"), execution=ExecutionConfig(executor="mujoco"), max_rounds=4), seed * 1000)
    rec = pipe.run()
    assert rec.executed and rec.planner == "round"
    before = rec.objects
    for r in rec.rounds_detail:
        # every object is in the bin, delivered (its arm's pick, or carried along into a zone) or elsewhere
        picked = sum(len(x.picked) for x in rec.rounds_detail[: r.index + 1])
        assert r.in_bin + picked + r.elsewhere <= rec.objects
        assert r.in_bin <= before  # nothing comes back into the bin
        before = r.in_bin
    assert rec.collisions == 0
    assert rec.picked >= 1


def test_the_same_seed_gives_the_same_record():
    """IPOPT stops on its iteration count and every choice comes from the seed: two runs, one record."""
    pa, pb = _pipe(1), _pipe(1)
    a, b = pa.run(), pb.run()
    assert a.to_dict(timings=False) == b.to_dict(timings=False)
    assert [p.duration for p in pa.plans] == [p.duration for p in pb.plans]
    for x, y in zip(pa.plans, pb.plans, strict=True):
        assert all(np.array_equal(s.trajectory.q, t.trajectory.q) for s, t in zip(x.segments, y.segments, strict=True))


def test_rounds_start_where_the_last_ended_and_the_episode_ends_at_home():
    """Each round's arms start where their last round ended (the optimised ones at their park poses, the
    drop configurations); the episode's end brings every arm home and records that return."""
    pipe = _pipe(0, max_rounds=4)
    rec = pipe.run()
    w = pipe.workcell
    state = w.q_home.copy()
    parked = 0
    for r, plan in zip(rec.executed, pipe.plans, strict=True):
        idx = w.arm_indices(plan.arms)
        assert np.allclose(plan.segments[0].trajectory.q[0], state[idx], atol=1e-9)
        state[idx] = plan.segments[-1].trajectory.q[-1]
        seg = {s.phase: s.trajectory for s in plan.segments}
        if r.motion_stages_ms.get("round_optimised") == 1.0:
            assert np.allclose(seg["retreat"].q[-1], seg["transfer"].q[-1], atol=1e-6)  # parked over the drop zone
            parked += 1
    assert parked >= 1
    assert (rec.home_s > 0.0) == (not np.array_equal(state, w.q_home))  # a return only from a park pose
    assert np.array_equal(pipe.arm_state, w.q_home)


def test_park_poses_and_home_are_out_of_the_cameras_view_and_the_grasp_is_not():
    """MuJoCo's ray-cast depth camera sees no robot geom with the arms at home or parked over their drop
    zones (the instant ``early_image`` takes the next image), and sees the arm at a grasp in the bin."""
    from lgp_binpick.loop.world import MujocoWorld
    from lgp_binpick.motion.round_planner import round_waypoints as rw
    from lgp_binpick.sim.simple_plan import simple_pick_round
    from lgp_binpick.types import Grasp

    prob = load_sized_problem("centred", 0, "panda_dual", None, None)
    world = MujocoWorld(prob, settle=False)
    w = world.executor.scene
    assert not world.arms_in_view()
    from lgp_binpick.workcell import Workcell

    wc = Workcell.load("panda_dual")
    plan = simple_pick_round(wc, {0: Grasp([0.40, -0.08, 0.04], 0.3, 0.04), 1: Grasp([0.52, 0.08, 0.04], 0.0, 0.04)}).plan
    wps = rw(plan, park=True)
    q = wc.q_home.copy()
    q[wc.arm_indices((0, 1))] = wps.end
    w.set_arm_q(q)
    assert not world.arms_in_view()
    q[wc.arm_indices((0, 1))] = wps.grasp
    w.set_arm_q(q)
    assert world.arms_in_view()


def test_overlap_changes_no_decision_and_hides_planning_in_the_execution():
    """In MuJoCo with the detector and the next image taken during the round (``early_image``): with and
    without overlap the same record fingerprint; with it, a round after an executed one hides its planning up
    to the execution time left after that image, and the rest is on the critical path."""
    prob = load_sized_problem("centred", 1, "panda_dual", None, None)
    recs = {}
    for overlap in (False, True):
        cfg = PipelineConfig(perception=PerceptionConfig(grasps="detector"), motion=MotionConfig(planner="round"),
                             execution=ExecutionConfig("mujoco", early_image=True, overlap=overlap),
                             max_rounds=2)
        recs[overlap] = Pipeline(prob, cfg, 1000).run()
    assert recs[True].fingerprint() == recs[False].fingerprint()
    off, on = recs[False].rounds_detail, recs[True].rounds_detail
    assert all(r.hidden_ms == 0.0 and r.critical_ms == pytest.approx(r.perception_ms + r.cycle_ms) for r in off)
    assert on[0].hidden_ms == 0.0  # nothing executed before the first round
    assert on[0].status == "executed" and on[1].hidden_ms > 0.0
    for r in on:
        assert r.hidden_ms <= r.perception_ms + r.cycle_ms + 1e-9
        assert r.critical_ms == pytest.approx(r.perception_ms + r.cycle_ms - r.hidden_ms, abs=1e-9)
    # the hidden time fits in what was left of the round before after its image: at most its place, retreat, settle
    assert on[1].hidden_ms <= 1e3 * on[0].exec_s
    with pytest.raises(InvalidInputError, match="early_image"):
        PipelineConfig(execution=ExecutionConfig("mujoco", overlap=True))


def test_a_round_past_a_joint_limit_is_solved_again_at_rest_at_the_via_points():
    """Centred seed 1, round 0 (oracle grasps): the NLP's round passes a via-point at speed next to a joint
    limit and overshoots it between knots (checked here at 2 ms); the planner solves it again with the arms at
    rest at the via-points and the bounds further in, and that round stays inside the limits."""
    pipe = _pipe(1, max_rounds=1)
    rec = pipe.run()
    r, plan = rec.executed[0], pipe.plans[0]
    assert r.motion_stages_ms["round_limits_retry"] == 1.0 and r.motion_stages_ms["round_optimised"] == 1.0
    w = pipe.workcell
    idx = w.arm_indices(plan.arms)

    def inside(trajs) -> bool:
        for tr in trajs:
            q = tr.sample(np.append(np.arange(0.0, tr.duration, 0.002), tr.duration))[0]
            if np.any(q < w.lower[idx] - 1e-9) or np.any(q > w.upper[idx] + 1e-9):
                return False
        return True

    seg = {s.phase: s.trajectory for s in plan.segments}
    assert inside(seg[p] for p in MOVING_PHASES)
    assert np.allclose(seg["approach"].qd[-1], 0.0, atol=1e-9) and np.allclose(seg["lift"].qd[-1], 0.0, atol=1e-9)
    # the first solve, at speed through the via-points, leaves the limits
    planner = pipe.planner.__self__
    first = planner.optimizer.optimize(round_waypoints(plan, park=True))
    assert first.success and not inside(first.trajectories)
