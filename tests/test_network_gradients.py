"""The learning law's gradients, eqs. (14)-(21), against finite differences of E (eq. 11).

With the sensitivity approximation of eq. (27), q depends on the weights through
q(w) = q0 + b (u_n(w) − u_n(w0)); the learning step must equal −rate · ∂E/∂w of that E.
"""
from __future__ import annotations

import numpy as np
import pytest

from stack.network import NeuralController


def _net(activation: str, bias: bool, seed: int) -> NeuralController:
    return NeuralController({"hidden": 4, "bias": bias, "activation": activation, "gamma": [0.07, 0.04],
                             "lambda": 0.01, "init_scale": 1.0, "seed": seed}, 2)


@pytest.mark.parametrize("activation", ["sigmoid", "tanh"])
@pytest.mark.parametrize("bias", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_learning_step_is_the_gradient_of_E(activation: str, bias: bool, seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    net = _net(activation, bias, seed)
    net.V[:] = rng.normal(0.0, 1.0, net.V.shape)
    net.set_input(rng.normal(0, 0.7, 2), rng.normal(0, 2.0, 2))
    b = rng.normal(0.0, 0.5, (4, 2))
    e0 = rng.normal(0.0, 0.2, 4)              # e = q_d − q0
    u0 = net.forward().copy()
    W0, V0 = net.W.copy(), net.V.copy()

    def energy(W: np.ndarray, V: np.ndarray) -> float:
        probe = _net(activation, bias, seed)
        probe.W[:], probe.V[:] = W, V
        probe.x[:] = net.x
        u = probe.forward()
        e = e0 - b @ (u - u0)                  # q(w) = q0 + b (u_n(w) − u_n(w0))
        return 0.5 * float(e @ e)

    def numeric_gradient(which: str) -> np.ndarray:
        base = W0 if which == "W" else V0
        grad = np.zeros_like(base)
        h = 1e-6
        for idx in np.ndindex(base.shape):
            plus, minus = base.copy(), base.copy()
            plus[idx] += h
            minus[idx] -= h
            if which == "W":
                grad[idx] = (energy(plus, V0) - energy(minus, V0)) / (2 * h)
            else:
                grad[idx] = (energy(W0, plus) - energy(W0, minus)) / (2 * h)
        return grad

    grad_W, grad_V = numeric_gradient("W"), numeric_gradient("V")

    net.learn(e0, b)
    np.testing.assert_allclose(net.V - V0, -net.gamma[None, :] * grad_V, rtol=1e-5, atol=1e-10)  # eq. (12)
    np.testing.assert_allclose(net.W - W0, -net.lam * grad_W, rtol=1e-5, atol=1e-10)           # eq. (13)
    assert np.abs(grad_W).max() > 1e-4 and np.abs(grad_V).max() > 1e-4


def test_zero_error_learns_nothing() -> None:
    net = _net("tanh", False, 0)
    net.set_input(np.array([0.3, -0.2]), np.array([1.0, 0.5]))
    net.forward()
    W0, V0 = net.W.copy(), net.V.copy()
    net.learn(np.zeros(4), np.ones((4, 2)))
    assert np.array_equal(W0, net.W) and np.array_equal(V0, net.V)
