"""The example adapter's own tests, on servostack's HIL fixtures (pytest plugin ``servostack_hil``,
installed with servostack: no conftest, no import of the fixtures).  They run against an installed
servostack (``tools/wheel-check`` runs them on the wheel, in a fresh venv with no source tree)."""
from __future__ import annotations

import numpy as np

from drivers.registry import create_driver
from servostack_example_adapter import LoopbackServoIO, create
from stack import FaultCode

FAST = ("output.figures=false", "trials.lead_in_periods=0", "trajectory.period_s=1.0",
        "trajectory.amplitude_deg=[5, 4]")


def _hold(ticks: int) -> np.ndarray:
    return np.zeros((ticks, 2))


def test_the_loopback_keeps_the_servo_contract(servostack_config, servo_contract):
    servo_contract(create(robot=servostack_config()["robot"]))


def test_found_by_name_through_the_registry(servostack_config):
    io = create_driver("example_loopback", servostack_config()["robot"], {"inertia_kgm2": [4.0, 1.0]})
    assert isinstance(io, LoopbackServoIO) and io.spec.joints == 2


def test_overrides_reach_the_config(servostack_config):
    cfg = servostack_config(None, "driver.name=example_loopback", "driver.options={drive_fault_after_s: 0.05}")
    assert cfg["driver"] == {"name": "example_loopback", "options": {"drive_fault_after_s": 0.05}}


def test_its_drive_fault_stops_the_loop_safely(servostack_config, control_loop):
    io = create(robot=servostack_config()["robot"], drive_fault_after_s=0.05)
    loop = control_loop(io)
    loop.start()
    seg = loop.run_segment(_hold(200), _hold(200), nn_output=False, learning=False)
    assert seg.fault is not None and seg.fault.code == FaultCode.OVER_VOLTAGE
    assert 45 <= seg.ticks <= 55 and not loop.enabled


def test_lost_feedback_is_a_drive_timeout_within_a_tick(servostack_config, fault_injector, control_loop):
    io = fault_injector(create(robot=servostack_config()["robot"]), drop_percent=100, start_tick=50)
    loop = control_loop(io)
    loop.start()
    seg = loop.run_segment(_hold(300), _hold(300), nn_output=False, learning=False)
    assert seg.fault.code == FaultCode.DRIVE_TIMEOUT
    # the base class's third stale reading faults (ServoIO.stale_ticks_fault = 3): two held ticks
    assert io.ticks_to_safe_state() == io.stale_ticks_fault - 1
    assert io.limit_violations == [] and io.applied_violations == []


def test_the_simulated_servo_fixture_is_a_reference(sim_servo, servo_contract):
    servo_contract(sim_servo)


def test_the_can_fixture_works_beside_the_adapter(can_servo, servo_contract):
    servo_contract(can_servo())


def test_a_whole_experiment_on_the_adapter(servostack_config, tmp_path):
    from stack import api
    res = api.run(servostack_config(None, *FAST, "driver.name=example_loopback"), trials=1, out=tmp_path)
    assert res.completed and res.summary["driver"] == "example_loopback"
    assert (tmp_path / "summary.json").is_file() and res.trials[1].theta.shape == (1000, 2)
