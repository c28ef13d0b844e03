"""The sensitivity b = ∂q/∂u_n of eq. (27), in the variants ``controller.sensitivity.kind`` selects.

With q̇ = p + B u (eq. 23) and B = [0; L̄⁻¹(θ)] (eq. 25), the paper approximates

    b ≅ ∫₀ᵗ B dτ ≅ Σ_{i≤k} (t_i − t_{i−1}) B(θ_i)                       eq. (27)

* ``literal``: that sum from the start of the trial.  It grows like t·B, so the effective learning
  rate grows through a trial, and its position block stays 0 (position error alone never learns).
* ``one_step``: b = Δt·B(θ_k): the effect of this tick's command on the next sample.
* ``window``: the sum over the last ``window_s`` seconds only (a sliding window): the effect of a
  command held for the window; bounded, and the same at every time of the trial.
* ``window_position``: ``window`` plus the position block w²/2·L̄⁻¹(θ), the effect of a command held
  for w on the angle, so position error drives learning too.
"""
from __future__ import annotations

import numpy as np

from stack.jit import njit
from stack.model import NominalModel
from stack.robot.adeptone import inverse_inertia

KINDS = {"literal": 0, "one_step": 1, "window": 2, "window_position": 3}


@njit
def update_b(kind: int, dt: float, window_s: float, theta: np.ndarray, model: np.ndarray,
             k: np.ndarray, coupled: bool, linv: np.ndarray, ring: np.ndarray, ring_state: np.ndarray,
             acc: np.ndarray, b: np.ndarray) -> None:
    """Advance b by one sample at the angles θ_k for the AdeptOne closed form.  b is (2n × n):
    [position; velocity].

    ``model`` = [a1, a2, a3] and ``k`` the torque constants of the nominal model; ``linv`` receives
    L̄⁻¹(θ_k) (eq. 25)."""
    inverse_inertia(theta[1], model[0], model[1], model[2], k, coupled, linv)
    accumulate_b(kind, dt, window_s, linv, ring, ring_state, acc, b)


@njit
def accumulate_b(kind: int, dt: float, window_s: float, linv: np.ndarray, ring: np.ndarray,
                 ring_state: np.ndarray, acc: np.ndarray, b: np.ndarray) -> None:
    """Advance b by one sample given L̄⁻¹(θ_k) (n × n, eq. 25) of any robot model."""
    n = linv.shape[0]
    if kind == 0:          # literal: running sum from the trial's start
        for i in range(n):
            for k in range(n):
                acc[i, k] += dt * linv[i, k]
    elif kind == 1:        # one step
        for i in range(n):
            for k in range(n):
                acc[i, k] = dt * linv[i, k]
    else:                  # sliding-window sum, kept in a ring buffer
        size = ring.shape[0]
        head = int(ring_state[0])
        filled = int(ring_state[1])
        for i in range(n):
            for k in range(n):
                acc[i, k] += dt * linv[i, k] - ring[head, i, k]
                ring[head, i, k] = dt * linv[i, k]
        head += 1
        if head == size:
            head = 0
        if filled < size:
            filled += 1
        ring_state[0] = head
        ring_state[1] = filled
    for i in range(n):
        for k in range(n):
            b[n + i, k] = acc[i, k]
            if kind == 3:
                b[i, k] = 0.5 * window_s * acc[i, k]     # w²/2·L̄⁻¹ = (w/2)·(w·L̄⁻¹)
            else:
                b[i, k] = 0.0


class Sensitivity:
    """Keeps b (2n × n) current, one sample a tick, for the nominal model and the chosen variant."""

    def __init__(self, section: dict, model: NominalModel, joints: int, period_s: float) -> None:
        self.kind_name = section["kind"]
        self.kind = KINDS[self.kind_name]
        self.window_s = float(section.get("window_s", 0.0))
        size = max(1, int(round(self.window_s / period_s))) if self.kind >= 2 else 1
        self.model = model
        self.ring = np.zeros((size, joints, joints))
        self.ring_state = np.zeros(2)
        self.acc = np.zeros((joints, joints))
        self.b = np.zeros((2 * joints, joints))

    def reset(self) -> None:
        """Start a new sum (at the start of each trial, and on re-enable)."""
        self.ring[:] = 0.0
        self.ring_state[:] = 0.0
        self.acc[:] = 0.0
        self.b[:] = 0.0

    def update(self, theta: np.ndarray, dt: float) -> np.ndarray:
        m = self.model
        if m.closed_form:           # the AdeptOne fast path: one compiled call
            update_b(self.kind, dt, self.window_s, theta, m.params, m.k, m.coupled, m.out, self.ring,
                     self.ring_state, self.acc, self.b)
        else:
            accumulate_b(self.kind, dt, self.window_s, m.inverse_inertia(theta), self.ring,
                         self.ring_state, self.acc, self.b)
        return self.b
