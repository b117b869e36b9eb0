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
    table = report.results_table(results)
    assert "| two arms, centred: picks per grasp round over sequential (kinematic) | +60.0 % [+50, +71] | ≈ +28 % | " \
           "3 × 1 (paper 10 × 10) |" in table
    (tmp_path / "centred" / "results.json").write_text(json.dumps(_centred(10, 10)))
    assert "| 10 × 10 |" in report.results_table(report.load_results(tmp_path))  # full size: no note


def test_a_run_with_another_planner_gets_its_own_rows_named_by_the_planner(tmp_path):
    round_run = _centred(4, 2)
    round_run["meta"]["planner"] = "round"
    round_run["policies"]["kinematic"]["picking_rate_vs_sequential"] = 0.5
    for folder, data in (("centred-round", round_run), ("centred", _centred(4, 2))):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "results.json").write_text(json.dumps(data))
    results = report.load_results(tmp_path)
    assert list(results) == ["centred", "centred-round"]  # the default planner's run first
    table = report.results_table(results).splitlines()
    assert table[2].startswith("| two arms, centred: picks per grasp round over sequential (kinematic) | +60.0 %")
    assert table[3].startswith("| two arms, centred: picks per grasp round over sequential (kinematic, planner round) | +50.0 %")
    text = report.page(results, tmp_path)
    assert "--planner round --out docs/results/centred-round" in text and "### `centred-round`" in text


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
