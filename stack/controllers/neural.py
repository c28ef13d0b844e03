"""The paper's controller: PD/PID u_l (eq. 9) plus the online-learning network u_n (eq. 10).

Jiang (2010), Figs. 3 and 4: u = u_l + u_n (eq. 8), u_n = V f(W q) learned online by
back-propagating the error through the simplified model (eqs. 11-27, ``stack.network``,
``stack.sensitivity``).  The network's input q (``controller.structure``, ``network.input``):

* ``fig4`` + ``measured`` (the paper): q = [θ, θ̇], the measured state;
* ``fig3``: q = e = [θd − θ; θ̇d − θ̇], the tracking error;
* ``fig4`` + ``desired``: q = [θd/sθ, θ̇d/sω, θ̈d/sα], the desired state and acceleration, each
  scaled by its peak over one period of the trajectory (``plan``).  A state-only input can represent
  the inverse dynamics only where θ̈d is a function of (θd, θ̇d), and a measured input puts the
  encoder noise inside the gradient; the desired input does neither (issue 11's study).

The learning error is the loop's e (eq. 11), lag-matched when ``controller.velocity_error`` says so.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from stack.controllers.base import Controller
from stack.jit import njit
from stack.model import NominalModel
from stack.robot import RobotModel
from stack.network import NeuralController, forward, learn
from stack.pid import pid_step
from stack.safety import project_weights
from stack.robot.adeptone import inverse_inertia
from stack.sensitivity import Sensitivity, accumulate_b
from stack.weights import load_weights, save_weights

MEASURED, ERROR, DESIRED = 0, 1, 2


@njit
def fill_input(mode: int, theta: np.ndarray, vel: np.ndarray, qd: np.ndarray, ad: np.ndarray,
               e: np.ndarray, scale: np.ndarray, x: np.ndarray) -> None:
    """The network's input q: [θ, θ̇] (Fig. 4), e (Fig. 3) or the scaled [θd, θ̇d, θ̈d]."""
    n = theta.shape[0]
    for j in range(n):
        if mode == MEASURED:
            x[j] = theta[j]
            x[n + j] = vel[j]
        elif mode == ERROR:
            x[j] = e[j]
            x[n + j] = e[n + j]
        else:
            x[j] = qd[j] * scale[j]
            x[n + j] = qd[n + j] * scale[n + j]
            x[2 * n + j] = ad[j] * scale[2 * n + j]


@njit
def nn_command(mode: int, e: np.ndarray, qd: np.ndarray, ad: np.ndarray, theta: np.ndarray,
               vel: np.ndarray, dt: float, deg: float, gains: np.ndarray, conditional: bool,
               integ: np.ndarray, saturated: np.ndarray, u_l: np.ndarray, in_scale: np.ndarray,
               x: np.ndarray, W: np.ndarray, V: np.ndarray, bipolar: bool, f: np.ndarray,
               u_n: np.ndarray, C: np.ndarray) -> None:
    """u_l by eq. (9) and u_n = V f(W q) by eq. (10) (+ C q, the linear path, if C has rows), in
    one kernel call (one dispatch a tick)."""
    n = theta.shape[0]
    pid_step(e[:n], e[n:], qd[n:], dt, deg, gains, conditional, integ, saturated, u_l)
    fill_input(mode, theta, vel, qd, ad, e, in_scale, x)
    forward(x, W, V, bipolar, f, u_n)
    for i in range(C.shape[0]):
        for k in range(C.shape[1]):
            u_n[k] += C[i, k] * x[i]


@njit
def linear_step(C: np.ndarray, c_rate: float, gamma: np.ndarray, g: np.ndarray, x: np.ndarray) -> bool:
    """The linear path's gradient step ΔC_ik = c·γ_k g_k q_i (the output layer's gradient of eqs.
    (15)-(16), in place, no allocation); False if an entry is not finite.  No rows: nothing."""
    ok = True
    for i in range(C.shape[0]):
        for kk in range(C.shape[1]):
            C[i, kk] += c_rate * gamma[kk] * g[kk] * x[i]
            if not math.isfinite(C[i, kk]):
                ok = False
    return ok


@njit
def nn_learn_step(kind: int, dt: float, window_s: float, linv: np.ndarray, ring: np.ndarray,
                  ring_state: np.ndarray, acc: np.ndarray, b: np.ndarray, e: np.ndarray, x: np.ndarray,
                  f: np.ndarray, W: np.ndarray, V: np.ndarray, gamma: np.ndarray, lam: float, bipolar: bool,
                  g: np.ndarray, dv: np.ndarray, norm_max: float, C: np.ndarray, c_rate: float) -> bool:
    """Given this tick's L̄⁻¹(θ) of any nominal model (eq. 25): b of eq. (27), the gradient step of
    eqs. (12)-(21) (and ΔC_ik = c·γ_k g_k q_i, the same gradient for the linear path), and the
    projection into the weight ball, in one kernel call.  False if a weight is not finite."""
    accumulate_b(kind, dt, window_s, linv, ring, ring_state, acc, b)
    learn(e, b, x, f, W, V, gamma, lam, bipolar, g, dv)
    ok = linear_step(C, c_rate, gamma, g, x)
    return project_weights(W, V, norm_max) and ok


