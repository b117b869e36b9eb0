"""The foundation commands: info, bench collision, import-objects, demo; names or paths everywhere."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from lgp_binpick.cli import main
from lgp_binpick.workcell import Workcell

ROOT = Path(__file__).resolve().parents[2]


def _run(capsys, *argv) -> tuple[int, str, str]:
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_info_json_contract(capsys, dual):
    rc, out, _ = _run(capsys, "info", "--cell", "panda_dual", "--problem", "centred", "--seed", "0", "--json")
    assert rc == 0
    r = json.loads(out)
    assert (r["cell"], r["arms"], r["dof"]) == ("panda_dual", 2, 14)
    assert r["collision_pairs"] == len(dual.geom_model.collisionPairs)
    assert len(r["objects"]) == 10
    for o in r["objects"]:
        assert isinstance(o["name"], str) and set(o["reachable_by"]) <= {0, 1}
    # objects in the middle of the bin are reachable by both arms of the paper's cell
    assert sum(o["reachable_by"] == [0, 1] for o in r["objects"]) >= 5


def test_info_reachability_matches_the_library(capsys, dual, loop_arms):
    """The CLI's reachable_by is what round 0 of the loop decides on a bin holding only that object: its oracle
    proposals and action space."""
    from lgp_binpick.problem_catalog import load_problem

    rc, out, _ = _run(capsys, "info", "--problem", "excentred", "--seed", "3", "--json")
    assert rc == 0
    r = json.loads(out)
    p = load_problem("excentred", 3)
    for o, ro in zip(p.objects, r["objects"], strict=True):
        assert ro["name"] == o.kind and ro["reachable_by"] == list(loop_arms(p.with_poses([o.T_world_object], ids=[o.id]), dual))


def test_info_text_and_paths(capsys, tmp_path):
    cell = tmp_path / "cell.toml"
    cell.write_text((ROOT / "robots" / "panda_dual.toml").read_text().replace('name = "panda_dual"', 'name = "my_cell"'))
    prob = tmp_path / "prob.py"
    prob.write_text(
        "from lgp_binpick.problem import make_bin_problem\n"
        "def make_problem(seed, cell='panda_dual'):\n"
        "    return make_bin_problem('three', cell, seed, n_objects=3)\n"
    )
    rc, out, _ = _run(capsys, "info", "--cell", str(cell), "--problem", str(prob), "--seed", "2")
    assert rc == 0
    assert "cell my_cell: 2 arms" in out and "problem three (seed 2" in out and out.count("reachable by") == 3


def test_bad_names_exit_2_with_the_valid_ones(capsys):
    rc, _, err = _run(capsys, "info", "--cell", "panda_octo", "--problem", "centred")
    assert rc == 2 and "unknown cell 'panda_octo'" in err and "panda_dual" in err
    rc, _, err = _run(capsys, "info", "--problem", "tidy_desk")
    assert rc == 2 and "unknown problem 'tidy_desk'" in err and "excentred" in err
    rc, _, err = _run(capsys, "info", "--problem", "centred", "--objects", "/nonexistent/objects")
    assert rc == 2 and "does not exist" in err
    rc, _, err = _run(capsys, "bench", "collision", "--cell", "nope")
    assert rc == 2 and "panda_quad" in err
    rc, _, err = _run(capsys, "bench", "collision", "--samples", "0")
    assert rc == 2 and "--samples" in err


def test_bench_collision_json_contract(capsys):
    rc, out, err = _run(capsys, "bench", "collision", "--cell", "panda_dual", "--samples", "60", "--seed", "1", "--repeats", "1", "--json")
    assert rc == 0 and "repeat 1/1" in err  # progress on stderr, JSON alone on stdout
    r = json.loads(out)
    for key in ("cell", "dof", "samples", "us_per_check_broadphase", "us_per_check_pairwise", "speedup", "agreement"):
        assert key in r
    assert (r["cell"], r["dof"], r["samples"]) == ("panda_dual", 14, 60)
    assert r["agreement"] == 1.0 and r["agreement_capsule_prefilter"] == 1.0 and r["agreement_aabb_tree"] == 1.0
    assert r["us_per_check_pairwise"] > r["us_per_check_broadphase"] > 0
    assert r["speedup"] == pytest.approx(r["us_per_check_pairwise"] / r["us_per_check_broadphase"], rel=0.01)


def test_bench_collision_model_check_json_contract(capsys):
    """``--model-check``: the under-approximation per link [mm]; the optimiser's spheres contain every mesh,
    the worst is the URDF's finger boxes inside ``finger.stl`` (see lgp_binpick.motion.model_check)."""
    rc, out, _ = _run(capsys, "bench", "collision", "--cell", "panda_single", "--model-check", "--states", "1",
                      "--spacing", "0.004", "--json")
    assert rc == 0
    r = json.loads(out)
    assert r["cell"] == "panda_single" and r["states"] == 1
    assert r["worst_under_approximation_mm"] == max(r["per_link_mm"].values())
    assert max(r["per_model_per_link_mm"]["spheres"].values()) <= 1.0
    assert r["worst_link"] in ("panda_leftfinger", "panda_rightfinger") and r["worst_model"] == "collision_model"
    rc, _, err = _run(capsys, "bench", "collision", "--model-check", "--states", "0")
    assert rc == 2 and "states" in err


