"""``lgp-binpick bench planners`` end to end on two scenarios: the output contract other tools read."""

from __future__ import annotations

import json

from lgp_binpick.cli import main


def test_bench_planners_contract(tmp_path, capsys):
    out = tmp_path / "bench"
    rc = main(["bench", "planners", "--cell", "panda_dual", "--scenarios", "2", "--time-limit", "0.5", "--seed", "1",
               "--planners", "RRTConnect,BITstar,Prioritized", "--out", str(out)])
    assert rc == 0
    d = json.loads((out / "planners.json").read_text())
    assert d["cell"] == "panda_dual" and d["scenarios"] == 2 and d["time_limit_s"] == 0.5
    assert d["default"] == "RRTConnect"
    assert set(d["planners"]) == {"RRTConnect", "BITstar", "Prioritized"}
    for stats in d["planners"].values():
        for key in ("success_rate", "median_first_ms", "p90_first_ms", "median_length", "median_length_simplified", "checks_per_s"):
            assert isinstance(stats[key], float), key
        assert 0.0 <= stats["success_rate"] <= 1.0 and stats["runs"] == 2
        assert stats["median_first_ms"] <= stats["p90_first_ms"] <= 500.0 + 1e-9
        assert stats["median_length_simplified"] <= stats["median_length"] + 1e-9
    assert (out / "planners.png").stat().st_size > 1000
    printed = json.loads(capsys.readouterr().out)
    assert printed["planners"] == d["planners"]


def test_bench_planners_family_contract(tmp_path, capsys):
    """``--family``: the planners alone and simplified on hard problems, with the straight-line share."""
    rc = main(["bench", "planners", "--cell", "panda_dual", "--family", "crossing", "--scenarios", "1", "--seed", "2",
               "--planners", "RRTConnect,AORRTC", "--out", str(tmp_path)])
    assert rc == 0
    d = json.loads((tmp_path / "planners.json").read_text())
    assert d["methods"] == ["RRTConnect", "RRTConnect+simplify", "AORRTC", "AORRTC+simplify"]
    assert 0.0 <= d["summary"]["straight_valid_rate"] <= 1.0 and "optimised_first_ms_median" not in d["summary"]
    for row in d["table"].values():
        assert 0.0 <= row["success_rate"] <= 1.0
    assert (tmp_path / "planners.png").stat().st_size > 1000
    assert json.loads(capsys.readouterr().out)["family"] == "crossing"
    assert main(["bench", "planners", "--family", "slalom", "--scenarios", "1", "--out", str(tmp_path)]) == 2
