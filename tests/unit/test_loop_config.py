"""The loop's nested config: every field documented, read and written as data, overridden by dotted paths."""

from __future__ import annotations

import dataclasses
import json

import pytest

from lgp_binpick.errors import InvalidInputError, UnknownNameError
from lgp_binpick.loop.config import (
    ExecutionConfig,
    MotionConfig,
    PerceptionConfig,
    PipelineConfig,
    SecondLookConfig,
    TaskConfig,
    TogetherConfig,
)

CONFIGS = (PipelineConfig, PerceptionConfig, SecondLookConfig, TaskConfig, TogetherConfig, MotionConfig, ExecutionConfig)


@pytest.mark.parametrize("cls", CONFIGS)
def test_every_config_is_small_and_documents_each_field(cls):
    names = [f.name for f in dataclasses.fields(cls)]
    assert len(names) <= 13, f"{cls.__name__} has {len(names)} fields"
    doc = cls.__doc__ or ""
    for name in names:
        assert f"{name}:" in doc, f"{cls.__name__}.{name} is not documented"


def test_the_dict_form_round_trips_through_json():
    cfg = PipelineConfig(perception=PerceptionConfig(grasps="oracle", tilt_window=(0.015, 0.003), narrow_openings=(0.02, 0.01)),
                         motion=MotionConfig(carry_capsule=(0.22, 0.025), sampling_resolution=0.05), max_rounds=7)
    back = PipelineConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert back == cfg and back != PipelineConfig()
    assert PipelineConfig.from_dict({}) == PipelineConfig()  # absent keys keep their defaults
    assert PipelineConfig.from_dict({"task": {"policy": "distance"}}).task == TaskConfig(policy="distance")


def test_an_unknown_key_names_it_and_the_valid_keys():
    with pytest.raises(InvalidInputError, match=r"'task\.polcy'.*valid keys: policy, max_actions"):
        PipelineConfig.from_dict({"task": {"polcy": "distance"}})
    with pytest.raises(InvalidInputError, match=r"'executor'.*valid keys: perception, task, motion, execution"):
        PipelineConfig.from_dict({"executor": "mujoco"})  # the flat field of old is not a key any more
    with pytest.raises(InvalidInputError, match=r"motion: arm_margin must be a finite distance"):
        PipelineConfig.from_dict({"motion": {"arm_margin": -0.01}})


def test_overrides_parse_strings_to_the_field_types():
    cfg = PipelineConfig().with_overrides({
        "task.policy": "distance", "max_rounds": "10", "motion.arm_margin": "0.02", "motion.sampling_resolution": "none",
        "motion.carry_capsule": "0.22,0.025", "perception.narrow_openings": "0.02, 0.01", "perception.tilt_grasps": "true",
        "perception.second_look.enabled": "on", "task.action_space.stagger": "1", "task.action_space.ik.restarts": "2",
        "execution.executor": "kinematic"})
    assert cfg.task.policy == "distance" and cfg.max_rounds == 10 and cfg.motion.arm_margin == 0.02
    assert cfg.motion.sampling_resolution is None and cfg.motion.carry_capsule == (0.22, 0.025)
    assert cfg.perception.narrow_openings == (0.02, 0.01) and cfg.perception.tilt_grasps
    assert cfg.perception.second_look == SecondLookConfig(enabled=True)
    assert cfg.task.action_space.stagger and cfg.task.action_space.ik.restarts == 2
    assert cfg.execution == ExecutionConfig("kinematic")
    # values that are not strings are taken as they are; the other fields keep their values
    same = PipelineConfig().with_overrides({"motion.carry_capsule": [0.22, 0.025], "perception.narrow_openings": ""})
    assert same.motion.carry_capsule == (0.22, 0.025) and same.perception == PerceptionConfig()
    assert "task.action_space.ik.restarts" in PipelineConfig.paths() and "executor" not in PipelineConfig.paths()


@pytest.mark.parametrize(("overrides", "match"), [
    ({"task.polcy": "x"}, r"unknown config path 'task\.polcy'.*valid: task\.policy"),
    ({"policy": "x"}, r"unknown config path 'policy'.*valid: perception, task"),
    ({"task.policy.name": "x"}, r"'policy' is a str, not a config"),
    ({"motion.arm_margin": "wide"}, r"motion\.arm_margin: 'wide' is not a number"),
    ({"motion.arm_margin": "-1"}, r"motion\.arm_margin: .*finite distance >= 0"),
    ({"perception.tilt_grasps": "maybe"}, r"perception\.tilt_grasps: 'maybe' is not a flag"),
    ({"max_rounds": "2.5"}, r"max_rounds: '2\.5' is not an integer"),
    ({"motion.carry_capsule": "0.2"}, r"motion\.carry_capsule: .*2 values"),
    ({"motion.planner": "optimized"}, r"motion\.planner: unknown planner option 'optimized'; valid planner options: linear"),
])
def test_a_bad_override_names_the_path_and_what_is_valid(overrides, match):
    with pytest.raises(InvalidInputError, match=match):
        PipelineConfig().with_overrides(overrides)


def test_each_stage_validates_its_own_fields():
    with pytest.raises(UnknownNameError, match="valid grasps options: detector, oracle"):
        PerceptionConfig(grasps="camera")
    with pytest.raises(UnknownNameError, match="executor option"):
        ExecutionConfig("physics")
    with pytest.raises(InvalidInputError, match="max_attempts"):
        TaskConfig(max_attempts=0)
    with pytest.raises(InvalidInputError, match="second_look.radius"):
        SecondLookConfig(radius=0.0)
    with pytest.raises(InvalidInputError, match="PipelineConfig.motion must be a MotionConfig"):
        PipelineConfig(motion={"planner": "linear"})
