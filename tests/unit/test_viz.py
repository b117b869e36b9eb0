"""The browser viewer without a browser: scene nodes, link poses against Pinocchio, playback, spheres,
motion files, export, bad input and the ``view`` command. (The real-browser test is test_viz_browser.py.)"""

from __future__ import annotations

import base64
import json
import re
import socket

import coal
import numpy as np
import pinocchio as pin
import pytest

from lgp_binpick import Workcell, viz
from lgp_binpick.errors import InvalidInputError, UnknownNameError
from lgp_binpick.motion_file import (
    MotionFileError,
    MotionRecord,
    concatenate_segments,
    load_motion,
    save_motion,
)
from lgp_binpick.problem_catalog import load_problem
from lgp_binpick.types import JointTrajectory, MotionSegment
from lgp_binpick.viz.playback import Track, clearance_colors

STL_LINKS = {f"panda_link{i}" for i in range(8)} | {"panda_hand"}


def quintic(q0, q1, duration: float, arms, n: int = 26, phases=()) -> JointTrajectory:
    """Rest-to-rest quintic q0 -> q1 over ``duration`` [s] (analytic positions, velocities, accelerations)."""
    t = np.linspace(0.0, duration, n)
    s = t / duration
    h = 10 * s**3 - 15 * s**4 + 6 * s**5
    hd = (30 * s**2 - 60 * s**3 + 30 * s**4) / duration
    hdd = (60 * s - 180 * s**2 + 120 * s**3) / duration**2
    dq = np.asarray(q1, float) - np.asarray(q0, float)
    return JointTrajectory(tuple(arms), t, q0 + h[:, None] * dq, hd[:, None] * dq, hdd[:, None] * dq, tuple(phases))


@pytest.fixture(scope="module")
def cell():
    return Workcell.load("panda_dual")


@pytest.fixture(scope="module")
def problem():
    return load_problem("centred", seed=0)


@pytest.fixture(scope="module")
def trajs(cell):
    rng = np.random.default_rng(8)
    q0 = cell.q_home
    q1 = q0 + rng.uniform(-0.4, 0.4, cell.nq)
    q1 = np.clip(q1, cell.lower + 0.05, cell.upper - 0.05)
    a = quintic(q0, q1, 2.0, (0, 1), phases=(("approach", 0.0), ("descend", 1.2)))
    b = quintic(q0[:7], q1[:7], 1.5, (0,), phases=(("approach", 0.0),))
    return {"sampled": a, "optimised": b}


@pytest.fixture(scope="module")
def viewer(cell, problem, trajs):
    v = viz.Viewer(cell, problem, trajs, spheres=viz.link_bounding_spheres(cell), port=0, clearance_samples=25)
    yield v
    v.close()


def node_names(v) -> set[str]:
    return set(v.server.scene._handle_from_node_name)


def fk_geometry_placements(cell, q) -> list[pin.SE3]:
    """oMg from joint placements (forwardKinematics) and the geometry objects' fixed placements."""
    data = cell.model.createData()
    pin.forwardKinematics(cell.model, data, q)
    return [data.oMi[go.parentJoint] * go.placement for go in cell.geom_model.geometryObjects]


