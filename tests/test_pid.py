"""The PID of eq. (9) with LinuxCNC-style output limit, saturated flag and anti-windup."""
from __future__ import annotations

import math

import numpy as np

from stack.pid import PID


def _pid(**over) -> PID:
    section = {"kp": [0.6, 0.1], "kv": [0.8, 0.3], "ki": [0.0, 0.0], "velocity_feedforward": [0.0, 0.0],
               "integrator_limit_V": [2.0, 2.0], "output_limit_V": [10.0, 10.0], "conditional_integration": True}
    section.update(over)
    return PID(section, "deg")


def test_eq9_in_degrees() -> None:
    pid = _pid()
    e_pos, e_vel = np.radians([1.0, -2.0]), np.radians([3.0, 4.0])
    u = pid.update(e_pos, e_vel, np.zeros(2), 0.001)
    np.testing.assert_allclose(u, [0.6 * 1 + 0.8 * 3, 0.1 * -2 + 0.3 * 4])


def test_radian_gain_units() -> None:
    pid = PID({"kp": [2.0, 1.0], "kv": [0.0, 0.0], "ki": [0.0, 0.0], "velocity_feedforward": [0.0, 0.0],
               "integrator_limit_V": [2.0, 2.0], "output_limit_V": [10.0, 10.0],
               "conditional_integration": True}, "rad")
    np.testing.assert_allclose(pid.update(np.array([0.5, 0.1]), np.zeros(2), np.zeros(2), 0.001), [1.0, 0.1])


def test_output_limit_sets_saturated() -> None:
    pid = _pid()
    u = pid.update(np.radians([100.0, 1.0]), np.zeros(2), np.zeros(2), 0.001)
    assert u[0] == 10.0 and pid.saturated[0] == 1 and pid.saturated[1] == 0


def test_conditional_integration_stops_windup() -> None:
    """Saturated in the direction of the error: the integrator holds, so recovery is immediate."""
    windup = _pid(ki=[1.0, 1.0], integrator_limit_V=[100.0, 100.0], conditional_integration=False)
    guarded = _pid(ki=[1.0, 1.0], integrator_limit_V=[100.0, 100.0], conditional_integration=True)
    big = np.radians([30.0, 30.0])           # 18 V demanded by kp alone: saturated
    for _ in range(2000):
        windup.update(big, np.zeros(2), np.zeros(2), 0.001)
        guarded.update(big, np.zeros(2), np.zeros(2), 0.001)
    assert guarded.integrator[0] < 0.01 * windup.integrator[0]
    # the error reverses: the guarded PID follows at once, the wound-up one is still pinned high
    u_w = windup.update(np.radians([-1.0, -1.0]), np.zeros(2), np.zeros(2), 0.001)[0]
    u_g = guarded.update(np.radians([-1.0, -1.0]), np.zeros(2), np.zeros(2), 0.001)[0]
    assert u_g < 0 < u_w


def test_integrator_limit_bounds_the_contribution() -> None:
    pid = _pid(ki=[0.5, 0.5], integrator_limit_V=[1.0, 1.0], conditional_integration=False)
    for _ in range(100000):
        pid.update(np.radians([1.0, -1.0]), np.zeros(2), np.zeros(2), 0.001)
    np.testing.assert_allclose(pid.ki * pid.integrator, [1.0, -1.0])


def test_velocity_feedforward() -> None:
    pid = _pid(kp=[0.0, 0.0], kv=[0.0, 0.0], velocity_feedforward=[0.01, 0.02])
    u = pid.update(np.zeros(2), np.zeros(2), np.array([1.0, 1.0]), 0.001)
    np.testing.assert_allclose(u, [0.01 * math.degrees(1.0), 0.02 * math.degrees(1.0)])


def test_reset_clears_integrator() -> None:
    pid = _pid(ki=[1.0, 1.0])
    pid.update(np.radians([1.0, 1.0]), np.zeros(2), np.zeros(2), 0.1)
    pid.reset()
    assert not pid.integrator.any() and not pid.saturated.any()
