"""The collision approximations against the exact meshes: analytic distances against Coal, the surface grid,
the under-approximation per link on a random state, the visual meshes against the collision model."""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.motion.model_check import (
    MODELS,
    ModelCheckConfig,
    _analytic_distance,
    coal_point_distance,
    model_check,
    surface_grid,
    visual_check,
)

LINKS = [f"panda_link{i}" for i in range(8)] + ["panda_hand"]
FINGERS = ["panda_leftfinger", "panda_rightfinger"]


def test_analytic_distances_match_coal(rng):
    """Signed point distances to a box and a capsule equal Coal's (inside and outside)."""
    M = pin.SE3(pin.utils.rpyToMatrix(0.3, -0.7, 1.1), np.array([0.1, -0.2, 0.05]))
    P = M.translation + rng.uniform(-0.08, 0.08, (300, 3))
    for g in (coal.Box(0.06, 0.03, 0.09), coal.Capsule(0.02, 0.1)):
        d = _analytic_distance(P, g, M)
        ref = coal_point_distance(g, M, P)
        assert (d < 0).any() and (d > 0).any()
        np.testing.assert_allclose(d, ref, atol=1e-6)


def test_surface_grid_covers_each_triangle_within_the_spacing(rng):
    """Every point of a triangle lies within ``spacing`` of a grid point (and the vertices are in it)."""
    V = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.02, 0.05, 0.01], [0.0, 0.0, 0.3]])
    F = np.array([[0, 1, 2], [0, 2, 3]])
    spacing = 0.004
    G = surface_grid(V, F, spacing)
    assert all(np.min(np.linalg.norm(G - v, axis=1)) < 1e-12 for v in V)
    for f in F:
        w = rng.dirichlet(np.ones(3), 2000)
        X = w @ V[f]
        d = np.min(np.linalg.norm(X[:, None, :] - G[None, :, :], axis=2), axis=1)
        assert d.max() <= spacing


def test_model_check_config_rejects_bad_values():
    with pytest.raises(InvalidInputError, match="states"):
        ModelCheckConfig(states=0)
    with pytest.raises(InvalidInputError, match="spacing"):
        ModelCheckConfig(spacing=0.0)


def test_every_approximation_contains_the_link_meshes(dual):
    """On a random state, with random gripper openings: the optimiser's spheres contain every exact mesh,
    fingers included, and the checker's geometry, hulls and capsules contain the link and hand STLs (to
    1 mm plus the grid's spacing); the URDF's finger boxes lie well inside ``finger.stl``, the check finds it."""
    opening = dual.gripper_opening(0)
    r = model_check(dual, ModelCheckConfig(states=1, spacing=0.003, seed=3))
    assert dual.gripper_opening(0) == opening  # restored
    assert set(r.per_model_per_link_m) == set(MODELS)
    for link in LINKS + FINGERS:
        assert r.per_model_per_link_m["spheres"][link] <= 1e-3, link
    for m in ("collision_model", "convex_hulls", "capsules"):
        for link in LINKS:
            assert r.per_model_per_link_m[m][link] <= 1e-3, (m, link)
    for link in FINGERS:  # finger.stl fills the real finger's recess between pad and sledge
        assert 0.008 < r.per_model_per_link_m["collision_model"][link] < 0.012
    assert r.worst_m == max(r.per_link_m.values()) and r.worst_link in FINGERS
    js = r.to_json()
    assert js["worst_under_approximation_mm"] == round(1e3 * r.worst_m, 2) and set(js["per_link_mm"]) == set(LINKS + FINGERS)


def test_visual_meshes_lie_within_the_collision_model(dual):
    """The real (visual) hand lies inside hand.stl to 1 mm; the visual finger inside finger.stl and inside the
    cell's finger boxes to 1 mm (the URDF's boxes left it 1.44 mm out: the cell widens the diagonal one)."""
    v = visual_check(dual, ("panda_hand", "panda_leftfinger"))
    assert v["panda_hand"]["collision_model"] <= 1e-3
    assert v["panda_leftfinger"]["finger_stl"] <= 1e-3
    assert v["panda_leftfinger"]["collision_model"] <= 1e-3
