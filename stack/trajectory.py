"""Desired joint trajectories: each gives θd, θ̇d and θ̈d (radians) at any time.

The paper's "triangle functions" are trigonometric functions (三角関数): the default is the sine
θd,j(t) = offset_j + A_j sin(2πt/T).  Also offered:

* ``one_minus_cos``: θd,j = offset_j + A_j (1 − cos(2πt/T)) - starts at rest; the same
  peak-to-peak excursion, velocity and acceleration as the sine;
* ``triangle``: a band-limited triangle wave (odd harmonics up to ``harmonics``),
  θd = A Σ_k (−1)^((k−1)/2) sin(kωt)/k² / Σ_k 1/k², k = 1, 3, 5, ... (the Fourier series of the
  triangle, scaled so that its peak is exactly A_j).
"""
from __future__ import annotations

import math

import numpy as np


class Trajectory:
    """A periodic desired trajectory built from a validated ``trajectory`` config section."""

    def __init__(self, section: dict) -> None:
        self.kind = section["kind"]
        self.amplitude = np.radians(np.asarray(section["amplitude_deg"], dtype=np.float64))
        self.offset = np.radians(np.asarray(section["offset_deg"], dtype=np.float64))
        self.period_s = float(section["period_s"])
        self.omega = 2.0 * math.pi / self.period_s
        self.harmonics = int(section["harmonics"])

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """θd, θ̇d, θ̈d at the times ``t`` (shape (N,)); each result has shape (N, joints)."""
        t = np.asarray(t, dtype=np.float64)[:, None]
        a, w = self.amplitude[None, :], self.omega
        if self.kind == "sine":
            pos = a * np.sin(w * t)
            vel = a * w * np.cos(w * t)
            acc = -a * w * w * np.sin(w * t)
        elif self.kind == "one_minus_cos":
            pos = a * (1.0 - np.cos(w * t))
            vel = a * w * np.sin(w * t)
            acc = a * w * w * np.cos(w * t)
        else:  # band-limited triangle
            pos = np.zeros((t.shape[0], a.shape[1]))
            vel = np.zeros_like(pos)
            acc = np.zeros_like(pos)
            ks = range(1, self.harmonics + 1, 2)
            peak = sum(1.0 / (k * k) for k in ks)    # the partial sum's value at t = T/4
            for k in ks:
                c = (-1.0) ** ((k - 1) // 2) / (k * k) / peak
                pos += c * a * np.sin(k * w * t)
                vel += c * a * k * w * np.cos(k * w * t)
                acc -= c * a * (k * w) ** 2 * np.sin(k * w * t)
        return pos + self.offset[None, :], vel, acc

    def start(self) -> np.ndarray:
        """θd(0): where a trial starts."""
        return self.sample(np.zeros(1))[0][0]


def delayed(rows: np.ndarray, rate: np.ndarray, delay_s: float, period_s: float) -> np.ndarray:
    """``rows`` (ticks × joints, one row a period) delayed by ``delay_s``: linear interpolation
    between rows, and before the first row a linear extrapolation back along ``rate`` (the
    derivative of ``rows``).  Used for θ̇d delayed by the velocity estimator's lag."""
    ticks = rows.shape[0]
    shift = delay_s / period_s
    idx = np.arange(ticks) - shift
    out = np.empty_like(rows)
    lo = np.floor(idx).astype(np.int64)
    frac = (idx - lo)[:, None]
    inside = lo >= 0
    a = np.clip(lo, 0, ticks - 1)
    b = np.clip(lo + 1, 0, ticks - 1)
    out[:] = rows[a] * (1.0 - frac) + rows[b] * frac
    before = ~inside
    if before.any():
        out[before] = rows[0][None, :] + rate[0][None, :] * (idx[before][:, None] * period_s)
    return out
