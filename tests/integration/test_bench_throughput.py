"""``lgp-binpick bench throughput``: the issue's keys, consistent with each other, and a timeline figure."""

from __future__ import annotations

import json

import pytest

from lgp_binpick.cli import main
from lgp_binpick.commands.bench_throughput import RUN_KEYS


def _run(capsys, *argv):
    rc = main(list(argv))
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_bench_throughput_writes_the_runs_and_the_timeline(capsys, tmp_path):
    rc, out, err = _run(capsys, "bench", "throughput", "--cell", "panda_dual", "--problem", "centred", "--seeds", "0",
                        "--max-rounds", "1", "--paired", "--out", str(tmp_path))
    assert rc == 0, err
    data = json.loads((tmp_path / "throughput.json").read_text())
    assert json.loads(out) == data
    assert (tmp_path / "throughput.png").stat().st_size > 1000
    runs = {r["planner"]: r for r in data["runs"]}
    assert list(runs) == ["round", "sampling"]
    for r in data["runs"]:
        assert tuple(r) == RUN_KEYS
        assert (r["cell"], r["problem"], r["policy"], r["seeds"], r["objects"], r["rounds"]) == (
            "panda_dual", "centred", "kinematic", [0], 10, 1)
        assert 0 <= r["picks"] <= 2 and r["exec_s"] > r["round_s_median"] > 0
        total = r["exec_s"] + r["critical_planning_s"]
        # the JSON rounds the times to 1 ms and the rates to 0.1 per hour
        assert r["picks_per_hour"] == pytest.approx(r["picks"] / total * 3600, rel=1e-3, abs=0.1)
        assert r["picks_per_hour_exec"] == pytest.approx(r["picks"] / r["exec_s"] * 3600, rel=1e-3, abs=0.1)
        assert abs(r["ratio_to_bound_median"] - r["round_s_median"] / r["bound_s_median"]) < 1e-3  # one round
        assert set(r["phase_s_median"]) == {"approach", "descend", "grasp", "lift", "transfer", "place", "retreat"}
        assert 0 <= r["collisions_unreported"] <= r["collisions"] and r["carried_contacts"] >= 0
    assert runs["sampling"]["nlp_ms_median"] is None and runs["sampling"]["fallbacks"] == {}
    rr = runs["round"]
    assert rr["nlp_success_rate"] is not None and sum(rr["fallbacks"].values()) <= 1
    # the bound is the same waypoints' rest-to-rest time: the half-speed plan is slower than it, by about 2x
    assert runs["sampling"]["ratio_to_bound_median"] > 1.5
    # --paired adds its section and leaves the runs as they are: the round planner's one round, paired
    paired = data["paired"]
    assert (paired["reference"], paired["baseline"], paired["seeds"], paired["rounds"]) == ("round", "sampling", [0], 1)
    assert paired["planners"]["round"]["picked"] == rr["picks"]
    assert paired["planners"]["round"]["collisions"] == rr["collisions"]
    assert paired["planners"]["round"]["carried_contacts"] == rr["carried_contacts"]
    assert [(p["seed"], p["round"]) for p in paired["pairs"]] == [(0, 0)] * paired["planners"]["round"]["grasps"]


def test_bench_throughput_bad_input_names_what_is_valid(capsys, tmp_path):
    rc, _, err = _run(capsys, "bench", "throughput", "--planners", "round,fastest", "--out", str(tmp_path))
    assert rc == 2 and "fastest" in err and "sampling" in err
    rc, _, err = _run(capsys, "bench", "throughput", "--planners", "round,round", "--out", str(tmp_path))
    assert rc == 2 and "each once" in err
    rc, _, err = _run(capsys, "bench", "throughput", "--max-rounds", "0", "--out", str(tmp_path))
    assert rc == 2 and "--max-rounds" in err


def _config(planner: str, rounds: int):
    from lgp_binpick.loop.config import ExecutionConfig, MotionConfig, PerceptionConfig, PipelineConfig

    return PipelineConfig(perception=PerceptionConfig(grasps="detector"), motion=MotionConfig(planner=planner),
                          execution=ExecutionConfig(executor="mujoco", early_image=True, overlap=True), max_rounds=rounds)


def _pipeline(planner: str, rounds: int, seed: int = 0):
    from lgp_binpick.loop.pipeline import Pipeline
    from lgp_binpick.problem_catalog import load_sized_problem
    from lgp_binpick.seeds import episode_seed

    return Pipeline(load_sized_problem("centred", seed, "panda_dual", None, None), _config(planner, rounds),
                    episode_seed(seed, 0))


def test_paired_rounds_start_from_one_state_and_leave_the_episode_unchanged():
    import numpy as np

    from lgp_binpick.commands.bench_throughput import PAIR_OUTCOMES, PAIRED_KEYS, pair_episode, paired_summary

    pipe = _pipeline("round", 2)
    world = pair_episode(pipe)
    rec = pipe.run()
    pairs = world.pairs_of(0, rec)
    assert [p.index for p in pairs] == [r.index for r in rec.executed] and len(pairs) == 2
    for p in pairs:
        # both plans start from bit-identical MuJoCo states
        assert p.start_qpos["round"].tobytes() == p.start_qpos["sampling"].tobytes()
        assert set(p.outcomes) == {"round", "sampling"} and all(o in PAIR_OUTCOMES for v in p.outcomes.values() for o in v)
        # a half-speed min-jerk plan with a return home against one time-optimal NLP with parked arms
        assert p.exec_s["sampling"] > 1.5 * p.exec_s["round"] > 0
    # the episode goes on with the reference plan: the same record as an unpaired run of the same seed
    assert rec.fingerprint() == _pipeline("round", 2).run().fingerprint()
    # an independent truth for the baseline: in round 0 both planners start at home from the same settled bin and
    # choose the same joint action, so the sampling planner's own first round is the paired baseline's execution
    first = _pipeline("sampling", 1).run().rounds_detail[0]
    assert first.arms == pairs[0].arms
    assert first.success == tuple(o == "picked" for o in pairs[0].outcomes["sampling"])
    assert first.exec_s == pytest.approx(pairs[0].exec_s["sampling"], abs=1e-9)
    assert len(first.collisions) == len(pairs[0].collisions["sampling"])
    assert len(first.carried_contacts) == len(pairs[0].carried["sampling"])
    summary = paired_summary(pairs, [0])
    for name, c in summary["planners"].items():
        assert tuple(c) == PAIRED_KEYS
        assert c["grasps"] == c["picked"] + c["dropped"] + c["slipped"] == sum(len(p.arms) for p in pairs)
        assert c["picked"] == sum(o == "picked" for p in pairs for o in p.outcomes[name])
    assert summary["planners"]["round"]["picked"] == sum(len(r.picked) for r in rec.executed)
    d = summary["discordant"]
    rows = summary["pairs"]
    assert d["picked_by_round_only"] == sum(r["outcome"]["round"] == "picked" != r["outcome"]["sampling"] for r in rows)
    assert d["picked_by_sampling_only"] == sum(r["outcome"]["sampling"] == "picked" != r["outcome"]["round"] for r in rows)
    assert 0.0 <= d["sign_test_p"] <= 1.0
    assert np.isfinite(summary["planners"]["sampling"]["exec_s_per_round_median"])


def test_bench_throughput_paired_needs_both_planners(capsys, tmp_path):
    rc, _, err = _run(capsys, "bench", "throughput", "--paired", "--planners", "round", "--out", str(tmp_path))
    assert rc == 2 and "--paired" in err and "sampling" in err
