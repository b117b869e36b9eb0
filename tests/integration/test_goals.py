"""Goal kinds end to end: planned (CasADi + TOPPRA), executed in MuJoCo, scored from the simulator's poses;
a user's CasADi constraints checked outside CasADi (Pinocchio forward kinematics); contradictory specs fail
with the phase named."""

from __future__ import annotations

import math
from dataclasses import replace

import casadi as cs
import numpy as np
import pytest

from lgp_binpick.goals import GoalPlanConfig, GoalPlanner, GoalPlanStatus, GoalStatus, PlaceGoal, run_goal
from lgp_binpick.goals.cases import place_case
from lgp_binpick.goals.place import PLACE_PHASES
from lgp_binpick.goals.score import yaw_of
from lgp_binpick.skeleton import ConstraintKind, ConstraintSpec


@pytest.fixture(scope="module")
def planner():
    from lgp_binpick.workcell import Workcell

    return GoalPlanner(Workcell.load("panda_dual_table"))


def test_place_at_pose_is_confirmed_by_mujoco_over_seeds(planner):
    for seed in (1, 2):
        problem, goal = place_case(seed)
        r = run_goal(problem, goal, planner)
        assert r.plan.success, r.message
        assert tuple(s.phase for s in r.plan.plan.segments) == PLACE_PHASES
        # the score is the simulator's: recompute it from the executor's poses
        T = r.execution.poses[goal.object_id]
        err = float(np.linalg.norm(T[:2, 3] - np.asarray(goal.xy)))
        yaw_err = abs((yaw_of(T) - goal.yaw + math.pi) % (2 * math.pi) - math.pi)
        assert r.score.objects[0].position_error == pytest.approx(err)
        assert r.success == (err <= goal.position_tolerance and yaw_err <= goal.yaw_tolerance
                             and r.score.objects[0].upright and r.score.lifted and not r.execution.collisions)
        assert r.success, r.message
        # the executor's own verdict (released in a drop zone) is not what decides a goal
        assert not r.execution.arms[0].released_in_zone
    # the seed decides: the same goal planned again gives the same motion
    again = planner.plan(goal.skeleton(problem, planner.workcell, planner.checker))
    assert np.array_equal(again.optimized.path.q, r.plan.optimized.path.q)


def test_a_place_goal_runs_on_a_cell_without_bin_camera_or_drop_zones():
    """A goal does not need the bin-picking sections: the case's cell stripped of its bin, camera and drop zones
    settles the object on the table, plans, executes and scores the goal; the executor calls the object
    elsewhere (there is no bin and no zone), and the next-round state, which needs a bin, names it."""
    from lgp_binpick.errors import MissingSectionError
    from lgp_binpick.sim import Executor
    from lgp_binpick.sim.executor import ObjectFate
    from lgp_binpick.sim.settle import settle
    from lgp_binpick.workcell import Workcell

    problem, goal = place_case(1)
    cell = problem.cell
    bare = replace(cell, bin=None, camera=None, arms=tuple(replace(a, drop_zone=None) for a in cell.arms),
                   path="<bare table cell>")
    assert not any(bare.has(s) for s in ("bin", "camera", "drop_zone"))
    settled = settle(replace(problem, cell=bare))
    assert settled.success
    ex = Executor.from_problem(settled.problem)
    r = run_goal(settled.problem, goal, GoalPlanner(Workcell(bare)), ex)
    assert r.success, r.message
    assert r.execution.fates == {goal.object_id: ObjectFate.ELSEWHERE} and r.execution.counts.total == 1
    with pytest.raises(MissingSectionError, match=r"<bare table cell>.*\[bin\].*Executor.problem_state"):
        ex.problem_state(settled.problem)


def _blocked(seed: int):
    """The place case of ``seed`` with a 30 cm post (5 x 5 cm, 0.4 kg) standing halfway to the target, settled."""
    from lgp_binpick.objects import ObjectSpec, Primitive
    from lgp_binpick.problem import ObjectInstance, Problem
    from lgp_binpick.sim.settle import settle

    problem, goal = place_case(seed)
    post = ObjectSpec("post", 0.4, (Primitive("box", (0.05, 0.05, 0.30), np.eye(4)),), rgba=(0.5, 0.5, 0.5, 1.0))
    o = problem.objects[0]
    T = np.eye(4)
    T[:3, 3] = [*(0.5 * (o.position[:2] + np.asarray(goal.xy))), problem.cell.table_top + 0.152]
    blocked = Problem("blocked", problem.cell, (o, ObjectInstance("post", T, 1)), {**problem.library, "post": post},
                      "custom", seed)
    return settle(blocked).problem, goal


