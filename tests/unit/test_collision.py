"""Collision checking: broadphase == pairwise exact verdict, contact cases, motions, the capsule prefilter."""

from __future__ import annotations

import coal
import numpy as np
import pytest

from lgp_binpick.collision import (
    CollisionChecker,
    _bisection_order,
    fit_capsule,
    geometry_vertices,
    point_segment_distance,
)
from lgp_binpick.kinematics import solve_ik
from lgp_binpick.transforms import grasp_rotation
from lgp_binpick.workcell import Workcell


def _pose(p, yaw=0.0):
    T = np.eye(4)
    T[:3, :3] = grasp_rotation([0, 0, -1], yaw)
    T[:3, 3] = p
    return T


def _hands_apart(dual, gap):
    """Both arms' TCPs 25 cm up, ``gap`` [m] apart along world y (their TCP x axes), arm 1 offset by half the
    jaw opening in x so that a finger of each stands on the other's TCP x line."""
    half = dual.spec.gripper.max_opening / 2
    qs = [solve_ik(dual, k, _pose((x, y, 0.25), 0.0)) for k, x, y in ((0, 0.45, -gap / 2), (1, 0.45 + half, gap / 2))]
    assert all(r.success for r in qs)
    return dual.compose(np.concatenate([r.q for r in qs]), (0, 1))


@pytest.mark.parametrize("cell, n", [("dual", 600), ("quad", 500)])
def test_broadphase_equals_pairwise_on_random_states(cell, n, request, rng):
    w: Workcell = request.getfixturevalue(cell)
    c = CollisionChecker(w)
    verdicts = []
    for _ in range(n):
        q = w.random_configuration(rng)
        b, p = c.is_valid(q), c.is_valid_pairwise(q)
        assert b == p, q.tolist()
        verdicts.append(p)
    # both outcomes occur, or the comparison would be empty
    assert 0.2 < np.mean(verdicts) < 0.95
    assert c.checks == n and c.pairwise_checks == n


def test_remembered_verdicts_are_the_exact_ones_and_end_with_their_scope(dual, rng):
    """Inside ``remembering()`` a configuration checked before is answered from memory (counted apart), with
    the verdict the exact pairwise test gives; the memory is per configuration bit for bit, shared by nested
    scopes and gone after the scope, so a changed gripper is seen again."""
    c = CollisionChecker(dual)
    qs = [dual.random_configuration(rng) for _ in range(80)]
    truth = [c.is_valid_pairwise(q) for q in qs]
    assert 0 < sum(truth) < len(truth)
    with c.remembering():
        assert [c.is_valid(q) for q in qs] == truth
        assert c.checks == len(qs) and c.remembered == 0
        with c.remembering():  # nested: the same memory
            assert [c.is_valid(q.copy()) for q in qs] == truth
        assert c.checks == len(qs) and c.remembered == len(qs)
        nudged = qs[0] + 1e-12  # another configuration, checked anew
        assert c.is_valid(nudged) == c.is_valid_pairwise(nudged)
        assert c.checks == len(qs) + 1
    # outside the scope every call checks; a finger moved after the scope is seen
    q = _hands_apart(dual, 0.5)
    with c.remembering():
        assert c.is_valid(q)
    n = c.checks
    assert c.is_valid(q) and c.checks == n + 1 and c.remembered == len(qs)
    c.reset_counters()
    assert c.remembered == 0


@pytest.mark.parametrize("cell", ["single", "dual", "quad"])
def test_home_is_collision_free(cell, request):
    w: Workcell = request.getfixturevalue(cell)
    c = CollisionChecker(w)
    assert c.is_valid(w.q_home) and c.is_valid_pairwise(w.q_home)
    assert c.colliding_pairs(w.q_home) == []
    assert c.min_distance(w.q_home).distance > 0


def _two_hands(w: Workcell, p0, p1):
    r0 = solve_ik(w, 0, _pose(p0, 0.0))
    r1 = solve_ik(w, 1, _pose(p1, np.pi / 2))
    assert r0.success and r1.success
    return w.compose(np.concatenate([r0.q, r1.q]), [0, 1])


