"""``lgp-binpick report``: the results table from result files, and the committed pages agree with it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from lgp_binpick.commands import report
from lgp_binpick.errors import InvalidInputError

ROOT = Path(__file__).resolve().parents[2]


def _centred(bins: int, trials: int) -> dict:
    meta = {"experiment": "centred", "bins": bins, "trials": trials, "n_objects": None, "grasps": "detector",
            "planner": "sampling", "executor": ["mujoco"], "policies": ["kinematic", "sequential"]}
    kin = {"picks_per_round": 1.6, "picking_rate_vs_sequential": 0.6, "picking_rate_vs_sequential_ci95": [0.5, 0.71]}
    return {"meta": meta, "policies": {"kinematic": kin, "sequential": {"picks_per_round": 1.0}}, "paper": {}}


def test_a_results_file_becomes_a_row_with_its_size(tmp_path):
    (tmp_path / "centred").mkdir()
    (tmp_path / "centred" / "results.json").write_text(json.dumps(_centred(3, 1)))
    results = report.load_results(tmp_path)
    assert list(results) == ["centred"]
    table = report.results_table(results).splitlines()
    assert table[0] == "| measure | `sampling` | paper (10 × 10) |"
    assert "| two arms, centred: picks per grasp round over sequential (kinematic) | +60.0 % [+50, +71] at 3 × 1 | " \
           "≈ +28 % |" in table


def _write(tmp_path, runs: dict[str, dict]) -> dict[str, dict]:
    for folder, data in runs.items():
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "results.json").write_text(json.dumps(data))
    return report.load_results(tmp_path)


def _round(bins: int, trials: int, gain: float) -> dict:
    data = _centred(bins, trials)
    data["meta"]["planner"] = "round"
    data["policies"]["kinematic"]["picking_rate_vs_sequential"] = gain
    return data


def test_the_two_planners_are_side_by_side_in_one_row_per_measure(tmp_path):
    results = _write(tmp_path, {"centred-round": _round(4, 2, 0.5), "centred": _centred(4, 2)})
    assert list(results) == ["centred", "centred-round"]  # the default planner's run first
    table = report.results_table(results).splitlines()
    assert table[0] == "| measure | `sampling` | `round` | paper (10 × 10) |"
    assert table[2] == ("| two arms, centred: picks per grasp round over sequential (kinematic) | +60.0 % [+50, +71] at 4 × 2 "
                        "| +50.0 % [+50, +71] at 4 × 2 | ≈ +28 % |")
    assert len(table) == 3  # one measure, one row
    text = report.page(results, tmp_path)
    assert "--planner round --out docs/results/centred-round" in text and "### `centred-round`" in text
    assert "has the same size (the same bins and trials): the two are paired" in text


def test_runs_of_different_sizes_state_each_size_and_are_not_called_paired(tmp_path):
    results = _write(tmp_path, {"centred": _centred(5, 2), "centred-round": _round(10, 2, 0.5)})
    row = report.results_table(results).splitlines()[2]
    assert "at 5 × 2 |" in row and "at 10 × 2 |" in row
    text = report.page(results, tmp_path)
    assert "is 5 × 2 against this run's 10 × 2: they share the first 5 bins only" in text
    assert "the two are paired" not in text


def test_a_measure_one_planner_did_not_run_says_so(tmp_path):
    four = {"meta": {**_centred(2, 1)["meta"], "experiment": "four-arm", "planner": "round"}, "paper": {},
            "policies": {"kinematic": {"all_arms_success_rate": 0.9, "all_arms_share": 0.5, "task_ms_mean": 1.0,
                                       "motion_ms_mean": 2.0, "cycle_ms_mean": 3.0}}}
    table = report.results_table(_write(tmp_path, {"centred": _centred(2, 1), "four-arm-round": four})).splitlines()
    assert table[0] == "| measure | `sampling` | `round` | paper (10 × 10) |"
    four_rows = [r for r in table if r.startswith("| four arms")]
    assert len(four_rows) == 3 and all(r.split(" | ")[1] == "not run" for r in four_rows)
    assert "| 90.0 % at 2 × 1 |" in four_rows[0]


def test_no_files_give_an_empty_table_and_a_foreign_file_is_refused(tmp_path):
    assert "(no result files)" in report.results_table(report.load_results(tmp_path))
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "results.json").write_text(json.dumps({"rows": []}))
    with pytest.raises(InvalidInputError, match="not the results.json"):
        report.load_results(tmp_path)


def test_the_readme_block_is_replaced_between_its_markers():
    text = f"head\n{report.BEGIN}\nold\n{report.END}\ntail\n"
    out = report.replace_block(text, f"{report.BEGIN}\nnew\n{report.END}")
    assert out == f"head\n{report.BEGIN}\nnew\n{report.END}\ntail\n"
    with pytest.raises(InvalidInputError):
        report.replace_block("no markers", "x")


def test_the_committed_results_page_and_readme_table_are_generated_from_the_committed_files():
    results = report.load_results(ROOT / "docs" / "results")
    assert results, "docs/results/ holds no results.json"
    assert (ROOT / "docs" / "results.md").read_text() == report.page(results, ROOT / "docs" / "results")
    readme = (ROOT / "README.md").read_text()
    assert report.readme_block(results) in readme, f"run `{report.COMMAND}`"
