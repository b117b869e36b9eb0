"""The skeleton of one pick round as data, and the translator from actions to named constraints.

A :class:`Skeleton` is the symbolic side of the LGP split (as in rai's ``Skeleton``): a sequence of phases
(:data:`~lgp_binpick.types.PICK_PHASES` by default: approach, descend, grasp, lift, transfer, place, retreat)
and, per active arm, the constraints that each phase puts on the motion. The constraints are *specifications*
(:class:`ConstraintSpec`: a name, the arm, the phase, a kind, a numeric target), not solver objects: the motion
layer (:mod:`lgp_binpick.motion.optimize`) turns them into CasADi expressions, and a failed solve reports the
violated ones by name, e.g. ``round0/a1/grasp_position``.

This module imports neither CasADi nor OMPL: the task level builds skeletons and only reads results.

Default pick round of arm ``k`` with grasp ``g`` (see :func:`pick_phases`):

=========  =====  ============================================================================================
phase      moves  constraints (``where``)
=========  =====  ============================================================================================
approach   yes    ``start``: joints at the current state; ``end``: TCP at the pre-grasp pose (position,
                  approach axis, yaw), ``gripper.pregrasp_offset`` [m] back along the approach axis
descend    yes    ``path``: TCP within ``line_tolerance`` [m] of the approach line through the grasp
grasp      no     ``end``: TCP at the grasp pose (position, approach axis, yaw); the gripper closes
lift       yes    ``path``: TCP within ``line_tolerance`` of the lift's line through the grasp; ``end``: TCP
                  at the grasp plus :func:`lift_displacement`: ``gripper.lift_height`` [m] up, along the grasp's
                  ``lift_direction`` (straight up where it has none)
transfer   yes    (free motion)
place      no     ``end``: TCP over the arm's drop zone (x, y inside it), at ``gripper.transfer_height`` [m]
                  above the table, approach axis pointing down; the gripper opens
retreat    yes    ``end``: joints at the arm's home configuration
=========  =====  ============================================================================================

A phase that does not move (grasp, place) holds the arm still while the gripper acts; its ``end``
constraints apply to the knot where the previous moving phase ends.

Custom skeletons: write constraint factories (``PhaseContext -> list[ConstraintSpec]``) and give a list of
:class:`PhaseSpec` to :meth:`Skeleton.from_action`::

    def hover(ctx):
        T = ctx.grasp.T_world_tcp(0.3)
        return [ctx.spec("hover_position", ConstraintKind.TCP_POSITION, T[:3, 3])]

    phases = [PhaseSpec("hover", hover), *pick_phases()[1:]]
    sk = Skeleton.from_action(action, cell, phases=phases)
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from lgp_binpick.errors import InvalidInputError, UnknownNameError
from lgp_binpick.types import PICK_PHASES, Grasp, JointAction


class ConstraintKind(StrEnum):
    """What a constraint fixes, and the layout of its ``target``.

    * ``JOINT_STATE``: the arm's joints equal ``target`` (7,) [rad].
    * ``TCP_POSITION``: the TCP position equals ``target`` (3,) [m].
    * ``TCP_AXIS``: the TCP z axis (approach axis) equals the third column of ``target`` (3, 3) (a rotation
      R_world_tcp): two equations, ``z_tcp . x_t = 0`` and ``z_tcp . y_t = 0`` (the sign is fixed by the seed).
    * ``TCP_YAW``: the fingers' closing direction matches ``target`` (3, 3) up to the half turn that a
      parallel-jaw grasp is symmetric under: one equation ``y_tcp . x_t = 0``.
    * ``TCP_HEIGHT``: the TCP height equals ``target`` (1,) [m].
    * ``TCP_XY_BOX``: inequality, the TCP (x, y) lies in the rectangle ``target = (cx, cy, hx, hy)`` [m]
      (centre and half sizes).
    * ``TCP_LINE``: inequality, the TCP lies within ``tolerance`` [m] of the line ``target = (p (3), d (3))``
      through ``p`` along the unit direction ``d``.
    * ``USER``: the user's own CasADi expression of the joint configuration at a knot,
      ``ConstraintSpec.expression(knot, target)`` (a :class:`~lgp_binpick.motion.user_terms.Knot` gives the
      joints, TCP position and TCP rotation of every active arm as CasADi symbols, ``target`` is the spec's
      ``target`` as a CasADi parameter vector of any length); the rows are ``= 0`` when
      ``ConstraintSpec.equality`` is set, ``<= 0`` otherwise (units: the user's).
    """

    JOINT_STATE = "joint_state"
    TCP_POSITION = "tcp_position"
    TCP_AXIS = "tcp_axis"
    TCP_YAW = "tcp_yaw"
    TCP_HEIGHT = "tcp_height"
    TCP_XY_BOX = "tcp_xy_box"
    TCP_LINE = "tcp_line"
    USER = "user"

    @property
    def is_equality(self) -> bool:
        """Whether the kind's rows are equalities (``USER``: per spec, :attr:`ConstraintSpec.is_equality`)."""
        return self not in (ConstraintKind.TCP_XY_BOX, ConstraintKind.TCP_LINE, ConstraintKind.USER)

    @property
    def target_shape(self) -> tuple[int, ...]:
        return _TARGET_SHAPES[self]

    @property
    def size(self) -> int:
        """Number of scalar rows the constraint contributes per knot."""
        return _ROWS[self]


_TARGET_SHAPES = {
    ConstraintKind.JOINT_STATE: (7,),
    ConstraintKind.TCP_POSITION: (3,),
    ConstraintKind.TCP_AXIS: (3, 3),
    ConstraintKind.TCP_YAW: (3, 3),
    ConstraintKind.TCP_HEIGHT: (1,),
    ConstraintKind.TCP_XY_BOX: (4,),
    ConstraintKind.TCP_LINE: (6,),
    ConstraintKind.USER: (-1,),  # any length: the user's parameters
}
_ROWS = {
    ConstraintKind.JOINT_STATE: 7,
    ConstraintKind.TCP_POSITION: 3,
    ConstraintKind.TCP_AXIS: 2,
    ConstraintKind.TCP_YAW: 1,
    ConstraintKind.TCP_HEIGHT: 1,
    ConstraintKind.TCP_XY_BOX: 4,
    ConstraintKind.TCP_LINE: 1,
    ConstraintKind.USER: -1,  # as many as the expression returns
}

#: Where in its phase a constraint applies: the first knot, the last knot, or every knot of the phase.
WHERE = ("start", "end", "path")


@dataclass(frozen=True)
class ConstraintSpec:
    """One named constraint of a skeleton (a specification; the motion layer builds the expression).

    Attributes:
        name: unique name, ``round{r}/{arm name}/{what}``, e.g. ``round0/a1/grasp_position``.
        arm: arm index.
        phase: the phase it belongs to.
        kind: what it constrains (see :class:`ConstraintKind` for the target layout).
        target: numeric target, shape ``kind.target_shape`` [m, rad].
        where: ``"start"``, ``"end"`` or ``"path"`` (every knot of the phase).
        tolerance: allowed violation of an equality [m or rad] when checking a result, or the radius of a
            ``TCP_LINE`` tube [m].
        expression: for a ``USER`` constraint, ``expression(knot, target) -> casadi.SX`` column of residuals
            (see :class:`ConstraintKind`); None for the other kinds.
        equality: for a ``USER`` constraint, the rows are ``= 0`` (True) or ``<= 0`` (False).
    """

    name: str
    arm: int
    phase: str
    kind: ConstraintKind
    target: np.ndarray
    where: str = "end"
    tolerance: float = 1e-4
    expression: Callable | None = field(default=None, compare=False)
    equality: bool = False

    def __post_init__(self):
        try:
            kind = ConstraintKind(self.kind)
        except ValueError:
            raise InvalidInputError(f"constraint {self.name!r} (phase {self.phase!r}): unknown kind {self.kind!r}; "
                                    f"valid kinds: {', '.join(k.value for k in ConstraintKind)}") from None
        object.__setattr__(self, "kind", kind)
        if kind == ConstraintKind.USER:
            if not callable(self.expression):
                raise InvalidInputError(f"constraint {self.name!r} (phase {self.phase!r}): a user constraint needs an "
                                        f"expression(knot, target) callable, got {self.expression!r}")
            t = np.array(self.target, dtype=float, copy=True).reshape(-1)
        elif self.expression is not None or self.equality:
            raise InvalidInputError(f"constraint {self.name!r} (phase {self.phase!r}): expression and equality are "
                                    f"for {ConstraintKind.USER.value!r} constraints only, not {kind.value!r}")
        else:
            t = np.array(self.target, dtype=float, copy=True).reshape(kind.target_shape) if np.size(
                self.target) == int(np.prod(kind.target_shape)) else None
        if t is None:
            raise InvalidInputError(
                f"constraint {self.name!r}: target of a {kind.value} constraint must have shape {kind.target_shape}, "
                f"got {np.shape(self.target)}"
            )
        if not np.all(np.isfinite(t)):
            raise InvalidInputError(f"constraint {self.name!r}: target contains NaN or infinite values")
        t.setflags(write=False)
        object.__setattr__(self, "target", t)
        if self.where not in WHERE:
            raise InvalidInputError(f"constraint {self.name!r}: where must be one of {WHERE}, got {self.where!r}")
        if not (np.isfinite(self.tolerance) and self.tolerance >= 0):
            raise InvalidInputError(f"constraint {self.name!r}: tolerance must be >= 0, got {self.tolerance}")

    @property
    def is_equality(self) -> bool:
        """Whether the constraint's rows are equalities (``= 0``) rather than inequalities (``<= 0``)."""
        return self.equality if self.kind == ConstraintKind.USER else self.kind.is_equality

    @property
    def key(self) -> tuple:
        """Structure of the constraint without its numbers and round: equal keys build equal programs (a user
        constraint's key holds its expression and target size as well)."""
        key = (self.name.split("/", 1)[1] if self.name.startswith("round") else self.name, self.arm, self.phase,
               self.kind.value, self.where)
        if self.kind == ConstraintKind.USER:
            key += (self.expression, self.equality, self.target.size)
        return key


@dataclass(frozen=True)
class CostSpec(ConstraintSpec):
    """A user's cost term (kind ``USER``): ``weight · Σ_k ||expression(knot_k, target)||²`` over the knots of
    ``where`` in its phase, added to the optimiser's cost under its name (no constraint rows).

    A constraint factory returns it among its constraints. ``expression`` is as for a ``USER`` constraint
    (:mod:`lgp_binpick.motion.user_terms`); ``equality`` and ``tolerance`` are unused.

    Attributes:
        weight: the term's weight [1 / (the expression's unit)²]; part of the program's structure.
    """

    weight: float = 1.0

    def __post_init__(self):
        super().__post_init__()
        if self.kind != ConstraintKind.USER:
            raise InvalidInputError(f"cost {self.name!r} (phase {self.phase!r}): a cost term is a {ConstraintKind.USER.value!r} "
                                    f"expression, got kind {self.kind.value!r}")
        if not (np.isfinite(self.weight) and self.weight >= 0):
            raise InvalidInputError(f"cost {self.name!r} (phase {self.phase!r}): weight must be finite and >= 0, "
                                    f"got {self.weight}")

    @property
    def key(self) -> tuple:
        return (*super().key, "cost", float(self.weight))


@dataclass(frozen=True)
class PhaseContext:
    """What a constraint factory gets to build the constraints of one arm in one phase.

    Attributes:
        round_index: index of the pick round (the ``round{r}`` name prefix).
        arm: arm index; arm_name: its prefix (``a0``...).
        phase: the phase being translated.
        grasp: the arm's grasp in this round.
        cell: the cell description (:class:`~lgp_binpick.cell.CellSpec`).
        q_start: the arm's joints at the start of the round (7,) [rad].
        q_home: the arm's home configuration (7,) [rad].
    """

    round_index: int
    arm: int
    arm_name: str
    phase: str
    grasp: Grasp
    cell: object
    q_start: np.ndarray
    q_home: np.ndarray

    def name(self, what: str) -> str:
        """The full constraint name ``round{r}/{arm}/{what}``."""
        return f"round{self.round_index}/{self.arm_name}/{what}"

    def spec(self, what: str, kind: ConstraintKind, target, where: str = "end", tolerance: float = 1e-4) -> ConstraintSpec:
        """A :class:`ConstraintSpec` of this arm and phase named ``round{r}/{arm}/{what}``."""
        return ConstraintSpec(self.name(what), self.arm, self.phase, kind, target, where, tolerance)


#: A constraint factory: the constraints one phase puts on one arm.
ConstraintFactory = Callable[[PhaseContext], Sequence[ConstraintSpec]]


@dataclass(frozen=True)
class PhaseSpec:
    """One phase of a skeleton.

    Attributes:
        name: phase name (unique in the skeleton).
        constraints: factory of the constraints the phase puts on each active arm.
        moves: whether the arms move during the phase (False for gripper actions that hold still).
        gripper: ``"close"``, ``"open"`` or None: the gripper command at the phase.
    """

    name: str
    constraints: ConstraintFactory = field(default=lambda ctx: [], compare=False)
    moves: bool = True
    gripper: str | None = None

    def __post_init__(self):
        if self.gripper not in (None, "close", "open"):
            raise InvalidInputError(f"phase {self.name!r}: gripper must be 'close', 'open' or None, got {self.gripper!r}")


# ------------------------------------------------------------------------------------ default factories

#: Tube radius of the straight descend and lift [m].
LINE_TOLERANCE = 0.01


def _approach(ctx: PhaseContext) -> list[ConstraintSpec]:
    g = ctx.cell.gripper
    T = ctx.grasp.T_world_tcp(g.pregrasp_offset)
    return [
        ctx.spec("start", ConstraintKind.JOINT_STATE, ctx.q_start, where="start"),
        ctx.spec("pregrasp_position", ConstraintKind.TCP_POSITION, T[:3, 3], tolerance=1e-3),
        ctx.spec("pregrasp_axis", ConstraintKind.TCP_AXIS, T[:3, :3], tolerance=1e-2),
        ctx.spec("pregrasp_yaw", ConstraintKind.TCP_YAW, T[:3, :3], tolerance=1e-2),
    ]


def _descend(ctx: PhaseContext) -> list[ConstraintSpec]:
    line = np.concatenate([ctx.grasp.position, ctx.grasp.approach])
    return [ctx.spec("descend_line", ConstraintKind.TCP_LINE, line, where="path", tolerance=LINE_TOLERANCE)]


def _grasp(ctx: PhaseContext) -> list[ConstraintSpec]:
    T = ctx.grasp.T_world_tcp(0.0)
    return [
        ctx.spec("grasp_position", ConstraintKind.TCP_POSITION, T[:3, 3], tolerance=1e-3),
        ctx.spec("grasp_axis", ConstraintKind.TCP_AXIS, T[:3, :3], tolerance=1e-2),
        ctx.spec("grasp_yaw", ConstraintKind.TCP_YAW, T[:3, :3], tolerance=1e-2),
    ]


def lift_displacement(cell, grasp: Grasp) -> np.ndarray:
    """The TCP's displacement over the lift after ``grasp`` in ``cell`` (a :class:`~lgp_binpick.cell.CellSpec`):
    (3,) [m], ``gripper.lift_height`` up along the grasp's ``lift_direction`` ``d`` (straight up where it has
    none): ``lift_height / d_z * d``.

    The task level's lift configurations (:meth:`~lgp_binpick.task.actions.ActionSpace.lift_configuration`),
    this skeleton's ``lift`` phase and the round optimiser's ``vertical/lift`` rows (the line through the TCP at
    the grasp and at the lift waypoint) all follow it."""
    h = float(cell.gripper.lift_height)
    d = grasp.lift_direction
    if d is None:
        return np.array([0.0, 0.0, h])
    return h / float(d[2]) * np.asarray(d, float)


def _lift(ctx: PhaseContext) -> list[ConstraintSpec]:
    d = lift_displacement(ctx.cell, ctx.grasp)
    p = ctx.grasp.position + d
    line = np.concatenate([ctx.grasp.position, d / np.linalg.norm(d)])
    return [
        ctx.spec("lift_line", ConstraintKind.TCP_LINE, line, where="path", tolerance=LINE_TOLERANCE),
        ctx.spec("lift_position", ConstraintKind.TCP_POSITION, p, tolerance=1e-3),
    ]


def _place(ctx: PhaseContext) -> list[ConstraintSpec]:
    ctx.cell.require("drop_zone", "the place phase of a pick skeleton")
    zone = ctx.cell.arms[ctx.arm].drop_zone
    down = np.diag([1.0, -1.0, -1.0])  # TCP z pointing down
    box = np.array([zone.center[0], zone.center[1], zone.size[0] / 2, zone.size[1] / 2])
    return [
        ctx.spec("place_xy", ConstraintKind.TCP_XY_BOX, box, tolerance=1e-3),
        ctx.spec("place_height", ConstraintKind.TCP_HEIGHT, [zone.center[2] + ctx.cell.gripper.transfer_height],
                 tolerance=1e-3),
        ctx.spec("place_axis", ConstraintKind.TCP_AXIS, down, tolerance=1e-2),
    ]


def _retreat(ctx: PhaseContext) -> list[ConstraintSpec]:
    return [ctx.spec("home", ConstraintKind.JOINT_STATE, ctx.q_home, tolerance=1e-3)]


def pick_phases() -> list[PhaseSpec]:
    """The default phases of a pick round (names :data:`~lgp_binpick.types.PICK_PHASES`), see the module doc."""
    factories: dict[str, tuple[ConstraintFactory, bool, str | None]] = {
        "approach": (_approach, True, None),
        "descend": (_descend, True, None),
        "grasp": (_grasp, False, "close"),
        "lift": (_lift, True, None),
        "transfer": (lambda ctx: [], True, None),
        "place": (_place, False, "open"),
        "retreat": (_retreat, True, None),
    }
    return [PhaseSpec(n, *factories[n]) for n in PICK_PHASES]


# ------------------------------------------------------------------------------------------ skeleton


def _cell_spec(cell):
    """A CellSpec from a CellSpec, a Workcell (``.spec``) or a cell name."""
    if hasattr(cell, "spec") and hasattr(cell.spec, "arms"):
        return cell.spec
    if hasattr(cell, "arms") and hasattr(cell, "gripper"):
        return cell
    from lgp_binpick.cell import load_cell

    return load_cell(cell)


@dataclass(frozen=True)
class Skeleton:
    """The phases of one pick round and the named constraints they put on each active arm.

    Build it with :meth:`from_action`, or for a motion between joint configurations without any grasp with
    :func:`joint_to_joint`. Frozen: a different action is a different skeleton.

    Attributes:
        action: the joint action (one grasp or None per arm); None for a motion-only skeleton.
        phases: the phases, in order.
        constraints: every constraint of every active arm, in phase order.
        round_index: index of the round (the name prefix ``round{r}``).
        cell_name: name of the cell it was built for.
        motion_arms: the arms a motion-only skeleton (``action`` None) moves; empty otherwise.
    """

    action: JointAction | None
    phases: tuple[PhaseSpec, ...]
    constraints: tuple[ConstraintSpec, ...]
    round_index: int = 0
    cell_name: str = ""
    motion_arms: tuple[int, ...] = ()

    def __post_init__(self):
        if (self.action is None) != bool(self.motion_arms):
            raise InvalidInputError("a skeleton has either a joint action or (motion only) its motion_arms, "
                                    f"got action {self.action} and motion_arms {self.motion_arms}")
        names = [p.name for p in self.phases]
        if len(set(names)) != len(names) or not names:
            raise InvalidInputError(f"skeleton phases must be a non-empty list of unique names, got {names}")
        seen = set()
        for c in self.constraints:
            if c.name in seen:
                raise InvalidInputError(f"skeleton has two constraints named {c.name!r}")
            seen.add(c.name)
            if c.phase not in names:
                raise UnknownNameError("phase", c.phase, names)
            if c.arm not in self.arms:
                raise InvalidInputError(f"constraint {c.name!r} is on arm {c.arm}, which is not active {self.arms}")

    @classmethod
    def from_action(
        cls,
        action: JointAction,
        cell,
        q_start: np.ndarray | Mapping[int, np.ndarray] | None = None,
        round_index: int = 0,
        phases: Sequence[PhaseSpec] | None = None,
    ) -> Skeleton:
        """Translate a joint action into the skeleton of one pick round.

        Args:
            action: one grasp (or None) per arm of the cell.
            cell: a :class:`~lgp_binpick.cell.CellSpec`, a :class:`~lgp_binpick.workcell.Workcell` or a cell name.
            q_start: current joints, either the full configuration (7 * n_arms,) [rad] or a mapping
                arm -> (7,); home by default.
            round_index: round number for the constraint names.
            phases: the phases (default :func:`pick_phases`).

        Raises:
            InvalidInputError: an action with the wrong number of arms or no active arm, a bad ``q_start``.
        """
        spec = _cell_spec(cell)
        n = len(spec.arms)
        if len(action.grasps) != n:
            raise InvalidInputError(f"joint action has {len(action.grasps)} entries; cell {spec.name} has {n} arms")
        if not action.active_arms:
            raise InvalidInputError("joint action has no active arm (every grasp is None)")
        homes = [np.asarray(a.home, float) for a in spec.arms]
        if q_start is None:
            starts = homes
        elif isinstance(q_start, Mapping):
            starts = [np.asarray(q_start.get(k, homes[k]), float).reshape(-1) for k in range(n)]
        else:
            q = np.asarray(q_start, float).reshape(-1)
            if q.shape[0] != 7 * n:
                raise InvalidInputError(f"q_start has {q.shape[0]} entries; expected {7 * n} for cell {spec.name}")
            starts = [q[7 * k: 7 * k + 7] for k in range(n)]
        for k, s in enumerate(starts):
            if s.shape != (7,) or not np.all(np.isfinite(s)):
                raise InvalidInputError(f"q_start of arm {spec.arms[k].name} must be 7 finite numbers, got {s}")
        phases = tuple(pick_phases() if phases is None else phases)
        out: list[ConstraintSpec] = []
        for p in phases:
            for k in action.active_arms:
                ctx = PhaseContext(round_index, k, spec.arms[k].name, p.name, action.grasps[k], spec, starts[k], homes[k])
                for c in p.constraints(ctx):
                    if not isinstance(c, ConstraintSpec):
                        raise InvalidInputError(f"constraint factory of phase {p.name!r} returned {type(c).__name__}")
                    out.append(c)
        return cls(action, phases, tuple(out), round_index, spec.name)

    # ---------------------------------------------------------------------------------------- queries
    @property
    def arms(self) -> tuple[int, ...]:
        """The active arms (the joint action's, or a motion-only skeleton's ``motion_arms``)."""
        return self.action.active_arms if self.action is not None else self.motion_arms

    @property
    def phase_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.phases)

    @property
    def moving_phases(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.phases if p.moves)

    def phase(self, name: str) -> PhaseSpec:
        for p in self.phases:
            if p.name == name:
                return p
        raise UnknownNameError("phase", name, self.phase_names)

    def constraints_for(self, phase: str | None = None, arm: int | None = None) -> tuple[ConstraintSpec, ...]:
        """The constraints of one phase and/or arm (all by default)."""
        if phase is not None:
            self.phase(phase)
        return tuple(c for c in self.constraints if (phase is None or c.phase == phase) and (arm is None or c.arm == arm))

    def constraint(self, name: str) -> ConstraintSpec:
        for c in self.constraints:
            if c.name == name:
                return c
        raise UnknownNameError("constraint", name, [c.name for c in self.constraints])

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.constraints)

    @property
    def structure(self) -> tuple:
        """Everything but the numbers: skeletons with equal structure share one built program."""
        return (self.cell_name, self.arms, tuple((p.name, p.moves) for p in self.phases), tuple(c.key for c in self.constraints))

    def sub(self, phases: Sequence[str]) -> Skeleton:
        """The skeleton restricted to some phases (kept in skeleton order), e.g. ``("approach", "descend", "grasp")``."""
        for p in phases:
            self.phase(p)
        keep = tuple(p for p in self.phases if p.name in phases)
        return Skeleton(self.action, keep, tuple(c for c in self.constraints if c.phase in phases), self.round_index,
                        self.cell_name, self.motion_arms)

    def describe(self) -> list[dict]:
        """A JSON-friendly table of the constraints."""
        return [{"name": c.name, "arm": c.arm, "phase": c.phase, "kind": c.kind.value, "where": c.where}
                for c in self.constraints]


