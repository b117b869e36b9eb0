"""Cell files that describe what a cell has: optional bin, camera and drop zones, free obstacles, round tables,
bases beside the table; the shipped three-arm and 90-degree cells reach their bins and zones."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from lgp_binpick.cell import load_cell, parse_cell
from lgp_binpick.collision import CollisionChecker
from lgp_binpick.errors import CellFileError, MissingSectionError
from lgp_binpick.kinematics import reachable_arms, solve_ik
from lgp_binpick.pinhole import project
from lgp_binpick.types import Grasp
from lgp_binpick.workcell import Workcell

ROBOTS = Path(__file__).resolve().parents[2] / "robots"
HOME = [0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398]


def motion_cell(**extra) -> dict:
    """A one-arm cell with neither bin, camera nor drop zone, and the given extra keys."""
    data = {
        "name": "motion_only",
        "robot": {"model": "panda"},
        "arms": [{"name": "a0", "base_xyz": [0.0, 0.0, 0.0], "home": HOME}],
        "table": {"center": [0.3, 0.0, -0.025], "size": [1.2, 1.2, 0.05]},
    }
    data.update(extra)
    return data


def test_a_cell_without_bin_camera_or_drop_zones_builds_and_says_what_it_lacks():
    spec = parse_cell(motion_cell(), "motion.toml")
    assert spec.bin is None and spec.camera is None and spec.arms[0].drop_zone is None
    assert not spec.has("bin") and not spec.has("camera") and not spec.has("drop_zone")
    assert spec.walls() == {}
    w = Workcell(spec)
    assert set(w.env_geometry_ids) == {"table"} and CollisionChecker(w).is_valid(w.q_home)
    for section in ("bin", "camera", "drop_zone"):
        with pytest.raises(MissingSectionError) as e:
            spec.require(section, "the bin-picking loop")
        assert "motion.toml" in str(e.value) and section in str(e.value) and "the bin-picking loop" in str(e.value)


def test_stages_that_need_a_bin_name_the_missing_section():
    from lgp_binpick.problem import make_bin_problem

    spec = parse_cell(motion_cell(), "motion.toml")
    with pytest.raises(MissingSectionError, match=r"motion.toml.*no \[bin\].*bin problem"):
        make_bin_problem("p", spec, 0, 2)


def test_obstacles_are_in_coal_and_mujoco_at_their_poses():
    """A box, a cylinder and a mesh obstacle: the Coal geometry and the MuJoCo geom of each stand where the file
    says (world position of the centre), and an arm configuration that puts the TCP inside the box collides."""
    import mujoco

    from lgp_binpick import assets
    from lgp_binpick.sim.scene import build_spec

    mesh = assets.collision_mesh_path("link0")
    obstacles = [
        {"name": "post", "shape": "box", "xyz": [0.45, 0.0, 0.2], "rpy": [0.0, 0.0, 0.3], "size": [0.1, 0.1, 0.4]},
        {"name": "pipe", "shape": "cylinder", "xyz": [0.3, 0.4, 0.15], "radius": 0.04, "length": 0.3},
        {"name": "part", "shape": "mesh", "xyz": [0.3, -0.4, 0.0], "mesh": str(mesh)},
    ]
    spec = parse_cell(motion_cell(obstacles=obstacles), "motion.toml")
    w = Workcell(spec)
    m = build_spec(spec).compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    for o in obstacles:
        go = w.geom_model.geometryObjects[w.env_geometry_ids[o["name"]]]
        assert go.placement.translation == pytest.approx(o["xyz"])
        assert d.geom_xpos[m.geom(f"env/{o['name']}").id] == pytest.approx(o["xyz"], abs=1e-9) or o["shape"] == "mesh"
    # the box's rotation is the file's yaw in both
    R = pin.rpy.rpyToMatrix(0.0, 0.0, 0.3)
    assert w.geom_model.geometryObjects[w.env_geometry_ids["post"]].placement.rotation == pytest.approx(R)
    assert d.geom_xmat[m.geom("env/post").id].reshape(3, 3) == pytest.approx(R, abs=1e-9)
    # an IK solution that puts the TCP in the middle of the post collides with it, one beside it does not
    checker = CollisionChecker(w)
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    for xy, free in (((0.45, 0.0), False), ((0.3, 0.0), True)):
        T[:3, 3] = (*xy, 0.25)
        r = solve_ik(w, 0, T, w.arms[0].home)
        assert r.success
        assert checker.is_valid(r.q) == free


def test_a_base_may_stand_beside_and_below_the_table_top_where_its_link_clears_the_table():
    data = motion_cell()
    data["arms"][0]["base_xyz"] = [-0.45, 0.0, -0.2]  # beside the table (its edge at x = -0.3), 20 cm lower
    spec = parse_cell(data, "beside.toml")
    assert not spec.base_on_table(0)
    w = Workcell(spec)
    # the base link's pair with the table is checked (it is not resting on it)
    table = w.env_geometry_ids["table"]
    base = [i for i, go in enumerate(w.geom_model.geometryObjects) if go.name.startswith("a0/panda_link0")]
    pairs = {(p.first, p.second) for p in w.geom_model.collisionPairs}
    assert any((min(b, table), max(b, table)) in pairs for b in base)
    # on the table top: resting on it, that pair is left out
    spec_on = parse_cell(motion_cell(), "on.toml")
    w_on = Workcell(spec_on)
    base_on = [i for i, go in enumerate(w_on.geom_model.geometryObjects) if go.name.startswith("a0/panda_link0")]
    pairs_on = {(p.first, p.second) for p in w_on.geom_model.collisionPairs}
    assert not any((min(b, w_on.env_geometry_ids["table"]), max(b, w_on.env_geometry_ids["table"])) in pairs_on
                   for b in base_on)
    # 5 cm further in, the base link (15 cm behind the base origin) cuts into the table: rejected
    data["arms"][0]["base_xyz"] = [-0.2, 0.0, -0.02]
    with pytest.raises(CellFileError, match="intersects the table"):
        parse_cell(data, "inside.toml")


@pytest.mark.parametrize(
    "change, field, words",
    [
        ({"obstacles": [{"name": "x", "shape": "cone", "xyz": [0, 0, 0]}]}, "obstacles[0].shape", "valid: box, cylinder, mesh"),
        ({"obstacles": [{"name": "x", "shape": "box", "xyz": [0, 0, 0]}]}, "obstacles[0].size", "missing"),
        ({"obstacles": [{"name": "x", "shape": "cylinder", "xyz": [0, 0, 0], "radius": 0.1, "length": 0.2,
                         "size": [1, 1, 1]}]}, "obstacles[0].size", "only of: box"),
        ({"obstacles": [{"name": "x", "shape": "mesh", "xyz": [0, 0, 0], "mesh": "nowhere.stl"}]}, "obstacles[0].mesh",
         "no mesh file"),
        ({"obstacles": [{"name": "table", "shape": "box", "xyz": [0, 0, 0], "size": [1, 1, 1]}]}, "obstacles[0].name",
         "unique"),
        ({"table": {"shape": "round", "center": [0, 0, 0], "radius": 1.0, "thickness": 0.05}}, "table.shape",
         "valid: box, cylinder"),
        ({"table": {"shape": "cylinder", "center": [0, 0, -0.025], "size": [1, 1, 0.05]}}, "table.size", "radius and thickness"),
    ],
)
def test_malformed_obstacles_and_tables_name_the_key(change, field, words):
    with pytest.raises(CellFileError) as e:
        parse_cell(motion_cell(**change), "bad.toml")
    assert e.value.field == field and words in str(e.value) and "bad.toml" in str(e.value)


def test_a_round_table_is_a_cylinder_in_coal_and_drawn_as_one_in_mujoco():
    """Coal's table is the exact cylinder; MuJoCo collides with its bounding box (its cylinder contacts let
    settling objects jump out of the bin) and draws the cylinder as a non-colliding visual."""
    import coal
    import mujoco

    from lgp_binpick.sim.scene import build_spec

    spec = load_cell("panda_tri")
    assert spec.table.shape == "cylinder" and spec.table.radius == pytest.approx(0.95)
    assert spec.on_table((0.0, 0.94)) and not spec.on_table((0.7, 0.7))  # inside its square, outside its disc
    w = Workcell(spec)
    g = w.geom_model.geometryObjects[w.env_geometry_ids["table"]].geometry
    assert isinstance(g, coal.Cylinder) and g.radius == pytest.approx(0.95) and 2 * g.halfLength == pytest.approx(0.05)
    m = build_spec(spec).compile()
    gid, vid = m.geom("env/table").id, m.geom("env/table_visual").id
    assert m.geom_type[gid] == mujoco.mjtGeom.mjGEOM_BOX and m.geom_size[gid] == pytest.approx([0.95, 0.95, 0.025])
    assert m.geom_type[vid] == mujoco.mjtGeom.mjGEOM_CYLINDER and m.geom_size[vid][:2] == pytest.approx([0.95, 0.025])
    assert m.geom_contype[vid] == 0 and m.geom_conaffinity[vid] == 0


@pytest.mark.parametrize("name, n_arms, angle_deg", [("panda_tri", 3, 120.0), ("panda_dual90", 2, 90.0)])
def test_shipped_multi_arm_cells_reach_their_bin_zones_and_camera(name, n_arms, angle_deg):
    """Every point of a 5 x 5 grid over the whole bin floor is reachable by some arm with a top-down TCP pose
    (IK within the joint limits); 6 cm in from the walls, also collision-free (grasp and pre-grasp, fingers at
    the grasp's opening, the other arms at home); every drop zone's centre at the transfer height is reachable
    top-down by its arm; the camera sees the bin's outline."""
    spec = load_cell(name)
    assert spec.n_arms == n_arms
    c = np.array(spec.bin.center)
    ang = sorted(math.degrees(math.atan2(a.base_xyz[1] - c[1], a.base_xyz[0] - c[0])) % 360 for a in spec.arms)
    assert min(np.diff(ang + [ang[0] + 360])) == pytest.approx(angle_deg, abs=0.01)
    w = Workcell(spec)
    checker = CollisionChecker(w)
    assert checker.is_valid(w.q_home)
    top = spec.table_top
    for inset, check in ((0.0, None), (0.06, checker)):
        x0, x1, y0, y1 = spec.bin.floor_bounds(inset)
        for x in np.linspace(x0, x1, 5):
            for y in np.linspace(y0, y1, 5):
                reached = set()
                for yaw in np.linspace(0.0, math.pi, 4, endpoint=False):
                    reached |= set(reachable_arms(w, Grasp(np.array([x, y, top + 0.02]), yaw, 0.02), check))
                    if reached:
                        break
                assert reached, f"{name}: bin floor point ({x:.3f}, {y:.3f}) is reached by no arm (inset {inset} m)"
    for k, a in enumerate(spec.arms):
        T = np.eye(4)
        T[:3, :3] = np.diag([1.0, -1.0, -1.0])
        T[:3, 3] = (*a.drop_zone.center[:2], a.drop_zone.center[2] + spec.gripper.transfer_height)
        r = solve_ik(w, k, T, a.home)
        assert r.success, f"{name}: arm {a.name} does not reach its drop zone"
        q = w.compose(r.q, [k])
        assert checker.is_valid(q), f"{name}: arm {a.name} over its drop zone collides"
    rows, cols, depth = project(spec.camera, [(*xy, top + spec.bin.inner_size[2]) for xy in spec.bin.outer_corners()])
    assert np.all(depth > 0) and np.all((rows >= 0) & (rows < spec.camera.height)) and np.all(
        (cols >= 0) & (cols < spec.camera.width))


def test_shipped_files_parse_like_their_toml():
    for name in ("panda_tri", "panda_dual90"):
        p = ROBOTS / f"{name}.toml"
        assert parse_cell(tomllib.loads(p.read_text()), str(p)) == load_cell(name)


def test_a_pick_skeleton_on_a_cell_without_drop_zones_names_the_section():
    from lgp_binpick.skeleton import Skeleton
    from lgp_binpick.types import JointAction

    spec = parse_cell(motion_cell(), "motion.toml")
    with pytest.raises(MissingSectionError, match="drop_zone.*place phase"):
        Skeleton.from_action(JointAction((Grasp(np.array([0.4, 0.0, 0.02]), 0.0, 0.03),)), spec)
    # without the place phase it builds
    from lgp_binpick.skeleton import pick_phases

    sk = Skeleton.from_action(JointAction((Grasp(np.array([0.4, 0.0, 0.02]), 0.0, 0.03),)), spec,
                              phases=[p for p in pick_phases() if p.name != "place"])
    assert "place" not in sk.phase_names


def test_the_loop_names_the_section_it_lacks():
    from lgp_binpick.loop.config import ExecutionConfig, PipelineConfig
    from lgp_binpick.loop.pipeline import Pipeline
    from lgp_binpick.problem import Problem

    spec = parse_cell(motion_cell(), "motion.toml")
    with pytest.raises(MissingSectionError, match=r"motion.toml.*no \[bin\].*bin-picking loop"):
        Pipeline(Problem("empty", spec, (), {}), PipelineConfig(execution=ExecutionConfig(executor="kinematic")))


@pytest.mark.parametrize("name", ["panda_tri", "panda_dual90"])
def test_one_arm_carries_from_the_bin_to_its_zone_without_meeting_the_others_at_home(name):
    """For top-down grasps drawn over the bin floor, each arm that reaches one lifts it ``lift_height`` straight
    up and moves in a straight joint line to above its drop zone (the lift's orientation, IK from the lift), with
    the other arms at home: no such transfer collides on the exact meshes (with panda_dual's home, whose hand
    hovers over these bins' edges, 8 of 104 on panda_tri and 5 of 59 on panda_dual90 did)."""
    from lgp_binpick.kinematics import solve_grasp_ik

    spec = load_cell(name)
    w = Workcell(spec)
    checker = CollisionChecker(w)
    rng = np.random.default_rng(0)
    x0, x1, y0, y1 = spec.bin.floor_bounds(0.05)
    n = 0
    for _ in range(12):
        g = Grasp(np.array([rng.uniform(x0, x1), rng.uniform(y0, y1), spec.table_top + 0.02]), rng.uniform(-np.pi, np.pi), 0.03)
        for k, a in enumerate(spec.arms):
            r = solve_grasp_ik(w, k, g.T_world_tcp(0.0), a.home)
            if not r.success:
                continue
            T = np.array(w.tcp_pose(w.compose(r.q, [k]), k).homogeneous)
            T[2, 3] += spec.gripper.lift_height
            lift = solve_ik(w, k, T, r.q)
            T[:3, 3] = (*a.drop_zone.center[:2], max(spec.table_top + spec.gripper.transfer_height, T[2, 3]))
            drop = solve_ik(w, k, T, lift.q) if lift.success else lift
            if not drop.success:
                continue
            n += 1
            assert checker.motion_valid(w.compose(lift.q, [k]), w.compose(drop.q, [k]), 0.02), (name, a.name, g.position)
    assert n >= 12
