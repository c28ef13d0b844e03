"""The robot-model seam: rigid-body dynamics of a serial arm plus its voltage-driven actuators.

One :class:`RobotModel` object is shared by the simulated plant, the learning law's nominal model
(L̄ = M/K of eq. 22) and model-based controllers (computed torque, feed-forward, Slotine–Li).
Every quantity is per joint, for any number of joints n; angles in rad, torques in N·m at the joint.

The rigid body (eq. 1 of Jiang 2010, with gravity kept for arms that are not horizontal):

    M(q) q̈ + h(q, q̇) = τ − τ_f(q̇),         h = C(q, q̇) q̇ + g(q)

and per joint the actuator of eqs. (2)-(3), a voltage-driven motor through a gear of ratio r:

    T_e τ̇ + τ = K r (u − f_v q̇)               (T_e = L/R; K = a/R motor torque per volt, N·m/V)
    τ_f(q̇) = b_v q̇ + K r D(q̇),  D(q̇) = (d_c + d_s exp(−(q̇/v_s)²)) tanh(q̇/ε)   (volts, eq. 3)

With T_e → 0 this is the simplified model the learning law uses, eq. (22):
L̄(q) q̈ + h̄(q, q̇) = u with L̄ = M/(K r) and h̄ = (h + b_v q̇)/(K r) + f_v q̇ + D(q̇).
The rotor inertia J_m of each motor appears at the joint as r² J_m on M's diagonal (the armature).

Subclasses fill two hooks, ``_mass_matrix`` and ``_bias``; they may override
``_forward_dynamics`` / ``_inverse_dynamics`` with a faster algorithm (ABA, RNEA).  Everything else
(friction, the voltage model, L̄⁻¹, argument checks and output buffers) lives here once.
"""
from __future__ import annotations

import abc
import dataclasses
import math

import numpy as np


@dataclasses.dataclass(frozen=True, eq=False)
class Actuators:
    """Per-joint actuator and friction data (each an array of length n), eqs. (2)-(3)."""

    torque_per_volt: np.ndarray           # K = a/R, motor torque per volt, N·m/V
    gear_ratio: np.ndarray                # r: joint torque / motor torque (1: direct drive)
    rotor_inertia_kgm2: np.ndarray        # J_m at the motor shaft; r² J_m at the joint
    electrical_time_constant_s: np.ndarray  # T_e = L/R
    back_emf_V_s_per_rad: np.ndarray      # f_v, volts per joint rad/s
    viscous_Nms_per_rad: np.ndarray       # b_v, at the joint
    coulomb_V: np.ndarray                 # d_c of D(q̇), volts
    stribeck_V: np.ndarray                # d_s, break-away excess over Coulomb, volts
    stribeck_velocity_rad_s: np.ndarray   # v_s
    friction_smoothing_rad_s: np.ndarray  # ε, tanh width of the Coulomb term

    @classmethod
    def from_config(cls, robot: dict) -> "Actuators":
        """From a validated ``robot`` config section (``robot.actuator``)."""
        a = robot["actuator"]
        n = robot["joints"]

        def vec(key: str, default: float) -> np.ndarray:
            return np.asarray(a.get(key, [default] * n), dtype=np.float64).copy()

        return cls(vec("torque_per_volt_Nm_per_V", 1.0), vec("gear_ratio", 1.0),
                   vec("rotor_inertia_kgm2", 0.0), vec("electrical_time_constant_s", 0.0),
                   vec("back_emf_V_s_per_rad", 0.0), vec("viscous_Nms_per_rad", 0.0),
                   vec("coulomb_V", 0.0), vec("stribeck_V", 0.0), vec("stribeck_velocity_rad_s", 0.05),
                   vec("friction_smoothing_rad_s", 0.002))

    @property
    def joints(self) -> int:
        return int(self.torque_per_volt.shape[0])

    @property
    def joint_torque_per_volt(self) -> np.ndarray:
        """K r: joint torque per volt at steady state (N·m/V), the K of L̄ = M/K (eq. 22)."""
        return self.torque_per_volt * self.gear_ratio

    @property
    def armature_kgm2(self) -> np.ndarray:
        """r² J_m: the rotor inertias as seen at the joints (added to M's diagonal)."""
        return self.gear_ratio ** 2 * self.rotor_inertia_kgm2

    def scaled(self, torque_per_volt_error: np.ndarray) -> "Actuators":
        """A copy with K scaled by (1 + error) per joint (a deliberately wrong nominal model)."""
        return dataclasses.replace(self, torque_per_volt=self.torque_per_volt * (1.0 + torque_per_volt_error))