# ------------------------------------------------------------------------- motion-only (joint to joint)

#: Phase name of a joint-to-joint skeleton without via-points (with ``W`` via-points: ``move0`` ... ``moveW``).
MOVE_PHASE = "move"


def joint_to_joint(
    cell,
    q_start,
    q_goal,
    arms: Sequence[int] | None = None,
    tcp_waypoints: Sequence[Mapping[int, Sequence[float]] | Sequence[float]] | None = None,
    round_index: int = 0,
    goal_tolerance: float = 1e-3,
    waypoint_tolerance: float = 1e-3,
) -> Skeleton:
    """A motion-only skeleton: the arms from one joint configuration to another, through optional TCP
    via-points, under the paper's Eq. 1 (joint limits, velocity and acceleration limits, collisions are the
    optimiser's rows; no grasp, no gripper action).

    Phases: one moving phase ``move``, or with ``W`` via-points ``move0`` ... ``moveW``, via-point ``i``
    ending phase ``move{i}``. Constraints per arm (named ``round{r}/{arm}/...``):

    * ``start`` (``where="start"`` of the first phase): ``JOINT_STATE`` at the arm's part of ``q_start``;
    * ``via{i}`` (``end`` of phase ``move{i}``): ``TCP_POSITION`` at the via-point, for the arms it names;
    * ``goal`` (``end`` of the last phase): ``JOINT_STATE`` at the arm's part of ``q_goal``.

    Args:
        cell: a :class:`~lgp_binpick.cell.CellSpec`, a :class:`~lgp_binpick.workcell.Workcell` or a cell name.
        q_start, q_goal: the moving arms' joints, stacked in ``arms`` order (7 * len(arms),) [rad].
        arms: the moving arms (default: every arm of the cell); the others stay where the solve's ``q_rest``
            puts them (home by default).
        tcp_waypoints: via-points in order; each a mapping arm -> TCP position (3,) [m] (arms not named are
            free there), or with one moving arm a plain position (3,) [m].
        round_index: the ``round{r}`` name prefix.
        goal_tolerance: allowed error of the goal joints when a result is checked [rad].
        waypoint_tolerance: allowed distance of the TCP from a via-point when a result is checked [m].

    Raises:
        InvalidInputError: wrong sizes, non-finite values, unknown or repeated arms, a via-point naming an arm
            that does not move.
    """
    spec = _cell_spec(cell)
    n = len(spec.arms)
    arms = tuple(range(n)) if arms is None else tuple(int(a) for a in arms)
    if not arms or len(set(arms)) != len(arms) or any(not 0 <= a < n for a in arms):
        raise InvalidInputError(f"joint_to_joint: arms must be distinct indices of the {n} arms of cell "
                                f"{spec.name}, got {arms}")
    qs = {}
    for what, q in (("q_start", q_start), ("q_goal", q_goal)):
        q = np.asarray(q, float).reshape(-1)
        if q.shape[0] != 7 * len(arms) or not np.all(np.isfinite(q)):
            raise InvalidInputError(f"joint_to_joint: {what} must be {7 * len(arms)} finite numbers (7 per arm of "
                                    f"{arms}), got shape {q.shape}")
        qs[what] = q
    vias = _via_points(tcp_waypoints, arms)
    names = [MOVE_PHASE] if not vias else [f"{MOVE_PHASE}{i}" for i in range(len(vias) + 1)]
    phases = tuple(PhaseSpec(nm) for nm in names)
    out: list[ConstraintSpec] = []
    for i, a in enumerate(arms):
        prefix = f"round{round_index}/{spec.arms[a].name}/"
        out.append(ConstraintSpec(prefix + "start", a, names[0], ConstraintKind.JOINT_STATE,
                                  qs["q_start"][7 * i: 7 * i + 7], "start"))
        for j, via in enumerate(vias):
            if a in via:
                out.append(ConstraintSpec(prefix + f"via{j}", a, names[j], ConstraintKind.TCP_POSITION, via[a], "end",
                                          waypoint_tolerance))
        out.append(ConstraintSpec(prefix + "goal", a, names[-1], ConstraintKind.JOINT_STATE,
                                  qs["q_goal"][7 * i: 7 * i + 7], "end", goal_tolerance))
    return Skeleton(None, phases, tuple(out), round_index, spec.name, arms)


