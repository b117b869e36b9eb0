"""MuJoCo execution: the same cell as Pinocchio, settled bins, grasps that hold, tracking, collisions, depth.

Truths are independent of the code under test: Pinocchio forward kinematics, the Coal/Pinocchio collision
checker, analytic signed distances of the stand-in primitives, and physical outcomes in MuJoCo.
"""

from __future__ import annotations

import numpy as np
import pytest

import lgp_binpick.sim  # noqa: F401  (sets MUJOCO_GL before mujoco's renderer is used)
from lgp_binpick.cell import load_cell
from lgp_binpick.collision import CollisionChecker
from lgp_binpick.errors import InvalidInputError, JointLimitError, SimulationError
from lgp_binpick.objects import STANDINS, load_object_set
from lgp_binpick.problem import load_problem
from lgp_binpick.sim.camera import RayCamera, depth_image
from lgp_binpick.sim.executor import Executor, ExecutorConfig, ObjectFate, check_state
from lgp_binpick.sim.scene import build_scene, scene_from_problem
from lgp_binpick.sim.settle import settle, single_object_problem
from lgp_binpick.sim.simple_plan import choose_grasp, quintic, simple_pick_round
from lgp_binpick.types import Grasp, JointTrajectory
from lgp_binpick.workcell import Workcell


def _single_pick(wc: Workcell, kind: str, library, seed: int, config: ExecutorConfig | None = None):
    """One object of ``kind`` settled in the bin and arm 0's top-down pick round for it: (executor, plan)."""
    p = single_object_problem(wc.spec, kind, library, seed)
    ex = Executor.from_problem(p, config=config)
    chosen = choose_grasp(ex.scene, p.grasps())
    assert chosen is not None, f"{kind}: no grasp fits the hand"
    g, w = chosen
    r = simple_pick_round(wc, {0: g}, widths={0: w})
    assert r.success, r.reason
    return ex, r.plan


def grasp_trial(wc: Workcell, kind: str, library, seed: int) -> bool:
    """Settle one object in the bin, pick it with arm 0 from its top-down grasp, report the sim's verdict."""
    ex, plan = _single_pick(wc, kind, library, seed)
    res = ex.execute(plan)
    c = res.counts
    assert c.in_bin + c.picked + c.elsewhere == c.total == 1
    return res.arms[0].success


# ------------------------------------------------------------------------------------ same cell


@pytest.mark.parametrize("cell", ["panda_single", "panda_dual", "panda_quad"])
def test_mujoco_and_pinocchio_agree_on_joints_limits_and_tcp(cell):
    wc = Workcell.load(cell)
    sc = build_scene(cell)
    assert sc.joint_names() == wc.joint_names()
    m = sc.model
    lo = np.concatenate([m.jnt_range[a.joint_ids, 0] for a in sc.arms])
    hi = np.concatenate([m.jnt_range[a.joint_ids, 1] for a in sc.arms])
    np.testing.assert_allclose(lo, wc.lower, atol=1e-12)
    np.testing.assert_allclose(hi, wc.upper, atol=1e-12)
    rng = np.random.default_rng(0)
    for _ in range(10):
        q = wc.random_configuration(rng)
        sc.set_arm_q(q)
        for k in range(wc.n_arms):
            T_pin = wc.tcp_pose(q, k).homogeneous
            T_mj = sc.tcp_pose(k)
            assert np.abs(T_pin[:3, 3] - T_mj[:3, 3]).max() < 1e-6
            assert np.abs(T_pin[:3, :3] - T_mj[:3, :3]).max() < 1e-6


def test_scene_has_cell_geometry():
    cell = load_cell("panda_dual")
    sc = build_scene(cell)
    bin_walls = {"wall_xneg", "wall_xpos", "wall_yneg", "wall_ypos"}
    trays = {f"{a.name}_tray_{w}" for a in cell.arms for w in bin_walls}  # panda_dual's drop zones are trays
    assert set(sc.env_geoms) == {"table"} | bin_walls | trays
    for name, box in cell.walls().items():
        g = sc.env_geoms[name]
        np.testing.assert_allclose(sc.model.geom_size[g], np.asarray(box.size) / 2)
        np.testing.assert_allclose(sc.data.geom_xpos[g], box.center)
    for arm in cell.arms:
        np.testing.assert_allclose(
            sc.data.site_xpos[sc.model.site(f"{arm.name}/drop_zone").id][:2], arm.drop_zone.center[:2]
        )


