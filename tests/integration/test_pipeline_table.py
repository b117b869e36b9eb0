"""An object knocked out of the bin onto the table beside it, in MuJoCo (``PerceptionConfig.table_margin``).

A knife put on ``panda_tri``'s table beyond the bin's +y wall: the simulator has it there after settling;
the loop that clears the bin only stops at once and leaves it; the loop that clears the strip beside the bin
sees it in the depth image (grasps on its footprint), plans, and MuJoCo delivers it to a tray, the record
saying it came from the table.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from lgp_binpick.loop.config import ExecutionConfig, PerceptionConfig, PipelineConfig
from lgp_binpick.loop.pipeline import Pipeline
from lgp_binpick.problem_catalog import load_sized_problem

HAS_SIM = importlib.util.find_spec("lgp_binpick.sim") is not None and importlib.util.find_spec("lgp_binpick.sim.executor") is not None

#: the knife's centre beyond the +y wall's outer face [m], and the strip the loop clears [m]
GAP, MARGIN = 0.09, 0.12


def _knife_beside_the_bin():
    """``panda_tri`` with one knife lying on the table beyond the +y wall, its long side along x."""
    from lgp_binpick.problem import ObjectInstance, Problem

    base = load_sized_problem("centred", 0, "panda_tri", n_objects=1)
    b = base.cell.bin
    T = np.eye(4)
    T[:3, 3] = (b.center[0] + 0.02, b.floor_bounds()[3] + b.wall_thickness + GAP, base.cell.table_top + 0.0075)
    return Problem(base.name, base.cell, (ObjectInstance("knife", T, 0),), base.library, base.placement, base.seed), T


@pytest.mark.skipif(not HAS_SIM, reason="needs lgp_binpick.sim (MuJoCo)")
def test_a_knife_beside_the_bin_is_seen_proposed_and_picked():
    from lgp_binpick.loop.world import MujocoWorld

    p, T = _knife_beside_the_bin()
    records = {}
    for margin in (0.0, None):  # None: the cell's strip (panda_tri's file: 12 cm)
        world = MujocoWorld(p)
        assert world.object_poses() == {}  # not in the bin
        table = world.table_poses(MARGIN)
        assert list(table) == [0] and np.linalg.norm(table[0][:2, 3] - T[:2, 3]) < 0.01  # settled where put
        assert world.table_poses(GAP - 0.03) == {}  # beyond a narrower strip
        cfg = PipelineConfig(perception=PerceptionConfig(table_margin=margin), execution=ExecutionConfig(executor="mujoco"),
                             max_rounds=3, max_idle_rounds=2)
        pipe = Pipeline(world.problem, cfg, seed=0, world=world)
        assert pipe.table_margin == (MARGIN if margin is None else margin)
        if margin is None:
            gs = pipe.propose()
            # the depth image's grasps lie on the knife: within its half-width of its axis and its half-length
            # of its centre (the knife lies along x), closing across it
            axis = table[0][:3, :3] @ np.array([1.0, 0.0, 0.0])
            assert gs and all(np.linalg.norm(np.cross(axis, g.position - table[0][:3, 3]))[()] < 0.02
                              and abs(axis @ (g.position - table[0][:3, 3])) < 0.11 for g in gs)
        records[margin] = pipe.run()  # (a proposal changes nothing the run decides: no random draw, nothing moved)
    off, on = records[0.0], records[None]
    assert off.rounds == 0 and off.stop_reason == "bin_empty" and off.final == {0: "elsewhere"}
    assert on.picked == 1 and on.final == {0: "picked"} and on.stop_reason == "bin_empty" and on.collisions == 0
    (picked,) = [r for r in on.executed if r.picked]
    assert picked.origins == ("table",) and picked.picked == (0,)
    assert on.left == {}


@pytest.mark.skipif(not HAS_SIM, reason="needs lgp_binpick.sim (MuJoCo)")
def test_the_origin_of_a_grasp_is_where_the_world_has_its_object():
    """:meth:`Pipeline.origin` against the simulator: the oracle's grasps on the knife beside the bin (the
    world's table poses) are ``table``, those on objects in the bin (its bin poses) ``bin``; a grasp over a
    wall's top, where the world has an object beside the bin (:func:`beside_bin`), is ``table`` too, though
    the table's regions of the image leave the wall out (the detector's window, the bin's, proposes there)."""
    from lgp_binpick.loop.world import MujocoWorld, beside_bin
    from lgp_binpick.types import Grasp

    p, _ = _knife_beside_the_bin()
    inside = load_sized_problem("centred", 0, "panda_tri", n_objects=3)
    for problem, where in ((p, "table"), (inside, "bin")):
        world = MujocoWorld(problem)
        pipe = Pipeline(world.problem, PipelineConfig(perception=PerceptionConfig(grasps="oracle"),
                                                      execution=ExecutionConfig(executor="mujoco")), seed=0, world=world)
        on_table = world.table_poses(MARGIN)
        assert (list(on_table) == [0]) == (where == "table")
        gs = pipe.propose()
        assert gs and {pipe.origin(g) for g in gs} == {where}
        assert {g.object_id for g in gs} <= set(on_table if where == "table" else world.object_poses())
    b, top = p.cell.bin, p.cell.table_top
    wall = np.array([b.floor_bounds()[1] + b.wall_thickness / 2, 0.0, top + 0.03])
    assert beside_bin(p.cell, wall, MARGIN) and pipe.origin(Grasp(wall, 0.0, 0.02)) == "table"
