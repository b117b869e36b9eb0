"""Task level: reachability filtering, joint feasibility, and each policy on small hand-made cases."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from lgp_binpick.collision import CollisionChecker
from lgp_binpick.errors import InvalidInputError, UnknownNameError
from lgp_binpick.task import (
    ActionSpace,
    ClearanceAware,
    GeometryAware,
    Policy,
    SelectionStatus,
    SplitSpace,
    TaskContext,
    choose_and_plan,
    make_policy,
    policy_names,
    register_policy,
)
from lgp_binpick.types import Grasp
from lgp_binpick.workcell import Workcell

PAPER_AND_OURS = ["sequential", "split_space", "kinematic", "quality", "distance", "weighted", "clearance", "kinematic_search",
                  "joint_quality"]


@pytest.fixture(scope="module")
def cell():
    w = Workcell.load("panda_dual")
    return w, CollisionChecker(w)


def g(x, y, oid, quality=1.0, z=0.03, yaw=0.0):
    return Grasp((x, y, z), yaw, 0.03, quality=quality, object_id=oid)


def space_of(cell, grasps):
    w, c = cell
    return ActionSpace.build(w, c, grasps)


def ctx(space, seed=0, n=4):
    return TaskContext(space, np.random.default_rng(seed), 0, n)


def test_registry_lists_the_valid_names():
    assert set(PAPER_AND_OURS) <= set(policy_names())
    with pytest.raises(UnknownNameError) as e:
        make_policy("nope")
    for n in PAPER_AND_OURS:
        assert n in str(e.value)
    assert make_policy("split-space").name == "split_space"


def test_reachability_filter_matches_the_kinematics(cell):
    w, c = cell
    grasps = [g(0.45, -0.12, 0), g(0.45, 0.12, 1), g(1.45, 0.0, 2)]  # the last is out of reach
    sp = space_of(cell, grasps)
    assert all(cand.grasp.object_id != 2 for arm in sp.candidates for cand in arm)
    assert sp.rejected[0].get("reach", 0) >= 1
    for arm in sp.candidates:
        for cand in arm:
            q = w.compose(cand.q_grasp, [cand.arm])
            T = w.tcp_pose(q, cand.arm)
            assert np.linalg.norm(T.translation - cand.grasp.position) < 1e-3
            assert abs(abs(float(T.rotation[:, 2] @ cand.grasp.approach)) - 1) < 1e-3
            assert c.is_valid(q)
            T_pre = w.tcp_pose(w.compose(cand.q_pregrasp, [cand.arm]), cand.arm)
            assert np.linalg.norm(T_pre.translation - cand.grasp.T_world_tcp(w.spec.gripper.pregrasp_offset)[:3, 3]) < 1e-3


def test_the_grasp_state_puts_the_active_arms_at_their_grasps_and_leaves_the_others(cell):
    """``joint_configuration(choice, q_rest=q)``, the grasp state the motion planners judge the carried capsules
    against: each arm of ``choice`` has its TCP at its grasp pose (Pinocchio FK), every other joint is ``q``'s
    (home without ``q_rest``)."""
    w, _ = cell
    sp = space_of(cell, [g(0.40, -0.12, 0), g(0.45, 0.10, 1)])
    (one,) = sp.choice_of(make_policy("sequential").choose(ctx(sp))[0])
    q_rest = w.q_home + 0.1
    for rest in (None, q_rest):
        q = sp.joint_configuration([one], q_rest=rest)
        T = w.tcp_pose(q, one.arm)
        assert np.linalg.norm(T.translation - one.grasp.position) < 1e-3
        others = np.setdiff1d(np.arange(w.nq), w.arm_indices([one.arm]))
        assert np.array_equal(q[others], (w.q_home if rest is None else q_rest)[others])
    assert np.array_equal(q_rest, w.q_home + 0.1)  # not written into


@pytest.mark.parametrize("name", PAPER_AND_OURS)
def test_policies_return_only_feasible_filtered_actions(cell, name):
    w, c = cell
    rng = np.random.default_rng(3)
    grasps = [g(0.45 + rng.uniform(-0.1, 0.1), rng.uniform(-0.15, 0.15), i, quality=rng.uniform(0.5, 1)) for i in range(6)]
    sp = space_of(cell, grasps)
    acts = make_policy(name).choose(ctx(sp))
    assert acts
    for a in acts:
        choice = sp.choice_of(a)  # raises if a grasp is not a reachable candidate of its arm
        assert sp.feasible(choice)
        q = sp.joint_configuration(choice)
        assert c.is_valid(q) and c.is_valid(sp.joint_configuration(choice, "pregrasp"))
        assert len({x.object_key for x in choice}) == len(choice)
        if name == "sequential":
            assert len(a) == 1
        else:
            assert len(a) == 2


def test_split_space_assigns_by_region(cell):
    w, _ = cell
    sp = space_of(cell, [g(0.45, -0.12, 0), g(0.45, 0.12, 1)])
    assert all(len(x) == 2 for x in sp.candidates)  # both arms reach both grasps
    acts = SplitSpace().choose(ctx(sp))
    assert acts
    for a in acts:
        assert a.grasps[0].object_id == 0 and a.grasps[1].object_id == 1  # a0 stands at y = -0.5
    # both objects in a0's region: no joint action; objects too close: none either
    assert SplitSpace().choose(ctx(space_of(cell, [g(0.40, -0.10, 0), g(0.50, -0.15, 1)]))) == []
    assert SplitSpace(min_distance=0.3).choose(ctx(sp)) == []


def test_distance_aware_maximises_the_distance(cell):
    rng = np.random.default_rng(7)
    grasps = [g(0.45 + rng.uniform(-0.12, 0.12), rng.uniform(-0.18, 0.18), i) for i in range(7)]
    sp = space_of(cell, grasps)
    best = max(np.linalg.norm(a.grasp.position - b.grasp.position)
               for a, b in itertools.product(*sp.candidates) if sp.feasible((a, b)))
    a = make_policy("distance").choose(ctx(sp))[0]
    assert np.linalg.norm(a.grasps[0].position - a.grasps[1].position) == pytest.approx(best)


def test_quality_aware_maximises_the_quality(cell):
    grasps = [g(0.42, -0.12, 0, 0.2), g(0.48, -0.05, 1, 0.9), g(0.42, 0.12, 2, 0.8), g(0.5, 0.15, 3, 0.3)]
    sp = space_of(cell, grasps)
    best = max(a.grasp.quality + b.grasp.quality for a, b in itertools.product(*sp.candidates) if sp.feasible((a, b)))
    a = make_policy("quality").choose(ctx(sp))[0]
    assert a.grasps[0].quality + a.grasps[1].quality == pytest.approx(best)
    assert {a.grasps[0].object_id, a.grasps[1].object_id} == {1, 2}


def test_joint_quality_maximises_the_product_of_qualities(cell):
    rng = np.random.default_rng(5)
    grasps = [g(0.45 + rng.uniform(-0.12, 0.12), rng.uniform(-0.18, 0.18), i, quality=rng.uniform(0.05, 1)) for i in range(7)]
    sp = space_of(cell, grasps)
    feasible = [(a, b) for a, b in itertools.product(*sp.candidates) if sp.feasible((a, b))]
    best = max(a.grasp.quality * b.grasp.quality for a, b in feasible)
    a = make_policy("joint_quality").choose(ctx(sp))[0]
    assert a.grasps[0].quality * a.grasps[1].quality == pytest.approx(best)


def test_weighted_interpolates_quality_and_distance(cell):
    grasps = [g(0.42, -0.15, 0, 0.1), g(0.48, -0.02, 1, 1.0), g(0.42, 0.15, 2, 0.1), g(0.48, 0.02, 3, 1.0)]
    sp = space_of(cell, grasps)
    q = make_policy("weighted", weight=1.0).choose(ctx(sp))[0]
    d = make_policy("weighted", weight=0.0).choose(ctx(sp))[0]
    assert q.grasps[0].quality + q.grasps[1].quality == pytest.approx(make_policy("quality").choose(ctx(sp))[0].grasps[0].quality
                                                                      + make_policy("quality").choose(ctx(sp))[0].grasps[1].quality)
    dd = make_policy("distance").choose(ctx(sp))[0]
    assert np.linalg.norm(d.grasps[0].position - d.grasps[1].position) == pytest.approx(
        np.linalg.norm(dd.grasps[0].position - dd.grasps[1].position))


def test_clearance_aware_ranks_by_arm_distance(cell):
    rng = np.random.default_rng(11)
    grasps = [g(0.45 + rng.uniform(-0.1, 0.1), rng.uniform(-0.16, 0.16), i) for i in range(5)]
    sp = space_of(cell, grasps)
    pol = ClearanceAware(pool=6)
    acts = pol.choose(ctx(sp, n=6))
    cl = [pol.clearance(sp, sp.choice_of(a)) for a in acts]
    assert cl == sorted(cl, reverse=True)
    assert cl[0] > 0
    # the clearance is a real Coal distance: never larger than the full arm-arm distance at those states
    full = min(sp.checker.arm_arm_distance(sp.joint_configuration(sp.choice_of(acts[0]), w)) for w in ("grasp", "pregrasp"))
    assert full <= cl[0] + 1e-9


class _Outcome:
    def __init__(self, success, status):
        self.success, self.status = success, status


def test_fallback_goes_sequential(cell):
    sp = space_of(cell, [g(0.45, -0.12, 0), g(0.45, 0.12, 1)])
    tried = []

    def plan(a):  # a motion level on which no two-arm motion exists
        tried.append(len(a))
        return _Outcome(len(a) == 1, "ok" if len(a) == 1 else "collision")

    sel = choose_and_plan(make_policy("distance"), ctx(sp), plan, max_attempts=2)
    assert sel.success and sel.status is SelectionStatus.FALLBACK and len(sel.action) == 1
    assert tried[0] == 2 and tried[-1] == 1 and tried == sorted(tried, reverse=True)
    # no jointly feasible two-arm action at all (one object): the policy has nothing, sequential picks it
    sp1 = space_of(cell, [g(0.45, 0.0, 0)])
    assert make_policy("kinematic").choose(ctx(sp1)) == []
    sel = choose_and_plan(make_policy("kinematic"), ctx(sp1), lambda a: _Outcome(True, "ok"))
    assert sel.status is SelectionStatus.FALLBACK and len(sel.action) == 1
    # nothing reachable: a clear no-action result, no exception
    sel = choose_and_plan(make_policy("kinematic"), ctx(space_of(cell, [g(2.0, 0.0, 0)])), lambda a: _Outcome(True, "ok"))
    assert not sel.success and sel.status is SelectionStatus.NO_ACTION


def test_user_policy_in_a_few_lines(cell):
    @register_policy("test_nearest_to_origin")
    class Nearest(GeometryAware):
        def score(self, choice):
            return -sum(float(np.linalg.norm(c.grasp.position[:2])) for c in choice)

    assert isinstance(make_policy("test_nearest_to_origin"), Policy)
    sp = space_of(cell, [g(0.40, -0.12, 0), g(0.40, 0.12, 1), g(0.55, -0.15, 2), g(0.55, 0.15, 3)])
    a = make_policy("test_nearest_to_origin").choose(ctx(sp))[0]
    assert {a.grasps[0].object_id, a.grasps[1].object_id} == {0, 1}


def test_sequential_arm_choice_comes_from_the_seed(cell):
    sp = space_of(cell, [g(0.45, -0.12, 0), g(0.45, 0.12, 1)])
    arms = {make_policy("sequential").choose(ctx(sp, seed=s))[0].active_arms for s in range(12)}
    assert arms == {(0,), (1,)}
    assert make_policy("sequential").choose(ctx(sp, seed=5)) == make_policy("sequential").choose(ctx(sp, seed=5))


def _four_arm_grasps() -> list[Grasp]:
    """The analytic grasps of ``four_arm`` seed 1, raised so the finger pads stay off the table."""
    from lgp_binpick.problem_catalog import load_problem

    p = load_problem("four_arm", seed=1)
    return [Grasp((x.position[0], x.position[1], max(x.position[2], 0.0115)), x.yaw, x.width, object_id=x.object_id)
            for x in p.grasps(spacing=0.02)]


def test_kinematic_search_finds_four_arm_actions():
    """On the four-arm problem the backtracking search returns four-arm joint actions, each exactly
    feasible (checked here on the full composite configuration), where they exist."""

    w = Workcell.load("panda_quad")
    c = CollisionChecker(w)
    grasps = _four_arm_grasps()
    from lgp_binpick.task import ActionSpaceConfig

    # configurations only: with the descend and lift segments checked too, this bin has no simultaneous
    # four-arm action (see test_staggered_four_arm_actions_are_planned)
    sp = ActionSpace.build(w, c, grasps, ActionSpaceConfig(check_segments=False))
    acts = make_policy("kinematic_search").choose(ctx(sp, seed=0))
    # the most arms first; the list is filled up with joint actions of fewer arms
    assert acts and len(acts[0]) == 4 and [len(a) for a in acts] == sorted((len(a) for a in acts), reverse=True)
    for a in [a for a in acts if len(a) == 4]:
        choice = sp.choice_of(a)
        assert len({x.object_key for x in choice}) == 4
        assert c.is_valid(sp.joint_configuration(choice)) and c.is_valid(sp.joint_configuration(choice, "pregrasp"))


def test_feasibility_rejects_joint_actions_whose_lift_segments_collide():
    """The old test (grasp and pre-grasp configurations only) accepts two-arm actions whose straight lift
    segments collide; the full test rejects them, and the straight-line planner indeed fails on them at
    descend or lift, while no action the full test accepts fails there (same checker, a grid of hand-made
    grasps; the IK warm starts make the configurations depend on the whole grid, so it is kept whole)."""
    from lgp_binpick.motion.checkers import planning_checker
    from lgp_binpick.motion.linear import LinearRoundPlanner, RoundPlanStatus
    from lgp_binpick.task import ActionSpaceConfig

    w = Workcell.load("panda_dual")
    chk = planning_checker(w)
    grasps = [g(x, y, i, yaw=yaw) for i, (x, y, yaw) in enumerate(itertools.product(
        (0.42, 0.5, 0.58), (-0.1, -0.03, 0.03, 0.1), (0.0, 1.57)))]
    old = ActionSpace.build(w, chk, grasps, ActionSpaceConfig(check_segments=False))
    new = ActionSpace.build(w, chk, grasps, ActionSpaceConfig())
    planner = LinearRoundPlanner(w, chk)  # no sampler: every colliding segment fails the plan
    rejected = 0
    for a, b in itertools.product(*new.candidates):
        if a.object_key == b.object_key:
            continue
        fine = new.feasible((a, b))
        was = old.feasible((old.candidate_of(a.arm, a.grasp), old.candidate_of(b.arm, b.grasp)))
        if not fine and not was:
            continue  # both reject it
        r = planner.plan(new.action((a, b)), new)
        fails_there = r.status == RoundPlanStatus.COLLISION and r.phase in ("descend", "lift")
        if fine:
            assert not fails_there
        else:
            assert was
            rejected += 1
            assert fails_there or (r.status == RoundPlanStatus.COLLISION and r.phase == "approach")  # approach comes first
    assert rejected >= 1 and new.pair_rejections.get("lift", 0) >= 1
    # the planner lifts to the configuration the task level checked: straight up, same orientation
    c = new.candidates[0][0]
    q_lift = new.lift_configuration(c)
    T_g, T_l = (w.tcp_pose(w.compose(q, [0]), 0) for q in (c.q_grasp, q_lift))
    assert np.allclose(T_l.translation - T_g.translation, [0, 0, w.spec.gripper.lift_height], atol=1e-3)
    assert np.allclose(T_l.rotation, T_g.rotation, atol=1e-2)


def test_staggered_four_arm_actions_are_planned():
    """Where no simultaneous four-arm action exists, the search with ``stagger`` returns four-arm actions
    whose schedule splits the arms into two waves; the planner realises the schedule: the second wave waits
    at home while the first descends, grasps and lifts, every gripper closes and opens once, and every
    straight step is collision-free on the full cell (dense check of the planned trajectory)."""
    from lgp_binpick.motion.checkers import planning_checker
    from lgp_binpick.motion.linear import LinearRoundPlanner
    from lgp_binpick.motion.sampling import SamplingPlanner
    from lgp_binpick.task import ActionSpaceConfig

    w = Workcell.load("panda_quad")
    chk = planning_checker(w)
    grasps = _four_arm_grasps()
    simultaneous = ActionSpace.build(w, chk, grasps)
    assert not [a for a in make_policy("kinematic_search").choose(ctx(simultaneous, seed=0)) if len(a) == 4]
    sp = ActionSpace.build(w, chk, grasps, ActionSpaceConfig(stagger=True))
    acts = make_policy("kinematic_search").choose(ctx(sp, seed=0))
    assert acts and len(acts[0]) == 4
    choice = sp.choice_of(acts[0])
    delays = sp.schedule(choice)
    D = sp.config.stagger_steps
    assert sorted(set(delays)) == [0, D]
    r = LinearRoundPlanner(w, chk, sampler=SamplingPlanner(w, chk)).plan(acts[0], sp)
    assert r.success, (r.status, r.phase)
    segs = r.plan.segments
    assert len(segs) == 7 + D
    arms = [c.arm for c in choice]
    for j, (c, d) in enumerate(zip(choice, delays, strict=True)):
        cmds = [s.gripper[j] for s in segs if s.gripper and s.gripper[j] is not None]
        assert cmds.count(0.0) == 1 and cmds[-1] == w.spec.gripper.max_opening
        if d:
            for s in segs[1:4]:  # the first wave descends, grasps, lifts: the second waits at home
                assert np.allclose(s.trajectory.q[:, 7 * j:7 * j + 7], w.arm(c.arm).home)
    for t, s in enumerate(segs):
        if t in sp.fixed_steps(delays):
            for q in s.trajectory.q[::2]:
                assert chk.is_valid(w.compose(q, arms)), s.phase
    for a_, b_ in zip(segs, segs[1:], strict=False):
        assert np.allclose(a_.trajectory.q[-1], b_.trajectory.q[0])
    # that one timing, checked alone: feasible; all arms at once is not (no simultaneous action exists), nor
    # is the found split with the waves' arms swapped into one wave where two of them cannot act together
    assert sp.schedule_feasible(choice, delays)
    assert not sp.schedule_feasible(choice, (0,) * len(choice))
    apart = next((i, j) for i in range(4) for j in range(i + 1, 4) if not sp._simultaneous((choice[i], choice[j])))
    merged = list(delays)
    merged[apart[1]] = merged[apart[0]]
    assert not sp.schedule_feasible(choice, merged)
    # grasps of different waves need not be min_separation apart there (the first wave's objects are gone
    # when the second comes down), those of one wave must: with 15 cm, the full search refuses this action
    apart_ = ActionSpace.build(w, chk, grasps, ActionSpaceConfig(stagger=True, min_separation=0.15))
    ch = [next(c for c in apart_.candidates[x.arm] if c.grasp is x.grasp) for x in choice]
    d = {(i, j): float(np.linalg.norm(ch[i].grasp.position - ch[j].grasp.position)) for i in range(4) for j in range(i + 1, 4)}
    assert min(v for (i, j), v in d.items() if delays[i] != delays[j]) < 0.15 <= min(v for (i, j), v in d.items() if delays[i] == delays[j])
    assert apart_.schedule(ch) is None and apart_.schedule_feasible(ch, delays)
    # the rest of the round from the second wave's start: the same steps, between the same states
    rest = LinearRoundPlanner(w, chk, sampler=SamplingPlanner(w, chk)).plan_rest(acts[0], sp, delays, D)
    assert rest.success and [s.phase for s in rest.plan.segments] == [s.phase for s in segs[D:]]
    for s_rest, s_full in zip(rest.plan.segments, segs[D:], strict=True):
        assert np.allclose(s_rest.trajectory.q[[0, -1]], s_full.trajectory.q[[0, -1]])
        assert s_rest.gripper == s_full.gripper


def test_configuration_variants_reach_the_same_grasp_differently(cell):
    """Variants are other IK solutions of a candidate's grasp: the same TCP position and approach axis
    (forward kinematics), another configuration (> 0.3 rad in some joint), collision-free alone, the same on
    every recomputation, and a JointAction built from a variant maps back to that variant."""
    from lgp_binpick.task import ActionSpaceConfig

    w, c = cell
    cfg = ActionSpaceConfig(configuration_variants=2)
    grasps = [g(0.45, -0.12, 0), g(0.5, 0.1, 1, yaw=1.0)]
    spaces = [ActionSpace.build(w, c, grasps, cfg) for _ in range(2)]
    sizes = spaces[0].sizes
    assert all(sp.expand_variants() for sp in spaces) and not spaces[0].expand_variants()  # once per space
    sp, again = spaces
    n_variants = 0
    for arm, cands in enumerate(sp.candidates):
        originals = cands[: sizes[arm]]
        for v, v2 in zip(cands[sizes[arm]:], again.candidates[arm][sizes[arm]:], strict=True):
            n_variants += 1
            orig = next(o for o in originals if np.allclose(o.grasp.position, v.grasp.position) and o.grasp.yaw == v.grasp.yaw)
            T = w.tcp_pose(w.compose(v.q_grasp, [arm]), arm)
            assert np.linalg.norm(T.translation - v.grasp.position) < 1e-3
            assert abs(abs(float(T.rotation[:, 2] @ v.grasp.approach)) - 1) < 1e-3
            assert np.max(np.abs(v.q_grasp - orig.q_grasp)) > 0.3
            assert c.is_valid(w.compose(v.q_grasp, [arm])) and c.is_valid(w.compose(v.q_pregrasp, [arm]))
            assert np.array_equal(v.q_grasp, v2.q_grasp)
            assert sp.choice_of(sp.action([v]))[0] is v
    assert n_variants >= 1


def test_touching_grasps_stay_in_one_wave():
    """With ``ActionSpace.touching``, two grasps whose objects touch are never split over the two waves of a
    staggered schedule: taking a first-wave and a second-wave grasp of a found schedule as touching, the
    schedule found again keeps them in one wave, or there is none."""
    from lgp_binpick.motion.checkers import planning_checker
    from lgp_binpick.task import ActionSpaceConfig

    w = Workcell.load("panda_quad")
    chk = planning_checker(w)
    grasps = _four_arm_grasps()
    sp = ActionSpace.build(w, chk, grasps, ActionSpaceConfig(stagger=True))
    acts = make_policy("kinematic_search").choose(ctx(sp, seed=0))
    choice = sp.choice_of(acts[0])
    delays = sp.schedule(choice)
    i = delays.index(0)
    j = delays.index(max(delays))
    pair = {choice[i].grasp.object_id, choice[j].grasp.object_id}
    again = ActionSpace.build(w, chk, grasps, ActionSpaceConfig(stagger=True))
    again.touching = lambda a, b: {a.object_id, b.object_id} == pair
    choice2 = [next(c for c in again.candidates[x.arm] if c.grasp is x.grasp) for x in choice]
    d2 = again.schedule(choice2)
    assert d2 is None or d2[i] == d2[j]
    # and nothing the policy returns splits them
    for a in make_policy("kinematic_search").choose(ctx(again, seed=0)):
        ch = again.choice_of(a)
        dd = again.schedule(ch)
        ids = [c.grasp.object_id for c in ch]
        if dd is not None and pair <= set(ids):
            assert dd[ids.index(min(pair))] == dd[ids.index(max(pair))]


def test_grasps_that_may_be_on_one_object_are_never_given_to_two_arms(cell):
    """With ``ActionSpace.one_object``, a pair of grasps it flags is in no joint action a policy returns,
    and the space's other pairs still are (four objects; the flag joins objects 0 and 1)."""
    grasps = [g(0.40, -0.12, 0), g(0.40, 0.12, 1), g(0.55, -0.15, 2), g(0.55, 0.15, 3)]
    free = {frozenset(x.object_id for x in a.grasps if x is not None) for a in make_policy("kinematic_search").choose(ctx(space_of(cell, grasps), n=20))
            if len(a) == 2}
    assert frozenset((0, 1)) in free
    sp = space_of(cell, grasps)
    sp.one_object = lambda a, b: {a.object_id, b.object_id} == {0, 1}
    pairs = {frozenset(x.object_id for x in a.grasps if x is not None) for a in make_policy("kinematic_search").choose(ctx(sp, n=20))
             if len(a) == 2}
    assert frozenset((0, 1)) not in pairs and pairs == free - {frozenset((0, 1))}
    c0 = next(c for c in sp.candidates[0] if c.grasp.object_id == 0)
    c1 = next(c for c in sp.candidates[1] if c.grasp.object_id == 1)
    assert not sp.feasible([c0, c1])


