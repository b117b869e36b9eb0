"""The loop's OMPL queries stop on a budget of collision checks; the wall-clock cap only marks (``capped``).

Whole small episodes (kinematic world, oracle grasps) on the four-arm cell, whose rounds sample some of
their segments: the record's per-round ``capped`` counts the queries the cap stopped, the episode's
``capped`` is their sum, and a record with none does not depend on the machine's speed.
"""

from __future__ import annotations

import pytest

from lgp_binpick.errors import InvalidInputError
from lgp_binpick.loop.config import ExecutionConfig, MotionConfig, PerceptionConfig, PipelineConfig
from lgp_binpick.loop.pipeline import Pipeline
from lgp_binpick.problem_sizes import load_sized_problem


def _episode(seed: int, **config):
    problem = load_sized_problem("four_arm", seed, "panda_quad", None, None)
    cfg = PipelineConfig(perception=PerceptionConfig(grasps="oracle"), motion=MotionConfig(planner="sampling", **config),
                         execution=ExecutionConfig("kinematic"))
    pipe = Pipeline(problem, cfg, seed * 1000)
    return pipe, pipe.run()


def test_a_tiny_cap_is_counted_per_round_and_per_episode():
    """With a 1 microsecond cap every OMPL query of the episode is stopped by the clock (bins 0 and 1 of
    ``four_arm`` sample segments in their rounds): each is counted in its round, the episode's count is
    their sum, and with the default cap none is."""
    total = 0
    for seed in (0, 1):
        pipe, rec = _episode(seed, sampling_time_limit=1e-6)
        d = rec.to_dict(timings=False)
        assert d["capped"] == sum(r.capped for r in rec.rounds_detail) == sum(r["capped"] for r in d["rounds_detail"])
        assert d["capped"] == pipe._linear.capped
        total += d["capped"]
        _, normal = _episode(seed)
        assert normal.to_dict()["capped"] == 0
    assert total > 0


def test_the_sampling_budget_is_validated():
    for bad in (0, -1, 2.5, True):
        with pytest.raises(InvalidInputError, match="sampling_checks"):
            PipelineConfig(motion=MotionConfig(sampling_checks=bad))
    for bad in (0.0, -1.0, float("inf")):
        with pytest.raises(InvalidInputError, match="sampling_time_limit"):
            PipelineConfig(motion=MotionConfig(sampling_time_limit=bad))
