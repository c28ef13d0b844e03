"""The simulated arm: the full voltage-based model, eqs. (1)-(3), for any :class:`RobotModel`.

State per joint: angle θ, velocity θ̇ and motor torque τ (``x = [θ, θ̇, τ]``, 3n values).  Per control period the D/A voltage u is
held (zero-order hold) and the model is integrated with ``substeps`` RK4 steps:

    amplifier dead band:  v = m_r (u − b_r) above b_r, 0 inside, m_l (u − b_l) below b_l
    electrical, eq. (3):  T_e τ̇ + τ = K (v − f_v θ̇)                 (T_e = L/R, K = a/R)
    mechanical, eq. (1):  M(θ) θ̈ + H(θ, θ̇) θ̇ + b_v θ̇ + K D(θ̇) = τ    (g = 0: horizontal SCARA)

    M = [[a1 + 2 a3 cos θ2, a2 + a3 cos θ2], [a2 + a3 cos θ2, a2]]
    H θ̇ = [−a3 sin θ2 (2 θ̇1 θ̇2 + θ̇2²),  a3 sin θ2 θ̇1²]
    D(θ̇) = (d_c + d_s exp(−(θ̇/v_s)²)) tanh(θ̇/ε)     Coulomb + Stribeck, in volts as in eq. (3)

The Coulomb/dead-zone term D of eq. (3) is applied as the torque K·D it causes at steady state,
so it acts without the electrical lag.  With T_e → 0 the model reduces to the simplified
eq. (22), L̄ θ̈ + h̄ = u with L̄ = M/K, which is what the learning law uses.

The formulas above are the AdeptOne closed form (``stack.robot.adeptone``), compiled here as the fast
path (``step_plant``).  Any other :class:`stack.robot.RobotModel` is stepped by the same RK4 scheme
over its own ``forward_dynamics`` and ``friction`` (``ModelStepper``), with gear ratio r:
T_e τ̇ + τ = K r (v − f_v θ̇) and M(θ) θ̈ + h(θ, θ̇) + b_v θ̇ + K r D(θ̇) = τ.  A model with compiled
serial-chain parameters (``model.chain``, URDF robots) is stepped by the compiled ``step_chain``.
"""
from __future__ import annotations

import math

import numpy as np

from stack.errors import ConfigError
from stack import vecmath as vm
from stack.jit import njit
from stack.robot import RobotModel, robot_model_from_config
from stack.robot.chain import forward_dynamics as chain_forward_dynamics

# parameter vector layout (per joint j: index base + j)
P_A1, P_A2, P_A3 = 0, 1, 2
P_K, P_FV, P_TE, P_DC, P_DS, P_VS, P_EPS, P_BV, P_BR, P_BL, P_MR, P_ML = (3 + 2 * i for i in range(12))
N_PARAMS = 3 + 2 * 12


def pack_params(robot: dict, model: RobotModel | None = None) -> np.ndarray:
    """Flatten the AdeptOne closed form (``model``, or the one ``robot`` describes) and the validated
    ``robot.deadband`` into the kernel's parameter vector."""
    if robot["joints"] != 2:
        raise ValueError("the compiled AdeptOne plant models exactly 2 joints (robot.joints: 2)")
    model = robot_model_from_config(robot) if model is None else model
    a, db = model.actuators, robot["deadband"]
    p = np.zeros(N_PARAMS)
    p[P_A1], p[P_A2], p[P_A3] = model.params
    for base, values in ((P_K, a.joint_torque_per_volt), (P_FV, a.back_emf_V_s_per_rad),
                         (P_TE, a.electrical_time_constant_s), (P_DC, a.coulomb_V),
                         (P_DS, a.stribeck_V), (P_VS, a.stribeck_velocity_rad_s),
                         (P_EPS, a.friction_smoothing_rad_s), (P_BV, a.viscous_Nms_per_rad),
                         (P_BR, db["right_V"]), (P_BL, db["left_V"]), (P_MR, db["slope_right"]),
                         (P_ML, db["slope_left"])):
        p[base:base + 2] = values
    return p