@pytest.mark.parametrize("cell, kept", [("panda_dual_flat", False), ("panda_dual", True)])
def test_an_object_sliding_off_a_drop_zone_is_kept_by_a_tray(cell, kept):
    """A banana set down near a zone's edge, moving toward it at 0.8 m/s (as a dropped object bounces): the
    flat zone of panda_dual_flat lets it slide off, the tray's wall keeps it in (the simulator's verdict)."""
    c = load_cell(cell)
    z = c.arms[1].drop_zone
    T = np.eye(4)
    T[:3, 3] = (z.center[0] + 0.08, z.center[1], 0.06)
    sc = build_scene(c, [(0, STANDINS["banana"], T)])
    ex = Executor(sc)
    sc.data.qvel[sc.objects[0].dof:sc.objects[0].dof + 3] = (0.8, 0.0, 0.0)
    ex.run(2.0)
    fates, _ = ex.object_fates()
    assert (fates[0] is ObjectFate.PICKED) == kept, fates[0]


def test_a_pile_in_a_tray_counts_as_picked_however_high_it_grows():
    """Six clamps dropped onto one another in a0's tray: the simulator settles them into a pile whose top
    lies more than 0.1 m over the tray's floor (the old fixed cap), all over the zone; every one is picked,
    the executor's verdict for the arm agrees, and an object over the zone at the transfer height is not."""
    c = load_cell("panda_dual")
    z = c.arms[0].drop_zone
    objs = []
    for i in range(6):
        T = np.eye(4)
        T[:3, 3] = (z.center[0], z.center[1] + 0.02 * (i % 2), 0.03 + 0.045 * i)
        objs.append((i, STANDINS["large_clamp"], T))
    sc = build_scene(c, objs)
    ex = Executor(sc)
    ex.run(2.0)
    assert np.abs(sc.data.qvel).max() < 0.01  # at rest
    heights = [sc.object_pose(i)[2, 3] - z.center[2] for i in range(6)]
    assert max(heights) > 0.12
    assert all(z.contains(sc.object_pose(i)[:2, 3]) for i in range(6))
    fates, _ = ex.object_fates()
    assert all(f is ObjectFate.PICKED for f in fates.values()), fates
    assert ex.counts(fates).picked == 6
    assert all(ex._in_zone(0, i) for i in range(6)) and not any(ex._in_zone(1, i) for i in range(6))
    top = (*z.center[:2], z.center[2] + c.gripper.transfer_height)
    assert z.holds(np.subtract(top, (0, 0, 1e-3)), c.gripper.transfer_height)
    assert not z.holds(top, c.gripper.transfer_height)
    assert not z.holds((z.center[0] + z.size[0], z.center[1], 0.02), c.gripper.transfer_height)
    for bad in (0.0, -0.1, float("nan")):
        with pytest.raises(InvalidInputError, match="ceiling"):
            z.holds(top, bad)


def test_closing_check_rejects_grasps_whose_fingers_close_onto_a_bin_wall():
    """A knife flush against the bin's 1 cm thin -x wall: with the fingers open 3 cm wider than its handle,
    the outer finger comes down beyond the wall and the open hand collides with nothing, so the plain
    reachability test passes every analytic grasp; closing, that finger meets the wall (in MuJoCo the pick
    fails with a finger-wall contact in the grasp phase). ``check_closing`` rejects them all, and keeps
    the same knife's grasps 6 cm from the wall."""
    from lgp_binpick.motion.checkers import planning_checker
    from lgp_binpick.task import reach
    from lgp_binpick.task.actions import ActionSpaceConfig, grasp_opening
    from lgp_binpick.types import Grasp

    wc = Workcell.load("panda_dual")
    c = wc.spec
    face = c.bin.center[0] - c.bin.inner_size[0] / 2
    assert c.bin.wall_thickness < grasp_opening(wc, Grasp(np.zeros(3), 0.0, 0.02)) / 2 - 0.01
    knife = STANDINS["knife"]
    chk = planning_checker(wc, 0.01)
    z = c.table_top + 0.0125  # the loop's lowest TCP over the floor

    def grasps(gap):
        T = np.eye(4)
        T[:3, :3] = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]])  # along the wall
        T[:3, 3] = (face + 0.010 + gap, c.bin.center[1], c.table_top + 0.0075)
        return T, [Grasp(np.array([g.position[0], g.position[1], z]), g.yaw, g.width, object_id=0)
                   for g in knife.grasps(T, 0.02, object_id=0)]

    def passing(gs, check):
        cfg = ActionSpaceConfig(check_closing=check)
        return [(k, g) for g in gs for k in range(wc.n_arms) if reach(wc, chk, k, g, cfg).success]

    T, flush = grasps(0.001)
    plain = passing(flush, False)
    assert len(plain) >= 4 and not passing(flush, True)
    assert reach(wc, chk, plain[0][0], plain[0][1], ActionSpaceConfig(check_closing=True)).reason == "collision_closing"
    _, apart = grasps(0.06)
    assert len(passing(apart, True)) == len(passing(apart, False)) >= 4
    # the simulator's verdict on a grasp only the plain test passes
    ex = Executor(build_scene(c, [(0, knife, T)]))
    ex.run(0.3)
    k, g = plain[0]
    r = simple_pick_round(wc, {k: g}, widths={k: grasp_opening(wc, g)})
    assert r.success, r.reason
    res = ex.execute(r.plan)
    assert not res.arms[0].success
    assert any("wall_xneg" in col.geom1 + col.geom2 and "finger" in col.body1 + col.body2 for col in res.collisions)
    with pytest.raises(InvalidInputError, match="closing_step"):
        ActionSpaceConfig(closing_step=0.0)


