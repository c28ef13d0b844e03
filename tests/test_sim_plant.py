"""The simulated backend: physics, D/A, encoder and the ServoIO contract."""
from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from drivers.sim import SimServoIO
from drivers.sim.plant import AdeptPlant
from stack.config import load_config
from stack.errors import ConfigError
from tests.conftest import CONFIGS


@pytest.fixture
def robot() -> dict:
    return load_config(CONFIGS / "adeptone_xl.yaml")["robot"]


def test_fast_electrics_reduce_to_the_simplified_model(robot: dict) -> None:
    """With T_e → 0 and no friction, θ̈ = L̄⁻¹ (u − f_v θ̇ − H θ̇/K) as in eq. (22)."""
    r = copy.deepcopy(robot)
    r["actuator"]["electrical_time_constant_s"] = [0.0, 0.0]
    r["actuator"]["coulomb_V"] = [0.0, 0.0]
    r["actuator"]["viscous_Nms_per_rad"] = [0.0, 0.0]
    plant = AdeptPlant(r, substeps=10)
    plant.reset(np.array([0.2, 0.7]))
    u = np.array([1.5, -0.8])
    plant.x[2:4] = [0.3, -0.2]
    x0 = plant.x.copy()
    plant.step(u)
    acc = (plant.x[2:4] - x0[2:4]) / plant.period_s
    th2, w1, w2 = x0[1], x0[2], x0[3]
    a1, a2, a3 = 7.61, 1.27, 1.62
    M = np.array([[a1 + 2 * a3 * math.cos(th2), a2 + a3 * math.cos(th2)], [a2 + a3 * math.cos(th2), a2]])
    H = np.array([-a3 * math.sin(th2) * (2 * w1 * w2 + w2 ** 2), a3 * math.sin(th2) * w1 ** 2])
    K, fv = np.array([15.0, 5.0]), np.array([0.3, 0.1])
    expected = np.linalg.solve(M, K * (u - fv * x0[2:4]) - H)
    np.testing.assert_allclose(acc, expected, rtol=2e-3)


def test_electrical_lag_delays_torque(robot: dict) -> None:
    plant = AdeptPlant(robot, substeps=8)
    plant.step(np.array([2.0, 0.0]))
    # after one period (T_e = 2 ms) the torque reaches 1 − e^(−0.5) ≈ 39 % of K·u
    assert 0.3 * 30.0 < plant.x[4] < 0.45 * 30.0


def test_dac_quantizes_and_saturates(robot: dict) -> None:
    io = SimServoIO(robot)
    io.enable()
    io.write(np.array([0.0012, 25.0]))
    lsb = 20.0 / 4096
    assert io.applied_volts[0] == pytest.approx(round(0.0012 / lsb) * lsb)
    assert io.applied_volts[1] == pytest.approx(10.0 - lsb)           # 12-bit range ends at +2047 counts


def test_encoder_counter_wraps(robot: dict) -> None:
    r = copy.deepcopy(robot)
    r["encoder"]["counter_bits"] = 16
    io = SimServoIO(r, initial_deg=[-1.0, 1.0])
    io.enable()
    counts = io.read().counts
    assert 0 <= counts[0] < 2 ** 16 and counts[0] > 2 ** 15          # negative angle: wrapped
    expected = math.floor(math.radians(1.0) * 262144 / (2 * math.pi)) % 2 ** 16
    assert counts[1] == expected


def test_sensor_noise_is_seeded(robot: dict) -> None:
    def trace(seed: int) -> list[int]:
        io = SimServoIO(robot, noise_counts=3.0, seed=seed)
        io.enable()
        out = []
        for _ in range(50):
            out.append(int(io.read().counts[0]))
            io.write(np.zeros(2))
        return out
    assert trace(1) == trace(1) and trace(1) != trace(2)


def test_disabled_servo_puts_out_nothing(robot: dict) -> None:
    io = SimServoIO(robot)
    io.open()
    io.write(np.array([5.0, 5.0]))                     # not enabled: ignored
    assert not io.plant.x[2:].any()
    io.enable()
    io.write(np.array([5.0, 5.0]))
    io.disable()
    io.write(np.array([5.0, 5.0]))
    v = io.plant.x[2:4].copy()
    assert np.all(v > 0)                               # moved only while enabled


def test_non_finite_command_is_a_fault_and_zero_volts(robot: dict) -> None:
    io = SimServoIO(robot)
    io.enable()
    io.write(np.array([np.nan, 1.0]))
    assert not io.applied_volts.any()
    assert io.read().fault is not None


def test_contract(robot: dict, servo_contract) -> None:
    servo_contract(SimServoIO(robot))


def test_context_manager_disables_and_closes_on_error(robot: dict) -> None:
    io = SimServoIO(robot)
    with pytest.raises(RuntimeError):
        with io:
            io.enable()
            raise RuntimeError("boom")
    assert not io.enabled and not io.opened


def test_too_few_substeps_is_a_config_error(robot: dict) -> None:
    r = copy.deepcopy(robot)
    r["actuator"]["electrical_time_constant_s"] = [0.0002, 0.0002]
    with pytest.raises(ConfigError, match="substeps"):
        SimServoIO(r, substeps=2)


def test_too_few_substeps_is_the_same_config_error_for_every_simulated_drive(robot: dict) -> None:
    """One place maps a plant the options cannot build to driver.options.substeps (drivers.sim.plant)."""
    import can

    from drivers.can.simdrive import SimulatedDrive
    r = copy.deepcopy(robot)
    r["actuator"]["electrical_time_constant_s"] = [0.0002, 0.0002]
    bus = can.Bus(interface="virtual", channel="test-substeps-simdrive", ignore_config=True)
    try:
        with pytest.raises(ConfigError) as info:
            SimulatedDrive(r, bus, [1, 2], substeps=2)
    finally:
        bus.shutdown()
    assert info.value.key == "driver.options.substeps"
