"""The contract checker (stack.testing.contract) passes a correct adapter and catches each way a
broken one can violate the contract: no spec, NaN, clipping, output after disable, output at
enable, a fault not latched until reset_fault()."""
from __future__ import annotations

import numpy as np
import pytest

from stack import Feedback, ServoIO, ServoSpec
from stack.testing.contract import check_servo_contract

SPEC = ServoSpec(joints=2, counts_per_rev=[4096, 4096], volt_limit=[10.0, 5.0], period_s=0.001, counter_bits=32)


class Toy(ServoIO):
    """A correct adapter on the base class's hooks: its D/A is ``applied_volts``."""

    def __init__(self) -> None:
        self.spec = SPEC
        self.t = 0.0
        self.applied_volts = np.zeros(2)
        self._fb = Feedback(0.0, np.zeros(2, dtype=np.int64))

    def _open(self) -> None: ...
    def _enable(self) -> None: ...
    def _disable(self) -> None:
        self.applied_volts[:] = 0.0

    def _read(self) -> Feedback:
        self._fb.time_s = self.t
        self._fb.fault = None
        return self._fb

    def _write(self, volts: np.ndarray) -> None:
        self.applied_volts[:] = volts
        self.t += 0.001


def test_a_correct_adapter_passes():
    check_servo_contract(Toy())


def test_the_builtin_sim_and_can_servos_pass(sim_servo, can_servo):
    check_servo_contract(sim_servo)
    check_servo_contract(can_servo())


def test_an_adapter_without_spec_is_told_to_set_it():
    class NoSpec(Toy):
        def __init__(self) -> None:
            super().__init__()
            del self.spec
    with pytest.raises(AssertionError, match=r"set self.spec"):
        check_servo_contract(NoSpec())


class PassThrough(Toy):
    """Overrides write() and skips the base class: whatever comes in goes out."""

    def write(self, volts: np.ndarray) -> None:
        self._write(np.asarray(volts, dtype=np.float64))


class NoClip(Toy):
    def write(self, volts: np.ndarray) -> None:
        self._write(np.nan_to_num(np.asarray(volts, dtype=np.float64)) * self.enabled)


class LeaksAfterDisable(Toy):
    def write(self, volts: np.ndarray) -> None:
        if not self.enabled:
            self._write(np.clip(np.asarray(volts, dtype=np.float64), -5, 5))
        else:
            super().write(volts)


class StartsLive(Toy):
    def _enable(self) -> None:
        self.applied_volts[:] = 1.0          # the amplifier comes up with the old command


class Forgets(Toy):
    """Drops the latched fault: read() reports it once, then clears it itself."""

    def read(self) -> Feedback:
        fb = super().read()
        if fb.fault is not None:
            self._io_latched = None
        return fb


@pytest.mark.parametrize("broken, message", [
    (PassThrough, "clipping"),
    (NoClip, "clipping"),
    (LeaksAfterDisable, "nothing out after disable"),
    (StartsLive, "0 V at enable"),
    (Forgets, "must be refused|stay latched"),
])
def test_each_broken_adapter_is_caught(broken, message):
    with pytest.raises(AssertionError, match=message):
        check_servo_contract(broken())


def test_nan_passed_through_is_caught():
    class NanThrough(Toy):
        def write(self, volts):
            v = np.asarray(volts, dtype=np.float64)
            if np.isnan(v).any():
                self._write(v)
            else:
                super().write(v)
    with pytest.raises(AssertionError, match="NaN must go out as 0 V"):
        check_servo_contract(NanThrough())


def test_a_fault_the_drive_keeps_reporting_survives_reset_fault():
    """The base drops only the fault it wrote into a reused Feedback itself, never the drive's own."""
    from stack import Fault, FaultCode

    class Stuck(Toy):
        fault = Fault(FaultCode.OVER_VOLTAGE, 0, "drive keeps reporting")

        def _read(self) -> Feedback:
            fb = super()._read()
            fb.fault = self.fault
            return fb

    io = Stuck()
    io.open()
    io.enable()
    assert io.read().fault is Stuck.fault
    io.reset_fault()                      # the drive did not clear it: still reported, latched again
    io.write(np.zeros(2))
    assert io.read().fault is Stuck.fault and io.latched_fault is Stuck.fault