# ------------------------------------------------------------------------------------ settling


@pytest.mark.parametrize("seed", [0, 1])
def test_settled_bin_keeps_objects_inside_and_in_contact(seed):
    p = load_problem("centred", seed=seed)
    r = settle(p)
    assert r.success, r.status
    assert all(r.inside) and len(r.problem.objects) == len(p.objects)
    for o in r.problem.objects:
        assert p.cell.bin.contains(o.position)
        assert o.position[2] < p.cell.bin.inner_size[2] + 0.02
    assert len(r.touching) >= 3  # cluttered: objects lie on and against each other
    # the settled poses are at rest in the simulator: a fresh scene from them stays put
    ex = Executor.from_problem(r.problem)
    sc = ex.scene
    ex.run(0.2)
    moved = max(
        np.linalg.norm(sc.object_pose(i)[:3, 3] - o.position) for i, o in enumerate(r.problem.objects)
    )
    assert moved < 0.003


# ------------------------------------------------------------------------------------ grasps


def test_an_object_taken_from_the_fingers_in_transit_is_reported_lost_in_that_phase(dual):
    """A lifted object that leaves the fingers before the release is lost in the phase it left them in: the
    round's ``revise`` hook moves the banana out of the hand onto the table as the transfer starts. The same
    pick untouched delivers it (no lost phase)."""
    p = single_object_problem(dual.spec, "banana", dict(STANDINS), 0)
    outcomes = {}
    for take in (False, True):
        ex = Executor.from_problem(p)
        chosen = choose_grasp(ex.scene, p.grasps())
        assert chosen is not None
        r = simple_pick_round(dual, {0: chosen[0]}, widths={0: chosen[1]})
        assert r.success, r.reason
        phases = [s.phase for s in r.plan.segments]

        def revise(i, ex=ex, phases=phases, take=take):
            if take and phases[i] == "transfer":
                T = np.eye(4)
                T[:3, 3] = (0.95, 0.0, 0.05)  # on the table, beyond the bin and both drop zones
                ex.scene.set_object_pose(0, T)
                ex.scene.forward()
            return None

        outcomes[take] = ex.execute(r.plan, revise=revise).arms[0]
    kept, taken = outcomes[False], outcomes[True]
    assert kept.success and kept.lost_phase is None
    assert taken.lifted and not taken.success and taken.lost_phase == "transfer"


def test_the_fingers_stay_symmetric_and_centre_an_off_centre_handle(dual):
    """The Panda hand's fingers are coupled mechanically: closing 8 mm off the knife handle's centre line,
    both fingers travel alike and push the handle to the middle between them, where it stays through the
    lift. (With the first finger driven alone and MuJoCo's soft default coupling, the fingers stood at 1.6 and
    18.7 mm, the handle 2.3 mm off the hand's centre, 7.1 mm after the lift.)"""
    c = dual.spec
    knife = STANDINS["knife"]
    T = np.eye(4)
    T[:3, 3] = (c.bin.center[0], c.bin.center[1] - 0.05, c.table_top + 0.0075)
    g = knife.grasps(T, 0.02, object_id=0)[0]  # across the 2 cm handle
    across = g.T_world_tcp(0.0)[:3, 1]  # the fingers' travel
    g = Grasp(np.array(g.position) + 0.008 * across + (0, 0, 0.005), g.yaw, g.width, object_id=0)
    ex = Executor(build_scene(c, [(0, knife, T)]))
    ex.run(0.3)
    r = simple_pick_round(dual, {0: g}, widths={0: g.width + 0.03})
    assert r.success, r.reason
    phases = [s.phase for s in r.plan.segments]
    seen = {}

    def revise(i):
        if phases[i] in ("lift", "transfer"):
            sc = ex.scene
            T_tcp = sc.tcp_pose(0)
            offset = float(across @ (sc.object_pose(0)[:3, 3] - T_tcp[:3, 3]))  # handle centre off the hand's
            seen[phases[i]] = (sc.data.qpos[sc.arms[0].finger_qpos].copy(), offset)
        return None

    res = ex.execute(r.plan, revise=revise)
    assert res.arms[0].success
    for phase in ("lift", "transfer"):
        fingers, offset = seen[phase]
        assert abs(fingers[0] - fingers[1]) < 5e-4, (phase, fingers)
        assert 0.010 < fingers.sum() < 0.0205, (phase, fingers)  # the 2 cm handle between the pads (soft: they sink in)
        assert abs(offset) < 1.5e-3, (phase, offset)


