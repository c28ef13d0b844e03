"""Slotine–Li adaptive control in voltage form, for the two-link SCARA (AdeptOne joints 1-2).

    q̇r = θ̇d + Λ e,   q̈r = θ̈d + Λ ė,   s = q̇r − θ̇ = ė + Λ e
    u  = Y(θ, θ̇, q̇r, q̈r) â + K_D s,   dâ/dt = Γ Yᵀ s

Slotine & Li, "On the adaptive control of robot manipulators", Int. J. Robotics Research 6(3)
(1987), and *Applied Nonlinear Control* (1991) §9.2, written for the voltage-driven plant of
Jiang (2010) eq. (22): L̄(θ) θ̈ + h̄ = u is linear in the nine parameters

    p = [a1/K1, a2/K1, a3/K1, a2/K2, a3/K2, f_v1 + b_v1/K1, f_v2 + b_v2/K2, d_c1, d_c2]

with the regressor (c2 = cos θ2, s2 = sin θ2; C from the Christoffel symbols of M)

    Y₁ = [q̈r1, q̈r2, 2c2 q̈r1 + c2 q̈r2 − s2 θ̇2 q̇r1 − s2 (θ̇1 + θ̇2) q̇r2, 0, 0, q̇r1, 0, tanh(q̇r1/ε1), 0]
    Y₂ = [0, 0, 0, q̈r1 + q̈r2, c2 q̈r1 + s2 θ̇1 q̇r1, 0, q̇r2, 0, tanh(q̇r2/ε2)]

The feedback K_D s is the configured PD: with Λ = kp/kv (``slotine_li.lambda_per_s`` 0, the
default) u_l = kv (ė + (kp/kv) e) = K_D s exactly.  Γ = ``slotine_li.gamma`` · diag(p₀²) with
p₀ the starting estimate (a relative adaptation rate; 1 where p₀ = 0).  â starts at the
``controller.dynamics_model``'s values (or 0) and is carried from trial to trial; u_n = Y â.
"""
from __future__ import annotations

import math

import numpy as np

from stack.controllers.base import Controller
from stack.controllers.dynamics import controller_model
from stack.errors import ConfigError
from stack.jit import njit
from stack.robot import RobotModel

N_PARAMS = 9


@njit
def sl_command(e: np.ndarray, qd: np.ndarray, ad: np.ndarray, theta: np.ndarray, vel: np.ndarray,
               lam: np.ndarray, eps: np.ndarray, a_hat: np.ndarray, Y: np.ndarray, s: np.ndarray,
               u_n: np.ndarray) -> None:
    """Y(θ, θ̇, q̇r, q̈r), s and u_n = Y â."""
    qr1 = qd[2] + lam[0] * e[0]
    qr2 = qd[3] + lam[1] * e[1]
    ar1 = ad[0] + lam[0] * e[2]
    ar2 = ad[1] + lam[1] * e[3]
    s[0] = e[2] + lam[0] * e[0]
    s[1] = e[3] + lam[1] * e[1]
    c2, s2 = math.cos(theta[1]), math.sin(theta[1])
    for i in range(Y.shape[0]):
        for j in range(Y.shape[1]):
            Y[i, j] = 0.0
    Y[0, 0] = ar1
    Y[0, 1] = ar2
    Y[0, 2] = 2.0 * c2 * ar1 + c2 * ar2 - s2 * vel[1] * qr1 - s2 * (vel[0] + vel[1]) * qr2
    Y[0, 5] = qr1
    Y[0, 7] = math.tanh(qr1 / eps[0])
    Y[1, 3] = ar1 + ar2
    Y[1, 4] = c2 * ar1 + s2 * vel[0] * qr1
    Y[1, 6] = qr2
    Y[1, 8] = math.tanh(qr2 / eps[1])
    for i in range(2):
        u = 0.0
        for j in range(Y.shape[1]):
            u += Y[i, j] * a_hat[j]
        u_n[i] = u


@njit
def sl_adapt(dt: float, Y: np.ndarray, s: np.ndarray, gamma: np.ndarray, a_hat: np.ndarray,
             norm_max: float) -> bool:
    """â += dt Γ Yᵀ s, kept within ‖â‖ ≤ norm_max; False if â is not finite."""
    total = 0.0
    for j in range(a_hat.shape[0]):
        g = 0.0
        for i in range(Y.shape[0]):
            g += Y[i, j] * s[i]
        a_hat[j] += dt * gamma[j] * g
        total += a_hat[j] * a_hat[j]
    if not np.isfinite(total):
        return False
    if total > norm_max * norm_max:
        a_hat *= norm_max / math.sqrt(total)
    return True


def parameters(model: RobotModel) -> np.ndarray:
    """The nine voltage-form parameters of an AdeptOne closed-form model."""
    a1, a2, a3 = model.params
    act = model.actuators
    k = act.joint_torque_per_volt
    d = act.back_emf_V_s_per_rad + act.viscous_Nms_per_rad / k
    return np.array([a1 / k[0], a2 / k[0], a3 / k[0], a2 / k[1], a3 / k[1], d[0], d[1],
                     act.coulomb_V[0], act.coulomb_V[1]])


class SlotineLiController(Controller):
    """PD (= K_D s) plus the adaptive regressor term Y â."""

    kind = "slotine_li"
    learns = True

    def __init__(self, cfg: dict, joints: int, period_s: float, robot_model: RobotModel | None = None) -> None:
        super().__init__(cfg, joints, period_s, robot_model)
        ctl = cfg["controller"]
        model = controller_model(self, ctl["dynamics_model"])
        if not model.closed_form:
            raise ConfigError("the Slotine–Li regressor is written for the AdeptOne closed form (2 joints)",
                              "controller.kind")
        sec = ctl["slotine_li"]
        lam = np.asarray(sec["lambda_per_s"], dtype=np.float64)
        derived = np.divide(self.pid.kp, self.pid.kv, out=np.zeros(joints), where=self.pid.kv > 0)
        self.lam = np.where(lam > 0.0, lam, derived)
        p0 = parameters(model)
        self.a_hat = p0.copy() if sec["initial"] == "model" else np.zeros(N_PARAMS)
        self.gamma = float(sec["gamma"]) * np.where(p0 != 0.0, p0 * p0, 1.0)
        self.eps = np.asarray(model.actuators.friction_smoothing_rad_s, dtype=np.float64)
        self.Y = np.zeros((2, N_PARAMS))
        self.s = np.zeros(2)

    def _command(self, k: int, theta: np.ndarray, vel: np.ndarray, dt: float) -> None:
        self.pid.update(self._e_pos, self._e_vel, self._vd, dt)
        sl_command(self.e, self.qd, self.ad, theta, vel, self.lam, self.eps, self.a_hat, self.Y, self.s,
                   self.u_n)

    def _adapt(self, k: int, theta: np.ndarray, vel: np.ndarray, dt: float, norm_max: float) -> bool:
        return sl_adapt(dt, self.Y, self.s, self.gamma, self.a_hat, norm_max)

    def _state(self) -> dict[str, np.ndarray]:
        return {"a_hat": self.a_hat}

    def _scale_rate(self, factor: float) -> None:
        self.gamma *= factor
