"""Counter wrap-around: any counter width, and no velocity spike when a 16-bit counter wraps."""
from __future__ import annotations


import numpy as np
from hypothesis import given, settings, strategies as st

from drivers.sim.servo import SimServoIO
from stack.config import load_config
from stack.encoder import EncoderDecoder
from stack.velocity import make_estimator


@settings(max_examples=200, deadline=None)
@given(bits=st.integers(min_value=8, max_value=64), data=st.data())
def test_unwrap_recovers_the_true_count_for_any_width(bits: int, data: st.DataObject) -> None:
    # steps below half the counter range; totals kept within float precision of the angle
    half = min((1 << (bits - 1)) - 1, 1 << 40)
    steps = data.draw(st.lists(st.integers(-half, half), min_size=1, max_size=40))
    start = data.draw(st.integers(-(1 << 40), 1 << 40))
    mask = (1 << bits) - 1 if bits < 64 else None

    def counter(value: int) -> int:
        if mask is None:
            return value
        return value & mask

    dec = EncoderDecoder([1 << 20], bits)
    dec.reset(np.array([counter(start)], dtype=np.int64), np.zeros(1))
    true = start
    for step in steps:
        true += step
        theta = dec.update(np.array([counter(true)], dtype=np.int64))
        assert round(theta[0] / dec.rad_per_count[0]) == true - start


def _full_speed_run(counter_bits: int) -> tuple[np.ndarray, np.ndarray, int, SimServoIO]:
    """Full voltage on both joints for 1.5 s; returns estimated velocities, true ones and wraps."""
    cfg = load_config("configs/paper_simulation.yaml", [f"robot.encoder.counter_bits={counter_bits}"])
    io = SimServoIO(cfg["robot"])
    io.open()
    io.enable()
    dec = EncoderDecoder(io.spec.counts_per_rev, io.spec.counter_bits)
    est = make_estimator(cfg["controller"]["velocity"], 2, io.spec.period_s, rad_per_count=dec.rad_per_count)
    fb = io.read()
    est.reset(dec.reset(fb.counts))
    last_t = fb.time_s
    volts = np.array([10.0, -10.0])
    wraps, prev = 0, fb.counts.copy()
    estimated, true = [], []
    for _ in range(1500):
        io.write(volts)
        fb = io.read()
        wraps += int(np.sum(np.abs(fb.counts - prev) > (1 << (counter_bits - 1))))
        prev[:] = fb.counts
        estimated.append(est.update(dec.update(fb.counts), fb.time_s - last_t).copy())
        true.append(io.plant.velocity.copy())
        last_t = fb.time_s
    np.testing.assert_allclose(dec.theta, io.plant.theta, atol=2 * dec.rad_per_count.max())
    return np.array(estimated), np.array(true), wraps, io


def test_16_bit_counter_wrapping_at_full_speed_gives_no_velocity_spike() -> None:
    wrapped, true, wraps, io = _full_speed_run(16)
    reference, _, no_wraps, _ = _full_speed_run(64)
    assert wraps >= 20 and no_wraps == 0              # the 16-bit counters really wrapped
    assert np.abs(true[-1]).min() > 5.0               # rad/s: far beyond the trajectory's speeds
    np.testing.assert_allclose(wrapped, reference, rtol=0, atol=1e-9)   # identical: no spike
    steady = slice(500, None)                 # and the estimate follows the true speed (5 %)
    assert np.all(np.abs(wrapped[steady] - true[steady]) < 0.05 * np.abs(true[steady]))
