"""Encoder velocity estimation: every estimator behind one interface.

The network's velocity input and its gradient both see the estimator's noise: a backward
difference of a quantized angle has a noise of Δ/(T√6) RMS (Δ = 2π/counts), about 36 °/s at 4096
counts/rev and 1 ms.  Estimators work on the unwrapped angle from :mod:`stack.encoder`.

Kinds (``controller.velocity.kind``):

* ``backward_difference`` - (θ_k − θ_{k−1}) / T, no filtering (the reference for benchmarks);
* ``lowpass`` - backward difference through a first-order low-pass at ``cutoff_hz``.
"""
from __future__ import annotations

import abc
import math

import numpy as np

from stack.config import Mapping, Number, Tagged
from stack.jit import njit

SCHEMA = Tagged({
    "backward_difference": Mapping({}),
    "lowpass": Mapping({"cutoff_hz": Number(100.0, positive=True)}),
}, "lowpass")


class VelocityEstimator(abc.ABC):
    """Estimates joint velocities (rad/s) from unwrapped joint angles (rad), one sample a tick."""

    def __init__(self, joints: int, period_s: float) -> None:
        self.period_s = period_s
        self.velocity = np.zeros(joints)

    @abc.abstractmethod
    def reset(self, theta: np.ndarray, velocity: np.ndarray | None = None) -> None:
        """Re-sync to the measured state: the next update starts from ``theta`` (and ``velocity``)."""

    @abc.abstractmethod
    def update(self, theta: np.ndarray, dt: float) -> np.ndarray:
        """Take the angle sampled ``dt`` seconds after the previous one; returns the velocity estimate."""


@njit
def _lowpass_step(theta: np.ndarray, last: np.ndarray, vel: np.ndarray, dt: float, alpha: float) -> None:
    for j in range(theta.shape[0]):
        raw = (theta[j] - last[j]) / dt
        vel[j] += alpha * (raw - vel[j])
        last[j] = theta[j]


class LowPassDifference(VelocityEstimator):
    """Backward difference through a first-order low-pass (alpha = 1 gives the plain difference)."""

    def __init__(self, joints: int, period_s: float, cutoff_hz: float | None) -> None:
        super().__init__(joints, period_s)
        self.tau = 0.0 if cutoff_hz is None else 1.0 / (2.0 * math.pi * cutoff_hz)
        self._last = np.zeros(joints)
        self._dt_cached = -1.0
        self._alpha = 1.0

    def reset(self, theta: np.ndarray, velocity: np.ndarray | None = None) -> None:
        self._last[:] = theta
        self.velocity[:] = 0.0 if velocity is None else velocity

    def update(self, theta: np.ndarray, dt: float) -> np.ndarray:
        if dt != self._dt_cached:   # exact discretisation of the first-order low-pass
            self._dt_cached = dt
            self._alpha = 1.0 if self.tau == 0.0 else 1.0 - math.exp(-dt / self.tau)
        _lowpass_step(theta, self._last, self.velocity, dt, self._alpha)
        return self.velocity


def make_estimator(section: dict, joints: int, period_s: float) -> VelocityEstimator:
    """Build the estimator a validated ``controller.velocity`` section names."""
    kind = section["kind"]
    if kind == "backward_difference":
        return LowPassDifference(joints, period_s, None)
    if kind == "lowpass":
        return LowPassDifference(joints, period_s, section["cutoff_hz"])
    raise ValueError(f"unknown velocity estimator {kind!r}")  # the schema prevents this
