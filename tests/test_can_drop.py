"""Lost FEEDBACK frames over CAN (issue 9): one or two consecutive FEEDBACKs per node lost at the worst
moment of the paper trajectory.  The driver marks those joints stale (``Feedback.fresh``), the core
predicts them, and the largest one-tick change of the commanded voltage stays within 2x the
undisturbed run's.  A third consecutive loss is DRIVE_TIMEOUT (the base class's stale rule).

The frames are dropped by the simulated drive itself (``drive_drop_feedback_ticks``), exactly those
ticks, on both nodes."""
from __future__ import annotations

import copy
import itertools
from pathlib import Path

import numpy as np
import pytest

from stack.config import load_config
from stack.runner import build_runner, execute

ROOT = Path(__file__).resolve().parents[1]
CFG = load_config(ROOT / "configs/paper_simulation.yaml")
_channels = itertools.count()
N_JOINTS = CFG["robot"]["joints"]
U = 1 + 6 * N_JOINTS                      # first u column of a recorded row (stack.loop.record_row)


def _trial0(drop: list[int]) -> tuple[dict, np.ndarray]:
    cfg = copy.deepcopy(CFG)
    cfg["driver"] = {"name": "can", "options": {"channel": f"test-can-drop-{next(_channels)}",
                                                "drive_drop_feedback_ticks": drop}}
    cfg["output"]["figures"] = False
    runner = build_runner(cfg)
    summary = execute(runner, 0)
    return summary, runner.trials[0].record


def _largest_step(record: np.ndarray) -> float:
    u = record[:, U:U + N_JOINTS]
    return float(np.max(np.abs(np.diff(u, axis=0))))


@pytest.fixture(scope="module")
def undisturbed() -> tuple[dict, np.ndarray]:
    return _trial0([])


def _worst_tick(record: np.ndarray) -> int:
    """The worst moment: the tick of the fastest desired motion of joint 1 (a held count is then the
    largest position error, and a differentiated one the largest velocity jump)."""
    vd = np.abs(record[:, 1 + 2 * N_JOINTS])
    quarter = len(vd) // 4                      # away from the trial's start, mid-trajectory
    k = quarter + int(np.argmax(vd[quarter:-quarter]))
    return int(round(record[k, 0] / CFG["robot"]["period_s"]))


def _core_predicts_stale_joints() -> bool:
    """Whether the control loop uses ``Feedback.fresh`` (the core's prediction, issue 9 item 1)."""
    import inspect

    import stack.loop
    return ".fresh" in inspect.getsource(stack.loop)


@pytest.mark.xfail(not _core_predicts_stale_joints(), strict=True,
                   reason="the core does not predict stale joints yet (ratio 29-30x without it)")
@pytest.mark.parametrize("lost", [1, 2])
def test_lost_feedback_frames_at_the_worst_moment_keep_the_voltage_step_small(undisturbed, lost: int) -> None:
    summary0, record0 = undisturbed
    tick = _worst_tick(record0)
    summary, record = _trial0(list(range(tick, tick + lost)))
    assert summary["completed"], summary["faults"]
    stats = summary["trials"][0]["driver_stats"]
    assert stats["drive_feedback_dropped"] == lost * N_JOINTS and stats["frames_lost"] == lost * N_JOINTS
    base, hit = _largest_step(record0), _largest_step(record)
    print(f"\n{lost} lost FEEDBACK per node at tick {tick}: largest one-tick change of u {hit:.3f} V, "
          f"undisturbed {base:.3f} V, ratio {hit / base:.2f}")
    assert hit <= 2.0 * base, f"ratio {hit / base:.1f}"


def test_three_lost_feedback_frames_are_a_drive_timeout(undisturbed) -> None:
    tick = _worst_tick(undisturbed[1])
    summary, record = _trial0([tick, tick + 1, tick + 2])
    assert not summary["completed"]
    assert [f["code"] for f in summary["faults"]] == ["drive_timeout"]
