"""Any number of joints in the config: per-joint defaults and the joint count checked first."""
from __future__ import annotations

import pytest

from stack.config import Mapping, Number, Vector, validate_options
from stack.config import load_config
from stack.errors import ConfigError
from tests.conftest import CONFIGS


def test_more_joints_without_a_model_of_them_is_refused_at_robot_joints() -> None:
    with pytest.raises(ConfigError) as info:
        load_config(CONFIGS / "paper_simulation.yaml", ["robot.joints=3"])
    assert str(info.value).startswith("robot.joints: 3 joints need a model")
    assert "robot.model.urdf" in str(info.value)


def test_a_uniform_per_joint_default_repeats_for_any_joint_count() -> None:
    spec = Mapping({"v": Vector(Number(), "joints", [0.5, 0.5])})
    assert validate_options(spec, {}, {"joints": 5, "period_s": 0.001}) == {"v": [0.5] * 5}


def test_a_robot_specific_default_is_required_naming_the_key() -> None:
    spec = Mapping({"kp": Vector(Number(), "joints", [0.6, 0.1])})
    assert validate_options(spec, {}, {"joints": 2, "period_s": 0.001}) == {"kp": [0.6, 0.1]}
    with pytest.raises(ConfigError, match=r"^driver.options.kp: required for robot.joints = 3 .*2-joint AdeptOne"):
        validate_options(spec, {}, {"joints": 3, "period_s": 0.001})


def test_the_two_joint_default_still_fills_as_before() -> None:
    cfg = load_config(CONFIGS / "paper_simulation.yaml")
    assert cfg["robot"]["joints"] == 2 and cfg["robot"]["model"] == {"urdf": "", "dynamics": "compiled"}
    assert cfg["robot"]["actuator"]["gear_ratio"] == [1.0, 1.0]