def test_scene_has_one_node_per_link_mesh_and_the_environment(viewer, cell, problem):
    names = node_names(viewer)
    for root in ("/A", "/B"):
        for a in cell.arms:
            arm_nodes = {n.rsplit("/", 1)[1] for n in names if n.startswith(f"{root}/{a.name}/")}
            geoms = {go.name.split("/", 1)[1] for go in cell.geom_model.geometryObjects if go.name.startswith(a.name + "/")}
            assert arm_nodes == geoms
            stl = {n for n in arm_nodes if n.rsplit("_", 1)[0] in STL_LINKS}
            assert len(stl) == 9  # link0..link7 and the hand, one STL each
            assert {n.rsplit("_", 1)[0] for n in stl} == STL_LINKS
        walls = {"wall_xneg", "wall_xpos", "wall_yneg", "wall_ypos"}
        trays = {f"{a}_tray_{w}" for a in ("a0", "a1") for w in walls}  # panda_dual's drop zones are trays
        expected_env = walls | trays | {"table", "drop_zone_a0", "drop_zone_a1", "camera"}
        assert {n.split("/")[3] for n in names if n.startswith(f"{root}/env/")} == expected_env
        objs = {n.split("/")[3] for n in names if n.startswith(f"{root}/objects/")}
        assert objs == {f"{o.id}_{o.kind}" for o in problem.objects}
        assert f"{root}/spheres" in names
    # the table node has the cell file's table size
    box = viewer.scenes[0].env_nodes["table"]
    assert np.allclose(box.dimensions, cell.spec.table.size)


def test_link_node_pose_equals_pinocchio_placement(viewer, cell):
    rng = np.random.default_rng(3)
    q = cell.random_configuration(rng)
    for scene in viewer.scenes:
        scene.set_state(q)
        ref = fk_geometry_placements(cell, q)
        for gid in scene.link_nodes:
            M = scene.link_pose(gid)
            assert np.abs(M.translation - ref[gid].translation).max() < 1e-9
            assert np.abs(M.rotation - ref[gid].rotation).max() < 1e-9
    assert np.allclose(viewer.scenes[1].root_frame.position, [0.0, cell.spec.table.size[1] + 0.4, 0.0])
    viewer.set_time(0.0)


def test_playback_at_time_t_shows_the_trajectory_state(viewer, cell, trajs):
    a, b = trajs["sampled"], trajs["optimised"]
    for t in (0.0, 0.37, 1.2, 1.5, 1.93, 2.0):
        viewer.gui_time.value = t  # as if the slider was dragged
        for scene, tr in zip(viewer.scenes, (a, b), strict=True):
            qs, _ = tr.sample(min(t, tr.duration))
            q = cell.compose(qs, tr.arms)
            ref = fk_geometry_placements(cell, q)
            for gid in scene.link_nodes:
                assert np.abs(scene.link_pose(gid).translation - ref[gid].translation).max() < 1e-9
        lines = viewer.readout()
        assert f"t {t:.2f} s" in lines[0] and f"phase {a.phase_at(t)}" in lines[0]
        assert "phase approach" in lines[1]  # b has one phase; it holds its end state after 1.5 s
    assert viewer.duration == pytest.approx(2.0)
    viewer.set_time(5.0)
    assert viewer.time == pytest.approx(2.0)  # clamped


def test_play_and_pause_advance_the_clock(viewer):
    import time

    viewer.set_time(0.0)
    viewer.play()
    time.sleep(0.5)
    viewer.pause()
    time.sleep(0.15)
    t = viewer.time
    assert 0.1 < t <= 2.0
    time.sleep(0.2)
    assert viewer.time == t  # paused


def test_clearance_profile_is_a_lower_bound_of_the_exact_mesh_distance(viewer, cell):
    prof = viewer.profiles[0]
    assert prof.minimum == pytest.approx(prof.distance.min())
    i = prof.argmin
    # convex hulls enclose the meshes, so the hull distance never exceeds the exact mesh distance
    q = viewer.tracks[0].state(prof.t[i])
    gm, gd, data = cell.geom_model, pin.GeometryData(cell.geom_model), cell.model.createData()
    pin.computeDistances(cell.model, data, gm, gd, q)
    names = [(gm.geometryObjects[cp.first].name, gm.geometryObjects[cp.second].name) for cp in gm.collisionPairs]
    k = names.index(prof.pair[i])
    assert prof.distance[i] <= gd.distanceResults[k].min_distance + 1e-9
    marker = viewer.min_markers[0]
    assert np.allclose(marker.position, 0.5 * (prof.point1[i] + prof.point2[i]))
    # TCP trace: the grid's TCP positions are the arm's TCP at those times
    tcp0 = cell.tcp_pose(viewer.tracks[0].state(prof.t[5]), 0).translation
    assert np.allclose(prof.tcp[0][5], tcp0, atol=1e-12)
    cols = clearance_colors(np.array([0.0, 0.055, 0.5]))
    assert cols[0].tolist() == [255, 0, 0] and cols[2].tolist() == [0, 255, 0]


