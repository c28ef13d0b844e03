"""The simplified dynamic model the learning law uses, eq. (22): L̄(θ) θ̈ + h̄(θ, θ̇) = u.

L̄ = K⁻¹ M(θ) (volts per rad/s²), with M the robot model's inertia matrix (``stack.robot``) and K
the per-joint torque per volt at the joint (N·m/V).  The learning law only needs
L̄⁻¹(θ) = M(θ)⁻¹ K (through B of eq. 25).  The nominal model may be deliberately wrong
(``controller.model_error``): the paper's point is that a rough model is enough.
"""
from __future__ import annotations

import numpy as np

from stack.robot import RobotModel, robot_model_from_config


class NominalModel:
    """L̄⁻¹(θ) of the (possibly wrong) nominal model used by the learning law.

    ``robot`` is the validated robot section, ``model_error`` the ``controller.model_error``
    section; ``model`` is the :class:`RobotModel` with those errors applied (what a model-based
    controller should use as its nominal model too).  For the AdeptOne closed form ``params`` =
    [a1, a2, a3] and ``k`` feed the compiled sensitivity kernel (``closed_form`` is True)."""

    def __init__(self, robot: dict | RobotModel, model_error: dict, coupled: bool = True) -> None:
        true = robot if isinstance(robot, RobotModel) else robot_model_from_config(robot)
        self.model = true.perturbed(model_error)
        self.k = self.model.actuators.joint_torque_per_volt
        self.coupled = bool(coupled)
        self.closed_form = self.model.closed_form
        n = self.model.joints
        self.params = self.model.params if self.closed_form else np.zeros(3)
        self.out = np.zeros((n, n))

    def inverse_inertia(self, theta: np.ndarray) -> np.ndarray:
        """L̄⁻¹(θ) (eq. 25) into ``self.out``."""
        return self.model.inverse_inertia(theta, self.coupled, self.out)
