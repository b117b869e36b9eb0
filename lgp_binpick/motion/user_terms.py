"""User-defined constraints in the trajectory program: what a user's CasADi expression sees at one knot.

A :class:`~lgp_binpick.skeleton.ConstraintSpec` of kind ``USER`` carries ``expression(knot, target)``, a
function the user writes in CasADi. :class:`~lgp_binpick.motion.optimize.TrajectoryOptimizer` calls it once per
knot the constraint applies to (``where``: ``"start"``, ``"end"`` or every knot of the phase, ``"path"``) while
it builds the program, with a :class:`Knot` (the symbols of that knot) and the spec's ``target`` as a CasADi
parameter vector (so that new numbers are a new solve, not a new build). The expression returns a column of
residuals, ``= 0`` rows when the spec's ``equality`` is set and ``<= 0`` rows otherwise; each row is named by the
spec's name, so a violated user constraint is reported like any other (``round0/a0/above_plane``).

Examples (``R``, ``p``: the TCP rotation R_world_tcp and position [m] of the constraint's arm)::

    # tool above the plane z = target[0]: target[0] - p_z <= 0
    lambda k, t: t[0] - k.tcp_position()[2]
    # keep a cup upright: the TCP approach axis within acos(target[0]) of straight down
    lambda k, t: t[0] + k.tcp_rotation()[2, 2]

The expression may use any active arm of the skeleton (``k.q(arm)``, ``k.tcp_position(arm)``), which is how two
arms are tied together (the handover's relative pose). It is checked when the program is built: an exception
inside it, a result that is not a CasADi column, or an arm that the skeleton does not move raise
:class:`~lgp_binpick.errors.InvalidInputError` naming the constraint and its phase.
"""

from __future__ import annotations

from collections.abc import Callable

import casadi as cs

from lgp_binpick.errors import InvalidInputError


class Knot:
    """The CasADi symbols of one knot of the program, as a user's expression sees them.

    Attributes:
        index: knot index in the program (0 = start).
        arm: the arm of the constraint being built (the default of every method).
        arms: the arms the program moves (the skeleton's active arms).
        phase_start, phase_end: the first and last knot of the constraint's phase (for a phase that does not
            move, both are the knot where the moving phase before it ends).
    """

    def __init__(self, index: int, arm: int, arms: tuple[int, ...], q_fn: Callable, tcp_fn: Callable, where: str = "",
                 phase_start: int | None = None, phase_end: int | None = None):
        self.index = int(index)
        self.arm = int(arm)
        self.arms = tuple(arms)
        self.phase_start = self.index if phase_start is None else int(phase_start)
        self.phase_end = self.index if phase_end is None else int(phase_end)
        self._q, self._tcp, self._where = q_fn, tcp_fn, where

    def at(self, index: int) -> Knot:
        """The same view at another knot of the constraint's phase (e.g. ``knot.at(knot.phase_start)``: "hold
        still during the phase" is ``knot.q(a) - knot.at(knot.phase_start).q(a) = 0``)."""
        if not self.phase_start <= int(index) <= self.phase_end:
            raise InvalidInputError(f"{self._where}: knot {index} is outside its phase "
                                    f"({self.phase_start}..{self.phase_end})")
        return Knot(index, self.arm, self.arms, self._q, self._tcp, self._where, self.phase_start, self.phase_end)

    def _check(self, arm: int | None) -> int:
        a = self.arm if arm is None else int(arm)
        if a not in self.arms:
            raise InvalidInputError(f"{self._where}: arm {a} is not moved by the skeleton (active arms {self.arms})")
        return a

    def q(self, arm: int | None = None) -> cs.SX:
        """Joints (7, 1) of ``arm`` (the constraint's arm by default) [rad]."""
        a = self._check(arm)
        return self._q(self.index, a)

    def tcp_position(self, arm: int | None = None) -> cs.SX:
        """TCP position (3, 1) in the world [m]."""
        a = self._check(arm)
        return self._tcp(self.index, a)[1]

    def tcp_rotation(self, arm: int | None = None) -> cs.SX:
        """TCP rotation R_world_tcp (3, 3): columns x (along the fingers' face), y (closing direction), z
        (approach axis)."""
        a = self._check(arm)
        return self._tcp(self.index, a)[0]


def user_rows(spec, knot: Knot, target: cs.SX) -> cs.SX:
    """The residual column of a ``USER`` constraint at one knot (see the module docstring).

    Raises:
        InvalidInputError: the expression raised, returned something that is not a non-empty CasADi column,
            or used an arm the skeleton does not move; the message names the constraint and its phase.
    """
    where = f"user constraint {spec.name!r} of phase {spec.phase!r}"
    knot._where = where
    try:
        e = spec.expression(knot, target)
    except InvalidInputError:
        raise
    except Exception as exc:  # the user's code: report it with its name and phase
        raise InvalidInputError(f"{where}: the expression raised {type(exc).__name__}: {exc}") from exc
    if isinstance(e, int | float):
        e = cs.SX(e)
    if not isinstance(e, cs.SX | cs.MX | cs.DM):
        raise InvalidInputError(f"{where}: the expression must return a CasADi column (SX), got {type(e).__name__}")
    e = cs.SX(e) if isinstance(e, cs.DM) else e
    if e.numel() == 0:
        raise InvalidInputError(f"{where}: the expression returned no rows")
    if e.shape[1] != 1:
        if e.shape[0] == 1:
            e = e.T
        else:
            raise InvalidInputError(f"{where}: the expression must return a column, got shape {e.shape}")
    return e