@pytest.mark.parametrize("name", ["kinematic", "kinematic_search", "distance", "quality"])
def test_min_object_gap_keeps_close_objects_out_of_joint_actions(cell, name):
    """With ``TaskContext.min_object_gap``, every joint action a multi-arm policy returns has its objects
    that far apart (here discs of 5 cm radius under the grasps: gap = grasp distance - 0.10 m), the pairs
    that are far enough still come, and where no pair is, the round falls back to one arm."""
    grasps = [g(0.40, -0.12, 0), g(0.40, 0.12, 1), g(0.55, -0.15, 2), g(0.55, 0.15, 3)]

    def gap(a, b):
        return float(np.linalg.norm(np.asarray(a.position) - np.asarray(b.position))) - 0.10

    def pairs(context):
        return {frozenset(x.object_id for x in a.grasps if x is not None) for a in make_policy(name).choose(context)
                if len(a) == 2}

    free = pairs(ctx(space_of(cell, grasps), n=20))
    sp = space_of(cell, grasps)
    kept = pairs(TaskContext(sp, np.random.default_rng(0), 0, 20, object_gap=gap, min_object_gap=0.20))
    far = {p for p in free if gap(*[grasps[i] for i in p]) >= 0.20}
    assert kept and kept <= far and len(kept) < len(free)
    if name in ("kinematic_search", "distance", "quality"):  # the exhaustive ones find every far pair
        assert kept == far
    # every pair closer than the gap: the policy has nothing, the sequential fallback takes one arm
    tight = TaskContext(space_of(cell, grasps), np.random.default_rng(0), 0, 4, object_gap=gap, min_object_gap=1.0)
    assert make_policy(name).choose(tight) == []
    sel = choose_and_plan(make_policy(name), tight, lambda a: _Outcome(True, "ok"))
    assert sel.status is SelectionStatus.FALLBACK and len(sel.action) == 1


