"""Cell files: the shipped cells match the paper's layouts; malformed files name the file and the field."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from lgp_binpick.cell import cell_names, load_cell, parse_cell
from lgp_binpick.collision import CollisionChecker
from lgp_binpick.errors import CellFileError, UnknownNameError
from lgp_binpick.workcell import Workcell

ROBOTS = Path(__file__).resolve().parents[2] / "robots"


def test_shipped_cells_are_listed_and_load():
    assert {"panda_single", "panda_dual", "panda_quad"} <= set(cell_names())
    for name in cell_names():
        spec = load_cell(name)
        assert spec.name == name
        assert spec.table_top == pytest.approx(0.0)


def test_the_flat_table_is_the_dual_cell_without_bin_walls():
    """panda_dual_table: panda_dual's arms, trays, camera and table; no bin walls (wall height 0), and its area
    on the table holds panda_dual's bin floor."""
    walled, table = load_cell("panda_dual"), load_cell("panda_dual_table")
    assert table.bin.walls(table.table_top) == {} and len(walled.bin.walls(walled.table_top)) == 4
    assert set(table.walls()) == set(walled.walls()) - set(walled.bin.walls(walled.table_top))  # the 8 tray walls
    assert [(a.base_xyz, a.home, a.drop_zone) for a in table.arms] == [(a.base_xyz, a.home, a.drop_zone) for a in walled.arms]
    assert (table.camera, table.table, table.gripper, table.bin.center) == (walled.camera, walled.table, walled.gripper, walled.bin.center)
    (x0, x1, y0, y1), (u0, u1, v0, v1) = table.bin.floor_bounds(), walled.bin.floor_bounds()
    assert x0 < u0 and x1 > u1 and y0 < v0 and y1 > v1
    assert table.bin.contains((u0 - 0.01, v0 - 0.01, 0.01)) and not walled.bin.contains((u0 - 0.01, v0 - 0.01, 0.01))


def test_tray_walls_stand_around_the_drop_zones():
    flat, trays = load_cell("panda_dual_flat"), load_cell("panda_dual")
    assert set(flat.walls()) == set(flat.bin.walls(flat.table_top))  # flat zones add no walls
    # the same cell otherwise: arms, zones' rectangles, bin, camera
    assert [(a.base_xyz, a.home, a.drop_zone.center, a.drop_zone.size) for a in flat.arms] == \
        [(a.base_xyz, a.home, a.drop_zone.center, a.drop_zone.size) for a in trays.arms]
    assert (flat.bin, flat.camera, flat.table) == (trays.bin, trays.camera, trays.table)
    extra = set(trays.walls()) - set(flat.walls())
    assert len(extra) == 8
    for a in trays.arms:
        z = a.drop_zone
        w = {k: trays.walls()[f"{a.name}_tray_{k}"] for k in ("wall_xneg", "wall_xpos", "wall_yneg", "wall_ypos")}
        # inner faces on the zone's edges, walls standing on the table, 5 cm high
        assert w["wall_xpos"].center[0] - w["wall_xpos"].size[0] / 2 == pytest.approx(z.center[0] + z.size[0] / 2)
        assert w["wall_yneg"].center[1] + w["wall_yneg"].size[1] / 2 == pytest.approx(z.center[1] - z.size[1] / 2)
        assert all(b.center[2] - b.size[2] / 2 == pytest.approx(trays.table_top) and b.size[2] == pytest.approx(0.05)
                   for b in w.values())
    wc = Workcell.load("panda_dual")
    assert extra <= set(wc.env_geometry_ids)
    assert CollisionChecker(wc).is_valid(wc.q_home)


def test_bin_floor_bounds_lie_on_the_walls_inner_faces():
    b = load_cell("panda_dual").bin
    w = b.walls()
    faces = (w["wall_xneg"].center[0] + w["wall_xneg"].size[0] / 2, w["wall_xpos"].center[0] - w["wall_xpos"].size[0] / 2,
             w["wall_yneg"].center[1] + w["wall_yneg"].size[1] / 2, w["wall_ypos"].center[1] - w["wall_ypos"].size[1] / 2)
    assert b.floor_bounds() == pytest.approx(faces)
    assert b.floor_bounds(0.01) == pytest.approx((faces[0] + 0.01, faces[1] - 0.01, faces[2] + 0.01, faces[3] - 0.01))


