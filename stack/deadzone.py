"""Inverse dead-zone compensation (Tao & Kokotović 1994), smoothed so the command does not chatter.

The amplifier's non-symmetric dead band passes m_r (v − b_r) above b_r, nothing inside, and
m_l (v − b_l) below b_l.  The inverse adds the band edge for the demanded direction,

    v = φ(u) (u / m_r + b_r) + (1 − φ(u)) (u / m_l + b_l),   φ(u) = (1 + tanh(u / δ)) / 2,

a smooth blend instead of a sign switch, so that near u = 0 the command passes smoothly through
the band instead of jumping between b_l and b_r every tick.  Applied to u_l + u_n, before limiting.
"""
from __future__ import annotations

import numpy as np

from stack.config import Bool, Mapping, Number, Vector
from stack import vecmath as vm
from stack.jit import njit

SCHEMA = Mapping({
    "enabled": Bool(False),
    "right_V": Vector(Number(min=0.0), "joints", [0.0, 0.0]),
    "left_V": Vector(Number(max=0.0), "joints", [0.0, 0.0]),
    "slope_right": Vector(Number(positive=True), "joints", [1.0, 1.0]),
    "slope_left": Vector(Number(positive=True), "joints", [1.0, 1.0]),
    "smoothing_V": Number(0.05, positive=True, doc="δ of the tanh blend"),
})


@njit
def _compensate(u: np.ndarray, right: np.ndarray, left: np.ndarray, mr: np.ndarray, ml: np.ndarray,
                delta: float, out: np.ndarray) -> None:
    for j in range(u.shape[0]):
        phi = 0.5 * (1.0 + vm.tanh(u[j] / delta))
        out[j] = phi * (u[j] / mr[j] + right[j]) + (1.0 - phi) * (u[j] / ml[j] + left[j])


class DeadZoneCompensator:
    """Adds the inverse of the amplifier's dead band to the demanded voltage, per joint."""

    def __init__(self, section: dict) -> None:
        self.enabled = bool(section["enabled"])
        self.right = np.asarray(section["right_V"], dtype=np.float64)
        self.left = np.asarray(section["left_V"], dtype=np.float64)
        self.slope_right = np.asarray(section["slope_right"], dtype=np.float64)
        self.slope_left = np.asarray(section["slope_left"], dtype=np.float64)
        self.delta = float(section["smoothing_V"])

    def apply(self, u: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Write the compensated command for ``u`` into ``out`` (a copy of ``u`` when disabled)."""
        if self.enabled:
            _compensate(u, self.right, self.left, self.slope_right, self.slope_left, self.delta, out)
        else:
            out[:] = u
        return out