@njit(inline="always")
def dead_band(u: float, br: float, bl: float, mr: float, ml: float) -> float:
    """The amplifier's dead band on one voltage (scalars: the lanes kernel's loops inline it too)."""
    if u > br:
        return mr * (u - br)
    if u < bl:
        return ml * (u - bl)
    return 0.0


@njit
def _derivatives(p: np.ndarray, v: np.ndarray, x: np.ndarray, rhs: np.ndarray, dx: np.ndarray) -> None:
    # x = [θ1, θ2, θ̇1, θ̇2, τ1, τ2]
    s2, c2 = vm.sincos(x[1])
    a1, a2, a3 = p[P_A1], p[P_A2], p[P_A3]
    m11 = a1 + 2.0 * a3 * c2
    m12 = a2 + a3 * c2
    m22 = a2
    w1, w2 = x[2], x[3]
    h1 = -a3 * s2 * (2.0 * w1 * w2 + w2 * w2)
    h2 = a3 * s2 * w1 * w1
    for j in range(2):
        w = x[2 + j]
        ds = p[P_DS + j]           # no Stribeck term (the default): the same number without the exp
        fric = (p[P_DC + j] + (ds * vm.exp(-(w / p[P_VS + j]) ** 2) if ds != 0.0 else 0.0)) \
            * vm.tanh(w / p[P_EPS + j])
        te = p[P_TE + j]
        target = p[P_K + j] * (v[j] - p[P_FV + j] * w)
        # T_e = 0: the electrical equation is algebraic and the torque follows the voltage at once
        tau = x[4 + j] if te > 0.0 else target
        rhs[j] = tau - p[P_BV + j] * w - p[P_K + j] * fric
        dx[4 + j] = (target - x[4 + j]) / te if te > 0.0 else 0.0
    rhs[0] -= h1
    rhs[1] -= h2
    det = m11 * m22 - m12 * m12
    dx[0] = w1
    dx[1] = w2
    dx[2] = (m22 * rhs[0] - m12 * rhs[1]) / det
    dx[3] = (-m12 * rhs[0] + m11 * rhs[1]) / det


@njit
def step_plant(p: np.ndarray, u: np.ndarray, x: np.ndarray, period: float, substeps: int,
               work: np.ndarray) -> None:
    """Advance state ``x`` by one control period under the held voltage ``u`` (RK4 sub-steps).

    ``work`` is a (6, 6) scratch array: four RK4 stages, a trial state, the dead-banded voltage."""
    v, rhs = work[5, 0:2], work[5, 2:4]
    for j in range(2):
        v[j] = dead_band(u[j], p[P_BR + j], p[P_BL + j], p[P_MR + j], p[P_ML + j])
    h = period / substeps
    k1, k2, k3, k4, xt = work[0], work[1], work[2], work[3], work[4]
    for _ in range(substeps):
        _derivatives(p, v, x, rhs, k1)
        for i in range(6):
            xt[i] = x[i] + 0.5 * h * k1[i]
        _derivatives(p, v, xt, rhs, k2)
        for i in range(6):
            xt[i] = x[i] + 0.5 * h * k2[i]
        _derivatives(p, v, xt, rhs, k3)
        for i in range(6):
            xt[i] = x[i] + h * k3[i]
        _derivatives(p, v, xt, rhs, k4)
        for i in range(6):
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    # with T_e = 0 the torque follows the voltage at once (algebraic electrical equation)
    for j in range(2):
        if p[P_TE + j] <= 0.0:
            x[4 + j] = p[P_K + j] * (v[j] - p[P_FV + j] * x[2 + j])


# rows of the per-joint actuator matrix of ``step_chain``
A_K, A_FV, A_TE, A_DC, A_DS, A_VS, A_EPS, A_BV, A_BR, A_BL, A_MR, A_ML = range(12)


def pack_actuators(model: RobotModel, deadband: dict) -> np.ndarray:
    """The (12 × n) actuator and dead-band matrix ``step_chain`` reads (rows ``A_*``)."""
    a = model.actuators
    return np.array([a.joint_torque_per_volt, a.back_emf_V_s_per_rad, a.electrical_time_constant_s,
                     a.coulomb_V, a.stribeck_V, a.stribeck_velocity_rad_s, a.friction_smoothing_rad_s,
                     a.viscous_Nms_per_rad, deadband["right_V"], deadband["left_V"],
                     deadband["slope_right"], deadband["slope_left"]], dtype=np.float64)