def test_an_object_on_the_path_fails_the_plan_by_name_and_mujoco_agrees_it_is_hit(planner):
    """The optimiser does not model the objects; the planner's object check (Coal, exact link meshes, the carried
    object attached to the hand) finds the post on the way and fails the plan naming the pair and the phase.
    The independent truth is MuJoCo's: the same plan, unchecked, knocks the post over."""
    from lgp_binpick.goals import execute_goal

    for seed in (0, 1):
        problem, goal = _blocked(seed)
        r = run_goal(problem, goal, planner)
        assert not r.success and r.plan.status == GoalPlanStatus.OBJECT_COLLISION, r.message
        (name, phase, depth), = r.plan.violated
        assert name == "collision/a0-object1" or name == "collision/object0-object1"
        assert phase in PLACE_PHASES and depth > planner.config.object_tolerance and phase in r.message
        unchecked = planner.plan(goal.skeleton(problem, planner.workcell, planner.checker))
        assert unchecked.success
        done = execute_goal(problem, goal, unchecked)
        T_post = done.execution.poses[1]
        moved = float(np.linalg.norm(T_post[:2, 3] - problem.objects[1].position[:2]))
        assert moved > 0.02 or T_post[2, 2] < math.cos(math.radians(10)), (moved, T_post[2, 2])


def test_unreachable_target_is_a_failed_result_not_an_exception(planner):
    problem, goal = place_case(0)
    far = replace(goal, xy=(1.25, 0.9))  # on the table, out of both arms' reach
    r = run_goal(problem, far, planner)
    assert not r.success and r.status == GoalStatus.PLAN_FAILED
    assert r.plan.status == GoalPlanStatus.SETUP_FAILED and "a0" in r.message
    with pytest.raises(Exception, match="outside the table"):
        run_goal(problem, replace(goal, xy=(3.0, 0.0)), planner)


def _above(knot, target):
    return target[0] - knot.tcp_position()[2]


def _level(knot, target):
    return cs.cos(target[0]) + knot.tcp_rotation()[2, 2]


def test_user_constraint_holds_on_the_optimised_trajectory_by_pinocchio(planner):
    from lgp_binpick.goals import PlaceConfig

    problem, goal = place_case(3)
    tilt, plane = math.radians(2.0), 0.16

    def careful(ctx):
        return [ConstraintSpec(ctx.name("level"), ctx.arm, ctx.phase, ConstraintKind.USER, [tilt], "path",
                               expression=_level),
                ConstraintSpec(ctx.name("above_plane"), ctx.arm, ctx.phase, "user", [plane], "path",
                               expression=_above)]

    w = planner.workcell
    gs = goal.skeleton(problem, w, planner.checker, PlaceConfig(carry_height=0.15)).constrain("transfer", careful)
    assert {"round0/a0/level", "round0/a0/above_plane"} <= set(gs.skeleton.names)
    r = planner.plan(gs)
    assert r.success, r.message
    knots = r.optimized.phase_path("transfer").q
    poses = [w.tcp_pose(w.compose(q, [0]), 0) for q in knots]  # Pinocchio, not the CasADi expressions
    assert min(float(p.translation[2]) for p in poses) >= plane - 1e-4
    assert max(math.acos(min(1.0, -float(p.rotation[2, 2]))) for p in poses) <= tilt + 1e-3
    # the level constraint binds: some knot is at the 2 degree limit (without it the hand tilts more)
    assert max(math.acos(min(1.0, -float(p.rotation[2, 2]))) for p in poses) > tilt - 2e-3


def test_a_contradictory_user_spec_fails_naming_the_phase(planner):
    problem, goal = place_case(0)
    strict = GoalPlanner(planner.workcell, GoalPlanConfig(
        optimizer=replace(planner.config.optimizer, fallback="", max_iter=40)), planner.checker)

    def too_high(ctx):  # the tool above 0.5 m while it lowers the object onto the table
        return [ConstraintSpec(ctx.name("too_high"), ctx.arm, ctx.phase, ConstraintKind.USER, [0.5], "path",
                               expression=_above)]

    gs = goal.skeleton(problem, strict.workcell, strict.checker).constrain("lower", too_high)
    r = strict.plan(gs)
    assert not r.success and r.status == GoalPlanStatus.OPTIMISE_FAILED and r.plan is None
    assert "phase 'lower'" in r.message and "round0/a0/too_high" in r.message
    assert ("round0/a0/too_high", "lower") in {(n, p) for n, p, _ in r.violated}