def test_a_finger_coupling_softer_than_the_step_allows_is_refused():
    from lgp_binpick.sim.scene import SceneConfig

    for bad in (((0.003, 1.0), (0.95, 0.99, 0.001, 0.5, 2.0)), ((0.005, 1.0), (0.95, 0.99, 0.001))):
        with pytest.raises(InvalidInputError, match="finger_coupling"):
            SceneConfig(finger_coupling=bad)


def test_the_simulator_says_what_a_grasp_closed_on_and_what_its_open_fingers_touched(dual):
    """The executor's grasp diagnosis, on one banana: a good grasp is aimed at it, its open fingers touch
    nothing on the way down and close on it; the same grasp 9 cm across (along the closing direction, onto
    the bin floor) is aimed at no object and closes on nothing (``closed_empty``); shifted by half the width
    it needs, one open finger comes down on the banana (the fingers open 3 cm wider, as the loop opens
    them). The depth image tells the same: the pads come down on floor in the first two only
    (``pads_on_floor``)."""
    from dataclasses import replace

    from lgp_binpick.perception.postprocess import GripperShape, surface_points
    from lgp_binpick.perception.proposals import pads_on_floor
    from lgp_binpick.sim.executor import ArmOutcome

    p = single_object_problem(dual.spec, "banana", dict(STANDINS), 0)
    g0, w = choose_grasp(Executor.from_problem(p).scene, p.grasps())
    across = np.array([np.cos(g0.yaw), np.sin(g0.yaw), 0.0])
    out = {}
    shifts = {"good": 0.0, "floor": 0.09, "on_top": w / 2}  # across, along the closing direction [m]
    for name, shift in shifts.items():
        ex = Executor.from_problem(p)
        g = replace(g0, position=g0.position + shift * across, object_id=None)
        r = simple_pick_round(dual, {0: g}, widths={0: w + GripperShape.open_margin})  # as the loop opens them
        assert r.success, (name, r.reason)
        out[name] = ex.execute(r.plan).arms[0]
    good, floor, on_top = out["good"], out["floor"], out["on_top"]
    assert good.success and good.failure is None
    assert good.aimed_at == 0 and good.closed_on == (0,) and good.touched_open == ()
    assert not floor.success and floor.failure == "closed_empty"
    assert floor.aimed_at is None and floor.closed_on == () and floor.touched_open == ()
    assert 0 in on_top.touched_open and (on_top.failure is None) == on_top.success
    # the depth image's account of the same three descents (perception.proposals.pads_on_floor)
    img = depth_image(Executor.from_problem(p).scene)
    heights = surface_points(img.depth, img.camera)[..., 2]
    shape = GripperShape(max_opening=dual.spec.gripper.max_opening)
    seen = {name: pads_on_floor(replace(g0, position=g0.position + shift * across, width=w),
                                heights, img.camera, shape, dual.spec.table_top)
            for name, shift in shifts.items()}
    assert seen == {"good": True, "floor": True, "on_top": False}
    # the order of precedence, on outcomes as the executor builds them
    base = ArmOutcome(0, None, False, False, 0.0, 0.0, aimed_at=3)
    assert replace(base, closed_on=(3, 4)).failure == "closed_several"
    assert replace(base, closed_on=(4,)).failure == "closed_other"
    assert replace(base, closed_on=(3,)).failure == "slipped"
    assert replace(base, closed_on=(4,), aimed_at=None).failure == "slipped"
    assert replace(base, lifted=True, closed_on=(3,)).failure == "lost_after_lift"


@pytest.mark.parametrize("kind", sorted(STANDINS))
def test_top_down_grasp_lifts_each_standin(dual, kind):
    wins = [grasp_trial(dual, kind, dict(STANDINS), seed) for seed in (0, 1)]
    assert all(wins), f"{kind}: {wins}"


@pytest.mark.parametrize("kind", ["adjustable_wrench", "banana", "knife", "large_clamp", "screwdriver"])
def test_top_down_grasp_lifts_each_ycb_mesh(dual, ycb_dir, kind):
    lib = load_object_set(ycb_dir)
    assert grasp_trial(dual, kind, lib, 0)


