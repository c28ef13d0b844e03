"""The regression guard (stack.guard): a learning trial that regresses restores the best weights."""
from __future__ import annotations

import json

import numpy as np

from stack.runner import build_runner, execute

# learning made to diverge: the literal eq. (27) with the coupled model (docs/reproduction.md)
DIVERGE = ["controller.sensitivity.kind=literal", "controller.model_coupling=coupled",
           "trials.lead_in_periods=1"]


def test_the_guard_restores_the_best_weights_when_learning_diverges(paper_cfg, tmp_path) -> None:
    cfg = paper_cfg(*DIVERGE, "controller.regression_guard.enabled=true", "controller.regression_guard.action=stop")
    runner = build_runner(cfg)
    restored = {}
    ctl = runner.loop.controller
    original = ctl.load_state

    def spy(state):
        restored.update({k: v.copy() for k, v in state.items()})
        original(state)

    ctl.load_state = spy
    summary = execute(runner, 4, tmp_path)
    guard = summary["regression_guard"]
    assert guard["events"], summary["trials"]
    event = guard["events"][0]
    best = event["restored_trial"]
    rms = [t["rms_position_error_deg"] for t in summary["trials"]]
    assert max(r / b for r, b in zip(rms[event["trial"]], rms[best])) > 1.1
    # the restored state is the one the best trial started from, and learning stopped
    assert np.array_equal(restored["W"], runner.guard.best_state["W"])
    assert guard["learning_stopped"] and summary["trials"][event["trial"]]["regression_guard"]
    # after the guard acted no trial ends more than 10 % above the best one
    for later in rms[event["trial"] + 1:]:
        assert all(r <= 1.1 * b for r, b in zip(later, rms[best]))
    # the weights written are the best trial's, so --weights resumes from them
    w = json.loads((tmp_path / "weights.json").read_text())
    assert np.array_equal(np.asarray(w["W"]), runner.guard.best_state["W"]) and summary["weights_trial"] == best


def test_without_the_guard_the_same_run_keeps_diverging(paper_cfg) -> None:
    summary = execute(build_runner(paper_cfg(*DIVERGE)), 4)
    rms = [t["rms_position_error_deg"] for t in summary["trials"]]
    assert "regression_guard" not in summary
    assert max(r[0] for r in rms[2:]) > 1.1 * min(r[0] for r in rms[1:])
