"""The IMAPIP loop end to end: a whole small bin, object counts, determinism, the CLI contract, Ray."""

from __future__ import annotations

import argparse
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.loop.config import (
    ExecutionConfig,
    MotionConfig,
    PerceptionConfig,
    PipelineConfig,
    SecondLookConfig,
    TaskConfig,
)
from lgp_binpick.loop.pipeline import Pipeline, clear_bin
from lgp_binpick.loop.world import KinematicWorld
from lgp_binpick.problem_catalog import load_sized_problem
from lgp_binpick.workcell import Workcell

HAS_SIM = importlib.util.find_spec("lgp_binpick.sim") is not None and importlib.util.find_spec("lgp_binpick.sim.executor") is not None
ROOT = Path(__file__).resolve().parents[2]

CONTRACT = {"cell", "problem", "policy", "seed", "objects", "picked", "rounds", "grasp_attempts", "collisions", "task_ms",
            "motion_ms", "exec_s", "rounds_detail"}


def _knife_along_the_xneg_wall(offset: float, z: float = 0.0075, cell=None):
    """Centred bin 0's cell with one knife lying along its -x wall, its middle ``offset`` [m] from the wall's
    inner face and ``z`` [m] over the table; returns (problem, x of that face). ``cell``: another cell, the
    knife where it would lie in ``panda_dual``."""
    from lgp_binpick.cell import load_cell
    from lgp_binpick.problem import ObjectInstance, Problem

    base = load_sized_problem("centred", 0, n_objects=1, cell=cell)
    b = load_cell("panda_dual").bin
    face = b.center[0] - b.inner_size[0] / 2
    T = np.eye(4)
    T[:3, :3] = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]])  # along the wall
    T[:3, 3] = (face + offset, b.center[1], base.cell.table_top + z)
    return Problem(base.name, base.cell, (ObjectInstance("knife", T, 0),), base.library, base.placement, base.seed), face


def test_kinematic_loop_clears_a_small_bin_and_conserves_objects():
    p = load_sized_problem("centred", 1, n_objects=4)
    pipe = Pipeline(p, PipelineConfig(perception=PerceptionConfig(grasps="oracle"), task=TaskConfig(policy="distance"), execution=ExecutionConfig(executor="kinematic")), seed=1)
    rec = pipe.run()
    d = rec.to_dict()
    assert CONTRACT <= set(d)
    assert d["picked"] + len(pipe.world.object_poses()) == d["objects"] == 4
    for r in rec.rounds_detail:
        assert r.in_bin + sum(len(x.picked) for x in rec.rounds_detail[: r.index + 1]) == 4
    assert d["picked"] >= 3
    assert d["grasp_attempts"] == sum(len(r["arms"]) for r in d["rounds_detail"] if r["status"] == "executed")
    assert all(r["task_ms"] > 0 for r in d["rounds_detail"])
    assert any(len(r["arms"]) == 2 for r in d["rounds_detail"])  # two arms work at once
    _record_agrees_with_itself(rec, d)


def _record_agrees_with_itself(rec, d: dict) -> None:
    """The counts of a record, its JSON and its printed summary tell one story (issue 29, items 6 and 8)."""
    assert d["rounds"] + d["idle_rounds"] == len(d["rounds_detail"])
    assert d["idle_rounds"] == sum(r["status"] not in ("executed", "pushed") for r in d["rounds_detail"])
    assert sum(d["final"].values()) == d["objects"] == len(d["final_objects"])
    assert d["final"]["picked"] == d["picked"] == len({i for r in d["rounds_detail"] for i in r["picked"]})
    assert d["final"]["in_bin"] == (d["rounds_detail"][-1]["in_bin"] if d["rounds_detail"] else d["objects"])
    assert d["collisions"] == sum(len(r["collisions"]) for r in d["rounds_detail"])
    assert all(set(c) == {"time", "body1", "body2"} for r in d["rounds_detail"] for c in r["collisions"])
    line = rec.summary()
    assert line.startswith(f"picked {d['picked']}/{d['objects']} in {d['rounds']} rounds ({d['idle_rounds']} idle)")
    assert all(f"{n} {k}" in line for k, n in d["final"].items()) and d["fingerprint"] in line
    assert d["carried_contacts"] == sum(len(r["carried_contacts"]) for r in d["rounds_detail"])
    assert f"{d['collisions']} collisions, {d['carried_contacts']} carried-object contacts;" in line


def test_same_seed_same_record():
    p = load_sized_problem("centred", 2, n_objects=4)
    cfg = PipelineConfig(perception=PerceptionConfig(grasps="oracle"), task=TaskConfig(policy="kinematic"), execution=ExecutionConfig(executor="kinematic"))
    rec = clear_bin(p, cfg, seed=5)
    a = rec.to_dict(timings=False)
    b = clear_bin(p, cfg, seed=5).to_dict(timings=False)
    assert a == b
    # the fingerprint covers the decisions and outcomes, not the timings
    import dataclasses

    fp = rec.fingerprint()
    r0 = rec.rounds_detail[0]
    rec.rounds_detail[0] = dataclasses.replace(r0, task_ms=r0.task_ms + 1.0, motion_ms=0.0, exec_s=r0.exec_s * 2)
    rec.wall_s += 100.0
    assert rec.fingerprint() == fp
    rec.rounds_detail[0] = dataclasses.replace(r0, success=tuple(not ok for ok in r0.success))
    assert rec.fingerprint() != fp
    rec.rounds_detail[0] = r0
    k = next(iter(rec.final_positions))
    rec.final_positions[k] = (9.0, 9.0, 9.0)
    assert rec.fingerprint() != fp


def test_unreachable_problem_ends_with_a_clear_report():
    from lgp_binpick.problem import ObjectInstance, Problem

    p = load_sized_problem("centred", 0, n_objects=2)
    far = []
    for o in p.objects:
        T = o.T_world_object.copy()
        T[0, 3] += 0.7  # beyond both arms' reach, still on the table
        far.append(ObjectInstance(o.kind, T, o.id))
    p = Problem(p.name, p.cell, tuple(far), p.library, p.placement, p.seed)
    rec = clear_bin(p, PipelineConfig(perception=PerceptionConfig(grasps="oracle"), execution=ExecutionConfig(executor="kinematic"), max_idle_rounds=2), seed=0)
    assert rec.picked == 0 and rec.rounds == 0 and rec.stop_reason == "no_grasp"
    assert [r.status for r in rec.rounds_detail] == ["no_grasp", "no_grasp"]
    assert set(rec.left.values()) == {"unreachable"} and len(rec.left) == 2
    # a reachable object that the loop did not get to (one round, one arm) is "missed", not "unreachable"
    near = clear_bin(load_sized_problem("centred", 0, n_objects=2),
                     PipelineConfig(perception=PerceptionConfig(grasps="oracle"), task=TaskConfig(policy="sequential"), execution=ExecutionConfig(executor="kinematic"), max_rounds=1), seed=0)
    assert near.picked == 1 and list(near.left.values()) == ["missed"]


def test_left_reasons_judge_a_flat_object_with_its_grasps_raised_as_the_loop_raises_them():
    """A flat object's oracle grasps lie at its own height, where the finger pads would be in the table;
    the loop raises them (``Pipeline._usable``) and picks such objects. Judged unraised, the untouched bin of
    centred seed 1 would call its flat wrench and knife ``unreachable``; judged as the loop proposes, they
    are ``missed`` (reachable: the loop just has not got to them)."""
    import math

    from lgp_binpick.perception.oracle import visible
    from lgp_binpick.task import reach

    pipe = Pipeline(load_sized_problem("centred", 1), PipelineConfig(perception=PerceptionConfig(grasps="oracle"), execution=ExecutionConfig(executor="kinematic")), seed=0)
    poses = pipe.world.object_poses()
    flat = [o for o in pipe.problem.objects if o.kind in ("adjustable_wrench", "knife") and poses[o.id][2, 3] < 0.012]
    assert len(flat) == 2
    for o in flat:
        gs = [g for g in pipe.problem.spec(o).grasps(poses[o.id], 0.01, max_tilt=math.radians(35), object_id=o.id)
              if visible(pipe.problem, o.id, poses, g)]
        # the premise: unraised, no arm reaches any of them (the pads in the table)
        assert gs and not any(reach(pipe.workcell, pipe.checker, k, g).success for g in gs for k in range(2))
    left = pipe.left_reasons()
    assert [left[o.id] for o in flat] == ["missed", "missed"]


