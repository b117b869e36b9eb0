"""Putting the lifted objects back down: the rest of a pick round that undoes its lift.

A round that finds, when its lift ends, that an arm lifted more than its own object (another object riding on
it, or pinched under it between the pads; ``PipelineConfig.execution.lift_check``) replaces the rest of its plan
with :func:`put_back_plan`: every arm of the round brakes along its planned transfer, goes back along the path it
came (the transfer's start, the lift, down to the grasp), opens its gripper to the approach's opening, and
leaves along its descent and approach, reversed, to the state the round started from. Every part of that motion
is a part of the plan the round was checked with, run backwards in time (the arms in the same composite
configurations in reverse order), so nothing new has to be checked against the arms, the bin or the table; the
braking follows the planned transfer path and slows it to rest (:func:`brake`).

Velocities are continuous where the new motion joins the old (the lift ends at speed, 2-3 rad/s on
``panda_tri``): the brake starts with the transfer's first velocity, the reversed motions start and end where
their forward motions ended and started, with negated velocities.
"""

from __future__ import annotations

import numpy as np

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.types import PICK_PHASES, PUT_BACK_PHASES, JointTrajectory, MotionSegment, RoundPlan


def reverse(traj: JointTrajectory) -> JointTrajectory:
    """``traj`` run backwards in time: the same states in reverse order, velocities negated (accelerations
    unchanged), starting at ``traj``'s end."""
    t = traj.t[-1] - traj.t[::-1]
    return JointTrajectory(traj.arms, t, traj.q[::-1].copy(), -traj.qd[::-1], traj.qdd[::-1].copy())


def brake(traj: JointTrajectory, acceleration_limit: np.ndarray, share: float = 0.5,
          dt: float = 0.01) -> JointTrajectory:
    """A motion that starts as ``traj`` does (its first position and velocity) and comes to rest on its path.

    The path time runs as ``tau(t) = t - t^2 / (2 T)``: the speed along the path falls linearly from ``traj``'s
    to zero in ``T``, chosen so that this slowing alone needs at most ``share`` of ``acceleration_limit`` in
    every joint (the path's own acceleration adds at most the rest, scaled down by the slowing); the motion
    stops at path time ``T / 2``, at most ``traj``'s end (where ``traj`` does not allow that stop, ``T`` is
    shortened to reach its end).

    Args:
        traj: the planned motion to brake along (it starts at speed).
        acceleration_limit: per joint of ``traj`` [rad/s^2].
        share: the part of the limit the slowing may take, in (0, 1].
        dt: sample spacing of the result [s].
    """
    amax = np.asarray(acceleration_limit, float)
    if amax.shape != (traj.dof,) or not np.all(amax > 0) or not 0 < share <= 1:
        raise InvalidInputError(f"brake needs {traj.dof} positive acceleration limits and a share in (0, 1], "
                                f"got shape {amax.shape} and share {share}")
    v0 = np.abs(traj.qd[0])
    T = float(np.max(v0 / (share * amax)))
    T = min(max(T, 2 * dt), 2 * traj.duration)
    n = max(2, int(np.ceil(T / dt)) + 1)
    t = np.linspace(0.0, T, n)
    tau = t - t**2 / (2 * T)
    q, qp = traj.sample(tau)
    qd = qp * (1 - t / T)[:, None]  # exactly 0 at t = T
    qdd = np.gradient(qd, t, axis=0)
    return JointTrajectory(traj.arms, t, q, qd, qdd)


def put_back_plan(plan: RoundPlan, acceleration_limit: np.ndarray, release_time: float = 0.3) -> RoundPlan:
    """The rest of ``plan`` from its transfer on, replaced by the motion that puts every arm's object back
    where it was grasped and returns the arms to the round's start (see the module's text).

    Args:
        plan: a simultaneous pick round whose segments are :data:`~lgp_binpick.types.PICK_PHASES`, in order.
        acceleration_limit: per joint of the round's arms [rad/s^2].
        release_time: how long the arms hold at the grasp while their grippers open [s].

    Raises:
        InvalidInputError: a plan of other phases (a staggered round), or limits of the wrong size.
    """
    phases = tuple(s.phase for s in plan.segments)
    if phases != PICK_PHASES or plan.delays:
        raise InvalidInputError(f"put_back_plan needs a simultaneous round of the phases {PICK_PHASES}, "
                                f"got {phases} with delays {plan.delays}")
    seg = dict(zip(phases, plan.segments, strict=True))
    arms = seg["transfer"].trajectory.arms
    stop = brake(seg["transfer"].trajectory, acceleration_limit)
    opening = seg["approach"].gripper or (None,) * len(arms)
    motions = (stop, reverse(stop), reverse(seg["lift"].trajectory),
               JointTrajectory.hold(seg["grasp"].trajectory.q[-1], release_time, arms),
               reverse(seg["descend"].trajectory), reverse(seg["approach"].trajectory))
    grippers = ((), (), (), tuple(opening), (), ())
    segments = tuple(MotionSegment(name, m, g) for name, m, g in zip(PUT_BACK_PHASES, motions, grippers, strict=True))
    return RoundPlan(plan.action, segments, delays=())