def _release_throw(wc: Workcell, kind: str, library, seed: int, config: ExecutorConfig) -> tuple[bool, float]:
    """A top-down pick of one settled object (:func:`grasp_trial`) under ``config``: the sim's verdict and
    the object's fastest horizontal speed [m/s] while the hand opens, still 15 cm or more above the table."""
    ex, plan = _single_pick(wc, kind, library, seed, config)
    d, o = ex.scene.data, ex.scene.objects[0]
    peak = [0.0]
    step = ex._step_once

    def watched(rec):
        step(rec)
        if rec.phase == "place" and d.qpos[o.qpos + 2] > 0.15:
            peak[0] = max(peak[0], float(np.linalg.norm(d.qvel[o.dof:o.dof + 2])))

    ex._step_once = watched
    return ex.execute(plan).arms[0].success, peak[0]


def test_an_opening_hand_lets_go_without_throwing_the_object(dual, ycb_dir):
    """Released with a step of the fingers' set point (``open_speed=None``), the grip's compressed pad
    contacts throw the real YCB large clamp and screwdriver sideways at over 1 m/s (the clamp out of its tray,
    off the table); with the default ramp (5 cm/s per finger from where the squeeze stops being
    force-limited) both leave the hand at under 0.3 m/s and come to rest in the tray."""
    lib = load_object_set(ycb_dir)
    assert ExecutorConfig().open_speed == 0.05
    for kind in ("large_clamp", "screwdriver"):
        ok_step, throw_step = _release_throw(dual, kind, lib, 0, ExecutorConfig(open_speed=None))
        ok, throw = _release_throw(dual, kind, lib, 0, ExecutorConfig())
        assert throw_step > 1.0 and throw < 0.3 and ok, (kind, ok_step, throw_step, ok, throw)
    with pytest.raises(InvalidInputError, match="open_speed"):
        ExecutorConfig(open_speed=0.0)


# ------------------------------------------------------------------------------------ tracking


def test_tracking_error_of_a_planned_round_is_small(dual):
    p = settle(load_problem("centred", seed=0)).problem
    ex = Executor.from_problem(p)
    o = min(p.objects, key=lambda o: o.position[1])  # arm 0 side
    g, w = choose_grasp(ex.scene, [x for x in p.grasps() if x.object_id == o.id]) or (None, None)
    assert g is not None
    plan = simple_pick_round(dual, {0: g}, widths={0: w}).plan
    approach = plan.segments[0].trajectory
    res = ex.track(approach)
    assert res.rms_error < 0.01 and res.final_error < 0.01, res
    # both arms at once
    q0 = ex.scene.arm_q()
    q1 = dual.q_home + np.tile([0.3, 0.2, -0.2, 0.3, 0.2, -0.2, 0.3], 2)
    res2 = ex.track(quintic(q0, q1, 1.5, 40, (0, 1)))
    assert res2.rms_error < 0.01, res2
    assert res2.success and not res2.collisions


def test_tracking_error_of_a_time_optimal_planned_trajectory(dual):
    """A path from the sampling planner, retimed time-optimally by TOPPRA (riding the velocity limits)."""
    from lgp_binpick.motion.pick import PickPlanner
    from lgp_binpick.motion.retime import retime
    from lgp_binpick.types import JointAction

    p = settle(load_problem("centred", seed=0)).problem
    ex = Executor.from_problem(p)
    planner = PickPlanner(dual)
    r = next(r for g in p.grasps()[::7] if (r := planner.plan(JointAction((g, None)))).success)
    traj = retime(dual, r.path("approach")).trajectory
    res = ex.track(traj)
    assert res.rms_error < 0.01 and res.final_error < 0.01, res
    assert res.success


def test_pick_round_counts_add_up(dual):
    p = settle(load_problem("centred", seed=1)).problem
    ex = Executor.from_problem(p)
    grasps = {}
    for k, side in ((0, -1), (1, 1)):
        for o in sorted(p.objects, key=lambda o: -(side * o.position[1] + 0.5 * o.position[2])):
            gw = choose_grasp(ex.scene, [x for x in p.grasps() if x.object_id == o.id])
            if gw is not None and simple_pick_round(dual, {k: gw[0]}).success:
                grasps[k] = gw
                break
    plan = simple_pick_round(
        dual, {k: gw[0] for k, gw in grasps.items()}, widths={k: gw[1] for k, gw in grasps.items()}
    )
    assert plan.success, plan.reason
    res = ex.execute(plan.plan)
    c = res.counts
    assert c.in_bin + c.picked + c.elsewhere == c.total == len(p.objects)
    assert c.picked == sum(1 for f in res.fates.values() if f is ObjectFate.PICKED)
    assert c.picked >= res.n_picked
    nxt = ex.problem_state(p)
    assert len(nxt.objects) == c.in_bin


