"""The round optimiser against independent truths: TOPPRA's time-optimal duration, dense limit and constraint
checks outside CasADi (Pinocchio forward kinematics), the grasp pose, real solver failures, bad limits."""

from __future__ import annotations

import numpy as np
import pytest

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.motion.retime import RetimeConfig, retime
from lgp_binpick.motion.round_optimizer import (
    COLLISION_PHASES,
    MOVING_PHASES,
    RoundOptimizer,
    RoundOptimizerConfig,
    RoundStatus,
    RoundWaypoints,
)
from lgp_binpick.motion.round_planner import round_waypoints
from lgp_binpick.sim.simple_plan import simple_pick_round
from lgp_binpick.types import Grasp, JointPath

#: two-arm grasp pairs in the dual cell's bin (apart, and close together)
PAIRS = [(([0.40, -0.08, 0.04], 0.3), ([0.52, 0.08, 0.04], 0.0)),
         (([0.44, -0.03, 0.05], -0.6), ([0.47, 0.05, 0.04], 1.2))]


@pytest.fixture(scope="module")
def opt(dual):
    return RoundOptimizer(dual)


@pytest.fixture(scope="module")
def opt_col(dual):
    """The optimiser with its collision rows (opt-in)."""
    return RoundOptimizer(dual, RoundOptimizerConfig(collisions=True))


def _round(dual, pair):
    grasps = {k: Grasp(p, yaw, 0.04) for k, (p, yaw) in enumerate(pair)}
    r = simple_pick_round(dual, grasps)
    assert r.success, r.reason
    return r.plan, grasps


def test_one_arm_one_phase_round_reaches_the_toppra_time(dual, opt, rng):
    """A round whose only motion is one rest-to-rest move takes TOPPRA's time-optimal duration within 5 %."""
    for _ in range(3):
        # inside the program's position bounds (the limits less ``position_margin``)
        lo, hi = dual.lower[:7] + 0.01, dual.upper[:7] - 0.01
        qa = np.clip(dual.random_configuration(rng, [0]), lo, hi)
        qb = np.clip(qa + rng.uniform(-0.8, 0.8, 7), lo, hi)
        res = opt.optimize(RoundWaypoints((0,), qa, qa, qa, qa, qa, qb))
        assert res.success, res.violated
        ref = retime(dual, JointPath((0,), np.vstack([qa, qb])), config=RetimeConfig(check_collisions=False))
        assert ref.success
        assert abs(res.durations[-1] / ref.duration - 1.0) < 0.05
        # the other phases do not move: each at the shortest duration
        assert np.allclose(res.durations[:-1], opt.config.min_phase, atol=1e-4)


