"""Problems: reproducible from their seed, cluttered but not interpenetrating, inside the bin; the registry."""

from __future__ import annotations

import itertools
import textwrap
from collections import Counter

import coal
import numpy as np
import pytest

from lgp_binpick.cell import load_cell
from lgp_binpick.errors import ProblemError, UnknownNameError
from lgp_binpick.objects import PAPER_KINDS, STANDINS
from lgp_binpick.problem import ObjectInstance, Problem, load_problem, problem_names


def _coal_objects(problem, o):
    out = []
    for g, Tp in problem.spec(o).collision_geometries():
        M = o.T_world_object @ Tp
        out.append(coal.CollisionObject(g, coal.Transform3s(M[:3, :3], M[:3, 3])))
    return out


def _penetration(problem) -> float:
    """Deepest interpenetration [m] between two objects of the problem (0 if none), by Coal distances."""
    deepest = 0.0
    objs = [_coal_objects(problem, o) for o in problem.objects]
    for a, b in itertools.combinations(objs, 2):
        for x, y in itertools.product(a, b):
            req = coal.CollisionRequest()
            req.enable_contact = True
            res = coal.CollisionResult()
            if coal.collide(x, y, req, res):
                deepest = max(deepest, max(-res.getContact(i).penetration_depth for i in range(res.numContacts())) if res.numContacts() else 1.0)
    return deepest


