"""The scene's objects in the goal planner's checks: the timed motion against the other objects (Coal).

The optimiser's collision model holds the arms, the table and the cell's walls and obstacles, not the objects
on the table. :func:`check_objects` checks the assembled plan of a goal against them, outside CasADi, on the
exact geometry: every arm link's collision mesh (the workcell's Coal model, the one the loop's checker uses,
fingers at the commanded opening) and every object's collision geometry (:meth:`~lgp_binpick.objects.
ObjectSpec.collision_geometries`, the model of the problem's placement check), sampled along every segment at
most ``resolution`` [rad] apart in any joint.

Who holds what follows the plan's gripper commands: a command of 0 closes an arm on the object of its grasp
(``plan.action.grasps[k].object_id``), which from then on is *attached* to that arm's TCP at the pose it had
when the hand closed (``T_tcp_object = T_world_tcp⁻¹ · T_world_object``), and a command that opens the hand
again leaves it where the hand let go (or attached to another arm that still holds it: the handover). So

- each arm is checked against every object it does not hold, and
- each carried object against the objects that nobody holds and the arms that do not hold it,

except an arm and the object of its own grasp around the contact: in the phase before and the phase of the
close command (the fingers straddle it on the way down) and in the phase of the open command and the phase
after it (they leave it on the way up). While an object is put down (the phase before its carrier's open
command and that one) a contact whose normal lies within 30° of vertical is its support's (the tray's floor,
an object it is stacked on; the lowering's retimed spline dips a few millimetres below its end knot) and is
not counted; one from the side (a wall, a neighbour) is. The table is not checked against the carried object
(it leaves and reaches the table). A pair counts as colliding when Coal finds it deeper than ``tolerance`` [m] (settled
objects rest against each other).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Cosine of the largest angle from vertical of a contact normal that is a support's (the placing contact) [-]:
#: 30 degrees.
SUPPORT_COS = float(np.cos(np.radians(30.0)))


@dataclass(frozen=True)
class ObjectHit:
    """The first collision :func:`check_objects` found.

    Attributes:
        name: ``collision/<a>-object<i>`` (an arm and an object) or ``collision/object<i>-object<j>`` (the
            carried object ``i`` and another).
        phase: the segment's phase.
        time: time into the segment [s].
        depth: penetration depth [m] (Coal's, beyond the tolerance).
        geometry: the arm's geometry (``a0/panda_hand_0``...) or the carried object's kind.
        object_kind: the kind of the object hit.
        part: the index of the part hit among the object's collision geometries (a tray's 0 is its floor).
    """

    name: str
    phase: str
    time: float
    depth: float
    geometry: str
    object_kind: str
    part: int = 0

    @property
    def message(self) -> str:
        return (f"phase {self.phase!r}: {self.name} ({self.geometry} hits the {self.object_kind} (part {self.part}), "
                f"{1e3 * self.depth:.1f} mm deep, at t = {self.time:.2f} s)")


def _coal_tf(M: np.ndarray):
    import coal

    return coal.Transform3s(np.asarray(M[:3, :3], float), np.asarray(M[:3, 3], float))


class _Body:
    """Coal geometries of one object, in its frame, with a bounding sphere (centre in the object frame) [m]."""

    def __init__(self, spec):
        self.parts = []
        pts = []
        for g, T in spec.collision_geometries():
            g.computeLocalAABB()
            c = T[:3, :3] @ np.asarray(g.aabb_center) + T[:3, 3]
            self.parts.append((g, np.asarray(T, float), c, float(g.aabb_radius)))
            pts.append((c, float(g.aabb_radius)))
        centre = np.mean([c for c, _ in pts], axis=0)
        self.centre = centre
        self.radius = max(float(np.linalg.norm(c - centre)) + r for c, r in pts)


def check_objects(workcell, problem, plan, q_rest=None, resolution: float = 0.02,
                  tolerance: float = 0.001) -> ObjectHit | None:
    """The first collision of the plan's motion with the problem's objects, or None (see the module docstring).

    Args:
        workcell: the cell (its finger openings are restored afterwards).
        problem: the objects and their poses at the start of the plan.
        plan: the :class:`~lgp_binpick.types.RoundPlan`.
        q_rest: full configuration of the arms the plan does not move [rad] (home by default).
        resolution: largest joint step between two checked configurations [rad].
        tolerance: penetration depth that does not count [m].
    """
    import coal

    w = workcell
    q_full = w.q_home.copy() if q_rest is None else np.array(q_rest, float)
    bodies = {o.id: _Body(problem.spec(o)) for o in problem.objects}
    kinds = {o.id: o.kind for o in problem.objects}
    pose = {o.id: np.array(o.T_world_object, float) for o in problem.objects}
    grasps = plan.action.grasps
    target = {k: (g.object_id if g is not None else None) for k, g in enumerate(grasps)}
    phases = [s.phase for s in plan.segments]
    skip, placing = _contact_phases(plan, target)
    holders: dict[int, list[int]] = {}  # object id -> arms holding it, the first carries it
    attach: dict[int, np.ndarray] = {}  # object id -> T_tcp_object of its carrier
    geoms = {k: [g for g in range(len(w.geom_model.geometryObjects)) if w.geometry_arm(g) == k]
             for k in range(w.n_arms)}
    bound = {}  # geometry id -> (AABB centre in its frame, radius) [m]
    for gid in (g for gs in geoms.values() for g in gs):
        gg = w.geom_model.geometryObjects[gid].geometry
        gg.computeLocalAABB()
        bound[gid] = (np.asarray(gg.aabb_center, float), float(gg.aabb_radius))
    req = coal.CollisionRequest()  # (Coal has no negative margin for meshes: the contacts' depths are compared)
    req.enable_contact = True
    req.num_max_contacts = 64
    saved = [w.gripper_opening(k) for k in range(w.n_arms)]

    def tcp(k: int) -> np.ndarray:
        return np.array(w.data.oMf[w.arms[k].tcp_frame_id].homogeneous)

    def collide(g1, M1, g2, M2, sideways: bool = False) -> float | None:
        res = coal.CollisionResult()
        if not coal.collide(g1, _coal_tf(M1), g2, _coal_tf(M2), req, res):
            return None
        contacts = [res.getContact(i) for i in range(res.numContacts())]
        if sideways:  # the placing contact: what it is put down on pushes up, not sideways
            contacts = [c for c in contacts if abs(float(np.asarray(c.normal)[2])) < SUPPORT_COS]
        depth = max((abs(float(c.penetration_depth)) for c in contacts), default=0.0)
        return depth if depth > tolerance else None

    def body_hits(b1: _Body, M1: np.ndarray, b2: _Body, M2: np.ndarray, sideways: bool) -> tuple[float, int] | None:
        c1, c2 = M1[:3, :3] @ b1.centre + M1[:3, 3], M2[:3, :3] @ b2.centre + M2[:3, 3]
        if np.linalg.norm(c1 - c2) > b1.radius + b2.radius:
            return None
        for g1, T1, _, _ in b1.parts:
            for i2, (g2, T2, _, _) in enumerate(b2.parts):
                d = collide(g1, M1 @ T1, g2, M2 @ T2, sideways)
                if d is not None:
                    return d, i2
        return None

    try:
        for seg_i, seg in enumerate(plan.segments):
            arms = seg.trajectory.arms
            for k, g in zip(arms, seg.gripper or (None,) * len(arms), strict=True):
                if g is None:
                    continue
                w.set_gripper(k, min(max(float(g), 0.0), w.spec.gripper.max_opening))
                o = target.get(k)
                if o is None or o not in pose:
                    continue
                w.forward(q_full)
                if g <= 1e-9 and k not in holders.get(o, []):  # the hand closes on its object
                    if not holders.get(o):
                        attach[o] = np.linalg.inv(tcp(k)) @ pose[o]
                    holders.setdefault(o, []).append(k)
                elif g > 1e-9 and k in holders.get(o, []):  # it opens: the object stays, or goes to the other hand
                    if holders[o][0] == k:
                        pose[o] = tcp(k) @ attach[o]
                    holders[o].remove(k)
                    if holders[o]:
                        attach[o] = np.linalg.inv(tcp(holders[o][0])) @ pose[o]
            for t, q in _samples(seg.trajectory, resolution):
                q_full = w.compose(q, arms, q_full)
                w.forward(q_full)
                carried = {o: hs[0] for o, hs in holders.items() if hs}
                for o, k in carried.items():
                    pose[o] = tcp(k) @ attach[o]
                for k in arms:
                    for o, b in bodies.items():
                        if k in holders.get(o, []) or (target.get(k) == o and seg_i in skip.get(k, ())):
                            continue
                        M = pose[o]
                        cw = M[:3, :3] @ b.centre + M[:3, 3]
                        for gid in geoms[k]:
                            go = w.geom_model.geometryObjects[gid]
                            Mg = np.array(w.geom_data.oMg[gid].homogeneous)
                            c0, r0 = bound[gid]
                            if np.linalg.norm(Mg[:3, :3] @ c0 + Mg[:3, 3] - cw) > b.radius + r0:
                                continue
                            for i2, (g2, T2, _, _) in enumerate(b.parts):
                                d = collide(go.geometry, Mg, g2, M @ T2)
                                if d is not None:
                                    return ObjectHit(f"collision/{w.arms[k].name}-object{o}", phases[seg_i], float(t),
                                                     d, go.name, kinds[o], i2)
                for o in carried:
                    for o2, b2 in bodies.items():
                        if o2 == o or o2 in carried:
                            continue
                        hit = body_hits(bodies[o], pose[o], b2, pose[o2], seg_i in placing.get(carried[o], ()))
                        if hit is not None:
                            return ObjectHit(f"collision/object{o}-object{o2}", phases[seg_i], float(t), hit[0],
                                             kinds[o], kinds[o2], hit[1])
        return None
    finally:
        for k, op in enumerate(saved):
            w.set_gripper(k, op)


def _contact_phases(plan, target: dict) -> tuple[dict[int, set[int]], dict[int, set[int]]]:
    """Per arm, the segment indices in which it is not checked against its own grasp's object (the one before
    and the one of each close command (0), the one of each later open command and the one after it), and those
    in which it puts its object down (the one before each open command and that one)."""
    out: dict[int, set[int]] = {}
    placing: dict[int, set[int]] = {}
    n = len(plan.segments)
    closed = {k: False for k in target}
    for i, seg in enumerate(plan.segments):
        for k, g in zip(seg.trajectory.arms, seg.gripper or (None,) * len(seg.trajectory.arms), strict=True):
            if g is None or target.get(k) is None:
                continue
            if g <= 1e-9:
                out.setdefault(k, set()).update(j for j in (i - 1, i) if 0 <= j < n)
                closed[k] = True
            elif closed[k]:
                out.setdefault(k, set()).update(j for j in (i, i + 1) if 0 <= j < n)
                placing.setdefault(k, set()).update(j for j in (i - 1, i) if 0 <= j < n)
                closed[k] = False
    return out, placing


def _samples(traj, resolution: float):
    """(time [s], q) along a timed trajectory, about ``resolution`` [rad] apart in the joint that moves most: its
    samples thinned to that step, with straight joint steps added between two that lie farther apart."""
    q, t = traj.q, traj.t
    last, last_t = q[0], float(t[0])
    yield last_t, q[0]
    for i in range(1, len(t)):
        step = float(np.max(np.abs(q[i] - last)))
        if step < resolution and i < len(t) - 1:
            continue
        n = max(1, int(np.ceil(step / resolution)))
        for s in range(1, n + 1):
            a = s / n
            yield float((1 - a) * last_t + a * t[i]), (1 - a) * last + a * q[i]
        last, last_t = q[i], float(t[i])
