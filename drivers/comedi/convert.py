"""Volts <-> raw codes of a Comedi analog channel: comedilib's ``comedi_from_phys``/``comedi_to_phys``.

A channel with range [min, max] and ``maxdata`` (2^bits − 1) maps a voltage v to

    code = floor((v − min) / (max − min) · maxdata + 0.5),  saturated to [0, maxdata]   (comedi_from_phys)
    v    = min + code · (max − min) / maxdata                                         (comedi_to_phys)

so one LSB is (max − min) / maxdata (305.18 µV for 16 bits over ±10 V) and a voltage is put out
within LSB/2 of the command.  The 0 V code is ``code(0)``: on a bipolar 16-bit ±10 V range that is
32768, i.e. +152.6 µV (no code is exactly 0 V when maxdata is odd).  :class:`ChannelTable` holds
the per-joint tables as arrays (allocated once) and converts a whole command vector per tick.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np


def from_phys(volts: float, lo: float, hi: float, maxdata: int) -> int:
    """comedilib's ``comedi_from_phys`` for one value."""
    s = (volts - lo) / (hi - lo) * maxdata
    if s < 0:
        return 0
    if s > maxdata:
        return maxdata
    return int(math.floor(s + 0.5))


def to_phys(code: int, lo: float, hi: float, maxdata: int) -> float:
    """comedilib's ``comedi_to_phys`` (``COMEDI_OOR_NUMBER`` behaviour: end codes stay numbers)."""
    return lo + code * (hi - lo) / maxdata


class ChannelTable:
    """Per-joint range and code limits of the D/A channels, converting a command vector at once.

    ``limit_V[j]`` is the joint's voltage limit: the codes put out stay inside
    [ceil(code(−limit)), floor(code(+limit))] (before rounding), so even the half-LSB rounding of
    ``comedi_from_phys`` never puts out a voltage beyond the limit.
    """

    def __init__(self, ranges: Sequence[tuple[float, float]], maxdata: Sequence[int],
                 limit_V: Sequence[float]) -> None:
        self.lo = np.array([r[0] for r in ranges], dtype=float)
        self.hi = np.array([r[1] for r in ranges], dtype=float)
        self.maxdata = np.array(maxdata, dtype=float)
        self.span = self.hi - self.lo
        self.lsb = self.span / self.maxdata
        limit = np.asarray(limit_V, dtype=float)
        self.lo_code = np.ceil((-limit - self.lo) / self.lsb - 1e-9).astype(np.int64)
        self.hi_code = np.floor((limit - self.lo) / self.lsb + 1e-9).astype(np.int64)
        self.zero_code = np.array([from_phys(0.0, lo, hi, int(m))
                                   for lo, hi, m in zip(self.lo, self.hi, maxdata)], dtype=np.int64)
        self._scaled = np.zeros(len(ranges))

    def codes(self, volts: np.ndarray, out: np.ndarray) -> None:
        """``comedi_from_phys`` of every joint's command into ``out`` (int64), held inside the limits."""
        s = self._scaled
        np.subtract(volts, self.lo, out=s)
        np.divide(s, self.span, out=s)      # the order of comedi_from_phys: / (max − min) · maxdata
        np.multiply(s, self.maxdata, out=s)
        s += 0.5
        np.floor(s, out=s)
        np.clip(s, self.lo_code, self.hi_code, out=s)
        out[:] = s

    def volts(self, codes: np.ndarray, out: np.ndarray) -> None:
        """``comedi_to_phys`` of every joint's code into ``out``."""
        np.multiply(codes, self.span, out=out)   # the order of comedi_to_phys: · (max − min) / maxdata
        np.divide(out, self.maxdata, out=out)
        out += self.lo
