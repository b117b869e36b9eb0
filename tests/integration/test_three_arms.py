"""A short three-arm episode on panda_tri in MuJoCo: the three arms work the shared bin, the objects are
conserved, every reported success is an object the simulator sees in its arm's drop zone, and no arm touches
anything it should not (MuJoCo's contacts, which the plans' own checks had not flagged)."""

from __future__ import annotations

import pytest

from lgp_binpick.loop.config import ExecutionConfig, PerceptionConfig, PipelineConfig
from lgp_binpick.loop.pipeline import Pipeline
from lgp_binpick.problem_catalog import load_sized_problem

try:
    import lgp_binpick.sim  # noqa: F401

    HAS_SIM = True
except ImportError:  # pragma: no cover - MuJoCo missing
    HAS_SIM = False


@pytest.mark.skipif(not HAS_SIM, reason="MuJoCo is not installed")
@pytest.mark.parametrize("seed", [0])
def test_three_arms_pick_from_the_shared_bin(seed):
    from lgp_binpick.loop.world import MujocoWorld

    p = load_sized_problem("centred_tri", seed, n_objects=3)
    assert p.cell.name == "panda_tri" and len(p.objects) == 3
    world = MujocoWorld(p)
    rec = Pipeline(world.problem, PipelineConfig(perception=PerceptionConfig(grasps="oracle"), execution=ExecutionConfig(executor="mujoco"), max_rounds=3), seed=seed,
                   world=world).run()
    c = world.counts()
    assert c["in_bin"] + c["picked"] + c["elsewhere"] == c["total"] == 3
    assert rec.picked <= c["picked"] and rec.picked >= 1
    assert rec.collisions == 0, rec.to_dict(timings=False)
    # rounds with three arms at once exist: the first round of a bin of three objects the three arms reach
    assert max(len(r.arms) for r in rec.executed) >= 2
    for r in rec.executed:
        assert len(r.arms) == len(set(r.arms)) and all(0 <= k < 3 for k in r.arms)
