"""An experiment run with ``--preset`` and ``--set`` records the config that produced it: ``config.json`` holds
each arm's resolved config, which equals the config written out field by field, and an episode run directly
with that config makes the record the experiment made."""

from __future__ import annotations

import json

from lgp_binpick.cli import main
from lgp_binpick.loop.config import ExecutionConfig, PerceptionConfig, PipelineConfig, TaskConfig
from lgp_binpick.loop.pipeline import Pipeline
from lgp_binpick.problem_catalog import load_sized_problem
from lgp_binpick.seeds import episode_seed
from lgp_binpick.task import ActionSpaceConfig


def test_an_experiment_with_a_preset_records_its_resolved_config(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["experiment", "four-arm", "--bins", "2", "--trials", "1", "--workers", "1", "--no-progress",
               "--executor", "kinematic", "--policies", "kinematic,quality/gentle", "--preset", "stagger",
               "--set", "task.failed_radius=0.01", "--out", str(out)])
    capsys.readouterr()
    assert rc == 0
    written = json.loads((out / "config.json").read_text())
    assert written["presets"] == ["stagger"] and written["set"] == {"task.failed_radius": "0.01"}
    assert list(written["arms"]) == ["kinematic", "quality/gentle"]
    # the layers written out by hand: the command's oracle grasps, the preset, the arm's policy (and its
    # own preset), its one round, the option, then the override
    task = TaskConfig(policy="kinematic", failed_radius=0.01, action_space=ActionSpaceConfig(stagger=True))
    expected = PipelineConfig(perception=PerceptionConfig(grasps="oracle"), task=task,
                              execution=ExecutionConfig(executor="kinematic"), max_rounds=1)
    assert PipelineConfig.from_dict(written["arms"]["kinematic"]) == expected
    assert written["arms"]["kinematic"] == expected.to_dict()
    gentle = PipelineConfig.from_dict(written["arms"]["quality/gentle"])
    assert gentle.task.policy == "quality" and gentle.motion.carry_speed == 0.25 and gentle.task.action_space.stagger
    # the record of bin 1 is the one the resolved config makes when run directly
    eps = {(e["key"], e["bin"]): e for e in json.loads((out / "episodes.json").read_text())}
    rec = Pipeline(load_sized_problem("four_arm", 1), expected, episode_seed(1, 0)).run()
    assert eps[("kinematic", 1)]["fingerprint"] == rec.fingerprint()
    meta = json.loads((out / "results.json").read_text())["meta"]
    assert meta["presets"] == ["stagger"] and meta["set"] == {"task.failed_radius": "0.01"}