def test_left_reasons_call_an_object_flush_against_a_wall_unreachable_whatever_the_loop_checked():
    """A knife flush against the -x wall: its analytic grasps pass the plain reachability test (a finger
    comes down beyond the thin wall) but not the closing check (it would close onto the wall). The judge of
    ``left_reasons`` checks the closing in either loop, so the knife is ``unreachable``; 6 cm from the wall
    it is ``missed`` (reachable, not yet picked)."""
    from lgp_binpick.task import reach
    from lgp_binpick.task.actions import ActionSpaceConfig

    def at(gap):
        return _knife_along_the_xneg_wall(0.010 + gap)[0]

    for plain in (False, True):
        cfg = PipelineConfig(perception=PerceptionConfig(grasps="oracle"), task=TaskConfig(action_space=ActionSpaceConfig(check_closing=not plain)), execution=ExecutionConfig(executor="kinematic"))
        pipe = Pipeline(at(0.001), cfg, seed=0)
        gs = pipe._raised(pipe.problem.spec(pipe.problem.objects[0]).grasps(pipe.problem.objects[0].T_world_object, 0.02, object_id=0))
        assert any(reach(pipe.workcell, pipe.checker, k, g, ActionSpaceConfig(check_closing=False)).success
                   for g in gs for k in range(2))  # the premise: the plain test passes them
        assert pipe.left_reasons() == {0: "unreachable"}
        assert Pipeline(at(0.06), cfg, seed=0).left_reasons() == {0: "missed"}


def test_a_knife_flush_against_a_wall_is_pushed_off_it_and_then_picked():
    """The knife flush against the -x wall, no grasp of it reachable (the fingers would close onto the wall):
    without wall pushes the loop has nothing to do; with them (``wall_push``) one arm pushes the knife by
    one end, in the simulator it ends more than 3 cm farther from the wall, and the next round picks it.
    The push is a round of the record (status ``pushed``), not a grasp attempt."""
    from lgp_binpick.experiments.stats import summarise_arm
    from lgp_binpick.loop.world import MujocoWorld
    from lgp_binpick.task.actions import ActionSpaceConfig

    p, _ = _knife_along_the_xneg_wall(0.011)
    b = p.cell.bin
    records = {}
    for push in (False, True):
        world = MujocoWorld(p)
        cfg = PipelineConfig(perception=PerceptionConfig(grasps="oracle"), task=TaskConfig(policy="quality", wall_push=push, action_space=ActionSpaceConfig(check_closing=True)), execution=ExecutionConfig(executor="mujoco"), max_rounds=4)
        pipe = Pipeline(world.problem, cfg, seed=0, world=world)
        x0 = world.object_poses()[0][0, 3]
        if push:
            r = pipe.step(0)
            assert r.status == "pushed" and len(r.arms) == 1 and r.exec_s > 1.0 and not r.success
            assert world.object_poses()[0][0, 3] - x0 > 0.03  # off the wall, as the simulator has it
            world = MujocoWorld(p)  # the whole loop afresh
            pipe = Pipeline(world.problem, cfg, seed=0, world=world)
        records[push] = pipe.run()
    off, on = records[False], records[True]
    assert off.rounds == 0 and off.left == {0: "unreachable"} and not off.cleared
    assert [r.status for r in on.rounds_detail] == ["pushed", "executed"] and on.cleared
    assert (on.rounds, on.grasp_attempts, on.picked) == (2, 1, 1)
    s = summarise_arm([on.to_dict() | {"bin": 0, "trial": 0}], 1)
    assert (s["push_rounds"], s["rounds"], s["grasp_attempts"], s["success_rate"]) == (1, 2, 1, 1.0)
    with pytest.raises(InvalidInputError, match="max_pushes"):
        PipelineConfig(task=TaskConfig(max_pushes=-1))
    from lgp_binpick.motion.push import wall_pushes

    with pytest.raises(InvalidInputError, match=r"labels \(H, W\)"):
        wall_pushes(np.zeros((4, 5, 3)), np.zeros((4, 4), int), b, 0.0, 0.01)
    with pytest.raises(InvalidInputError, match="turn"):
        wall_pushes(np.zeros((4, 5, 3)), np.zeros((4, 5), int), b, 0.0, 0.01, turn=2.0)


@pytest.mark.skipif(not HAS_SIM, reason="needs lgp_binpick.sim (MuJoCo)")
def test_a_knife_4_cm_from_a_wall_is_picked_with_the_fingers_opened_narrower():
    """A knife lying along the -x wall, its middle 4 cm from the wall's inner face: the network scores
    nothing there, and opened to width + 3 cm the hand model on the depth image gets down on none of the
    principal-axis grasps of its region (the outer finger would come down on the wall). With
    ``narrow_openings`` it does at width + 1 or 2 cm, an arm reaches them (Coal, the fingers at that
    opening), and MuJoCo picks the knife in the first round; without, it is left ``unreachable``."""
    from lgp_binpick.loop.world import MujocoWorld
    from lgp_binpick.task import reach
    from lgp_binpick.task.actions import GRASP_OPEN_MARGIN

    p, face = _knife_along_the_xneg_wall(0.04, z=0.03)
    records = {}
    for margins in ((), (0.02, 0.01)):
        world = MujocoWorld(p)
        assert world.object_poses()[0][0, 3] - face == pytest.approx(0.04, abs=0.003)  # settled where put
        cfg = PipelineConfig(perception=PerceptionConfig(grasps="detector", segment_fallback=True, narrow_openings=margins), task=TaskConfig(policy="quality"), execution=ExecutionConfig(executor="mujoco"), max_rounds=2, max_idle_rounds=1)
        pipe = Pipeline(world.problem, cfg, seed=0, world=world)
        assert pipe.propose() == []  # the network: nothing
        gs = pipe._segment_grasps()
        reached = [g for g in gs if any(reach(pipe.workcell, pipe.checker, k, g).success for k in range(2))]
        if margins:
            assert reached and all(g.opening is not None and g.opening < g.width + GRASP_OPEN_MARGIN for g in reached)
            narrowed = {round(g.opening, 4) for g in reached}
        else:
            assert not reached
        records[margins] = Pipeline(world.problem, cfg, seed=0, world=world).run()
    off, on = records[()], records[(0.02, 0.01)]
    assert off.picked == 0 and off.left == {0: "unreachable"}
    assert on.cleared and (on.rounds, on.grasp_attempts, on.picked) == (1, 1, 1)
    assert on.rounds_detail[0].openings[0] in narrowed  # the record says how wide the hand came down
    assert on.rounds_detail[0].openings[0] - on.rounds_detail[0].widths[0] in (pytest.approx(0.01, abs=2e-4),
                                                                              pytest.approx(0.02, abs=2e-4))
    # and which grasp it was: one of the reached ones, top-down (tilt 0), with its quality
    (x, y, z, yaw, tilt), quality = on.rounds_detail[0].poses[0], on.rounds_detail[0].qualities[0]
    assert tilt == pytest.approx(0.0, abs=1e-3)
    assert any(np.allclose((x, y, z), g.position, atol=1e-4) and abs(yaw - g.yaw) < 1e-3 and quality == pytest.approx(g.quality, abs=1e-4)
               for g in reached)
    with pytest.raises(InvalidInputError, match="narrow_openings"):
        PipelineConfig(perception=PerceptionConfig(narrow_openings=(0.03,)))