def test_panda_dual_is_the_paper_layout():
    s = load_cell("panda_dual")
    assert s.n_arms == 2
    b0, b1 = (np.array(a.base_xyz) for a in s.arms)
    assert np.linalg.norm(b1 - b0) == pytest.approx(1.0)  # one metre apart
    assert s.arms[0].base_rpy == s.arms[1].base_rpy  # facing the same way
    # the bin is in front of both (along their facing direction +x) and between them
    yaw = s.arms[0].base_rpy[2]
    forward = np.array([math.cos(yaw), math.sin(yaw)])
    c = np.array(s.bin.center)
    for b in (b0, b1):
        assert (c - b[:2]) @ forward > 0.2
    assert abs(c[1] - 0.5 * (b0[1] + b1[1])) < 1e-9
    # overhead camera looking straight down at the bin
    T = s.camera.T_world_camera
    assert T[:3, 2] @ np.array([0, 0, -1.0]) == pytest.approx(1.0)
    assert np.allclose(T[:2, 3], c)


def test_panda_quad_bases_on_the_corners_of_a_metre_square_around_the_bin():
    s = load_cell("panda_quad")
    B = np.array([a.base_xyz[:2] for a in s.arms])
    centre = B.mean(axis=0)
    assert np.allclose(centre, s.bin.center)
    d = np.linalg.norm(B[:, None] - B[None], axis=-1)
    sides = np.sort(d[np.triu_indices(4, 1)])
    assert np.allclose(sides[:4], 1.0) and np.allclose(sides[4:], math.sqrt(2))
    # the far pair faces the near pair: yaw differs by pi
    yaws = [a.base_rpy[2] for a in s.arms]
    assert abs(abs(yaws[2] - yaws[0]) - math.pi) < 1e-9 and abs(abs(yaws[3] - yaws[1]) - math.pi) < 1e-9


def test_camera_intrinsics_follow_the_field_of_view():
    cam = load_cell("panda_dual").camera
    f = cam.K[1, 1]
    # the top image row sees the ray at half the vertical field of view
    assert math.degrees(2 * math.atan((cam.height / 2) / f)) == pytest.approx(cam.fovy_deg)
    # the look-at point projects onto the image centre
    T = cam.T_world_camera
    p_cam = T[:3, :3].T @ (np.array(cam.look_at) - T[:3, 3])
    uv = (cam.K @ p_cam)[:2] / p_cam[2]
    assert np.allclose(uv, [(cam.width - 1) / 2, (cam.height - 1) / 2])


def test_unknown_cell_lists_the_valid_names():
    with pytest.raises(UnknownNameError) as e:
        load_cell("panda_octo")
    msg = str(e.value)
    assert "panda_octo" in msg and "panda_dual" in msg and "panda_quad" in msg
    with pytest.raises(UnknownNameError, match="panda_single"):
        load_cell("/nonexistent/cell.toml")


def test_cell_by_path(tmp_path):
    p = tmp_path / "mine.toml"
    p.write_text((ROBOTS / "panda_dual.toml").read_text().replace('name = "panda_dual"', 'name = "mine"'))
    s = load_cell(p)
    assert s.name == "mine" and s.path == str(p) and s.n_arms == 2


def _dual_text() -> str:
    return (ROBOTS / "panda_dual_flat.toml").read_text()  # the flat zones: the tray cases add their walls


