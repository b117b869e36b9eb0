"""The collision checkers of the loop's motion planning: margins between arms and walls, carried objects.

:func:`planning_checker` (every pair, a safety margin between different arms and between an arm and a bin
wall), :func:`carrying_checker` (with a capsule per arm standing in for the object it carries,
:data:`CARRIED`; :func:`set_carried`, :func:`fit_carried` size it, :func:`set_carried_reference` turns off
the pairs that collide where the objects lay; with ``bound_margin``, a bound of each whole seen object,
:data:`CARRIED_BOUND`, checked against the other bounds and never turned off: :func:`set_carried_bound`,
:func:`bound_distance`), :func:`arm_arm_checker` (the pairs of
different arms only) and :func:`check_margins` (``MotionConfig.arm_margin``, ``wall_margin``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from lgp_binpick.collision import CapsuleFit, CollisionChecker, ExtendedChecker
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.workcell import Workcell


def planning_checker(workcell: Workcell, arm_margin: float = 0.01, wall_margin: float = 0.0) -> CollisionChecker:
    """A checker of every pair, exact for self pairs and an arm against the table, with a safety margin
    ``arm_margin`` [m] between different arms (MuJoCo collides the links' convex hulls, a few millimetres
    proud of the meshes that Coal checks) and ``wall_margin`` [m] between an arm and a bin or tray wall
    (:attr:`PipelineConfig.motion.wall_margin`)."""
    owner = [workcell.geometry_arm(g) for g in range(len(workcell.geom_model.geometryObjects))]
    return _with_margins(CollisionChecker(workcell, margin=0.0), owner, arm_margin,
                            _wall_ids(workcell), wall_margin)


def _wall_ids(workcell: Workcell) -> frozenset[int]:
    """The geometry ids of the bin's and the trays' walls (every environment geometry but the table)."""
    return frozenset(g for name, g in workcell.env_geometry_ids.items() if name != "table")


def _with_margins(chk: CollisionChecker, owner: Sequence[int | None], arm_margin: float,
                     walls: frozenset[int] = frozenset(), wall_margin: float = 0.0) -> CollisionChecker:
    """``chk`` with the security margin ``arm_margin`` [m] on every pair of geometries of two different arms
    (``owner``: the arm of each geometry of its model, None for the environment) and ``wall_margin`` [m] on
    every pair of an arm's geometry and one of ``walls`` (geometry ids), its broadphase rebuilt for the new
    margins."""
    check_margins(arm_margin, wall_margin)
    for k, cp in enumerate(chk.geom_model.collisionPairs):
        a1, a2 = owner[cp.first], owner[cp.second]
        if a1 is not None and a2 is not None and a1 != a2:
            chk.geom_data.collisionRequests[k].security_margin = float(arm_margin)
        elif (cp.first in walls and a2 is not None) or (cp.second in walls and a1 is not None):  # walls: no arm's
            chk.geom_data.collisionRequests[k].security_margin = float(wall_margin)
    chk.rebuild_broadphase()
    return chk


#: name of the capsule standing in for the object an arm carries (after the arm's prefix, ``a0/``)
CARRIED = "carried_object"

def carrying_checker(workcell: Workcell, arms: Sequence[int], length: float, radius: float,
                     arm_margin: float = 0.01, wall_margin: float = 0.0, between: bool = False,
                     bound_margin: float | None = None) -> CollisionChecker:
    """:func:`planning_checker` plus, for each arm of ``arms``, a capsule for the object it carries.

    The planner does not know the shape of a detected object. The capsule is a stand-in of ``length`` x
    ``radius`` [m], centred at the arm's TCP, along the TCP's x axis: across the jaws and the approach, as
    an elongated object gripped across its width lies. It is checked against every geometry of the other
    arms, with ``arm_margin`` [m]. Not against the table or the bin (the object leaves the bin floor during
    the lift) nor its own arm. Its fingers follow the workcell's gripper openings (an
    :class:`~lgp_binpick.collision.ExtendedChecker`), as the planning checker's do. With ``between``, also against the other arms' capsules (with ``arm_margin``);
    without, not: at the start of the transfer the objects hang where they lay in the bin, apart, and
    capsules that overlap there are false alarms (with those pairs and nothing to turn them off, four arms
    over one bin acted together in 40 % of the rounds instead of 57.5 %; :func:`set_carried_reference` turns
    off the pairs that collide where the objects lay). :func:`set_carried` resizes a capsule in place.

    With ``bound_margin`` [m] (not None), the carried objects are kept apart by a second capsule per arm
    instead, :data:`CARRIED_BOUND`, sized by :func:`set_carried_bound` to hold the whole seen object
    (:func:`~lgp_binpick.perception.proposals.carried_points`), checked only against the other arms'
    bounds, with ``bound_margin`` (the capsules of :data:`CARRIED` are then not checked against each other,
    ``between`` or not). :func:`set_carried_reference` never turns a bound's pair off: a joint action whose
    objects' bounds touch at the grasp state is refused before it is planned
    (:attr:`~lgp_binpick.task.ActionSpace.carried_apart`).
    """
    import coal
    import pinocchio as pin

    arms = sorted({int(a) for a in arms})
    if not (np.isfinite(length) and np.isfinite(radius) and length > 0 and radius > 0):
        raise InvalidInputError(f"the carried-object capsule needs length > 0 and radius > 0 [m], got {length}, {radius}")
    saved = [workcell.gripper_opening(k) for k in range(workcell.n_arms)]
    try:
        workcell.open_grippers()
        gm = workcell.geom_model.copy()
    finally:
        for k, o in enumerate(saved):
            workcell.set_gripper(k, o)
    n0 = len(gm.geometryObjects)
    owner = [workcell.geometry_arm(g) for g in range(n0)]
    for k in arms:
        f = workcell.model.frames[workcell.arm(k).tcp_frame_id]
        T = f.placement * pin.SE3(pin.utils.rpyToMatrix(0.0, np.pi / 2, 0.0), np.zeros(3))  # capsule z = TCP x
        gm.addGeometryObject(pin.GeometryObject(f"{workcell.arm(k).name}/{CARRIED}", f.parentJoint, f.parentFrame, T,
                                                coal.Capsule(float(radius), float(length))))
        owner.append(k)
    n1 = len(owner)
    if bound_margin is not None:
        if not (np.isfinite(bound_margin) and bound_margin >= 0):
            raise InvalidInputError(f"bound_margin must be a finite distance >= 0 [m], got {bound_margin}")
        for k in arms:  # a point-sized bound until set_carried_bound sizes it
            f = workcell.model.frames[workcell.arm(k).tcp_frame_id]
            gm.addGeometryObject(pin.GeometryObject(f"{workcell.arm(k).name}/{CARRIED_BOUND}", f.parentJoint, f.parentFrame,
                                                    f.placement, coal.Capsule(1e-4, 2e-4)))
            owner.append(k)
    for i in range(n0, n1):  # each capsule against the geometries of the other arms
        for g in range(n0):
            if owner[g] is not None and owner[g] != owner[i]:
                gm.addCollisionPair(pin.CollisionPair(g, i))
        for j in range(n0, i) if between and bound_margin is None else ():  # and against the other capsules
            gm.addCollisionPair(pin.CollisionPair(j, i))
    for i in range(n1, len(owner)):  # each bound against the other bounds only
        for j in range(n1, i):
            gm.addCollisionPair(pin.CollisionPair(j, i))
    chk = _with_margins(ExtendedChecker(workcell, gm), owner, arm_margin, _wall_ids(workcell), wall_margin)
    if bound_margin is not None:
        for k in bound_pairs(chk):
            chk.geom_data.collisionRequests[k].security_margin = float(bound_margin)
        chk.rebuild_broadphase()
    return chk


#: name of the capsule holding the whole seen object an arm carries (after the arm's prefix), checked
#: against the other arms' (:func:`carrying_checker`'s ``bound_margin``)
CARRIED_BOUND = "carried_bound"


def bound_pairs(checker: CollisionChecker) -> list[int]:
    """The indices of the collision pairs of ``checker`` between two carried objects' bounds
    (:data:`CARRIED_BOUND`)."""
    gm = checker.geom_model
    ids = {g for g, go in enumerate(gm.geometryObjects) if go.name.endswith(f"/{CARRIED_BOUND}")}
    return [k for k, cp in enumerate(gm.collisionPairs) if cp.first in ids and cp.second in ids]


def set_carried_bound(checker: CollisionChecker, workcell: Workcell, arm: int, fit: CapsuleFit | None) -> None:
    """Set the bound of the object ``arm`` carries in a :func:`carrying_checker` built with ``bound_margin``,
    in place: ``fit``, a capsule in the arm's TCP frame (:func:`~lgp_binpick.collision.fit_capsule` of
    :func:`~lgp_binpick.perception.proposals.carried_points`); None: a point at the TCP (no seen object:
    the arm's :data:`CARRIED` capsule still stands in for it against the other arms)."""

    name = f"{workcell.arm(arm).name}/{CARRIED_BOUND}"
    if not checker.geom_model.existGeometryName(name):
        raise InvalidInputError(f"the checker has no carried bound for arm {arm} (built without bound_margin, or for other arms)")
    go = checker.geom_model.geometryObjects[checker.geom_model.getGeometryId(name)]
    f = workcell.model.frames[workcell.arm(arm).tcp_frame_id]
    if fit is None:
        go.placement, radius, half = f.placement, 1e-4, 1e-4
    else:
        if not (np.isfinite(fit.radius) and fit.radius > 0):
            raise InvalidInputError(f"a carried bound needs a radius > 0 [m], got {fit.radius}")
        go.placement, radius, half = f.placement * fit.T_geometry_capsule, fit.radius, max(1e-4, 0.5 * fit.length)
    cap = go.geometry
    cap.radius = float(radius)
    cap.halfLength = float(half)
    cap.computeLocalAABB()


def set_carried(checker: CollisionChecker, workcell: Workcell, arm: int, x_lo: float, x_hi: float,
                radius: float) -> None:
    """Resize the capsule of ``arm`` in a :func:`carrying_checker` in place: the segment from ``x_lo`` to
    ``x_hi`` [m] along the TCP's x axis, of ``radius`` [m] (as :func:`~lgp_binpick.perception.proposals.
    carried_extent` measures it). The checker's broadphase sees the change at its next query."""
    import pinocchio as pin

    if not (np.isfinite([x_lo, x_hi, radius]).all() and x_hi >= x_lo and radius > 0):
        raise InvalidInputError(f"a carried capsule needs x_lo <= x_hi and radius > 0 [m], got {x_lo}, {x_hi}, {radius}")
    name = f"{workcell.arm(arm).name}/{CARRIED}"
    if not checker.geom_model.existGeometryName(name):
        raise InvalidInputError(f"the checker has no carried capsule for arm {arm} (it was built for other arms)")
    go = checker.geom_model.geometryObjects[checker.geom_model.getGeometryId(name)]
    f = workcell.model.frames[workcell.arm(arm).tcp_frame_id]
    go.placement = f.placement * pin.SE3(pin.utils.rpyToMatrix(0.0, np.pi / 2, 0.0), np.array([0.5 * (x_lo + x_hi), 0.0, 0.0]))
    cap = go.geometry
    cap.radius = float(radius)
    cap.halfLength = max(1e-4, 0.5 * float(x_hi - x_lo))
    cap.computeLocalAABB()


def bound_distance(fit_a: CapsuleFit, T_world_a: np.ndarray, fit_b: CapsuleFit, T_world_b: np.ndarray) -> float:
    """The distance [m] between two carried objects' bounds (capsules in their TCP frames, as
    :func:`set_carried_bound` takes them) with their TCPs at ``T_world_a``, ``T_world_b`` (4, 4) (e.g. the
    grasp poses: where the objects lie); negative where they overlap (Coal's signed distance)."""
    import coal
    import pinocchio as pin

    def shape(fit: CapsuleFit, T: np.ndarray):
        T_world = pin.SE3(np.asarray(T, float)) * fit.T_geometry_capsule
        return coal.Capsule(float(fit.radius), max(2e-4, fit.length)), coal.Transform3s(T_world.rotation, T_world.translation)

    (ga, Ta), (gb, Tb) = shape(fit_a, T_world_a), shape(fit_b, T_world_b)
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    req.enable_signed_distance = True
    return float(coal.distance(ga, Ta, gb, Tb, req, res))


def carried_pairs(checker: CollisionChecker) -> list[int]:
    """The indices of the collision pairs of ``checker`` that involve a carried capsule (:data:`CARRIED`)."""
    cache = checker.__dict__.get("_carried_pairs")
    if cache is None:
        gm = checker.geom_model
        ids = {g for g, go in enumerate(gm.geometryObjects) if go.name.endswith(f"/{CARRIED}")}
        cache = checker._carried_pairs = [k for k, cp in enumerate(gm.collisionPairs) if cp.first in ids or cp.second in ids]
    return cache


def set_carried_reference(checker: CollisionChecker, q_ref: np.ndarray | None, slack: float = 0.005) -> list[tuple[str, str]]:
    """Judge each pair of a carried capsule in ``checker`` relative to ``q_ref`` (nq,) [rad], the state where the
    real objects are known to touch none of the geometries they are checked against: the round's grasp state
    (each object lies where it lay in the bin, between its open fingers; the others lie apart or, where they
    touch there, are lifted together).

    A pair at least its margin apart there keeps its margin. A pair closer than its margin there, ``d_ref``
    [m] apart, may come ``slack`` [m] closer than that but not touch: its margin becomes ``d_ref - slack``.
    A pair closer than ``slack`` there (touching, or a capsule larger than its object on that side) is not
    checked in the round: it could only raise false alarms (the other pairs stay at full size, which
    :func:`fit_carried`'s shrinking does not keep). The capsules' sizes must be set first
    (:func:`set_carried`); margins only shrink from those the broadphase was built with, so it stays
    conservative. ``q_ref`` None: every pair on at its own margin (no reference). Returns the names of the
    pairs turned off."""
    import pinocchio as pin

    gm, gd = checker.geom_model, checker.geom_data
    pairs = carried_pairs(checker)
    base = checker.__dict__.get("_carried_margins")
    if base is None:  # the margins the checker was built with (kept: this function narrows them)
        base = checker._carried_margins = [gd.collisionRequests[k].security_margin for k in pairs]
    if q_ref is not None:
        pin.updateGeometryPlacements(checker.model, checker.data, gm, gd, np.asarray(q_ref, float))
    off = []
    for k, m in zip(pairs, base, strict=True):
        gd.activateCollisionPair(k)
        gd.collisionRequests[k].security_margin = m
        if q_ref is None or not pin.computeCollision(gm, gd, k):
            continue
        pin.computeDistance(gm, gd, k)
        d = float(gd.distanceResults[k].min_distance)
        if d > slack:
            gd.collisionRequests[k].security_margin = d - slack
        else:
            gd.deactivateCollisionPair(k)
            off.append(k)
    cps, gos = gm.collisionPairs, gm.geometryObjects
    return [(gos[cps[k].first].name, gos[cps[k].second].name) for k in off]


def fit_carried(checker: CollisionChecker, workcell: Workcell, q: np.ndarray, shapes: dict[int, tuple[float, float, float]],
                shrink: float = 0.8, steps: int = 8) -> dict[int, tuple[float, float, float]]:
    """Shrink, about each TCP, the carried capsules that collide at ``q`` until ``q`` is valid (``shapes``: arm
    -> its capsule (x_lo, x_hi, radius) [m] as set now). ``q`` is where the objects were lifted together,
    straight up from where they lay apart in the bin: the real objects do not touch the other hands there,
    so a capsule that does is larger than its object. Each step scales the offending capsules by ``shrink``;
    after ``steps`` they are left at the last size. Returns the sizes set."""
    names = {k: f"{workcell.arm(k).name}/{CARRIED}" for k in shapes}
    hits = checker.colliding_pairs(q, involving=list(names.values()))  # only the capsules' pairs
    bad = [k for k in shapes if any(names[k] in pair for pair in hits)]
    out = dict(shapes)
    for i in range(1, steps + 1):
        if not bad or checker.is_valid(q):
            break
        for k in bad:
            lo, hi, r = shapes[k]
            out[k] = (lo * shrink ** i, hi * shrink ** i, max(r * shrink ** i, 1e-4))
            set_carried(checker, workcell, k, *out[k])
    return out


def arm_arm_checker(workcell: Workcell, margin: float = 0.01) -> CollisionChecker:
    """A checker of the pairs between different arms only, with a safety ``margin`` [m].

    MuJoCo collides the convex hulls of the link meshes, which stand a few millimetres proud of the meshes
    Coal checks exactly; two arms that pass within the margin are treated as colliding.
    """
    chk = CollisionChecker(workcell, margin=margin)
    for cp_k, cp in enumerate(workcell.geom_model.collisionPairs):
        a1, a2 = workcell.geometry_arm(cp.first), workcell.geometry_arm(cp.second)
        if a1 is None or a2 is None or a1 == a2:
            chk.geom_data.deactivateCollisionPair(cp_k)
    return chk


def check_margins(arm_margin: float, wall_margin: float) -> None:
    """Raise :class:`~lgp_binpick.errors.InvalidInputError` unless both safety margins are finite distances
    >= 0 [m] (``MotionConfig``, :func:`~lgp_binpick.motion.checkers.planning_checker`, :func:`~lgp_binpick.motion.checkers.carrying_checker`)."""
    for name, m in (("arm_margin", arm_margin), ("wall_margin", wall_margin)):
        if not (np.isfinite(m) and m >= 0):
            raise InvalidInputError(f"{name} must be a finite distance >= 0 [m], got {m}")
