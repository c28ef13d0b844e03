"""The campaign's instrument can fail: ``FaultInjectingServoIO`` flags what the plant was driven with
above the limit (or NaN), commanded voltages over the limit, and non-zero writes after a safe stop.
(Every campaign and safety test asserts these are zero; here they must not be.)"""
from __future__ import annotations

import numpy as np

from drivers.sim import SimServoIO
from stack.config import load_config
from stack.testing.faults import FaultInjectingServoIO

ROBOT = load_config("configs/adeptone_xl.yaml")["robot"]


def ticks(io: FaultInjectingServoIO, volts, n: int = 5) -> None:
    for _ in range(n):
        io.read()
        io.write(np.asarray(volts, dtype=float))


def test_a_plant_driven_above_the_limit_or_with_nan_is_flagged_at_the_plant() -> None:
    limit = ROBOT["volt_limit_V"][0]
    plant = np.zeros(2)
    io = FaultInjectingServoIO(SimServoIO(ROBOT), plant_volts=lambda: plant)
    with io:
        io.enable()
        plant[:] = [0.5 * limit, -0.5 * limit]
        ticks(io, [0.1, 0.1])
        assert io.applied_violations == [] and io.max_applied_volts == 0.5 * limit
        plant[:] = [0.0, -2.0 * limit]                  # a doubled D/A LSB, say
        ticks(io, [0.1, 0.1], n=3)
        assert io.applied_violations == [5, 6, 7] and io.max_applied_volts == 2.0 * limit
        plant[:] = [np.nan, 0.0]
        ticks(io, [0.1, 0.1], n=1)
        assert io.applied_violations[-1] == 8
    assert io.limit_violations == []                     # the commands were within the limit


def test_a_command_over_the_limit_is_flagged_though_the_base_class_clips_it() -> None:
    limit = ROBOT["volt_limit_V"][1]
    io = FaultInjectingServoIO(SimServoIO(ROBOT))
    with io:
        io.enable()
        ticks(io, [0.0, 3.0 * limit], n=2)
        ticks(io, [np.inf, 0.0], n=1)
        io.reset_fault()                                 # NaN latched NON_FINITE: the wrapper records anyway
        ticks(io, [0.0, np.nan], n=1)
    assert io.limit_violations == [0, 1, 2, 3]
    assert io.applied_violations == []                   # clipped on the way: the plant never saw it


def test_non_zero_writes_after_the_safe_stop_are_counted() -> None:
    io = FaultInjectingServoIO(SimServoIO(ROBOT))
    with io:
        io.enable()
        ticks(io, [0.2, 0.2], n=2)
        io.safe_tick = 1                                 # as if the stop had come at tick 1
        ticks(io, [0.0, 0.0], n=2)
        ticks(io, [0.0, 0.3], n=3)
    assert io.nonzero_writes_after_safe == 3
