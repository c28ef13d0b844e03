"""D/A converter quantization, shared by every simulated backend and the CAN codec.

A ``bits``-bit converter over ``range_V = [lo, hi]`` has a step of (hi − lo) / 2^bits; a command
is rounded to the nearest step and saturated at the converter's ends.  Counts are signed,
centred on the middle of the range.
"""
from __future__ import annotations

import numpy as np

from stack.jit import njit


@njit
def quantize(volts: np.ndarray, mid: float, lsb: float, lo_count: int, hi_count: int,
              counts: np.ndarray) -> None:
    for j in range(volts.shape[0]):
        v = volts[j]
        if not np.isfinite(v):
            c = 0
        else:
            x = np.rint((v - mid) / lsb)
            if x < lo_count:
                x = lo_count
            elif x > hi_count:
                x = hi_count
            c = np.int64(x)
        counts[j] = c


@njit
def quantize_to_volts(volts: np.ndarray, mid: float, lsb: float, lo_count: int, hi_count: int,
                      counts: np.ndarray, applied: np.ndarray) -> bool:
    """Quantize ``volts`` into ``counts`` and the voltage put out into ``applied``; False if any was non-finite."""
    finite = True
    for j in range(volts.shape[0]):
        if not np.isfinite(volts[j]):
            finite = False
    quantize(volts, mid, lsb, lo_count, hi_count, counts)
    for j in range(volts.shape[0]):
        applied[j] = mid + counts[j] * lsb
    return finite


class DacQuantizer:
    """Converts volts to D/A counts and back."""

    def __init__(self, range_V: list[float], bits: int) -> None:
        lo, hi = float(range_V[0]), float(range_V[1])
        self.bits = int(bits)
        self.mid = 0.5 * (lo + hi)
        self.lsb = (hi - lo) / float(1 << self.bits)
        self.lo_count = -(1 << (self.bits - 1))
        self.hi_count = (1 << (self.bits - 1)) - 1
        self.quantize(np.zeros(1), np.zeros(1, dtype=np.int64), np.zeros(1))   # compile / load now

    def quantize(self, volts: np.ndarray, counts: np.ndarray, applied: np.ndarray) -> bool:
        """D/A counts for ``volts`` into ``counts``, the voltage put out into ``applied``; False if any
        command was non-finite (it is put out as 0 V)."""
        return quantize_to_volts(volts, self.mid, self.lsb, self.lo_count, self.hi_count, counts, applied)

    def volts(self, count: int) -> float:
        """The voltage the converter puts out for one count value (as ``quantize_to_volts`` does)."""
        return self.mid + count * self.lsb

    def in_range(self, count: int) -> bool:
        return self.lo_count <= count <= self.hi_count