class RobotModel(abc.ABC):
    """Dynamics of an n-joint serial arm and its actuators.

    Public methods take 1-D arrays of length n and return an array; pass ``out`` to fill a
    preallocated one (no allocation on the hot path).  Subclasses implement ``_mass_matrix`` and
    ``_bias`` (and may override ``_forward_dynamics``, ``_inverse_dynamics``, ``perturbed``).
    """

    #: True when the model is the AdeptOne closed form that the compiled kernels implement directly
    closed_form: bool = False

    def __init__(self, name: str, actuators: Actuators) -> None:
        self.name = name
        self.actuators = actuators
        self.joints = actuators.joints
        n = self.joints
        self._m = np.zeros((n, n))
        self._h = np.zeros(n)

    # ------------------------------------------------------------------ hooks

    @abc.abstractmethod
    def _mass_matrix(self, q: np.ndarray, out: np.ndarray) -> None:
        """Fill ``out`` (n × n) with the joint-space inertia matrix M(q), armature included."""

    @abc.abstractmethod
    def _bias(self, q: np.ndarray, qd: np.ndarray, out: np.ndarray) -> None:
        """Fill ``out`` (n) with h(q, q̇) = C(q, q̇) q̇ + g(q) (Coriolis, centrifugal, gravity)."""

    def _inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, out: np.ndarray) -> None:
        self._mass_matrix(q, self._m)
        self._bias(q, qd, self._h)
        np.dot(self._m, qdd, out=out)
        out += self._h

    def _forward_dynamics(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, out: np.ndarray) -> None:
        self._mass_matrix(q, self._m)
        self._bias(q, qd, self._h)
        out[:] = np.linalg.solve(self._m, tau - self._h)

    # ------------------------------------------------------------------ rigid body

    def mass_matrix(self, q: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """M(q), n × n, symmetric positive definite (eq. 1), the rotor inertias included."""
        out = np.zeros((self.joints, self.joints)) if out is None else out
        self._mass_matrix(q, out)
        return out

    def bias(self, q: np.ndarray, qd: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """h(q, q̇) = C(q, q̇) q̇ + g(q), N·m (eq. 1: H(θ, θ̇) θ̇ + g(θ))."""
        out = np.zeros(self.joints) if out is None else out
        self._bias(q, qd, out)
        return out

    def gravity(self, q: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """g(q) = h(q, 0), N·m."""
        return self.bias(q, np.zeros(self.joints), out)

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                         out: np.ndarray | None = None) -> np.ndarray:
        """τ = M(q) q̈ + h(q, q̇): the joint torque the rigid body needs (friction not included)."""
        out = np.zeros(self.joints) if out is None else out
        self._inverse_dynamics(q, qd, qdd, out)
        return out

    def forward_dynamics(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray,
                         out: np.ndarray | None = None) -> np.ndarray:
        """q̈ = M(q)⁻¹ (τ − h(q, q̇)) for the joint torques τ (friction not included)."""
        out = np.zeros(self.joints) if out is None else out
        self._forward_dynamics(q, qd, tau, out)
        return out

    # ------------------------------------------------------------------ actuators (eqs. 2-3)

    def friction(self, qd: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """τ_f = b_v q̇ + K r D(q̇): viscous + Coulomb/Stribeck friction torque at the joints (eq. 3)."""
        a = self.actuators
        out = np.zeros(self.joints) if out is None else out
        for j in range(self.joints):
            w = qd[j]
            d = (a.coulomb_V[j] + a.stribeck_V[j] * math.exp(-(w / a.stribeck_velocity_rad_s[j]) ** 2)) \
                * math.tanh(w / a.friction_smoothing_rad_s[j])
            out[j] = a.viscous_Nms_per_rad[j] * w + a.torque_per_volt[j] * a.gear_ratio[j] * d
        return out

    def inverse_voltage(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                        out: np.ndarray | None = None) -> np.ndarray:
        """u = L̄(q) q̈ + h̄(q, q̇): the steady-state voltage (T_e → 0, eq. 22) for q̈ at (q, q̇):
        u = (M q̈ + h + τ_f(q̇)) / (K r) + f_v q̇.  The computed-torque / feed-forward law in volts."""
        out = np.zeros(self.joints) if out is None else out
        self._inverse_dynamics(q, qd, qdd, out)
        out += self.friction(qd)
        a = self.actuators
        out /= a.joint_torque_per_volt
        out += a.back_emf_V_s_per_rad * qd
        return out

    def inverse_inertia(self, q: np.ndarray, coupled: bool = True, out: np.ndarray | None = None) -> np.ndarray:
        """L̄⁻¹(q) = M(q)⁻¹ K r (rad/s² per volt, eqs. 22 and 25).  ``coupled=False`` keeps only the
        diagonal model K_j r_j / M_jj (what ``controller.model_coupling: decoupled`` means)."""
        n = self.joints
        out = np.zeros((n, n)) if out is None else out
        self._mass_matrix(q, self._m)
        k = self.actuators.joint_torque_per_volt
        if coupled:
            out[:, :] = np.linalg.inv(self._m) * k[None, :]
        else:
            out[:, :] = 0.0
            for j in range(n):
                out[j, j] = k[j] / self._m[j, j]
        return out

    # ------------------------------------------------------------------ nominal models

    def perturbed(self, model_error: dict) -> "RobotModel":
        """A deliberately wrong copy for the learning law or a controller: ``model_error`` is the
        validated ``controller.model_error`` section (relative errors; 0.3 = +30 %).  The base
        class applies ``torque_per_volt`` (per joint) and ``inertia`` (all of M and h); the
        closed form also knows its own lumped parameters (a1, a2, a3)."""
        for key in ("a1", "a2", "a3"):
            if model_error.get(key, 0.0) != 0.0:
                from stack.errors import ConfigError
                raise ConfigError(f"applies to the AdeptOne closed form only (robot {self.name!r} is not)",
                                  f"controller.model_error.{key}")
        inertia = float(model_error.get("inertia", 0.0))
        k_err = np.asarray(model_error.get("torque_per_volt", np.zeros(self.joints)), dtype=np.float64)
        if inertia == 0.0 and not k_err.any():
            return self
        return _Perturbed(self, 1.0 + inertia, self.actuators.scaled(k_err))

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name!r}: {self.joints} joints>"


class _Perturbed(RobotModel):
    """Another model with M and h scaled by one factor and other actuator constants."""

    def __init__(self, base: RobotModel, scale: float, actuators: Actuators) -> None:
        super().__init__(base.name, actuators)
        self.base, self.scale = base, scale

    def _mass_matrix(self, q: np.ndarray, out: np.ndarray) -> None:
        self.base._mass_matrix(q, out)
        out *= self.scale

    def _bias(self, q: np.ndarray, qd: np.ndarray, out: np.ndarray) -> None:
        self.base._bias(q, qd, out)
        out *= self.scale