@njit
def _chain_derivatives(rot: np.ndarray, pos: np.ndarray, axis: np.ndarray, prismatic: np.ndarray,
                       mass: np.ndarray, hvec: np.ndarray, ibar: np.ndarray, armature: np.ndarray,
                       gravity: np.ndarray, pa: np.ndarray, v: np.ndarray, x: np.ndarray, tau: np.ndarray,
                       E: np.ndarray, r: np.ndarray, vel: np.ndarray, acc: np.ndarray, f: np.ndarray,
                       cm: np.ndarray, ch: np.ndarray, cI: np.ndarray, F: np.ndarray, M: np.ndarray,
                       L: np.ndarray, h: np.ndarray, dx: np.ndarray) -> None:
    n = v.shape[0]
    for j in range(n):
        w = x[n + j]
        ds = pa[A_DS, j]
        fric = (pa[A_DC, j] + (ds * math.exp(-(w / pa[A_VS, j]) ** 2) if ds != 0.0 else 0.0)) \
            * math.tanh(w / pa[A_EPS, j])
        te = pa[A_TE, j]
        target = pa[A_K, j] * (v[j] - pa[A_FV, j] * w)
        t = x[2 * n + j] if te > 0.0 else target
        tau[j] = t - pa[A_BV, j] * w - pa[A_K, j] * fric
        dx[2 * n + j] = (target - x[2 * n + j]) / te if te > 0.0 else 0.0
        dx[j] = w
    chain_forward_dynamics(rot, pos, axis, prismatic, mass, hvec, ibar, armature, gravity, x[0:n],
                           x[n:2 * n], tau, E, r, vel, acc, f, cm, ch, cI, F, M, L, h, dx[n:2 * n])


@njit
def step_chain(rot: np.ndarray, pos: np.ndarray, axis: np.ndarray, prismatic: np.ndarray,
               mass: np.ndarray, hvec: np.ndarray, ibar: np.ndarray, armature: np.ndarray,
               gravity: np.ndarray, pa: np.ndarray, u: np.ndarray, x: np.ndarray, period: float,
               substeps: int, work: np.ndarray, E: np.ndarray, r: np.ndarray, vel: np.ndarray,
               acc: np.ndarray, f: np.ndarray, cm: np.ndarray, ch: np.ndarray, cI: np.ndarray,
               F: np.ndarray, M: np.ndarray, L: np.ndarray, h: np.ndarray) -> None:
    """``step_plant`` for a serial chain of n joints (``stack.robot.chain``): the voltage model of
    eqs. (1)-(3) per joint, RK4 sub-steps.  ``work`` is (7, 3n) scratch; the rest is the chain's."""
    n = u.shape[0]
    m = 3 * n
    k1, k2, k3, k4, xt = work[0], work[1], work[2], work[3], work[4]
    v, tau = work[5, 0:n], work[6, 0:n]
    for j in range(n):
        v[j] = dead_band(u[j], pa[A_BR, j], pa[A_BL, j], pa[A_MR, j], pa[A_ML, j])
    dt = period / substeps
    for _ in range(substeps):
        _chain_derivatives(rot, pos, axis, prismatic, mass, hvec, ibar, armature, gravity, pa, v, x, tau,
                           E, r, vel, acc, f, cm, ch, cI, F, M, L, h, k1)
        for i in range(m):
            xt[i] = x[i] + 0.5 * dt * k1[i]
        _chain_derivatives(rot, pos, axis, prismatic, mass, hvec, ibar, armature, gravity, pa, v, xt, tau,
                           E, r, vel, acc, f, cm, ch, cI, F, M, L, h, k2)
        for i in range(m):
            xt[i] = x[i] + 0.5 * dt * k2[i]
        _chain_derivatives(rot, pos, axis, prismatic, mass, hvec, ibar, armature, gravity, pa, v, xt, tau,
                           E, r, vel, acc, f, cm, ch, cI, F, M, L, h, k3)
        for i in range(m):
            xt[i] = x[i] + dt * k3[i]
        _chain_derivatives(rot, pos, axis, prismatic, mass, hvec, ibar, armature, gravity, pa, v, xt, tau,
                           E, r, vel, acc, f, cm, ch, cI, F, M, L, h, k4)
        for i in range(m):
            x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    for j in range(n):
        if pa[A_TE, j] <= 0.0:
            x[2 * n + j] = pa[A_K, j] * (v[j] - pa[A_FV, j] * x[n + j])


