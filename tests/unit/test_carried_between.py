"""The carried objects in the round planner's checks (``LinearRoundPlanner(carry_between=True)``,
``carrying_checker(between=True)``, ``set_carried_reference``), against independent truths: the checker's posed
capsules against Coal capsules built by hand at the Pinocchio TCP poses and against the closed-form distance
of two capsules (their axis segments' distance less both radii); a pair that collides at the reference state is
off and every other pair stays on; and on ``panda_tri`` a two-arm round whose straight transfer is free for
the arms but brings the two carried capsules together (by the closed form along the straight transfer) is
rejected at the transfer, or re-planned on a sampled transfer along which the closed form keeps them apart."""

from __future__ import annotations

import itertools

import coal
import numpy as np
import pinocchio as pin
import pytest

from lgp_binpick.motion.checkers import (
    CARRIED,
    carrying_checker,
    planning_checker,
    set_carried,
    set_carried_reference,
)

#: per arm of panda_tri, the capsule (x_lo, x_hi, radius) [m] along its TCP x axis
SHAPES = {0: (-0.05, 0.14, 0.02), 1: (-0.12, 0.03, 0.035), 2: (-0.09, 0.09, 0.015)}


def _states(w, space, rng, n):
    """``n`` states of the three arms over the bin: each arm at a random candidate's grasp or lift
    configuration, its joints moved by up to 0.3 rad (the capsules meet in some, not in others)."""
    out = []
    for _ in range(n):
        qs = []
        for k in range(3):
            c = space.candidates[k][rng.integers(len(space.candidates[k]))]
            q = c.q_grasp if rng.random() < 0.5 else space.lift_configuration(c)
            qs.append(np.clip(q + rng.uniform(-0.3, 0.3, 7), w.lower[w.arm_indices((k,))], w.upper[w.arm_indices((k,))]))
        out.append(w.compose(np.concatenate(qs), (0, 1, 2)))
    return out


def _segment(w, q, k, lo, hi):
    """The capsule axis of arm ``k`` at ``q``: from ``lo`` to ``hi`` [m] along the TCP's x axis (Pinocchio)."""
    T = w.tcp_pose(q, k)
    x = T.rotation[:, 0]
    return T.translation + lo * x, T.translation + hi * x