def test_min_object_gap_is_validated(cell):
    sp = space_of(cell, [g(0.40, -0.12, 0)])
    with pytest.raises(InvalidInputError, match="min_object_gap must be a distance"):
        TaskContext(sp, np.random.default_rng(0), min_object_gap=-0.01, object_gap=lambda a, b: 0.0)
    with pytest.raises(InvalidInputError, match="needs object_gap"):
        TaskContext(sp, np.random.default_rng(0), min_object_gap=0.05)
    with pytest.raises(InvalidInputError, match=r"min_quality must be a grasp quality in \[0, 1\]"):
        TaskContext(sp, np.random.default_rng(0), min_quality=1.5)
    from lgp_binpick.loop.config import PipelineConfig, TogetherConfig

    for bad in (-0.01, float("nan")):
        with pytest.raises(InvalidInputError, match="min_object_gap"):
            TogetherConfig(min_object_gap=bad)
        with pytest.raises(InvalidInputError, match="min_quality"):
            PipelineConfig().with_overrides({"task.together.min_quality": str(bad)})
    # one check behind both: the loop's config and a hand-built context refuse the same values in the same words
    for key, bad in (("min_object_gap", -0.01), ("min_object_gap", float("inf")), ("min_quality", -0.1),
                     ("min_quality", 1.5), ("min_quality", float("nan"))):
        with pytest.raises(InvalidInputError) as in_config:
            TogetherConfig(**{key: bad})
        with pytest.raises(InvalidInputError) as by_hand:
            TaskContext(sp, np.random.default_rng(0), object_gap=lambda a, b: 0.0, **{key: bad})
        assert str(in_config.value) == str(by_hand.value) and key in str(by_hand.value)
    cfg = PipelineConfig().with_overrides({"task.together.min_object_gap": "0.12", "task.together.min_quality": "0.6"})
    assert cfg.task.together == TogetherConfig(min_object_gap=0.12, min_quality=0.6)