def test_two_hands_at_the_same_point_collide(dual):
    c = CollisionChecker(dual)
    q = _two_hands(dual, [0.45, 0.0, 0.30], [0.45, 0.0, 0.30])
    assert not c.is_valid(q) and not c.is_valid_pairwise(q)
    pairs = c.colliding_pairs(q)
    assert any(a.split("/")[0] != b.split("/")[0] and "env" not in (a.split("/")[0], b.split("/")[0]) for a, b in pairs), pairs
    assert c.arm_arm_distance(q) <= 0.0
    # control: the same hands 0.4 m apart are free, with a positive arm-arm clearance
    q_apart = _two_hands(dual, [0.45, -0.20, 0.30], [0.45, 0.20, 0.30])
    assert c.is_valid(q_apart) and c.is_valid_pairwise(q_apart)
    assert c.arm_arm_distance(q_apart) > 0.1
    # switching the arm-arm pairs off makes the contact allowed (and back)
    n = c.set_pair_active("a0/", "a1/", False)
    assert n == 17 * 17
    assert c.is_valid(q) == c.is_valid_pairwise(q) == (not any(a.startswith("env") or b.startswith("env") or a[:2] == b[:2] for a, b in pairs))
    c.set_pair_active("a0/", "a1/", True)
    assert not c.is_valid(q)


def test_convex_hull_distances_bound_the_mesh_distances(dual, rng):
    """Hull distance <= exact mesh distance (a hull contains its mesh); equal sign when clearly apart."""
    c = CollisionChecker(dual)
    gm, gd = dual.geom_model, dual.geom_data
    for _ in range(5):
        q = dual.random_configuration(rng)
        dual.forward(q)
        ds = c.distances(q, arms_only=True)
        assert len(ds) == 17 * 17
        for pd in ds[::7]:
            i, j = gm.getGeometryId(pd.name1), gm.getGeometryId(pd.name2)
            req, res = coal.DistanceRequest(), coal.DistanceResult()
            M1, M2 = gd.oMg[i], gd.oMg[j]
            d_mesh = coal.distance(gm.geometryObjects[i].geometry, coal.Transform3s(M1.rotation, M1.translation),
                                   gm.geometryObjects[j].geometry, coal.Transform3s(M2.rotation, M2.translation), req, res)
            assert pd.distance <= d_mesh + 1e-6
            if pd.distance > 0:
                assert np.linalg.norm(pd.point1 - pd.point2) == pytest.approx(pd.distance, abs=1e-6)
    assert CollisionChecker(Workcell.load("panda_single")).arm_arm_distance(np.zeros(7) + 0.1) == float("inf")


def test_exact_min_distance_is_the_smallest_mesh_distance_of_all_pairs(dual, rng):
    """The hull-pruned search returns the minimum of Coal's mesh distance over every active pair (the
    exhaustive pinocchio.computeDistances), and never less than the hull distance."""
    import pinocchio as pin

    c = CollisionChecker(dual)
    gm = dual.geom_model
    gd = pin.GeometryData(gm)
    n = 0
    while n < 6:
        q = dual.random_configuration(rng)
        if not c.is_valid(q):
            continue
        n += 1
        for arms_only in (False, True):
            d = c.exact_min_distance(q, arms_only=arms_only)
            pin.computeDistances(dual.model, dual.model.createData(), gm, gd, q)
            ks = [k for k, cp in enumerate(gm.collisionPairs) if not arms_only or (
                dual.geometry_arm(cp.first) is not None and dual.geometry_arm(cp.second) is not None
                and dual.geometry_arm(cp.first) != dual.geometry_arm(cp.second))]
            assert d.distance == pytest.approx(min(gd.distanceResults[k].min_distance for k in ks), abs=1e-9)
            assert c.min_distance(q, arms_only=arms_only).distance <= d.distance + 1e-5  # GJK tolerance


