"""Objects: stand-ins against the YCB facts, their analytic grasps, and the real YCB meshes (../shared)."""

from __future__ import annotations

import itertools
import json
import math

import coal
import numpy as np
import pytest

from lgp_binpick.errors import ProblemError, UnknownNameError
from lgp_binpick.objects import PAPER_KINDS, STANDINS, YCB_FACTS, get_object, load_object_set, visual_bvh
from lgp_binpick.transforms import rot_z


def _support(prim, u) -> float:
    """Support function h(u) = max over the primitive of u . x (object frame), from its definition."""
    R, c = prim.T_object_part[:3, :3], prim.T_object_part[:3, 3]
    ul = R.T @ u
    if prim.kind == "box":
        return float(u @ c + np.abs(ul) @ (np.asarray(prim.size) / 2))
    if prim.kind == "capsule":
        r, L = prim.size
        return float(u @ c + abs(ul[2]) * L / 2 + r)
    if prim.kind == "cylinder":
        r, L = prim.size
        return float(u @ c + abs(ul[2]) * L / 2 + r * math.sqrt(max(0.0, 1 - ul[2] ** 2)))
    return float(u @ c + prim.size[0])


def _extents(spec) -> np.ndarray:
    out = []
    for u in np.eye(3):
        out.append(max(_support(p, u) for p in spec.primitives) + max(_support(p, -u) for p in spec.primitives))
    return np.array(out)


def test_the_five_paper_objects_are_stand_ins_with_ycb_sizes_and_masses():
    assert set(PAPER_KINDS) == set(STANDINS) == set(YCB_FACTS)
    for name, spec in STANDINS.items():
        f = YCB_FACTS[name]
        assert spec.mass == f["mass"]
        e = _extents(spec)
        # lying flat: x along the longest axis, z the thinnest; each within 6 % (the banana's arc is 5.6 % long)
        assert np.allclose(e, f["extents"], rtol=0.06, atol=0.002), (name, e, f["extents"])
        assert spec.half_height() == pytest.approx(e[2] / 2, abs=1e-6) or spec.half_height() >= e[2] / 2 - 1e-6


def test_ycb_facts_match_the_shared_measurements(ycb_dir):
    meta = json.loads((ycb_dir / "objects.json").read_text())
    for name, f in YCB_FACTS.items():
        assert meta[name]["mass_kg"] == pytest.approx(f["mass"])
        assert meta[name]["ycb_id"] == f["ycb_id"]
        assert np.allclose(sorted(meta[name]["obb_extents_m"], reverse=True), f["extents"], atol=1e-3)


def _inside(spec, p) -> bool:
    """Whether the point p (object frame) is inside one of the stand-in's parts (a 0.1 mm probe sphere)."""
    probe = coal.Sphere(1e-4)
    for g, M in spec.collision_geometries():
        res = coal.CollisionResult()
        if coal.collide(g, coal.Transform3s(M[:3, :3], M[:3, 3]), probe, coal.Transform3s(np.eye(3), np.asarray(p, float)), coal.CollisionRequest(), res):
            return True
    return False


@pytest.mark.parametrize("name", sorted(STANDINS))
def test_analytic_grasps_are_antipodal_across_the_object(name):
    spec = STANDINS[name]
    assert spec.grasp_segments
    for seg in spec.grasp_segments:
        c = np.asarray(seg.closing)
        assert np.linalg.norm(c) == pytest.approx(1.0) and abs(c @ (np.subtract(seg.b, seg.a))) < 1e-9
        assert 0.005 < seg.width <= 0.08
        for s in np.linspace(0, 1, 5):
            p = np.asarray(seg.a) + s * (np.subtract(seg.b, seg.a))
            assert _inside(spec, p)
            assert _inside(spec, p + c * (seg.width / 2 - 0.002)) and _inside(spec, p - c * (seg.width / 2 - 0.002))
            assert not _inside(spec, p + c * (seg.width / 2 + 0.002)) and not _inside(spec, p - c * (seg.width / 2 + 0.002))


def test_grasps_in_the_world_and_tilted_objects(rng):
    spec = STANDINS["screwdriver"]
    T = np.eye(4)
    T[:3, :3] = rot_z(0.8)
    T[:3, 3] = [0.4, 0.1, 0.017]
    gs = spec.grasps(T, spacing=0.01, object_id=3)
    seg = spec.grasp_segments[0]
    assert len(gs) == round(np.linalg.norm(np.subtract(seg.b, seg.a)) / 0.01) + 1
    for g in gs:
        assert g.object_id == 3 and g.width == seg.width
        p_obj = T[:3, :3].T @ (g.position - T[:3, 3])
        assert _inside(spec, p_obj)
        c = T[:3, :3] @ np.asarray(seg.closing)
        assert abs(abs(math.cos(g.yaw) * c[0] + math.sin(g.yaw) * c[1]) - 1) < 1e-9
    tilted = T.copy()
    tilted[:3, :3] = tilted[:3, :3] @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])  # on its side
    assert spec.grasps(tilted) == []