def _segment_distance(p1, q1, p2, q2) -> float:
    """Closed-form distance between the segments p1-q1 and p2-q2 [m] (the clamped closest points)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = d1 @ d1, d2 @ d2, d2 @ r
    c, b = d1 @ r, d1 @ d2
    den = a * e - b * b
    s = float(np.clip((b * f - c * e) / den, 0.0, 1.0)) if den > 1e-14 else 0.0
    t = (b * s + f) / e
    if t < 0.0:
        t, s = 0.0, float(np.clip(-c / a, 0.0, 1.0))
    elif t > 1.0:
        t, s = 1.0, float(np.clip((b - c) / a, 0.0, 1.0))
    return float(np.linalg.norm(p1 + s * d1 - (p2 + t * d2)))


def _capsule_distance(w, q, k, j, shapes=SHAPES) -> float:
    """Closed-form distance [m] between the capsules ``shapes`` of arms ``k`` and ``j`` at ``q``."""
    (a, b), (c, d) = _segment(w, q, k, *shapes[k][:2]), _segment(w, q, j, *shapes[j][:2])
    return _segment_distance(a, b, c, d) - shapes[k][2] - shapes[j][2]


def _sized(w, margin=0.0):
    chk = carrying_checker(w, (0, 1, 2), 0.22, 0.025, arm_margin=margin, between=True)
    for k, s in SHAPES.items():
        set_carried(chk, w, k, *s)
    return chk


def test_posed_capsules_match_hand_built_coal_capsules_and_the_closed_form(tri, tri_space, rng):
    """On random states of panda_tri: each posed capsule of the checker is as far from another arm's hand as a
    Coal capsule built by hand at the Pinocchio TCP pose; each pair of capsules is as far apart as the closed
    form says, and the checker reports the pair colliding exactly where the closed form is negative."""
    w = tri
    chk = _sized(w)
    gm, gd = chk.geom_model, chk.geom_data
    ids = {k: gm.getGeometryId(f"{w.arm(k).name}/{CARRIED}") for k in range(3)}
    hands = {k: next(g for g, go in enumerate(w.geom_model.geometryObjects) if go.name.startswith(f"{w.arm(k).name}/panda_hand"))
             for k in range(3)}
    pair_of = {frozenset((gm.collisionPairs[i].first, gm.collisionPairs[i].second)): i for i in range(len(gm.collisionPairs))}
    names = [gm.geometryObjects[i].name for i in ids.values()]
    req = coal.DistanceRequest()
    both = set()
    for q in _states(w, tri_space, rng, 200):
        pin.updateGeometryPlacements(w.model, chk.data, gm, gd, q)
        hits = {frozenset(p) for p in chk.colliding_pairs(q, involving=names)}
        for k in range(3):
            lo, hi, r = SHAPES[k]
            T = w.tcp_pose(q, k)
            R = T.rotation @ pin.utils.rpyToMatrix(0.0, np.pi / 2, 0.0)  # the capsule's z along the TCP's x
            mine = coal.Transform3s(R, T.translation + 0.5 * (lo + hi) * T.rotation[:, 0])
            j = (k + 1) % 3
            hand = w.geom_model.geometryObjects[hands[j]]
            T_hand = coal.Transform3s(gd.oMg[hands[j]].rotation, gd.oMg[hands[j]].translation)
            posed = coal.Transform3s(gd.oMg[ids[k]].rotation, gd.oMg[ids[k]].translation)
            d_checker = coal.distance(gm.geometryObjects[ids[k]].geometry, posed, hand.geometry, T_hand, req, coal.DistanceResult())
            d_hand_built = coal.distance(coal.Capsule(r, hi - lo), mine, hand.geometry, T_hand, req, coal.DistanceResult())
            assert d_checker == pytest.approx(d_hand_built, abs=1e-6)
        for k, j in itertools.combinations(range(3), 2):
            d = _capsule_distance(w, q, k, j)
            pin.computeDistance(gm, gd, pair_of[frozenset((ids[k], ids[j]))])
            assert gd.distanceResults[pair_of[frozenset((ids[k], ids[j]))]].min_distance == pytest.approx(d, abs=1e-6)
            if abs(d) > 1e-6:
                hit = frozenset((names[k], names[j])) in hits
                assert hit == (d < 0.0)
                both.add(hit)
    assert both == {True, False}  # both verdicts occur


def test_the_reference_keeps_shrinks_or_turns_off_each_capsule_pair_by_its_distance_there(tri, tri_space, rng):
    """``set_carried_reference(q_ref)`` judges each pair of capsules by its closed-form distance ``d_ref`` at
    ``q_ref``: at least the margin (1 cm) apart, the pair keeps it; 5 mm (``slack``) to 1 cm, its margin becomes
    ``d_ref - 5 mm``; closer, it is off. At other states the checker reports each pair exactly where its closed
    form is under the margin so set (never where it is off), and ``q_ref`` itself is as valid as for the
    planning checker (no capsule pair collides there any more)."""
    w = tri
    margin, slack = 0.01, 0.005
    chk, plain = _sized(w, margin=margin), planning_checker(w)
    names = [f"{w.arm(k).name}/{CARRIED}" for k in range(3)]
    states = _states(w, tri_space, rng, 300)
    pairs = list(itertools.combinations(range(3), 2))

    def category(d):
        return "kept" if d >= margin else "shrunk" if d > slack else "off"

    refs = {}
    for q in states:
        for k, j in pairs:
            refs.setdefault(category(_capsule_distance(w, q, k, j)), q)
    assert set(refs) == {"kept", "shrunk", "off"}
    for q_ref in refs.values():
        off = {frozenset(p) for p in set_carried_reference(chk, q_ref, slack=slack)}
        assert chk.is_valid(q_ref) == plain.is_valid(q_ref)
        demanded = {}
        for k, j in pairs:
            d_ref = _capsule_distance(w, q_ref, k, j)
            assert (frozenset((names[k], names[j])) in off) == (category(d_ref) == "off")
            demanded[(k, j)] = None if category(d_ref) == "off" else min(margin, d_ref - slack)
        for q in states[:60]:
            hits = {frozenset(p) for p in chk.colliding_pairs(q, involving=names)}
            for (k, j), m in demanded.items():
                d = _capsule_distance(w, q, k, j)
                if m is not None and abs(d - m) < 1e-6:
                    continue
                assert (frozenset((names[k], names[j])) in hits) == (m is not None and d < m)
            assert not hits & off
    # no reference: every pair on at the full margin again
    assert set_carried_reference(chk, None) == []
    fresh = _sized(w, margin=margin)
    for q in states[:30]:
        assert chk.colliding_pairs(q, involving=names) == fresh.colliding_pairs(q, involving=names)


def _meeting_round(w, chk, space, L, R):
    """The first two-arm choice whose straight transfer Coal finds free for the arms and for each capsule against
    the other arms, whose capsules (``L`` x ``R`` [m], centred) are 2 cm apart at the grasp state and whose
    straight transfer brings them 1 cm into each other (closed form at 21 states)."""
    shapes = {k: (-L / 2, L / 2, R) for k in range(w.n_arms)}
    for a, b in itertools.combinations(range(w.n_arms), 2):
        cc = carrying_checker(w, (a, b), L, R)
        for cs in itertools.product(space.candidates[a], space.candidates[b]):
            if cs[0].object_key == cs[1].object_key or not space.feasible(cs):
                continue
            arms = (a, b)
            qg = w.compose(np.concatenate([c.q_grasp for c in cs]), arms)
            ql = w.compose(np.concatenate([space.lift_configuration(c) for c in cs]), arms)
            qd = w.compose(np.concatenate([space.drop_configuration(c) for c in cs]), arms)
            if not (chk.motion_valid(ql, qd, 0.05) and cc.motion_valid(ql, qd, 0.05)):
                continue
            ds = [_capsule_distance(w, ql + s * (qd - ql), a, b, shapes) for s in np.linspace(0.0, 1.0, 21)]
            if _capsule_distance(w, qg, a, b, shapes) > 0.02 and min(ds) < -0.01:
                return cs
    return None


def test_a_round_whose_carried_objects_would_meet_is_rejected_or_replanned(tri, tri_space):
    """A two-arm round on panda_tri whose straight transfer is free for the arms and for each 24 x 2 cm capsule
    against the other arm, but brings the two capsules together (closed form): planned straight with the
    capsules against the arms only; with ``carry_between`` it fails at the transfer (two carrying arms are not
    sampled, the stage's limit), and without the limit its transfer is sampled and the closed form keeps the
    capsules apart at every 5 ms of the planned lift and transfer."""
    from lgp_binpick.motion.linear import LinearRoundPlanner, RoundPlanStatus
    from lgp_binpick.motion.round_planner import OptimisedRoundPlanner, RoundStageConfig
    from lgp_binpick.motion.sampling import SamplingPlanner

    w, sp = tri, tri_space
    L, R = 0.24, 0.02
    shapes = {k: (-L / 2, L / 2, R) for k in range(3)}
    chk = planning_checker(w)
    cs = _meeting_round(w, chk, sp, L, R)
    assert cs is not None
    action, arms = sp.action(cs), tuple(c.arm for c in cs)
    blind, seeing = (LinearRoundPlanner(w, chk, sampler=SamplingPlanner(w, chk), carry=(L, R), carry_between=b)
                     for b in (False, True))
    # the capsules only against the other arms: the straight round is planned (and optimised)
    r = OptimisedRoundPlanner(w, chk, blind, RoundStageConfig()).plan(action, sp)
    assert r.success and r.timings_ms["sample"] == 0.0
    # against each other too: the linear plan fails at the transfer, which two carrying arms may not sample
    r = OptimisedRoundPlanner(w, chk, seeing, RoundStageConfig()).plan(action, sp)
    assert not r.success and r.status == RoundPlanStatus.COLLISION and r.phase == "transfer"
    # without the limit the transfer is sampled, and along the planned round the closed form keeps them apart
    r = OptimisedRoundPlanner(w, chk, seeing, RoundStageConfig(sampled_carriers=None)).plan(action, sp)
    assert r.success and r.timings_ms["sample"] > 0.0
    for s in r.plan.segments:
        if s.phase not in ("lift", "transfer"):
            continue
        tr = s.trajectory
        qs, _ = tr.sample(np.append(np.arange(0.0, tr.duration, 0.005), tr.duration))
        assert min(_capsule_distance(w, w.compose(q, arms), *arms, shapes) for q in qs) > 0.0


def test_the_carrying_checkers_fingers_follow_the_grippers_openings(tri, tri_space, rng):
    """The carrying checker's fingers stand where ``set_gripper`` puts the workcell's: wherever no capsule pair
    collides, its verdict is the planning checker's at every opening, on states over the bin and on hands
    lowered next to the +x bin wall, where the opening alone changes the verdict."""
    from lgp_binpick.kinematics import solve_ik
    from lgp_binpick.transforms import grasp_rotation

    w = tri
    low = []
    for k, x in itertools.product(range(3), (0.13, 0.15, 0.16, 0.17)):
        T = np.eye(4)
        T[:3, :3] = grasp_rotation([0, 0, -1], 0.0)
        T[:3, 3] = (x, 0.0, 0.03)
        r = solve_ik(w, k, T)
        if r.success:
            low.append(w.compose(r.q, (k,)))
    chk, plain = _sized(w, margin=0.01), planning_checker(w)
    names = [f"{w.arm(k).name}/{CARRIED}" for k in range(3)]
    openings = (0.0, 0.5 * w.spec.gripper.max_opening, w.spec.gripper.max_opening)
    changed = 0
    try:
        for q in _states(w, tri_space, rng, 100) + low:
            verdicts = []
            for o in openings:
                for k in range(3):
                    w.set_gripper(k, o)
                if not chk.colliding_pairs(q, involving=names):
                    assert chk.is_valid(q) == plain.is_valid(q)
                verdicts.append(plain.is_valid(q))
            changed += len(set(verdicts)) > 1
    finally:
        w.open_grippers()
    assert changed


def test_the_loop_gives_the_linear_planner_carry_between():
    """``MotionConfig.carry_between`` reaches the loop's linear planner, which the round planner's checks use:
    the capsules are modelled in the lift and the transfer with it, in the transfer without, nowhere without a
    capsule."""
    from lgp_binpick.loop.config import ExecutionConfig, MotionConfig, PerceptionConfig, PipelineConfig
    from lgp_binpick.loop.pipeline import Pipeline
    from lgp_binpick.problem_catalog import load_sized_problem

    prob = load_sized_problem("centred", 0, "panda_tri", None, None)
    for motion, phases in (({}, ()), ({"carry_capsule": (0.22, 0.025)}, ("transfer",)),
                           ({"carry_capsule": (0.22, 0.025), "carry_between": True}, ("lift", "transfer"))):
        pipe = Pipeline(prob, PipelineConfig(perception=PerceptionConfig(grasps="oracle"), motion=MotionConfig(**motion),
                                             execution=ExecutionConfig(executor="kinematic")))
        assert pipe._linear.carried_phases() == phases
        assert pipe.planner.__self__.linear is pipe._linear
