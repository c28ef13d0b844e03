"""The Controller interface (stack.controllers): kinds, the PD baseline, lag-consistent errors."""
from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.sim import SimServoIO
from stack.controllers import KINDS, make_controller
from stack.loop import ControlLoop
from stack.runner import run_experiment
from stack.trajectory import delayed
from stack.velocity import make_estimator

FAST = ["trials.lead_in_periods=1"]


@pytest.mark.parametrize("section, lag", [({"kind": "lowpass", "cutoff_hz": 100.0}, None),
                                          ({"kind": "lsq", "window": 9}, 0.004),
                                          ({"kind": "backward_difference"}, 0.0005)])
def test_the_estimator_reports_its_own_lag(section, lag) -> None:
    """θ̇d delayed by the reported lag matches the estimate far better than θ̇d itself."""
    dt, w, amp = 0.001, 2 * math.pi / 2.0, math.radians(45.0)
    est = make_estimator(section, 1, dt, rad_per_count=[2 * math.pi / 2 ** 18])
    t = np.arange(3000) * dt
    est.reset(np.zeros(1), np.array([amp * w]))
    v = np.array([est.update(np.array([amp * math.sin(w * tk)]), dt)[0] for tk in t[1:]])
    if lag is not None:
        assert est.lag_s == pytest.approx(lag)
    direct = amp * w * np.cos(w * t[1:])
    matched = amp * w * np.cos(w * (t[1:] - est.lag_s))
    rms = lambda a: float(np.sqrt(np.mean(a[500:] ** 2)))
    assert rms(v - matched) < 0.1 * rms(v - direct)


def test_delayed_rows_are_the_signal_shifted_in_time() -> None:
    dt, d = 0.001, 0.0021
    t = np.arange(500) * dt
    rows = np.sin(3 * t)[:, None]
    rate = 3 * np.cos(3 * t)[:, None]
    out = delayed(rows, rate, d, dt)
    np.testing.assert_allclose(out[:, 0], np.sin(3 * (t - d)), atol=2e-5)


def test_every_kind_is_registered_and_builds(paper_cfg) -> None:
    cfg = paper_cfg()
    for kind in KINDS:
        cfg["controller"]["kind"] = kind
        ctl = make_controller(cfg, 2, 0.001)
        assert ctl.kind == kind and set(ctl.signals) == {"u_l", "u_n"}


def test_pd_kind_is_the_pd_alone_in_every_trial(paper_cfg) -> None:
    summary = run_experiment(paper_cfg("controller.kind=pd", *FAST), trials=2)
    rms = [t["rms_position_error_deg"] for t in summary["trials"]]
    assert all(t["nn_effort_share"] == [0.0, 0.0] for t in summary["trials"])
    np.testing.assert_allclose(rms[1], rms[0], rtol=0.01)
    np.testing.assert_allclose(rms[2], rms[0], rtol=0.01)


def test_output_off_is_the_same_pd_for_every_kind(paper_cfg) -> None:
    """Trial 0 and the lead-in (output off) are the configured PD whatever the kind."""
    records = {}
    for kind in KINDS:
        cfg = paper_cfg(f"controller.kind={kind}")
        loop = ControlLoop(cfg, SimServoIO(cfg["robot"]))
        loop.start()
        t = np.arange(400)[:, None] * 0.001
        pos, vel = 0.5 * np.sin(3 * t) * [1, 1], 1.5 * np.cos(3 * t) * [1, 1]
        records[kind] = loop.run_segment(pos, vel, nn_output=False, learning=False).record
    for kind, rec in records.items():
        np.testing.assert_array_equal(rec, records["pd"], err_msg=kind)


def test_lag_matched_error_uses_the_delayed_desired_velocity(paper_cfg) -> None:
    """With lag_matched the controller's velocity error is θ̇d(t − lag) − θ̇est (the loop's e)."""
    cfg = paper_cfg("controller.velocity_error=lag_matched")
    loop = ControlLoop(cfg, SimServoIO(cfg["robot"]))
    loop.start()
    lag = loop.velocity_lag_s
    assert lag == pytest.approx(0.0016436, rel=1e-4)         # 100 Hz low-pass + half a sample
    t = np.arange(300)[:, None] * 0.001
    pos, vel, acc = 0.5 * np.sin(3 * t) * [1, 1], 1.5 * np.cos(3 * t) * [1, 1], -4.5 * np.sin(3 * t) * [1, 1]
    seg = loop.run_segment(pos, vel, acc_d=acc, nn_output=False, learning=False)
    assert seg.fault is None
    est = seg.record[-1, 1 + 3 * 2:1 + 4 * 2]
    np.testing.assert_allclose(loop.e[2:], 1.5 * np.cos(3 * (t[-1, 0] - lag)) - est, atol=5e-6)   # linear interpolation between rows
