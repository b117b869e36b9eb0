"""The round optimiser's hold times against the MuJoCo gripper: the fingers reach the object within the close
hold, a lift after it holds the object at the full limits, and the released object is out of the fingers within
the open hold."""

from __future__ import annotations

import math

import pytest

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.motion.round_optimizer import RoundOptimizerConfig
from lgp_binpick.objects import STANDINS
from lgp_binpick.sim.executor import ExecutorConfig
from lgp_binpick.sim.gripper_timing import grip_survey, measure_grip


def test_the_measured_gripper_fits_in_the_round_optimisers_holds(dual):
    cfg = RoundOptimizerConfig()
    assert ExecutorConfig().gripper_time <= cfg.close_hold
    runs = grip_survey(dual, ("banana", "large_clamp"), dict(STANDINS), (0, 1), close_holds=(cfg.close_hold,))
    assert len(runs) == 4
    for r in runs:
        assert r.close_contact_s < cfg.close_hold, r
        assert r.held, r  # lifted and carried to the drop zone time-optimally at the full limits
        assert r.slip < 0.03, r  # it stays in the hand (a dropped object moves by tens of centimetres)
        assert not math.isnan(r.open_release_s) and r.open_release_s < cfg.open_hold, r


def test_bad_measurement_settings_are_refused(dual):
    with pytest.raises(InvalidInputError, match="carry_scale"):
        measure_grip(dual, "banana", dict(STANDINS), 0, carry_scale=0.0)
    with pytest.raises(InvalidInputError, match="close_hold"):
        measure_grip(dual, "banana", dict(STANDINS), 0, close_hold=-1.0)
