"""The RobotModel seam: the AdeptOne closed form, the shared voltage model, the generic plant stepper."""
from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.sim.plant import ModelStepper, SimPlant
from stack.config import load_config
from stack.errors import ConfigError
from stack.model import NominalModel
from stack.robot import AdeptOneModel, RobotModel, robot_model_from_config
from tests.conftest import CONFIGS


@pytest.fixture
def robot() -> dict:
    return load_config(CONFIGS / "adeptone_xl.yaml")["robot"]


def _states(n: int, count: int = 20, seed: int = 1):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield rng.uniform(-2, 2, n), rng.uniform(-3, 3, n), rng.uniform(-5, 5, n)


def test_factory_builds_the_closed_form(robot: dict) -> None:
    model = robot_model_from_config(robot)
    assert isinstance(model, AdeptOneModel) and isinstance(model, RobotModel)
    assert model.joints == 2 and model.closed_form


def test_closed_form_mass_matrix_and_bias_are_eq_1(robot: dict) -> None:
    model = robot_model_from_config(robot)
    a1, a2, a3 = 7.61, 1.27, 1.62
    for q, qd, _ in _states(2):
        c, s = math.cos(q[1]), math.sin(q[1])
        M = np.array([[a1 + 2 * a3 * c, a2 + a3 * c], [a2 + a3 * c, a2]])
        H = np.array([-a3 * s * (2 * qd[0] * qd[1] + qd[1] ** 2), a3 * s * qd[0] ** 2])
        np.testing.assert_allclose(model.mass_matrix(q), M, rtol=1e-15)
        np.testing.assert_allclose(model.bias(q, qd), H, rtol=1e-14, atol=1e-14)
        np.testing.assert_array_equal(model.gravity(q), 0.0)


def test_forward_dynamics_inverts_inverse_dynamics(robot: dict) -> None:
    model = robot_model_from_config(robot)
    for q, qd, qdd in _states(2):
        tau = model.inverse_dynamics(q, qd, qdd)
        np.testing.assert_allclose(model.forward_dynamics(q, qd, tau), qdd, rtol=1e-10, atol=1e-10)


def test_inverse_voltage_is_the_steady_state_of_eq_3(robot: dict) -> None:
    """u = (M q̈ + h + b_v q̇ + K D(q̇))/K + f_v q̇: with T_e = 0 the plant's torque K (u − f_v q̇)
    then produces exactly q̈."""
    model = robot_model_from_config(robot)
    a = model.actuators
    for q, qd, qdd in _states(2):
        u = model.inverse_voltage(q, qd, qdd)
        tau = a.joint_torque_per_volt * (u - a.back_emf_V_s_per_rad * qd) - model.friction(qd)
        np.testing.assert_allclose(model.forward_dynamics(q, qd, tau), qdd, rtol=1e-9, atol=1e-9)


def test_gear_ratio_scales_the_joint_torque_per_volt(robot: dict) -> None:
    robot["actuator"]["gear_ratio"] = [2.0, 3.0]
    model = robot_model_from_config(robot)
    np.testing.assert_allclose(model.actuators.joint_torque_per_volt, [30.0, 15.0])
    linv = model.inverse_inertia(np.array([0.1, 0.4]), coupled=True)
    M = model.mass_matrix(np.array([0.1, 0.4]))
    np.testing.assert_allclose(linv, np.linalg.inv(M) @ np.diag([30.0, 15.0]), rtol=1e-12)


@pytest.mark.parametrize("coupled", [True, False])
def test_closed_form_inverse_inertia_equals_the_base_class(robot: dict, coupled: bool) -> None:
    """The compiled L̄⁻¹ kernel of the fast path and the generic base-class formula agree."""
    model = robot_model_from_config(robot)
    for q, _, _ in _states(2):
        fast = model.inverse_inertia(q, coupled)
        generic = RobotModel.inverse_inertia(model, q, coupled)
        np.testing.assert_allclose(fast, generic, rtol=1e-12, atol=1e-15)


def test_nominal_model_applies_the_model_error(robot: dict) -> None:
    err = {"a1": 0.3, "a2": -0.2, "a3": 0.0, "torque_per_volt": [0.1, 0.0], "inertia": 0.0}
    nominal = NominalModel(robot, err, coupled=True)
    np.testing.assert_allclose(nominal.model.params, [7.61 * 1.3, 1.27 * 0.8, 1.62])
    np.testing.assert_allclose(nominal.k, [16.5, 5.0])
    scaled = NominalModel(robot, {"inertia": 0.5}, coupled=True).model
    q = np.array([0.2, 0.9])
    np.testing.assert_allclose(scaled.mass_matrix(q), 1.5 * robot_model_from_config(robot).mass_matrix(q))


def test_generic_stepper_equals_the_compiled_closed_form(robot: dict) -> None:
    """The RK4 stepper any RobotModel uses and the AdeptOne's compiled kernel step the same plant."""
    robot["actuator"]["stribeck_V"] = [0.2, 0.1]
    robot["deadband"].update({"right_V": [0.3, 0.2], "left_V": [-0.25, -0.1]})
    fast = SimPlant(robot)
    generic = SimPlant(robot)
    generic._stepper = ModelStepper(generic.model, robot["deadband"])
    for plant in (fast, generic):
        plant.reset(np.array([0.3, -0.5]))
    rng = np.random.default_rng(3)
    for _ in range(300):
        u = rng.uniform(-6, 6, 2)
        fast.step(u)
        generic.step(u)
    assert np.abs(fast.x).max() > 0.1
    np.testing.assert_allclose(generic.x, fast.x, rtol=1e-10, atol=1e-10)


def test_closed_form_refuses_other_joint_counts(robot: dict) -> None:
    robot["joints"] = 3
    for key in ("torque_per_volt_Nm_per_V", "back_emf_V_s_per_rad", "electrical_time_constant_s"):
        robot["actuator"][key] = robot["actuator"][key] + [0.1]
    with pytest.raises(ConfigError, match="robot.joints.*2 joints.*robot.model.urdf"):
        robot_model_from_config(robot)
