"""The regression guard (stack.guard): a learning trial that regresses restores the best weights."""
from __future__ import annotations

import json

import numpy as np

from stack.config import load_config
from stack.guard import RegressionGuard
from stack.runner import build_runner, execute
from tests.conftest import CONFIGS, load_tool

# learning made to diverge: the literal eq. (27) with the coupled model (docs/reproduction.md)
DIVERGE = ["controller.sensitivity.kind=literal", "controller.model_coupling=coupled",
           "trials.lead_in_periods=1"]


def test_the_guard_restores_the_best_weights_when_learning_diverges(paper_cfg, tmp_path) -> None:
    cfg = paper_cfg(*DIVERGE, "controller.regression_guard.enabled=true", "controller.regression_guard.action=stop",
                    "controller.regression_guard.frozen=hold")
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
    # after the guard acted the run no longer diverges as it does without the guard.  (Not "within
    # 10 % of the best trial": a held state tracks worse than the trial it started, stack.guard, and
    # on this diverging law how much worse turns on the last bits of the trials before: 1 % inside
    # that bound with libm's tanh, 2.4x outside it with stack.vecmath's.)
    unguarded = execute(build_runner(paper_cfg(*DIVERGE)), 4)
    after = slice(event["trial"] + 1, None)
    held = np.mean(rms[after])
    diverging = np.mean([t["rms_position_error_deg"] for t in unguarded["trials"]][after])
    assert held < 0.75 * diverging, (held, diverging)
    # the weights written are the best trial's, so --weights resumes from them
    w = json.loads((tmp_path / "weights.json").read_text())
    assert np.array_equal(np.asarray(w["W"]), runner.guard.best_state["W"])
    assert np.array_equal(np.asarray(w["W"]), restored["W"])        # a held trial may become the best
    assert summary["weights_trial"] == runner.guard.best_trial


def test_without_the_guard_the_same_run_keeps_diverging(paper_cfg) -> None:
    summary = execute(build_runner(paper_cfg(*DIVERGE)), 4)
    rms = [t["rms_position_error_deg"] for t in summary["trials"]]
    assert "regression_guard" not in summary
    assert max(r[0] for r in rms[2:]) > 1.1 * min(r[0] for r in rms[1:])


class _Learner:
    """A stand-in controller: one learned array and a learning rate."""

    learns = True

    def __init__(self) -> None:
        self.w = np.zeros(3)
        self.rate = 1.0

    def state(self) -> dict:
        return {"w": self.w.copy()}

    def load_state(self, state: dict) -> None:
        self.w[:] = state["w"]

    def scale_learning_rate(self, factor: float) -> None:
        self.rate *= factor


SECTION = {"enabled": True, "threshold": 0.1, "action": "lower_rate", "rate_factor": 0.5, "max_restores": 2,
           "frozen": "replay", "grace_trials": 0}


def _trial(guard: RegressionGuard, ctl: _Learner, k: int, rms: list[float], learned: float) -> str | None:
    """Trial k starts (the guard may restore), learns ``learned`` into w, and ends with ``rms``."""
    guard.before_trial(k, guard.learning)
    start = ctl.w.copy()
    if guard.learning:
        ctl.w += learned
    return start, guard.after_trial(k, k > 0 and guard.learning, rms)


