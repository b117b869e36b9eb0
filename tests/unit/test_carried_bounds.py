"""Two carried objects' bounds (``TogetherConfig.carried_bounds``): ``carrying_checker(bound_margin=...)``,
``set_carried_bound`` and ``bound_distance`` against independent truths: the checker's bound pair is as far
apart as the closed-form distance of the two capsules built by hand at the Pinocchio TCP poses (their axis
segments' distance less both radii), reports a collision exactly where that is under the margin, is never
turned off by ``set_carried_reference`` (the image capsules' pairs are not checked against each other then);
and a joint action whose objects' bounds touch where they are grasped is refused by the action space
(``ActionSpace.carried_apart``) while the same grasps on objects apart are not."""

from __future__ import annotations

import itertools

import numpy as np
import pinocchio as pin
import pytest
from test_carried_between import _segment_distance, _states

from lgp_binpick.collision import CapsuleFit
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.motion.checkers import (
    CARRIED,
    CARRIED_BOUND,
    bound_distance,
    bound_pairs,
    carrying_checker,
    planning_checker,
    set_carried,
    set_carried_bound,
    set_carried_reference,
)


def _fits(rng) -> dict[int, CapsuleFit]:
    """Per arm a bound off the TCP, in any direction (an L-shaped clamp's reaches 7-11 cm from the TCP)."""
    out = {}
    for k in range(3):
        a = rng.uniform(-0.08, 0.08, 3)
        out[k] = CapsuleFit(float(rng.uniform(0.02, 0.07)), a, a + rng.uniform(-0.12, 0.12, 3))
    return out


def _world_segment(w, q, k, fit):
    T = w.tcp_pose(q, k)
    return T.rotation @ fit.a + T.translation, T.rotation @ fit.b + T.translation


def _closed_form(w, q, k, j, fits) -> float:
    (a, b), (c, d) = _world_segment(w, q, k, fits[k]), _world_segment(w, q, j, fits[j])
    return _segment_distance(a, b, c, d) - fits[k].radius - fits[j].radius


def test_bound_pairs_match_the_closed_form_and_are_never_turned_off(tri, tri_space, rng):
    """On random states of panda_tri with random bounds: the checker's bound pairs are the three pairs of
    bounds and none of the image capsules against each other; each pair's distance is the closed form's; it
    is reported colliding exactly where the closed form is under the 5 mm margin, also after
    ``set_carried_reference`` at a state where the pair overlaps (it turns off only capsule pairs);
    ``bound_distance`` at the TCP poses gives the same distance."""
    w, margin = tri, 0.005
    chk = carrying_checker(w, (0, 1, 2), 0.22, 0.025, arm_margin=0.01, between=True, bound_margin=margin)
    gm, gd = chk.geom_model, chk.geom_data
    names = {k: f"{w.arm(k).name}/{CARRIED_BOUND}" for k in range(3)}
    ids = {k: gm.getGeometryId(n) for k, n in names.items()}
    pairs = bound_pairs(chk)
    assert sorted(frozenset((gm.collisionPairs[i].first, gm.collisionPairs[i].second)) for i in pairs) == sorted(
        frozenset((ids[k], ids[j])) for k, j in itertools.combinations(range(3), 2))
    capsules = {gm.getGeometryId(f"{w.arm(k).name}/{CARRIED}") for k in range(3)}
    assert not any(cp.first in capsules and cp.second in capsules for cp in gm.collisionPairs)
    for i in pairs:  # a bound is checked against the other bounds only
        assert gd.collisionRequests[i].security_margin == margin
    assert sum(cp.first in ids.values() or cp.second in ids.values() for cp in gm.collisionPairs) == len(pairs)
    pair_of = {frozenset((ids[k], ids[j])): next(i for i in pairs if {gm.collisionPairs[i].first, gm.collisionPairs[i].second}
                                                 == {ids[k], ids[j]}) for k, j in itertools.combinations(range(3), 2)}
    states = _states(w, tri_space, rng, 150)
    verdicts, off_checked = set(), False
    for n, q in enumerate(states):
        fits = _fits(rng)
        for k in range(3):
            set_carried(chk, w, k, -0.02, 0.02, 0.01)
            set_carried_bound(chk, w, k, fits[k])
        if n % 10 == 0:  # a reference where some pair overlaps: the bounds stay on all the same
            set_carried_reference(chk, q)
            off_checked |= any(_closed_form(w, q, k, j, fits) < 0 for k, j in itertools.combinations(range(3), 2))
            assert all(gd.activeCollisionPairs[i] for i in pairs)
        hits = {frozenset(p) for p in chk.colliding_pairs(q, involving=list(names.values()))}
        pin.updateGeometryPlacements(w.model, chk.data, gm, gd, q)
        for k, j in itertools.combinations(range(3), 2):
            d = _closed_form(w, q, k, j, fits)
            i = pair_of[frozenset((ids[k], ids[j]))]
            pin.computeDistance(gm, gd, i)
            if d > 0:  # Coal's capsule distance is exact apart; overlapping, its sign is what counts
                assert gd.distanceResults[i].min_distance == pytest.approx(d, abs=1e-6)
                Tk, Tj = w.tcp_pose(q, k).homogeneous, w.tcp_pose(q, j).homogeneous
                assert bound_distance(fits[k], Tk, fits[j], Tj) == pytest.approx(d, abs=1e-6)
            if abs(d - margin) > 1e-6:
                hit = frozenset((names[k], names[j])) in hits
                assert hit == (d < margin)
                verdicts.add(hit)
    assert verdicts == {True, False} and off_checked


