"""Time-optimal retiming of joint paths with TOPPRA, verified on a dense grid and re-checked for collision.

A path (waypoints of some arms) becomes a cubic spline ``q(s)`` through its waypoints (``s``: the given
parameter, e.g. the optimiser's knot times, or the cumulative chord length for sampled paths), split at the
*rest* waypoints (where the motion must stop, e.g. before the gripper closes). Each piece is retimed by TOPPRA
(``toppra.algorithm.TOPPRA``, reachability analysis) under the joint velocity and acceleration limits of the
workcell (``Workcell.velocity_limit`` [rad/s], ``Workcell.acceleration_limit`` [rad/s²], scaled by
``limit_scale``), starting and ending at rest (``sd_start = sd_end = 0``).

**Verification**: velocities and accelerations are evaluated on a dense time grid (``verify_dt`` [s]); the
worst ratio ``max(|q̇| / v_max, |q̈| / a_max)`` is reported, and above ``1 + limit_tolerance`` the piece is
retimed again with the limits scaled down by the overshoot (at most ``limit_repairs`` times).

**Collision**: the spline can leave the checked piecewise-linear path, so the retimed trajectory is checked
again on the exact meshes, at states no more than ``check_resolution`` [rad] apart. On a collision the
documented repair is to densify the waypoints (insert the midpoints of the linear segments, which pulls the
spline towards the checked polyline) and retime again, at most ``densify_repairs`` times; after that the
result fails with status ``COLLISION``. A trajectory never passes unchecked.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
import toppra as ta
import toppra.algorithm as talgo
import toppra.constraint as tconstraint

from lgp_binpick.collision import CollisionChecker
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.types import JointPath, JointTrajectory
from lgp_binpick.workcell import Workcell

log = logging.getLogger(__name__)
logging.getLogger("toppra").setLevel(logging.WARNING)


class RetimeStatus(StrEnum):
    SUCCESS = "success"
    TOPPRA_FAILED = "toppra_failed"  # no feasible parameterisation
    LIMITS = "limits"  # the dense check still overshoots after the repairs
    COLLISION = "collision"  # the retimed spline collides after the repairs


@dataclass(frozen=True)
class RetimeConfig:
    """Settings of :func:`retime`.

    Attributes:
        limit_scale: fraction of the workcell's velocity and acceleration limits TOPPRA may use [-]. The dense
            check (and the reported worst ratios) are against the workcell's own limits, the robot's, not the
            scaled ones: the scale is a speed choice, and a spline may exceed it by up to ``1 / limit_scale``
            (callers that need the scaled limits held check them, as the loop's optimisation stage does).
        grid_per_segment: TOPPRA grid points per path segment (at least ``min_grid`` per piece).
        min_grid: minimum TOPPRA grid points per piece.
        sample_dt: sampling period of the output :class:`JointTrajectory` [s].
        verify_dt: time step of the dense limit check [s].
        limit_tolerance: allowed relative overshoot of a limit on the dense grid [-] (0.02 = 2 %).
        limit_repairs: re-timings with scaled-down limits after an overshoot.
        check_collisions: re-check the retimed trajectory on the exact meshes.
        check_resolution: largest joint step between checked states [rad].
        densify_repairs: waypoint densifications after a collision.
    """

    limit_scale: float = 1.0
    grid_per_segment: int = 10
    min_grid: int = 60
    sample_dt: float = 0.01
    verify_dt: float = 0.002
    limit_tolerance: float = 0.02
    limit_repairs: int = 2
    check_collisions: bool = True
    check_resolution: float = 0.02
    densify_repairs: int = 3

    def __post_init__(self):
        if not 0 < self.limit_scale <= 1:
            raise InvalidInputError(f"RetimeConfig.limit_scale must be in (0, 1], got {self.limit_scale}")
        for k in ("sample_dt", "verify_dt", "check_resolution"):
            v = getattr(self, k)
            if not np.isfinite(v) or v <= 0:
                raise InvalidInputError(f"RetimeConfig.{k} must be > 0, got {v}")
        if self.min_grid < 2 or self.grid_per_segment < 1 or self.limit_repairs < 0 or self.densify_repairs < 0:
            raise InvalidInputError("RetimeConfig grid sizes must be positive and repair counts >= 0")


@dataclass(frozen=True)
class RetimeResult:
    """Result of :func:`retime`.

    Attributes:
        success: TOPPRA succeeded, limits hold within tolerance, collision-free.
        status: :class:`RetimeStatus`.
        trajectory: the timed trajectory (also on some failures, for inspection), or None.
        duration: execution time [s].
        worst_velocity_ratio, worst_acceleration_ratio: largest |q̇|/v_max, |q̈|/a_max on the dense grid [-].
        start_speed, end_speed: largest joint speed at the first and last sample [rad/s] (0: at rest).
        densified: waypoint densifications used; limit_repairs: limit re-scalings used.
        colliding_pairs: geometry pairs found in collision (on failure).
        timings_ms: ``retime`` (TOPPRA) and ``check`` (limits + collision) [ms].
        message: human-readable summary.
    """

    success: bool
    status: RetimeStatus
    trajectory: JointTrajectory | None
    duration: float
    worst_velocity_ratio: float
    worst_acceleration_ratio: float
    start_speed: float
    end_speed: float
    densified: int
    limit_repairs: int
    colliding_pairs: tuple[tuple[str, str], ...]
    timings_ms: dict = field(default_factory=dict, compare=False)
    message: str = ""

    @property
    def worst_overshoot(self) -> float:
        """max(velocity ratio, acceleration ratio) - 1 [-]; <= 0 when every limit holds."""
        return max(self.worst_velocity_ratio, self.worst_acceleration_ratio) - 1.0


def _chord(q: np.ndarray) -> np.ndarray:
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(q, axis=0), axis=1))])
    return s


def _dedupe(q: np.ndarray, s: np.ndarray, keep: Sequence[int]) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Drop waypoints that repeat the previous one (zero-length segments), remapping the rest indices."""
    idx = [0]
    for i in range(1, len(q)):
        if s[i] - s[idx[-1]] > 1e-9 and np.linalg.norm(q[i] - q[idx[-1]]) > 1e-9:
            idx.append(i)
        elif i in keep and i == len(q) - 1:
            idx[-1] = i
    remap = [int(np.searchsorted(idx, k)) if k in idx else int(np.searchsorted(idx, k) - 1) for k in keep]
    return q[idx], s[idx], sorted(set(max(0, min(r, len(idx) - 1)) for r in remap))


def _densify(q: np.ndarray, s: np.ndarray, rest: list[int]) -> tuple[np.ndarray, np.ndarray, list[int]]:
    qn, sn, rn = [q[0]], [s[0]], [0]
    for i in range(1, len(q)):
        qn.append(0.5 * (q[i - 1] + q[i]))
        sn.append(0.5 * (s[i - 1] + s[i]))
        qn.append(q[i])
        sn.append(s[i])
        if i in rest:
            rn.append(len(qn) - 1)
    return np.array(qn), np.array(sn), sorted(set(rn))


def _toppra_piece(q: np.ndarray, s: np.ndarray, vmax: np.ndarray, amax: np.ndarray, cfg: RetimeConfig):
    """TOPPRA on one piece; returns the toppra trajectory or None."""
    s = (s - s[0]) / (s[-1] - s[0])
    path = ta.SplineInterpolator(s, q)
    n_grid = max(cfg.min_grid, cfg.grid_per_segment * (len(q) - 1))
    grid = np.linspace(0.0, 1.0, n_grid + 1)
    pc_v = tconstraint.JointVelocityConstraint(np.column_stack([-vmax, vmax]))
    pc_a = tconstraint.JointAccelerationConstraint(np.column_stack([-amax, amax]))
    inst = talgo.TOPPRA([pc_v, pc_a], path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
    return inst.compute_trajectory(0.0, 0.0)


def _sample(trajs: list, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[float]]:
    ts, qs, qds, qdds, starts = [], [], [], [], []
    t0 = 0.0
    for k, tr in enumerate(trajs):
        d = float(tr.duration)
        n = max(2, int(np.ceil(d / dt)) + 1)
        tt = np.linspace(0.0, d, n)
        if k > 0:
            tt = tt[1:]
        starts.append(t0)
        ts.append(t0 + tt)
        qs.append(tr(tt))
        qds.append(tr(tt, 1))
        qdds.append(tr(tt, 2))
        t0 += d
    return np.concatenate(ts), np.vstack(qs), np.vstack(qds), np.vstack(qdds), starts


def retime(
    workcell: Workcell,
    path: JointPath,
    s: np.ndarray | None = None,
    rest: Sequence[int] = (),
    config: RetimeConfig | None = None,
    checker: CollisionChecker | None = None,
    q_rest=None,
    phases: Sequence[tuple[str, int]] = (),
) -> RetimeResult:
    """Retime a joint path time-optimally under the workcell's limits.

    Args:
        workcell: gives the limits and the collision model.
        path: waypoints of the arms ``path.arms`` [rad].
        s: path parameter of each waypoint (strictly increasing), e.g. the optimiser's knot times [s];
            cumulative chord length [rad] by default.
        rest: indices of interior waypoints where the motion stops (the ends always do).
        config: settings.
        checker: collision checker for the re-check (a new one on the workcell by default).
        q_rest: full configuration giving the other arms' joints [rad] (home by default).
        phases: (phase name, waypoint index where it starts) pairs, carried to the trajectory as times.

    Raises:
        InvalidInputError: NaN waypoints (via :class:`JointPath`), a bad ``s`` or rest index.
    """
    cfg = config or RetimeConfig()
    q, s, vmax0, amax0 = _checked_inputs(workcell, path, s, rest)
    checker = checker or CollisionChecker(workcell)
    phase_of = {int(i): n for n, i in phases}
    rest_l = sorted({int(r) for r in rest} | {0, len(q) - 1})
    q, s, rest_l = _dedupe(q, s, rest_l)
    if len(q) < 2:  # the path does not move: hold for one sample
        tr = JointTrajectory(path.arms, np.array([0.0, cfg.sample_dt]), np.repeat(q[:1], 2, 0), np.zeros((2, q.shape[1])),
                             np.zeros((2, q.shape[1])))
        return RetimeResult(True, RetimeStatus.SUCCESS, tr, tr.duration, 0.0, 0.0, 0.0, 0.0, 0, 0, (), {}, "static path")
    t_retime = t_check = 0.0
    densified = 0
    scale = cfg.limit_scale
    repairs = 0
    while True:
        t0 = time.perf_counter()
        trajs, failed = _toppra_pieces(q, s, rest_l, vmax0 * scale, amax0 * scale, cfg)
        t_retime += 1e3 * (time.perf_counter() - t0)
        if failed is not None:
            return RetimeResult(False, RetimeStatus.TOPPRA_FAILED, None, np.inf, np.nan, np.nan, np.nan, np.nan,
                                densified, repairs, (), {"retime": t_retime, "check": t_check},
                                f"TOPPRA found no parameterisation of piece {failed[0]}-{failed[1]}")
        t1 = time.perf_counter()
        wv, wa = _limit_ratios(trajs, vmax0, amax0, cfg.verify_dt)
        t_check += 1e3 * (time.perf_counter() - t1)
        over = max(wv, wa)
        if over > 1 + cfg.limit_tolerance and repairs < cfg.limit_repairs:
            repairs += 1
            scale = scale / over * (1 - 0.25 * cfg.limit_tolerance)
            log.info("retime: %.1f %% limit overshoot; limits scaled to %.3f", 100 * (over - 1), scale)
            continue
        t, Qs, Qd, Qdd, starts = _sample(trajs, cfg.sample_dt)
        # phase start times: waypoint parameter -> time through the spline pieces
        phase_t = [(name, _time_of_waypoint(i_wp, path, q, trajs, starts, rest_l, s))
                   for i_wp, name in sorted(phase_of.items())]
        traj = JointTrajectory(path.arms, t, Qs, Qd, Qdd, tuple(phase_t))
        # collision re-check of the retimed spline
        bad: tuple = ()
        if cfg.check_collisions:
            t1 = time.perf_counter()
            bad = _collisions(workcell, checker, traj, cfg.check_resolution, q_rest)
            t_check += 1e3 * (time.perf_counter() - t1)
        if bad and densified < cfg.densify_repairs:
            densified += 1
            q, s, rest_l = _densify(q, s, rest_l)
            log.info("retime: spline collides (%s); densified to %d waypoints", bad[0], len(q))
            continue
        break
    timings = {"retime": t_retime, "check": t_check}
    v0 = float(np.max(np.abs(traj.qd[0])))
    v1 = float(np.max(np.abs(traj.qd[-1])))
    if bad:
        status, msg = RetimeStatus.COLLISION, f"retimed trajectory collides: {bad[0][0]} - {bad[0][1]}"
    elif over > 1 + cfg.limit_tolerance:
        status, msg = RetimeStatus.LIMITS, f"limit overshoot {100 * (over - 1):.1f} % after {repairs} repairs"
    else:
        status, msg = RetimeStatus.SUCCESS, f"{traj.duration:.3f} s, worst limit ratio {over:.3f}"
    return RetimeResult(status == RetimeStatus.SUCCESS, status, traj, traj.duration, wv, wa, v0, v1, densified, repairs,
                        tuple(bad), timings, msg)


def _checked_inputs(
    workcell: Workcell, path: JointPath, s: np.ndarray | None, rest: Sequence[int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The waypoints [rad], their path parameter (chord length [rad] by default) and the arms' velocity [rad/s]
    and acceleration [rad/s^2] limits, after checking them and the rest indices.

    Raises:
        InvalidInputError: fewer than 2 waypoints, a bad ``s`` or rest index, limits not finite and positive.
    """
    q = np.asarray(path.q, float)
    if len(q) < 2:
        raise InvalidInputError(f"retime needs at least 2 waypoints, got {len(q)}")
    s = _chord(q) if s is None else np.asarray(s, float).reshape(-1)
    if s.shape[0] != len(q) or not np.all(np.isfinite(s)) or np.any(np.diff(s) < 0):
        raise InvalidInputError(f"path parameter s must be {len(q)} non-decreasing finite values, got shape {s.shape}")
    for r in rest:
        if not 0 <= int(r) < len(q):
            raise InvalidInputError(f"rest index {r} outside the path (0..{len(q) - 1})")
    idx = workcell.arm_indices(path.arms)
    vmax0, amax0 = workcell.velocity_limit[idx], workcell.acceleration_limit[idx]
    if not (np.all(np.isfinite(vmax0)) and np.all(vmax0 > 0) and np.all(np.isfinite(amax0)) and np.all(amax0 > 0)):
        raise InvalidInputError("workcell velocity and acceleration limits must be finite and positive")
    return q, s, vmax0, amax0


def _toppra_pieces(
    q: np.ndarray, s: np.ndarray, rest_l: list[int], vmax: np.ndarray, amax: np.ndarray, cfg: RetimeConfig
) -> tuple[list, tuple[int, int] | None]:
    """One TOPPRA trajectory per stretch between consecutive rest waypoints, under the limits ``vmax`` [rad/s]
    and ``amax`` [rad/s^2]; on a failure, the pieces so far and the failed piece's (first, last) waypoint."""
    trajs = []
    for a, b in zip(rest_l[:-1], rest_l[1:], strict=True):
        tr = _toppra_piece(q[a: b + 1], s[a: b + 1], vmax, amax, cfg)
        if tr is None:
            return trajs, (a, b)
        trajs.append(tr)
    return trajs, None


def _limit_ratios(trajs: list, vmax: np.ndarray, amax: np.ndarray, dt: float) -> tuple[float, float]:
    """The dense limit check: the worst ratio of |velocity| to ``vmax`` [rad/s] and of |acceleration| to
    ``amax`` [rad/s^2] over the pieces, sampled every ``dt`` [s] and at each piece's end."""
    wv = wa = 0.0
    for tr in trajs:
        tt = np.arange(0.0, float(tr.duration), dt)
        tt = np.append(tt, float(tr.duration))
        wv = max(wv, float(np.max(np.abs(tr(tt, 1)) / vmax)))
        wa = max(wa, float(np.max(np.abs(tr(tt, 2)) / amax)))
    return wv, wa


def _time_of_waypoint(i_wp: int, path: JointPath, q: np.ndarray, trajs, starts, rest_l, s) -> float:
    """Time [s] at which the retimed trajectory passes the original waypoint ``i_wp`` (nearest spline point)."""
    target = np.asarray(path.q[i_wp], float)
    best_t, best_d = 0.0, np.inf
    for tr, t0 in zip(trajs, starts, strict=True):
        tt = np.linspace(0.0, float(tr.duration), 200)
        d = np.linalg.norm(tr(tt) - target, axis=1)
        j = int(np.argmin(d))
        if d[j] < best_d:
            best_d, best_t = float(d[j]), t0 + float(tt[j])
    return best_t


def _collisions(workcell: Workcell, checker: CollisionChecker, traj: JointTrajectory, resolution: float, q_rest) -> tuple:
    """Colliding pairs along a trajectory, checked at states at most ``resolution`` [rad] apart along it
    (the path length summed over the samples' largest joint steps): where two samples are farther apart
    than that, states between them are interpolated; of samples closer together, only those needed to
    keep that spacing are checked (the retimed spline is sampled far finer than it needs checking)."""
    q = traj.q
    steps = np.max(np.abs(np.diff(q, axis=0)), axis=1) if len(q) > 1 else np.zeros(0)
    states = [q[0]]
    run = 0.0  # path length since the last checked state
    for i, st in enumerate(steps):
        n = max(1, int(np.ceil(st / resolution)))
        if n > 1:
            tt = traj.t[i] + (traj.t[i + 1] - traj.t[i]) * np.arange(1, n) / n
            states.extend(traj.sample(tt)[0])
            states.append(q[i + 1])
            run = 0.0
            continue
        run += float(st)
        if i + 1 == len(steps) or run + float(steps[i + 1]) > resolution:
            # the next sample would be too far along from the last checked state: check this one
            states.append(q[i + 1])
            run = 0.0
    for x in states:
        full = workcell.compose(x, traj.arms, q_rest)
        if not checker.is_valid(full):
            return tuple(checker.colliding_pairs(full)) or (("?", "?"),)
    return ()


def trajectory_metrics(workcell: Workcell, traj: JointTrajectory) -> dict:
    """Execution duration [s], joint-space length [rad], TCP path length per arm [m], jerk of a trajectory.

    Jerk: finite differences of the sampled accelerations; ``jerk_rms`` = sqrt(mean ||q⃛||²) [rad/s³],
    ``jerk_max`` = max |q⃛_j| [rad/s³].
    """
    q = traj.q
    length = float(np.linalg.norm(np.diff(q, axis=0), axis=1).sum())
    tcp = {}
    for k in traj.arms:
        pts = np.array([workcell.tcp_pose(workcell.compose(x, traj.arms), k).translation for x in q])
        tcp[workcell.arm(k).name] = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
    if len(q) > 2:
        jerk = np.diff(traj.qdd, axis=0) / np.diff(traj.t)[:, None]
        jrms, jmax = float(np.sqrt(np.mean(np.sum(jerk**2, axis=1)))), float(np.max(np.abs(jerk)))
    else:
        jrms = jmax = 0.0
    return {"duration_s": traj.duration, "joint_length_rad": length, "tcp_length_m": tcp,
            "tcp_length_total_m": float(sum(tcp.values())), "jerk_rms": jrms, "jerk_max": jmax}