@pytest.mark.parametrize("name", ["kinematic", "kinematic_search", "quality"])
def test_min_quality_leaves_weak_grasps_to_one_arm(cell, name):
    """With ``TaskContext.min_quality``, no joint action of two arms holds a grasp below it, the joint actions
    of the strong grasps still come, and a weak grasp is still picked by one arm (the sequential fallback)."""
    grasps = [g(0.40, -0.12, 0, 0.9), g(0.40, 0.12, 1, 0.4), g(0.55, -0.15, 2, 0.8), g(0.55, 0.15, 3, 0.7)]

    def joint(context):
        return [a for a in make_policy(name).choose(context) if len(a) >= 2]

    free = joint(ctx(space_of(cell, grasps), n=20))
    assert any(x is not None and x.quality < 0.5 for a in free for x in a.grasps)
    strong = joint(TaskContext(space_of(cell, grasps), np.random.default_rng(0), 0, 20, min_quality=0.5))
    assert strong and all(x.quality >= 0.5 for a in strong for x in a.grasps if x is not None)
    weak_only = [g(0.40, 0.12, 1, 0.4), g(0.55, -0.15, 2, 0.3)]
    tight = TaskContext(space_of(cell, weak_only), np.random.default_rng(0), 0, 4, min_quality=0.5)
    assert make_policy(name).choose(tight) == []
    sel = choose_and_plan(make_policy(name), tight, lambda a: _Outcome(True, "ok"))
    assert sel.status is SelectionStatus.FALLBACK and len(sel.action) == 1 and sel.action.grasps[sel.action.active_arms[0]].quality == 0.4


