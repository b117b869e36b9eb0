"""The round NLP over steps (staggered rounds) against independent truths: limits, waypoints, the vertical
descend and lift and the arms' rest outside their phases, all checked on the sampled motion outside CasADi
(Pinocchio forward kinematics); a delay of 0 is today's simultaneous program."""

from __future__ import annotations

import numpy as np
import pytest

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.motion.round_optimizer import MOVING_PHASES, RoundOptimizer, RoundSchedule, RoundWaypoints
from lgp_binpick.motion.round_planner import round_waypoints
from lgp_binpick.sim.simple_plan import simple_pick_round
from lgp_binpick.types import PICK_PHASES, Grasp

#: two-arm grasp pairs in the dual cell's bin (apart, and close together)
PAIRS = [(([0.40, -0.08, 0.04], 0.3), ([0.52, 0.08, 0.04], 0.0)),
         (([0.44, -0.03, 0.05], -0.6), ([0.47, 0.05, 0.04], 1.2))]


@pytest.fixture(scope="module")
def opt(dual):
    return RoundOptimizer(dual)


def _waypoints(dual, pair, park=False) -> RoundWaypoints:
    grasps = {k: Grasp(p, yaw, 0.04) for k, (p, yaw) in enumerate(pair)}
    r = simple_pick_round(dual, grasps)
    assert r.success, r.reason
    return round_waypoints(r.plan, park=park)


def _timeline(opt, res):
    """Every step's (start time [s], trajectory or None for a hold, duration [s]) of a result."""
    sch = res.schedule
    moving = dict(zip(sch.moving_steps, res.trajectories, strict=True))
    out, t = [], 0.0
    for s in range(sch.n_steps):
        tr = moving.get(s)
        d = tr.duration if tr is not None else opt.hold_time(sch, s)
        out.append((t, tr, d))
        t += d
    return out


@pytest.mark.parametrize("pair", PAIRS)
@pytest.mark.parametrize("delays", [(0, 5), (4, 0)])
def test_a_staggered_round_holds_limits_waypoints_and_rest_densely(dual, opt, pair, delays):
    """Checked on the sampled motion, outside CasADi: joint position, velocity and acceleration limits at each
    arm's phase scale; position and velocity continuous from step to step; each arm at its waypoints at the
    ends of its phases and at rest where the gripper acts; still at its start before its phases, at the grasp
    and the drop while it holds as the other arm moves, at its end after them; the vertical descend and lift
    and the grasp pose at the grasp instant (Pinocchio FK); a step shared with a hold lasts the hold."""
    wps = _waypoints(dual, pair)
    sch = RoundSchedule(delays)
    res = opt.optimize(wps, schedule=sch)
    assert res.success, res.violated
    assert res.schedule == sch and len(res.trajectories) == len(sch.moving_steps)
    idx = dual.arm_indices(wps.arms)
    vmax, amax = dual.velocity_limit[idx], dual.acceleration_limit[idx]
    steps = _timeline(opt, res)
    prev = None
    for s, (_, tr, d) in enumerate(steps):
        if tr is None:
            continue
        assert d >= opt.hold_time(sch, s) - 1e-9
        scale = np.repeat([opt.phase_scale(p) if p in MOVING_PHASES else 1.0 for p in sch.phases(s)], 7)
        q, qd = tr.sample(np.arange(0.0, tr.duration, 0.002))
        assert np.all(q >= dual.lower[idx] - 1e-9) and np.all(q <= dual.upper[idx] + 1e-9), s
        assert np.all(np.abs(qd) <= scale * vmax * (1 + 1e-6) + 1e-9), s
        acc = np.diff(tr.qd, axis=0) / np.diff(tr.t)[:, None]
        assert np.all(np.abs(acc) <= scale * amax * (1 + 1e-5) + 1e-9), s
        if prev is not None:  # hold steps between moving ones: every arm at rest there
            assert np.allclose(prev.q[-1], tr.q[0], atol=1e-9) and np.allclose(prev.qd[-1], tr.qd[0], atol=1e-9), s
        prev = tr
    for j, k in enumerate(wps.arms):
        c = slice(7 * j, 7 * j + 7)
        S = wps.states(j)
        for s, (_, tr, _) in enumerate(steps):
            if tr is None:
                continue
            i = s - sch.delays[j]
            phase = PICK_PHASES[i] if 0 <= i < len(PICK_PHASES) else ""
            if phase in MOVING_PHASES:
                # the phase's ends are the arm's states; where the gripper acts (or the round ends) at rest
                assert np.allclose(tr.q[0, c], S[i], atol=1e-6) and np.allclose(tr.q[-1, c], S[i + 1], atol=1e-6)
                if phase in ("descend", "transfer", "retreat"):
                    assert np.allclose(tr.qd[-1, c], 0.0, atol=1e-6), (k, phase)
                if phase == "approach":
                    assert np.allclose(tr.qd[0, c], 0.0, atol=1e-6)
            else:
                # still: before (its start), holding (grasp or drop), after (its end)
                still = S[0] if i < 0 else S[-1] if i >= len(PICK_PHASES) else S[i]
                assert np.allclose(tr.q[:, c], still, atol=1e-6), (k, s, phase or "waiting")
                assert np.allclose(tr.qd[:, c], 0.0, atol=1e-6), (k, s, phase or "waiting")
        T_ik = dual.tcp_pose(dual.compose(wps.grasp[c], [k]), k)
        descend = dict(zip(sch.moving_steps, res.trajectories, strict=True))[sch.step_of(j, "descend")]
        T_g = dual.tcp_pose(dual.compose(descend.q[-1, c], [k]), k)
        assert np.linalg.norm(T_g.translation - T_ik.translation) < 1e-3
        for phase in ("descend", "lift"):
            tr = dict(zip(sch.moving_steps, res.trajectories, strict=True))[sch.step_of(j, phase)]
            q, _ = tr.sample(np.arange(0.0, tr.duration, 0.002))
            dev = max(np.linalg.norm(dual.tcp_pose(dual.compose(x[c], [k]), k).translation[:2] - T_ik.translation[:2])
                      for x in q)
            assert dev < opt.config.vertical_tolerance + 1.5e-3, (k, phase, dev)