@pytest.mark.skipif(not HAS_SIM, reason="needs lgp_binpick.sim (MuJoCo)")
def test_a_knife_where_the_wall_leaves_no_room_is_picked_on_the_flat_table():
    """A knife along ``panda_dual``'s -x wall, its middle 2 cm from the wall's inner face: the outer finger
    has no room, and the loop leaves it ``unreachable``. ``panda_dual_table`` is the same cell without walls
    (the paper's objects on a flat surface): no wall in the Coal model or in MuJoCo, and the same knife, at
    the same place, gets grasps there and is picked within three rounds (a first grasp may slip)."""
    from lgp_binpick.loop.world import MujocoWorld

    records = {}
    for cell in ("panda_dual", "panda_dual_table"):
        p, face = _knife_along_the_xneg_wall(0.02, z=0.03, cell=cell)
        world = MujocoWorld(p)
        assert world.object_poses()[0][0, 3] - face == pytest.approx(0.02, abs=0.003)  # settled where put
        walls = {n for n in Workcell(p.cell).env_geometry_ids if n.startswith("wall_")}
        sim_walls = {world.executor.scene.model.geom(i).name for i in range(world.executor.scene.model.ngeom)} & {
            f"env/wall_{s}" for s in ("xneg", "xpos", "yneg", "ypos")}
        assert (walls, len(sim_walls)) == (({"wall_xneg", "wall_xpos", "wall_yneg", "wall_ypos"}, 4)
                                          if cell == "panda_dual" else (set(), 0))
        cfg = PipelineConfig(perception=PerceptionConfig(grasps="detector", segment_fallback=True), task=TaskConfig(policy="quality"), execution=ExecutionConfig(executor="mujoco"), max_rounds=3, max_idle_rounds=2)
        records[cell] = Pipeline(world.problem, cfg, seed=0, world=world).run()
    walled, flat = records["panda_dual"], records["panda_dual_table"]
    assert walled.picked == 0 and walled.left == {0: "unreachable"} and walled.grasp_attempts == 0
    assert flat.cleared and flat.picked == 1 and flat.stop_reason == "bin_empty"


def test_failed_picks_split_the_losses_after_the_lift_by_phase():
    from lgp_binpick.experiments.stats import failed_picks

    rounds = [
        {"success": [True, False], "lifted": [True, True], "lost_phase": [None, "transfer"]},
        {"success": [False, False], "lifted": [True, False], "lost_phase": [None, None]},  # released; not lifted
        {"success": [False], "lifted": [True], "lost_phase": ["lift"]},
        {"success": [False], "lifted": [True]},  # a record from before lost_phase: not split
    ]
    f = failed_picks(rounds)
    assert (f["not_lifted"], f["lost_after_lift"], f["unknown"]) == (1, 4, 0)
    assert f["lost_in_phase"] == {"lift": 1, "released": 1, "transfer": 1}
    assert "diagnosed" not in f  # no record carries the simulator's grasp diagnosis
    rounds = [
        {"success": [True, False], "lifted": [True, False], "failure": [None, "closed_empty"], "aimed_at": [2, None],
         "touched_open": [[], [3]]},
        {"success": [False], "lifted": [False], "failure": ["slipped"], "aimed_at": [4], "touched_open": [[]]},
        {"success": [False], "lifted": [True], "lost_phase": ["lift"], "failure": ["lost_after_lift"], "aimed_at": [5],
         "touched_open": [[5]]},
    ]
    f = failed_picks(rounds)
    assert f["not_lifted_as"] == {"closed_empty": 1, "closed_several": 0, "closed_other": 0, "slipped": 1}
    assert (f["diagnosed"], f["aimed_at_no_object"], f["touched_before_closing"]) == (3, 1, 2)


