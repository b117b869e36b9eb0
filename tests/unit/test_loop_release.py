"""The deferred release's record fields: what the gripper held, the release state, and the bad settings."""

from __future__ import annotations

import pytest

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.loop.config import ExecutionConfig, PipelineConfig
from lgp_binpick.loop.records import RELEASE_STATES, RoundRecord


def test_held_is_lifted_and_not_lost_before_the_open():
    r = RoundRecord(0, "executed", arms=(0, 1), lifted=(True, True), lost_phase=(None, "transfer"), release="pending")
    assert r.held == (0,)
    assert RoundRecord(0, "executed", arms=(0, 1), lifted=(False, True)).held == (1,)
    assert RoundRecord(0, "no_grasp").held == ()
    assert r.release in RELEASE_STATES and RoundRecord(0, "executed").release == "settled"


def test_a_pending_record_reads_back_equal():
    r = RoundRecord(3, "executed", arms=(1,), success=(False,), lifted=(True,), lost_phase=(None,), release="pending")
    assert RoundRecord.from_json(r.to_json()) == r


def test_the_option_is_a_documented_field_and_its_default_is_off():
    assert ExecutionConfig().defer_release is False
    assert PipelineConfig().with_overrides({"execution.defer_release": "true"}).execution.defer_release is True


def test_a_still_longer_than_the_settle_is_refused():
    from lgp_binpick.sim.executor import ExecutorConfig

    with pytest.raises(InvalidInputError):
        ExecutorConfig(release_still=0.7, settle_time=0.6)
    with pytest.raises(InvalidInputError):
        ExecutorConfig(release_still=-0.1)