class ChainStepper:
    """Steps a model with compiled serial-chain parameters (``model.chain``) by ``step_chain``."""

    def __init__(self, model: RobotModel, deadband: dict) -> None:
        c = model.chain
        n = model.joints
        self.args = (*c.model_args(), c.gravity, pack_actuators(model, deadband))
        self.work = np.zeros((7, 3 * n))
        self.scratch = c.fd_scratch()
        step_chain(*self.args, np.zeros(n), np.zeros(3 * n), 0.001, 1, self.work, *self.scratch)

    def step(self, u: np.ndarray, x: np.ndarray, period: float, substeps: int) -> None:
        step_chain(*self.args, u, x, period, substeps, self.work, *self.scratch)


@njit
def encoder_counts(x: np.ndarray, counts_per_rad: np.ndarray, bits: int, noise: np.ndarray,
                   out: np.ndarray) -> None:
    """Quantize the angles into wrapping ``bits``-bit counters (unsigned, as a counter chip holds them)."""
    for j in range(out.shape[0]):
        c = np.int64(math.floor(x[j] * counts_per_rad[j] + noise[j]))
        if bits < 64:
            mask = (np.int64(1) << np.int64(bits)) - np.int64(1)
            c = c & mask
        out[j] = c


class ModelStepper:
    """RK4 over the voltage model of eqs. (1)-(3) for any :class:`RobotModel` (``step`` has the
    signature of the compiled ``step_plant``'s data: held voltage ``u``, state ``x`` in place)."""

    def __init__(self, model: RobotModel, deadband: dict) -> None:
        self.model = model
        n = self.n = model.joints
        a = model.actuators
        self.kr = a.joint_torque_per_volt
        self.fv = a.back_emf_V_s_per_rad
        self.te = a.electrical_time_constant_s
        self.lag = self.te > 0.0
        self.inv_te = np.where(self.lag, 1.0 / np.where(self.lag, self.te, 1.0), 0.0)
        self.br = np.asarray(deadband["right_V"], dtype=np.float64)
        self.bl = np.asarray(deadband["left_V"], dtype=np.float64)
        self.mr = np.asarray(deadband["slope_right"], dtype=np.float64)
        self.ml = np.asarray(deadband["slope_left"], dtype=np.float64)
        self.v = np.zeros(n)
        self._k = np.zeros((4, 3 * n))
        self._xt = np.zeros(3 * n)
        self._fric = np.zeros(n)
        self._target = np.zeros(n)
        self._tau = np.zeros(n)

    def _derivatives(self, x: np.ndarray, dx: np.ndarray) -> None:
        n = self.n
        q, w, tau = x[:n], x[n:2 * n], x[2 * n:]
        target = self._target
        np.multiply(self.kr, self.v - self.fv * w, out=target)
        # T_e = 0: the electrical equation is algebraic and the torque follows the voltage at once
        np.copyto(self._tau, np.where(self.lag, tau, target))
        self._tau -= self.model.friction(w, self._fric)
        dx[:n] = w
        self.model.forward_dynamics(q, w, self._tau, dx[n:2 * n])
        np.multiply(target - tau, self.inv_te, out=dx[2 * n:])

    def step(self, u: np.ndarray, x: np.ndarray, period: float, substeps: int) -> None:
        for j in range(self.n):
            self.v[j] = dead_band(u[j], self.br[j], self.bl[j], self.mr[j], self.ml[j])
        h = period / substeps
        k1, k2, k3, k4 = self._k
        xt = self._xt
        for _ in range(substeps):
            self._derivatives(x, k1)
            np.multiply(k1, 0.5 * h, out=xt)
            xt += x
            self._derivatives(xt, k2)
            np.multiply(k2, 0.5 * h, out=xt)
            xt += x
            self._derivatives(xt, k3)
            np.multiply(k3, h, out=xt)
            xt += x
            self._derivatives(xt, k4)
            x += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        n = self.n
        x[2 * n:] = np.where(self.lag, x[2 * n:], self.kr * (self.v - self.fv * x[n:2 * n]))


