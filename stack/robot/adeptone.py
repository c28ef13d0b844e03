"""The AdeptOne XL joints 1-2 in closed form: the two-link SCARA of Jiang (2010), eqs. (1) and (22).

    M(θ) = [[a1 + 2 a3 cos θ2, a2 + a3 cos θ2], [a2 + a3 cos θ2, a2]]
    H(θ, θ̇) θ̇ = [−a3 sin θ2 (2 θ̇1 θ̇2 + θ̇2²),  a3 sin θ2 θ̇1²],   g = 0 (horizontal plane)

with the lumped inertias a1, a2, a3 (kg·m², rotor inertias included) of ``robot.dynamics``.  This
is the fast path: the simulated plant (``drivers.sim.plant``) and the learning law's sensitivity
(``stack.sensitivity``) run compiled kernels of these same formulas, so the paper's results are
computed exactly as before the model seam existed.
"""
from __future__ import annotations

import numpy as np

from stack.errors import ConfigError
from stack import vecmath as vm
from stack.jit import njit
from stack.robot.base import Actuators, RobotModel


@njit
def inertia_matrix(theta2: float, a1: float, a2: float, a3: float) -> tuple[float, float, float]:
    """M11, M12 = M21, M22 of the two-link SCARA inertia matrix M(θ) (eq. 1)."""
    c2 = vm.sincos(theta2)[1]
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


class AdeptOneModel(RobotModel):
    """The closed-form two-link SCARA; ``params`` = [a1, a2, a3] (kg·m²)."""

    closed_form = True

    def __init__(self, a1: float, a2: float, a3: float, actuators: Actuators, name: str = "adeptone_xl") -> None:
        if actuators.joints != 2:
            raise ConfigError(f"the AdeptOne closed form has 2 joints, got {actuators.joints}; "
                              "give robot.model.urdf for another arm", "robot.joints")
        if actuators.rotor_inertia_kgm2.any():
            raise ConfigError("the AdeptOne's lumped a1, a2 include the rotors: leave it 0 "
                              "(or describe the arm by robot.model.urdf)", "robot.actuator.rotor_inertia_kgm2")
        super().__init__(name, actuators)
        self.params = np.array([a1, a2, a3], dtype=np.float64)

    @classmethod
    def from_config(cls, robot: dict) -> "AdeptOneModel":
        d = robot["dynamics"]
        return cls(d["a1_kgm2"], d["a2_kgm2"], d["a3_kgm2"], Actuators.from_config(robot),
                   robot.get("name", "adeptone_xl"))

    def _mass_matrix(self, q: np.ndarray, out: np.ndarray) -> None:
        m11, m12, m22 = inertia_matrix(q[1], self.params[0], self.params[1], self.params[2])
        out[0, 0], out[0, 1], out[1, 0], out[1, 1] = m11, m12, m12, m22

    def _bias(self, q: np.ndarray, qd: np.ndarray, out: np.ndarray) -> None:
        s2 = vm.sincos(q[1])[0]
        a3 = self.params[2]
        out[0] = -a3 * s2 * (2.0 * qd[0] * qd[1] + qd[1] * qd[1])
        out[1] = a3 * s2 * qd[0] * qd[0]

    def inverse_inertia(self, q: np.ndarray, coupled: bool = True, out: np.ndarray | None = None) -> np.ndarray:
        out = np.zeros((2, 2)) if out is None else out
        inverse_inertia(q[1], self.params[0], self.params[1], self.params[2],
                        self.actuators.joint_torque_per_volt, coupled, out)
        return out

    def perturbed(self, model_error: dict) -> RobotModel:
        """a1, a2, a3 scaled by (1 + model_error.a1/a2/a3), K by (1 + torque_per_volt[j]),
        and everything by (1 + inertia)."""
        s = 1.0 + float(model_error.get("inertia", 0.0))
        a = [self.params[i] * (1.0 + model_error.get(key, 0.0)) for i, key in enumerate(("a1", "a2", "a3"))]
        if s != 1.0:
            a = [x * s for x in a]
        k_err = np.asarray(model_error.get("torque_per_volt", [0.0, 0.0]), dtype=np.float64)
        return AdeptOneModel(a[0], a[1], a[2], self.actuators.scaled(k_err), self.name)
