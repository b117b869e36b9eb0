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
                        "--max-rounds", "1", "--out", str(tmp_path))
    assert rc == 0, err
    data = json.loads((tmp_path / "throughput.json").read_text())
    assert json.loads(out) == data
    assert (tmp_path / "throughput.png").stat().st_size > 1000
    runs = {r["planner"]: r for r in data["runs"]}
    assert list(runs) == ["round", "sampling"]
    for r in data["runs"]:
        assert tuple(r) == RUN_KEYS
        assert (r["cell"], r["problem"], r["seeds"], r["objects"], r["rounds"]) == ("panda_dual", "centred", [0], 10, 1)
        assert 0 <= r["picks"] <= 2 and r["exec_s"] > r["round_s_median"] > 0
        total = r["exec_s"] + r["critical_planning_s"]
        # the JSON rounds the times to 1 ms and the rates to 0.1 per hour
        assert r["picks_per_hour"] == pytest.approx(r["picks"] / total * 3600, rel=1e-3, abs=0.1)
        assert r["picks_per_hour_exec"] == pytest.approx(r["picks"] / r["exec_s"] * 3600, rel=1e-3, abs=0.1)
        assert abs(r["ratio_to_bound_median"] - r["round_s_median"] / r["bound_s_median"]) < 1e-3  # one round
        assert set(r["phase_s_median"]) == {"approach", "descend", "grasp", "lift", "transfer", "place", "retreat"}
        assert 0 <= r["collisions_unreported"] <= r["collisions"]
    assert runs["sampling"]["nlp_ms_median"] is None and runs["sampling"]["fallbacks"] == {}
    rr = runs["round"]
    assert rr["nlp_success_rate"] is not None and sum(rr["fallbacks"].values()) <= 1
    # the bound is the same waypoints' rest-to-rest time: the half-speed plan is slower than it, by about 2x
    assert runs["sampling"]["ratio_to_bound_median"] > 1.5


def test_bench_throughput_bad_input_names_what_is_valid(capsys, tmp_path):
    rc, _, err = _run(capsys, "bench", "throughput", "--planners", "round,fastest", "--out", str(tmp_path))
    assert rc == 2 and "fastest" in err and "sampling" in err
    rc, _, err = _run(capsys, "bench", "throughput", "--planners", "round,round", "--out", str(tmp_path))
    assert rc == 2 and "each once" in err
    rc, _, err = _run(capsys, "bench", "throughput", "--max-rounds", "0", "--out", str(tmp_path))
    assert rc == 2 and "--max-rounds" in err
