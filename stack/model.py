"""The simplified dynamic model the learning law uses, eq. (22): L̄(θ) θ̈ + h̄(θ, θ̇) = u.

L̄ = K⁻¹ M(θ) (volts per rad/s²), with M the two-link SCARA inertia matrix and K the per-joint
torque constant (N·m/V).  The learning law only needs L̄⁻¹(θ) = M(θ)⁻¹ K (through B of eq. 25).
The nominal model may be deliberately wrong (``controller.model_error``): the paper's point is
that a rough model is enough.
"""
from __future__ import annotations

import math

import numpy as np

from stack.jit import njit


@njit
def inertia_matrix(theta2: float, a1: float, a2: float, a3: float) -> tuple[float, float, float]:
    """M11, M12 = M21, M22 of the two-link SCARA inertia matrix M(θ) (eq. 1)."""
    c2 = math.cos(theta2)
    return a1 + 2.0 * a3 * c2, a2 + a3 * c2, a2


@njit
def inverse_inertia(theta2: float, a1: float, a2: float, a3: float, k: np.ndarray, coupled: bool,
                    out: np.ndarray) -> None:
    """out = L̄⁻¹(θ) = M(θ)⁻¹ K for the two-link SCARA (eqs. 22, 25); the decoupled (diagonal)
    model keeps only K_j / M_jj."""
    m11, m12, m22 = inertia_matrix(theta2, a1, a2, a3)
    if not coupled:
        out[0, 0] = k[0] / m11
        out[1, 1] = k[1] / m22
        out[0, 1] = 0.0
        out[1, 0] = 0.0
        return
    det = m11 * m22 - m12 * m12
    out[0, 0] = m22 / det * k[0]
    out[0, 1] = -m12 / det * k[1]
    out[1, 0] = -m12 / det * k[0]
    out[1, 1] = m11 / det * k[1]


class NominalModel:
    """L̄⁻¹(θ) of the (possibly wrong) nominal model used by the learning law."""

    def __init__(self, robot: dict, model_error: dict, coupled: bool = True) -> None:
        if robot["joints"] != 2:
            raise ValueError("the nominal learning model is the two-link SCARA's (robot.joints: 2)")
        d = robot["dynamics"]
        self.a1 = d["a1_kgm2"] * (1.0 + model_error["a1"])
        self.a2 = d["a2_kgm2"] * (1.0 + model_error["a2"])
        self.a3 = d["a3_kgm2"] * (1.0 + model_error["a3"])
        k = np.asarray(robot["actuator"]["torque_per_volt_Nm_per_V"], dtype=np.float64)
        self.k = k * (1.0 + np.asarray(model_error["torque_per_volt"], dtype=np.float64))
        self.coupled = bool(coupled)
        self.params = np.array([self.a1, self.a2, self.a3])
        self.out = np.zeros((2, 2))
