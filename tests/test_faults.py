"""Seeded fault injection (stack.testing.faults) around ServoIOs, and the core's response to each kind."""
from __future__ import annotations

import json

import numpy as np
import pytest

from stack.runner import run_experiment
from stack.servoio import FaultCode, FaultLatched
from stack.testing.faults import KINDS, FaultPlan

FAST = ["output.figures=false", "trials.lead_in_periods=0"]

# the fault each kind must end in, and the documented bound on ticks from injection to safe state
EXPECTED = {
    "drop": ({FaultCode.DRIVE_TIMEOUT}, 1),
    "delay": ({FaultCode.DRIVE_TIMEOUT}, 1),
    "duplicate": ({FaultCode.DRIVE_TIMEOUT}, 1),
    "corrupt": ({FaultCode.POSITION_LIMIT, FaultCode.VELOCITY_LIMIT}, 0),
    "glitch": ({FaultCode.POSITION_LIMIT, FaultCode.VELOCITY_LIMIT}, 0),
    "drive_fault": ({FaultCode.OVER_VOLTAGE}, 0),
    "bus_error": ({FaultCode.BUS}, 1),
}


def _drive(fault_injector, plan: FaultPlan, seed: int = 0, ticks: int = 400):
    """Tick the raw wrapper at 0 V and return the faults it reported."""
    io = fault_injector(plan=plan, seed=seed)
    io.open()
    io.enable()
    faults = []
    for _ in range(ticks):
        fb = io.read()
        faults.append(fb.fault)
        io.write(np.zeros(io.spec.joints))
    return io, faults


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("start", [30, 2300])      # trial 0 (PD only) and trial 1 (learning)
def test_each_kind_is_detected_and_driven_to_zero_volts(kind, start, paper_cfg, fault_injector, tmp_path):
    cfg = paper_cfg(*FAST)
    io = fault_injector(plan=FaultPlan.single(kind, start), seed=start)
    summary = run_experiment(cfg, io, trials=1, out_dir=tmp_path)
    codes, bound = EXPECTED[kind]
    assert [FaultCode[f["code"].upper()] for f in summary["faults"]][0] in codes
    assert io.first_injection_tick == start
    assert 0 <= io.ticks_to_safe_state() <= bound
    assert io.limit_violations == [] and io.nonzero_writes_after_safe == 0
    assert not io.io.enabled and np.all(io.io.applied_volts == 0.0)
    written = json.loads((tmp_path / "summary.json").read_text())
    assert written["faults"] == summary["faults"] and written["completed"] is False
    assert written["trials"][-1]["driver_stats"]["fault_injection"]["first_tick"] == start
    assert not (tmp_path / "weights.json").exists()        # a failed run writes no weights


def test_same_seed_same_faults_different_seed_different_faults(fault_injector):
    plan = FaultPlan(drop_percent=20.0, corrupt_percent=5.0, missed_ticks_fault=3)
    runs = [_drive(fault_injector, plan, seed)[0].injected for seed in (7, 7, 8)]
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]


def test_drop_percent_is_the_rate_of_missing_feedback(fault_injector):
    plan = FaultPlan(drop_percent=25.0, missed_ticks_fault=1000)
    io, faults = _drive(fault_injector, plan, seed=3, ticks=4000)
    drops = io.injected_kinds()["drop"]
    assert 0.22 < drops / 4000 < 0.28
    assert all(f is None for f in faults)                # below the deadline: tolerated, not a fault


def test_drop_reports_drive_timeout_after_the_deadline(fault_injector):
    io, faults = _drive(fault_injector, FaultPlan(drop_percent=100.0, start_tick=10, missed_ticks_fault=3))
    first = next(i for i, f in enumerate(faults) if f is not None)
    assert first == 10 + 3 - 1 and faults[first].code == FaultCode.DRIVE_TIMEOUT
    assert faults[-1].code == FaultCode.DRIVE_TIMEOUT     # latched until reset_fault()
    with pytest.raises(FaultLatched):
        io.enable()                                      # enable() never clears a latched fault
    assert io.read().fault.code == FaultCode.DRIVE_TIMEOUT
    io.reset_fault()                                     # the explicit reset clears the latch
    io.enable()                                          # the deadline restarts
    assert io.read().fault is None


def test_dropped_feedback_holds_the_last_counts(fault_injector):
    io = fault_injector(plan=FaultPlan(drop_percent=100.0, start_tick=5, missed_ticks_fault=50))
    io.open()
    io.enable()
    seen = []
    for _ in range(12):
        seen.append(io.read().counts.copy())
        io.write(np.full(io.spec.joints, 5.0))
    assert not np.array_equal(seen[1], seen[4])           # moving before the drop
    assert all(np.array_equal(seen[4], s) for s in seen[5:])


def test_delay_without_driver_checks_hands_stale_feedback_to_the_core(fault_injector):
    reference = fault_injector()
    reference.open()
    reference.enable()
    io2 = fault_injector(plan=FaultPlan(delay_ticks=4, driver_checks=False))
    io2.open()
    io2.enable()
    times, ref_times = [], []
    for _ in range(10):
        times.append(io2.read().time_s)
        ref_times.append(reference.read().time_s)
        io2.write(np.ones(2))
        reference.write(np.ones(2))
    assert times[4:] == pytest.approx(ref_times[:6])


def test_corruption_gives_counts_within_the_counter_range(fault_injector):
    io, _ = _drive(fault_injector, FaultPlan(corrupt_percent=100.0), ticks=50)
    assert io.injected_kinds()["corrupt"] == 50
    counts = io.read().counts
    assert counts.min() >= 0 and counts.max() < 2 ** io.spec.counter_bits


def test_glitch_offsets_the_counter_and_wraps(fault_injector):
    big = 2 ** 32 - 5                                      # wraps the 32-bit counter
    io = fault_injector(plan=FaultPlan(glitch_counts=big, joint=1, start_tick=3))
    plain = fault_injector()
    for x in (io, plain):
        x.open()
        x.enable()
    for _ in range(6):
        a, b = io.read().counts.copy(), plain.read().counts.copy()
        io.write(np.zeros(2))
        plain.write(np.zeros(2))
    assert a[0] == b[0] and a[1] == (b[1] + big) % 2 ** 32


def test_bus_error_report_mode_holds_the_last_command_and_reports_bus(fault_injector):
    io = fault_injector(plan=FaultPlan(bus_error_percent=100.0, start_tick=3))
    io.open()
    io.enable()
    faults, applied = [], []
    for k in range(6):
        faults.append(io.read().fault)
        io.write(np.full(2, 1.0 + k))
        applied.append(float(io.io.applied_volts[0]))
    assert faults[3] is None and faults[4].code == FaultCode.BUS
    assert abs(applied[3] - 3.0) < 0.01                 # the lost command: the drive held the last one
    assert applied[4:] == [0.0, 0.0]                    # the latched BUS fault disabled the servo


def test_plan_rejects_bad_values():
    for bad in ({"drop_percent": 101}, {"delay_ticks": -1}, {"bus_error_mode": "explode"},
                {"missed_ticks_fault": 0}, {"start_tick": 5, "stop_tick": 2}):
        with pytest.raises(ValueError):
            FaultPlan(**bad)
    with pytest.raises(ValueError, match="unknown fault kind"):
        FaultPlan.single("meteor", 0)
