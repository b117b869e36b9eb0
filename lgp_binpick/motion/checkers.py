"""The collision checkers of the loop's motion planning: margins between arms and walls, carried objects.

:func:`check_margins` validates the safety margins (``MotionConfig.arm_margin``, ``wall_margin``).
"""

from __future__ import annotations

import numpy as np

from lgp_binpick.errors import InvalidInputError


def check_margins(arm_margin: float, wall_margin: float) -> None:
    """Raise :class:`~lgp_binpick.errors.InvalidInputError` unless both safety margins are finite distances
    >= 0 [m] (``MotionConfig``, :func:`~lgp_binpick.pipeline.planning_checker`, :func:`~lgp_binpick.pipeline.carrying_checker`)."""
    for name, m in (("arm_margin", arm_margin), ("wall_margin", wall_margin)):
        if not (np.isfinite(m) and m >= 0):
            raise InvalidInputError(f"{name} must be a finite distance >= 0 [m], got {m}")


