"""Inverse dead-zone compensation: it inverts the plant's dead band and does not chatter."""
from __future__ import annotations

import math

import numpy as np

from drivers.sim.plant import dead_band
from drivers.sim.servo import SimServoIO
from stack.config import load_config
from stack.deadzone import DeadZoneCompensator
from stack.encoder import EncoderDecoder
from stack.pid import PID
from stack.velocity import make_estimator

SECTION = {"enabled": True, "right_V": [0.5, 0.4], "left_V": [-0.6, -0.35],
           "slope_right": [1.0, 0.8], "slope_left": [1.2, 1.0], "smoothing_V": 0.05}


def test_compensation_inverts_the_dead_band_away_from_zero() -> None:
    comp = DeadZoneCompensator(SECTION)
    out = np.zeros(2)
    for demand in np.linspace(-5.0, 5.0, 101):
        if abs(demand) < 0.3:           # inside ±6δ the blend is deliberately smooth, not exact
            continue
        comp.apply(np.array([demand, demand]), out)
        for j in range(2):
            passed = dead_band(out[j], SECTION["right_V"][j], SECTION["left_V"][j],
                               SECTION["slope_right"][j], SECTION["slope_left"][j])
            assert abs(passed - demand) < 1e-4


def test_compensated_command_is_continuous_and_monotonic() -> None:
    comp = DeadZoneCompensator(SECTION)
    demands = np.linspace(-1.0, 1.0, 4001)
    out, values = np.zeros(2), []
    for d in demands:
        values.append(comp.apply(np.array([d, d]), out).copy())
    values = np.array(values)
    steps = np.diff(values, axis=0)
    assert np.all(steps > 0.0)                                   # monotonic
    assert np.max(np.abs(steps)) < 0.01                          # no jump at u = 0


def test_disabled_compensation_passes_the_command_through() -> None:
    comp = DeadZoneCompensator({**SECTION, "enabled": False})
    u = np.array([0.3, -0.2])
    np.testing.assert_array_equal(comp.apply(u, np.zeros(2)), u)


def _sign_changes_at_rest(smoothing_V: float) -> np.ndarray:
    """PD + compensation tracking the experiment's sine on SimServoIO; counts sign changes of the
    compensated command while the joint is near zero velocity (|θ̇| < 2 °/s: the reversals)."""
    cfg = load_config("configs/paper_experiment.yaml", [f"controller.deadzone.smoothing_V={smoothing_V}"])
    io = SimServoIO(cfg["robot"], noise_counts=0.3, seed=7)
    io.open()
    io.enable()
    dec = EncoderDecoder(io.spec.counts_per_rev, io.spec.counter_bits)
    est = make_estimator(cfg["controller"]["velocity"], 2, io.spec.period_s, rad_per_count=dec.rad_per_count)
    pid = PID(cfg["controller"]["pid"], cfg["controller"]["gain_units"])
    comp = DeadZoneCompensator(cfg["controller"]["deadzone"])
    fb = io.read()
    theta = dec.reset(fb.counts)
    est.reset(theta)
    amp = np.radians(cfg["trajectory"]["amplitude_deg"])
    w = 2 * math.pi / cfg["trajectory"]["period_s"]
    out, last = np.zeros(2), np.zeros(2)
    flips = np.zeros(2, dtype=int)
    for k in range(4000):                       # two periods: eight reversals in all
        t = k * io.spec.period_s
        ramp = min(1.0, t / 0.5)
        pid.update(ramp * amp * np.sin(w * t) - theta, ramp * amp * w * np.cos(w * t) - est.velocity,
                   ramp * amp * w * np.cos(w * t), io.spec.period_s)
        comp.apply(pid.output, out)
        slow = np.abs(io.plant.velocity) < math.radians(2.0)
        flips += (np.sign(out) != np.sign(last)) & slow & (k > 0)
        last[:] = out
        io.write(out)
        fb = io.read()
        theta = dec.update(fb.counts)
        est.update(theta, io.spec.period_s)
    return flips


def test_compensated_command_does_not_chatter_near_zero_velocity() -> None:
    flips = _sign_changes_at_rest(0.05)
    # at most a few sign changes per reversal (4 reversals per joint in two periods)
    assert np.all(flips <= 3 * 4), flips