def test_sphere_layer_and_toggles(viewer, cell):
    scene = viewer.scenes[0]
    rng = np.random.default_rng(5)
    q = cell.random_configuration(rng)
    scene.set_state(q)
    centres = scene.sphere_centres()
    assert np.allclose(scene.sphere_node.batched_positions, centres, atol=1e-6)  # float32 on the wire
    ref = fk_geometry_placements(cell, q)
    stl_ids = [g for g, go in enumerate(cell.geom_model.geometryObjects) if isinstance(go.geometry, coal.BVHModelBase)]
    for s, gid, c in zip(scene.spheres, stl_ids, centres, strict=True):
        go = cell.geom_model.geometryObjects[gid]
        import trimesh

        v = np.asarray(trimesh.load(go.meshPath, force="mesh").vertices)
        world = v @ ref[gid].rotation.T + ref[gid].translation
        assert np.linalg.norm(world - c, axis=1).max() <= s.radius + 1e-9  # the sphere bounds its link mesh
    # a generic (frame, centre, radius) list plugs in; unknown frames are refused with the valid names
    scene.set_spheres([("a1/panda_link3", (0.0, 0.0, 0.05), 0.06), ("a0/panda_hand", (0, 0, 0.1), 0.04)])
    assert len(scene.sphere_centres()) == 2
    with pytest.raises(UnknownNameError, match="a0/panda_link3"):
        scene.set_spheres([("panda_link3", (0, 0, 0), 0.05)])
    with pytest.raises(InvalidInputError, match="radius"):
        scene.set_spheres([("a0/panda_link3", (0, 0, 0), -1.0)])
    viewer.gui_spheres.value = False
    assert not scene.sphere_node.visible
    viewer.gui_arms["a1"].value = False  # the GUI checkbox hides arm a1 in both copies
    assert [s.arm_frames["a1"].visible for s in viewer.scenes] == [False, False]
    assert all(s.arm_frames["a0"].visible for s in viewer.scenes)
    viewer.gui_arms["a1"].value = True
    viewer.gui_spheres.value = True
    scene.set_spheres(viz.link_bounding_spheres(cell))


def test_motion_file_round_trip_replays_exactly(tmp_path, cell, problem, trajs, viewer):
    rec = MotionRecord.from_trajectories(cell, trajs, problem="centred", seed=0, source="test", info={"planner": "quintic"})
    p = save_motion(tmp_path / "m", rec)
    assert p.suffix == ".npz"
    back = load_motion(p)
    assert back.cell == "panda_dual" and back.problem == "centred" and back.seed == 0 and back.labels == ["sampled", "optimised"]
    assert back.info == {"planner": "quintic"}
    for lab, tr in trajs.items():
        tb = back.trajectory(lab)
        for name in ("t", "q", "qd", "qdd"):
            assert np.array_equal(getattr(tb, name), getattr(tr, name))  # bit for bit
        assert tb.phases == tr.phases and tb.arms == tr.arms
    # a viewer of the loaded record shows exactly what one of the original trajectories shows
    tr_a, tr_b = Track.make(cell, "x", trajs["sampled"]), Track.make(cell, "x", back.trajectory("sampled"))
    for t in (0.0, 0.9, 1.7):
        assert np.array_equal(tr_a.state(t), tr_b.state(t))
    with pytest.raises(UnknownNameError, match="sampled"):
        back.trajectory("executed")


