"""Encoder counts to joint angles, with counter wrap-around for any counter width.

The drive's counter has ``counter_bits`` bits and wraps.  Each tick the signed difference to the
previous reading is taken modulo 2^b,

    d = ((c_k - c_{k-1} + 2^(b-1)) mod 2^b) - 2^(b-1),

and accumulated, so the unwrapped position is continuous as long as a joint moves less than half
the counter range per tick.  A joint whose counts are not fresh this tick (``Feedback.fresh``) is
not differenced at all: its reference reading and its total stay as they were, so whatever a driver
leaves in a stale slot (held counts, zeros) never enters the unwrapped angle; ``stale`` counts the
stale readings per joint (the run's ``stale_readings``).
"""
from __future__ import annotations

import math

import numpy as np

from stack.jit import njit


@njit
def _unwrap(counts: np.ndarray, last: np.ndarray, total: np.ndarray, bits: int, fresh: np.ndarray,
            stale: np.ndarray) -> None:
    # d = ((c_k - c_{k-1} + 2^(b-1)) mod 2^b) - 2^(b-1), with the modulo as a bit mask so that no
    # intermediate needs more than 64 bits (two's-complement wrap-around is harmless under the mask)
    if bits >= 64:
        for j in range(counts.shape[0]):
            if fresh[j]:
                total[j] += counts[j] - last[j]
                last[j] = counts[j]
            else:
                stale[j] += 1
        return
    half = np.int64(1) << np.int64(bits - 1)
    mask = (half - np.int64(1)) * np.int64(2) + np.int64(1)       # 2^b - 1 without overflow
    for j in range(counts.shape[0]):
        if not fresh[j]:
            stale[j] += 1
            continue
        d = ((counts[j] - last[j] + half) & mask) - half
        total[j] += d
        last[j] = counts[j]


@njit
def _to_rad(total: np.ndarray, rad_per_count: np.ndarray, offset: np.ndarray, out: np.ndarray) -> None:
    for j in range(total.shape[0]):
        out[j] = offset[j] + total[j] * rad_per_count[j]


@njit
def _decode(counts: np.ndarray, last: np.ndarray, total: np.ndarray, bits: int,
            rad_per_count: np.ndarray, offset: np.ndarray, out: np.ndarray, fresh: np.ndarray,
            stale: np.ndarray) -> None:
    """One tick: unwrap, then convert to radians (one kernel call on the hot path)."""
    _unwrap(counts, last, total, bits, fresh, stale)
    _to_rad(total, rad_per_count, offset, out)


class EncoderDecoder:
    """Turns raw wrapping counts into unwrapped joint angles in radians."""

    def __init__(self, counts_per_rev: list[int] | np.ndarray, counter_bits: int) -> None:
        self.bits = int(counter_bits)
        self.rad_per_count = 2.0 * math.pi / np.asarray(counts_per_rev, dtype=np.float64)
        n = self.rad_per_count.shape[0]
        self._last = np.zeros(n, dtype=np.int64)
        self._total = np.zeros(n, dtype=np.int64)
        self._offset = np.zeros(n)
        self._all_fresh = np.ones(n, dtype=np.bool_)
        self.stale = np.zeros(n, dtype=np.int64)     # stale readings per joint, cumulative
        self.theta = np.zeros(n)

    def reset(self, counts: np.ndarray, theta0: np.ndarray | None = None) -> np.ndarray:
        """Take ``counts`` as the reference reading; the angle there is ``theta0`` (else counts·Δ)."""
        self._last[:] = counts
        self._total[:] = 0
        if theta0 is None:
            # interpret the counter as a signed b-bit value (the drive's zero is the joint's zero)
            c = np.asarray(counts, dtype=np.int64)
            if self.bits < 64:
                half = 1 << (self.bits - 1)
                c = ((c + half) & ((1 << self.bits) - 1)) - half
            self._offset[:] = c * self.rad_per_count
        else:
            self._offset[:] = theta0
        _to_rad(self._total, self.rad_per_count, self._offset, self.theta)
        return self.theta

    def update(self, counts: np.ndarray, fresh: np.ndarray | None = None) -> np.ndarray:
        """Read ``counts`` (int64 array); returns the unwrapped angles (rad), updated in place.

        ``fresh`` (bool per joint, None = all): a stale joint keeps its last unwrapped angle."""
        _decode(counts, self._last, self._total, self.bits, self.rad_per_count, self._offset, self.theta,
                self._all_fresh if fresh is None else fresh, self.stale)
        return self.theta
