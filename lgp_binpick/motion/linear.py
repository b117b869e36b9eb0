"""The loop's round planner: straight joint-space segments between IK waypoints, OMPL where they collide.

The checks of its settings (:func:`check_sampling_budget`, :func:`check_sampling_resolution`,
:func:`check_carry_speed`) are shared with :class:`~lgp_binpick.loop.config.MotionConfig`.
"""

from __future__ import annotations

import numpy as np

from lgp_binpick.errors import InvalidInputError


def check_sampling_budget(checks: int, time_limit: float) -> None:
    """Raise unless ``checks`` is a positive integer [collision checks] and ``time_limit`` a positive number
    of seconds (``MotionConfig.sampling_checks``, ``sampling_time_limit``)."""
    if not isinstance(checks, int | np.integer) or isinstance(checks, bool) or checks < 1:
        raise InvalidInputError(f"sampling_checks must be a positive integer count of collision checks, got {checks!r}")
    if not (np.isfinite(time_limit) and time_limit > 0):
        raise InvalidInputError(f"sampling_time_limit must be a positive number of seconds (the wall-clock cap), got {time_limit}")


def check_sampling_resolution(resolution: float | None) -> None:
    """Raise :class:`~lgp_binpick.errors.InvalidInputError` unless ``resolution`` is None or a joint step > 0
    [rad] (``MotionConfig.sampling_resolution``, ``LinearRoundPlanner(sampling_resolution=...)``)."""
    if resolution is not None and not (np.isfinite(resolution) and resolution > 0):
        raise InvalidInputError(f"sampling_resolution must be a joint step > 0 [rad] or None, got {resolution}")


def check_carry_speed(carry_speed: float | None) -> None:
    """Raise :class:`~lgp_binpick.errors.InvalidInputError` unless ``carry_speed`` is None or a fraction of
    the joint limits in (0, 1] (``MotionConfig.carry_speed``, ``LinearRoundPlanner(carry_speed=...)``)."""
    if carry_speed is not None and not (np.isfinite(carry_speed) and 0.0 < carry_speed <= 1.0):
        raise InvalidInputError(f"carry_speed must be a fraction of the limits in (0, 1] or None, got {carry_speed}")


