"""The HIL fixtures of the ``servostack_hil`` pytest plugin, as an adapter author uses them."""
from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from stack.runner import run_experiment
from stack.servoio import FaultCode, ServoIO
from stack.testing.faults import FaultPlan

FAST = ["output.figures=false", "trials.lead_in_periods=0"]


def test_sim_servo_keeps_the_contract(sim_servo, servo_contract):
    servo_contract(sim_servo)


def test_can_servo_keeps_the_contract(can_servo, servo_contract):
    servo_contract(can_servo())


def test_can_servo_fixture_gives_private_buses(can_servo):
    a, b = can_servo(), can_servo()
    assert a.options["channel"] != b.options["channel"]


def test_contract_checker_catches_a_broken_servo(sim_servo, servo_contract):
    class Backwards(ServoIO):                       # a broken adapter: time runs backwards
        spec = sim_servo.spec

        def __init__(self) -> None:
            self.t = 1.0

        def _open(self): ...
        def _enable(self): ...
        def _disable(self): ...
        def _write(self, volts): ...

        def _read(self):
            from stack.servoio import Feedback
            self.t -= 0.001
            return Feedback(time_s=self.t, counts=np.zeros(2, dtype=np.int64))

    with pytest.raises(AssertionError, match="time_s must not go backwards"):
        servo_contract(Backwards())


@pytest.mark.parametrize("kind", ["drop", "drive_fault", "glitch", "bus_error"])
def test_fault_injection_over_can(kind, can_servo, fault_injector, servostack_config, tmp_path):
    cfg = servostack_config(None, *FAST, "driver.name=can")
    io = fault_injector(can_servo(), FaultPlan.single(kind, 400), seed=1)
    summary = run_experiment(cfg, io, trials=0, out_dir=tmp_path)
    # a lost reading: the base class's 3rd stale tick faults (the injector says nothing itself)
    assert summary["faults"] and io.ticks_to_safe_state() <= (2 if kind == "drop" else 1)
    assert io.limit_violations == [] and io.applied_violations == []
    assert not io.io.enabled and np.all(io.io.applied_volts == 0.0)


def test_can_drive_that_falls_silent_is_a_drive_timeout(can_servo, servostack_config, tmp_path):
    cfg = servostack_config(None, *FAST, "driver.name=can")
    io = can_servo(drive_silent_after_s=0.3)
    summary = run_experiment(cfg, io, trials=0, out_dir=tmp_path)
    assert summary["faults"][0]["code"] == FaultCode.DRIVE_TIMEOUT.name.lower()
    assert summary["trials"][0]["ticks"] in range(299, 303)


def test_the_plugin_is_available_to_a_foreign_test_suite(tmp_path):
    (tmp_path / "test_my_adapter.py").write_text(textwrap.dedent("""
        import numpy as np

        def test_uses_servostack_fixtures(sim_servo, servo_contract, fault_injector, control_loop):
            servo_contract(sim_servo)
            io = fault_injector(drive_fault=True, start_tick=5)
            loop = control_loop(io)
            loop.start()
            hold = np.zeros((50, 2))
            seg = loop.run_segment(hold, hold, nn_output=False, learning=False)
            assert seg.fault is not None and io.ticks_to_safe_state() == 0
    """))
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--rootdir",
                           str(tmp_path), str(tmp_path)], cwd=tmp_path, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "1 passed" in proc.stdout
