"""Playback data: a trajectory as full workcell states over time, its clearance profile and TCP traces.

Everything here is plain numpy on top of the library's own types; nothing imports viser, so the numbers a
viewer shows can be tested (and reused by plots) without a browser.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from lgp_binpick.collision import CollisionChecker
from lgp_binpick.errors import InvalidInputError
from lgp_binpick.types import JointTrajectory
from lgp_binpick.workcell import Workcell

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Track:
    """A labelled trajectory of some arms, completed to full workcell configurations.

    Attributes:
        label: name shown in the viewer (``sampled``, ``optimised``...).
        trajectory: the motion of ``trajectory.arms`` [s, rad].
        q_rest: configuration (nq,) of the arms the trajectory does not move [rad].
    """

    label: str
    trajectory: JointTrajectory
    q_rest: np.ndarray

    @classmethod
    def make(cls, workcell: Workcell, label: str, trajectory: JointTrajectory, q_rest=None) -> Track:
        """A track on ``workcell``; checks the arms and the joint count.

        Samples outside the joint limits are shown (an executed motion may overshoot a limit slightly) and
        logged as a warning that names the joint and the time.

        Raises:
            InvalidInputError: arms the cell does not have or a wrong joint count (names the trajectory).
        """
        if not isinstance(trajectory, JointTrajectory):
            raise InvalidInputError(f"trajectory {label!r} must be a JointTrajectory, got {type(trajectory).__name__}")
        bad = [a for a in trajectory.arms if not 0 <= a < workcell.n_arms]
        if bad:
            raise InvalidInputError(f"trajectory {label!r} moves arms {list(trajectory.arms)}; cell {workcell.name} has arms 0..{workcell.n_arms - 1}")
        if trajectory.dof != 7 * len(trajectory.arms):
            raise InvalidInputError(f"trajectory {label!r} has {trajectory.dof} joints for arms {list(trajectory.arms)}")
        rest = workcell.check_q(workcell.q_home if q_rest is None else q_rest, f"rest configuration of {label!r}")
        idx = workcell.arm_indices(trajectory.arms)
        lo, hi = workcell.lower[idx], workcell.upper[idx]
        bad = np.argwhere((trajectory.q < lo - 1e-9) | (trajectory.q > hi + 1e-9))
        if bad.size:
            k, j = (int(x) for x in bad[0])
            log.warning("trajectory %r leaves the joint limits at %d samples; first: %s = %.4f rad at t = %.3f s, limits [%.4f, %.4f]",
                        label, len(np.unique(bad[:, 0])), workcell.joint_names()[idx[j]], trajectory.q[k, j],
                        trajectory.t[k], lo[j], hi[j])
        rest = rest.copy()
        rest.setflags(write=False)
        return cls(label, trajectory, rest)

    @property
    def duration(self) -> float:
        return float(self.trajectory.t[-1])

    def state(self, t: float) -> np.ndarray:
        """Full configuration (nq,) at time ``t`` [s] (the trajectory's own interpolation, clamped at the ends)."""
        q = np.array(self.q_rest, dtype=float, copy=True)
        qs, _ = self.trajectory.sample(float(t))
        idx = np.concatenate([np.arange(7 * a, 7 * a + 7) for a in self.trajectory.arms])
        q[idx] = qs
        return q

    def phase(self, t: float) -> str:
        return self.trajectory.phase_at(float(t))


@dataclass(frozen=True)
class ClearanceProfile:
    """Minimum distance between any two bodies of the cell along a track, on a time grid.

    Attributes:
        t: grid times (N,) [s].
        distance: smallest convex-hull distance over all active collision pairs at each time (N,) [m]
            (negative: penetration).
        pair: at each time, the names of the closest pair.
        point1, point2: witness points (N, 3) in the world [m].
        tcp: TCP positions per moving arm index, (N, 3) each [m].
    """

    t: np.ndarray
    distance: np.ndarray
    pair: tuple[tuple[str, str], ...]
    point1: np.ndarray
    point2: np.ndarray
    tcp: dict[int, np.ndarray]

    @property
    def argmin(self) -> int:
        return int(np.argmin(self.distance))

    @property
    def minimum(self) -> float:
        """Smallest clearance along the motion [m]."""
        return float(self.distance[self.argmin])

    @property
    def t_min(self) -> float:
        """Time of the smallest clearance [s]."""
        return float(self.t[self.argmin])

    def at(self, t: float) -> float:
        """Clearance at time ``t`` [s], linearly interpolated on the grid [m]."""
        return float(np.interp(t, self.t, self.distance))


def clearance_profile(workcell: Workcell, track: Track, samples: int = 120, checker: CollisionChecker | None = None) -> ClearanceProfile:
    """Sample ``track`` at ``samples`` evenly spaced times and compute, at each, the closest pair of bodies
    (:meth:`CollisionChecker.min_distance`, convex hulls of the STL meshes) and the TCP positions."""
    if samples < 2:
        raise InvalidInputError(f"clearance samples must be >= 2, got {samples}")
    checker = checker or CollisionChecker(workcell)
    ts = np.linspace(0.0, track.duration, samples)
    dist, pairs, p1, p2 = [], [], [], []
    tcp = {a: [] for a in track.trajectory.arms}
    for t in ts:
        q = track.state(t)
        d = checker.min_distance(q)
        dist.append(d.distance)
        pairs.append((d.name1, d.name2))
        p1.append(d.point1)
        p2.append(d.point2)
        for a, T in zip(range(workcell.n_arms), workcell.tcp_poses(q), strict=True):
            if a in tcp:
                tcp[a].append(T.translation.copy())
    return ClearanceProfile(ts, np.array(dist), tuple(pairs), np.array(p1), np.array(p2), {a: np.array(v) for a, v in tcp.items()})


def clearance_colors(distance: np.ndarray, near: float = 0.01, far: float = 0.10) -> np.ndarray:
    """RGB colours (N, 3) in 0-255: red at ``near`` [m] or closer, through yellow, to green at ``far`` [m]."""
    s = np.clip((np.asarray(distance, float) - near) / (far - near), 0.0, 1.0)
    r = np.where(s < 0.5, 1.0, 2.0 * (1.0 - s))
    g = np.where(s < 0.5, 2.0 * s, 1.0)
    return np.round(255 * np.column_stack([r, g, np.zeros_like(s)])).astype(np.uint8)
