"""Checks that any ServoIO keeps the contract of DESIGN.md (usable from an adapter's tests)."""
from __future__ import annotations

import numpy as np

from stack.servoio import Feedback, ServoIO, ServoSpec


def check_servo_contract(io: ServoIO, ticks: int = 20) -> None:
    """Disable before open, open, enable, cycle ``ticks`` times at 0 V, disable twice, close twice;
    assert the contract of ``stack.servoio.ServoIO`` (see docs/adapters.md)."""
    assert isinstance(io, ServoIO), "the driver must be a ServoIO"
    assert isinstance(io.spec, ServoSpec), "ServoIO.spec must be a ServoSpec"
    n = io.spec.joints
    io.disable()                          # safe in any state, even before open()
    io.open()
    try:
        io.enable()
        last = -np.inf
        for _ in range(ticks):
            fb = io.read()
            assert isinstance(fb, Feedback), "read() must return a Feedback"
            assert fb.time_s >= last, "time_s must not go backwards"
            assert fb.fault is None, f"unexpected fault at 0 V: {fb.fault}"
            counts = np.asarray(fb.counts)
            assert counts.shape == (n,) and counts.dtype == np.int64, "counts: int64 array, one per joint"
            last = fb.time_s
            io.write(np.zeros(n))
        io.disable()
        io.disable()                      # safe more than once
    finally:
        io.close()
        io.close()                        # idempotent