@njit
def nn_adapt(kind: int, dt: float, window_s: float, theta: np.ndarray, model: np.ndarray,
             k: np.ndarray, coupled: bool, linv: np.ndarray, ring: np.ndarray, ring_state: np.ndarray,
             acc: np.ndarray, b: np.ndarray, e: np.ndarray, x: np.ndarray, f: np.ndarray,
             W: np.ndarray, V: np.ndarray, gamma: np.ndarray, lam: float, bipolar: bool,
             g: np.ndarray, dv: np.ndarray, norm_max: float, C: np.ndarray, c_rate: float) -> bool:
    """``nn_learn_step`` for the AdeptOne closed form: L̄⁻¹(θ) from ``model`` = [a1, a2, a3] and the
    torque constants ``k`` (``stack.robot.adeptone``), in the same call."""
    inverse_inertia(theta[1], model[0], model[1], model[2], k, coupled, linv)
    return nn_learn_step(kind, dt, window_s, linv, ring, ring_state, acc, b, e, x, f, W, V, gamma, lam,
                         bipolar, g, dv, norm_max, C, c_rate)


class NeuralNetworkController(Controller):
    """PD + the three-layer network of eqs. (8)-(27), Fig. 3 or Fig. 4 structure."""

    kind = "nn"
    learns = True
    state_file = "weights.json"

    def __init__(self, cfg: dict, joints: int, period_s: float, robot_model: RobotModel | None = None) -> None:
        super().__init__(cfg, joints, period_s, robot_model)
        ctl = cfg["controller"]
        net = ctl["network"]
        if ctl["structure"] == "fig3":
            self.mode = ERROR
        else:
            self.mode = DESIRED if net["input"] == "desired" else MEASURED
        self.network = NeuralController(net, joints, 3 * joints if self.mode == DESIRED else 2 * joints)
        self.u_n = self.network.output     # the network writes u_n here; the budget clips it in place
        self.model = NominalModel(self.robot_model, ctl["model_error"], ctl["model_coupling"] == "coupled")
        self.nominal_model = self.model.model
        self.sensitivity = Sensitivity(ctl["sensitivity"], self.model, joints, period_s)
        self.scale = np.ones(3 * joints)
        # the linear path u_n += C q (network.linear; a functional-link term beside the hidden layer)
        self.C = np.zeros((self.network.x.shape[0] if net["linear"] else 0, joints))
        self.c_rate = float(net["linear_rate"])
        self._gamma0, self._lam0 = self.network.gamma.copy(), self.network.lam
        self._anneal = float(net["anneal_trials"])     # rates × 1/(1 + k/τ), k learning trials so far
        self._rate_factor = 1.0                         # the regression guard's factor
        self._learning_trials = 0

    def _plan(self, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray) -> None:
        if self.mode == DESIRED:      # each input in about [-1, 1]
            peaks = np.concatenate([np.abs(a).max(axis=0) for a in (pos, vel, acc)])
            self.scale[:] = 1.0 / np.maximum(peaks, 1e-6)

    def _reset(self) -> None:
        self.sensitivity.reset()

    def _begin_trial(self, trial: int, ticks: int, learning: bool) -> None:
        self.sensitivity.reset()          # the sum of eq. (27) restarts with each trial
        if learning:
            self._learning_trials += 1
            self._apply_rates()

    def _apply_rates(self) -> None:
        """γ, λ = the configured rates × the guard's factor × the schedule 1/(1 + k/τ)."""
        k = self._learning_trials - 1
        anneal = 1.0 / (1.0 + k / self._anneal) if self._anneal > 0.0 else 1.0
        self.network.gamma[:] = self._gamma0 * (self._rate_factor * anneal)
        self.network.lam = self._lam0 * self._rate_factor * anneal

    def _command(self, k: int, theta: np.ndarray, vel: np.ndarray, dt: float) -> None:
        p, net = self.pid, self.network                                         # eqs. (9), (10)
        nn_command(self.mode, self.e, self.qd, self.ad, theta, vel, dt, p.scale, p.gains, p.conditional,
                   p.integrator, p.saturated, p.output, self.scale, net.x, net.W, net.V, net.bipolar,
                   net.f, net.output, self.C)

    def _adapt(self, k: int, theta: np.ndarray, vel: np.ndarray, dt: float, norm_max: float) -> bool:
        s, m, net = self.sensitivity, self.model, self.network                 # eqs. (12)-(27)
        if not m.closed_form:       # any RobotModel: L̄⁻¹ through the model, then the same step
            return nn_learn_step(s.kind, dt, s.window_s, m.inverse_inertia(theta), s.ring, s.ring_state,
                                 s.acc, s.b, self.e, net.x, net.f, net.W, net.V, net.gamma, net.lam,
                                 net.bipolar, net._g, net._delta, norm_max, self.C, self.c_rate)
        return nn_adapt(s.kind, dt, s.window_s, theta, m.params, m.k, m.coupled, m.out, s.ring,
                        s.ring_state, s.acc, s.b, self.e, net.x, net.f, net.W, net.V, net.gamma,
                        net.lam, net.bipolar, net._g, net._delta, norm_max, self.C, self.c_rate)

    def _state(self) -> dict[str, np.ndarray]:
        if self.C.shape[0]:
            return {"W": self.network.W, "V": self.network.V, "C": self.C}
        return {"W": self.network.W, "V": self.network.V}

    def _scale_rate(self, factor: float) -> None:
        self._rate_factor *= factor
        self._apply_rates()

    def save(self, path: Path | str, *, config_hash: str, trials_learned: int, meta: dict | None = None) -> None:
        if self.C.shape[0]:     # W, V and the linear path C: the controller-state format (base class)
            return super().save(path, config_hash=config_hash, trials_learned=trials_learned, meta=meta)
        net = self.network
        save_weights(path, net.W, net.V, shape=net.shape, bias=net.bias, config_hash=config_hash,
                     trials_learned=trials_learned, **(meta or {}))

    def load(self, path: Path | str) -> int:
        if self.C.shape[0]:
            return super().load(path)
        net = self.network
        doc = load_weights(path, shape=net.shape, bias=net.bias)
        net.set_weights(doc["W"], doc["V"])
        return doc["trials_learned"]