def test_motion_validity_equals_a_dense_pairwise_sweep(dual, rng):
    c = CollisionChecker(dual)
    outcomes = []
    for _ in range(30):
        q0 = np.clip(dual.q_home + rng.normal(0, 0.6, dual.nq), dual.lower, dual.upper)
        q1 = np.clip(dual.q_home + rng.normal(0, 0.6, dual.nq), dual.lower, dual.upper)
        res = 0.05
        n = max(1, int(np.ceil(np.max(np.abs(q1 - q0)) / res)))
        dense = all(c.is_valid_pairwise(q0 + (q1 - q0) * i / n) for i in range(n + 1))
        assert c.motion_valid(q0, q1, res) == dense
        outcomes.append(dense)
        assert c.path_valid(np.stack([q0, 0.5 * (q0 + q1), q1]), res) == dense
    assert any(outcomes) and not all(outcomes)


@pytest.mark.parametrize("n", [1, 2, 3, 7, 16, 33])
def test_bisection_order_visits_every_interior_point_once(n):
    order = _bisection_order(n)
    assert sorted(order) == list(range(1, n))
    if n >= 4:
        assert order[0] == n // 2 or order[0] == (n + 1) // 2


def test_fitted_capsules_contain_their_geometry(dual, rng):
    for go in dual.geom_model.geometryObjects:
        if go.name.startswith("env/"):
            continue
        V = geometry_vertices(go.geometry)
        cap = fit_capsule(V)
        assert np.all(cap.contains(V)), go.name
        # not loose: no larger than the sphere around the bounding box
        assert cap.radius <= 0.5 * np.linalg.norm(np.ptp(V, axis=0)) + 1e-9
        # the Coal capsule placed by T_geometry_capsule is the same capsule
        T = cap.T_geometry_capsule
        ends = np.array([T.translation + s * cap.length / 2 * T.rotation[:, 2] for s in (-1, 1)])
        assert np.allclose(np.sort(ends, axis=0), np.sort(np.array([cap.a, cap.b]), axis=0), atol=1e-12)
    P = rng.normal(size=(50, 3))
    assert np.allclose(point_segment_distance(P, [0, 0, 0], [0, 0, 0]), np.linalg.norm(P, axis=1))


@pytest.mark.parametrize("cell", ["dual", "quad"])
def test_capsule_prefilter_is_conservative_and_exact(cell, request, rng):
    w: Workcell = request.getfixturevalue(cell)
    pre = CollisionChecker(w, capsule_prefilter=True)
    ref = CollisionChecker(w)
    n_free = 0
    for _ in range(300):
        q = w.random_configuration(rng)
        truth = ref.is_valid_pairwise(q)
        if pre.capsules_free(q):
            n_free += 1
            assert truth, "capsules apart but meshes in contact: the capsules do not contain their links"
        assert pre.is_valid(q) == truth
    assert n_free > 0 and pre.prefilter_accepts == n_free
    pre.reset_counters()
    assert pre.checks == pre.prefilter_accepts == 0


def test_capsule_prefilter_follows_the_gripper():
    w = Workcell.load("panda_dual")
    pre = CollisionChecker(w, capsule_prefilter=True)
    caps = pre.capsule_geometry_model()
    gid = w.geom_model.getGeometryId("a0/panda_leftfinger_0")
    before = caps.geometryObjects[gid].placement.translation.copy()
    w.set_gripper(0, 0.0)
    after = pre.capsule_geometry_model().geometryObjects[gid].placement.translation
    assert np.linalg.norm(after - before) == pytest.approx(0.04, abs=1e-9)