def test_object_dropped_on_the_way_is_tracked(dual):
    """Open the gripper halfway between bin and drop zone: the arm fails, the object is counted elsewhere."""
    from lgp_binpick.sim.simple_plan import hold
    from lgp_binpick.types import MotionSegment, RoundPlan

    p = single_object_problem(dual.spec, "screwdriver", dict(STANDINS), 0)
    ex = Executor.from_problem(p)
    g, w = choose_grasp(ex.scene, p.grasps())
    plan = simple_pick_round(dual, {0: g}, widths={0: w}).plan
    segs = {s.phase: s for s in plan.segments}
    q_lift, q_drop = segs["transfer"].trajectory.q[0], segs["transfer"].trajectory.q[-1]
    q_mid = 0.5 * (q_lift + q_drop)
    new = [s for s in plan.segments if s.phase in ("approach", "descend", "grasp", "lift")]
    new += [
        MotionSegment("transfer", quintic(q_lift, q_mid, 1.5, 30, (0,))),
        MotionSegment("place", hold(q_mid, 0.6, (0,)), (dual.spec.gripper.max_opening,)),
        MotionSegment("retreat", quintic(q_mid, dual.q_home[:7], 1.5, 30, (0,))),
    ]
    res = ex.execute(RoundPlan(plan.action, tuple(new)))
    a = res.arms[0]
    assert a.lifted and not a.released_in_zone and not a.success
    assert res.fates[0] is ObjectFate.ELSEWHERE
    assert res.counts.elsewhere == 1 and res.counts.in_bin + res.counts.picked + res.counts.elsewhere == 1
    x, y, z = res.poses[0][:3, 3]
    assert not p.cell.bin.contains((x, y, z)) and z < 0.05  # on the table, between bin and zone


def test_a_revision_replaces_the_rest_of_the_round(dual):
    """``revise`` is asked before every segment; the plan it returns before the transfer (drop halfway to the
    zone) is what runs from there: the object ends between bin and zone, as when that plan is executed
    whole. Asked and declining every time, the round is the plan's own (picked). A revision that starts
    away from where the round is stops the round with a clear error."""
    from lgp_binpick.sim.simple_plan import hold
    from lgp_binpick.types import MotionSegment, RoundPlan

    p = single_object_problem(dual.spec, "screwdriver", dict(STANDINS), 0)
    ex = Executor.from_problem(p)
    g, w = choose_grasp(ex.scene, p.grasps())
    plan = simple_pick_round(dual, {0: g}, widths={0: w}).plan
    i = [s.phase for s in plan.segments].index("transfer")
    q_lift = plan.segments[i].trajectory.q[0]
    q_mid = 0.5 * (q_lift + plan.segments[i].trajectory.q[-1])
    rest = RoundPlan(plan.action, (
        MotionSegment("transfer", quintic(q_lift, q_mid, 1.5, 30, (0,))),
        MotionSegment("place", hold(q_mid, 0.6, (0,)), (dual.spec.gripper.max_opening,)),
        MotionSegment("retreat", quintic(q_mid, dual.q_home[:7], 1.5, 30, (0,)))))
    asked = []
    res = ex.execute(plan, revise=lambda j: asked.append(j) or (rest if j == i else None))
    assert asked == list(range(1, i + len(rest.segments))) and ex.revisions == [i]
    assert res.arms[0].lifted and not res.arms[0].success and res.fates[0] is ObjectFate.ELSEWHERE
    ex2 = Executor.from_problem(p)
    asked.clear()
    res2 = ex2.execute(plan, revise=lambda j: asked.append(j))
    assert asked == list(range(1, len(plan.segments))) and ex2.revisions == [] and res2.arms[0].success
    away = RoundPlan(plan.action, (MotionSegment("transfer", quintic(q_mid, q_mid, 1.0, 10, (0,))),))
    with pytest.raises(InvalidInputError, match="revised segment 'transfer' starts"):
        Executor.from_problem(p).execute(plan, revise=lambda j: away if j == i else None)


# ------------------------------------------------------------------------------------ collisions