def test_the_guard_lowers_the_rate_then_freezes_replaying_then_rebaselines_a_stale_best() -> None:
    ctl = _Learner()
    guard = RegressionGuard(SECTION, ctl)
    _trial(guard, ctl, 0, [1.0, 1.0], 0.0)                    # PD only: the scale
    _trial(guard, ctl, 1, [0.5, 0.5], 1.0)
    start2, _ = _trial(guard, ctl, 2, [0.2, 0.2], 1.0)        # the best trial; it started from w = 1
    assert guard.best_trial == 2 and np.array_equal(guard.best_state["w"], start2)
    _, note = _trial(guard, ctl, 3, [0.3, 0.21], 1.0)          # 50 % worse: restore the best, rate × 0.5
    assert note and "restored" in note and np.array_equal(ctl.w, start2) and ctl.rate == 0.5
    start4, note = _trial(guard, ctl, 4, [0.21, 0.3], 1.0)     # the second regression: frozen
    assert np.array_equal(start4, start2) and guard.frozen and guard.learning
    assert np.array_equal(ctl.w, start2) and ctl.rate == 1.0   # the best state and the rate it ran with
    start5, note = _trial(guard, ctl, 5, [0.21, 0.21], 1.0)    # a replay within 10 %: nothing to do
    assert note is None and np.array_equal(start5, start2)
    assert guard.summary()["learning_stopped"] and guard.summary()["restores"] == 2
    start6, note = _trial(guard, ctl, 6, [0.3, 0.3], 1.0)      # a replay 50 % worse: the state is stale
    assert np.array_equal(start6, start2) and note and "new reference" in note
    assert not guard.frozen and guard.learning and guard.best_trial == 6 and guard.restores == 0
    assert ctl.rate == 0.5 and np.array_equal(guard.best_state["w"], start2)
    start7, note = _trial(guard, ctl, 7, [0.25, 0.25], 1.0)    # learning carries on from where it is
    assert note is None and np.array_equal(start7, start2 + 1.0) and guard.best_trial == 7
    assert [e["action"] for e in guard.events] == ["lower_rate", "stop", "rebaseline"]
    assert guard.summary()["restores"] == 2 and guard.summary()["rebaselines"] == 1   # over the whole run


def test_stop_and_hold_keeps_the_best_state_with_no_learning() -> None:
    ctl = _Learner()
    guard = RegressionGuard({**SECTION, "action": "stop", "frozen": "hold"}, ctl)
    _trial(guard, ctl, 0, [1.0, 1.0], 0.0)
    _trial(guard, ctl, 1, [0.2, 0.2], 1.0)
    _, note = _trial(guard, ctl, 2, [0.4, 0.2], 1.0)           # stop at once, hold trial 1's state
    assert "held" in note and not guard.learning and np.array_equal(ctl.w, np.zeros(3))
    for k in (3, 4):
        _, note = _trial(guard, ctl, k, [0.4, 0.3], 1.0)       # held: nothing learned, nothing undone
        assert note is None and np.array_equal(ctl.w, np.zeros(3)) and not guard.learning
    assert [e["action"] for e in guard.events] == ["stop"]


def test_after_a_payload_the_guard_rebaselines_and_learning_recovers() -> None:
    """+5 kg after trial 5: the guard restores the pre-payload best, its replay is worse too (the
    plant changed), so it takes the replay as the new reference and learning goes on; frozen at the
    pre-payload state (the guard before this change) joint 2 stayed near 3° (docs/learning.md)."""
    cfg = load_config(CONFIGS / "improved_network.yaml", ["output.figures=false", "output.timeseries=false",
                                                          "controller.regression_guard.enabled=true"])
    runner = build_runner(cfg)
    suite = load_tool("learning_suite")      # its payload case is the one docs/learning.md measures
    runner.after_trial.append(lambda k: suite.add_payload(runner.io, cfg["robot"], suite.PAYLOAD_KG)
                              if k == suite.PAYLOAD_AFTER else None)
    summary = execute(runner, 14)
    guard = summary["regression_guard"]
    actions = [e["action"] for e in guard["events"]]
    assert actions[:3] == ["lower_rate", "stop", "rebaseline"], guard["events"]
    assert not guard["learning_stopped"] and guard["stage"] == "learn"
    rms = [t["rms_position_error_deg"] for t in summary["trials"]]
    rebased = guard["events"][2]["trial"]
    assert rms[rebased][1] > 1.0                               # the pre-payload state on the new plant
    assert rms[-1][1] < 0.1 * rms[rebased][1] and rms[-1][0] < 0.2 * rms[rebased][0], rms
