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

from stack.robot.adeptone import AdeptOneModel
from stack.robot.base import Actuators, RobotModel


def robot_model_from_config(robot: dict) -> RobotModel:
    """The model of a validated ``robot`` section: ``robot.model.urdf`` set → the URDF arm through
    Pinocchio; otherwise the AdeptOne closed form (2 joints, ``robot.dynamics``)."""
    model = robot.get("model") or {}
    if model.get("urdf"):
        from stack.robot.urdf import UrdfRobot
        return UrdfRobot.from_config(robot)
    return AdeptOneModel.from_config(robot)


__all__ = ["RobotModel", "Actuators", "AdeptOneModel", "robot_model_from_config"]