def test_colliding_trajectory_is_reported(dual):
    """Both arms swing towards each other; the Pinocchio/Coal checker confirms the goal collides."""
    q_goal = dual.q_home.copy()
    q_goal[0], q_goal[7] = 1.3, -1.3  # joint 1: arm 0 (y = -0.5) and arm 1 (y = +0.5) turn to face each other
    q_goal[1], q_goal[8] = 0.6, 0.6
    q_goal[3], q_goal[10] = -1.2, -1.2
    checker = CollisionChecker(dual)
    assert not checker.is_valid(q_goal)
    sc = build_scene("panda_dual")
    ex = Executor(sc)
    res = ex.track(quintic(dual.q_home, q_goal, 2.0, 40, (0, 1)))
    assert not res.success
    kinds = {c.kind for c in res.collisions}
    assert "arm_arm" in kinds
    c = next(c for c in res.collisions if c.kind == "arm_arm")
    assert c.body1.split("/")[0] != c.body2.split("/")[0] and 0 < c.t_start <= c.t_end <= res.sim_time + 1e-9
    # the same motion of arm 0 alone, into the table
    ex2 = Executor(build_scene("panda_dual"))
    q_down = dual.q_home[:7].copy()
    q_down[1], q_down[3] = 1.2, -1.2
    assert not checker.is_valid(dual.compose(q_down, [0]))
    res2 = ex2.track(quintic(dual.q_home[:7], q_down, 2.0, 40, (0,)))
    assert any(c.kind == "arm_env" and "env/table" in (c.geom1, c.geom2) for c in res2.collisions)


# ------------------------------------------------------------------------------------ bad input


def test_bad_trajectories_are_rejected_before_stepping(dual):
    ex = Executor(build_scene("panda_dual"))
    t0 = ex.scene.data.time
    home = dual.q_home[:7]
    with pytest.raises(InvalidInputError, match="arms"):
        ex.track(quintic(home, home, 1.0, 5, (2,)))
    q_far = home.copy()
    q_far[3] = 0.5  # joint 4 upper limit is -0.0698
    with pytest.raises(JointLimitError, match="a0/panda_joint4"):
        ex.track(quintic(home, q_far, 1.0, 5, (0,)))
    with pytest.raises(InvalidInputError, match="velocity"):
        ex.track(quintic(home, home + 0.5, 0.05, 5, (0,)))
    with pytest.raises(InvalidInputError, match="away from the current state"):
        ex.track(quintic(home + 0.2, home + 0.2, 1.0, 5, (0,)))
    with pytest.raises(InvalidInputError, match="NaN"):
        q = np.tile(home, (3, 1))
        q[1, 2] = np.nan
        JointTrajectory((0,), [0, 1, 2], q, np.zeros_like(q), np.zeros_like(q))
    assert ex.scene.data.time == t0  # nothing was stepped