def test_carry_speed_slows_only_the_segments_that_carry():
    """With ``carry_speed`` the steps in which some arm lifts or transfers are timed at that fraction of the
    joint limits and every other step is the same trajectory as without it: a staggered four-arm action
    planned both ways (same seeds). A carrying step keeps its end states and, timed at a quarter of the
    limits instead of half, lasts between sqrt(2) (acceleration-bound) and 2 (velocity-bound) times as long
    (min-jerk in time or in arc length); a straight one's peak joint acceleration stays within
    ``carry_speed`` times the limits (half of them without; a sampled path's corners are passed at speed).
    A fraction outside (0, 1] is refused."""
    from lgp_binpick.motion.checkers import planning_checker
    from lgp_binpick.motion.linear import LinearRoundPlanner
    from lgp_binpick.motion.sampling import SamplingPlanner
    from lgp_binpick.task import ActionSpaceConfig

    w = Workcell.load("panda_quad")
    chk = planning_checker(w)
    sp = ActionSpace.build(w, chk, _four_arm_grasps(), ActionSpaceConfig(stagger=True))
    act = make_policy("kinematic_search").choose(ctx(sp, seed=0))[0]
    plans = [LinearRoundPlanner(w, chk, sampler=SamplingPlanner(w, chk), carry_speed=f).plan(act, sp) for f in (None, 0.25)]
    assert all(p.success for p in plans)
    arms = tuple(c.arm for c in sp.choice_of(act))
    amax = w.acceleration_limit[w.arm_indices(arms)]
    carrying = straight = 0
    for s0, s1 in zip(plans[0].plan.segments, plans[1].plan.segments, strict=True):
        assert s0.phase == s1.phase and s0.gripper == s1.gripper
        if not {"lift", "transfer"} & set(s0.phase.split("+")):
            assert np.array_equal(s0.trajectory.t, s1.trajectory.t) and np.array_equal(s0.trajectory.q, s1.trajectory.q)
            continue
        carrying += 1
        assert np.allclose(s0.trajectory.q[[0, -1]], s1.trajectory.q[[0, -1]])
        q = s0.trajectory.q
        dq = q[-1] - q[0]
        off = (q - q[0]) - np.outer((q - q[0]) @ dq / (dq @ dq), dq)
        if np.abs(off).max() < 1e-9:  # a straight step (min-jerk): its peak acceleration is within the scaled limits
            straight += 1
            assert np.max(np.abs(s0.trajectory.qdd) / amax) <= 0.5 * (1 + 1e-3)
            assert np.max(np.abs(s1.trajectory.qdd) / amax) <= 0.25 * (1 + 1e-3)
        ratio = s1.trajectory.duration / s0.trajectory.duration
        assert np.sqrt(2) - 0.05 <= ratio <= 2 + 0.05, (s0.phase, ratio)
    assert carrying >= 2 and straight >= 1  # each wave's lift (straight) and transfer
    for bad in (0.0, 1.5, float("nan")):
        with pytest.raises(InvalidInputError, match="carry_speed"):
            LinearRoundPlanner(w, chk, carry_speed=bad)


