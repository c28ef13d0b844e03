"""Velocity estimators: one interface, exact on ramps, dt guard, and unstable settings refused."""
from __future__ import annotations

import math

import numpy as np
import pytest

from stack.config import load_config
from stack.errors import ConfigError
from stack.velocity import SCHEMA, make_estimator

PERIOD = 0.001
RAD_PER_COUNT = [2 * math.pi / 262144] * 2
SECTIONS = [
    {"kind": "backward_difference"},
    {"kind": "lowpass", "cutoff_hz": 100.0},
    {"kind": "lsq", "window": 7},
    {"kind": "pll", "bandwidth_rad_s": 150.0},
    {"kind": "kalman"},
    {"kind": "kalman", "model": "constant_velocity", "process_psd": 50.0},
    {"kind": "foaw", "max_window": 16},
]


def build(section: dict, period: float = PERIOD):
    resolved = SCHEMA.validate(section, "controller.velocity", {"joints": 2, "period_s": period})
    return make_estimator(resolved, 2, period, rad_per_count=RAD_PER_COUNT)


@pytest.mark.parametrize("section", SECTIONS, ids=lambda s: s["kind"] + str(len(s)))
def test_every_estimator_converges_on_a_constant_velocity(section: dict) -> None:
    est = build(section)
    speed = np.array([0.7, -1.3])
    theta = np.array([0.2, -0.1])
    est.reset(theta)
    for _ in range(600):
        theta = theta + speed * PERIOD
        v = est.update(theta, PERIOD)
    np.testing.assert_allclose(v, speed, rtol=1e-3)


@pytest.mark.parametrize("section", SECTIONS, ids=lambda s: s["kind"] + str(len(s)))
def test_a_sample_without_time_advance_is_ignored(section: dict) -> None:
    est = build(section)
    theta = np.zeros(2)
    est.reset(theta, np.array([0.5, 0.5]))
    for _ in range(50):
        theta = theta + 0.5 * PERIOD
        est.update(theta, PERIOD)
    before = est.velocity.copy()
    out = est.update(theta + 1.0, 0.0)          # repeated time stamp: no new information
    np.testing.assert_array_equal(out, before)
    out = est.update(theta + 1.0, -PERIOD)      # out-of-order time stamp
    np.testing.assert_array_equal(out, before)


def test_variable_sample_interval_from_time_stamps() -> None:
    est = build({"kind": "lsq", "window": 5})
    rng = np.random.default_rng(3)
    t, theta = 0.0, np.zeros(2)
    est.reset(theta)
    for _ in range(100):
        dt = PERIOD * rng.uniform(0.5, 1.5)
        t += dt
        est.update(np.array([2.0 * t, -t]), dt)
    np.testing.assert_allclose(est.velocity, [2.0, -1.0], rtol=1e-9)


def test_default_estimator_is_the_measured_choice() -> None:
    assert SCHEMA.validate({}, "controller.velocity", {"joints": 2})["kind"] == "kalman"


def test_unstable_tracking_loop_is_refused_at_config_load() -> None:
    with pytest.raises(ConfigError) as info:
        load_config("configs/paper_simulation.yaml",
                    ["controller.velocity={kind: pll, bandwidth_rad_s: 600}"])
    text = str(info.value)
    assert text.startswith("controller.velocity.bandwidth_rad_s:")
    assert "T·kp" in text and "1.2" in text


def test_tracking_loop_stable_setting_is_accepted() -> None:
    cfg = load_config("configs/paper_simulation.yaml",
                      ["controller.velocity={kind: pll, bandwidth_rad_s: 400}"])
    assert cfg["controller"]["velocity"]["bandwidth_rad_s"] == 400.0


def test_tracking_loop_checked_against_the_real_period_when_built() -> None:
    section = {"kind": "pll", "bandwidth_rad_s": 100.0}   # fine at 1 ms, unstable at 10 ms
    with pytest.raises(ConfigError, match="bandwidth_rad_s"):
        make_estimator(section, 2, 0.01, rad_per_count=[2.0 * math.pi / 4096] * 2)


@pytest.mark.parametrize("section", SECTIONS, ids=lambda s: s["kind"] + str(len(s)))
@pytest.mark.parametrize("lost", [1, 2])
def test_a_stale_joint_is_predicted_not_differentiated(section: dict, lost: int) -> None:
    """Joint 0's counts are held for ``lost`` ticks (the driver flags them stale): its velocity
    stays on the ramp and its angle is the prediction; joint 1 (fresh) is not disturbed."""
    est = build(section)
    speed = np.array([1.5, -0.8])
    t, theta = 0.0, np.array([0.1, 0.2])
    est.reset(theta, speed)
    for _ in range(400):
        t += PERIOD
        est.update(theta + speed * t, PERIOD)
    held = theta + speed * t
    fresh = np.array([False, True])
    for _ in range(lost):
        t += PERIOD
        sample = np.array([held[0], (theta + speed * t)[1]])   # joint 0 held, joint 1 new
        v = est.update(sample, PERIOD, fresh).copy()
        np.testing.assert_allclose(v, speed, rtol=2e-3)
        assert sample[0] == pytest.approx(theta[0] + speed[0] * t, abs=1e-6)   # the prediction
    for _ in range(3):                                          # fresh again: no dip, no step
        t += PERIOD
        v = est.update(theta + speed * t, PERIOD)
        np.testing.assert_allclose(v, speed, rtol=2e-3)
