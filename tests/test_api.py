"""stack.api: load with overrides, run, traces as arrays that agree with the summary and the files."""
from __future__ import annotations

import numpy as np
import pytest

from stack import api
from stack.errors import ConfigError

FAST = {"output.figures": False, "trials.lead_in_periods": 0, "trajectory.period_s": 0.5,
        "trajectory.amplitude_deg": [3, 2]}     # feasible within ±10 V at T = 0.5 s


def test_run_returns_traces_that_match_the_summary_and_the_files(tmp_path):
    cfg = api.load("paper_simulation", FAST)
    assert cfg["trajectory"]["amplitude_deg"] == [3.0, 2.0]
    res = api.run(cfg, trials=4, out=tmp_path)   # > 3 trials: the runner streams records to disk
    assert res.completed and [tr.trial for tr in res.trials] == [0, 1, 2, 3, 4]
    assert all(tr.theta.shape == (500, 2) for tr in res.trials)     # every trace kept for the API
    last = res.trials[2]
    assert last.theta.shape == (500, 2) and last.t.shape == (500,) and last.t[0] == 0.0
    rms = np.sqrt(np.mean(last.error ** 2, axis=0))            # recomputed from the arrays
    np.testing.assert_allclose(rms, last.summary["rms_position_error_deg"], rtol=1e-9)
    np.testing.assert_allclose(res.rms_position_error_deg[:, 0],
                               [t["rms_position_error_deg"][0] for t in res.summary["trials"]])
    assert res.rms_position_error_deg[2, 0] < res.rms_position_error_deg[0, 0]   # it learned
    np.testing.assert_allclose(last.u, np.clip(last.u_l + last.u_n, -10, 10), atol=1e-9)   # eq. (8)
    back = api.open_results(tmp_path)
    np.testing.assert_allclose(back.trial(2).theta, last.theta, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(back.W, res.W)
    with pytest.raises(KeyError):
        res.trial(7)


def test_overrides_as_strings_and_bad_keys_raise_config_error():
    cfg = api.load("paper_simulation", ["trials.count=1", "controller.pid.kp=[1, 2]"])
    assert cfg["trials"]["count"] == 1 and cfg["controller"]["pid"]["kp"] == [1.0, 2.0]
    with pytest.raises(ConfigError, match="controller.pid.kpp"):
        api.load("paper_simulation", {"controller.pid.kpp": [1, 2]})


def test_a_fault_comes_back_in_the_result_not_as_an_exception():
    res = api.run("paper_simulation", {**FAST, "trajectory.period_s": 0.2, "trajectory.amplitude_deg": [45, 30],
                                       "trajectory.feasibility": "warn"}, trials=0)   # run it anyway: it faults
    assert not res.completed and res.faults[0]["code"] == "following_error"