def test_three_carrying_arms_are_not_sampled_where_their_straight_transfer_collides(straight_transfers):
    """``sampled_carriers``: on panda_tri, a joint action of three arms whose straight transfer (lift ->
    drop configurations, checked here directly with Coal) collides fails at the transfer with a limit of
    two carriers (the default), while without a limit the sampler plans a detour for it; an action whose
    straight transfer is free is planned alike either way. A bad limit is a clear error."""
    from lgp_binpick.loop.config import MotionConfig
    from lgp_binpick.motion.checkers import planning_checker
    from lgp_binpick.motion.linear import LinearRoundPlanner, RoundPlanStatus
    from lgp_binpick.motion.sampling import SamplingPlanner

    assert MotionConfig().sampled_carriers is None
    for bad in (-1, True, 1.5):
        with pytest.raises(InvalidInputError, match="sampled_carriers"):
            MotionConfig(sampled_carriers=bad)
    w = Workcell.load("panda_tri")
    chk = planning_checker(w)
    grasps = [g(x, y, i, yaw=yaw) for i, (x, y, yaw) in enumerate(itertools.product((-0.1, 0.0, 0.1), (-0.12, 0.0, 0.12), (0.0, 1.57)))]
    sp = ActionSpace.build(w, chk, grasps)
    triples = (cs for cs in itertools.product(*sp.candidates) if len({c.object_key for c in cs}) == 3)
    free, colliding = straight_transfers(w, chk, sp, triples)
    assert free and colliding
    limited = LinearRoundPlanner(w, chk, sampler=SamplingPlanner(w, chk), sampled_carriers=2)
    unlimited = LinearRoundPlanner(w, chk, sampler=SamplingPlanner(w, chk), sampled_carriers=None)
    r = limited.plan(sp.action(colliding), sp)
    assert not r.success and r.status == RoundPlanStatus.COLLISION and r.phase == "transfer"
    assert limited.stats["sampled_carriers"] == 1 and r.timings_ms["sample"] == 0.0  # no OMPL query
    assert unlimited.plan(sp.action(colliding), sp).success
    assert unlimited.stats["sampled_carriers"] == 0
    a, b = (p.plan(sp.action(free), sp) for p in (limited, unlimited))
    assert a.success and b.success
    for sa, sb in zip(a.plan.segments, b.plan.segments, strict=True):
        assert sa.phase == sb.phase and np.array_equal(sa.trajectory.q, sb.trajectory.q)