def test_carried_object_capsules_collide_where_the_objects_would(dual, rng):
    """Two hands 15 cm apart along their TCP x axes (world y), offset by half the jaw opening in x so that
    a finger of each stands on the other's capsule line: each 22 cm capsule reaches into the other arm's
    finger, while the hands themselves (thin along y) do not touch; 30 cm apart all is clear. The capsules
    are not checked against each other. The carrying checker is never more permissive than the planning
    checker (random states), and ``colliding_pairs(q, involving=...)`` gives the capsules' pairs of the
    exhaustive result."""
    from lgp_binpick.motion.checkers import CARRIED, carrying_checker, planning_checker

    plain = planning_checker(dual)
    carry = carrying_checker(dual, [0, 1], 0.22, 0.025)
    for gap, overlap in ((0.15, True), (0.30, False)):
        q = _hands_apart(dual, gap)
        xs = [dual.tcp_pose(q, k).rotation[:, 0] for k in (0, 1)]
        assert all(abs(abs(x[1]) - 1) < 1e-6 for x in xs)  # the capsules lie along world y
        assert plain.is_valid(q)
        assert carry.is_valid(q) is not overlap
        if overlap:
            hits = carry.colliding_pairs(q)
            for k, other in (("a0", "a1/"), ("a1", "a0/")):  # each capsule against the other arm, not the capsule
                assert any(f"{k}/{CARRIED}" in (a, b) and (a + b).count(CARRIED) == 1 and other in (a + b) for a, b in hits), hits
            # only the pairs of given geometries: exactly those pairs of the exhaustive result
            for names in ([f"a0/{CARRIED}"], [f"a1/{CARRIED}", "no/such_geometry"]):
                assert carry.colliding_pairs(q, involving=names) == [p for p in hits if set(p) & set(names)]
    names = [f"a0/{CARRIED}", f"a1/{CARRIED}"]
    for _ in range(300):
        q = dual.random_configuration(rng)
        assert plain.is_valid(q) or not carry.is_valid(q)
        hits = carry.colliding_pairs(q)
        assert carry.colliding_pairs(q, involving=names) == [p for p in hits if set(p) & set(names)]
    # the workcell's own geometry is untouched
    assert not any(CARRIED in g.name for g in dual.geom_model.geometryObjects)


def test_carried_capsule_resized_in_place(dual, rng):
    """set_carried moves and resizes an arm's capsule in a carrying checker: a centred one agrees with a
    checker built at that size (random states), and on the hands 15 cm apart along arm 0's TCP x axis a
    capsule reaching forward to the other arm's finger collides, one reaching backwards does not."""
    from lgp_binpick.errors import InvalidInputError
    from lgp_binpick.motion.checkers import carrying_checker, set_carried

    moved = carrying_checker(dual, [0, 1], 0.22, 0.025)
    for k in (0, 1):
        set_carried(moved, dual, k, -0.06, 0.06, 0.02)
    built = carrying_checker(dual, [0, 1], 0.12, 0.02)
    for _ in range(300):
        q = dual.random_configuration(rng)
        assert moved.is_valid(q) == built.is_valid(q)
    q = _hands_apart(dual, 0.15)
    ahead = float(np.sign(dual.tcp_pose(q, 0).rotation[1, 0]))  # +1: arm 0's TCP x points to arm 1 (world +y)
    set_carried(moved, dual, 1, -0.001, 0.001, 0.001)
    lo, hi = sorted((0.0, 0.2 * ahead))
    set_carried(moved, dual, 0, lo, hi, 0.02)
    assert not moved.is_valid(q)
    lo, hi = sorted((0.0, -0.2 * ahead))
    set_carried(moved, dual, 0, lo, hi, 0.02)
    assert moved.is_valid(q)
    with pytest.raises(InvalidInputError, match="radius"):
        set_carried(moved, dual, 0, 0.1, 0.0, 0.02)
    only0 = carrying_checker(dual, [0], 0.22, 0.025)
    with pytest.raises(InvalidInputError, match="no carried capsule for arm 1"):
        set_carried(only0, dual, 1, 0.0, 0.1, 0.02)


def test_planners_of_one_cell_share_carrying_checkers_without_mixing_sizes(dual):
    """The planners of one workcell build each carrying checker once: two planners with the same fixed
    capsules get the same checker. A planner that sizes its capsules per grasp gets its own, so after it
    shrank its capsules to nothing, the fixed 22 cm capsules still collide on the hands 15 cm apart (see
    above) and its own do not."""
    from lgp_binpick.motion.checkers import planning_checker
    from lgp_binpick.motion.linear import LinearRoundPlanner
    from lgp_binpick.types import Grasp

    plain = planning_checker(dual)
    fixed = [LinearRoundPlanner(dual, plain, carry=(0.22, 0.025)) for _ in range(2)]
    sized = LinearRoundPlanner(dual, plain, carry=(0.22, 0.025), carry_shape=lambda g: (-0.001, 0.001, 0.001))
    g = Grasp((0.45, 0.0, 0.02), 0.0, 0.02)
    own, _ = sized._checkers((0, 1), {0: g, 1: g})
    a, b = (p._checkers((0, 1))[0] for p in fixed)
    assert a is b and own is not a
    q = _hands_apart(dual, 0.15)
    assert plain.is_valid(q) and not a.is_valid(q) and own.is_valid(q)


