"""Goal skeletons: a :class:`~lgp_binpick.skeleton.Skeleton` plus what executing it needs.

A goal kind (place at pose, handover, tray) turns a problem into a :class:`GoalSkeleton`: the phases and named
constraints of the motion (built from the public :class:`~lgp_binpick.skeleton.PhaseSpec` and
:class:`~lgp_binpick.skeleton.ConstraintSpec`), a joint configuration at the end of every moving phase (the
optimiser's seed, from IK), the gripper command of every arm at the start of every phase, and the speed of
each phase (the limit scale its retiming uses). :class:`~lgp_binpick.goals.plan.GoalPlanner` optimises and
retimes it into an executable :class:`~lgp_binpick.types.RoundPlan`.

The constraint factories here (:func:`pose_constraints`, :func:`vertical_line`) are the building blocks of the
goal kinds and of a user's own goal. :func:`same_branch` is a ``USER`` constraint (a CasADi expression): a
parallel-jaw pose is fixed by ``TCP_AXIS`` and ``TCP_YAW`` only up to the half turn about the approach axis,
which is harmless for a pick and wrong for a placement (the object would turn by 180°), so placements also ask
``y_tcp . y_target >= 0``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.skeleton import (
    ConstraintFactory,
    ConstraintKind,
    ConstraintSpec,
    PhaseContext,
    PhaseSpec,
    Skeleton,
)

#: Tube radius of the straight vertical motions (descend, lift, lower, retreat) [m].
LINE_TOLERANCE = 0.005


def same_branch(knot, target):
    """``USER`` expression: ``-(y_tcp . y_target) <= 0``, the TCP's closing direction on the target's side
    (``target``: the target's y axis (3,))."""
    import casadi as cs

    return -cs.dot(knot.tcp_rotation()[:, 1], target[0:3])


def pose_constraints(ctx: PhaseContext, what: str, T_world_tcp: np.ndarray, where: str = "end",
                     position_tolerance: float = 1e-3, branch: bool = True) -> list[ConstraintSpec]:
    """The TCP at a pose: ``{what}_position``, ``{what}_axis``, ``{what}_yaw`` and (``branch``) ``{what}_branch``.

    Args:
        ctx: the phase context (arm and round of the names).
        what: name stem, e.g. ``"place"`` gives ``round0/a0/place_position``.
        T_world_tcp: the pose (4, 4) [m].
        where: ``"start"``, ``"end"`` or ``"path"``.
        position_tolerance: allowed position error of the result [m].
        branch: also fix the half turn (:func:`same_branch`).
    """
    T = np.asarray(T_world_tcp, float)
    out = [
        ctx.spec(f"{what}_position", ConstraintKind.TCP_POSITION, T[:3, 3], where, position_tolerance),
        ctx.spec(f"{what}_axis", ConstraintKind.TCP_AXIS, T[:3, :3], where, 1e-2),
        ctx.spec(f"{what}_yaw", ConstraintKind.TCP_YAW, T[:3, :3], where, 1e-2),
    ]
    if branch:
        out.append(ConstraintSpec(ctx.name(f"{what}_branch"), ctx.arm, ctx.phase, ConstraintKind.USER, T[:3, 1], where,
                                  1e-3, expression=same_branch))
    return out


def vertical_line(ctx: PhaseContext, what: str, point, tolerance: float = LINE_TOLERANCE) -> ConstraintSpec:
    """``{what}_line``: the TCP within ``tolerance`` [m] of the vertical through ``point`` (3,) [m], every knot."""
    line = np.concatenate([np.asarray(point, float), [0.0, 0.0, 1.0]])
    return ctx.spec(f"{what}_line", ConstraintKind.TCP_LINE, line, "path", tolerance)


@dataclass(frozen=True)
class GoalSkeleton:
    """A goal's skeleton and what executing it needs (or why there is none).

    Attributes:
        skeleton: the phases and named constraints (None when the goal could not be set up).
        waypoints: moving phase -> joints of the active arms at its end (7 * n_active,) [rad] (the seed).
        gripper: phase -> per active arm the finger opening commanded at the phase's start [m] or None.
        speeds: phase -> limit scale of its retiming [-] (phases not listed: the planner's ``speed``).
        q_start: joints of the active arms at the start (7 * n_active,) [rad].
        straight: moving phases executed as straight TCP lines between the optimised end knots (the vertical
            motions near contact; :meth:`~lgp_binpick.goals.plan.GoalPlanner.straight_path`).
        reason: why there is no skeleton ('' when there is one).
        info: goal-specific numbers for the record (chosen arm, grasp, target poses...).
        cell: the cell the skeleton was built on (a :class:`~lgp_binpick.cell.CellSpec`; :meth:`constrain` and
            :meth:`with_phase` rebuild the skeleton on it).
    """

    skeleton: Skeleton | None
    waypoints: Mapping[str, np.ndarray] = field(default_factory=dict)
    gripper: Mapping[str, tuple[float | None, ...]] = field(default_factory=dict)
    speeds: Mapping[str, float] = field(default_factory=dict)
    q_start: np.ndarray | None = None
    straight: tuple[str, ...] = ()
    reason: str = ""
    info: Mapping[str, object] = field(default_factory=dict)
    cell: object = field(default=None, compare=False)

    def __post_init__(self):
        sk = self.skeleton
        if sk is None:
            if not self.reason:
                raise InvalidInputError("a GoalSkeleton without a skeleton needs a reason")
            return
        n = 7 * len(sk.arms)
        for name in sk.moving_phases:
            if name not in self.waypoints:
                raise InvalidInputError(f"goal skeleton: no waypoint for moving phase {name!r}")
            if np.shape(self.waypoints[name]) != (n,):
                raise InvalidInputError(f"goal skeleton: waypoint of phase {name!r} must have {n} joints, "
                                        f"got shape {np.shape(self.waypoints[name])}")
        for name, g in self.gripper.items():
            sk.phase(name)
            if len(g) != len(sk.arms):
                raise InvalidInputError(f"goal skeleton: phase {name!r} has {len(g)} gripper commands for arms {sk.arms}")
        for name, s in self.speeds.items():
            sk.phase(name)
            if not (np.isfinite(s) and 0 < s <= 1):
                raise InvalidInputError(f"goal skeleton: speed of phase {name!r} must be in (0, 1], got {s}")
        for name in self.straight:
            if not sk.phase(name).moves:
                raise InvalidInputError(f"goal skeleton: straight phase {name!r} does not move")
        if self.q_start is None or np.shape(self.q_start) != (n,):
            raise InvalidInputError(f"goal skeleton: q_start must have {n} joints")

    @property
    def success(self) -> bool:
        return self.skeleton is not None

    # ------------------------------------------------------------------------------ a user's own pieces
    def _rebuild(self, phases, **changes) -> GoalSkeleton:
        from dataclasses import replace

        if not self.success:
            raise InvalidInputError(f"goal skeleton has no skeleton to change ({self.reason})")
        if self.cell is None:
            raise InvalidInputError("goal skeleton has no cell to rebuild its skeleton on (GoalSkeleton.cell)")
        sk = self.skeleton
        q0 = {a: np.asarray(self.q_start, float)[7 * i: 7 * i + 7] for i, a in enumerate(sk.arms)}
        new = Skeleton.from_action(sk.action, self.cell, q_start=q0, round_index=sk.round_index, phases=phases)
        return replace(self, skeleton=new, **changes)

    def constrain(self, phase: str, factory: ConstraintFactory) -> GoalSkeleton:
        """This goal skeleton with the constraints of ``factory`` (``PhaseContext -> [ConstraintSpec]``, e.g. a
        ``USER`` constraint with a CasADi expression) added to phase ``phase``, for every active arm.

        Raises:
            UnknownNameError: no such phase (lists the valid ones).
        """
        self.skeleton.phase(phase)

        def combined(old, extra):
            return lambda ctx: [*old(ctx), *extra(ctx)]

        phases = [PhaseSpec(p.name, combined(p.constraints, factory), p.moves, p.gripper) if p.name == phase else p
                  for p in self.skeleton.phases]
        return self._rebuild(phases)

    def with_phase(self, phase: PhaseSpec, after: str, waypoint=None, speed: float | None = None,
                   gripper: tuple[float | None, ...] | None = None) -> GoalSkeleton:
        """This goal skeleton with a phase of the user's inserted after phase ``after``.

        Args:
            phase: the new phase (its constraints, whether it moves, its gripper).
            after: the phase it follows.
            waypoint: for a moving phase, the joints of the active arms at its end (7 * n_active,) [rad], the
                optimiser's seed; default: where the phase before it ends (the optimiser moves it from there).
            speed: limit scale of its retiming [-] (default: the planner's).
            gripper: per active arm, the opening commanded at its start [m] or None.
        """
        names = list(self.skeleton.phase_names)
        self.skeleton.phase(after)
        if phase.name in names:
            raise InvalidInputError(f"the skeleton already has a phase {phase.name!r}: {names}")
        i = names.index(after) + 1
        phases = [*self.skeleton.phases[:i], phase, *self.skeleton.phases[i:]]
        waypoints = dict(self.waypoints)
        if phase.moves:
            prev = self.q_start
            for p in self.skeleton.phases[:i]:
                if p.moves:
                    prev = self.waypoints[p.name]
            waypoints[phase.name] = np.asarray(prev if waypoint is None else waypoint, float)
        speeds = dict(self.speeds)
        if speed is not None:
            speeds[phase.name] = float(speed)
        grip = dict(self.gripper)
        if gripper is not None:
            grip[phase.name] = tuple(gripper)
        return self._rebuild(phases, waypoints=waypoints, speeds=speeds, gripper=grip)