@pytest.mark.parametrize("pair", PAIRS)
def test_a_delay_of_zero_is_the_simultaneous_round(dual, opt, pair):
    """Equal delays are the simultaneous schedule: the same program and the same round (within 1e-6 s) as
    ``optimize`` without a schedule; two waves take longer than one, and less than the two arms' rounds one
    after the other (the second wave approaches while the first places and returns)."""
    wps = _waypoints(dual, pair)
    simultaneous = opt.optimize(wps)
    for delays in ((0, 0), (3, 3)):
        res = opt.optimize(wps, schedule=RoundSchedule(delays))
        assert res.success and opt.program(wps.arms, RoundSchedule(delays)) is opt.program(wps.arms)
        assert abs(res.duration - simultaneous.duration) < 1e-6
        assert np.allclose(res.durations, simultaneous.durations, atol=1e-6)
    waves = opt.optimize(wps, schedule=RoundSchedule((0, 5)))
    alone = [opt.optimize(RoundWaypoints((k,), *[getattr(wps, n)[7 * j:7 * j + 7] for n in
                                                  ("start", "pregrasp", "grasp", "lift", "drop", "end")]))
             for j, k in enumerate(wps.arms)]
    assert waves.success and all(a.success for a in alone)
    assert simultaneous.duration < waves.duration < sum(a.duration for a in alone)


def test_rest_steps_stop_every_arm_at_the_steps_ends(dual, opt):
    """``rest_steps`` (a step whose linear motion the planner keeps) stops both arms at both ends of that step,
    and the round gets slower than passing through at speed."""
    wps = _waypoints(dual, PAIRS[0])
    sch = RoundSchedule((0, 5))
    free = opt.optimize(wps, schedule=sch)
    t = sch.step_of(1, "lift")  # wave 2's lift: wave 1 is home by then
    stop = opt.optimize(wps, schedule=sch, rest_steps=(t,))
    assert stop.success and free.success
    tr = dict(zip(sch.moving_steps, stop.trajectories, strict=True))[t]
    assert np.allclose(tr.qd[0], 0.0, atol=1e-9) and np.allclose(tr.qd[-1], 0.0, atol=1e-9)
    assert stop.duration > free.duration
    with pytest.raises(InvalidInputError, match="rest steps"):
        opt.optimize(wps, schedule=sch, rest_steps=(sch.n_steps,))


def test_bad_schedules_are_refused(dual, opt):
    wps = _waypoints(dual, PAIRS[0])
    with pytest.raises(InvalidInputError, match="delays"):
        RoundSchedule((0, -1))
    with pytest.raises(InvalidInputError, match="delays"):
        RoundSchedule(())
    with pytest.raises(InvalidInputError, match="2 active arms"):
        opt.optimize(wps, schedule=RoundSchedule((0, 5, 5)))


def test_schedule_steps_are_the_linear_plans():
    """Step names join the arms' phases as the linear staggered plan names its segments; hold-only steps
    are the ones no arm moves in."""
    sch = RoundSchedule((0, 5))
    assert sch.n_steps == 12
    assert [sch.name(t) for t in range(sch.n_steps)] == [
        "approach", "descend", "grasp", "lift", "transfer", "place+approach", "retreat+descend", "grasp", "lift",
        "transfer", "place", "retreat"]
    assert [t for t in range(12) if not sch.moving(t)] == [2, 7, 10]
    assert RoundSchedule((5, 5)).delays == (0, 0) and not RoundSchedule((5, 5)).staggered


def test_waves_in_any_arm_order_share_one_program(dual, opt):
    """``(5, 0)`` is the program of ``(0, 5)`` with the arms swapped: the same round (within 1e-6 s) as the
    swapped waypoints in ``(0, 5)``, each arm's columns where the caller put them."""
    wps = _waypoints(dual, PAIRS[1])
    swapped = RoundWaypoints(wps.arms[::-1], *[np.concatenate([getattr(wps, n)[7:], getattr(wps, n)[:7]])
                                               for n in ("start", "pregrasp", "grasp", "lift", "drop", "end")])
    b = opt.optimize(swapped, schedule=RoundSchedule((0, 5)))
    a = opt.optimize(wps, schedule=RoundSchedule((5, 0)))
    assert a.success and b.success and a.timings_ms["build"] == 0.0
    assert opt.program(wps.arms, RoundSchedule((5, 0))) is opt.program(wps.arms, RoundSchedule((0, 5)))
    assert abs(a.duration - b.duration) < 1e-6 and a.arms == wps.arms and a.schedule.delays == (5, 0)
    for x, y in zip(a.trajectories, b.trajectories, strict=True):
        assert np.allclose(x.q[:, :7], y.q[:, 7:], atol=1e-9) and np.allclose(x.q[:, 7:], y.q[:, :7], atol=1e-9)