def test_a_bound_needs_a_checker_built_with_bounds_and_a_radius(tri):
    plain = carrying_checker(tri, (0, 1), 0.22, 0.025)
    with pytest.raises(InvalidInputError, match="no carried bound for arm 0"):
        set_carried_bound(plain, tri, 0, CapsuleFit(0.02, np.zeros(3), np.ones(3) * 0.01))
    with pytest.raises(InvalidInputError, match="bound_margin must be"):
        carrying_checker(tri, (0, 1), 0.22, 0.025, bound_margin=-0.01)
    chk = carrying_checker(tri, (0, 1), 0.22, 0.025, bound_margin=0.0)
    with pytest.raises(InvalidInputError, match="radius > 0"):
        set_carried_bound(chk, tri, 1, CapsuleFit(0.0, np.zeros(3), np.zeros(3)))


def test_a_joint_action_whose_objects_touch_where_grasped_is_refused(tri, tri_space):
    """Each two-arm action of the grid feasible without the test, with bounds of 7 cm radius round its
    grasps' TCPs: refused by ``carried_apart`` exactly where the closed-form distance of the two bounds is
    under the 5 mm margin (grasps 12 cm apart), kept where it is not (15.6 cm and more): both verdicts occur."""
    from lgp_binpick.task import ActionSpace

    fit = CapsuleFit(0.07, np.array([0.0, 0.0, -0.01]), np.array([0.0, 0.0, 0.01]))
    fresh = ActionSpace.build(tri, planning_checker(tri), [c.grasp for c in tri_space.candidates[0]] +
                              [c.grasp for c in tri_space.candidates[1]])
    fresh.carried_apart = lambda a, b: bound_distance(fit, a.T_world_tcp(), fit, b.T_world_tcp()) >= 0.005
    plain = ActionSpace.build(tri, planning_checker(tri), [c.grasp for c in tri_space.candidates[0]] +
                              [c.grasp for c in tri_space.candidates[1]])
    seen = set()
    for ca, cb in itertools.product(fresh.candidates[0], fresh.candidates[1]):
        pa = next(c for c in plain.candidates[0] if c.grasp is ca.grasp)
        pb = next(c for c in plain.candidates[1] if c.grasp is cb.grasp)
        if not plain.feasible((pa, pb)):
            continue
        T_a, T_b = ca.grasp.T_world_tcp(), cb.grasp.T_world_tcp()
        # the closed form: the two axes are along the TCP z (the approach), each 2 cm long
        d = _segment_distance(T_a[:3, 3] - 0.01 * T_a[:3, 2], T_a[:3, 3] + 0.01 * T_a[:3, 2],
                              T_b[:3, 3] - 0.01 * T_b[:3, 2], T_b[:3, 3] + 0.01 * T_b[:3, 2]) - 0.14
        assert fresh.feasible((ca, cb)) == (d >= 0.005)
        seen.add(d >= 0.005)
    assert seen == {True, False}
