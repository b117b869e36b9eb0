"""The motion that puts lifted objects back (:mod:`lgp_binpick.motion.put_back`), against its definition:
reversal in time, braking on the planned path within the acceleration limits, and a put-back round that joins
the planned round without a jump in position or velocity and ends where the round began."""

from __future__ import annotations

import numpy as np
import pytest

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.motion.linear import min_jerk_segment
from lgp_binpick.motion.put_back import brake, put_back_plan, reverse
from lgp_binpick.types import (
    PICK_PHASES,
    PUT_BACK_PHASES,
    Grasp,
    JointAction,
    JointTrajectory,
    MotionSegment,
    RoundPlan,
)

AMAX = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
VMAX = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])


def _moving(seed: int) -> JointTrajectory:
    """A motion that starts at speed: the second half of a min-jerk segment between two random states."""
    rng = np.random.default_rng(seed)
    q0, q1 = rng.uniform(-1, 1, 7), rng.uniform(-1, 1, 7)
    full = min_jerk_segment(q0, q1, VMAX, AMAX, arms=(0,))
    k = len(full.t) // 2
    return JointTrajectory((0,), full.t[k:] - full.t[k], full.q[k:], full.qd[k:], full.qdd[k:])


@pytest.mark.parametrize("seed", range(4))
def test_reverse_runs_the_same_states_backwards(seed):
    tr = _moving(seed)
    r = reverse(tr)
    assert r.duration == pytest.approx(tr.duration)
    np.testing.assert_allclose(r.q[0], tr.q[-1])
    np.testing.assert_allclose(r.q[-1], tr.q[0])
    for t in np.linspace(0, tr.duration, 7):  # the state at t backwards is the state at T - t, velocity negated
        q, qd = r.sample(t)
        q2, qd2 = tr.sample(tr.duration - t)
        np.testing.assert_allclose(q, q2, atol=1e-9)
        np.testing.assert_allclose(qd, -qd2, atol=1e-9)
    np.testing.assert_allclose(reverse(r).q, tr.q)


@pytest.mark.parametrize("seed", range(4))
def test_brake_starts_at_speed_stops_on_the_path_within_the_limits(seed):
    tr = _moving(seed)
    assert np.abs(tr.qd[0]).max() > 0.1  # it does start at speed
    b = brake(tr, AMAX)
    np.testing.assert_allclose(b.q[0], tr.q[0], atol=1e-12)
    np.testing.assert_allclose(b.qd[0], tr.qd[0], atol=1e-9)
    np.testing.assert_array_equal(b.qd[-1], 0.0)
    # every state lies on the planned path: the nearest of the planned motion's densely sampled states
    dense = tr.sample(np.linspace(0, tr.duration, 4001))[0]
    assert max(np.abs(dense - q).sum(1).min() for q in b.q) < 2e-3
    # it stops before the planned motion ends, and within its limits (finite differences of its positions)
    assert b.duration <= 2 * tr.duration + 1e-9
    dt = np.diff(b.t)
    v = np.diff(b.q, axis=0) / dt[:, None]
    a = np.diff(v, axis=0) / dt[1:, None]
    assert np.all(np.abs(a) <= AMAX * 1.05)
    np.testing.assert_allclose(v, 0.5 * (b.qd[1:] + b.qd[:-1]), atol=0.02)


def _round() -> RoundPlan:
    """A simultaneous round of arm 0 through the seven pick phases, through random via-states at speed."""
    rng = np.random.default_rng(7)
    states = [rng.uniform(-1, 1, 7) for _ in range(4)]
    grasp_q = states[2]
    segs = []
    motions = {"approach": (states[0], states[1]), "descend": (states[1], grasp_q), "retreat": (states[3], states[3])}
    lift = min_jerk_segment(grasp_q, states[3], VMAX, AMAX, arms=(0,))
    k = len(lift.t) // 2  # a lift that ends at speed, as the round optimiser's does
    for name in PICK_PHASES:
        if name in ("grasp", "place"):
            tr = JointTrajectory.hold(grasp_q if name == "grasp" else states[3], 0.2, (0,))
        elif name == "lift":
            tr = JointTrajectory((0,), lift.t[: k + 1], lift.q[: k + 1], lift.qd[: k + 1], lift.qdd[: k + 1])
        elif name == "transfer":
            tr = JointTrajectory((0,), lift.t[k:] - lift.t[k], lift.q[k:], lift.qd[k:], lift.qdd[k:])
        else:
            tr = min_jerk_segment(*motions[name], VMAX, AMAX, arms=(0,))
        grip = {"approach": (0.06,), "grasp": (0.0,), "place": (0.08,)}.get(name, ())
        segs.append(MotionSegment(name, tr, grip))
    g = Grasp(np.array([0.4, 0.0, 0.02]), 0.0, 0.03)
    return RoundPlan(JointAction((g,)), tuple(segs))


def test_put_back_plan_joins_the_round_and_ends_where_it_began():
    plan = _round()
    rest = put_back_plan(plan, AMAX)
    assert tuple(s.phase for s in rest.segments) == PUT_BACK_PHASES
    lift = plan.segments[PICK_PHASES.index("lift")].trajectory
    # no jump where it takes over from the lift, nor between its own segments
    np.testing.assert_allclose(rest.segments[0].trajectory.q[0], lift.q[-1], atol=1e-12)
    np.testing.assert_allclose(rest.segments[0].trajectory.qd[0], lift.qd[-1], atol=1e-9)
    for a, b in zip(rest.segments, rest.segments[1:], strict=False):
        np.testing.assert_allclose(b.trajectory.q[0], a.trajectory.q[-1], atol=1e-9)
        np.testing.assert_allclose(b.trajectory.qd[0], a.trajectory.qd[-1], atol=1e-6)
    by = {s.phase: s for s in rest.segments}
    grasp_q = plan.segments[PICK_PHASES.index("grasp")].trajectory.q[-1]
    np.testing.assert_allclose(by["put_back_release"].trajectory.q, np.stack([grasp_q, grasp_q]))
    assert by["put_back_release"].gripper == plan.segments[0].gripper  # opened to the approach's opening
    np.testing.assert_allclose(rest.segments[-1].trajectory.q[-1], plan.segments[0].trajectory.q[0], atol=1e-12)
    np.testing.assert_array_equal(rest.segments[-1].trajectory.qd[-1], 0.0)


def test_put_back_plan_refuses_a_staggered_round():
    plan = _round()
    renamed = RoundPlan(plan.action, tuple(MotionSegment(f"{s.phase}+approach", s.trajectory, s.gripper)
                                          for s in plan.segments))
    with pytest.raises(InvalidInputError, match="simultaneous round"):
        put_back_plan(renamed, AMAX)
    with pytest.raises(InvalidInputError, match="acceleration limits"):
        put_back_plan(plan, AMAX[:3])
