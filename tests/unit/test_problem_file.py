"""Problem files (TOML): the shipped one loads by name and by path, draws what it says, and a malformed file
names the file, the key and what is valid; the CLI takes cell and problem files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lgp_binpick.cli import main
from lgp_binpick.errors import MissingSectionError, ProblemFileError, UnknownNameError
from lgp_binpick.problem_catalog import load_problem, load_sized_problem, problem_names

ROOT = Path(__file__).resolve().parents[2]

EXPLICIT = '''
name = "two_by_hand"
cell = "panda_dual"

[[objects.poses]]
kind = "banana"
xyz = [0.40, -0.05, 0.02]
yaw = 0.3

[[objects.poses]]
kind = "knife"
xyz = [0.50, 0.08, 0.01]
'''

RANDOM = '''
name = "four_knives"
cell = "panda_dual"

[objects]
kinds = ["knife"]
count = 4
spread = 0.05
redraw = "none"

[seed]
fixed = 7
'''


def test_the_shipped_problem_file_is_registered_and_loads_by_path():
    assert "centred_tri" in problem_names()
    a = load_problem("centred_tri", seed=2)
    b = load_problem(str(ROOT / "problems" / "centred_tri.toml"), seed=2)
    assert a.cell.name == "panda_tri" and len(a.objects) == 9
    assert [o.kind for o in a.objects] == [o.kind for o in b.objects]
    assert all(np.allclose(x.T_world_object, y.T_world_object) for x, y in zip(a.objects, b.objects, strict=True))
    # every object inside the bin, and another seed draws other poses
    assert all(a.cell.bin.contains(o.position) for o in a.objects)
    c = load_problem("centred_tri", seed=3)
    assert not np.allclose(a.objects[0].position, c.objects[0].position)
    assert len(load_sized_problem("centred_tri", 2, n_objects=3).objects) == 3


def test_explicit_poses_are_kept(tmp_path):
    p = tmp_path / "hand.toml"
    p.write_text(EXPLICIT)
    prob = load_problem(str(p))
    assert prob.name == "two_by_hand" and [o.kind for o in prob.objects] == ["banana", "knife"]
    assert prob.objects[0].position == pytest.approx([0.40, -0.05, 0.02])
    assert prob.objects[0].T_world_object[:2, 0] == pytest.approx([np.cos(0.3), np.sin(0.3)])
    assert prob.placement == "custom"


def test_kinds_count_and_a_fixed_seed(tmp_path):
    p = tmp_path / "knives.toml"
    p.write_text(RANDOM)
    a, b = load_problem(str(p), seed=0), load_problem(str(p), seed=5)
    assert [o.kind for o in a.objects] == ["knife"] * 4 and a.seed == b.seed == 7
    assert all(np.allclose(x.T_world_object, y.T_world_object) for x, y in zip(a.objects, b.objects, strict=True))


@pytest.mark.parametrize(
    "text, key, words",
    [
        (EXPLICIT.replace('cell = "panda_dual"', 'cell = "panda_octo"'), "cell", "unknown cell 'panda_octo'"),
        (EXPLICIT.replace('cell = "panda_dual"', 'cell = "nowhere.toml"'), "cell", "nowhere.toml"),
        (EXPLICIT.replace('kind = "knife"', 'kind = "spoon"'), "objects.poses[1].kind", "valid: adjustable_wrench"),
        (EXPLICIT.replace("xyz = [0.40, -0.05, 0.02]", "xyz = [0.40, -0.05]"), "objects.poses[0].xyz", "list of 3"),
        (EXPLICIT.replace("xyz = [0.40, -0.05, 0.02]", "xyz = [4.0, -0.05, 0.02]"), "objects.poses[0].xyz",
         "not over the table"),
        (EXPLICIT.replace("yaw = 0.3", 'yaw = "left"'), "objects.poses[0].yaw", "must be a number"),
        (RANDOM.replace("count = 4", "count = 0"), "objects.count", "integer >= 1"),
        (RANDOM.replace('redraw = "none"', 'redraw = "sometimes"'), "objects.redraw", "valid: ungraspable, none"),
        (RANDOM.replace("spread = 0.05", "spread = -0.05"), "objects.spread", "positive"),
        (RANDOM.replace("spread = 0.05", "sprad = 0.05"), "objects.sprad", "unknown key; valid keys here: count"),
        (RANDOM.replace("fixed = 7", "fixed = -1"), "seed.fixed", "integer >= 0"),
        (RANDOM + '\n[goals]\nkind = "tidy"\n', "goals.kind", "valid: drop_zones"),
        (RANDOM.replace('kinds = ["knife"]', 'kinds = []'), "objects.kinds", "non-empty list"),
        (RANDOM.replace("[seed]", 'placement = "grid"\n[seed]'), "objects.placement", "valid: random, explicit"),
        ("name = 'x'\ncell = 'panda_dual'\n", "objects", "missing table"),
        ("name = 'x'\ncel = 'panda_dual'\n", "cel", "unknown key"),
        ("name = 'x\n", "<toml>", "not valid TOML"),
    ],
)
def test_malformed_problem_files_name_the_file_and_key(tmp_path, text, key, words):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ProblemFileError) as e:
        load_problem(str(p))
    assert e.value.path == str(p) and e.value.field == key, str(e.value)
    assert str(p) in str(e.value) and words in str(e.value)


def test_a_missing_file_lists_the_registered_problems():
    with pytest.raises(UnknownNameError, match="centred_tri"):
        load_problem("no/such/problem.toml")


def test_a_random_placement_on_a_cell_without_bin_names_the_section(tmp_path):
    cell = tmp_path / "motion.toml"
    cell.write_text('name = "m"\n[robot]\nmodel = "panda"\n[[arms]]\nname = "a0"\nbase_xyz = [0, 0, 0]\n'
                    'home = [0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398]\n'
                    'drop_zone = { center = [0.3, -0.4, 0.0], size = [0.2, 0.2] }\n'
                    '[table]\ncenter = [0.3, 0.0, -0.025]\nsize = [1.2, 1.2, 0.05]\n')
    p = tmp_path / "prob.toml"
    p.write_text(RANDOM.replace('cell = "panda_dual"', 'cell = "motion.toml"'))
    with pytest.raises(MissingSectionError, match=r"motion.toml.*no \[bin\]"):
        load_problem(str(p))


def test_info_takes_a_cell_file_and_a_problem_file(capsys, tmp_path):
    p = tmp_path / "hand.toml"
    p.write_text(EXPLICIT.replace('cell = "panda_dual"', 'cell = "panda_dual90"').replace("0.40, -0.05", "0.0, -0.05")
                 .replace("0.50, 0.08", "0.05, 0.08"))
    rc = main(["info", "--cell", str(ROOT / "robots" / "panda_dual90.toml"), "--problem", str(p)])
    out = capsys.readouterr().out
    assert rc == 0 and "cell panda_dual90: 2 arms" in out and "problem two_by_hand" in out and out.count("reachable by") == 2
    rc = main(["info", "--cell", str(ROOT / "robots" / "panda_tri.toml")])
    out = capsys.readouterr().out
    assert rc == 0 and "cell panda_tri: 3 arms" in out and "cylinder table" in out
    bad = tmp_path / "bad.toml"
    bad.write_text(EXPLICIT.replace('kind = "knife"', 'kind = "spoon"'))
    rc = main(["info", "--problem", str(bad)])
    err = capsys.readouterr().err
    assert rc == 2 and "objects.poses[1].kind" in err and str(bad) in err


def test_info_of_a_cell_without_bin_prints_the_cell_alone(capsys, tmp_path):
    cell = tmp_path / "motion.toml"
    cell.write_text('name = "m"\n[robot]\nmodel = "panda"\n[[arms]]\nname = "a0"\nbase_xyz = [0, 0, 0]\n'
                    'home = [0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398]\n'
                    '[table]\ncenter = [0.3, 0.0, -0.025]\nsize = [1.2, 1.2, 0.05]\n'
                    '[[obstacles]]\nname = "post"\nshape = "box"\nxyz = [0.5, 0.0, 0.2]\nsize = [0.1, 0.1, 0.4]\n')
    rc = main(["info", "--cell", str(cell)])
    out = capsys.readouterr().out
    assert rc == 0 and "cell m: 1 arms" in out and "no bin, camera or drop zones" in out and "obstacles: post" in out


def test_view_exports_a_problem_file_on_its_own_cell(capsys, tmp_path):
    p = tmp_path / "hand.toml"
    p.write_text(EXPLICIT)
    out = tmp_path / "hand.html"
    rc = main(["view", "--problem", str(p), "--export", str(out), "--next-free-port"])
    assert rc == 0 and out.is_file() and out.stat().st_size > 0


def test_cell_and_problem_files_are_package_data():
    """Every shipped cell and problem file is matched by pyproject.toml's package data (the wheel holds them)."""
    import fnmatch
    import tomllib

    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    for pkg, folder in (("lgp_binpick.robots", "robots"), ("lgp_binpick.problems", "problems")):
        assert cfg["package-dir"][pkg] == folder and pkg in cfg["packages"]
        globs = cfg["package-data"][pkg]
        files = sorted((ROOT / folder).glob("*.toml"))
        assert files and all(any(fnmatch.fnmatch(f.name, g) for g in globs) for f in files)
