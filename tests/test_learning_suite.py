"""tools/learning_suite.py's evaluation: the checks behind docs/learning.md's criteria table, on
made-up learning curves (no runs)."""
from __future__ import annotations

from tests.conftest import load_tool

suite = load_tool("learning_suite")


def test_a_trial_more_than_ten_percent_above_the_best_so_far_is_a_regression() -> None:
    rms = [[2.0, 2.0], [0.5, 0.5], [0.56, 0.5], [0.54, 0.5], [0.5, 0.6]]
    # trial 2: 1.12x trial 1 on joint 1; trial 3: 1.08x (not counted); trial 4: 1.2x on joint 2
    assert [(k, bk) for _, k, bk in suite.regressions("paper", rms, 1)] == [(2, 1), (4, 1)]
    assert [k for _, k, _ in suite.regressions("paper", rms, 3)] == [4]       # only after the start


def test_after_the_payload_the_best_so_far_is_counted_afresh() -> None:
    k = suite.PAYLOAD_AFTER
    rms = [[2.0, 2.0]] + [[0.1, 0.1]] * k + [[1.0, 1.0], [0.9, 0.9], [1.05, 1.0]]
    # the post-payload trials are far above the pre-payload best: only trial k + 3 regresses
    # (1.17x trial k + 2, the best since the change)
    assert [t for _, t, _ in suite.regressions("payload", rms, 1)] == [k + 3]
    assert len(suite.regressions("paper", rms, 1)) == 3                      # no change: all three


def test_the_reference_rows_apply_the_same_test_and_bar_to_controllers_without_a_guard() -> None:
    guarded = {"rms": [[2, 2], [0.5, 0.5], [0.4, 0.4], [0.6, 0.4], [0.4, 0.4]],
               "guard": {"events": [{"trial": 2}]}}
    results = {"noise8": {suite.GUARDED: guarded,
                          "CT": {"rms": [[2, 2], [0.3, 0.3], [0.3, 0.3], [0.35, 0.3], [0.3, 0.4]]},
                          "ILC": {"rms": [[2, 2]] + [[0.01, 0.01]] * 3 + [[0.02, 0.01]]},
                          "Slotine–Li": {"rms": [[2, 2]] * 5}},
               "paper": {suite.GUARDED: {"rms": [[1, 1]] * 5}, "ILC": {"rms": []}}}
    rows = suite.unguarded_regressions(results)
    assert rows == ["noise8 (from trial 2, of 2): CT 2, Slotine–Li 0, ILC 1"], rows
    ratios = suite.ilc_ratios({"a": {"CT": {"rms": [[1, 1]] * 10 + [[0.03, 0.02]]},
                                     "ILC": {"rms": [[1, 1]] * 10 + [[0.01, 0.02]]}}}, ["a"], "CT")
    assert ratios == [("a", 3.0)]                                              # the worse joint