def test_fit_carried_shrinks_only_the_capsules_that_collide_at_the_start(dual):
    """On the hands 15 cm apart (above), the 22 cm capsules reach into the other arm's finger: fit_carried
    shrinks them about the TCP until the state is valid. A checker built at the sizes it returns agrees
    (valid), the original size does not; 30 cm apart nothing collides and nothing is shrunk."""
    from lgp_binpick.motion.checkers import carrying_checker, fit_carried, planning_checker

    for gap, collides in ((0.15, True), (0.30, False)):
        q = _hands_apart(dual, gap)
        chk = carrying_checker(dual, [0, 1], 0.22, 0.025)
        start = {0: (-0.11, 0.11, 0.025), 1: (-0.11, 0.11, 0.025)}
        assert chk.is_valid(q) is not collides and planning_checker(dual).is_valid(q)
        out = fit_carried(chk, dual, q, start)
        assert chk.is_valid(q)
        if not collides:
            assert out == start
            continue
        for k in (0, 1):
            lo, hi, r = out[k]
            assert lo > -0.11 and hi < 0.11 and r < 0.025 and lo == pytest.approx(-hi)
        # both collided, so both shrank alike; a checker built at that size sees the state as valid too
        assert out[0] == out[1]
        lo, hi, r = out[0]
        assert carrying_checker(dual, [0, 1], hi - lo, r).is_valid(q)


def test_subset_checker_matches_the_whole_model_with_the_other_pairs_off(dual, rng):
    """A SubsetChecker of the pairs between arm 0 and the environment (margin 5 mm) holds only the
    geometries of those pairs and gives the verdict of the whole model with every other pair deactivated:
    on arm 0's hand lowered beside the -x bin wall (TCP 3 cm up, 0-8 cm from the wall's inner face, the
    fingers travelling towards it) at three openings, where the verdict changes with the distance and, at
    some distances, with the opening alone (the subset's fingers follow set_gripper), and on random states."""
    from lgp_binpick.collision import SubsetChecker

    gm = dual.geom_model
    pairs = [k for k, cp in enumerate(gm.collisionPairs)
             if sorted((dual.geometry_arm(cp.first), dual.geometry_arm(cp.second)), key=str) == [0, None]]
    whole = CollisionChecker(dual)
    for k in range(len(gm.collisionPairs)):
        if k in pairs:
            whole.geom_data.collisionRequests[k].security_margin = 0.005
        else:
            whole.geom_data.deactivateCollisionPair(k)
    whole.rebuild_broadphase()
    sub = SubsetChecker(dual, pairs, [0.005] * len(pairs))
    names = {gm.geometryObjects[g].name for k in pairs for g in (gm.collisionPairs[k].first, gm.collisionPairs[k].second)}
    assert {g.name for g in sub.geom_model.geometryObjects} == names and not any(n.startswith("a1/") for n in names)
    wall = gm.geometryObjects[gm.getGeometryId("env/wall_xneg")]
    face = wall.placement.translation[0] + wall.geometry.halfSide[0]
    verdicts, by_opening_differ = [], 0
    try:
        for d in np.linspace(0.0, 0.08, 17):
            r = solve_ik(dual, 0, _pose((face + d, 0.0, 0.03)))
            assert r.success
            q = dual.compose(r.q, (0,))
            at = []
            for opening in (0.0, 0.04, 0.08):
                dual.set_gripper(0, opening)
                v = whole.is_valid(q)
                assert sub.is_valid(q) == v, (d, opening)
                at.append(v)
            verdicts += at
            by_opening_differ += len(set(at)) > 1
        for _ in range(300):
            q = dual.random_configuration(rng)
            assert sub.is_valid(q) == whole.is_valid(q)
    finally:
        dual.open_grippers()
    assert True in verdicts and False in verdicts and by_opening_differ >= 2
    with pytest.raises(ValueError, match="one margin per pair"):
        SubsetChecker(dual, pairs, [0.01])


