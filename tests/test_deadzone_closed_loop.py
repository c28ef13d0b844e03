"""With a dead band in the plant, compensation lowers the experiment's trial-6 RMS error."""
from __future__ import annotations

import pytest

from stack.config import load_config

runner = pytest.importorskip("stack.runner")


def _last_trial_rms(enabled: bool) -> list[float]:
    cfg = load_config("configs/paper_experiment.yaml",
                      [f"controller.deadzone.enabled={str(enabled).lower()}",
                       "output.timeseries=false", "output.figures=false"])
    assert cfg["trials"]["count"] == 6
    summary = runner.run_experiment(cfg)
    assert summary["trials"][-1]["trial"] == 6
    return summary["trials"][-1]["rms_position_error_deg"]


def test_compensation_on_beats_off_for_both_joints_at_trial_6() -> None:
    on, off = _last_trial_rms(True), _last_trial_rms(False)
    assert on[0] < off[0] and on[1] < off[1], (on, off)