def test_half_height_puts_the_lowest_point_on_the_table():
    plane = coal.Halfspace(np.array([0, 0, 1.0]), 0.0)
    for spec in STANDINS.values():
        T = np.eye(4)
        T[2, 3] = spec.half_height()
        d = min(
            coal.distance(g, coal.Transform3s((T @ Tp)[:3, :3], (T @ Tp)[:3, 3]), plane, coal.Transform3s(), coal.DistanceRequest(), coal.DistanceResult())
            for g, Tp in spec.collision_geometries()
        )
        assert abs(d) < 1e-6, spec.name


def test_unknown_object_and_bad_folders(tmp_path):
    with pytest.raises(UnknownNameError, match="banana"):
        get_object("pineapple")
    with pytest.raises(ProblemError, match="does not exist"):
        load_object_set(tmp_path / "nope")
    with pytest.raises(ProblemError, match="holds no object folders"):
        load_object_set(tmp_path)
    (tmp_path / "thing").mkdir()
    with pytest.raises(ProblemError, match="missing visual.obj"):
        load_object_set(tmp_path)
    (tmp_path / "thing" / "visual.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    with pytest.raises(ProblemError, match="no collision_XX.stl"):
        load_object_set(tmp_path)


# ------------------------------------------------------------------------------------ real YCB meshes


@pytest.fixture(scope="module")
def ycb(ycb_dir):
    return load_object_set(ycb_dir)


def test_the_five_real_ycb_objects_load(ycb, ycb_dir):
    meta = json.loads((ycb_dir / "objects.json").read_text())
    assert set(ycb) == set(PAPER_KINDS)
    for name, spec in ycb.items():
        assert spec.is_mesh and spec.mass == pytest.approx(meta[name]["mass_kg"])
        assert len(spec.convex_piece_paths()) == meta[name]["convex_pieces"]
        assert spec.inertia.shape == (3, 3) and np.all(np.linalg.eigvalsh(spec.inertia) > 0)
        assert len(spec.collision_geometries()) == meta[name]["convex_pieces"]
        # the visual surface spans the published axis-aligned extents
        V = np.asarray(visual_bvh(spec.mesh_dir).vertices())
        assert np.allclose(np.ptp(V, axis=0), meta[name]["aabb_extents_m"], atol=2e-3)
    assert len(ycb["banana"].sampled_grasps) > 0


def _tf(yaw, p):
    return coal.Transform3s(rot_z(yaw), np.asarray(p, float))


def test_real_convex_pieces_agree_with_mesh_distances(ycb, rng):
    """Piece-set to piece-set distances against visual-mesh (BVH) distances, objects placed apart.

    Placement: both objects lie as scanned (flat), each with a random yaw; B is put beside A along x with a
    gap of 1 to 5 cm between their bounding boxes and a random sideways offset. The difference comes from the
    decomposition: pieces sit inside the visual surface (measured at the visual vertices: banana up to
    3.5 mm at its tips, knife 1.9 mm, screwdriver 1.3 mm, clamp 1.2 mm, wrench 0.7 mm), which makes the
    piece distance larger, and the clamp's and wrench's pieces bridge their gaps (piece vertices up to
    1.3 mm and 2.4 mm outside), which makes it smaller when the other object faces a gap. So the bound per
    placement is 4 mm; 2 mm holds for at least 90 % of them and the median is well below 1 mm.
    """
    diffs = []
    for a, b in itertools.combinations(sorted(ycb), 2):
        A, B = ycb[a], ycb[b]
        VA, VB = np.asarray(visual_bvh(A.mesh_dir).vertices()), np.asarray(visual_bvh(B.mesh_dir).vertices())
        for _ in range(4):
            ya, yb = rng.uniform(-np.pi, np.pi, 2)
            gap = rng.uniform(0.01, 0.05)
            dx = (VA @ rot_z(ya).T)[:, 0].max() - (VB @ rot_z(yb).T)[:, 0].min() + gap
            TA, TB = _tf(ya, [0, 0, 0]), _tf(yb, [dx, rng.uniform(-0.03, 0.03), 0])
            d_mesh = coal.distance(visual_bvh(A.mesh_dir), TA, visual_bvh(B.mesh_dir), TB, coal.DistanceRequest(), coal.DistanceResult())
            d_pieces = min(
                coal.distance(p, TA, q, TB, coal.DistanceRequest(), coal.DistanceResult())
                for (p, _), (q, _) in itertools.product(A.collision_geometries(), B.collision_geometries())
            )
            assert d_mesh >= gap - 1e-6  # apart by construction
            diffs.append(d_pieces - d_mesh)
    diffs = np.abs(np.array(diffs))
    assert diffs.max() < 0.004, diffs.max()
    assert np.mean(diffs < 0.002) >= 0.9, np.sort(diffs)[-6:]
    assert np.median(diffs) < 0.001


def test_real_objects_overlapping_collide_with_pieces_and_meshes(ycb):
    for a, b in itertools.combinations(sorted(ycb), 2):
        A, B = ycb[a], ycb[b]
        TA, TB = _tf(0.0, [0, 0, 0]), _tf(0.5, [0.005, 0.0, 0.0])
        mesh = coal.collide(visual_bvh(A.mesh_dir), TA, visual_bvh(B.mesh_dir), TB, coal.CollisionRequest(), coal.CollisionResult())
        pieces = any(
            coal.collide(p, TA, q, TB, coal.CollisionRequest(), coal.CollisionResult())
            for (p, _), (q, _) in itertools.product(A.collision_geometries(), B.collision_geometries())
        )
        assert mesh and pieces, (a, b)