def test_the_place_goal_validates_its_input():
    with pytest.raises(Exception, match="xy must be two finite numbers"):
        PlaceGoal(0, (0.1, float("nan")), 0.0)
    with pytest.raises(Exception, match="yaw_tolerance"):
        PlaceGoal(0, (0.1, 0.2), 0.0, yaw_tolerance=0.0)


def test_the_handover_pose_the_nlp_chooses_is_reachable_by_both_arms_and_collision_free(planner):
    from lgp_binpick.goals.cases import handover_case

    problem, goal = handover_case(1)
    w = planner.workcell
    gs = goal.skeleton(problem, w, planner.checker)
    assert gs.success, gs.reason
    # the user gives no handover pose: the meet phase fixes only the giver's hand direction and a height window
    meet = gs.skeleton.constraints_for("meet", goal.giver)
    assert {c.kind for c in meet} == {ConstraintKind.TCP_AXIS, ConstraintKind.USER}
    r = planner.plan(gs)
    assert r.success, r.message
    opt = r.optimized
    q = w.compose(opt.phase_path("take").q[-1], opt.arms)  # both hands on the object
    assert planner.checker.is_valid(q)  # Coal, exact meshes
    assert np.all(q >= w.lower - 1e-9) and np.all(q <= w.upper + 1e-9)
    T_a, T_b = (w.tcp_pose(q, k).homogeneous for k in (goal.giver, goal.taker))  # Pinocchio
    T_ab = gs.info["T_AB"]
    assert np.linalg.norm(T_b[:3, 3] - (T_a @ T_ab)[:3, 3]) < 2e-3
    assert abs(float(T_b[:3, 1] @ (T_a @ T_ab)[:3, 1]) - 1.0) < 1e-3  # the same closing direction
    assert goal.height_min - 1e-3 <= T_a[2, 3] <= goal.height_max + 1e-3
    # a pose of the NLP's, not the seed's
    assert np.linalg.norm(T_a[:3, 3] - gs.info["T_handover_seed"][:3, 3]) > 1e-3
    # both arms move at once: the taker already moves while the giver approaches its grasp
    i = opt.arms.index(goal.taker)
    approach = opt.phase_path("approach").q[:, 7 * i: 7 * i + 7]
    assert np.max(np.abs(approach[-1] - approach[0])) > 0.05


def test_the_handover_drop_test_reads_the_simulator():
    from lgp_binpick.goals.cases import handover_case
    from lgp_binpick.sim import Executor

    problem, goal = handover_case(2)
    scene = Executor.from_problem(problem).scene  # the baton on the table, no hand near it
    assert goal.observe(scene, "approach") == ""  # only the phases after the exchange are tested
    assert goal.observe(scene, "separate").startswith("dropped before separate")
    lifted = scene.object_pose(0)
    lifted[2, 3] += 0.2
    scene.set_object_pose(0, lifted)
    scene.forward()
    assert goal.observe(scene, "transfer") == "not held before transfer: the taker's fingers touching it: none"


def _at_least(knot, target):
    return target[0] - knot.tcp_position()[2]


def test_a_phase_of_the_users_is_planned_and_executed(planner):
    from lgp_binpick.skeleton import PhaseSpec

    problem, goal = place_case(4)
    w = planner.workcell

    def hover(ctx):  # rise to 0.32 m before the transfer
        return [ConstraintSpec(ctx.name("hover_height"), ctx.arm, ctx.phase, ConstraintKind.USER, [0.32], "end",
                               expression=_at_least)]

    gs = goal.skeleton(problem, w, planner.checker).with_phase(PhaseSpec("hover", hover), after="lift", speed=0.4)
    assert gs.skeleton.phase_names[4] == "hover" and gs.speeds["hover"] == 0.4
    with pytest.raises(Exception, match="already has a phase 'hover'"):
        gs.with_phase(PhaseSpec("hover", hover), after="lift")
    r = planner.plan(gs)
    assert r.success, r.message
    q_end = r.optimized.phase_path("hover").q[-1]
    assert w.tcp_pose(w.compose(q_end, [0]), 0).translation[2] >= 0.32 - 1e-4  # Pinocchio
    assert [s.phase for s in r.plan.segments][4] == "hover"
