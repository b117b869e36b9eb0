"""The deferred release judgement (``ExecutionConfig.defer_release``): where nothing else moves it judges
what the settle judges, the episode's last release is judged in a final settle, and the records reproduce.

Truths: the same round executed with the settle (the executor's default) from the same MuJoCo state, and
the world's own object fates at the end of the episode.
"""

from __future__ import annotations

import numpy as np
import pytest

from lgp_binpick.loop.config import ExecutionConfig, MotionConfig, PerceptionConfig, PipelineConfig
from lgp_binpick.loop.pipeline import Pipeline
from lgp_binpick.objects import STANDINS
from lgp_binpick.problem_catalog import load_sized_problem
from lgp_binpick.sim.executor import ExecutionStatus, Executor, ExecutorConfig
from lgp_binpick.sim.settle import single_object_problem
from lgp_binpick.sim.simple_plan import choose_grasp, simple_pick_round


@pytest.mark.parametrize("kind, seed", [("screwdriver", 0), ("adjustable_wrench", 1), ("banana", 2)])
def test_a_deferred_release_judged_in_a_final_settle_is_the_settled_judgement(dual, kind, seed):
    """One object picked by arm 0, once with the settle and once deferred and then settled with
    :meth:`Executor.settle_pending`: the same outcome, fates and poses, judged at the same instant; before the
    judgement nothing counts as picked."""
    p = single_object_problem(dual.spec, kind, dict(STANDINS), seed)
    runs = {}
    for defer in (False, True):
        ex = Executor.from_problem(p)
        g, w = choose_grasp(ex.scene, p.grasps())
        plan = simple_pick_round(dual, {0: g}, widths={0: w}).plan
        res = ex.execute(plan, defer_release=defer)
        runs[defer] = (ex, res)
    (ex0, settled), (ex1, pending) = runs[False], runs[True]
    assert settled.status is not ExecutionStatus.PENDING and not ex0.pending
    assert pending.status is ExecutionStatus.PENDING and not pending.success and pending.n_picked == 0
    assert all(a.pending and a.failure is None and not a.released_in_zone for a in pending.arms)
    assert ex1.pending == (pending.index,)
    cfg = ex1.config
    # the round ends after its still; the rest of the settle comes later
    assert pending.sim_time == pytest.approx(settled.sim_time - cfg.settle_time + cfg.release_still, abs=1e-9)
    judged, settle_s = ex1.settle_pending()
    assert settle_s == pytest.approx(cfg.settle_time - cfg.release_still, abs=1e-9) and not ex1.pending
    assert len(judged) == 1 and judged[0].index == pending.index and judged[0].during is None
    j = judged[0]
    assert j.time == pytest.approx(float(ex0.scene.data.time), abs=1e-12)
    for a, b in zip(settled.arms, j.arms, strict=True):
        assert (a.success, a.lifted, a.released_in_zone, a.lost_phase, a.closed_on) == \
               (b.success, b.lifted, b.released_in_zone, b.lost_phase, b.closed_on)
        assert not b.pending
    assert j.fates == settled.fates and j.counts == settled.counts
    for i in settled.poses:
        np.testing.assert_allclose(j.poses[i], settled.poses[i], atol=1e-12)
    assert tuple((c.body1, c.body2) for c in j.collisions) == tuple((c.body1, c.body2) for c in settled.collisions
                                                                    if c.phase == "settle")
    assert ex1.settle_pending() == ((), 0.0)  # nothing left


def _episode(defer: bool):
    prob = load_sized_problem("centred", 1, "panda_dual", None, None)
    cfg = PipelineConfig(perception=PerceptionConfig(grasps="oracle"), motion=MotionConfig(planner="round"),
                         execution=ExecutionConfig("mujoco", defer_release=defer), max_rounds=2)
    return Pipeline(prob, cfg, 1000).run()


def test_deferred_releases_are_judged_a_round_later_or_at_the_end_and_reproduce():
    """Two rounds in MuJoCo with the release deferred, twice: the same fingerprint; the first round judged
    during the second, the last in the final settle (its time in ``exec_s``), none left pending; the picks are
    what the world has in the zones. The first round (the same plan without it) is shorter by the settle less
    the still (``ExecutorConfig.release_still``)."""
    a, b, off = _episode(True), _episode(True), _episode(False)
    assert a.fingerprint() == b.fingerprint()
    moved = a.moved
    assert len(moved) == 2 and all(r.status == "executed" for r in moved)
    assert [r.release for r in moved] == ["next_round", "final_settle"]
    assert all(r.release == "settled" for r in off.moved)
    assert a.final_counts["picked"] == a.picked == sum(len(r.picked) for r in moved)
    for r in moved:
        assert set(r.picked) <= {o for o, up in zip(r.objects, r.lifted, strict=True) if up}
    cfg = ExecutorConfig()
    assert moved[0].objects == off.moved[0].objects
    assert moved[0].exec_s == pytest.approx(off.moved[0].exec_s - cfg.settle_time + cfg.release_still, abs=1e-9)
    # the last round: its segments, its still and the rest of the settle in the final one, as a settled round's
    assert moved[1].exec_s - cfg.settle_time > 1.0
