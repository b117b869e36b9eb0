"""Collision geometry for the optimiser: spheres on the arms, a plane and capsules for the environment.

* **Arm spheres**: each Panda link's surface (its STL collision mesh in its parent joint's frame, the way
  Pinocchio places it; for a finger its four URDF boxes *and* ``finger.stl``, every triangle swept over the
  finger travel) is cut into ``n`` slabs along its principal axis; each triangle is clipped to each slab and
  the clipped vertices of a slab get the smallest sphere found by a minimax fit (Nelder-Mead on
  ``max_i |v_i - c|``), the radius then set to the largest distance. A sphere contains the convex hull of its
  slab's clipped surface, so the union contains every point of the surface *by construction*
  (:mod:`lgp_binpick.motion.model_check` measures it on a dense grid: 0 mm on every link). Fitting to the
  mesh vertices only, as before, left triangles that span two slabs up to 64 mm (link 5), 31 mm (hand)
  outside both spheres, more than the optimiser's margins (``lgp-binpick bench collision --model-check``).
* **Environment**: the table top is the plane ``z = table_top``; each bin wall (a thin box) is covered by
  horizontal capsules stacked over its height (radius: half the diagonal of a cross-section piece, so the box
  lies inside their union). The cell's obstacles are covered the same way (:func:`box_capsules`): a box by
  capsules along its longest edge over a grid of near-square cross-section pieces, a cylinder by one capsule
  on its axis, a mesh by the cover of its bounding box in its own frame. An arm whose base does not stand
  on the table top (:meth:`~lgp_binpick.cell.CellSpec.base_on_table`) gets no table plane, which would cut
  through it, but the capsule cover of the table's bounding box (capsules named ``table_cover_*``, gated for
  those arms only).
* **Distances** (all smooth where it matters, differentiable almost everywhere):
  sphere-sphere ``|c1 - c2| - r1 - r2``; sphere-plane ``c_z - z0 - r``; sphere-capsule
  ``|c - proj_seg(c)| - r - r_c``. Many pair distances are folded into one constraint with the soft minimum
  ``softmin_β(d) = -1/β log Σ exp(-β d_i) <= min_i d_i``, which is conservative: ``softmin >= margin``
  implies every ``d_i >= margin``.
* **Gating**: a sphere on link ``l`` of arm ``k`` stays within ``reach`` [m] (the largest distance seen over
  random configurations, plus a slack) of its arm's shoulder (the origin of joint 2, fixed on joint 1's axis).
  A pair whose reach balls cannot come within ``gate`` [m] is dropped, and so is a sphere that cannot come near
  an environment element. On ``panda_dual`` this removes the base links of both arms.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import casadi as cs
import coal
import numpy as np
import pinocchio as pin
from scipy.optimize import minimize

from lgp_binpick import assets
from lgp_binpick.workcell import PANDA_FINGER_TRAVEL, Workcell

log = logging.getLogger(__name__)

#: Spheres per link (Panda collision meshes; the hand is wide along its y axis). More spheres per link barely
#: tighten the model (the slabs of a link are as thick as the link), except link 7 (1 -> 2: surface points
#: 22 -> 11 mm inside the union in the median) and the hand (3 -> 4: 14 -> 12 mm).
DEFAULT_SPHERES_PER_LINK = {
    "panda_link0": 2,
    "panda_link1": 2,
    "panda_link2": 2,
    "panda_link3": 2,
    "panda_link4": 2,
    "panda_link5": 3,
    "panda_link6": 2,
    "panda_link7": 2,
    "panda_hand": 4,
    "panda_leftfinger": 2,
    "panda_rightfinger": 2,
}


@dataclass(frozen=True)
class Sphere:
    """A sphere fixed to a joint frame.

    Attributes:
        arm: arm index.
        link: unprefixed link name (``panda_link4``).
        joint_id: Pinocchio id of the joint frame it is fixed to (0: the world).
        center: centre in that joint frame (3,) [m].
        radius: [m].
    """

    arm: int
    link: str
    joint_id: int
    center: np.ndarray
    radius: float


@dataclass(frozen=True)
class Capsule:
    """A capsule fixed in the world: the points within ``radius`` [m] of the segment p0-p1 [m]."""

    name: str
    p0: np.ndarray
    p1: np.ndarray
    radius: float


@dataclass(frozen=True)
class SphereModel:
    """The optimiser's collision model of a workcell.

    Attributes:
        spheres: all arm spheres.
        table_z: height of the table plane [m].
        capsules: the bin walls, tray walls and obstacles as capsules (and the table's cover).
        off_table: the arms whose base does not stand on the table top (no table plane: the table's cover).
        reach: per sphere, its largest distance from its arm's shoulder (plus slack) [m].
        shoulders: per arm, the shoulder point in the world (3,) [m].
    """

    spheres: tuple[Sphere, ...]
    table_z: float
    capsules: tuple[Capsule, ...]
    reach: np.ndarray
    shoulders: np.ndarray
    off_table: tuple[int, ...] = ()

    def arm_spheres(self, arm: int) -> list[int]:
        return [i for i, s in enumerate(self.spheres) if s.arm == arm]

    def arm_arm_pairs(self, arm_i: int, arm_j: int, gate: float) -> list[tuple[int, int]]:
        """Sphere pairs (index on arm_i, index on arm_j) that can come within ``gate`` [m] of touching."""
        d = float(np.linalg.norm(self.shoulders[arm_i] - self.shoulders[arm_j]))
        out = []
        for a in self.arm_spheres(arm_i):
            for b in self.arm_spheres(arm_j):
                sa, sb = self.spheres[a], self.spheres[b]
                if d - self.reach[a] - self.reach[b] - sa.radius - sb.radius < gate:
                    out.append((a, b))
        return out

    def env_items(self, arm: int, gate: float) -> list[tuple[int, str]]:
        """(sphere index, environment name) pairs of ``arm`` that can come within ``gate`` [m] of touching.

        Environment names: ``"table"`` or a capsule name.
        """
        out = []
        S = self.shoulders[arm]
        plane = arm not in self.off_table
        for a in self.arm_spheres(arm):
            s = self.spheres[a]
            if plane and s.link != "panda_link0" and S[2] - self.table_z - self.reach[a] - s.radius < gate:  # the base stands on it
                out.append((a, "table"))
            for c in self.capsules:
                if c.name.startswith(TABLE_COVER) and plane:
                    continue
                lower = _point_segment_distance(S, c.p0, c.p1) - self.reach[a] - s.radius - c.radius
                if lower < gate:
                    out.append((a, c.name))
        return out

    def capsule(self, name: str) -> Capsule:
        return next(c for c in self.capsules if c.name == name)

    # ------------------------------------------------------------------------------------ numeric
    def centers(self, workcell: Workcell, q) -> np.ndarray:
        """World centres (n_spheres, 3) [m] at the full configuration ``q`` (through Pinocchio)."""
        cache = self.__dict__.setdefault("_numeric", {})
        if cache.get("model") is not workcell.model:  # per model: its data and the spheres' joints and centres
            cache.update(model=workcell.model, data=workcell.model.createData(),
                         joint=np.array([s.joint_id for s in self.spheres], int),
                         center=np.array([s.center for s in self.spheres], float))
        data = cache["data"]
        pin.forwardKinematics(workcell.model, data, np.asarray(q, float))
        R = np.array([M.rotation for M in data.oMi])
        t = np.array([M.translation for M in data.oMi])
        j = cache["joint"]
        return np.einsum("nij,nj->ni", R[j], cache["center"]) + t[j]


def _point_segment_distance(p, a, b) -> float:
    d = b - a
    t = np.clip(float((p - a) @ d) / max(float(d @ d), 1e-12), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + t * d)))


def _mesh_triangles(g) -> np.ndarray:
    """Triangles (T, 3, 3) of a Coal mesh in its own frame [m]."""
    V = np.asarray(g.vertices(), float)
    idx = np.array([[t[0], t[1], t[2]] for t in (g.tri_indices(i) for i in range(g.num_tris))], int)
    return V[idx]


def _box_triangles(half) -> np.ndarray:
    """The 12 triangles (12, 3, 3) of a box of half sides ``half`` centred at the origin [m]."""
    h = np.asarray(half, float)
    c = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    return np.array([c[list(t)] for q in quads for t in ((q[0], q[1], q[2]), (q[0], q[2], q[3]))])


def _swept(tris: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """Triangles whose union contains every triangle of ``tris`` swept along the segment 0 ... ``shift`` [m]:
    each triangle's prism (both end triangles and the two triangles of each side face)."""
    a, b = tris, tris + shift
    out = [a, b]
    for i, j in ((0, 1), (1, 2), (2, 0)):
        out.append(np.stack([a[:, i], a[:, j], b[:, j]], axis=1))
        out.append(np.stack([a[:, i], b[:, j], b[:, i]], axis=1))
    return np.concatenate(out)


def finger_mesh_placement(workcell: Workcell, arm: int, side: str) -> pin.SE3:
    """Pose of the finger STL (``finger.stl``) of one finger (``"left"``, ``"right"``) in the hand's parent
    joint frame with the gripper closed (the URDF's visual origin: the right finger's mesh is turned by pi
    about z). The cell's collision model uses the URDF's four boxes per finger instead of this mesh."""
    a = workcell.arm(arm)
    f = workcell.model.frames[workcell.model.getFrameId(f"{a.name}/panda_{side}finger")]
    T = pin.SE3(f.placement)
    if side == "right":
        T = T * pin.SE3(pin.utils.rpyToMatrix(0.0, 0.0, np.pi), np.zeros(3))
    return T


def link_surfaces(workcell: Workcell, arm: int) -> dict[tuple[str, int], np.ndarray]:
    """Triangles (T, 3, 3) [m] of each link of one arm, in the link's parent joint frame, keyed by
    (unprefixed link name, joint id): what its spheres must contain.

    Link meshes as the geometry model places them (mesh scale applied). A finger holds its collision boxes
    *and* its STL mesh (``finger.stl``, which the boxes approximate), each triangle swept over the finger
    travel (closed to fully open) as a prism, so that spheres containing them contain the finger at every
    opening.
    """
    gm = workcell.geom_model
    out: dict[tuple[str, int], list[np.ndarray]] = {}
    fingers = {gid: (T0, sign) for gid, T0, sign in workcell._finger_geoms.get(arm, [])}
    y = workcell._hand_y_in_joint(workcell.arm(arm))
    for gid, go in enumerate(gm.geometryObjects):
        if workcell.geometry_arm(gid) != arm:
            continue
        g = go.geometry
        if isinstance(g, coal.Box):
            local = _box_triangles(g.halfSide)
        elif isinstance(g, coal.BVHModelBase):
            local = _mesh_triangles(g) * np.asarray(go.meshScale, float)
        else:
            raise TypeError(f"geometry {go.name} has unsupported type {type(g).__name__}")
        T = fingers[gid][0] if gid in fingers else go.placement
        tris = local @ T.rotation.T + T.translation
        if gid in fingers:
            tris = _swept(tris, fingers[gid][1] * PANDA_FINGER_TRAVEL * y)
        out.setdefault((workcell.geometry_link(gid), int(go.parentJoint)), []).append(tris)
    finger_stl = None
    for (link, _j), parts in out.items():
        side = "left" if link == "panda_leftfinger" else "right" if link == "panda_rightfinger" else None
        if side is None:
            continue
        if finger_stl is None:
            finger_stl = _mesh_triangles(coal.MeshLoader().load(str(assets.collision_mesh_path("finger"))))
        T = finger_mesh_placement(workcell, arm, side)
        sign = 1.0 if side == "left" else -1.0
        parts.append(_swept(finger_stl @ T.rotation.T + T.translation, sign * PANDA_FINGER_TRAVEL * y))
    return {key: np.concatenate(parts) for key, parts in out.items()}


def _clip(poly: list[np.ndarray], n: np.ndarray, d: float) -> list[np.ndarray]:
    """The part of a convex polygon (list of points) where ``n . p >= d`` (Sutherland-Hodgman)."""
    out = []
    for i, p in enumerate(poly):
        q = poly[(i + 1) % len(poly)]
        sp, sq = float(n @ p) - d, float(n @ q) - d
        if sp >= 0:
            out.append(p)
        if (sp >= 0) != (sq >= 0):
            out.append(p + (q - p) * (sp / (sp - sq)))
    return out


def _slab_points(tris: np.ndarray, axis: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Vertices of every triangle clipped to the slab ``lo <= axis . p <= hi``: their convex hull contains
    the part of the surface (and of the solid it bounds) in the slab."""
    s = tris @ axis
    keep = (s.max(axis=1) >= lo) & (s.min(axis=1) <= hi)
    pts = []
    for t, st in zip(tris[keep], s[keep], strict=True):
        if st.min() >= lo and st.max() <= hi:
            pts.extend(t)
            continue
        poly = _clip(_clip(list(t), axis, lo), -axis, -hi)
        pts.extend(poly)
    return np.unique(np.round(np.array(pts), 12), axis=0) if pts else np.zeros((0, 3))


def _fit_one(V: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre and radius of a sphere containing all points V (minimax centre, radius = max distance)."""
    c0 = 0.5 * (V.min(0) + V.max(0))
    res = minimize(lambda c: float(np.max(np.linalg.norm(V - c, axis=1))), c0, method="Nelder-Mead",
                   options={"xatol": 1e-5, "fatol": 1e-6, "maxiter": 2000})
    c = res.x if res.fun < np.max(np.linalg.norm(V - c0, axis=1)) else c0
    return c, float(np.max(np.linalg.norm(V - c, axis=1))) + 1e-6


def fit_spheres_to_surface(tris: np.ndarray, n: int) -> list[tuple[np.ndarray, float]]:
    """``n`` spheres whose union contains every point of the triangles (T, 3, 3) [m].

    The triangles are cut into ``n`` slabs of equal width along the principal axis of their vertices; each
    slab gets the minimax sphere of the vertices of the triangles clipped to it. A sphere contains the
    convex hull of its slab's clipped vertices, hence the surface in the slab, so the union contains the
    whole surface *by construction* (fitting to the mesh vertices alone, as before, left triangles that
    span two slabs up to 64 mm outside both spheres: ``lgp-binpick bench collision --model-check``).
    """
    tris = np.asarray(tris, float)
    V = tris.reshape(-1, 3)
    if n <= 1:
        return [_fit_one(V)]
    mu = V.mean(0)
    _, _, vt = np.linalg.svd(V - mu, full_matrices=False)
    s = V @ vt[0]
    edges = np.linspace(s.min(), s.max(), n + 1)
    out = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        P = _slab_points(tris, vt[0], lo, hi)
        if len(P):
            out.append(_fit_one(P))
    return out


#: Name prefix of the capsules that cover the table for the arms not standing on it.
TABLE_COVER = "table_cover"


def box_capsules(name: str, T_world_box: np.ndarray, size, max_pieces: int = 64) -> list[Capsule]:
    """Capsules whose union contains a box of edge lengths ``size`` (3,) [m] at pose ``T_world_box``.

    The capsules run along the box's longest edge; its cross-section is cut into a grid of near-square
    pieces (at most ``max_pieces``), each the segment's cross-section of one capsule of radius half the
    piece's diagonal. Named ``<name>_<i>``.
    """
    size = np.asarray(size, float)
    R, c = np.asarray(T_world_box, float)[:3, :3], np.asarray(T_world_box, float)[:3, 3]
    long_ax = int(np.argmax(size))
    a_ax, b_ax = (ax for ax in range(3) if ax != long_ax)
    sa, sb = size[a_ax], size[b_ax]
    piece = max(min(sa, sb), np.sqrt(sa * sb / max_pieces))
    na, nb = max(1, int(np.ceil(sa / piece - 1e-9))), max(1, int(np.ceil(sb / piece - 1e-9)))
    r = 0.5 * float(np.hypot(sa / na, sb / nb))
    out = []
    for i in range(na):
        for j in range(nb):
            local = np.zeros(3)
            local[a_ax] = -sa / 2 + (i + 0.5) * sa / na
            local[b_ax] = -sb / 2 + (j + 0.5) * sb / nb
            p0, p1 = local.copy(), local.copy()
            p0[long_ax], p1[long_ax] = -size[long_ax] / 2, size[long_ax] / 2
            out.append(Capsule(f"{name}_{len(out)}", c + R @ p0, c + R @ p1, r))
    return out


def _obstacle_capsules(workcell: Workcell) -> list[Capsule]:
    out = []
    for ob in workcell.spec.obstacles:
        T = ob.T_world_obstacle
        if ob.shape == "box":
            out += box_capsules(f"obstacle_{ob.name}", T, ob.size)
        elif ob.shape == "cylinder":
            r, h = ob.size
            ax = T[:3, 2] * (h / 2)
            out.append(Capsule(f"obstacle_{ob.name}_0", T[:3, 3] - ax, T[:3, 3] + ax, r))
        else:
            import trimesh

            v = np.asarray(trimesh.load(ob.mesh, force="mesh").vertices, float) * np.asarray(ob.size, float)
            lo, hi = v.min(axis=0), v.max(axis=0)
            Tb = T.copy()
            Tb[:3, 3] = T[:3, 3] + T[:3, :3] @ ((lo + hi) / 2)
            out += box_capsules(f"obstacle_{ob.name}", Tb, np.maximum(hi - lo, 1e-3))
    off = [k for k in range(workcell.n_arms) if not workcell.spec.base_on_table(k)]
    if off:
        t = workcell.spec.table
        Tt = np.eye(4)
        Tt[:3, 3] = t.center
        out += box_capsules(TABLE_COVER, Tt, t.size)
    return out


def _wall_capsules(workcell: Workcell, pieces: int = 2) -> list[Capsule]:
    out = []
    for name, box in workcell.spec.walls().items():
        c, size = np.asarray(box.center, float), np.asarray(box.size, float)
        long_ax = int(np.argmax(size[:2]))
        thick_ax = 1 - long_ax
        t, h = size[thick_ax], size[2]
        m = max(1, min(pieces, int(np.ceil(h / t))))
        r = 0.5 * float(np.hypot(t, h / m))
        for i in range(m):
            z = c[2] - h / 2 + (i + 0.5) * h / m
            p0, p1 = c.copy(), c.copy()
            p0[2] = p1[2] = z
            p0[long_ax] -= size[long_ax] / 2
            p1[long_ax] += size[long_ax] / 2
            out.append(Capsule(f"{name}_{i}", p0, p1, r))
    return out


def fit_sphere_model(workcell: Workcell, spheres_per_link: dict[str, int] | None = None, reach_samples: int = 2000,
                     reach_slack: float = 0.02, seed: int = 0) -> SphereModel:
    """Fit the sphere model of a workcell (cached on the workcell for the default arguments).

    Args:
        workcell: the cell.
        spheres_per_link: spheres per unprefixed link name (default :data:`DEFAULT_SPHERES_PER_LINK`; all the
            geometries of one link, e.g. the four finger boxes, are fitted together).
        reach_samples: random configurations used to bound each sphere's distance from the shoulder.
        reach_slack: added to the sampled reach [m].
        seed: of those samples.
    """
    default = spheres_per_link is None
    if default and "_sphere_model" in workcell.__dict__:
        return workcell.__dict__["_sphere_model"]
    counts = DEFAULT_SPHERES_PER_LINK if default else spheres_per_link
    spheres = []
    for k in range(workcell.n_arms):
        for (link, j), tris in link_surfaces(workcell, k).items():
            for c, r in fit_spheres_to_surface(tris, counts.get(link, 1)):
                spheres.append(Sphere(k, link, j, c, r))
    # shoulders and reach
    model, data = workcell.model, workcell.model.createData()
    pin.forwardKinematics(model, data, workcell.q_home)
    shoulders = np.array([data.oMi[model.getJointId(a.joint_names[1])].translation.copy() for a in workcell.arms])
    rng = np.random.default_rng(seed)
    reach = np.zeros(len(spheres))
    for _ in range(reach_samples):
        q = workcell.random_configuration(rng)
        pin.forwardKinematics(model, data, q)
        for i, s in enumerate(spheres):
            reach[i] = max(reach[i], float(np.linalg.norm(data.oMi[s.joint_id].act(s.center) - shoulders[s.arm])))
    reach += reach_slack
    off_table = tuple(k for k in range(workcell.n_arms) if not workcell.spec.base_on_table(k))
    sm = SphereModel(tuple(spheres), float(workcell.spec.table_top),
                     tuple(_wall_capsules(workcell) + _obstacle_capsules(workcell)), reach, shoulders, off_table)
    if default:
        workcell.__dict__["_sphere_model"] = sm
    log.info("sphere model of %s: %d spheres, %d wall capsules", workcell.name, len(spheres), len(sm.capsules))
    return sm


# ------------------------------------------------------------------------------------- symbolic parts


def _norm(v, eps: float = 1e-9):
    return cs.sqrt(cs.sumsqr(v) + eps * eps)


def sphere_sphere(c1, r1: float, c2, r2: float):
    """Signed distance of two spheres [m] (CasADi or numpy)."""
    return _norm(c1 - c2) - r1 - r2


def sphere_plane_z(c, r: float, z0: float):
    """Signed distance of a sphere above the horizontal plane z = z0 [m]."""
    return c[2] - z0 - r


def sphere_capsule(c, r: float, cap: Capsule):
    """Signed distance of a sphere and a fixed capsule [m]."""
    a, b = cs.DM(cap.p0), cs.DM(cap.p1)
    d = b - a
    t = cs.fmin(cs.fmax(cs.dot(c - a, d) / float(np.dot(cap.p1 - cap.p0, cap.p1 - cap.p0)), 0.0), 1.0)
    return _norm(c - (a + t * d)) - r - cap.radius


def softmin(d, beta: float, cap: float = 1.0):
    """Soft minimum ``-1/β log Σ exp(-β min(d_i, cap))`` [m]: a smooth lower bound of ``min_i d_i``.

    Args:
        d: column of distances [m].
        beta: sharpness [1/m]; the bound is within ``log(n)/β`` of the true minimum.
        cap: distances are clipped at ``cap`` [m] first (so far pairs do not underflow).
    """
    return -cs.log(cs.sum1(cs.exp(-beta * cs.fmin(d, cap)))) / beta


# ------------------------------------------------------------------------------------- collision slots
# A *slot* is one collision row of an optimiser whose sphere pair is chosen at solve time: its parameters are
# one-hot selection weights over the spheres of the arm(s), the radii and the demanded margin, so the program
# is built once and the pair changes from solve to solve (TrajectoryOptimizer, RoundOptimizer).


def arm_slot_size(na: int, nb: int) -> int:
    """Parameters of an arm-arm slot between arms of ``na`` and ``nb`` spheres [-]."""
    return na + nb + 2


def env_slot_size(na: int) -> int:
    """Parameters of an arm-environment slot of an arm of ``na`` spheres [-]."""
    return na + 10


def arm_slot_distance(ca, cb, P, na: int, nb: int):
    """The row ``|c_a - c_b| - (r_a + r_b) - margin`` (>= 0) of an arm-arm slot: ``ca`` (3 x na) and ``cb``
    (3 x nb) the two arms' sphere centres [m], ``P`` its :func:`arm_slot_values`."""
    c1 = cs.mtimes(ca, P[:na])
    c2 = cs.mtimes(cb, P[na: na + nb])
    return cs.sqrt(cs.sumsqr(c1 - c2) + 1e-12) - P[na + nb] - P[na + nb + 1]


def env_slot_distance(ca, P, na: int):
    """The row ``d(sphere, table plane or wall capsule) - margin`` (>= 0) of an arm-environment slot: ``ca``
    (3 x na) the arm's sphere centres [m], ``P`` its :func:`env_slot_values`."""
    c = cs.mtimes(ca, P[:na])
    plane, z0, p0, p1, r = P[na], P[na + 1], P[na + 2: na + 5], P[na + 5: na + 8], P[na + 8]
    dseg = p1 - p0
    t = cs.fmin(cs.fmax(cs.dot(c - p0, dseg) / (cs.sumsqr(dseg) + 1e-12), 0.0), 1.0)
    dcap = cs.sqrt(cs.sumsqr(c - p0 - t * dseg) + 1e-12)
    return plane * (c[2] - z0) + (1 - plane) * dcap - r - P[na + 9]


def arm_slot_values(na: int, nb: int, pair: tuple[int, int] | None = None, radius_sum: float = 0.0,
                    margin: float = 0.0) -> np.ndarray:
    """Parameters of an arm-arm slot selecting local spheres ``pair`` = (i on a, j on b), or an idle slot
    (``pair`` None: a distance of 1 m, always satisfied)."""
    v = np.zeros(na + nb + 2)
    if pair is None:
        v[-2] = -1.0
        return v
    v[pair[0]] = 1.0
    v[na + pair[1]] = 1.0
    v[-2], v[-1] = radius_sum, margin
    return v


def env_slot_values(sm: SphereModel, na: int, local: int | None = None, sphere: int = 0, item: str = "table",
                    margin: float = 0.0) -> np.ndarray:
    """Parameters of an arm-environment slot selecting the arm's local sphere ``local`` (global index
    ``sphere``) against ``item`` (``"table"`` or a capsule name), or an idle slot (``local`` None)."""
    v = np.zeros(na + 10)
    if local is None:
        v[na], v[na + 1], v[na + 5] = 1.0, -1.0, 1.0
        return v
    r = sm.spheres[sphere].radius
    v[local] = 1.0
    v[na + 9] = margin
    if item == "table":
        v[na], v[na + 1], v[na + 5] = 1.0, sm.table_z, 1.0
        v[na + 8] = r
    else:
        cap = sm.capsule(item)
        v[na + 2: na + 5], v[na + 5: na + 8] = cap.p0, cap.p1
        v[na + 8] = r + cap.radius
    return v


def knot_neighbour_min(D: np.ndarray) -> np.ndarray:
    """Per knot (rows of ``D``, (K, n) distances [m]), the smallest distance over the knot and its two
    neighbours: what a slot chosen at a knot must watch, since the motion between knots passes near both."""
    M = D.copy()
    M[1:] = np.minimum(M[1:], D[:-1])
    M[:-1] = np.minimum(M[:-1], D[1:])
    return M


def closest_slots(distances: np.ndarray, n: int, activation: float) -> list:
    """Indices of the ``n`` smallest of ``distances`` [m] (one knot's row of :func:`knot_neighbour_min`), closest
    first, that are below ``activation`` [m]: the pairs (or items) that get a knot's collision slots."""
    return [i for i in np.argsort(distances)[:n] if distances[i] < activation]


def pair_distances(sm: SphereModel, C: np.ndarray, pairs) -> np.ndarray:
    """Sphere-sphere distances (K, n_pairs) [m] of ``pairs`` (global sphere indices) at the centres ``C``
    (K, n_spheres, 3) [m] (:meth:`SphereModel.centers` per configuration)."""
    pr = np.array(pairs, int).reshape(-1, 2)
    rad = np.array([s.radius for s in sm.spheres])
    return np.linalg.norm(C[:, pr[:, 0]] - C[:, pr[:, 1]], axis=2) - rad[pr[:, 0]] - rad[pr[:, 1]]


def env_distances(sm: SphereModel, C: np.ndarray, items) -> np.ndarray:
    """Sphere-environment distances (K, n_items) [m] of ``items`` ((sphere, ``"table"`` or capsule name)) at
    the centres ``C`` (K, n_spheres, 3) [m]."""
    rad = np.array([s.radius for s in sm.spheres])
    D = np.zeros((C.shape[0], len(items)))
    if not items:
        return D
    idx = np.array([i for i, _ in items], int)
    table = np.array([e == "table" for _, e in items])
    D[:, table] = C[:, idx[table], 2] - sm.table_z - rad[idx[table]]
    if (~table).any():
        caps = {c.name: c for c in sm.capsules}
        cs_ = [caps[e] for _, e in items if e != "table"]
        p0 = np.array([c.p0 for c in cs_])
        d = np.array([c.p1 - c.p0 for c in cs_])
        rc = np.array([c.radius for c in cs_])
        X = C[:, idx[~table]]  # K x m x 3
        t = np.clip(np.einsum("kmj,mj->km", X - p0, d) / np.einsum("mj,mj->m", d, d), 0.0, 1.0)
        D[:, ~table] = np.linalg.norm(X - (p0 + t[..., None] * d), axis=2) - rad[idx[~table]] - rc
    return D
