"""Computed torque in voltage form, with the exact or the nominal model.

    u = L̄(θ) (θ̈d + Kv ė + Kp e) + h̄(θ, θ̇)

(the computed-torque / inverse-dynamics control law: Paul 1972; Luh, Walker & Paul 1980;
Craig, *Introduction to Robotics*, §10.5; Spong, Hutchinson & Vidyasagar, *Robot Modeling and
Control*, §8.3), written for the voltage-driven plant of eq. (22) of Jiang (2010):
L̄ = M/K, h̄ the Coriolis, friction and back-EMF terms (``stack.controllers.dynamics``).

Signals: u_l = L̄(θ)(Kv ė + Kp e) (the feedback part), u_n = L̄(θ) θ̈d + h̄(θ, θ̇) (the model part).
With ``computed_torque.gains_from_pd`` the outer-loop gains are the configured PD's divided by the
model's diagonal inertia at θ2 = 0 (Kp = kp / L̄_jj(0), rad/s² per rad), so near that pose the
feedback is the same PD; otherwise ``kp_per_s2`` / ``kv_per_s``.  ``controller.dynamics_model``
picks the robot's own model (``exact``) or the nominal one (``controller.model_error`` applied).
"""
from __future__ import annotations

import numpy as np

from stack.controllers.base import Controller
from stack.controllers.dynamics import VoltageModel, controller_model
from stack.jit import njit
from stack.robot import RobotModel


@njit
def outer_loop(e: np.ndarray, ad: np.ndarray, kp: np.ndarray, kv: np.ndarray, a_fb: np.ndarray) -> None:
    """a_fb = Kv ė + Kp e (rad/s²)."""
    n = ad.shape[0]
    for j in range(n):
        a_fb[j] = kv[j] * e[n + j] + kp[j] * e[j]


class ComputedTorqueController(Controller):
    """Computed torque: the model's inverse dynamics around an outer PD loop on the acceleration."""

    kind = "computed_torque"

    def __init__(self, cfg: dict, joints: int, period_s: float, robot_model: RobotModel | None = None) -> None:
        super().__init__(cfg, joints, period_s, robot_model)
        ctl = cfg["controller"]
        self.dynamics = VoltageModel(controller_model(self, ctl["dynamics_model"]))
        sec = ctl["computed_torque"]
        if sec["gains_from_pd"]:
            lbar0 = self.dynamics.inertia_diagonal(np.zeros(joints))
            self.kp = self.pid.kp * self.pid.scale / lbar0
            self.kv = self.pid.kv * self.pid.scale / lbar0
        else:
            self.kp = np.asarray(sec["kp_per_s2"], dtype=np.float64)
            self.kv = np.asarray(sec["kv_per_s"], dtype=np.float64)
        self._a_fb = np.zeros(joints)

    def _command(self, k: int, theta: np.ndarray, vel: np.ndarray, dt: float) -> None:
        outer_loop(self.e, self.ad, self.kp, self.kv, self._a_fb)
        self.dynamics.evaluate(theta, vel, self._a_fb, self.ad, self.u_l, self.u_n)