@pytest.mark.parametrize("pair", PAIRS)
def test_optimised_round_holds_limits_and_constraints_densely(dual, opt, pair):
    """Checked at 2 ms outside CasADi: joint position, velocity and acceleration limits, continuity of position
    and velocity across phases, rest at the grasp, the drop and the end, the waypoints, the vertical descend and
    lift (Pinocchio FK), the grasp pose at the grasp instant (< 1 mm), and faster than the half-speed plan."""
    plan, grasps = _round(dual, pair)
    wps = round_waypoints(plan)
    res = opt.optimize(wps)
    assert res.success and res.status is RoundStatus.SUCCESS, res.violated
    assert res.duration < plan.duration
    idx = dual.arm_indices(wps.arms)
    vmax, amax = dual.velocity_limit[idx], dual.acceleration_limit[idx]
    trajs = dict(zip(MOVING_PHASES, res.trajectories, strict=True))
    for phase, tr in trajs.items():
        ts = np.arange(0.0, tr.duration, 0.002)
        q, qd = tr.sample(ts)
        assert np.all(q >= dual.lower[idx] - 1e-9) and np.all(q <= dual.upper[idx] + 1e-9), phase
        assert np.all(np.abs(qd) <= vmax * (1 + 1e-6)), phase
        # acceleration from the sampled velocities (finite differences of the executed motion)
        acc = np.diff(tr.qd, axis=0) / np.diff(tr.t)[:, None]
        assert np.all(np.abs(acc) <= amax * (1 + 1e-5)), phase
    order = list(MOVING_PHASES)
    for a, b in zip(order, order[1:], strict=False):
        assert np.allclose(trajs[a].q[-1], trajs[b].q[0], atol=1e-9)
        assert np.allclose(trajs[a].qd[-1], trajs[b].qd[0], atol=1e-9)
    for phase, end in (("descend", "grasp"), ("transfer", "drop"), ("retreat", "end")):
        assert np.allclose(trajs[phase].qd[-1], 0.0, atol=1e-6), phase
        assert np.allclose(trajs[phase].q[-1], getattr(wps, end), atol=1e-6), phase
    assert np.allclose(trajs["approach"].qd[0], 0.0, atol=1e-6)
    # via-points are passed at speed
    assert np.abs(trajs["approach"].qd[-1]).max() > 0.05 and np.abs(trajs["lift"].qd[-1]).max() > 0.05
    for j, k in enumerate(wps.arms):
        cols = slice(7 * j, 7 * j + 7)
        T_g = dual.tcp_pose(dual.compose(trajs["descend"].q[-1, cols], [k]), k)
        T_ik = dual.tcp_pose(dual.compose(wps.grasp[cols], [k]), k)
        assert np.linalg.norm(T_g.translation - T_ik.translation) < 1e-3
        # the grasp itself (the IK's target, raised off the table as simple_pick_round raises it)
        g = grasps[k]
        assert np.linalg.norm(T_g.translation[:2] - g.position[:2]) < 1e-3
        for phase in ("descend", "lift"):
            tr = trajs[phase]
            q, _ = tr.sample(np.arange(0.0, tr.duration, 0.002))
            dev = [np.linalg.norm(dual.tcp_pose(dual.compose(x[cols], [k]), k).translation[:2] - T_ik.translation[:2])
                   for x in q]
            # at the knots and midpoints within the tolerance; between them the TCP may leave it by a little
            # (measured: up to 1.05 mm more, at the end of the lift where the arm turns towards the drop)
            assert max(dev) < opt.config.vertical_tolerance + 1.5e-3, (phase, max(dev))


def test_the_program_is_built_once_per_arm_set(dual, opt):
    plan, _ = _round(dual, PAIRS[0])
    wps = round_waypoints(plan)
    opt.optimize(wps)
    res = opt.optimize(wps)
    assert res.timings_ms["build"] == 0.0 and res.success
    assert opt.program(wps.arms) is opt.program(list(wps.arms))


def test_max_iter_one_is_a_failed_result(dual):
    """A real IPOPT failure (one iteration) is a failed result with the solver status and a named constraint."""
    plan, _ = _round(dual, PAIRS[0])
    res = RoundOptimizer(dual, RoundOptimizerConfig(max_iter=1)).optimize(round_waypoints(plan))
    assert not res.success and res.status is RoundStatus.SOLVER_FAILED
    assert res.solver_status == "Maximum_Iterations_Exceeded"
    assert res.trajectories == ()
    assert res.violated[0].startswith("round/") and res.violated[1] > 0


def test_contradicting_limits_fail_naming_the_constraint(dual):
    """Phases capped at 50 ms cannot reach the waypoints: a failed result naming the violated constraint."""
    plan, _ = _round(dual, PAIRS[0])
    res = RoundOptimizer(dual, RoundOptimizerConfig(max_phase=0.05, min_phase=0.01)).optimize(round_waypoints(plan))
    assert not res.success
    name, v = res.violated
    assert v > 1e-3 and name.startswith("round/")
    assert any(p in name for p in MOVING_PHASES) or any(w in name for w in ("pregrasp", "grasp", "lift", "drop", "end"))


@pytest.mark.parametrize("field", ["velocity_scale", "acceleration_scale", "carry_scale", "grip_edge_scale",
                                   "drop_edge_scale"])
@pytest.mark.parametrize("value", [0.0, -0.5])
def test_zero_or_negative_limits_are_refused_naming_phase_and_constraint(field, value):
    with pytest.raises(InvalidInputError, match=rf"{field}.*(limit constraint).*phases"):
        RoundOptimizerConfig(**{field: value})


