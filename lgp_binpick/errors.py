"""Exceptions of lgp_binpick.

One base class, :class:`LgpError`, with subclasses that carry the context a user needs to fix the input
(the valid names, the file and field, the arm and joint). Bad input raises; an expected algorithmic failure
(a planner timeout, an infeasible program, an unreachable pose in IK) is a failed *result*, not an exception.
"""

from __future__ import annotations

from collections.abc import Iterable


class LgpError(Exception):
    """Base class of every error the library raises on purpose."""


class UnknownNameError(LgpError, KeyError):
    """A name (cell, problem, policy, planner, object, arm...) that is not known.

    Attributes:
        kind: what was looked up, e.g. ``"cell"``.
        name: the name that was given.
        valid: the names that would have been accepted.
    """

    def __init__(self, kind: str, name: str, valid: Iterable[str]):
        self.kind = kind
        self.name = name
        self.valid = sorted(valid)
        super().__init__(f"unknown {kind} {name!r}; valid {kind}s: {', '.join(self.valid) or '(none)'}")

    def __str__(self) -> str:  # KeyError would quote the message
        return self.args[0]


class CellFileError(LgpError, ValueError):
    """A malformed cell file: names the file and the field."""

    def __init__(self, path: str, field: str, message: str):
        self.path = str(path)
        self.field = field
        super().__init__(f"{self.path}: field {field!r}: {message}")


class ProblemError(LgpError, ValueError):
    """A problem definition that cannot be built (bad file, objects off the table, NaN poses...)."""


class InvalidInputError(LgpError, ValueError):
    """Numerical input of the wrong shape, with NaNs, or outside its valid range."""


class JointLimitError(InvalidInputError):
    """A configuration outside the joint limits; names the arm and joint."""


class CollisionError(InvalidInputError):
    """A start or goal configuration in collision; names the colliding bodies."""


class SimulationError(LgpError, RuntimeError):
    """The physics simulation became unstable (NaN state, MuJoCo warnings)."""


class MissingSectionError(CellFileError):
    """A cell without the section (``bin``, ``camera``, ``drop_zone``) that a stage needs: names the file,
    the section and the stage."""


class ProblemFileError(ProblemError):
    """A malformed problem file (TOML): names the file, the key and what is valid."""

    def __init__(self, path: str, field: str, message: str):
        self.path = str(path)
        self.field = field
        super().__init__(f"{self.path}: key {field!r}: {message}")
