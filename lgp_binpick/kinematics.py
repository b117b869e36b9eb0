"""Inverse kinematics of TCP poses, grasp and pre-grasp configurations, reachability.

IK is damped least squares on SE(3) (the error is ``log6(T_tcp^-1 T_target)`` in the TCP frame, the
step ``dq = J^T (J J^T + lambda^2 I)^-1 e``), clamped to the joint limits, with random restarts. It works on
a 7-DOF model of one arm (the composite model reduced to that arm, so frame names and base placement are the
workcell's own). A parallel-jaw grasp is symmetric under a half turn about the approach axis, so
:func:`solve_grasp_ik` tries both yaws and keeps the solution closest to the seed.

An unreachable pose is a failed :class:`IKResult` carrying its residual, never an exception.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.transforms import matrix_to_se3, rot_z
from lgp_binpick.types import Grasp
from lgp_binpick.workcell import Workcell


@dataclass(frozen=True)
class IKConfig:
    """Settings of :func:`solve_ik`.

    Attributes:
        position_tol: TCP position tolerance [m].
        rotation_tol: TCP orientation tolerance [rad].
        max_iterations: per attempt.
        restarts: random restarts after the seeded attempt.
        damping: lambda of the damped least squares [-].
        max_step: largest joint step per iteration [rad].
        stall_after: give an attempt up after this many iterations once its error (position [m] plus
            rotation [rad]) fell by less than ``1 - stall_ratio`` over the last ``stall_window`` iterations:
            an attempt stuck at a joint limit or short of a pose out of reach; None: every attempt runs to
            ``max_iterations``. An attempt is a prefix of the plain one, so a success under the rule is the
            plain success to the bit; a converging attempt rarely stalls first (at 12, 5 and 0.9, on the
            3 763 IK solves of the task level of 50 four-arm rounds: 2 of the 3 267 successes given up, 30 %
            of the iterations saved; 1 of 2 174 on top-down poses over the bin from home).
        stall_window, stall_ratio: the rule's span [iterations] and ratio [-].
    """

    position_tol: float = 1e-5
    rotation_tol: float = 1e-4
    max_iterations: int = 100
    restarts: int = 8
    damping: float = 1e-3
    max_step: float = 0.4
    stall_after: int | None = None
    stall_window: int = 5
    stall_ratio: float = 0.9

    def __post_init__(self):
        if self.position_tol <= 0 or self.rotation_tol <= 0 or self.max_iterations < 1 or self.restarts < 0:
            raise InvalidInputError(f"invalid IK config {self}")
        if self.stall_window < 1 or not 0.0 < self.stall_ratio < 1.0 or (
                self.stall_after is not None and self.stall_after < self.stall_window):
            raise InvalidInputError(f"invalid IK stall rule in {self}: stall_window >= 1, 0 < stall_ratio < 1 "
                                    "and stall_after >= stall_window (or None)")


@dataclass(frozen=True)
class IKResult:
    """Result of an IK solve.

    Attributes:
        success: within tolerance and inside the joint limits.
        q: the arm's joint configuration (7,) [rad] (the best found, also on failure).
        position_error: [m]; rotation_error: [rad] of the best solution.
        iterations: total over all attempts.
        attempts: seeded attempt plus restarts used.
    """

    success: bool
    q: np.ndarray
    position_error: float
    rotation_error: float
    iterations: int
    attempts: int

    @property
    def residual(self) -> float:
        """Norm of the 6-D pose error (position [m] and rotation [rad] stacked)."""
        return float(np.hypot(self.position_error, self.rotation_error))


def arm_model(workcell: Workcell, arm: int) -> tuple[pin.Model, pin.Data, int]:
    """A 7-DOF Pinocchio model of one arm (the others locked at home), its data and its TCP frame id."""
    cache = workcell.__dict__.setdefault("_arm_models", {})
    if arm not in cache:
        a = workcell.arm(arm)
        others = [workcell.model.getJointId(n) for b in workcell.arms if b.index != a.index for n in b.joint_names]
        m = pin.buildReducedModel(workcell.model, others, workcell.q_home) if others else workcell.model.copy()
        cache[arm] = (m, m.createData(), m.getFrameId(workcell.model.frames[a.tcp_frame_id].name))
    return cache[arm]


def solve_ik(
    workcell: Workcell,
    arm: int,
    T_world_tcp,
    q_seed=None,
    config: IKConfig = IKConfig(),
    rng: np.random.Generator | None = None,
) -> IKResult:
    """TCP pose -> joint configuration of one arm.

    Args:
        workcell: the cell.
        arm: arm index.
        T_world_tcp: target pose, 4x4 matrix or :class:`pinocchio.SE3`.
        q_seed: start of the first attempt (7,) [rad]; the arm's home by default.
        config: tolerances and iteration limits.
        rng: generator for the random restarts (seeded; default ``np.random.default_rng(0)``).
    """
    a = workcell.arm(arm)
    m, d, fid = arm_model(workcell, a.index)
    target = T_world_tcp if isinstance(T_world_tcp, pin.SE3) else matrix_to_se3(T_world_tcp)
    if not (np.all(np.isfinite(target.translation)) and np.all(np.isfinite(target.rotation))):
        raise InvalidInputError(f"IK target pose of arm {a.name} contains NaN or infinite values")
    lo, hi = m.lowerPositionLimit, m.upperPositionLimit
    rng = np.random.default_rng(0) if rng is None else rng
    seed = a.home if q_seed is None else workcell.check_q(q_seed, f"IK seed of arm {a.name}", size=7)
    best = None
    total_it = 0
    # the loop's arithmetic is spelled for speed (numpy calls on 6- and 7-vectors cost more than the
    # kinematics); its values are those of the plain form: np.clip as np.minimum(np.maximum()), norms as
    # the square root of the vector's dot product, as np.linalg.norm computes them
    lam2_eye = config.damping**2 * np.eye(6)
    lo_in, hi_in = lo + 1e-12, hi - 1e-12
    ptol, rtol, max_step = config.position_tol, config.rotation_tol, config.max_step
    stall, window, ratio = config.stall_after, config.stall_window, config.stall_ratio
    solve = np.linalg.solve
    for attempt in range(config.restarts + 1):
        q = np.minimum(np.maximum(seed if attempt == 0 else rng.uniform(lo, hi), lo), hi)
        history = []
        it = 0
        for it in range(config.max_iterations):  # noqa: B007 (used after the loop)
            pin.forwardKinematics(m, d, q)
            T = pin.updateFramePlacement(m, d, fid)
            err = pin.log6(T.actInv(target)).vector
            ep, er = err[:3], err[3:]
            pe, re = math.sqrt(ep.dot(ep)), math.sqrt(er.dot(er))
            if pe < ptol and re < rtol:
                break
            if stall is not None:
                history.append(pe + re)
                if it >= stall and history[it] > ratio * history[it - window]:
                    break
            J = pin.computeFrameJacobian(m, d, q, fid, pin.ReferenceFrame.LOCAL)
            dq = J.T @ solve(J @ J.T + lam2_eye, err)
            # joints at a limit that the step pushes further out are frozen and the step re-solved without
            # them (an active set); plain clipping would stall the iteration at the limit
            at_lo, at_hi = q <= lo_in, q >= hi_in
            if at_lo.any() or at_hi.any():
                for _ in range(3):
                    blocked = (at_lo & (dq < 0)) | (at_hi & (dq > 0))
                    if not blocked.any():
                        break
                    J[:, blocked] = 0.0
                    dq = J.T @ solve(J @ J.T + lam2_eye, err)
            n = np.abs(dq).max()
            if n > max_step:
                dq *= max_step / n
            q = np.minimum(np.maximum(q + dq, lo), hi)
        total_it += it + 1
        ok = pe < ptol and re < rtol
        if best is None or (pe + re) < (best[1] + best[2]):
            best = (q.copy(), pe, re)
        if ok:
            return IKResult(True, q, pe, re, total_it, attempt + 1)
    q, pe, re = best
    return IKResult(False, q, pe, re, total_it, config.restarts + 1)


def flip_yaw(T_world_tcp: np.ndarray) -> np.ndarray:
    """The same parallel-jaw grasp turned half a turn about the approach (TCP z) axis."""
    T = np.array(T_world_tcp, float, copy=True)
    T[:3, :3] = T[:3, :3] @ rot_z(np.pi)
    return T


def solve_grasp_ik(
    workcell: Workcell,
    arm: int,
    T_world_tcp: np.ndarray,
    q_seed=None,
    config: IKConfig = IKConfig(),
    rng: np.random.Generator | None = None,
) -> IKResult:
    """IK of a parallel-jaw grasp pose: tries the pose and its half-turn twin, keeps the one nearest the seed."""
    a = workcell.arm(arm)
    seed = a.home if q_seed is None else np.asarray(q_seed, float)
    results = [solve_ik(workcell, arm, T, seed, config, rng) for T in (np.asarray(T_world_tcp, float), flip_yaw(T_world_tcp))]
    ok = [r for r in results if r.success]
    if ok:
        return min(ok, key=lambda r: float(np.linalg.norm(r.q - seed)))
    return min(results, key=lambda r: r.residual)


@dataclass(frozen=True)
class GraspConfigurations:
    """Joint configurations of one arm for one grasp.

    Attributes:
        arm: arm index.
        success: both IK solves succeeded (and, if checked, both are collision-free).
        q_pregrasp, q_grasp: configurations (7,) [rad].
        reason: why it failed ('' on success): ``"ik_pregrasp"``, ``"ik_grasp"``, ``"collision_pregrasp"``, ``"collision_grasp"``.
    """

    arm: int
    success: bool
    q_pregrasp: np.ndarray
    q_grasp: np.ndarray
    reason: str = ""


def grasp_configurations(
    workcell: Workcell,
    arm: int,
    grasp: Grasp,
    checker=None,
    q_rest=None,
    config: IKConfig = IKConfig(restarts=3),
    rng: np.random.Generator | None = None,
) -> GraspConfigurations:
    """Pre-grasp and grasp configurations of ``arm`` for ``grasp``.

    The pre-grasp pose stands ``spec.gripper.pregrasp_offset`` [m] back along the approach axis. The grasp
    configuration is solved from the pre-grasp one, so that the final approach is a short, nearly straight
    joint motion. With a ``checker``, both are checked for collision with the other arms at ``q_rest``
    (default: home), the gripper open at ``max(width + 1 cm, ...)`` as set in the workcell.
    """
    off = workcell.spec.gripper.pregrasp_offset
    T_pre = grasp.T_world_tcp(off)
    r_pre = solve_grasp_ik(workcell, arm, T_pre, None, config, rng)
    if not r_pre.success:
        return GraspConfigurations(arm, False, r_pre.q, r_pre.q, "ik_pregrasp")
    # the grasp pose with the same yaw branch as the pre-grasp solution
    T_g = grasp.T_world_tcp(0.0)
    tcp_pre = workcell.tcp_pose(workcell.compose(r_pre.q, [arm], q_rest), arm)
    if float(tcp_pre.rotation[:, 1] @ T_g[:3, 1]) < 0:
        T_g = flip_yaw(T_g)
    r_g = solve_ik(workcell, arm, T_g, r_pre.q, config, rng)
    if not r_g.success:
        return GraspConfigurations(arm, False, r_pre.q, r_g.q, "ik_grasp")
    if checker is not None:
        if not checker.is_valid(workcell.compose(r_pre.q, [arm], q_rest)):
            return GraspConfigurations(arm, False, r_pre.q, r_g.q, "collision_pregrasp")
        if not checker.is_valid(workcell.compose(r_g.q, [arm], q_rest)):
            return GraspConfigurations(arm, False, r_pre.q, r_g.q, "collision_grasp")
    return GraspConfigurations(arm, True, r_pre.q, r_g.q)


def reachable_arms(
    workcell: Workcell,
    grasp: Grasp,
    checker=None,
    arms: Sequence[int] | None = None,
    config: IKConfig = IKConfig(restarts=3),
) -> dict[int, GraspConfigurations]:
    """Which arms reach ``grasp`` (pre-grasp and grasp, collision-free with the others at home).

    Returns the successful :class:`GraspConfigurations` keyed by arm index.
    """
    out = {}
    for k in range(workcell.n_arms) if arms is None else arms:
        gc = grasp_configurations(workcell, k, grasp, checker, None, config)
        if gc.success:
            out[k] = gc
    return out
