"""Inverse-dynamics feed-forward + PD: u = u_l (eq. 9) + L̄(θd) θ̈d + h̄(θd, θ̇d).

The model's voltage along the *desired* trajectory is fed forward and the configured PD/PID
corrects what is left (the "feedforward computed torque" of An, Atkeson & Hollerbach, *Model-Based
Control of a Robot Manipulator*, 1988, ch. 5; Craig, *Introduction to Robotics*, §10.8, in the
voltage form of Jiang 2010's eq. 22).  Unlike computed torque the model term does not depend on
the measured state, so encoder noise does not pass through it.  ``controller.dynamics_model``
picks the exact or the nominal model.
"""
from __future__ import annotations

import numpy as np

from stack.controllers.base import Controller
from stack.controllers.dynamics import VoltageModel, controller_model
from stack.robot import RobotModel


class InverseDynamicsFeedforward(Controller):
    """PD + the model's inverse dynamics evaluated on (θd, θ̇d, θ̈d)."""

    kind = "idff"

    def __init__(self, cfg: dict, joints: int, period_s: float, robot_model: RobotModel | None = None) -> None:
        super().__init__(cfg, joints, period_s, robot_model)
        self.dynamics = VoltageModel(controller_model(self, cfg["controller"]["dynamics_model"]))
        self._zero = np.zeros(joints)
        self._scratch = np.zeros(joints)

    def _bound_inputs(self) -> None:
        n = self.n
        self._pos_d, self._vel_d = self.qd[:n], self.qd[n:]

    def _command(self, k: int, theta: np.ndarray, vel: np.ndarray, dt: float) -> None:
        self.pid.update(self._e_pos, self._e_vel, self._vd, dt)
        self.dynamics.evaluate(self._pos_d, self._vel_d, self._zero, self.ad, self._scratch, self.u_n)
