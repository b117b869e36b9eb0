"""Presets: every one resolves to a valid config that sets what its file says, they compose with overrides
(a later preset, then ``--set``, wins), configs round-trip as data, and bad names fail naming what is valid."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest

from lgp_binpick.errors import InvalidInputError, UnknownNameError
from lgp_binpick.experiments import presets as P
from lgp_binpick.loop.config import ExecutionConfig, PerceptionConfig, PipelineConfig, TaskConfig
from lgp_binpick.task import ActionSpaceConfig

ROOT = Path(__file__).resolve().parents[2]


def _at(config, path: str):
    """The value of ``config`` at a dotted path, read attribute by attribute (not through to_dict)."""
    for part in path.split("."):
        config = getattr(config, part)
    return config


def _plain(v):
    return [_plain(x) for x in v] if isinstance(v, tuple | list) else v


@pytest.mark.parametrize("name", P.preset_names())
def test_every_preset_resolves_to_a_valid_config_that_sets_what_it_says(name):
    preset = P.load_preset(name)
    assert preset.summary and "\n" not in preset.summary and preset.why
    cfg = P.resolve_config([name])
    assert isinstance(cfg, PipelineConfig)
    assert preset.paths(), f"preset {name} sets nothing"
    for path, value in preset.paths().items():
        assert _plain(_at(cfg, path)) == value, path
    # every path it does not set stays at the library's default
    default = PipelineConfig()
    for path in PipelineConfig.paths():
        if path not in preset.paths():
            assert _at(cfg, path) == _at(default, path), path
    assert PipelineConfig.from_dict(cfg.to_dict()) == cfg  # the round trip, as config.json holds it


def test_the_preset_files_are_installed_with_the_package():
    text = (ROOT / "pyproject.toml").read_text()
    assert '"lgp_binpick.experiments.presets" = ["*.toml"]' in text
    assert {p.stem for p in P.PRESETS_DIR.glob("*.toml")} == set(P.preset_names()) - {P.DEFAULT}


def test_default_is_the_library_and_resets_what_came_before():
    assert P.resolve_config([P.DEFAULT]) == PipelineConfig()
    assert P.resolve_config(["four-arm-best", "paper", P.DEFAULT]) == PipelineConfig()
    assert P.flatten(P.load_preset(P.DEFAULT).values).keys() == set(PipelineConfig.paths())


def test_presets_compose_in_order_and_overrides_win():
    assert P.resolve_config(["paper", "stagger"]).task.action_space.stagger
    assert not P.resolve_config(["stagger", "paper"]).task.action_space.stagger  # the later one wins
    cfg = P.resolve_config(["paper", "stagger"], {"task.policy": "distance", "motion.planner": "round",
                                           "task.action_space.stagger": "false", "max_rounds": "7"})
    # the same config written out field by field: the paper's settings with the overrides over them
    expected = PipelineConfig(perception=PerceptionConfig(grasps="detector"),
                              task=TaskConfig(policy="distance", failed_radius=0.0, action_space=ActionSpaceConfig(stagger=False)),
                              motion=dataclasses.replace(PipelineConfig().motion, planner="round"),
                              execution=ExecutionConfig(executor="mujoco"), max_rounds=7)
    assert cfg == expected
    # a preset applied onto a base keeps the base's other fields
    base = PipelineConfig(max_idle_rounds=2)
    assert P.resolve_config(["stagger"], base=base).max_idle_rounds == 2


def test_a_policy_name_with_presets_after_it():
    assert P.split_policy("quality/stagger/tilt") == ("quality", ("stagger", "tilt"))
    assert P.split_policy("kinematic") == ("kinematic", ())
    with pytest.raises(UnknownNameError, match="turbo") as e:
        P.split_policy("kinematic/turbo")
    assert "stagger" in str(e.value) and "paper" in str(e.value)


def test_an_unknown_preset_path_or_value_fails_naming_it(tmp_path):
    with pytest.raises(UnknownNameError) as e:
        P.load_preset("fastest")
    assert "fastest" in str(e.value) and "paper" in str(e.value) and "default" in str(e.value)
    with pytest.raises(InvalidInputError, match="task.nope") as e:
        P.resolve_config([], {"task.nope": "1"})
    assert "task.policy" in str(e.value)  # the valid paths at that level
    with pytest.raises(InvalidInputError, match="max_rounds"):
        P.resolve_config([], {"max_rounds": "many"})
    f = tmp_path / "mine.toml"
    f.write_text('summary = "mine"\nwhy = "a test"\n[config.task]\nnope = 1\n')
    with pytest.raises(InvalidInputError) as e:
        P.apply(PipelineConfig(), P.read_preset(f))
    assert "'mine'" in str(e.value) and "task.nope" in str(e.value) and "failed_radius" in str(e.value)
    f.write_text('summary = "mine"\nwhy = "a test"\n[config.motion]\narm_margin = -1.0\n')
    with pytest.raises(InvalidInputError, match="arm_margin"):
        P.apply(PipelineConfig(), P.read_preset(f))
    f.write_text('summary = "mine"\nsettings = 1\n')
    with pytest.raises(InvalidInputError, match="summary"):
        P.read_preset(f)
    assert P.parse_overrides(["task.policy=distance", "max_rounds = 3", "task.policy=quality"]) == \
        {"task.policy": "quality", "max_rounds": "3"}
    with pytest.raises(InvalidInputError, match="PATH=VALUE"):
        P.parse_overrides(["task.policy"])


def _cli(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "lgp_binpick", *argv], capture_output=True, text=True, cwd=ROOT,
                          timeout=120)


def test_the_cli_lists_the_presets_and_refuses_unknown_ones():
    help_ = _cli("experiment", "--help")
    assert help_.returncode == 0
    text = " ".join(help_.stdout.split())
    for name, summary in P.summaries().items():
        assert f"{name} {' '.join(summary.split())}" in text, name
    listed = _cli("experiment", "--list-presets")
    assert listed.returncode == 0
    for name in P.preset_names():
        assert f"{name}: " in listed.stdout
    assert "task.action_space.stagger = true" in listed.stdout and "motion.carry_capsule = [0.22, 0.025]" in listed.stdout
    bad = _cli("experiment", "centred", "--out", "unused", "--preset", "fastest")
    assert bad.returncode == 2 and "fastest" in bad.stderr and "paper" in bad.stderr
    bad = _cli("clear", "--preset", "paper", "--set", "task.nope=1", "--no-progress")
    assert bad.returncode == 2 and "task.nope" in bad.stderr
    bad = _cli("experiment", "centred", "--out", "unused", "--set", "task.policy=distance", "--policies", "quality")
    assert bad.returncode == 2 and "give one" in bad.stderr
    bad = _cli("experiment", "robot-usage", "--out", "unused", "--set", "task.policy=distance")
    assert bad.returncode == 2 and "--policies applies" in bad.stderr


def test_set_task_policy_chooses_the_arm_of_an_experiment():
    """``--set task.policy=P`` on an experiment runs the one arm ``P`` (as ``--policies P``), the other
    overrides and presets applied to it."""
    import argparse

    from lgp_binpick.experiments.runner import arm_configs, selected_policies

    args = argparse.Namespace(presets=["paper"], set={"task.policy": "distance/stagger", "motion.planner": "round"},
                              policies=None, executor="kinematic")
    assert selected_policies(args) == ["distance/stagger"]
    (key, cfg), = arm_configs("centred", args).items()
    assert key == "distance/stagger" and cfg.task.policy == "distance" and cfg.task.action_space.stagger
    assert cfg.motion.planner == "round" and cfg.perception.grasps == "detector"  # the paper's, over the oracle
    assert cfg.execution.executor == "kinematic" and cfg.task.failed_radius == 0.0


def test_the_presets_page_names_every_preset_and_every_former_token():
    page = (ROOT / "docs" / "presets.md").read_text()
    for name in P.preset_names():
        assert f"| `{name}` |" in page, name
    former = ("stagger tilt strip carry seen fit width touch look segment segfall apart close floor narrow push avoid "
              "noavoid gentle balance coarse wallmargin retry").split()
    for token in former:
        row = next((line for line in page.splitlines() if line.startswith(f"| `{token}` | `")
                    and ("| preset |" in line or "| **deleted**" in line)), None)
        assert row is not None, token
        assert ("| preset |" in row) == (token in P.preset_names()), token  # a kept token is a preset of its name
