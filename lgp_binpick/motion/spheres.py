"""Collision geometry for the optimiser: spheres on the arms, a plane and capsules for the environment.

* **Arm spheres**: each Panda link's STL collision mesh (in its parent joint's frame, the way Pinocchio
  places it) is cut into ``n`` slabs along its principal axis; each slab's vertices get the smallest sphere
  found by a minimax fit (Nelder-Mead on ``max_i |v_i - c|``) and the radius is then set to the largest
  vertex distance, so every vertex lies inside some sphere *by construction* (the tests check it). The
  finger boxes get spheres that contain their corners at every opening between closed and fully open.
* **Environment**: the table top is the plane ``z = table_top``; each bin wall (a thin box) is covered by
  horizontal capsules stacked over its height (radius: half the diagonal of a cross-section piece, so the box
  lies inside their union).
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

from lgp_binpick.workcell import PANDA_FINGER_TRAVEL, Workcell

log = logging.getLogger(__name__)

#: Spheres per link (Panda collision meshes; the hand is wide along its y axis).
DEFAULT_SPHERES_PER_LINK = {
    "panda_link0": 2,
    "panda_link1": 2,
    "panda_link2": 2,
    "panda_link3": 2,
    "panda_link4": 2,
    "panda_link5": 3,
    "panda_link6": 2,
    "panda_link7": 1,
    "panda_hand": 3,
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
        capsules: the bin walls as capsules.
        reach: per sphere, its largest distance from its arm's shoulder (plus slack) [m].
        shoulders: per arm, the shoulder point in the world (3,) [m].
    """

    spheres: tuple[Sphere, ...]
    table_z: float
    capsules: tuple[Capsule, ...]
    reach: np.ndarray
    shoulders: np.ndarray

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
        for a in self.arm_spheres(arm):
            s = self.spheres[a]
            if s.link != "panda_link0" and S[2] - self.table_z - self.reach[a] - s.radius < gate:  # the base stands on it
                out.append((a, "table"))
            for c in self.capsules:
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


def geometry_vertices(workcell: Workcell, gid: int) -> np.ndarray:
    """Vertices (N, 3) of a geometry expressed in its parent joint's frame [m] (mesh scale applied).

    Boxes give their 8 corners. For finger boxes, the corners at 17 openings from closed to fully open are
    included (2.5 mm of finger travel apart; :func:`fit_sphere_model` adds ``finger_slack`` to the finger
    spheres' radii so that the openings in between are covered too).
    """
    go = workcell.geom_model.geometryObjects[gid]
    g = go.geometry
    if isinstance(g, coal.Box):
        h = np.asarray(g.halfSide, float)
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    elif isinstance(g, coal.BVHModelBase):
        corners = np.array(g.vertices(), float) * np.asarray(go.meshScale, float)
    else:
        raise TypeError(f"geometry {go.name} has unsupported type {type(g).__name__}")
    V = corners @ go.placement.rotation.T + go.placement.translation
    k = workcell.geometry_arm(gid)
    fingers = workcell._finger_geoms.get(k, []) if k is not None else []
    for fg, T0, sign in fingers:
        if fg == gid:
            a = workcell.arm(k)
            y = workcell._hand_y_in_joint(a)
            V0 = corners @ T0.rotation.T + T0.translation
            V = np.vstack([V0 + sign * t * y for t in np.linspace(0.0, PANDA_FINGER_TRAVEL, 17)])
    return V


def _fit_one(V: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre and radius of a sphere containing all points V (minimax centre, radius = max distance)."""
    c0 = 0.5 * (V.min(0) + V.max(0))
    res = minimize(lambda c: float(np.max(np.linalg.norm(V - c, axis=1))), c0, method="Nelder-Mead",
                   options={"xatol": 1e-5, "fatol": 1e-6, "maxiter": 2000})
    c = res.x if res.fun < np.max(np.linalg.norm(V - c0, axis=1)) else c0
    return c, float(np.max(np.linalg.norm(V - c, axis=1))) + 1e-6


def fit_spheres_to_points(V: np.ndarray, n: int) -> list[tuple[np.ndarray, float]]:
    """``n`` spheres whose union contains every point of V (N, 3): slabs along the principal axis."""
    V = np.asarray(V, float)
    if n <= 1 or len(V) < 2 * n:
        return [_fit_one(V)]
    mu = V.mean(0)
    _, _, vt = np.linalg.svd(V - mu, full_matrices=False)
    s = (V - mu) @ vt[0]
    edges = np.linspace(s.min(), s.max(), n + 1)
    out = []
    for i in range(n):
        m = (s >= edges[i]) & (s <= edges[i + 1]) if i == n - 1 else (s >= edges[i]) & (s < edges[i + 1])
        if m.sum() >= 1:
            out.append(_fit_one(V[m]))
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
                     reach_slack: float = 0.02, seed: int = 0, finger_slack: float = 0.001) -> SphereModel:
    """Fit the sphere model of a workcell (cached on the workcell for the default arguments).

    Args:
        workcell: the cell.
        spheres_per_link: spheres per unprefixed link name (default :data:`DEFAULT_SPHERES_PER_LINK`; all the
            geometries of one link, e.g. the four finger boxes, are fitted together).
        reach_samples: random configurations used to bound each sphere's distance from the shoulder.
        reach_slack: added to the sampled reach [m].
        seed: of those samples.
        finger_slack: added to the finger spheres' radii [m] (covers the openings between the sampled ones:
            the corners move at most 1.25 mm from a sampled position).
    """
    default = spheres_per_link is None
    if default and "_sphere_model" in workcell.__dict__:
        return workcell.__dict__["_sphere_model"]
    counts = DEFAULT_SPHERES_PER_LINK if default else spheres_per_link
    gm = workcell.geom_model
    groups: dict[tuple[int, str, int], list[np.ndarray]] = {}
    for gid, go in enumerate(gm.geometryObjects):
        k = workcell.geometry_arm(gid)
        if k is None:
            continue
        link = workcell.geometry_link(gid)
        groups.setdefault((k, link, int(go.parentJoint)), []).append(geometry_vertices(workcell, gid))
    spheres = []
    for (k, link, j), Vs in groups.items():
        n = counts.get(link, 1)
        slack = finger_slack if "finger" in link else 0.0
        for c, r in fit_spheres_to_points(np.vstack(Vs), n):
            spheres.append(Sphere(k, link, j, c, r + slack))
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
    sm = SphereModel(tuple(spheres), float(workcell.spec.table_top), tuple(_wall_capsules(workcell)), reach, shoulders)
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