@pytest.mark.parametrize(
    "old, new, field, words",
    [
        ('name = "panda_dual_flat"', "", "name", "missing"),
        ('base_xyz = [0.0, -0.5, 0.0]', 'base_xyz = [0.0, -0.5]', "arms[0].base_xyz", "list of 3"),
        ('base_xyz = [0.0, 0.5, 0.0]', 'base_xyz = [0.0, 0.5, -0.02]', "arms[1].base_xyz", "intersects the table"),
        ('base_xyz = [0.0, 0.5, 0.0]', 'base_xyz = [-0.25, 0.5, -0.1]', "arms[1].base_xyz", "intersects the table"),
        ('base_xyz = [0.0, 0.5, 0.0]', 'base_xyz = [0.0, 0.5, nan]', "arms[1].base_xyz[2]", "finite"),
        ("[camera]", "[camera]\nzoom = 2", "camera.zoom", "unknown key; valid keys here: position"),
        ("[bin]", "[bni]\n[bin]", "bni", "unknown key; valid keys here: name"),
        ("center = [0.45, 0.0]            #", "center = [1.25, 0.0]            #", "bin.center", "does not stand on the table"),
        ("wall_thickness = 0.01", 'wall_thickness = "thin"', "bin.wall_thickness", "number"),
        ("wall_thickness = 0.01", "wall_thickness = 0.01\ntable_margin = -0.1", "bin.table_margin", ">= 0 [m]"),
        ("inner_size = [0.36, 0.44, 0.04]", "inner_size = [0.36, -0.44, 0.04]", "bin.inner_size[1]", "positive"),
        ("inner_size = [0.36, 0.44, 0.04]", "inner_size = [0.36, 0.44, -0.04]", "bin.inner_size[2]", ">= 0 [m] (0: an area"),
        ("fovy_deg = 40.0", "fovy_deg = 200.0", "camera.fovy_deg", "between"),
        ('model = "panda"', 'model = "ur5"', "robot.model", "valid: panda"),
        ("home = [0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398]\ndrop_zone = { center = [0.30, -0.80",
         "home = [0.0, -0.785398]\ndrop_zone = { center = [0.30, -0.80", "arms[0].home", "list of 7"),
        ("center = [0.30, 0.80, 0.0]", "center = [0.30, 1.80, 0.0]", "arms[1].drop_zone.center", "not on the table"),
        ("max_opening = 0.08", "max_opening = 0.12", "gripper.max_opening", "0.08"),
        ("size = [0.30, 0.30] }", "size = [0.30, 0.30], wall_height = -0.05 }", "arms[0].drop_zone.wall_height", ">= 0"),
        ("drop_zone = { center = [0.30, 0.80, 0.0], size = [0.30, 0.30] }",
         "drop_zone = { center = [0.30, 0.92, 0.0], size = [0.30, 0.30], wall_height = 0.05 }",
         "arms[1].drop_zone.wall_height", "do not stand on the table"),
    ],
)
def test_malformed_cell_file_names_file_and_field(tmp_path, old, new, field, words):
    text = _dual_text()
    assert old in text, old
    p = tmp_path / "bad.toml"
    p.write_text(text.replace(old, new, 1))
    with pytest.raises(CellFileError) as e:
        load_cell(p)
    assert e.value.path == str(p) and e.value.field == field
    assert str(p) in str(e.value) and field in str(e.value) and words in str(e.value)


def test_invalid_toml_and_missing_tables(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("name = 'x'\n[robot\n")
    with pytest.raises(CellFileError, match="not valid TOML"):
        load_cell(p)
    data = tomllib.loads(_dual_text())
    data["bin"] = 3
    with pytest.raises(CellFileError, match="'bin'.*must be a table"):
        parse_cell(data, "mem.toml")
    data = tomllib.loads(_dual_text())
    data["arms"] = []
    with pytest.raises(CellFileError, match="arms"):
        parse_cell(data, "mem.toml")
    data = tomllib.loads(_dual_text())
    data["arms"][1]["name"] = "a0"
    with pytest.raises(CellFileError, match="unique"):
        parse_cell(data, "mem.toml")


def test_bin_no_arm_can_reach(tmp_path):
    data = tomllib.loads(_dual_text())
    # a long table, the bin at its far end, 1.5 m in front of both bases
    data["table"]["center"] = [1.0, 0.0, -0.025]
    data["table"]["size"] = [2.6, 2.0, 0.05]
    data["bin"]["center"] = [2.0, 0.0]
    data["camera"]["position"] = [2.0, 0.0, 1.0]
    data["camera"]["look_at"] = [2.0, 0.0, 0.0]
    with pytest.raises(CellFileError) as e:
        parse_cell(data, "far.toml")
    assert e.value.field == "bin.center" and "no arm can reach" in str(e.value)
    data["bin"]["center"] = [0.8, 0.0]  # within reach again
    parse_cell(data, "near.toml")