def test_console_entry_point_runs_in_a_fresh_process():
    """``python -m lgp_binpick info`` in a fresh process (the entry point `make demo` goes through)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.run([sys.executable, "-m", "lgp_binpick", "info", "--json"], capture_output=True, text=True, env=env, timeout=120)
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    assert r["cell"] == "panda_dual" and len(r["objects"]) == 10


def test_info_on_the_real_objects(capsys, ycb_dir):
    rc, out, _ = _run(capsys, "info", "--problem", "centred", "--objects", str(ycb_dir), "--json")
    assert rc == 0
    r = json.loads(out)
    assert r["objects_dir"] == str(ycb_dir)
    names = {o["name"] for o in r["objects"]}
    assert names == {"banana", "large_clamp", "screwdriver", "adjustable_wrench", "knife"}
    assert any(o["reachable_by"] for o in r["objects"])


def test_import_objects_from_the_ycb_layout(capsys, tmp_path, ycb_dir):
    """A YCB-style download (here made from two shared surfaces) becomes a loadable object folder."""
    pytest.importorskip("coacd", reason="the optional 'mesh' extra (coacd) is not installed")
    from lgp_binpick.objects import load_object_set

    ycb = tmp_path / "ycb"
    for ycb_id, name in (("011_banana", "banana"), ("032_knife", "knife")):
        (ycb / ycb_id / "google_16k").mkdir(parents=True)
        shutil.copy(ycb_dir / name / "visual.obj", ycb / ycb_id / "google_16k" / "textured.obj")
    (ycb / "999_not_an_object").mkdir()
    out = tmp_path / "objects"
    rc, stdout, _ = _run(capsys, "import-objects", "--ycb", str(ycb), "--out", str(out), "--names", "banana", "--fast", "--max-hulls", "4", "--json")
    assert rc == 0
    r = json.loads(stdout)
    assert set(r["objects"]) == {"banana"}
    lib = load_object_set(out)
    assert set(lib) == {"banana"}
    assert lib["banana"].mass == pytest.approx(0.066)  # the published YCB mass
    assert 1 <= len(lib["banana"].convex_piece_paths()) <= 4
    meta = json.loads((out / "objects.json").read_text())
    assert meta["banana"]["ycb_id"] == "011_banana" and len(meta["banana"]["inertia_at_com_kg_m2"]) == 3
    # the imported object is usable by a problem
    rc, stdout, _ = _run(capsys, "info", "--problem", "centred", "--objects", str(out), "--json")
    assert rc == 0 and {o["name"] for o in json.loads(stdout)["objects"]} == {"banana"}
    # bad input
    rc, _, err = _run(capsys, "import-objects", "--ycb", str(ycb), "--out", str(out), "--names", "pineapple")
    assert rc == 2 and "011_banana" in err and "knife" in err
    rc, _, err = _run(capsys, "import-objects", "--ycb", str(tmp_path / "nothing"), "--out", str(out))
    assert rc == 2 and "does not exist" in err


def test_import_objects_without_coacd_says_what_to_install(capsys, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "coacd", None)  # makes `import coacd` fail, as when it is not installed
    rc, _, err = _run(capsys, "import-objects", "--ycb", str(tmp_path), "--out", str(tmp_path / "o"))
    assert rc == 2 and "coacd" in err and "lgp-binpick[mesh]" in err


def test_workcell_describe_matches_info_keys(dual):
    d = Workcell.describe(dual)
    assert {"cell", "arms", "dof", "collision_pairs"} <= set(d)
