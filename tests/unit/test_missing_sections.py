"""Every stage that needs a bin, a camera or drop zones says so on a cell without them (``robots/panda_post.toml``,
a motion-planning cell): a :class:`MissingSectionError` naming the file, the section and the stage, never an
``AttributeError`` on ``None``. The stages that do not need them (the executor's tracking and object fates,
settling on the table, the default view) work there."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lgp_binpick.cell import load_cell
from lgp_binpick.errors import MissingSectionError
from lgp_binpick.objects import object_library
from lgp_binpick.problem import ObjectInstance, Problem
from lgp_binpick.types import Grasp, JointAction
from lgp_binpick.workcell import Workcell


@pytest.fixture(scope="module")
def post():
    return load_cell("panda_post")


def _on_table(cell, kind="banana", xy=(0.35, 0.25)) -> Problem:
    lib = object_library()
    T = np.eye(4)
    T[:3, 3] = [xy[0], xy[1], cell.table_top + lib[kind].half_height() + 0.002]
    return Problem("table", cell, (ObjectInstance(kind, T, 0),), lib)


def _raises(section: str, stage: str, cell):
    """The error names the cell's file, the section and the stage."""

    class _Check:
        def __enter__(self):
            self.ctx = pytest.raises(MissingSectionError)
            self.info = self.ctx.__enter__()
            return self

        def __exit__(self, *exc):
            out = self.ctx.__exit__(*exc)
            msg = str(self.info.value)
            assert cell.path in msg and section in msg and stage in msg, msg
            return out

    return _Check()


def test_the_executor_judges_fates_with_what_the_cell_has_and_problem_state_needs_the_bin(post):
    from lgp_binpick.sim import Executor
    from lgp_binpick.sim.executor import ObjectFate

    problem = _on_table(post)
    ex = Executor.from_problem(problem)
    fates, poses = ex.object_fates()  # no bin, no drop zone: the banana on the table is elsewhere
    assert fates == {0: ObjectFate.ELSEWHERE} and np.allclose(poses[0][:3, 3], problem.objects[0].position, atol=0.01)
    assert ex.counts(fates).elsewhere == 1 and ex.counts(fates).total == 1
    with _raises("bin", "Executor.problem_state", post):
        ex.problem_state(problem)


def test_settling_on_a_cell_without_a_bin_rests_the_object_on_the_table(post):
    from lgp_binpick.sim.settle import in_bin, settle, single_object_problem

    res = settle(_on_table(post))
    assert res.success and res.inside == (True,)
    assert abs(res.problem.objects[0].position[2] - _on_table(post).objects[0].position[2]) < 0.01
    from lgp_binpick.sim.scene import scene_from_problem

    with _raises("bin", "sim.settle.in_bin", post):
        in_bin(scene_from_problem(_on_table(post)), 0)
    with _raises("bin", "single_object_problem", post):
        single_object_problem(post, "banana", object_library(), 0)


def test_pick_planning_needs_drop_zones(post):
    from lgp_binpick.motion.pick import PickPlanner
    from lgp_binpick.sim.simple_plan import simple_pick_round

    w = Workcell(post)
    g = Grasp(np.array([0.35, 0.25, 0.02]), 0.0, 0.03)
    with _raises("drop_zone", "simple_pick_round", post):
        simple_pick_round(w, {0: g})
    with _raises("drop_zone", "pick round's configurations", post):
        PickPlanner(w).configurations(JointAction((g,)))


def test_motion_scenarios_need_a_bin(post):
    from lgp_binpick.motion.scenarios import draw_scenario

    with _raises("bin", "motion scenarios", post):
        draw_scenario(Workcell(post), "crossing", np.random.default_rng(0))


def test_perception_needs_a_camera_and_a_bin(post):
    from lgp_binpick.perception.dataset import settle_and_raycast
    from lgp_binpick.perception.oracle import ranked_oracle_grasps
    from lgp_binpick.perception.postprocess import BinCrop
    from lgp_binpick.sim.camera import RayCamera
    from lgp_binpick.sim.scene import scene_from_problem

    problem = _on_table(post)
    with _raises("camera", "window onto the bin", post):
        BinCrop.around_bin(post, 96)
    with _raises("camera", "settle_and_raycast", post):
        settle_and_raycast(problem)
    with _raises("camera", "oracle", post):
        ranked_oracle_grasps(problem, np.zeros((4, 4)), -np.ones((4, 4), int))
    with _raises("camera", "depth camera", post):
        RayCamera(scene_from_problem(problem))


def test_a_camera_without_drop_zones_shades_the_table_and_the_default_view_needs_no_bin(post):
    """The camera's picture tints the drop zones; a cell with a camera and no zone gives the same picture (the
    overhead camera does not see the zones), and the default view of a cell without a bin looks at the table."""
    from lgp_binpick.sim.camera import depth_image
    from lgp_binpick.sim.render import default_view
    from lgp_binpick.sim.scene import scene_from_problem

    dual = load_cell("panda_dual_table")
    bare = dataclasses.replace(dual, arms=tuple(dataclasses.replace(a, drop_zone=None) for a in dual.arms))
    with_zones = depth_image(scene_from_problem(_on_table(dual)), rgb=True)
    img = depth_image(scene_from_problem(_on_table(bare)), rgb=True)
    assert img.rgb.shape[:2] == img.depth.shape and np.array_equal(img.depth, with_zones.depth, equal_nan=True)
    assert np.array_equal(img.rgb, with_zones.rgb)  # the overhead camera does not see the zones
    view = default_view(scene_from_problem(_on_table(post)))
    assert np.allclose(view.look_at[:2], 0.6 * np.asarray(post.table.center[:2]) + 0.4 * np.zeros(2))
