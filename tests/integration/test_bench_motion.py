"""``lgp-binpick bench motion`` writes the output contract (two scenarios, fast)."""

from __future__ import annotations

import json

from lgp_binpick.cli import main


def test_bench_motion_output_contract(tmp_path, capsys):
    assert main(["bench", "motion", "--scenarios", "2", "--seed", "1", "--out", str(tmp_path), "--no-plot",
                 "--clearance-samples", "3", "--hard-fraction", "0.5", "--save-motions"]) == 0
    d = json.loads((tmp_path / "motion.json").read_text())
    assert d["cell"] == "panda_dual" and d["scenarios"] == 2
    s = d["summary"]
    for key in ("success_rate_optimised", "median_duration_sampled_s", "median_duration_optimised_s",
                "duration_ratio_median", "duration_ratio_median_hard", "hard_scenarios", "collisions_optimised",
                "median_refine_ms", "median_retime_ms"):
        assert key in s
    assert s["hard_scenarios"] >= 1  # the quota draws hard scenarios
    assert len(d["scenarios_detail"]) == 2
    for sc in d["scenarios_detail"]:
        assert set(sc["variants"]) == {"sampled_raw", "sampled", "optimised"}
    assert json.loads(capsys.readouterr().out)["summary"]["hard_scenarios"] == s["hard_scenarios"]

    # the saved motions replay the retimed trajectories the summary measured, on the same cell
    from lgp_binpick.motion_file import load_motion
    from lgp_binpick.workcell import Workcell

    w = Workcell.load("panda_dual")
    compared = 0
    for sc in d["scenarios_detail"]:
        rec = load_motion(tmp_path / "motions" / f"scenario_{sc['index']:03d}.npz")
        rec.validate(w)
        for label, v in sc["variants"].items():
            if v.get("duration_s") is not None and label in rec.labels:
                assert abs(rec.trajectory(label).duration - v["duration_s"]) < 1e-9
                compared += 1
    assert compared >= 4  # sampled and optimised of both scenarios


def test_bench_motion_family_output_contract(tmp_path, capsys):
    """``--family``: every planner, raw and simplified, and the optimiser seeded by each and by the straight line,
    on the same hard problems; the summary's contract keys; clearance on the exact meshes."""
    assert main(["bench", "motion", "--cell", "panda_dual", "--family", "swap", "--scenarios", "1", "--seed", "3",
                 "--out", str(tmp_path), "--clearance-samples", "3"]) == 0
    d = json.loads((tmp_path / "motion.json").read_text())
    assert (tmp_path / "motion.png").stat().st_size > 1000
    assert d["family"] == "swap" and d["scenarios"] == 1
    s = d["summary"]
    for key in ("straight_valid_rate", "success_rate_best", "optimised_first_ms_median",
                "duration_ratio_optimised_vs_best_sampled_median", "min_clearance_optimised_m", "collisions_optimised"):
        assert key in s, key
    assert s["straight_valid_rate"] == 0.0  # a swap needs planning
    names = d["methods"]
    for p in ("BITstar", "AORRTC", "RRTConnect", "PRMstar"):
        assert {p, f"{p}+simplify", f"opt<-{p}"} <= set(names)
    assert "opt<-straight" in names and set(d["table"]) == set(names)
    rec = d["scenarios_detail"][0]
    # exact-mesh clearance: never below the hull distance of the same trajectory's states (hulls contain meshes)
    ok = [m for m in rec["methods"].values() if m.get("success")]
    assert ok and all(m["min_clearance_m"] > 0 for m in ok)
    assert s["collisions_optimised"] == sum(
        1 for n, m in rec["methods"].items() if n.startswith("opt<-") and m.get("optimiser_success")
        and (m.get("collision") or not m.get("retime_success")))
    assert json.loads(capsys.readouterr().out)["summary"]["success_rate_best"] == s["success_rate_best"]
    assert s["time_limit_s"] == 1.0  # the "within 1 s"
    # no method beats the analytic rest-to-rest bound of its slowest joint (TOPPRA and the optimiser are
    # measured against it, not against each other)
    assert all(m["duration_s"] >= rec["duration_lower_bound_s"] - 1e-3 for m in ok)
    opt = rec["methods"]["opt<-straight"]
    if opt.get("first_valid_counts"):  # the first valid iterate comes no later than the converged solve
        assert 0 <= opt["first_valid_iteration"] <= opt["iterations"] and opt["first_ms"] <= opt["total_ms"]
        assert opt["first_valid_duration_s"] >= rec["duration_lower_bound_s"] - 1e-3
    assert "| opt<-straight |" in (tmp_path / "motion.md").read_text()  # the docs' table