def test_a_gentle_final_deceleration_bounds_the_transfers_last_intervals(dual):
    """``drop_edge_scale`` 0.25 over the transfer's last 2 of 8 intervals: the motion's accelerations there (its
    own samples, outside CasADi) stay within a quarter of the limits (the transfer at the full limits), earlier
    in the transfer they reach the full limit, and the transfer takes longer than without it."""
    plan, _ = _round(dual, PAIRS[0])
    full = RoundOptimizerConfig(phase_scales=(1.0, 0.5, 1.0, 1.0, 1.0))
    gentle = RoundOptimizerConfig(phase_scales=(1.0, 0.5, 1.0, 1.0, 1.0), drop_edge_scale=0.25, drop_edge_intervals=2)
    res = {c: RoundOptimizer(dual, c).optimize(round_waypoints(plan)) for c in (full, gentle)}
    assert all(r.success for r in res.values())
    tr = res[gentle].trajectories[MOVING_PHASES.index("transfer")]
    amax = dual.acceleration_limit[dual.arm_indices((0, 1))]
    h = tr.duration / 8
    ts = np.linspace(0.0, tr.duration, 801)[1:-1]
    qdd = np.gradient(tr.sample(ts)[1], ts, axis=0)  # from the sampled velocities, not the program's variables
    late = (ts > tr.duration - 2 * h + 0.01) & (ts < tr.duration - 0.01)
    assert np.all(np.abs(qdd[late]) <= 0.25 * amax * 1.02 + 1e-6)
    assert np.max(np.abs(qdd[ts < tr.duration - 2 * h - 0.01]) / amax) > 0.9
    assert res[gentle].durations[3] > res[full].durations[3]
    with pytest.raises(InvalidInputError, match="drop_edge_intervals"):
        RoundOptimizerConfig(drop_edge_intervals=9)


def test_waypoints_of_the_wrong_size_are_refused():
    with pytest.raises(InvalidInputError, match="waypoint 'grasp'"):
        RoundWaypoints((0,), np.zeros(7), np.zeros(7), np.zeros(6), np.zeros(7), np.zeros(7), np.zeros(7))


def test_rest_at_a_via_point_stops_the_arms_there(dual, opt):
    """``rest=("pregrasp",)`` (a sampled approach spliced in by the loop) stops the arms at the pre-grasp; the
    round gets slower than passing it at speed, and the bad name is refused."""
    plan, _ = _round(dual, PAIRS[0])
    wps = round_waypoints(plan)
    free = opt.optimize(wps)
    stop = opt.optimize(wps, rest=("pregrasp",))
    assert stop.success and free.success
    approach, descend = stop.trajectories[0], stop.trajectories[1]
    assert np.allclose(approach.qd[-1], 0.0, atol=1e-9) and np.allclose(descend.qd[0], 0.0, atol=1e-9)
    assert stop.duration > free.duration
    with pytest.raises(InvalidInputError, match="rest waypoints"):
        opt.optimize(wps, rest=("home",))


def test_config_from_lists_is_hashable_and_checked():
    cfg = RoundOptimizerConfig(intervals=[8, 4, 4, 8, 8], phase_scales=[1, 0.5, 1, 1, 1])
    assert hash(cfg) == hash(RoundOptimizerConfig(intervals=(8, 4, 4, 8, 8), phase_scales=(1.0, 0.5, 1.0, 1.0, 1.0)))
    with pytest.raises(InvalidInputError, match="phase 'descend'"):
        RoundOptimizerConfig(phase_scales=(1, 0, 1, 1, 1))
    with pytest.raises(InvalidInputError, match="intervals"):
        RoundOptimizerConfig(intervals=(8, 0, 4, 8, 8))


