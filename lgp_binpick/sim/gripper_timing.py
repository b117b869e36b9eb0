"""How long the MuJoCo gripper takes to close on an object and to let it go, and how fast a held object can
be carried: the measurements behind the round optimiser's hold times and carry limits.

:func:`measure_grip` settles one object of a kind in the bin (:func:`~lgp_binpick.sim.settle.single_object_problem`),
brings arm 0 down to its top-down grasp (:func:`~lgp_binpick.sim.simple_plan.simple_pick_round`, half the
limits) and then, stepping the physics itself:

* **close**: commands the fingers shut, holds the arm still for ``close_hold`` [s] (at least until both
  fingers touch the object) and records ``close_contact_s``, the time [s] from the command until both
  fingers touch the object (the pads' gap then swings by a few millimetres for about a second, the soft
  contacts and the force-limited squeeze settling; the lift starts during that swing);
* **carry**: lifts and transfers the object to the drop zone at ``carry_scale`` times the joint limits
  (each move time-optimal along the straight joint path, TOPPRA: the accelerations at the scaled limits, as
  the round optimiser's motions; the executor's tracking) and records whether it is still between both
  fingers (``held``) and how far it slid in the hand [m] (``slip``: the largest displacement of the object
  relative to the TCP during the carry);
* **open**: commands the fingers open at rest over the drop zone (the executor's ramped opening) and records
  ``open_release_s``, the time until the object touches neither finger, and whether it comes to rest in
  the drop zone (``delivered``, judged as the executor judges a pick).

:func:`grip_survey` runs it over kinds and seeds. The results are physics outcomes of the simulator: the
loop's hold times (``RoundOptimizerConfig.close_hold``, ``open_hold``) are documented against them
(docs/loop.md, "Hold times and carry limits measured").
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.types import JointPath, JointTrajectory


@dataclass(frozen=True)
class GripTiming:
    """One measured grasp (:func:`measure_grip`).

    Attributes:
        kind, seed: the object and the settling seed.
        carry_scale: fraction of the joint limits of the carry [-].
        close_hold: the arm's still time after the close command, before the lift [s].
        close_contact_s: close command to both fingers touching the object [s] (inf: never).
        held: the object was between both fingers at the end of the carry.
        slip: largest displacement of the object relative to the TCP during the carry [m].
        open_release_s: open command to the object touching neither finger [s] (inf: never; nan: not held).
        delivered: the released object came to rest in the arm's drop zone, out of the fingers
            (``ExecutorConfig.settle_time`` after the release), as the executor judges a pick.
    """

    kind: str
    seed: int
    carry_scale: float
    close_hold: float
    close_contact_s: float
    held: bool
    slip: float
    open_release_s: float
    delivered: bool = False


def _gap(ex, arm: int) -> float:
    return float(ex.scene.gripper_opening(arm))


def measure_grip(workcell, kind: str, library, seed: int, carry_scale: float = 1.0, close_hold: float = 0.4,
                 cap: float = 1.5) -> GripTiming:
    """Measure one grasp of an object of ``kind`` (module docstring) with arm 0.

    Args:
        workcell: the cell (arm 0 picks).
        kind, library: the object kind and its library (e.g. :data:`~lgp_binpick.objects.STANDINS`).
        seed: the settling seed (pose of the object).
        carry_scale: fraction of the joint velocity and acceleration limits in the lift and transfer, in (0, 1].
        close_hold: time the arm holds still after the close command before it lifts [s] (extended to the
            fingers' contact with the object, up to ``cap``).
        cap: longest time waited for a contact or a release [s].

    Raises:
        InvalidInputError: ``carry_scale`` not in (0, 1], or no grasp of the object fits the hand.
    """
    from lgp_binpick.motion.retime import RetimeConfig, retime
    from lgp_binpick.sim.executor import Executor, _Recorder
    from lgp_binpick.sim.settle import single_object_problem
    from lgp_binpick.sim.simple_plan import choose_grasp, simple_pick_round

    if not (np.isfinite(close_hold) and close_hold >= 0.0):
        raise InvalidInputError(f"close_hold must be a duration >= 0 [s], got {close_hold}")
    if not (np.isfinite(carry_scale) and 0.0 < carry_scale <= 1.0):
        raise InvalidInputError(f"carry_scale must be a fraction of the joint limits in (0, 1], got {carry_scale}")
    p = single_object_problem(workcell.spec, kind, library, seed)
    ex = Executor.from_problem(p)
    chosen = choose_grasp(ex.scene, p.grasps())
    if chosen is None:
        raise InvalidInputError(f"{kind} (seed {seed}): no grasp fits the hand")
    g, w = chosen
    r = simple_pick_round(workcell, {0: g}, widths={0: w})
    if not r.success:
        raise InvalidInputError(f"{kind} (seed {seed}): no pick round ({r.reason})")
    seg = {s.phase: s for s in r.plan.segments}
    sc = ex.scene
    dt = sc.model.opt.timestep
    ex._begin(False)
    rec = _Recorder(ex, (0,), {0: 0})
    oid = sc.objects[0].id

    def run(traj, phase):
        rec.phase = phase
        ex._track(traj, rec)

    ex.command_gripper(0, seg["approach"].gripper[0])
    run(seg["approach"].trajectory, "approach")
    run(seg["descend"].trajectory, "descend")
    # close at rest, and hold still for close_hold
    ex.command_gripper(0, 0.0)
    contact, n_hold = np.inf, int(round(close_hold / dt))
    for i in range(max(n_hold, int(round(cap / dt)))):
        ex._step_once(rec)
        left, right = ex._finger_objects(0)
        if contact == np.inf and oid in left and oid in right:
            contact = (i + 1) * dt
        if i + 1 >= n_hold and contact < np.inf:
            break
    # carry at carry_scale (rest-to-rest min-jerk lift and transfer from the plan's waypoints)
    q_g, q_l, q_d = seg["lift"].trajectory.q[0], seg["lift"].trajectory.q[-1], seg["transfer"].trajectory.q[-1]
    slip = 0.0

    def rel():
        T_tcp = sc.tcp_pose(0)
        return np.linalg.inv(T_tcp)[:3, :3] @ (sc.object_pose(0)[:3, 3] - T_tcp[:3, 3])

    p0 = rel()
    for phase, a, b in (("lift", q_g, q_l), ("transfer", q_l, q_d)):
        # time-optimal along the straight joint path at carry_scale (the NLP's motions use the limits as fully)
        rt = retime(workcell, JointPath((0,), np.vstack([a, b])),
                    config=RetimeConfig(limit_scale=carry_scale, check_collisions=False))
        traj = rt.trajectory
        rec.phase = phase
        # tracked in pieces of 50 ms, the object's place in the hand read after each
        ts = np.append(np.arange(0.0, traj.duration, 0.05), traj.duration)
        for t0, t1 in zip(ts[:-1], ts[1:], strict=True):
            tt = np.linspace(t0, t1, max(2, int(np.ceil((t1 - t0) / 0.002)) + 1))
            q, qd = traj.sample(tt)
            qdd = np.gradient(qd, tt, axis=0)
            ex._track(JointTrajectory((0,), tt - t0, q, qd, qdd), rec)
            slip = max(slip, float(np.linalg.norm(rel() - p0)))
    left, right = ex._finger_objects(0)
    held = oid in left and oid in right
    release = np.nan
    if held:
        ex.command_gripper(0, workcell.spec.gripper.max_opening)
        t = 0.0
        release = np.inf
        while t < cap:
            ex._step_once(rec)
            t += dt
            left, right = ex._finger_objects(0)
            if oid not in left and oid not in right:
                release = t
                break
    # where the object comes to rest (the executor's settle after a round)
    for _ in range(int(round(ex.config.settle_time / dt))):
        ex._step_once(rec)
    delivered = bool(held and ex._in_zone(0, oid) and oid not in ex._touching_fingers(0))
    ex._end()
    return GripTiming(kind, int(seed), float(carry_scale), float(close_hold), float(contact), bool(held), slip,
                      float(release), delivered)


def grip_survey(workcell, kinds: Sequence[str], library, seeds: Sequence[int],
                carry_scales: Sequence[float] = (1.0,), close_holds: Sequence[float] = (0.4,)) -> list[GripTiming]:
    """:func:`measure_grip` for every kind, seed, carry scale and close hold (a seed whose object no grasp
    fits is skipped for that kind)."""
    out = []
    for kind in kinds:
        for seed in seeds:
            for s in carry_scales:
                for h in close_holds:
                    try:
                        out.append(measure_grip(workcell, kind, library, seed, s, h))
                    except InvalidInputError:
                        break
    return out
