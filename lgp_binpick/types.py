"""Standard data types: the only currency between stages.

Frozen dataclasses of numpy arrays. No OMPL state, CasADi ``DM``, TOPPRA spline or ``MjData`` crosses a
stage boundary. Units are SI: metres, radians, seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.transforms import grasp_rotation


def _frozen_array(a, ndim: int, what: str) -> np.ndarray:
    a = np.array(a, dtype=float, copy=True)
    if a.ndim != ndim:
        raise InvalidInputError(f"{what} must be a {ndim}-D array, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InvalidInputError(f"{what} contains NaN or infinite values")
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Grasp:
    """A parallel-jaw grasp in the world frame.

    Attributes:
        position: TCP position at the grasp, between the finger pads (3,) [m].
        yaw: angle of the fingers' closing direction about the approach axis [rad]; for a top-down grasp
            the closing direction is (cos yaw, sin yaw, 0).
        width: opening needed to enclose the object at the grasp [m].
        approach: direction of the final approach motion (3,), (0, 0, -1) for top-down.
        quality: detector score in [0, 1] (1 for the oracle).
        object_id: index of the object the grasp falls on, when known (None otherwise).
        pixel: (row, col) of the detection in the depth image, when it came from one.
        opening: finger opening [m] the hand comes down with, at least ``width``; None: ``width`` plus the
            pick rounds' margin (:func:`~lgp_binpick.task.actions.grasp_opening`). Perception narrows it
            where the depth image shows a neighbour or a wall beside the object.
        lift_direction: unit direction (3,) the TCP leaves the grasp in, pointing up (z > 0); the lift rises
            the cell's ``gripper.lift_height`` [m] along it (:func:`~lgp_binpick.skeleton.lift_displacement`).
            None: straight up. Perception tilts it away from the bin walls the depth image shows the object
            against (``gripper.lift_shift``, :func:`~lgp_binpick.perception.lift.lift_direction`).
    """

    position: np.ndarray
    yaw: float
    width: float
    approach: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -1.0]))
    quality: float = 1.0
    object_id: int | None = None
    pixel: tuple[int, int] | None = None
    opening: float | None = None
    lift_direction: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "position", _frozen_array(self.position, 1, "grasp position"))
        if self.lift_direction is not None:
            d = _frozen_array(self.lift_direction, 1, "grasp lift_direction")
            if d.shape != (3,) or not d[2] > 1e-6:
                raise InvalidInputError(f"grasp lift_direction must be a 3-vector pointing up (z > 0), got {d}")
            d = d / np.linalg.norm(d)
            d.setflags(write=False)
            object.__setattr__(self, "lift_direction", d)
        a = _frozen_array(self.approach, 1, "grasp approach")
        n = np.linalg.norm(a)
        if self.position.shape != (3,) or a.shape != (3,) or n < 1e-9:
            raise InvalidInputError("grasp position and approach must be 3-vectors, approach non-zero")
        a = a / n
        a.setflags(write=False)
        object.__setattr__(self, "approach", a)
        if not np.isfinite(self.yaw) or not np.isfinite(self.width) or self.width < 0:
            raise InvalidInputError(f"grasp yaw must be finite and width >= 0, got yaw={self.yaw}, width={self.width}")
        if self.opening is not None and not (np.isfinite(self.opening) and self.opening >= self.width):
            raise InvalidInputError(f"grasp opening must be finite and at least its width {self.width}, got {self.opening}")

    @property
    def rotation(self) -> np.ndarray:
        """R_world_tcp (3, 3) at the grasp."""
        return grasp_rotation(self.approach, self.yaw)

    def T_world_tcp(self, offset: float = 0.0) -> np.ndarray:
        """TCP pose (4, 4) at the grasp, moved back by ``offset`` [m] against the approach (pre-grasp)."""
        T = np.eye(4)
        T[:3, :3] = self.rotation
        T[:3, 3] = self.position - offset * self.approach
        return T

    def pregrasp(self, offset: float) -> np.ndarray:
        """Pre-grasp TCP pose: the grasp pose moved back by ``offset`` [m] along the approach axis."""
        return self.T_world_tcp(offset)


@dataclass(frozen=True)
class JointPath:
    """A piecewise-linear path in the joint space of some arms (no timing).

    Attributes:
        arms: indices of the arms whose joints the columns hold, in order.
        q: waypoints (K, 7 * len(arms)) [rad].
    """

    arms: tuple[int, ...]
    q: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "arms", tuple(int(a) for a in self.arms))
        q = _frozen_array(self.q, 2, "joint path")
        if q.shape[0] < 1 or q.shape[1] != 7 * len(self.arms):
            raise InvalidInputError(f"joint path of arms {self.arms} must have shape (K>=1, {7 * len(self.arms)}), got {q.shape}")
        object.__setattr__(self, "q", q)

    @property
    def length(self) -> float:
        """Joint-space length: sum of Euclidean segment lengths [rad]."""
        return float(np.linalg.norm(np.diff(self.q, axis=0), axis=1).sum())

    def __len__(self) -> int:
        return self.q.shape[0]

    def resample(self, n: int) -> np.ndarray:
        """``n`` states spaced evenly by arc length along the path (n, dof)."""
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self.q, axis=0), axis=1))])
        if s[-1] <= 0:
            return np.repeat(self.q[:1], n, axis=0)
        u = np.linspace(0.0, s[-1], n)
        return np.column_stack([np.interp(u, s, self.q[:, j]) for j in range(self.q.shape[1])])


@dataclass(frozen=True)
class JointTrajectory:
    """A timed joint trajectory: positions, velocities and accelerations at sample times.

    Between samples the state is the cubic Hermite interpolation of positions and velocities.

    Attributes:
        arms: indices of the arms whose joints the columns hold.
        t: sample times (K,) [s], strictly increasing, starting at 0.
        q: positions (K, dof) [rad]; qd: velocities [rad/s]; qdd: accelerations [rad/s^2].
        phases: optional (name, t_start) pairs marking the skeleton phases [s].
    """

    arms: tuple[int, ...]
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    phases: tuple[tuple[str, float], ...] = ()

    def __post_init__(self):
        object.__setattr__(self, "arms", tuple(int(a) for a in self.arms))
        t = _frozen_array(self.t, 1, "trajectory times")
        q = _frozen_array(self.q, 2, "trajectory positions")
        qd = _frozen_array(self.qd, 2, "trajectory velocities")
        qdd = _frozen_array(self.qdd, 2, "trajectory accelerations")
        if not (q.shape == qd.shape == qdd.shape and q.shape[0] == t.shape[0] and q.shape[1] == 7 * len(self.arms)):
            raise InvalidInputError(f"trajectory arrays disagree: t {t.shape}, q {q.shape}, qd {qd.shape}, qdd {qdd.shape}")
        if t.shape[0] > 1 and np.any(np.diff(t) <= 0):
            raise InvalidInputError("trajectory times must be strictly increasing")
        for name, val in (("t", t), ("q", q), ("qd", qd), ("qdd", qdd)):
            object.__setattr__(self, name, val)

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def dof(self) -> int:
        return self.q.shape[1]

    def sample(self, t) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity at time(s) ``t`` [s] (cubic Hermite between samples; clamped at the ends)."""
        ts = np.atleast_1d(np.asarray(t, float))
        tt = np.clip(ts, self.t[0], self.t[-1])
        i = np.clip(np.searchsorted(self.t, tt, side="right") - 1, 0, max(len(self.t) - 2, 0))
        if len(self.t) == 1:
            q = np.repeat(self.q[:1], len(ts), 0)
            return (q[0], self.qd[0]) if np.ndim(t) == 0 else (q, np.repeat(self.qd[:1], len(ts), 0))
        h = (self.t[i + 1] - self.t[i])[:, None]
        s = ((tt - self.t[i]) / h[:, 0])[:, None]
        p0, p1, v0, v1 = self.q[i], self.q[i + 1], self.qd[i] * h, self.qd[i + 1] * h
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        q = h00 * p0 + h10 * v0 + h01 * p1 + h11 * v1
        dh00, dh10, dh01, dh11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
        qd = (dh00 * p0 + dh10 * v0 + dh01 * p1 + dh11 * v1) / h
        if np.ndim(t) == 0:
            return q[0], qd[0]
        return q, qd

    def phase_at(self, t: float) -> str:
        """Name of the skeleton phase at time ``t`` ('' without phases)."""
        name = ""
        for n, t0 in self.phases:
            if t >= t0:
                name = n
        return name

    def to_path(self) -> JointPath:
        return JointPath(self.arms, self.q)

    @classmethod
    def hold(cls, q, duration: float, arms=(0,)) -> JointTrajectory:
        """Stay at ``q`` [rad] of ``arms`` for ``duration`` [s], at rest (a gripper's close or open)."""
        q = np.asarray(q, float)
        z = np.zeros((2, q.size))
        return cls(tuple(arms), np.array([0.0, duration]), np.vstack([q, q]), z, z)