class SimPlant:
    """The simulated n-joint arm: state, parameters, encoder and one-period stepping.

    ``model`` defaults to the one ``robot`` describes (``stack.robot.robot_model_from_config``);
    the AdeptOne closed form runs the compiled ``step_plant`` kernel."""

    def __init__(self, robot: dict, substeps: int = 4, noise_counts: float = 0.0, seed: int = 0,
                 initial_deg: list[float] | None = None, model: RobotModel | None = None) -> None:
        self.model = robot_model_from_config(robot) if model is None else model
        n = self.n = int(robot["joints"])
        if self.model.joints != n:
            raise ValueError(f"the robot model has {self.model.joints} joints, robot.joints is {n}")
        te = self.model.actuators.electrical_time_constant_s
        if te.max() > 0 and robot["period_s"] / substeps > 0.5 * te[te > 0].min():
            raise ValueError("simulation substeps too few for the electrical time constant "
                             f"(period/substeps must be at most T_e/2; raise substeps above {substeps})")
        self.period_s = float(robot["period_s"])
        self.substeps = int(substeps)
        self.counter_bits = int(robot["encoder"]["counter_bits"])
        self.counts_per_rad = np.asarray(robot["encoder"]["counts_per_rev"], dtype=np.float64) / (2 * math.pi)
        self.noise_counts = float(noise_counts)
        self._rng = np.random.default_rng(seed)
        self._noise = np.zeros(n)
        self.x = np.zeros(3 * n)
        self.initial = np.radians(initial_deg) if initial_deg is not None else np.zeros(n)
        self.ticks = 0
        if self.model.closed_form:
            self.params = pack_params(robot, self.model)
            self._work = np.zeros((6, 6))
            self._stepper = None
        else:
            chain = getattr(self.model, "chain", None) is not None
            self._stepper = (ChainStepper if chain else ModelStepper)(self.model, robot["deadband"])
        self.reset()
        # compile / load the kernels now, not in the first (possibly paced) tick
        if self._stepper is None:
            step_plant(self.params, np.zeros(2), self.x.copy(), self.period_s, self.substeps, self._work.copy())
        encoder_counts(self.x, self.counts_per_rad, self.counter_bits, self._noise, np.zeros(n, dtype=np.int64))

    @property
    def theta(self) -> np.ndarray:
        return self.x[0:self.n]

    @property
    def velocity(self) -> np.ndarray:
        return self.x[self.n:2 * self.n]

    @property
    def time_s(self) -> float:
        return self.ticks * self.period_s

    def reset(self, theta: np.ndarray | None = None) -> None:
        self.x[:] = 0.0
        self.x[0:self.n] = self.initial if theta is None else theta
        self.ticks = 0

    def step(self, volts: np.ndarray) -> None:
        """Hold ``volts`` (already through the D/A) for one period."""
        if self._stepper is None:
            step_plant(self.params, volts, self.x, self.period_s, self.substeps, self._work)
        else:
            self._stepper.step(volts, self.x, self.period_s, self.substeps)
        self.ticks += 1

    def read_counts(self, out: np.ndarray) -> np.ndarray:
        if self.noise_counts > 0.0:
            self._noise[:] = self._rng.normal(0.0, self.noise_counts, self.n)
        encoder_counts(self.x, self.counts_per_rad, self.counter_bits, self._noise, out)
        return out


#: the name the drivers know the plant by (it was the AdeptOne's only)
AdeptPlant = SimPlant


def plant_for_driver(robot: dict, substeps: int = 4, noise_counts: float = 0.0, seed: int = 0,
                     initial_deg: list[float] | None = None) -> SimPlant:
    """The plant of a driver's simulated servo or drive (``driver.options``: substeps, noise_counts,
    seed, initial_deg); a plant the options cannot build is a :class:`ConfigError` naming
    ``driver.options.substeps`` (the one option it can be)."""
    try:
        return SimPlant(robot, substeps, noise_counts, seed, initial_deg)
    except ValueError as exc:
        raise ConfigError(str(exc), "driver.options.substeps") from None