def _exact_distance(w, q, arm, env_name):
    """Smallest distance [m] between the meshes of ``arm`` and the environment box ``env_name`` at ``q``,
    with Coal on the workcell's own geometry (not through a checker and its margins)."""
    import pinocchio as pin

    gm = w.geom_model
    gd = pin.GeometryData(gm)
    data = w.model.createData()
    pin.framesForwardKinematics(w.model, data, q)
    pin.updateGeometryPlacements(w.model, data, gm, gd)
    env = gm.getGeometryId(env_name)
    ds = []
    for k, cp in enumerate(gm.collisionPairs):
        if {cp.first, cp.second} & {env} and arm in (w.geometry_arm(cp.first), w.geometry_arm(cp.second)):
            pin.computeDistance(gm, gd, k)
            ds.append(gd.distanceResults[k].min_distance)
    return min(ds)


def _bisect(f, lo: float, hi: float, target: float, steps: int = 40) -> float:
    """The upper end of the bracket, after ``steps`` halvings, of where the increasing ``f`` crosses ``target``."""
    for _ in range(steps):
        m = (lo + hi) / 2
        lo, hi = (m, hi) if f(m) < target else (lo, m)
    return hi


def test_a_wall_margin_keeps_the_arms_a_millimetre_off_the_walls_not_off_the_table(dual):
    """The hand moved toward the bin's -x wall: a state whose exact mesh distance to the wall is 0.5 mm is
    refused with a wall margin of 1 mm and accepted by the default, exact checker; 2 mm off is accepted by
    both, touching by neither. The same hand 0.5 mm above the table (the bin floor) is accepted with the
    margin: the table stays exact."""
    from lgp_binpick.errors import InvalidInputError
    from lgp_binpick.loop.config import MotionConfig
    from lgp_binpick.motion.checkers import planning_checker

    WALL_MARGIN = 0.001
    assert MotionConfig().wall_margin == 0.0
    walled, exact = planning_checker(dual, wall_margin=WALL_MARGIN), planning_checker(dual)
    wall = dual.geom_model.geometryObjects[dual.geom_model.getGeometryId("env/wall_xneg")]
    face = wall.placement.translation[0] + wall.geometry.halfSide[0]

    def at(x, y=0.0, z=0.02):
        r = solve_ik(dual, 0, _pose((x, y, z)))
        assert r.success
        return dual.compose(r.q, (0,))

    def gap(x):
        return _exact_distance(dual, at(x), 0, "env/wall_xneg")

    xs = np.linspace(face, face + 0.12, 25)  # the TCP moving into the bin: a finger crosses the wall, then clears it
    gaps = [gap(x) for x in xs]
    last = max(i for i, g in enumerate(gaps) if g < 0)
    assert last + 1 < len(xs) and gaps[last + 1] > 0.002
    lo, hi = xs[last], xs[last + 1]
    for target in (0.0005, 0.002):
        b = _bisect(gap, lo, hi, target)  # the TCP's x at the wanted exact distance
        q, d = at(b), gap(b)
        assert abs(d - target) < 5e-5
        assert exact.is_valid(q) and walled.is_valid(q) is (d > WALL_MARGIN), (target, d)
        if d < WALL_MARGIN:
            assert any("wall_xneg" in n for pair in walled.colliding_pairs(q) for n in pair)
    q_touch = at(lo)
    assert not exact.is_valid(q_touch) and not walled.is_valid(q_touch)

    cx, cy = dual.spec.bin.center
    # the TCP's height over the bin's centre with the fingertips 0.5 mm above the table
    q = at(cx, cy, _bisect(lambda z: _exact_distance(dual, at(cx, cy, z), 0, "env/table"), 0.0, 0.05, 0.0005))
    assert abs(_exact_distance(dual, q, 0, "env/table") - 0.0005) < 5e-5
    assert walled.is_valid(q) and exact.is_valid(q)
    with pytest.raises(InvalidInputError, match="wall_margin"):
        planning_checker(dual, wall_margin=-0.001)
