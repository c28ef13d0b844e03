"""The behaviour every driver shares lives once in ``ServoIO``'s public methods (DESIGN.md).

A minimal recording driver fills the hooks; the tests check what reaches the hook (the "drive"),
not what the core asked for: gating on the enabled state, NaN → 0 V + fault, clipping, the fault
latch that only ``reset_fault()`` clears, time order and per-joint freshness.
"""
from __future__ import annotations

import numpy as np
import pytest

from stack import Fault, FaultCode, FaultLatched, Feedback, ServoIO, ServoSpec


class Recorder(ServoIO):
    """A two-joint driver that records every hook call and every voltage it is given."""

    def __init__(self) -> None:
        self.spec = ServoSpec(joints=2, counts_per_rev=[1000, 1000], volt_limit=[6.0, 4.0],
                              period_s=0.001, counter_bits=32)
        self.t = 0.0
        self.calls: list[str] = []
        self.applied: list[np.ndarray] = []
        self.fresh: np.ndarray | None = None
        self.drive_fault: Fault | None = None
        self.advance = True
        self.fb = Feedback(time_s=0.0, counts=np.zeros(2, dtype=np.int64))

    def _open(self) -> None:
        self.calls.append("open")

    def _enable(self) -> None:
        self.calls.append("enable")

    def _read(self) -> Feedback:
        self.fb.time_s = self.t
        self.fb.fresh = self.fresh
        self.fb.fault = self.drive_fault
        return self.fb

    def _write(self, volts: np.ndarray) -> None:
        self.applied.append(volts.copy())
        if self.advance:
            self.t += self.spec.period_s

    def _disable(self) -> None:
        self.calls.append("disable")

    def _reset_fault(self) -> None:
        self.calls.append("reset")
        self.drive_fault = None

    def _close(self) -> None:
        self.calls.append("close")


def tick(io: ServoIO, volts) -> Feedback:
    fb = io.read()
    io.write(np.asarray(volts, dtype=np.float64))
    return fb


def test_nothing_but_0v_reaches_the_drive_unless_enabled():
    io = Recorder()
    io.open()
    tick(io, [5.0, 3.0])
    io.enable()
    tick(io, [5.0, 3.0])
    io.disable()
    tick(io, [5.0, 3.0])
    assert [a.tolist() for a in io.applied] == [[0.0, 0.0], [5.0, 3.0], [0.0, 0.0]]


def test_commands_are_clipped_to_each_joints_limit():
    io = Recorder()
    io.enable()
    tick(io, [100.0, -100.0])
    assert io.applied[-1].tolist() == [6.0, -4.0]


def test_nan_puts_out_0v_and_latches_non_finite_until_reset():
    io = Recorder()
    io.enable()
    tick(io, [np.nan, 1.0])
    assert io.applied[-1].tolist() == [0.0, 0.0]
    fb = tick(io, [1.0, 1.0])
    assert fb.fault.code is FaultCode.NON_FINITE and io.applied[-1].tolist() == [0.0, 0.0]
    with pytest.raises(FaultLatched, match="non_finite"):
        io.enable()                                  # enable() never clears a fault
    io.reset_fault()
    assert "reset" in io.calls and io.latched_fault is None and not io.enabled
    io.enable()
    assert tick(io, [1.0, 1.0]).fault is None and io.applied[-1].tolist() == [1.0, 1.0]


def test_a_drive_fault_is_latched_after_the_drive_stops_reporting_it():
    io = Recorder()
    io.enable()
    io.drive_fault = Fault(FaultCode.OVER_VOLTAGE, 1, "drive")
    tick(io, [1.0, 1.0])
    io.drive_fault = None                            # the drive forgot it: the host did not
    fb = tick(io, [1.0, 1.0])
    assert fb.fault.code is FaultCode.OVER_VOLTAGE and io.applied[-1].tolist() == [0.0, 0.0]


def test_time_going_back_is_a_protocol_fault():
    io = Recorder()
    io.enable()
    tick(io, [0.0, 0.0])
    tick(io, [0.0, 0.0])
    io.t -= 0.005
    assert tick(io, [0.0, 0.0]).fault.code is FaultCode.PROTOCOL


def test_a_stale_joint_is_flagged_and_times_out_after_stale_ticks_fault():
    io = Recorder()
    io.enable()
    tick(io, [0.0, 0.0])
    io.fresh = np.array([True, False])
    flags = []
    for _ in range(io.stale_ticks_fault):
        fb = tick(io, [0.0, 0.0])
        flags.append(fb.fresh.tolist())
    assert flags[0] == [True, False]
    assert fb.fault is not None and fb.fault.code is FaultCode.DRIVE_TIMEOUT and fb.fault.joint == 1


def test_a_time_stamp_that_does_not_advance_makes_every_joint_stale():
    io = Recorder()
    io.enable()
    tick(io, [0.0, 0.0])
    io.advance = False
    tick(io, [0.0, 0.0])                             # the last write that moved the clock is read here
    stale = []
    for _ in range(io.stale_ticks_fault):
        fb = tick(io, [0.0, 0.0])
        stale.append(fb.fault is None and not fb.fresh.any())
    assert stale == [True] * (io.stale_ticks_fault - 1) + [False]
    assert fb.fault.code is FaultCode.DRIVE_TIMEOUT and "disable" in io.calls
    io.reset_fault()
    io.advance = True
    io.enable()
    tick(io, [0.0, 0.0])
    assert tick(io, [0.0, 0.0]).fresh.tolist() == [True, True]


def test_reading_twice_in_one_tick_is_not_staleness():
    io = Recorder()
    io.enable()
    for _ in range(10):
        io.read()                                     # e.g. ControlLoop.enable() then the first tick
    assert io.read().fault is None and io.read().fresh.all()


def test_disable_and_close_are_safe_in_any_state_and_idempotent():
    io = Recorder()
    io.disable()
    io.close()                                        # never opened: nothing to release
    with io:
        io.enable()
    io.close()
    io.disable()
    assert io.calls.count("close") == 1 and io.calls.count("open") == 1 and not io.enabled
