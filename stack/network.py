"""The neural-network controller u_n = V f(W q) of eq. (10) and its learning law, eqs. (11)-(21).

Three layers: 2n inputs (3n for the desired-state input [θd, θ̇d, θ̈d], ``network.input: desired``), ``hidden`` sigmoid nodes (the logistic f = 1/(1 + e^−z), or the bipolar
sigmoid tanh z with ``activation: tanh``), m = n linear outputs (paper: 4-4-2, no bias;
a bias input on each layer is an option).  Shapes: W is (inputs [+1], hidden), V is (hidden [+1], m),
so z_j = Σ_s w_sj q_s and u_nk = Σ_j v_jk f_j as in the paper.

Learning minimises E = ½ eᵀe, e = q_d − q (eq. 11), by gradient steps (eqs. 12-13):

    ∂E/∂v_jk = −eᵀ b_k f_j                         eqs. (14)-(17)
    ∂E/∂w_ij = −eᵀ b v_j f'(z_j) q_i               eqs. (18)-(21),  f' = f (1 − f) or 1 − f²
    Δv_jk = −γ_k ∂E/∂v_jk,   Δw_ij = −λ ∂E/∂w_ij

where b = ∂q/∂u_n (2n × m) is the sensitivity of eq. (27) (``stack.sensitivity``).  Both
increments are computed from the same (pre-update) weights.
"""
from __future__ import annotations

import math

import numpy as np

from stack import vecmath as vm
from stack.jit import njit


@njit
def forward(x: np.ndarray, W: np.ndarray, V: np.ndarray, bipolar: bool, f: np.ndarray,
            out: np.ndarray) -> None:
    """u_n = V f(W x), eq. (10).  ``x`` includes the bias input if W has one more row; so does ``f``."""
    n_in, hidden = W.shape[0], W.shape[1]
    for j in range(hidden):
        z = 0.0
        for s in range(n_in):
            z += W[s, j] * x[s]
        f[j] = vm.tanh(z) if bipolar else vm.sigmoid(z)
    for k in range(V.shape[1]):
        u = 0.0
        for j in range(V.shape[0]):
            u += V[j, k] * f[j]
        out[k] = u


@njit
def learn(e: np.ndarray, b: np.ndarray, x: np.ndarray, f: np.ndarray, W: np.ndarray, V: np.ndarray,
          gamma: np.ndarray, lam: float, bipolar: bool, g: np.ndarray, dv: np.ndarray) -> None:
    """One gradient step on W and V, eqs. (12)-(21).  ``g``/``dv`` are scratch arrays (m,) / (hidden,)."""
    m = V.shape[1]
    hidden = W.shape[1]
    # g_k = eᵀ b_k = −∂E/∂u_nk (eqs. 15, 16)
    for k in range(m):
        s = 0.0
        for i in range(e.shape[0]):
            s += e[i] * b[i, k]
        g[k] = s
    # back-propagated to the hidden nodes with the old V: δ_j = (eᵀ b v_j) f'(z_j) (eqs. 18-20)
    for j in range(hidden):
        s = 0.0
        for k in range(m):
            s += g[k] * V[j, k]
        dv[j] = s * ((1.0 - f[j] * f[j]) if bipolar else f[j] * (1.0 - f[j]))
    # Δv_jk = γ_k g_k f_j (eqs. 12, 14, 17)
    for j in range(V.shape[0]):
        for k in range(m):
            V[j, k] += gamma[k] * g[k] * f[j]
    # Δw_ij = λ δ_j q_i (eqs. 13, 18, 21)
    for i in range(W.shape[0]):
        for j in range(hidden):
            W[i, j] += lam * dv[j] * x[i]


class NeuralController:
    """The 2n-l-m network with its weights, scratch buffers and the learning law."""

    def __init__(self, section: dict, joints: int, inputs: int | None = None) -> None:
        self.bias = bool(section["bias"])
        self.bipolar = section["activation"] == "tanh"
        self.inputs = 2 * joints if inputs is None else int(inputs)     # 3n for the desired-state input
        self.hidden = int(section["hidden"])
        self.outputs = joints
        self.gamma = np.asarray(section["gamma"], dtype=np.float64)
        self.lam = float(section["lambda"])
        rng = np.random.default_rng(section["seed"])
        scale = float(section["init_scale"])
        self.W = rng.uniform(-scale, scale, (self.inputs + self.bias, self.hidden))
        self.V = np.zeros((self.hidden + self.bias, self.outputs))
        self.x = np.ones(self.inputs + self.bias)        # network input (+ bias 1)
        self.f = np.ones(self.hidden + self.bias)        # hidden outputs (+ bias 1)
        self.output = np.zeros(self.outputs)
        self._g = np.zeros(self.outputs)
        self._delta = np.zeros(self.hidden)

    @property
    def shape(self) -> list[int]:
        return [self.inputs, self.hidden, self.outputs]

    def set_input(self, first: np.ndarray, second: np.ndarray) -> np.ndarray:
        """Load the input vector q = [first; second] (e.g. [θ; θ̇]); the bias stays 1."""
        n = self.outputs
        self.x[:n] = first
        self.x[n:2 * n] = second
        return self.x

    def forward(self) -> np.ndarray:
        """u_n for the loaded input, eq. (10)."""
        forward(self.x, self.W, self.V, self.bipolar, self.f, self.output)
        return self.output

    def learn(self, e: np.ndarray, b: np.ndarray) -> None:
        """One learning step for the error e = q_d − q and sensitivity b, eqs. (12)-(21)."""
        learn(e, b, self.x, self.f, self.W, self.V, self.gamma, self.lam, self.bipolar, self._g,
              self._delta)

    def weight_norm(self) -> float:
        return float(math.sqrt(float((self.W ** 2).sum() + (self.V ** 2).sum())))

    def set_weights(self, W: np.ndarray, V: np.ndarray) -> None:
        if W.shape != self.W.shape or V.shape != self.V.shape:
            raise ValueError(f"weights of shape W{W.shape} V{V.shape} do not fit a network with "
                             f"W{self.W.shape} V{self.V.shape}")
        self.W[:] = W
        self.V[:] = V
