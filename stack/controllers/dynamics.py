"""The voltage-form inverse dynamics the model-based controllers use, over a ``RobotModel``.

With T_e → 0 the plant is eq. (22) of Jiang (2010), L̄(q) q̈ + h̄(q, q̇) = u, with
L̄ = M/(K r) and h̄ = (h + b_v q̇)/(K r) + f_v q̇ + D(q̇) (``stack.robot.base``).  This module
evaluates, per tick and without allocating,

    u_a = L̄(q) a            (the inertia term for an acceleration a)
    u_h = h̄(q, q̇)            (Coriolis/centrifugal, gravity, viscous, back-EMF, Coulomb/Stribeck)

For the AdeptOne closed form (``RobotModel.closed_form``) it is one compiled kernel of the same
formulas as the plant (``drivers.sim.plant``); any other RobotModel goes through its own
``mass_matrix`` / ``inverse_voltage`` (slower, Python).
"""
from __future__ import annotations

import math

import numpy as np

from stack.jit import njit
from stack.robot import RobotModel

# packed parameter layout for the closed form: a1 a2 a3, then per joint (2 each) below
A1, A2, A3 = 0, 1, 2
KR, FV, BV, DC, DS, VS, EPS = (3 + 2 * i for i in range(7))
N_PARAMS = 3 + 2 * 7


def pack(model: RobotModel) -> np.ndarray:
    """The closed-form parameter vector of an AdeptOne model (a1, a2, a3 and the actuators)."""
    a = model.actuators
    p = np.zeros(N_PARAMS)
    p[A1:A3 + 1] = model.params
    for base, v in ((KR, a.joint_torque_per_volt), (FV, a.back_emf_V_s_per_rad), (BV, a.viscous_Nms_per_rad),
                    (DC, a.coulomb_V), (DS, a.stribeck_V), (VS, a.stribeck_velocity_rad_s),
                    (EPS, a.friction_smoothing_rad_s)):
        p[base:base + 2] = v
    return p


@njit
def scara_voltage(p: np.ndarray, q: np.ndarray, qd: np.ndarray, a: np.ndarray, b: np.ndarray,
                  u_a: np.ndarray, u_b: np.ndarray) -> None:
    """u_a = L̄(q) a and u_b = L̄(q) b + h̄(q, q̇) for the two-link SCARA (eqs. 1, 3, 22)."""
    c2, s2 = math.cos(q[1]), math.sin(q[1])
    a1, a2, a3 = p[A1], p[A2], p[A3]
    m11, m12, m22 = a1 + 2.0 * a3 * c2, a2 + a3 * c2, a2
    w1, w2 = qd[0], qd[1]
    h1 = -a3 * s2 * (2.0 * w1 * w2 + w2 * w2)
    h2 = a3 * s2 * w1 * w1
    t_a0, t_a1 = m11 * a[0] + m12 * a[1], m12 * a[0] + m22 * a[1]
    t_b0, t_b1 = m11 * b[0] + m12 * b[1] + h1, m12 * b[0] + m22 * b[1] + h2
    for j in range(2):
        w = qd[j]
        kr = p[KR + j]
        fric = (p[DC + j] + p[DS + j] * math.exp(-(w / p[VS + j]) ** 2)) * math.tanh(w / p[EPS + j])
        ta = t_a0 if j == 0 else t_a1
        tb = t_b0 if j == 0 else t_b1
        u_a[j] = ta / kr
        u_b[j] = (tb + p[BV + j] * w) / kr + p[FV + j] * w + fric


class VoltageModel:
    """u_a = L̄(q) a and u_b = L̄(q) b + h̄(q, q̇) for one RobotModel, into preallocated arrays."""

    def __init__(self, model: RobotModel) -> None:
        self.model = model
        self.closed_form = bool(model.closed_form)
        self.params = pack(model) if self.closed_form else np.zeros(N_PARAMS)
        n = model.joints
        self._m = np.zeros((n, n))
        self._k = np.asarray(model.actuators.joint_torque_per_volt, dtype=np.float64)

    def evaluate(self, q: np.ndarray, qd: np.ndarray, a: np.ndarray, b: np.ndarray,
                 u_a: np.ndarray, u_b: np.ndarray) -> None:
        if self.closed_form:
            scara_voltage(self.params, q, qd, a, b, u_a, u_b)
            return
        self.model.inverse_voltage(q, qd, b, u_b)          # L̄ b + h̄
        np.dot(self.model.mass_matrix(q, self._m), a, out=u_a)
        u_a /= self._k

    def inertia_diagonal(self, q: np.ndarray) -> np.ndarray:
        """diag L̄(q) (V per rad/s²)."""
        return np.diag(self.model.mass_matrix(np.asarray(q, dtype=np.float64))).copy() / self._k


def controller_model(ctl: object, choice: str) -> RobotModel:
    """``controller.dynamics_model``: the robot's own model (exact) or the nominal one."""
    return ctl.robot_model if choice == "exact" else ctl.nominal_model
