"""Seeded fault injection (stack.testing.faults) around ServoIOs, and the core's response to each kind.

The injector reports nothing itself for lost, late and repeated feedback: every detection asserted
here is the core's (the ServoIO base class's time-order and freshness rules, the loop's prediction
and its supervisor)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from drivers.sim import SimServoIO
from stack.loop import SIGNALS
from stack.runner import TrialRunner, run_experiment
from stack.servoio import FaultCode, FaultLatched
from stack.testing.faults import KINDS, FaultInjectingServoIO, FaultPlan

FAST = ["output.figures=false", "trials.lead_in_periods=0"]

# the fault each kind must end in, and the documented bound on ticks from injection to safe state
# (stale feedback: the base class's stale_ticks_fault = 3 stale readings, the third one faults)
EXPECTED = {
    "drop": ({FaultCode.DRIVE_TIMEOUT}, 2),
    "delay": ({FaultCode.PROTOCOL}, 0),
    "duplicate": ({FaultCode.DRIVE_TIMEOUT}, 2),
    "corrupt": ({FaultCode.POSITION_LIMIT, FaultCode.VELOCITY_LIMIT}, 0),
    "glitch": ({FaultCode.POSITION_LIMIT, FaultCode.VELOCITY_LIMIT}, 0),
    "drive_fault": ({FaultCode.OVER_VOLTAGE}, 0),
    "bus_error": ({FaultCode.BUS}, 1),
    "reverse": ({FaultCode.FOLLOWING_ERROR, FaultCode.VELOCITY_LIMIT, FaultCode.POSITION_LIMIT}, 600),
}
SILENT = ("drop", "delay", "duplicate")        # kinds the injector reports nothing about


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
    if kind in SILENT:                                     # found by the core, not told by the injector
        assert "injected" not in summary["faults"][0]["detail"]
    assert io.first_injection_tick == start
    assert 0 <= io.ticks_to_safe_state() <= bound
    assert io.limit_violations == [] and io.applied_violations == [] and io.nonzero_writes_after_safe == 0
    assert not io.io.enabled and np.all(io.io.applied_volts == 0.0)
    written = json.loads((tmp_path / "summary.json").read_text())
    assert written["faults"] == summary["faults"] and written["completed"] is False
    assert written["trials"][-1]["driver_stats"]["fault_injection"]["first_tick"] == start
    assert not (tmp_path / "weights.json").exists()        # a failed run writes no weights


def test_same_seed_same_faults_different_seed_different_faults(fault_injector):
    plan = FaultPlan(drop_percent=20.0, corrupt_percent=5.0, joint=0)
    runs = [_drive(fault_injector, plan, seed)[0].injected for seed in (7, 7, 8)]
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]


def test_drop_percent_is_the_rate_of_missing_feedback(fault_injector):
    io = fault_injector(plan=FaultPlan(drop_percent=25.0), seed=3)
    io.open()
    io.enable()
    for _ in range(4000):
        io.read()
        io.write(np.zeros(2))
        if io.latched_fault is not None:      # three misses in a row: the base class's timeout
            io.reset_fault()
            io.enable()
    assert 0.22 < io.injected_kinds()["drop"] / 4000 < 0.28


def test_lost_feedback_is_reported_by_the_base_class_not_the_injector(fault_injector):
    io, faults = _drive(fault_injector, FaultPlan(drop_percent=100.0, start_tick=10))
    first = next(i for i, f in enumerate(faults) if f is not None)
    assert first == 10 + 3 - 1 and faults[first].code == FaultCode.DRIVE_TIMEOUT    # stale_ticks_fault = 3
    assert "injected" not in faults[first].detail
    assert faults[-1].code == FaultCode.DRIVE_TIMEOUT     # latched until reset_fault()
    with pytest.raises(FaultLatched):
        io.enable()                                      # enable() never clears a latched fault
    assert io.read().fault.code == FaultCode.DRIVE_TIMEOUT
    io.reset_fault()                                     # the explicit reset clears the latch
    assert io.latched_fault is None
    io.enable()


def test_dropped_feedback_repeats_the_last_reading_unflagged(fault_injector):
    io = fault_injector(plan=FaultPlan.burst("drop", 5, 2))
    io.open()
    io.enable()
    seen = []
    for _ in range(9):
        fb = io.read()
        seen.append((fb.time_s, fb.counts.copy(), fb.fresh.copy(), fb.fault))
        io.write(np.full(io.spec.joints, 5.0))
    assert not np.array_equal(seen[1][1], seen[4][1])          # moving before the drop
    for k in (5, 6):                                           # the last reading again, nothing said ...
        assert seen[k][0] == seen[4][0] and np.array_equal(seen[k][1], seen[4][1])
        assert seen[k][3] is None and not seen[k][2].any()     # ... the base class marks it stale
    assert seen[7][0] > seen[4][0] and seen[7][2].all()        # fresh again


def test_a_late_reading_is_a_protocol_fault_of_the_base_class(fault_injector):
    io, faults = _drive(fault_injector, FaultPlan.burst("delay", 40, 1, delay_ticks=4), ticks=60)
    assert faults[39] is None and faults[40].code == FaultCode.PROTOCOL
    assert "went back" in faults[40].detail and "injected" not in faults[40].detail


@pytest.mark.parametrize("kind, params", [("drop", {}), ("duplicate", {}), ("delay", {"delay_ticks": 1}),
                                          ("drop", {"joint": 0}), ("drop", {"joint": 1})])
@pytest.mark.parametrize("lost", [1, 2])
def test_one_or_two_stale_readings_are_predicted_and_counted_not_faults(kind, params, lost, paper_cfg,
                                                                         fault_injector, tmp_path):
    cfg = paper_cfg(*FAST)
    io = fault_injector(plan=FaultPlan.burst(kind, 2600, lost, **params), seed=lost)
    summary = run_experiment(cfg, io, trials=1, out_dir=tmp_path)
    assert summary["completed"] and summary["faults"] == []
    stale = summary["trials"][1]["stale_readings"]             # the core saw them, and predicted
    joints = [params["joint"]] if "joint" in params else [0, 1]
    for j in range(2):
        if j in joints:
            assert 1 <= stale[j] <= lost
        else:
            assert stale[j] == 0
    assert summary["trials"][0]["stale_readings"] == [0, 0]
    assert io.applied_violations == []


def test_a_third_stale_reading_of_one_joint_is_a_drive_timeout_naming_it(paper_cfg, fault_injector):
    cfg = paper_cfg(*FAST)
    io = fault_injector(plan=FaultPlan.burst("drop", 2600, 3, joint=1))
    summary = run_experiment(cfg, io, trials=1)
    [fault] = summary["faults"]
    assert (fault["code"], fault["joint"]) == ("drive_timeout", 2)
    assert io.ticks_to_safe_state() == 2 and io.applied_violations == []


def _largest_voltage_step(cfg: dict, plan: FaultPlan | None) -> float:
    io = FaultInjectingServoIO(SimServoIO(cfg["robot"]), plan)
    runner = TrialRunner(cfg, io)
    runner.run(1)
    assert not runner.faults
    rec = np.concatenate([t.record for t in runner.trials])
    col = 1 + SIGNALS.index("u") * 2
    return float(np.abs(np.diff(rec[:, col:col + 2], axis=0)).max())


def test_lost_feedback_at_the_worst_moment_keeps_the_voltage_step_within_2x(paper_cfg):
    """One or two lost readings (whole, or one joint's frame) where joint 1 moves fastest (trial 0,
    t = 1 s): the largest one-tick change of u stays within 2x the undisturbed run's (was 29x when
    held counts were differentiated).  tools/lost_feedback.py sweeps the ticks around it."""
    cfg = paper_cfg()
    runner = TrialRunner(cfg, SimServoIO(cfg["robot"]))
    worst = 1 + runner.lead_in_ticks + runner.ticks_per_trial // 2     # reads: enable, lead-in, trial 0
    base = _largest_voltage_step(cfg, None)
    for lost in (1, 2):
        for joint in (None, 0, 1):
            step = _largest_voltage_step(cfg, FaultPlan.burst("drop", worst, lost, joint=joint))
            assert step <= 2.0 * base, (lost, joint, step, base)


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
        applied.append(io.io.applied_volts.copy())
    assert faults[3] is None and faults[4].code == FaultCode.BUS
    assert np.allclose(applied[3], 3.0, atol=0.01)      # the failed send: the drive holds the last command
    assert np.all(applied[4] == 0.0) and not io.enabled  # the report latches: 0 V at once


def test_reversed_motor_flips_the_sign_of_one_joint_at_the_plant(fault_injector):
    io = fault_injector(plan=FaultPlan.single("reverse", 3, joint=1))
    io.open()
    io.enable()
    for k in range(5):
        io.read()
        io.write(np.array([1.0, 2.0]))
        expect = [1.0, 2.0] if k < 3 else [1.0, -2.0]
        np.testing.assert_allclose(io.io.applied_volts, expect, atol=0.01)


def test_plan_rejects_bad_values():
    for bad in ({"drop_percent": 101}, {"delay_ticks": -1}, {"bus_error_mode": "explode"},
                {"start_tick": 5, "stop_tick": 2}):
        with pytest.raises(ValueError):
            FaultPlan(**bad)
    with pytest.raises(ValueError, match="unknown fault kind"):
        FaultPlan.single("meteor", 0)