def _rewrite(src, dst, meta_edit=None, arrays_edit=None):
    z = dict(np.load(src, allow_pickle=False))
    meta = json.loads(str(z["meta"][()]))
    if meta_edit:
        meta_edit(meta)
    z["meta"] = np.array(json.dumps(meta))
    if arrays_edit:
        arrays_edit(z)
    np.savez(dst, **z)
    return dst


def test_bad_motion_files_raise_before_serving(tmp_path, cell, trajs):
    good = save_motion(tmp_path / "good.npz", MotionRecord.from_trajectories(cell, trajs, "centred", 0))
    # another cell
    single = Workcell.load("panda_single")
    rec_single = MotionRecord.from_trajectories(single, {"x": trajs["optimised"]}, "centred", 0)
    with pytest.raises(MotionFileError, match="cell 'panda_single'.*'panda_dual'"):
        rec_single.validate(cell, "single.npz")
    # wrong joint count
    bad = _rewrite(good, tmp_path / "count.npz", arrays_edit=lambda z: z.update({"traj1/q": z["traj1/q"][:, :6],
                   "traj1/qd": z["traj1/qd"][:, :6], "traj1/qdd": z["traj1/qdd"][:, :6]}))
    with pytest.raises(MotionFileError, match="count.npz.*'optimised'"):
        load_motion(bad)
    bad_names = _rewrite(good, tmp_path / "names.npz", lambda m: m.update(joint_names=m["joint_names"][:7], nq=7))
    with pytest.raises(MotionFileError, match="7 joints"):
        load_motion(bad_names).validate(cell, "names.npz")
    # NaNs
    def nan(z):
        q = z["traj0/q"].copy()
        q[3, 2] = np.nan
        z["traj0/q"] = q

    with pytest.raises(MotionFileError, match=r"nan.npz.*'sampled'.*NaN.*\[3, 2\]"):
        load_motion(_rewrite(good, tmp_path / "nan.npz", arrays_edit=nan))
    with pytest.raises(MotionFileError, match="format"):
        load_motion(_rewrite(good, tmp_path / "fmt.npz", lambda m: m.update(format="other")))
    with pytest.raises(MotionFileError, match="does not exist"):
        load_motion(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(MotionFileError, match="not a motion file"):
        load_motion(tmp_path / "junk.npz")
    # arms the cell does not have
    with pytest.raises(MotionFileError, match="arms"):
        MotionRecord.from_trajectories(cell, {"x": quintic(np.zeros(7), np.zeros(7), 1.0, (3,))}, "centred", 0)


def test_concatenate_segments_marks_phases(trajs):
    b = trajs["optimised"]
    back = JointTrajectory(b.arms, b.t, b.q[::-1], -b.qd[::-1], b.qdd[::-1])
    tr = concatenate_segments([MotionSegment("approach", b), MotionSegment("retreat", back)])
    assert tr.phases == (("approach", 0.0), ("retreat", pytest.approx(1.5)))
    assert len(tr.t) == 2 * len(b.t) - 1 and tr.duration == pytest.approx(3.0)
    assert tr.phase_at(2.0) == "retreat"
    assert np.allclose(tr.sample(3.0)[0], b.q[0])


def test_bad_viewer_inputs_raise(cell, problem, trajs, caplog):
    with pytest.raises(InvalidInputError, match="arms"):
        viz.Viewer(cell, None, {"x": quintic(np.zeros(7), np.zeros(7), 1.0, (2,))}, port=0)
    q_out = cell.q_home.copy()
    q_out[3] = 0.5  # panda_joint4 must stay negative
    with caplog.at_level("WARNING", logger="lgp_binpick.viz.playback"):  # shown, with a warning naming the joint
        tr = Track.make(cell, "x", quintic(cell.q_home, q_out, 1.0, (0, 1)))
    assert "a0/panda_joint4" in caplog.text and tr.state(1.0)[3] == pytest.approx(0.5)
    with pytest.raises(InvalidInputError, match="JointTrajectory"):
        Track.make(cell, "x", np.zeros((5, 14)))
    with pytest.raises(InvalidInputError, match="at most two"):
        viz.Viewer(cell, None, [("a", trajs["sampled"]), ("b", trajs["sampled"]), ("c", trajs["sampled"])], port=0)
    with pytest.raises(InvalidInputError, match="layout"):
        viz.Viewer(cell, None, None, layout="stacked", port=0)
    with pytest.raises(InvalidInputError, match="panda_quad"):
        viz.Viewer(cell, load_problem("centred", 0, cell="panda_quad"), None, port=0)


def test_port_in_use_is_named_or_the_next_free_one_taken(cell):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        busy = s.getsockname()[1]
        with pytest.raises(viz.PortInUseError, match=f"port {busy}"):
            viz.Viewer(cell, None, None, port=busy)
        v = viz.Viewer(cell, None, None, port=busy, next_free_port=True)
        try:
            assert v.port > busy and v.url == f"http://127.0.0.1:{v.port}"
            assert f'src="{v.url}"' in v._repr_html_()  # notebooks show the live viewer inline
        finally:
            v.close()


def decode_recording(data: bytes) -> dict:
    """viser's .viser layout: uint64 size, zstd(uint64 msgpack length, msgpack, aligned binary buffers)."""
    import msgspec
    import zstandard

    inner = zstandard.ZstdDecompressor().decompress(data[8:], max_output_size=int.from_bytes(data[:8], "little"))
    n = int.from_bytes(inner[:8], "little")
    return msgspec.msgpack.decode(inner[8 : 8 + n])


def test_export_holds_the_recorded_playback(tmp_path, viewer, cell, trajs):
    fps = 10
    p = viewer.export(tmp_path / "motion.html", fps=fps)
    html = p.read_text()
    m = re.search(r'window.__VISER_EMBED_DATA__="([A-Za-z0-9+/=]+)"', html)
    assert m, "the static page must inline the recording"
    rec = decode_recording(base64.b64decode(m.group(1)))
    assert rec["durationSeconds"] == pytest.approx(2.0 + 1 / fps)
    assert {"MeshMessage", "BoxMessage", "CameraFrustumMessage"} <= {msg["type"] for _, msg in rec["messages"]}
    # the pose of a moving link at recording time k / fps is its pose at motion time k / fps
    a = trajs["sampled"]
    gid = cell.geom_model.getGeometryId("a0/panda_link6_0")
    moves = [(tau, msg["position"]) for tau, msg in rec["messages"]
             if msg["type"] == "SetPositionMessage" and msg["name"] == "/A/a0/panda_link6_0"]
    assert len(moves) >= 15
    for tau, pos in (moves[len(moves) // 2], moves[-1]):
        ref = fk_geometry_placements(cell, cell.compose(a.sample(min(tau, 2.0))[0], a.arms))[gid]
        assert np.abs(np.asarray(pos) - ref.translation).max() < 1e-4  # viser skips changes below 1e-5 rel.
    v = viewer.export(tmp_path / "motion.viser", fps=5)
    assert decode_recording(v.read_bytes())["durationSeconds"] == pytest.approx(2.0 + 1 / 5)
    with pytest.raises(InvalidInputError, match=".html or .viser"):
        viewer.export(tmp_path / "motion.png")


def test_view_command(tmp_path, cell, trajs, capsys):
    from lgp_binpick.cli import main

    single = Workcell.load("panda_single")
    other = save_motion(tmp_path / "single.npz", MotionRecord.from_trajectories(single, {"x": trajs["optimised"]}, "centred", 0))
    assert main(["view", "--cell", "panda_dual", "--motion", str(other), "--port", "0"]) == 2
    assert "recorded for cell 'panda_single'" in capsys.readouterr().err
    good = save_motion(tmp_path / "dual.npz", MotionRecord.from_trajectories(cell, trajs, "centred", 0))
    assert main(["view", "--motion", str(good), "--problem", "excentred", "--port", "0"]) == 2
    assert "recorded on problem 'centred'" in capsys.readouterr().err
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        busy = s.getsockname()[1]
        assert main(["view", "--cell", "panda_dual", "--port", str(busy)]) == 2
        assert f"port {busy}" in capsys.readouterr().err
        assert main(["view", "--cell", "panda_dual", "--port", str(busy), "--next-free-port", "--serve-seconds", "0.3"]) == 0
        cap = capsys.readouterr()
        assert f"port {busy} is in use; serving on the next free port" in cap.err
        assert re.search(r"at http://127\.0\.0\.1:\d+", cap.out)
    out = tmp_path / "share.html"
    assert main(["view", "--motion", str(good), "--port", "0", "--export", str(out), "--fps", "5"]) == 0
    assert out.is_file() and "__VISER_EMBED_DATA__" in out.read_text()


def test_ghost_layout_overlays_a_transparent_copy(cell, trajs):
    with viz.Viewer(cell, None, trajs, layout="ghost", port=0, clearance_samples=4) as v:
        a, b = v.scenes
        assert np.allclose(b.root_frame.position, 0.0) and not b.env_nodes and b.object_nodes == {}
        assert all(n.opacity == pytest.approx(0.35) for n in b.link_nodes.values())
        assert all(n.opacity is None for n in a.link_nodes.values())
        v.set_time(0.8)
        assert np.array_equal(b.q, v.tracks[1].state(0.8)) and np.array_equal(a.q, v.tracks[0].state(0.8))


def test_example_07_runs_in_test_mode(tmp_path, capsys):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "examples" / "07_view_sampled_vs_optimised.py"
    spec = importlib.util.spec_from_file_location("example07", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main(["--test", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "A sampled: min clearance" in out and "B optimised: min clearance" in out
    rec = load_motion(tmp_path / "motion.npz")
    assert rec.labels == ["sampled", "optimised"] and rec.source == "examples/07"
    a, b = rec.trajectory("sampled"), rec.trajectory("optimised")
    assert np.allclose(a.q[0], b.q[0]) and np.allclose(a.q[-1], b.q[-1])  # one query: same start and goal
    assert np.allclose(a.qd[[0, -1]], 0.0) and np.allclose(b.qd[[0, -1]], 0.0)  # rest to rest
    assert (tmp_path / "motion.html").stat().st_size > 500_000


def test_episode_trajectory_holds_idle_arms(cell, trajs):
    from lgp_binpick.motion_file import episode_trajectory, expand_to_arms
    from lgp_binpick.types import JointAction, RoundPlan

    b = trajs["optimised"]  # arm 0 only
    full = expand_to_arms(cell, b)
    assert full.arms == (0, 1) and np.array_equal(full.q[:, :7], b.q) and np.allclose(full.q[:, 7:], cell.q_home[7:])
    back = JointTrajectory(b.arms, b.t, b.q[::-1], -b.qd[::-1], b.qdd[::-1])
    r0 = RoundPlan(JointAction((None, None)), (MotionSegment("approach", b), MotionSegment("retreat", back)))
    r1 = RoundPlan(JointAction((None, None)), (MotionSegment("approach", trajs["sampled"]),))
    ep = episode_trajectory(cell, [r0, r1])
    assert [n for n, _ in ep.phases] == ["round0/approach", "round0/retreat", "round1/approach"]
    assert ep.duration == pytest.approx(1.5 + 1.5 + 2.0)
    assert np.allclose(ep.sample(3.0)[0], cell.q_home)  # back home after round 0
    rec = MotionRecord.from_trajectories(cell, {"episode": ep}, "centred", 0, source="clear")
    assert rec.trajectory("episode").dof == 14
    with pytest.raises(InvalidInputError, match="arms"):
        expand_to_arms(cell, trajs["sampled"], arms=(0,))