def test_clear_command_json_contract():
    out = subprocess.run([sys.executable, "-m", "lgp_binpick", "clear", "--problem", "centred", "--n-objects", "3",
                          "--policy", "split-space", "--seed", "3", "--executor", "kinematic", "--grasps", "oracle", "--json",
                          "--no-progress"],
                         capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert CONTRACT <= set(d) and d["policy"] == "split_space" and d["objects"] == 3
    bad = subprocess.run([sys.executable, "-m", "lgp_binpick", "clear", "--policy", "nope"], capture_output=True, text=True,
                         cwd=ROOT, timeout=60)
    assert bad.returncode == 2 and "split_space" in bad.stderr
    # the detector (the default grasp source) needs a depth image, which the kinematic world has none of
    nodepth = subprocess.run([sys.executable, "-m", "lgp_binpick", "clear", "--n-objects", "3", "--executor", "kinematic",
                              "--no-progress"], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert nodepth.returncode == 2 and "grasps='oracle'" in nodepth.stderr
    # a policy name may carry presets after it, as the experiments' arms; an unknown one is refused with the valid ones
    from lgp_binpick.commands.clear import config_from_args

    ns = argparse.Namespace(grasps="detector", planner="sampling", executor="mujoco", max_rounds=1, tilt_grasps=False)
    cfg = config_from_args(ns, "quality/stagger/tilt/look")
    assert (cfg.task.policy == "quality" and cfg.task.action_space.stagger and cfg.perception.tilt_grasps
            and cfg.perception.second_look.enabled)
    assert not config_from_args(ns, "quality").perception.second_look.enabled
    badv = subprocess.run([sys.executable, "-m", "lgp_binpick", "clear", "--policy", "kinematic/nope", "--no-progress"],
                          capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert badv.returncode == 2 and "nope" in badv.stderr and "look" in badv.stderr


def test_ray_gives_the_same_records_as_the_process_pool():
    pytest.importorskip("ray")
    from lgp_binpick.experiments.runner import episode_specs, run_episodes

    args = argparse.Namespace(n_objects=3, executor="kinematic", grasps="oracle", planner="sampling", max_rounds=None,
                              cell=None, objects=None)
    specs = episode_specs("centred", 1, 2, args)[:2]

    def strip(rs):
        return [{k: v for k, v in r.items() if k not in ("task_ms", "motion_ms", "wall_s")} |
                {"rounds_detail": [{k: v for k, v in x.items() if not k.endswith("_ms")} for x in r["rounds_detail"]]}
                for r in rs]

    pool = run_episodes(specs, workers=2, progress=False)
    ray = run_episodes(specs, workers=2, ray="local", progress=False)
    assert strip(pool) == strip(ray)
    assert [r["trial"] for r in pool] == [0, 1]


def test_an_interrupted_experiment_resumes_from_its_journal(tmp_path):
    """Every finished episode goes to the journal at once; a run over the same specs takes the journal's
    records (their wall times, which a re-run would not repeat, show it) and runs only the rest, giving the
    records of an uninterrupted run. A torn last line (a run killed while writing) is skipped."""
    from lgp_binpick.experiments.runner import episode_specs, read_journal, run_episodes

    args = argparse.Namespace(n_objects=2, executor="kinematic", grasps="oracle", planner="sampling", max_rounds=None,
                              cell=None, objects=None)
    specs = episode_specs("centred", 1, 3, args)[:3]
    whole = run_episodes(specs, workers=1, progress=False)
    journal = tmp_path / "episodes.partial.jsonl"
    run_episodes(specs[:2], workers=1, progress=False, journal=journal)  # "interrupted" after two
    with open(journal, "a") as f:
        f.write('{"spec": {"key": "kinem')  # torn
    first = read_journal(journal)
    assert len(first) == 2
    resumed = run_episodes(specs, workers=1, progress=False, journal=journal)
    assert [r["wall_s"] for r in resumed[:2]] == [r["wall_s"] for r in first.values()]

    def strip(r):
        return {k: v for k, v in r.items() if k not in ("task_ms", "motion_ms", "wall_s")} | {
            "rounds_detail": [{k: v for k, v in x.items() if not k.endswith("_ms")} for x in r["rounds_detail"]]}

    assert [strip(r) for r in resumed] == [strip(r) for r in whole]
    assert len(read_journal(journal)) == 3
    # a journal that holds every episode: nothing runs, so no cluster is needed (none listens at this address)
    again = run_episodes(specs, workers=2, ray="127.0.0.1:9", progress=False, journal=journal)
    assert again == resumed


@pytest.mark.skipif(not HAS_SIM, reason="lgp_binpick.sim (MuJoCo execution, issue 5) is not installed")
def test_mujoco_clears_a_small_bin():
    from lgp_binpick.loop.world import MujocoWorld

    p = load_sized_problem("centred", 1, n_objects=2)
    world = MujocoWorld(p)
    pipe = Pipeline(world.problem, PipelineConfig(perception=PerceptionConfig(grasps="oracle"), task=TaskConfig(policy="distance"), execution=ExecutionConfig(executor="mujoco"), max_rounds=6), seed=1, world=world)
    rec = pipe.run()
    c = world.counts()
    assert c["in_bin"] + c["picked"] + c["elsewhere"] == c["total"] == 2
    assert rec.picked <= c["picked"]  # every reported success is an object the simulator sees in a drop zone
    d = rec.to_dict()
    _record_agrees_with_itself(rec, d)
    assert d["final"]["picked"] + d["final"]["carried"] == c["picked"] and d["final"]["elsewhere"] == c["elsewhere"]
    assert rec.cleared and rec.stop_reason == "bin_empty", rec.to_dict(timings=False)
    assert all(r.exec_s > 1.0 for r in rec.executed)
    # the simulator's own account: every success lifted its object; the objects outside bin and zones
    assert all(len(r.lifted) == len(r.arms) and all(up for ok, up in zip(r.success, r.lifted, strict=True) if ok) for r in rec.executed)
    assert rec.executed[-1].elsewhere == c["elsewhere"]
    # and of each grasp: the oracle's grasps are aimed at their own objects, a success closed on it
    for r in rec.executed:
        assert len(r.failure) == len(r.aimed_at) == len(r.closed_on) == len(r.arms)
        for ok, oid, aim, closed, why in zip(r.success, r.objects, r.aimed_at, r.closed_on, r.failure, strict=True):
            assert aim == oid and (why is None) == ok
            assert not ok or oid in closed
    from lgp_binpick.experiments.stats import summarise_arm

    s = summarise_arm([rec.to_dict() | {"bin": 1, "trial": 0}], 1)  # the experiment's account of the bin: the simulator's
    assert (s["in_zones"], s["bins_emptied"], s["bins_cleared"]) == (c["picked"], 1.0, 1.0)
    assert s["knocked_out"] == c["elsewhere"] and s["bins_to_zones"] == float(c["picked"] == c["total"])
    # an object outside bin and zones after an earlier round that ended in a zone is not knocked out: the
    # account is of the end, where the bins, the zones and the rest add up to the objects
    d = rec.to_dict() | {"bin": 1, "trial": 0}
    d["rounds_detail"][0] = d["rounds_detail"][0] | {"elsewhere": 1}
    s = summarise_arm([d], 1)
    assert s["knocked_out"] == c["elsewhere"] and s["in_zones"] + s["knocked_out"] + c["in_bin"] == s["objects"]
    d["rounds_detail"][-1] = d["rounds_detail"][-1] | {"elsewhere": 1}  # one knocked out at the end: not all in zones
    assert summarise_arm([d], 1)["bins_to_zones"] == 0.0
    again = MujocoWorld(p)
    rec2 = Pipeline(again.problem, PipelineConfig(perception=PerceptionConfig(grasps="oracle"), task=TaskConfig(policy="distance"), execution=ExecutionConfig(executor="mujoco"), max_rounds=6), seed=1, world=again).run()
    assert rec2.to_dict(timings=False) == rec.to_dict(timings=False)  # same seed, same record, in physics too


def test_detector_grasps_drive_the_loop():
    if not HAS_SIM:
        pytest.skip("lgp_binpick.sim is not installed")
    from lgp_binpick.loop.world import MujocoWorld
    from lgp_binpick.perception.detector import shipped_checkpoint

    if not shipped_checkpoint().is_file():
        pytest.skip(f"no GR-ConvNet checkpoint at {shipped_checkpoint()}")

    p = load_sized_problem("centred", 1, n_objects=2)
    world = MujocoWorld(p)
    pipe = Pipeline(world.problem, PipelineConfig(perception=PerceptionConfig(grasps="detector"), task=TaskConfig(policy="distance"), motion=MotionConfig(carry_from_image=True), execution=ExecutionConfig(executor="mujoco"), max_rounds=1), seed=1, world=world)
    r = pipe.step(0)
    assert r.grasps > 0 and r.perception_ms > 0
    # the transfer was checked with each carried capsule sized from this round's depth image
    from lgp_binpick.motion.checkers import CARRIED

    assert r.status == "executed"
    chk, _ = pipe._linear._carrying_cache[tuple(sorted(r.arms))]  # every planner checks with the linear planner's
    for k in r.arms:
        x_lo, x_hi, rad = pipe._carried_shape(pipe.plans[-1].action.grasps[k])
        assert x_lo <= 0.0 <= x_hi and 0.01 <= rad <= 0.04  # the grasp point is on the seen object
        cap = chk.geom_model.geometryObjects[chk.geom_model.getGeometryId(f"{pipe.workcell.arm(k).name}/{CARRIED}")].geometry
        assert cap.radius == pytest.approx(rad) and cap.halfLength == pytest.approx(max(1e-4, 0.5 * (x_hi - x_lo)))


def test_off_floor_quality_halves_the_grasps_whose_pads_would_land_on_something():
    """On centred bin 0's first image: with ``off_floor_quality`` = 0.5 the detector proposes the same grasps,
    with the quality of exactly those whose finger pads the image sees over something other than floor
    (``pads_on_floor``) halved; the bin has grasps of both kinds."""
    if not HAS_SIM:
        pytest.skip("lgp_binpick.sim is not installed")
    from lgp_binpick.loop.world import MujocoWorld
    from lgp_binpick.perception.detector import shipped_checkpoint
    from lgp_binpick.perception.proposals import pads_on_floor

    if not shipped_checkpoint().is_file():
        pytest.skip(f"no GR-ConvNet checkpoint at {shipped_checkpoint()}")
    with pytest.raises(InvalidInputError, match="off_floor_quality"):
        PipelineConfig(perception=PerceptionConfig(off_floor_quality=1.5))
    p = load_sized_problem("centred", 0)
    world = MujocoWorld(p)
    plain = Pipeline(world.problem, PipelineConfig(task=TaskConfig(policy="quality"), execution=ExecutionConfig(executor="mujoco")), seed=0, world=world)
    halved = Pipeline(world.problem, PipelineConfig(perception=PerceptionConfig(off_floor_quality=0.5), task=TaskConfig(policy="quality"), execution=ExecutionConfig(executor="mujoco")), seed=0,
                      world=world)
    a, b = plain.propose(), halved.propose()
    assert [g.position.tolist() for g in a] == [g.position.tolist() for g in b]
    plain._round_image()
    heights = plain._points[..., 2]
    on_floor = [pads_on_floor(g, heights, plain._image.camera, plain._hand, p.cell.table_top) for g in a]
    assert any(on_floor) and not all(on_floor)
    for g, h, ok in zip(a, b, on_floor, strict=True):
        assert h.quality == pytest.approx(g.quality * (1.0 if ok else 0.5))


def test_failed_radius_keeps_the_next_round_off_a_failed_grasp():
    """``failed_radius`` drops exactly the proposals within that distance (in the table plane) of a grasp that
    failed in the round before, on the detector's proposals of a real image; and over the first rounds of an
    episode in MuJoCo, no round after a failed grasp proposes one within 2 cm of it."""
    if not HAS_SIM:
        pytest.skip("lgp_binpick.sim is not installed")
    from lgp_binpick.errors import InvalidInputError
    from lgp_binpick.perception.detector import shipped_checkpoint
    from lgp_binpick.seeds import episode_seed

    if not shipped_checkpoint().is_file():
        pytest.skip(f"no GR-ConvNet checkpoint at {shipped_checkpoint()}")
    with pytest.raises(InvalidInputError, match="failed_radius"):
        PipelineConfig(task=TaskConfig(failed_radius=float("nan")))

    class Recording(Pipeline):
        """Keeps each round's proposals."""

        def _usable(self, gs):
            out = super()._usable(gs)
            self.proposed.append(out)
            return out

    def pipeline(radius: float):
        cfg = PipelineConfig(perception=PerceptionConfig(grasps="detector"), task=TaskConfig(policy="quality", failed_radius=radius), execution=ExecutionConfig(executor="mujoco"))
        pipe = Recording(load_sized_problem("centred", 2), cfg, seed=episode_seed(2, 0))
        pipe.proposed = []
        return pipe

    # the filter itself: the same image, a grasp made to have failed before
    pipe = pipeline(0.02)
    everything = pipe.propose()
    assert len(everything) >= 2
    failed = np.asarray(everything[0].position)
    pipe._failed_before = failed[None]
    kept = pipe.propose()
    far = [g.position.tolist() for g in everything if np.linalg.norm(np.asarray(g.position)[:2] - failed[:2]) >= 0.02]
    assert len(far) < len(everything) and [g.position.tolist() for g in kept] == far
    off = pipeline(0.0)
    off.propose()
    off._failed_before = failed[None]
    assert len(off.propose()) == len(everything)
    # the loop: after each round, its failed grasps are kept away from in the next round's proposals
    pipe = pipeline(0.02)
    recs = [pipe.step(i) for i in range(4)]
    executed = [(k, r) for k, r in enumerate(recs) if r.status == "executed"]
    for (k, r), plan in zip(executed, pipe.plans, strict=True):
        if k + 1 >= len(recs):
            break
        bad = [plan.action.grasps[a].position[:2] for a, ok in zip(r.arms, r.success, strict=True) if not ok]
        assert all(np.linalg.norm(np.asarray(g.position[:2]) - b) >= 0.02 for g in pipe.proposed[k + 1] for b in bad)


def test_segment_fallback_acts_only_where_the_detector_left_the_round_idle():
    """The quality policy on centred bins. Where the detector's grasps leave a round with nothing to execute
    (here made so: a pipeline that runs the detector and drops its grasps), ``segment_fallback`` proposes
    principal-axis grasps on the image's segments instead of idling, and they pick objects (the simulator's
    verdict); without it every such round idles. Where the detector's grasps are executed, the fallback
    changes nothing: the rounds are the same with and without it, up to the first round the detector left
    idle."""
    if not HAS_SIM:
        pytest.skip("lgp_binpick.sim is not installed")
    from lgp_binpick.perception.detector import shipped_checkpoint
    from lgp_binpick.seeds import episode_seed

    if not shipped_checkpoint().is_file():
        pytest.skip(f"no GR-ConvNet checkpoint at {shipped_checkpoint()}")

    class Blind(Pipeline):
        """The detector runs on every round's image; its grasps are all dropped."""

        def propose(self):
            super().propose()
            return []

    def episode(cls, b: int, fallback: bool, rounds: int = 3):
        cfg = PipelineConfig(perception=PerceptionConfig(grasps="detector", segment_fallback=fallback), task=TaskConfig(policy="quality"), execution=ExecutionConfig(executor="mujoco"), max_rounds=rounds)
        pipe = cls(load_sized_problem("centred", b), cfg, seed=episode_seed(b, 1))
        return pipe, pipe.run()

    picked = 0
    for b in (0, 1):
        _, idle = episode(Blind, b, False)
        assert idle.picked == 0 and all(r.status == "no_grasp" for r in idle.rounds_detail)
        pipe, fb = episode(Blind, b, True)
        executed = [r for r in fb.rounds_detail if r.status == "executed"]
        assert executed and all(r.segment_grasps > 0 for r in fb.rounds_detail)
        # every executed grasp is a principal-axis grasp (quality 0.1): the detector's were all dropped
        assert all(plan.action.grasps[k].quality == pytest.approx(0.1) for plan in pipe.plans for k in plan.arms)
        picked += fb.picked
    assert picked >= 1
    _, base = episode(Pipeline, 2, False)
    _, fb = episode(Pipeline, 2, True)
    first = next((r.index for r in base.rounds_detail if r.status != "executed"), len(base.rounds_detail))
    assert first >= 1  # a round the detector's grasps were executed in
    assert all(r.segment_grasps == 0 for r in fb.rounds_detail[:first])
    assert [(r.status, r.arms, r.objects, r.poses, r.success) for r in fb.rounds_detail[:first]] == \
        [(r.status, r.arms, r.objects, r.poses, r.success) for r in base.rounds_detail[:first]]


def test_floor_between_keeps_two_arms_off_one_object():
    """Kinematic feasibility on centred bins (eight rounds): the first episode in which an executed
    two-arm round has both grasps on one object (the object a ray cast in MuJoCo meets under each grasp
    before the round runs) shows the case; there not both arms pick. With ``floor_between`` no executed
    two-arm round of that episode has both grasps on one object. (The bin is searched, not named: which
    round shows the case moves with the simulated hand and with the machine's floating-point sums.)"""
    if not HAS_SIM:
        pytest.skip("lgp_binpick.sim is not installed")
    import mujoco

    from lgp_binpick.perception.detector import shipped_checkpoint
    from lgp_binpick.seeds import episode_seed

    if not shipped_checkpoint().is_file():
        pytest.skip(f"no GR-ConvNet checkpoint at {shipped_checkpoint()}")

    def episode(b: int, trial: int, apart: bool):
        # the rule is the task level's; the baseline planner finds the case in fewer episodes than the default
        # (101 s against 165 s of this test, measured side by side on a loaded machine)
        cfg = PipelineConfig(perception=PerceptionConfig(grasps="detector"), task=TaskConfig(policy="kinematic", floor_between=apart), motion=MotionConfig(planner="sampling"), execution=ExecutionConfig(executor="mujoco"), max_rounds=8)
        pipe = Pipeline(load_sized_problem("centred", b), cfg, seed=episode_seed(b, trial))
        scene, run = pipe.world.executor.scene, pipe.world.execute
        under = []

        def execute(plan, *args, **kwargs):  # the object under each grasp, before the round moves anything
            hits = []
            for k in plan.arms:
                gid = np.array([-1], dtype=np.int32)
                x, y = plan.action.grasps[k].position[:2]
                mujoco.mj_ray(scene.model, scene.data, np.array([x, y, 0.5]), np.array([0.0, 0.0, -1.0]), None, 1, -1, gid)
                hits.append(scene.geom_owner(int(gid[0])) if gid[0] >= 0 else None)
            under.append(hits)
            return run(plan, *args, **kwargs)

        pipe.world.execute = execute
        rec = pipe.run()
        return [(r, h) for r, h in zip(rec.executed, under, strict=True)]

    def one_object(hits):
        return len(hits) == 2 and hits[0] == hits[1] and hits[0] is not None and hits[0][0] == "object"

    # about one episode in eight shows the case (bins 0-9, trials 1-4, at the commit that moved it here)
    cases = ((b, trial) for trial in (1, 2, 3, 4) for b in range(10))
    for b, trial in cases:
        same = [r for r, h in episode(b, trial, False) if len(r.arms) == 2 and one_object(h)]
        if same:
            break
    else:
        pytest.fail("no centred episode (bins 0-9, trials 1-4) has a two-arm round on one object in eight rounds")
    # an object is delivered once at most, whichever arm the simulator credits (on some machines' sums both
    # arms' picks succeed there: the rays met one object, the fingers closed on two)
    assert len(set(same[0].picked)) == len(same[0].picked) <= 2
    assert not any(one_object(h) for r, h in episode(b, trial, True) if len(r.arms) == 2)


def test_kinematic_world_is_explicit():
    p = load_sized_problem("centred", 0, n_objects=2)
    pipe = Pipeline(p, PipelineConfig(perception=PerceptionConfig(grasps="oracle"), execution=ExecutionConfig(executor="kinematic")))
    assert isinstance(pipe.world, KinematicWorld) and pipe.record.executor == "kinematic"


def test_example_06_custom_policy_runs():
    out = subprocess.run([sys.executable, str(ROOT / "examples" / "06_custom_policy.py"), "--test"], capture_output=True,
                         text=True, cwd=ROOT, timeout=180)
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout.strip().splitlines()[-1])
    assert d["policy"] == "nearest_base" and d["picked"] >= 1


def test_round_segment_timings_respect_the_limits():
    import numpy as np

    from lgp_binpick.motion.checkers import planning_checker
    from lgp_binpick.motion.linear import LinearRoundPlanner, min_jerk_segment, path_trajectory
    from lgp_binpick.workcell import Workcell

    w = Workcell.load("panda_dual")
    vmax, amax = 0.5 * w.velocity_limit, 0.5 * w.acceleration_limit
    P = np.array([w.q_home, w.q_home + 0.3, w.q_home + np.r_[0.5 * np.ones(7), -0.2 * np.ones(7)]])
    mj = min_jerk_segment(P[0], P[2], vmax, amax, arms=(0, 1))
    # analytic min-jerk: the slowest joint peaks exactly at its limit (velocity or acceleration)
    ratio = max(np.max(np.abs(mj.qd) / vmax), np.max(np.abs(mj.qdd) / amax))
    assert 0.97 < ratio <= 1.0 + 1e-9
    for traj in (path_trajectory(P, vmax, amax, arms=(0, 1)),
                 LinearRoundPlanner(w, planning_checker(w))._retime(P, vmax, amax, (0, 1))):
        assert np.allclose(traj.q[0], P[0]) and np.allclose(traj.q[-1], P[-1], atol=1e-6)
        assert np.abs(traj.qd[[0, -1]]).max() < 1e-6
        assert np.all(np.abs(traj.qd) <= 1.02 * vmax)


def test_clear_saves_a_motion_file_that_replays_the_executed_plans(tmp_path):
    """``clear --save-motion`` writes the rounds' plans as one all-arm trajectory that ``view`` validates."""
    from lgp_binpick.motion_file import load_motion

    f = tmp_path / "episode.npz"
    out = subprocess.run([sys.executable, "-m", "lgp_binpick", "clear", "--problem", "centred", "--n-objects", "3",
                          "--seed", "3", "--executor", "kinematic", "--grasps", "oracle", "--json", "--no-progress",
                          "--save-motion", str(f)], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    rec = load_motion(f)
    w = Workcell.load("panda_dual")
    rec.validate(w)
    tr = rec.trajectory("planned")
    executed = [r for r in d["rounds_detail"] if r["status"] == "executed"]
    assert rec.info["rounds"] == len(executed) >= 1
    assert tr.dof == w.nq and tr.phases[0][0] == "round0/approach"
    # every executed round contributes its seven phases, and the episode starts at home
    assert sum(1 for name, _ in tr.phases if name.endswith("/approach")) == len(executed)
    assert np.allclose(tr.q[0], w.q_home)


def test_four_arm_stats_count_the_papers_measure():
    """The four-arm table's measures on hand-made episode records (counted by hand)."""
    from lgp_binpick.experiments.stats import four_arm_stats

    def ep(success, waves, bin_):
        stages = {"ik": 1.0} | ({"waves": float(waves)} if waves > 1 else {})
        rd = {"status": "executed", "arms": list(range(len(success))), "success": success,
              "picked": [i for i, s in enumerate(success) if s], "motion_stages_ms": stages}
        return {"objects": 4, "n_arms": 4, "rounds_detail": [rd], "bin": bin_}

    s = four_arm_stats([ep([True, True, True, False], 2, 0), ep([True, True, True], 1, 1), ep([True] * 4, 1, 2)])
    assert s["all_arms_share"] == pytest.approx(2 / 3)
    assert s["all_arms_success_rate"] == pytest.approx(7 / 8)
    # over resampled bins the rate lies between bin 0's 3/4 and bin 2's 4/4 (bin 1 has no all-arm round)
    lo, hi = s["all_arms_success_ci95"]
    assert 0.75 - 1e-12 <= lo <= 7 / 8 <= hi <= 1.0 + 1e-12 and lo < hi
    assert s["staggered_share"] == pytest.approx(1 / 2)
    assert s["one_round_pick_share"] == pytest.approx(10 / 12)
    assert s["robot_success_rate"] == pytest.approx(10 / 11)
    assert s["arm_usage"] == pytest.approx({"0": 0, "1": 0, "2": 0, "3": 1 / 3, "4": 2 / 3})


def test_four_arm_experiment_writes_the_contract(tmp_path):
    """One bin of the four-arm experiment (kinematic world, oracle grasps): results.json keeps the output
    contract and the table reports the paper's measure; with staggering allowed all four arms act."""
    from lgp_binpick.experiments.runner import experiment

    args = argparse.Namespace(n_objects=None, executor="kinematic", grasps="oracle", planner="sampling", max_rounds=None,
                              cell=None, objects=None)
    res = experiment("four-arm", 1, 1, tmp_path, args, workers=1, progress=False)
    pol = res["policies"]
    for s in pol.values():
        assert {"rounds_to_clear", "picks_per_round", "success_rate", "robot_usage", "cycle_ms_median"} <= set(s)
        assert {"all_arms_share", "all_arms_success_rate", "staggered_share", "arm_usage"} <= set(s)
    assert pol["kinematic_search/stagger"]["all_arms_share"] == 1.0
    # the staggered round records its schedule: one delay per arm, as many distinct delays as waves
    eps = [e for e in json.loads((tmp_path / "episodes.json").read_text()) if e["key"] == "kinematic_search/stagger"]
    r = eps[0]["rounds_detail"][0]
    assert len(r["delays"]) == len(r["arms"]) == 4 and min(r["delays"]) == 0
    assert len(set(r["delays"])) == r["motion_stages_ms"]["waves"] == 2
    assert "grasp success in those rounds (the paper's measure)" in (tmp_path / "table.md").read_text()
    # one fingerprint per episode, as its record has it: two runs compare with one diff
    every = json.loads((tmp_path / "episodes.json").read_text())
    lines = (tmp_path / "fingerprints.txt").read_text().splitlines()
    assert sorted(lines) == lines and len(lines) == len(every)
    assert {f"{e['key']} {e['bin']} {e['trial']} {e['fingerprint']}" for e in every} == set(lines)


def _episode(bin_, picked, rounds, key="p", exec_s=None):
    return {"key": key, "bin": bin_, "trial": 0, "picked": picked, "rounds": rounds,
            "exec_s": [10.0] * rounds if exec_s is None else exec_s}


def test_bootstrap_interval_of_the_picking_rate_gain():
    """A policy that picks 1.5x the baseline's rate in every bin has the gain 0.5 in every resample; with
    bins that differ the interval holds the point estimate, and a seed fixes it."""
    from lgp_binpick.experiments.stats import bootstrap_rate_ci

    base = [_episode(b, 6 + b, 10 + b) for b in range(6)]
    same = [_episode(b, 1.5 * (6 + b), 10 + b) for b in range(6)]
    lo, hi = bootstrap_rate_ci(same, base)
    assert lo == pytest.approx(0.5) and hi == pytest.approx(0.5)
    mixed = [_episode(b, (8, 12, 9, 14, 7, 11)[b], 8) for b in range(6)]
    lo, hi = bootstrap_rate_ci(mixed, base, seed=3)
    point = (61 / 48) / (51 / 75) - 1
    assert lo < point < hi
    assert (lo, hi) == bootstrap_rate_ci(mixed, base, seed=3)
    rlo, rhi = bootstrap_rate_ci(mixed)
    assert rlo < 61 / 48 < rhi and 7 / 8 <= rlo and rhi <= 14 / 8


def test_bootstrap_interval_of_the_throughput_counts_execution_time():
    """Per execution time: a policy with 1.5x the picks per round whose rounds last 1.5x as long has the
    same throughput as the baseline (gain 0 in every resample), while its picks-per-round gain is 0.5."""
    from lgp_binpick.errors import InvalidInputError
    from lgp_binpick.experiments.stats import bootstrap_rate_ci

    base = [_episode(b, 6 + b, 10 + b) for b in range(5)]  # 10 s per round
    slow = [_episode(b, 1.5 * (6 + b), 10 + b, exec_s=[15.0] * (10 + b)) for b in range(5)]
    assert bootstrap_rate_ci(slow, base) == pytest.approx((0.5, 0.5))
    assert bootstrap_rate_ci(slow, base, per="exec_s") == pytest.approx((0.0, 0.0), abs=1e-12)
    lo, hi = bootstrap_rate_ci(base, per="exec_s")  # picks per second, between the bins' own rates
    assert 0.06 - 1e-12 <= lo <= hi <= 10 / 140 + 1e-12
    with pytest.raises(InvalidInputError, match="per must be"):
        bootstrap_rate_ci(base, per="minutes")


def test_experiment_policies_option_checks_its_names():
    from lgp_binpick.errors import InvalidInputError, UnknownNameError
    from lgp_binpick.experiments.registry import experiment_arms

    arms = experiment_arms("four-arm", ["quality", "sequential"])
    assert [(a.policy, a.problem, a.max_rounds) for a in arms] == [("quality", "four_arm", 1), ("sequential", "four_arm", 1)]
    assert [a.problem for a in experiment_arms("excentred", ["quality"])] == ["excentred"]
    (arm,) = experiment_arms("four-arm", ["kinematic/stagger"])  # an arm of the experiment, by its key
    assert arm.policy == "kinematic" and arm.presets == ("stagger",)
    # a policy with presets, on any experiment's problem: the same settings as the four-arm arm's
    (arm,) = experiment_arms("centred", ["quality/stagger/tilt"])
    (own,) = experiment_arms("four-arm", ["quality/stagger/tilt"])
    assert (arm.policy, arm.problem, arm.presets) == ("quality", "centred", own.presets) == ("quality", "centred", ("stagger", "tilt"))
    with pytest.raises(UnknownNameError, match="kinematic"):
        experiment_arms("centred", ["no_such_policy"])
    with pytest.raises(UnknownNameError, match="stagger"):
        experiment_arms("centred", ["kinematic/sideways"])
    with pytest.raises(InvalidInputError, match="robot-usage"):
        experiment_arms("robot-usage", ["quality"])
    with pytest.raises(InvalidInputError, match="twice"):
        experiment_arms("centred", ["quality", "quality"])


def test_experiment_resummarised_from_its_episodes(tmp_path):
    """`--from-episodes` rebuilds results.json from an earlier run's records without running them again,
    and says which file is missing in a folder that is not such a run."""
    from lgp_binpick.errors import InvalidInputError
    from lgp_binpick.experiments.runner import experiment, resummarise

    args = argparse.Namespace(n_objects=3, executor="kinematic", grasps="oracle", planner="sampling", max_rounds=3,
                              cell=None, objects=None, policies=["kinematic", "sequential"])
    res = experiment("centred", 2, 1, tmp_path / "run", args, workers=1, progress=False)
    assert res["meta"]["policies"] == ["kinematic", "sequential"]
    again = resummarise("centred", tmp_path / "run", tmp_path / "again")
    assert again["policies"] == json.loads(json.dumps(res["policies"]))
    lo, hi = again["policies"]["kinematic"]["picking_rate_vs_sequential_ci95"]
    assert lo <= again["policies"]["kinematic"]["picking_rate_vs_sequential"] <= hi
    with pytest.raises(InvalidInputError, match="episodes.json"):
        resummarise("centred", tmp_path, tmp_path / "x")
    assert "picking_rate_vs_split_space" not in again["policies"]["kinematic"]  # only excentred compares with it
    with pytest.raises(InvalidInputError, match="not 'excentred'"):
        resummarise("excentred", tmp_path / "run", tmp_path / "y")


def test_experiment_compares_each_variant_with_the_same_variant_of_sequential(tmp_path):
    """An arm ``policy/variant`` is compared with ``sequential/variant`` when that ran (like for like), and
    with plain ``sequential`` otherwise; the results name the arm each was compared with."""
    from lgp_binpick.experiments.runner import experiment
    from lgp_binpick.experiments.stats import baseline_key

    assert baseline_key("kinematic/gentle", "sequential", {"sequential", "sequential/gentle"}) == "sequential/gentle"
    assert baseline_key("kinematic/stagger", "sequential", {"sequential", "sequential/gentle"}) == "sequential"
    assert baseline_key("kinematic", "sequential", {"kinematic"}) is None
    args = argparse.Namespace(n_objects=3, executor="kinematic", grasps="oracle", planner="sampling", max_rounds=3,
                              cell=None, objects=None, policies=["kinematic/gentle", "sequential/gentle", "kinematic", "sequential"])
    pol = experiment("centred", 2, 1, tmp_path / "run", args, workers=1, progress=False)["policies"]
    for k, ref in (("kinematic/gentle", "sequential/gentle"), ("kinematic", "sequential"), ("sequential/gentle", "sequential/gentle")):
        assert pol[k]["vs_sequential_key"] == ref
        assert pol[k]["picking_rate_vs_sequential"] == pytest.approx(pol[k]["picks_per_round"] / pol[ref]["picks_per_round"] - 1)
    assert "(vs sequential/gentle)" in (tmp_path / "run" / "table.md").read_text()


def test_carried_object_capsule_option():
    """carry_capsule is validated; with it the loop still plans and clears a small bin (kinematic world),
    the transfer checked with the carried capsules."""
    from lgp_binpick.errors import InvalidInputError

    for bad in ((0.2,), (0.2, -0.01), (float("nan"), 0.02)):
        with pytest.raises(InvalidInputError, match="carry_capsule"):
            PipelineConfig(motion=MotionConfig(carry_capsule=bad))
    p = load_sized_problem("centred", 1, n_objects=3)
    cfg = PipelineConfig(perception=PerceptionConfig(grasps="oracle"), task=TaskConfig(policy="kinematic"), motion=MotionConfig(carry_capsule=(0.22, 0.025)), execution=ExecutionConfig(executor="kinematic"))
    pipe = Pipeline(p, cfg, seed=1)
    rec = pipe.run()
    assert rec.cleared, rec.to_dict(timings=False)
    assert pipe._linear._carrying_cache  # some transfer was checked with the capsules (every planner's check)
    # fitted to where the transfer starts, the capsules leave the loop as able to clear the bin
    fitted = Pipeline(p, PipelineConfig(perception=PerceptionConfig(grasps="oracle"), task=TaskConfig(policy="kinematic"), motion=MotionConfig(carry_capsule=(0.22, 0.025), fit_carried=True), execution=ExecutionConfig(executor="kinematic")), seed=1).run()
    assert fitted.cleared, fitted.to_dict(timings=False)


@pytest.mark.skipif(not HAS_SIM, reason="lgp_binpick.sim (MuJoCo execution, issue 5) is not installed")
def test_second_look_replaces_a_grasp_the_first_wave_disturbed():
    """Four arms in two waves, a bin of the four-arm experiment (trial 0). Without a second look, an arm of
    the second wave comes down where its object lay before the first wave's pick moved it, and the simulator
    sees that pick fail (the fingers close on nothing). With it, the bin is observed again before the
    second wave sets out, that arm's grasp is replaced by one from the new image, its fingers close on the
    object it is aimed at and lift it, and the other three picks succeed. The executed plan joins the first
    wave's segments with the re-planned rest; the settings are validated. (The bin is the first of a short
    list that shows the case: bin 27, arm 2, until the fp32 detector became the default; bin 22 since. The
    motion is the sampling planner's, with which the case was found: the round planner, the default, plans no
    joint action whose transfer needs a sampled detour of several carrying arms, and bin 22's is one.)"""
    from lgp_binpick.errors import InvalidInputError
    from lgp_binpick.perception.detector import shipped_checkpoint
    from lgp_binpick.seeds import episode_seed
    from lgp_binpick.task import ActionSpaceConfig

    if not shipped_checkpoint().is_file():
        pytest.skip(f"no GR-ConvNet checkpoint at {shipped_checkpoint()}")

    with pytest.raises(InvalidInputError, match="second_look.radius"):
        PipelineConfig(perception=PerceptionConfig(second_look=SecondLookConfig(radius=0.0)))
    def one_round(b: int, look: bool):
        cfg = PipelineConfig(perception=PerceptionConfig(grasps="detector", tilt_grasps=True, second_look=SecondLookConfig(enabled=look)), task=TaskConfig(policy="quality", action_space=ActionSpaceConfig(stagger=True)), motion=MotionConfig(planner="sampling", carry_from_image=True), execution=ExecutionConfig(executor="mujoco"), max_rounds=1)
        pipe = Pipeline(load_sized_problem("four_arm", b), cfg, seed=episode_seed(b, 0))
        return pipe.run().rounds_detail[0], pipe.plans[0] if pipe.plans else None

    for b in (22, 27):
        r0, plan0 = one_round(b, False)
        late = [j for j, d in enumerate(r0.delays) if d and r0.failure and r0.failure[j] == "closed_empty"]
        if r0.status == "executed" and len(r0.arms) == 4 and late:
            break
    else:
        pytest.fail("no four-arm bin of (22, 27) has a second-wave pick that closes on nothing")
    r1, plan1 = one_round(b, True)
    assert r0.arms == r1.arms == (0, 1, 2, 3) and r0.delays == r1.delays and len(set(r0.delays)) == 2
    i = late[0]
    arm = r0.arms[i]
    assert not r0.looked and r0.revised == () and not r0.lifted[i] and r0.failure[i] == "closed_empty"
    assert r1.looked and arm in r1.revised and set(r1.revised) <= {k for k, d in zip(r1.arms, r1.delays, strict=True) if d}
    assert r1.lifted[i] and r1.aimed_at[i] is not None and r1.closed_on[i] == (r1.aimed_at[i],)
    assert all(ok for k, ok in zip(r1.arms, r1.success, strict=True) if k != arm)
    D = max(r1.delays)
    assert len(plan1.segments) == len(plan0.segments)
    assert all(a.phase == b.phase and np.array_equal(a.trajectory.q, b.trajectory.q)
               for a, b in zip(plan1.segments[:D], plan0.segments[:D], strict=True))
    assert not np.allclose(plan1.action.grasps[arm].position, plan0.action.grasps[arm].position)
    assert r1.revise_ms > 0 and r1.cycle_ms == pytest.approx(r1.task_ms + r1.motion_ms + r1.revise_ms)


@pytest.mark.skipif(not HAS_SIM, reason="needs MuJoCo")
@pytest.mark.parametrize("sampling_resolution", [None, 0.05], ids=["search-0.02", "search-0.05"])
def test_retimed_sampled_segments_keep_the_arms_apart_in_mujoco(sampling_resolution):
    """Four-arm bin 0, trial 0 (the experiment's `quality/stagger/tilt/carry/seen/look/fit` arm): its
    simultaneous round samples some segments. TOPPRA's spline through a sampled path cuts the path's
    corners; unchecked, it made arm 1's link 6 touch the hand of arm 3 waiting at home in MuJoCo (0.7 mm
    deep; the records of four-arm-80-best3). Re-checked, the executed round has no contact between arms or
    with the cell, and every sample of every segment is collision-free on the exact meshes; also with the
    OMPL queries searching at 0.05 rad (``sampling_resolution``, ``/coarse``). A resolution that is not a
    positive step is refused. The transfers of all four carrying arms may be sampled here
    (``sampled_carriers=None``, the default; with a limit of 2 such a round fails at its transfer and is not executed)."""
    from lgp_binpick.collision import CollisionChecker
    from lgp_binpick.perception.detector import shipped_checkpoint
    from lgp_binpick.seeds import episode_seed
    from lgp_binpick.task import ActionSpaceConfig

    if not shipped_checkpoint().is_file():
        pytest.skip(f"no GR-ConvNet checkpoint at {shipped_checkpoint()}")
    cfg = PipelineConfig(perception=PerceptionConfig(grasps="detector", tilt_grasps=True, second_look=SecondLookConfig(enabled=True)), task=TaskConfig(policy="quality", action_space=ActionSpaceConfig(stagger=True)), motion=MotionConfig(planner="sampling", carry_capsule=(0.22, 0.025), carry_from_image=True, fit_carried=True, sampling_resolution=sampling_resolution, sampled_carriers=None), execution=ExecutionConfig(executor="mujoco"), max_rounds=1)
    pipe = Pipeline(load_sized_problem("four_arm", 0), cfg, seed=episode_seed(0, 0))
    assert pipe._linear.sampling_resolution == sampling_resolution
    rec = pipe.run()
    r = rec.rounds_detail[0]
    assert r.status == "executed" and len(r.arms) >= 3 and not r.delays  # all at once
    assert r.motion_stages_ms.get("sample", 0.0) > 0  # some segment was sampled (and retimed by TOPPRA)
    assert rec.collisions == 0
    plan = pipe.plans[0]
    w = pipe.workcell
    exact = CollisionChecker(w)
    w.open_grippers()
    for seg in plan.segments:
        for q in seg.trajectory.q:
            assert exact.is_valid(w.compose(q, plan.arms)), seg.phase
    for bad in (0.0, -0.05, float("nan")):
        with pytest.raises(InvalidInputError, match="sampling_resolution"):
            PipelineConfig(motion=MotionConfig(sampling_resolution=bad))


def test_balance_ranks_a_wrench_grasp_by_its_lever_and_slides_it_to_the_centre_of_mass():
    """An adjustable wrench lying alone in the bin, its handle along x: the network's grasp across the handle
    is about 5 cm from the wrench's centre of mass (its volume centre, 2.3 cm from the outline's middle
    towards the head). With ``balance_length`` its quality is divided by 1 + (lever / length)^2, the lever
    read from the depth image within 3 mm of the analytic one, and a copy slid along the handle to within
    5 mm of the centre of mass keeps nearly all of it; MuJoCo picks the wrench with that copy in round 1.
    A negative or NaN length is refused."""
    from lgp_binpick.loop.world import MujocoWorld
    from lgp_binpick.perception.proposals import lever_arm
    from lgp_binpick.problem import ObjectInstance, Problem

    base = load_sized_problem("centred", 0, n_objects=1)
    b = base.cell.bin
    T = np.eye(4)
    T[:3, 3] = (b.center[0] - 0.03, b.center[1] + 0.02, base.cell.table_top + 0.01)
    world = MujocoWorld(Problem(base.name, base.cell, (ObjectInstance("adjustable_wrench", T, 0),), base.library,
                                base.placement, base.seed))
    Tw = world.object_poses()[0]
    assert Tw[0, 0] > 0.999  # settled flat, the handle along x
    handle, head = base.library["adjustable_wrench"].primitives
    vols = [float(np.prod(x.size)) for x in (handle, head)]
    com_local = (vols[0] * handle.T_object_part[:3, 3] + vols[1] * head.T_object_part[:3, 3]) / sum(vols)
    com = Tw[:3, :3] @ com_local + Tw[:3, 3]
    L = 0.05
    cfgs = [PipelineConfig(perception=PerceptionConfig(grasps="detector", balance_length=x), task=TaskConfig(policy="quality"), execution=ExecutionConfig(executor="mujoco"), max_rounds=1)
            for x in (0.0, L)]
    raw = Pipeline(world.problem, cfgs[0], seed=0, world=world).propose()
    assert raw
    pipe = Pipeline(world.problem, cfgs[1], seed=0, world=world)
    ranked = pipe.propose()
    assert len(ranked) > len(raw)
    for g0, g1 in zip(raw, ranked, strict=False):  # the network's grasps first, in its order
        assert np.array_equal(g0.position, g1.position)
        d = lever_arm(g0, com[:2])
        d_seen = L * np.sqrt(g0.quality / g1.quality - 1.0)
        assert d_seen == pytest.approx(d, abs=0.003)
    far = [g for g in raw if lever_arm(g, com[:2]) > 0.03]
    assert far
    slid = ranked[len(raw):]
    assert slid
    for s in slid:
        local = Tw[:3, :3].T @ (s.position - Tw[:3, 3])
        assert lever_arm(s, com[:2]) < 0.005 and abs(local[1]) < 0.005  # on the handle's axis, at the CoM
        assert any(abs(s.yaw - g.yaw) < 1e-9 and s.quality >= 0.95 * g.quality for g in far)
    rec = Pipeline(world.problem, cfgs[1], seed=0, world=world).run()
    assert rec.picked == 1 and rec.rounds == 1
    x, y, z, yaw, _ = rec.rounds_detail[0].poses[0]
    assert any(np.allclose((x, y, z), s.position, atol=1e-4) for s in slid)
    for bad in (-0.01, float("nan")):
        with pytest.raises(InvalidInputError, match="balance_length"):
            PipelineConfig(perception=PerceptionConfig(balance_length=bad))
        with pytest.raises(InvalidInputError, match="balance_slide"):
            PipelineConfig(perception=PerceptionConfig(balance_length=L, balance_slide=bad))
    with pytest.raises(InvalidInputError, match="carry_speed"):
        PipelineConfig(motion=MotionConfig(carry_speed=0.0))


def test_together_rules_hold_in_every_executed_joint_round():
    """``task.together`` on the three-arm cell (``three-arm-best``, detector and MuJoCo, two bins of three
    rounds): every executed round of two or more arms has each grasp at least ``min_quality`` and its objects'
    seen regions at least ``min_object_gap`` apart (the gap measured again from the round's image), while
    the round's weaker or closer grasps are still picked by one arm; the objects are conserved."""
    if not HAS_SIM:
        pytest.skip("lgp_binpick.sim is not installed")
    from lgp_binpick.experiments.presets import resolve_config
    from lgp_binpick.perception.detector import shipped_checkpoint
    from lgp_binpick.seeds import episode_seed

    if not shipped_checkpoint().is_file():
        pytest.skip(f"no GR-ConvNet checkpoint at {shipped_checkpoint()}")
    cfg = resolve_config(["three-arm-best"], {"task.together.min_quality": 0.6, "task.together.min_object_gap": 0.05,
                                              "max_rounds": 3})
    joint = single = 0
    for b in (0, 1):
        pipe = Pipeline(load_sized_problem("centred", b, "panda_tri", None, None), cfg, seed=episode_seed(b, 0))
        gaps, run = [], pipe.world.execute

        def execute(plan, *args, pipe=pipe, gaps=gaps, run=run, **kwargs):
            gs = [plan.action.grasps[k] for k in plan.arms]
            gaps.append([pipe._object_gap(x, y) for i, x in enumerate(gs) for y in gs[i + 1:]])
            return run(plan, *args, **kwargs)

        pipe.world.execute = execute
        rec = pipe.run()
        assert len(rec.final) == rec.objects and rec.picked == sum(s == "picked" for s in rec.final.values())
        for r, g in zip(rec.executed, gaps, strict=True):
            if len(r.arms) >= 2:
                joint += 1
                assert min(r.qualities) >= 0.6 and min(g) >= 0.05, (b, r.index, r.qualities, g)
            else:
                single += 1
    assert joint and single