@dataclass(frozen=True)
class JointAction:
    """A joint action: one grasp (or nothing) per robot.

    Attributes:
        grasps: per arm, the grasp it executes or None (it stays at home).
    """

    grasps: tuple[Grasp | None, ...]

    @property
    def active_arms(self) -> tuple[int, ...]:
        return tuple(k for k, g in enumerate(self.grasps) if g is not None)

    def __len__(self) -> int:
        return len(self.active_arms)


#: Phase names of a pick round, in order (the skeleton of one round).
PICK_PHASES = ("approach", "descend", "grasp", "lift", "transfer", "place", "retreat")
#: the phases of a round put back after its lift (:func:`lgp_binpick.motion.put_back.put_back_plan`), in order
PUT_BACK_PHASES = ("put_back_brake", "put_back_return", "put_back_lower", "put_back_release",
                   "put_back_rise", "put_back_leave")
#: those in which the objects are set down on the table again: a carried object's contact with the table is then
#: the put-down, not a collision
SET_DOWN_PHASES = ("put_back_lower", "put_back_release")


@dataclass(frozen=True)
class MotionSegment:
    """One phase of a planned round: a timed trajectory of the active arms plus gripper commands.

    Attributes:
        phase: phase name (see :data:`PICK_PHASES`).
        trajectory: the motion of the arms ``trajectory.arms`` during the phase (a trajectory with
            zero velocity can hold still, e.g. while the gripper closes).
        gripper: per arm of ``trajectory.arms``, the finger-pad opening [m] commanded at the start of the
            segment, or None to keep the current command.
    """

    phase: str
    trajectory: JointTrajectory
    gripper: tuple[float | None, ...] = ()

    def __post_init__(self):
        if self.gripper and len(self.gripper) != len(self.trajectory.arms):
            raise InvalidInputError(
                f"segment {self.phase!r}: {len(self.gripper)} gripper commands for {len(self.trajectory.arms)} arms"
            )


@dataclass(frozen=True)
class RoundPlan:
    """A planned pick round of several arms: the segments to execute, in order.

    Attributes:
        action: the joint action it realises.
        segments: the motion, phase by phase; every segment moves the same arms (``action.active_arms``).
        timings_ms: compute time per planning stage [ms] (e.g. ``{"sample": .., "optimize": .., "retime": ..}``).
        delays: per active arm, how many phases late its pick starts in a staggered round (the schedule of
            :meth:`~lgp_binpick.task.ActionSpace.schedule`); empty when all arms act together.
    """

    action: JointAction
    segments: tuple[MotionSegment, ...]
    timings_ms: dict = field(default_factory=dict, compare=False)
    delays: tuple[int, ...] = ()

    def __post_init__(self):
        if self.delays and (len(self.delays) != len(self.action.active_arms) or min(self.delays) < 0):
            raise InvalidInputError(f"delays {self.delays} must give one phase count >= 0 per active arm "
                                    f"{self.action.active_arms}")

    @property
    def arms(self) -> tuple[int, ...]:
        return self.action.active_arms

    @property
    def duration(self) -> float:
        """Execution time of the whole round [s]."""
        return float(sum(s.trajectory.duration for s in self.segments))