def test_collision_rows_hold_outside_casadi_and_on_the_exact_meshes(dual, opt_col):
    """Two grasps 20 cm apart: the slots choose close sphere pairs (the rows are not vacuous); at the solution
    every gated pair's distance, from Pinocchio's sphere centres, keeps its demanded margin at every collision
    knot, and the phases with collision rows are collision-free on the exact meshes at 5 ms steps."""
    from lgp_binpick.motion.checkers import planning_checker
    from lgp_binpick.motion.spheres import fit_sphere_model

    opt = opt_col
    plan, _ = _round(dual, PAIRS[0])  # its straight segments are collision-free on the exact meshes
    wps = round_waypoints(plan, park=True)
    prog = opt.program(wps.arms)
    x0, _ = opt.rest_to_rest_guess(wps)
    knots0 = x0[:prog.knots * 14].reshape(prog.knots, 14)
    p = np.zeros(prog.p.shape[0])
    chosen = opt.select_slots(prog, p, wps.arms, knots0)
    assert sum(len(v) for k, v in chosen.items() if k[0] == "arms") > 0
    res = opt.optimize(wps)
    assert res.success, res.violated
    sm = fit_sphere_model(dual)
    margins = opt.demanded_margins(wps.arms, knots0)
    # the result's knots, sampled from its phases at the knot times (Pinocchio's sphere centres, not CasADi's)
    knots = []
    for tr, n in zip(res.trajectories, opt.config.intervals, strict=True):
        knots += list(tr.sample(np.linspace(0.0, tr.duration, n + 1))[0][:-1])
    knots.append(res.trajectories[-1].q[-1])
    knots = np.array(knots)
    C = np.array([sm.centers(dual, dual.compose(q, wps.arms)) for q in knots])
    pairs = sm.arm_arm_pairs(0, 1, opt.config.gate)
    pr = np.array(pairs)
    rad = np.array([s.radius for s in sm.spheres])
    D = np.linalg.norm(C[:, pr[:, 0]] - C[:, pr[:, 1]], axis=2) - rad[pr[:, 0]] - rad[pr[:, 1]]
    ck = opt.collision_knots()
    assert np.all(D[ck] >= margins["arms"][(0, 1)][ck] - 1e-4)
    assert res.sphere_gap >= -1e-4
    # the phases with collision rows are collision-free on the exact meshes at 5 ms steps
    chk = planning_checker(dual)
    for phase, tr in zip(MOVING_PHASES, res.trajectories, strict=True):
        if phase not in COLLISION_PHASES:
            continue
        for q in tr.sample(np.append(np.arange(0.0, tr.duration, 0.005), tr.duration))[0]:
            assert chk.is_valid(dual.compose(q, wps.arms)), phase


def test_a_parked_round_ends_at_the_drop_and_starts_anywhere(dual, opt):
    """With ``park`` the end waypoint is the drop configuration: the retreat does not move, the round is
    shorter than the one returning home; a round starting from that park pose solves too (the start is a
    parameter, the program the same)."""
    plan, _ = _round(dual, PAIRS[0])
    home, park = opt.optimize(round_waypoints(plan)), opt.optimize(round_waypoints(plan, park=True))
    assert home.success and park.success
    assert park.duration < home.duration - 0.2
    retreat = park.trajectories[-1]
    assert np.allclose(retreat.q, retreat.q[0], atol=1e-6)
    w = round_waypoints(plan, park=True)
    again = RoundWaypoints(w.arms, w.drop, w.pregrasp, w.grasp, w.lift, w.drop, w.drop)
    prog = opt.program(w.arms)
    res = opt.optimize(again)
    assert res.success and opt.program(w.arms) is prog and res.timings_ms["build"] == 0.0
    assert np.allclose(res.trajectories[0].q[0], w.drop, atol=1e-6)


def test_a_position_margin_override_moves_the_bounds_not_past_the_waypoints(dual, opt):
    """``optimize(position_margin=m)`` keeps every knot ``m`` inside the joint limits, except where a waypoint
    itself lies closer (the IK's, inside the limits), with the same program."""
    plan, _ = _round(dual, PAIRS[0])
    wps = round_waypoints(plan, park=True)
    opt.program(wps.arms)
    res = opt.optimize(wps, position_margin=0.05)
    assert res.success and res.timings_ms["build"] == 0.0
    idx = dual.arm_indices(wps.arms)
    W = wps.stacked().reshape(-1, 14)
    lo = np.minimum(dual.lower[idx] + 0.05, W.min(axis=0))
    hi = np.maximum(dual.upper[idx] - 0.05, W.max(axis=0))
    for tr, n in zip(res.trajectories, opt.config.intervals, strict=True):
        knots = tr.sample(np.linspace(0.0, tr.duration, n + 1))[0]
        assert np.all(knots >= lo - 1e-6) and np.all(knots <= hi + 1e-6)
