"""The hard-motion table's lower bound of a motion's duration against TOPPRA on one joint (analytic)."""

from __future__ import annotations

import numpy as np
import pytest

from lgp_binpick.commands.bench_family import duration_lower_bound
from lgp_binpick.motion.retime import RetimeConfig, retime
from lgp_binpick.types import JointPath


@pytest.mark.parametrize("distance", [0.05, 0.4, 1.5])
def test_lower_bound_is_the_slowest_joints_bang_coast_bang_time(dual, distance):
    """One joint alone: the bound is D/v + v/a (or 2 sqrt(D/a) without a coast), and TOPPRA's time-optimal
    retiming of that straight motion reaches it; adding a shorter move of another joint does not change it."""
    i = 1  # a0's shoulder
    v, a = dual.velocity_limit[i], dual.acceleration_limit[i]
    q0 = dual.q_home.copy()
    q1 = q0.copy()
    q1[i] += distance
    expected = distance / v + v / a if distance > v * v / a else 2 * np.sqrt(distance / a)
    assert duration_lower_bound(dual, q0, q1) == pytest.approx(expected, rel=1e-12)
    q2 = q1.copy()
    q2[9] += 0.5 * distance * dual.velocity_limit[9] / v  # a1's elbow, a shorter time alone
    assert duration_lower_bound(dual, q0, q2) == pytest.approx(expected, rel=1e-12)
    arms = (0, 1)
    t = retime(dual, JointPath(arms, np.vstack([q0, q1])), config=RetimeConfig(min_grid=400)).trajectory.duration
    assert expected <= t + 1e-3 and t == pytest.approx(expected, rel=0.02)