def test_unstable_simulation_names_step_and_body(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warning log (MUJOCO_LOG.TXT) into the working directory
    p = load_problem("centred", seed=0)
    ex = Executor.from_problem(p)
    o = ex.scene.objects[3]
    ex.scene.data.qvel[o.dof] = np.nan
    with pytest.raises(SimulationError, match=r"step \d+.*o3/"):
        ex.run(0.1)
    sc = scene_from_problem(p)
    sc.data.qpos[sc.objects[2].qpos] = np.inf
    with pytest.raises(SimulationError, match="step 7"):
        check_state(sc, 7)


# ------------------------------------------------------------------------------------ camera


def _primitive_sdf(kind, size, p):
    """Signed distance [m] of points p (N, 3) in the part frame to a primitive's surface."""
    if kind == "box":
        q = np.abs(p) - np.asarray(size) / 2
        return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
    if kind == "capsule":
        r, L = size
        z = np.clip(p[:, 2], -L / 2, L / 2)
        return np.linalg.norm(p - np.column_stack([0 * z, 0 * z, z]), axis=1) - r
    if kind == "cylinder":
        r, L = size
        d = np.column_stack([np.hypot(p[:, 0], p[:, 1]) - r, np.abs(p[:, 2]) - L / 2])
        return np.linalg.norm(np.maximum(d, 0), axis=1) + np.minimum(d.max(axis=1), 0)
    raise AssertionError(kind)


def test_depth_pixels_backproject_onto_object_surfaces():
    p = settle(load_problem("centred", seed=0)).problem
    sc = scene_from_problem(p)
    rc = RayCamera(sc)
    hits = rc.cast()
    img = rc.depth_image()
    pts = img.to_points()
    assert img.depth.shape == (p.cell.camera.height, p.cell.camera.width)
    checked = 0
    for i, o in enumerate(p.objects):
        spec = p.spec(o)
        T = sc.object_pose(i)
        gids = sc.objects[i].geoms
        mask = np.isin(hits.geom, gids)
        if not mask.any():
            continue
        P = pts[mask]
        d = np.full(len(P), np.inf)
        for prim in spec.primitives:
            T_wp = T @ prim.T_object_part
            local = (P - T_wp[:3, 3]) @ T_wp[:3, :3]
            d = np.minimum(d, np.abs(_primitive_sdf(prim.kind, prim.size, local)))
        assert np.percentile(d, 100) < 0.002, (o.kind, d.max())
        checked += mask.sum()
    assert checked > 500
    table = hits.geom == sc.env_geoms["table"]
    assert np.abs(pts[table][:, 2] - p.cell.table_top).max() < 1e-4
    # the ray cast is fast enough for training data
    import time

    t = time.perf_counter()
    rc.cast()
    assert time.perf_counter() - t < 0.5


def test_depth_pixels_backproject_onto_ycb_visual_meshes(ycb_dir):
    import trimesh

    p = load_problem("centred", seed=0, objects_dir=ycb_dir)
    sc = scene_from_problem(p)
    rc = RayCamera(sc)
    hits = rc.cast()
    pts = rc.depth_image().to_points()
    meshes = {}
    checked = 0
    for i, o in enumerate(p.objects):
        spec = p.spec(o)
        vis = [g for g in sc.objects[i].geoms if sc.model.geom(g).name.endswith("/visual")]
        mask = np.isin(hits.geom, vis)
        if mask.sum() < 20:
            continue
        if spec.name not in meshes:
            meshes[spec.name] = trimesh.load(spec.visual_mesh_path(), force="mesh")
        T = sc.object_pose(i)
        local = (pts[mask] - T[:3, 3]) @ T[:3, :3]
        _, dist, _ = trimesh.proximity.closest_point(meshes[spec.name], local[::7])
        assert dist.max() < 0.002, (spec.name, dist.max())
        checked += len(dist)
    assert checked > 100


def test_gl_depth_matches_ray_cast_where_available():
    from lgp_binpick.sim.camera import gl_available

    if not gl_available():
        pytest.skip("no OpenGL context on this machine (MUJOCO_GL)")
    p = load_problem("centred", seed=0)
    sc = scene_from_problem(p)
    a = depth_image(sc, "raycast").depth
    b = depth_image(sc, "gl", rgb=True)
    both = np.isfinite(a) & np.isfinite(b.depth)
    assert both.mean() > 0.95
    assert np.median(np.abs(a[both] - b.depth[both])) < 1e-3
    assert b.rgb.shape == (*a.shape, 3)


# ------------------------------------------------------------------------------------ commands, example


def test_render_command_writes_png(tmp_path, capsys):
    import json

    from lgp_binpick.cli import main

    out = tmp_path / "scene.png"
    assert (
        main(
            [
                "render",
                "--cell",
                "panda_dual",
                "--problem",
                "centred",
                "--seed",
                "1",
                "--method",
                "raycast",
                "--width",
                "160",
                "--height",
                "120",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    info = json.loads(capsys.readouterr().out)
    assert info["objects"] == 10 and info["settled"] == "settled"
    import imageio.v3 as iio

    img = iio.imread(out)
    assert img.shape == (120, 160, 3) and img.std() > 10


def test_bench_sim_output_contract(capsys):
    import json

    from lgp_binpick.cli import main

    assert (
        main(["bench", "sim", "--cell", "panda_dual", "--problem", "centred", "--seconds", "0.2", "--json"])
        == 0
    )
    res = json.loads(capsys.readouterr().out)
    assert res["cell"] == "panda_dual" and res["objects"] == 10
    assert res["realtime_factor"] > 0 and res["steps_per_s"] > 0
    assert (
        abs(res["steps_per_s"] * res["timestep_s"] - res["realtime_factor"]) < 0.02 * res["realtime_factor"]
    )


@pytest.mark.parametrize("kind", sorted(STANDINS))
def test_a_principal_axis_grasp_from_the_depth_image_lifts_each_standin(dual, kind):
    """``segment_grasps`` on the MuJoCo camera's depth image of one settled stand-in: its first grasp closes
    across the object's long axis (the simulator's pose: each stand-in's x axis), and arm 0 picks the object
    with it and sets it down in its zone (the simulator's verdict)."""
    import math

    from lgp_binpick.perception.postprocess import GripperShape, surface_points
    from lgp_binpick.perception.proposals import lowest_tcp, object_segments, segment_grasps

    p = single_object_problem(dual.spec, kind, dict(STANDINS), 0)
    ex = Executor.from_problem(p)
    img = depth_image(ex.scene)
    cell = dual.spec
    P = surface_points(img.depth, img.camera)
    shape = GripperShape(max_opening=cell.gripper.max_opening)
    gs = segment_grasps(P, object_segments(P, cell.table_top), img.camera, shape, cell.table_top,
                        lowest_tcp(cell.table_top, shape))
    assert gs, kind
    g = gs[0]
    axis = p.objects[0].T_world_object[:2, 0]
    closing = np.array([math.cos(g.yaw), math.sin(g.yaw)])
    assert abs(closing @ axis) / np.linalg.norm(axis) < math.sin(math.radians(5.0))
    r = simple_pick_round(dual, {0: g})
    assert r.success, r.reason
    assert ex.execute(r.plan).arms[0].success