def _via_points(
    tcp_waypoints: Sequence[Mapping[int, Sequence[float]] | Sequence[float]] | None, arms: tuple[int, ...]
) -> list[dict[int, np.ndarray]]:
    """:func:`joint_to_joint`'s via-points checked, each as arm -> TCP position (3,) [m] of moving arms (a
    plain position belongs to the one moving arm).

    Raises:
        InvalidInputError: a via-point that names no arm or an arm that does not move, a non-finite position.
    """
    vias: list[dict[int, np.ndarray]] = []
    for i, wp in enumerate(tcp_waypoints or ()):
        if isinstance(wp, Mapping):
            items = dict(wp)
        elif len(arms) == 1:
            items = {arms[0]: wp}
        else:
            raise InvalidInputError(f"joint_to_joint: via-point {i} must map arms to TCP positions when "
                                    f"{len(arms)} arms move")
        via = {}
        for a, p in items.items():
            if a not in arms:
                raise InvalidInputError(f"joint_to_joint: via-point {i} names arm {a}, which does not move {arms}")
            p = np.asarray(p, float).reshape(-1)
            if p.shape != (3,) or not np.all(np.isfinite(p)):
                raise InvalidInputError(f"joint_to_joint: via-point {i} of arm {a} must be a finite (3,) position [m]")
            via[a] = p
        if not via:
            raise InvalidInputError(f"joint_to_joint: via-point {i} names no arm")
        vias.append(via)
    return vias