def _world_points(geometry, M: np.ndarray) -> np.ndarray:
    """Points whose convex hull is the part (convex pieces, boxes) or dense samples of it (round parts)."""
    if isinstance(geometry, coal.ConvexBase):
        P = np.asarray(geometry.points())
    elif isinstance(geometry, coal.Box):
        h = np.asarray(geometry.halfSide)
        P = np.array([[sx * h[0], sy * h[1], sz * h[2]] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    else:  # capsule / cylinder along z: rings of the radius at both ends (and spheres for capsules)
        r, hl = geometry.radius, geometry.halfLength
        t = np.linspace(0, 2 * np.pi, 72, endpoint=False)
        ring = np.stack([r * np.cos(t), r * np.sin(t), np.zeros_like(t)], 1)
        P = np.vstack([ring + [0, 0, hl], ring - [0, 0, hl]])
        if isinstance(geometry, coal.Capsule):
            P = np.vstack([P, [[0, 0, hl + r], [0, 0, -hl - r]]])
    return P @ M[:3, :3].T + M[:3, 3]


def _inside_bin(problem, tol: float = 1e-3) -> bool:
    """Every part of every object is inside the bin's inner walls and above the floor (to ``tol`` [m])."""
    cell = problem.cell
    b = cell.bin
    lx, ly, _ = b.inner_size
    for o in problem.objects:
        for g, Tp in problem.spec(o).collision_geometries():
            P = _world_points(g, o.T_world_object @ Tp)
            lo, hi = P.min(axis=0), P.max(axis=0)
            if lo[2] < cell.table_top - tol:
                return False
            if lo[0] < b.center[0] - lx / 2 - tol or hi[0] > b.center[0] + lx / 2 + tol:
                return False
            if lo[1] < b.center[1] - ly / 2 - tol or hi[1] > b.center[1] + ly / 2 + tol:
                return False
    return True


def test_registry_lists_the_shipped_problems():
    assert {"centred", "excentred", "four_arm"} <= set(problem_names())


def test_same_seed_same_problem_other_seed_other_problem():
    a, b, c = load_problem("centred", 7), load_problem("centred", 7), load_problem("centred", 8)
    assert [o.kind for o in a.objects] == [o.kind for o in b.objects]
    assert all(np.array_equal(x.T_world_object, y.T_world_object) for x, y in zip(a.objects, b.objects, strict=True))
    assert not all(np.allclose(x.T_world_object, y.T_world_object) for x, y in zip(a.objects, c.objects, strict=True))
    assert a.seed == 7 and a.describe() == b.describe()


@pytest.mark.parametrize("name, seed", [("centred", 0), ("centred", 1), ("excentred", 0), ("excentred", 2)])
def test_placements_are_in_the_bin_and_not_interpenetrating(name, seed):
    p = load_problem(name, seed)
    assert len(p.objects) == 10
    assert Counter(o.kind for o in p.objects) == Counter({k: 2 for k in PAPER_KINDS})
    assert _inside_bin(p)
    assert _penetration(p) == 0.0
    for o in p.objects:  # lying flat or on one another, never floating high
        assert abs(o.T_world_object[2, 2] - 1.0) < 1e-9
        assert o.position[2] < p.cell.table_top + 0.12


def test_excentred_is_shifted_off_the_mid_axis_towards_arm_0():
    """Drawn around a point 10 cm off the mid-axis; the bin's wall (22 cm from the axis) clips the objects'
    footprints, which pulls the mean offset back to about 6 cm."""
    cy = load_cell("panda_dual").bin.center[1]
    ys_c = np.array([o.position[1] for s in range(4) for o in load_problem("centred", s).objects]) - cy
    ys_e = np.array([o.position[1] for s in range(4) for o in load_problem("excentred", s).objects]) - cy
    assert abs(np.mean(ys_c)) < 0.03
    assert -0.12 < np.mean(ys_e) < -0.045
    assert np.mean(ys_e < 0) >= 0.75 and np.mean(ys_e) < np.mean(ys_c) - 0.04


def test_four_arm_objects_are_reachable_by_three_arms(quad):
    from lgp_binpick.kinematics import reachable_arms

    p = load_problem("four_arm", 0)
    assert p.cell.name == "panda_quad" and len(p.objects) == 4
    c = quad.collision_checker()
    for o in p.objects:
        arms: set[int] = set()
        for g in p.spec(o).grasps(o.T_world_object, spacing=0.02):
            arms |= set(reachable_arms(quad, g, c))
        assert len(arms) >= 3, (o.kind, arms)
    with pytest.raises(ProblemError, match="at least 3 arms"):
        load_problem("four_arm", 0, cell="panda_dual")


def test_problem_on_the_real_meshes(ycb_dir):
    p = load_problem("centred", 0, objects_dir=ycb_dir)
    assert p.objects_dir == str(ycb_dir) and all(p.spec(o).is_mesh for o in p.objects)
    assert _inside_bin(p) and _penetration(p) == 0.0


def test_unknown_problem_lists_the_valid_names(tmp_path):
    with pytest.raises(UnknownNameError) as e:
        load_problem("tidy_desk")
    assert "centred" in str(e.value) and "four_arm" in str(e.value)
    with pytest.raises(UnknownNameError, match="excentred"):
        load_problem(tmp_path / "missing.py")


@pytest.mark.parametrize(
    "body",
    [
        """
        from lgp_binpick.problem import make_bin_problem
        def make_problem(seed, cell="panda_dual"):
            return make_bin_problem("mine", cell, seed, n_objects=3)
        """,
        """
        from lgp_binpick.problem import make_bin_problem, register
        @register("mine_registered")
        def mine(seed=0, cell="panda_dual"):
            return make_bin_problem("mine", cell, seed, n_objects=3)
        """,
        """
        from lgp_binpick.problem import make_bin_problem
        PROBLEM = make_bin_problem("mine", "panda_dual", 5, n_objects=3)
        """,
    ],
)
def test_problem_from_a_python_file(tmp_path, body):
    f = tmp_path / "my_problem.py"
    f.write_text(textwrap.dedent(body))
    p = load_problem(str(f), seed=5)
    assert p.name == "mine" and len(p.objects) == 3 and p.seed == 5
    q = load_problem(str(f), seed=5)
    assert all(np.array_equal(x.T_world_object, y.T_world_object) for x, y in zip(p.objects, q.objects, strict=True))


def test_bad_problem_files(tmp_path):
    f = tmp_path / "empty.py"
    f.write_text("x = 1\n")
    with pytest.raises(ProblemError, match="defines no problem"):
        load_problem(str(f))
    f = tmp_path / "broken.py"
    f.write_text("raise RuntimeError('boom')\n")
    with pytest.raises(ProblemError, match="boom"):
        load_problem(str(f))
    f = tmp_path / "wrong.py"
    f.write_text("def make_problem(seed):\n    return 42\n")
    with pytest.raises(ProblemError, match="returned int"):
        load_problem(str(f))


def test_bad_object_poses_raise():
    cell = load_cell("panda_dual")
    T = np.eye(4)
    T[:3, 3] = [3.0, 0.0, 0.02]  # off the table
    with pytest.raises(ProblemError, match="outside the table"):
        Problem("p", cell, (ObjectInstance("banana", T, 0),), dict(STANDINS))
    T = np.eye(4)
    T[1, 3] = np.nan
    with pytest.raises(ProblemError, match="finite"):
        ObjectInstance("banana", T, 0)
    with pytest.raises(UnknownNameError, match="knife"):
        Problem("p", cell, (ObjectInstance("pineapple", np.eye(4), 0),), dict(STANDINS))
