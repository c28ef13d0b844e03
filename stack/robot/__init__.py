"""Robot models: the ``RobotModel`` interface and its implementations.

``robot_model_from_config(robot)`` builds the model a validated ``robot`` config section describes:
the AdeptOne closed form (``stack.robot.adeptone``, the default and the fast path) or, with
``robot.model.urdf``, any serial arm from a URDF file through Pinocchio (``stack.robot.urdf``,
the optional extra ``servostack[urdf]``).

    from stack.robot import robot_model_from_config
    model = robot_model_from_config(cfg["robot"])
    M = model.mass_matrix(q); h = model.bias(q, qd); u = model.inverse_voltage(q, qd, qdd)
"""
from __future__ import annotations

from typing import Any

from stack.errors import ConfigError
from stack.robot.adeptone import AdeptOneModel
from stack.robot.base import Actuators, RobotModel

MAX_JOINTS = 16


def joint_count(robot: Any) -> int:
    """The number of joints of a raw (not yet validated) ``robot`` section, checked against its
    model before any per-joint key is read: the AdeptOne closed form has 2; a URDF arm has the
    file's count, which ``robot.joints`` defaults to and must equal when given."""
    robot = robot if isinstance(robot, dict) else {}
    joints = robot.get("joints")
    if joints is not None:
        from stack.config import Number
        joints = Number(integer=True, min=1, max=MAX_JOINTS).validate(joints, "robot.joints", {})
    model = robot.get("model")
    urdf = model.get("urdf") if isinstance(model, dict) else None
    if isinstance(urdf, str) and urdf:
        from stack.robot.urdf import load_urdf
        _, names = load_urdf(urdf, None)
        if joints is not None and joints != len(names):
            raise ConfigError(f"{urdf.rsplit('/', 1)[-1]} has {len(names)} joints ({', '.join(names)}), "
                              f"robot.joints is {joints}", "robot.joints")
        return len(names)
    if joints is not None and joints != 2:
        raise ConfigError(f"{joints} joints need a model of that arm: the default robot model is the "
                          "2-joint AdeptOne closed form (robot.dynamics); describe yours by "
                          "robot.model.urdf", "robot.joints")
    return 2 if joints is None else joints


def robot_model_from_config(robot: dict) -> RobotModel:
    """The model of a validated ``robot`` section: ``robot.model.urdf`` set → the URDF arm through
    Pinocchio; otherwise the AdeptOne closed form (2 joints, ``robot.dynamics``)."""
    model = robot.get("model") or {}
    if model.get("urdf"):
        from stack.robot.urdf import UrdfRobot
        return UrdfRobot.from_config(robot)
    return AdeptOneModel.from_config(robot)


__all__ = ["RobotModel", "Actuators", "AdeptOneModel", "robot_model_from_config", "joint_count"]
