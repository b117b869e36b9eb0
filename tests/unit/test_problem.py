"""Problems: reproducible from their seed, cluttered but not interpenetrating, inside the bin; the registry."""

from __future__ import annotations

import itertools
import textwrap
from collections import Counter

import coal
import numpy as np
import pytest

from lgp_binpick.cell import load_cell
from lgp_binpick.collision import CollisionChecker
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
    footprints, which pulls the mean offset back to about 6 cm; drawing again the objects that no arm can grasp,
    many of them against the -y wall, takes it to about 5.5 cm (20 seeds: 73.5 % of the objects on the -y side,
    75.5 % without the redraws)."""
    cy = load_cell("panda_dual").bin.center[1]
    ys_c = np.array([o.position[1] for s in range(4) for o in load_problem("centred", s).objects]) - cy
    ys_e = np.array([o.position[1] for s in range(4) for o in load_problem("excentred", s).objects]) - cy
    assert abs(np.mean(ys_c)) < 0.03
    assert -0.12 < np.mean(ys_e) < -0.045
    assert np.mean(ys_e < 0) >= 0.7 and np.mean(ys_e) < np.mean(ys_c) - 0.04


def test_four_arm_objects_are_reachable_by_three_arms(quad):
    from lgp_binpick.kinematics import reachable_arms

    p = load_problem("four_arm", 0)
    assert p.cell.name == "panda_quad" and len(p.objects) == 4
    c = CollisionChecker(quad)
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


# ------------------------------------------------------------------------------- graspable objects


def _lying(kind: str, xy, yaw: float, cell) -> np.ndarray:
    """The pose of a stand-in lying flat on the bin floor at ``xy`` [m], turned by ``yaw`` [rad]."""
    from lgp_binpick.transforms import rot_z

    T = np.eye(4)
    T[:3, :3] = rot_z(yaw)
    T[:3, 3] = (xy[0], xy[1], cell.table_top + STANDINS[kind].half_height())
    return T


def test_graspable_is_what_the_loop_proposes_and_reaches(dual, loop_arms):
    """A flat wrench on the floor, whose grasps at its own height put the finger pads into the table, is
    graspable (the loop raises them); a knife 2 cm from a wall, closing towards it, is not (a pad, at half
    the opening plus its thickness from the grasp line, would be in the wall); the same knife in the middle
    is. The verdict is the loop's own, round 0 on the object alone."""
    from lgp_binpick.graspable import graspable_arms, ungraspable
    from lgp_binpick.kinematics import reachable_arms
    from lgp_binpick.perception.postprocess import GripperShape
    from lgp_binpick.task.actions import GRASP_OPEN_MARGIN

    cell, hand = dual.spec, GripperShape()
    b = cell.bin
    wall_x = b.center[0] - b.inner_size[0] / 2

    def alone(kind, T):
        return Problem("t", cell, (ObjectInstance(kind, T, 0),), dict(STANDINS))

    flat = alone("adjustable_wrench", _lying("adjustable_wrench", b.center, 0.3, cell))
    assert flat.objects[0].position[2] - cell.table_top < hand.pad_below_tcp
    o = flat.objects[0]  # the verdict of info before: each grasp at its own height, exact checker
    assert not any(reachable_arms(dual, g, CollisionChecker(dual)) for g in flat.spec(o).grasps(o.T_world_object, 0.02))
    assert graspable_arms(flat) == {0: loop_arms(flat, dual)} == {0: (0, 1)}

    knife = STANDINS["knife"].grasp_segments[0]
    assert (knife.width + GRASP_OPEN_MARGIN) / 2 + hand.pad_depth > 0.02  # the pad reaches 2 cm past the line
    by_wall = alone("knife", _lying("knife", (wall_x + 0.02, b.center[1]), np.pi / 2, cell))
    assert graspable_arms(by_wall) == {0: loop_arms(by_wall, dual)} == {0: ()}
    assert ungraspable(by_wall) == [0]
    middle = alone("knife", _lying("knife", b.center, np.pi / 2, cell))
    assert graspable_arms(middle) == {0: loop_arms(middle, dual)} == {0: (0, 1)}
    assert ungraspable(middle) == []


def test_redraw_draws_only_the_named_objects_again():
    from lgp_binpick.problem import make_bin_problem

    base = make_bin_problem("t", "panda_dual", 5)
    seen = []

    def object_3_once(p):
        seen.append(p)
        return [3] if len(seen) == 1 else []

    p = make_bin_problem("t", "panda_dual", 5, redraw=object_3_once)
    assert len(seen) == 2 and all(np.array_equal(a.T_world_object, b.T_world_object) for a, b in zip(seen[0].objects, base.objects, strict=True))
    same = [np.array_equal(a.T_world_object, b.T_world_object) for a, b in zip(p.objects, base.objects, strict=True)]
    assert same == [i != 3 for i in range(10)]
    assert [o.kind for o in p.objects] == [o.kind for o in base.objects]
    assert _inside_bin(p) and _penetration(p) == 0.0
    # the redraw is a function of the seed: the same rejections give the same problem
    again = make_bin_problem("t", "panda_dual", 5, redraw=lambda q: [3] if np.array_equal(
        q.objects[3].T_world_object, base.objects[3].T_world_object) else [])
    assert all(np.array_equal(a.T_world_object, b.T_world_object) for a, b in zip(again.objects, p.objects, strict=True))
    with pytest.raises(ProblemError, match=r"objects \[0, 2\] still to be drawn again after 2 redraws"):
        make_bin_problem("t", "panda_dual", 5, redraw=lambda q: [2, 0], max_redraws=2)
