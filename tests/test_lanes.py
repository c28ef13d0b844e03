"""The lanes kernel (stack.batch.lanes): B robots robot-inner in SIMD lanes, the same results.

* for every variant the kernel covers (structures, network inputs, activations, sensitivity kinds,
  PID extras, dead zone, linear path, decoupled model, T_e = 0, encoder noise), a batch on the
  lanes kernel equals the same batch robot after robot on the single robot's kernel bit for bit
  (both compute exp, tanh, sin and cos with stack.vecmath), and the lanes kernel is what ran;
* a robot's results do not depend on the batch it is in (alone or among others: the same bits),
  which keeps a sweep's table the same however its points are cut into batches;
* a robot that faults in the lanes is run again on the single robot's kernel: its fault, its tick
  and its safe state are a single run's exactly (tests/test_batch.py: 64 robots, one faulting);
  each of the lanes' safety checks (velocity, position, following error) flags its robot, and only
  it, at the tick the single robot's kernel faults.
"""
from __future__ import annotations

import numpy as np
import pytest

from stack.batch import engine, lanes
from stack.batch.engine import run_trials
from stack.batch.pack import gather
from stack.config import load_config, load_raw
from stack.runner import build_runner

CONFIG = "configs/paper_simulation.yaml"
SHORT = ["trajectory.period_s=0.3", "trajectory.amplitude_deg=[10.0, 8.0]", "trajectory.feasibility=warn"]
VARIANTS = [
    [],
    ["driver.options.noise_counts=3.0", "driver.options.seed=7", "controller.network.activation=sigmoid",
     "controller.model_coupling=coupled"],
    ["controller.network.input=desired", "controller.velocity_error=lag_matched",
     "controller.deadzone.enabled=true", "controller.deadzone.right_V=[0.2, 0.1]",
     "controller.deadzone.left_V=[-0.2, -0.1]", "controller.sensitivity.kind=literal",
     "controller.network.linear=true"],
    ["controller.velocity.kind=backward_difference", "controller.structure=fig3", "controller.pid.ki=[0.5, 0.2]",
     "controller.network.bias=true", "controller.sensitivity.kind=window_position"],
    ["controller.sensitivity.kind=one_step", "controller.pid.ki=[0.3, 0.1]",
     "controller.pid.conditional_integration=false", "robot.actuator.electrical_time_constant_s=[0.0, 0.0]"],
]


def _runners(sets: list[str], robots: int, raw: dict) -> list:
    out = []
    for i in range(robots):
        cfg = load_config(CONFIG, SHORT + sets + [f"controller.network.seed={i}",
                                                  f"controller.pid.kp=[{0.5 + 0.05 * i}, 0.1]",
                                                  f"driver.options.initial_deg=[{i}, 0.0]"], raw=raw)
        runner = build_runner(cfg)
        runner.keep_records = True
        out.append(runner)
    return out


def _watch_lanes(monkeypatch) -> tuple[list[int], list[int]]:
    """Every ``lanes.run`` call from now on: how many robots it got, and the rows it gave back
    to be replayed on the single robot's kernel."""
    calls, replayed = [], []
    real = lanes.run

    def counted(*a, **k):
        calls.append(len(a[1]))
        again = real(*a, **k)
        replayed.extend(int(r) for r in again)
        return again
    monkeypatch.setattr(lanes, "run", counted)
    return calls, replayed


def _close(a, b, tol: float) -> None:
    assert len(a.trials) == len(b.trials)
    for x, y in zip(a.trials, b.trials):
        if tol:
            np.testing.assert_allclose(x.record, y.record, rtol=tol, atol=tol)
        else:
            np.testing.assert_array_equal(x.record, y.record)
    for name, value in a.loop.controller.state().items():
        np.testing.assert_allclose(value, b.loop.controller.state()[name], rtol=tol, atol=tol)
    np.testing.assert_allclose(a.io.plant.x, b.io.plant.x, rtol=tol, atol=tol)
    assert [f.as_dict() for f in a.faults] == [f.as_dict() for f in b.faults]


@pytest.mark.parametrize("sets", VARIANTS)
def test_lanes_batch_equals_the_robot_after_robot_batch(sets, monkeypatch):
    raw = load_raw(CONFIG)
    calls, replayed = _watch_lanes(monkeypatch)
    on_lanes = _runners(sets, 3, raw)
    run_trials(on_lanes, 1)
    assert calls and all(c == 3 for c in calls)      # every segment: all three robots in the lanes
    assert not replayed                              # and their results are the lanes' own
    monkeypatch.setattr(engine, "LANES", False)
    robot_after_robot = _runners(sets, 3, raw)
    run_trials(robot_after_robot, 1)
    for a, b in zip(on_lanes, robot_after_robot):
        assert not a.faults
        _close(a, b, 0.0)


def test_a_robots_results_do_not_depend_on_its_batch():
    raw = load_raw(CONFIG)
    together = _runners(VARIANTS[1], 5, raw)
    run_trials(together, 1)
    alone = _runners(VARIANTS[1], 5, raw)[3:4]
    run_trials(alone, 1)
    _close(together[3], alone[0], 0.0)


def test_lanes_groups_leave_out_the_robots_they_do_not_cover():
    raw = load_raw(CONFIG)
    runners = _runners([], 2, raw) + _runners(["robot.actuator.stribeck_V=[0.1, 0.1]"], 1, raw)
    for r in runners:
        r.loop.start()
    groups, rest = lanes.groups(gather([r.loop for r in runners],
                                       [(np.zeros((3, 2)),) * 4 + (True, True)] * 3))
    assert [list(g) for g in groups] == [[0, 1]] and list(rest) == [2]


@pytest.mark.parametrize("alone", [False, True])
@pytest.mark.parametrize("trip, code", [
    ("safety.velocity_limit_deg_s=[40.0, 400.0]", "velocity_limit"),                # in trial 0
    ("robot.kinematics.joint_limits_deg=[[-5, 5], [-147, 147]]", "position_limit"),  # in the learning trial
    ("safety.following_error.min_deg=[11.5, 20.0]", "following_error"),       # in the learning trial
])
def test_a_fault_the_lanes_see_is_the_single_kernels_fault(trip, code, alone, monkeypatch):
    """Each of the safety checks the lanes kernel makes flags its robot at the tick the single
    robot's kernel faults; the robot is replayed there and ends as a robot-after-robot run does,
    while the robots beside it in the lanes go on.  Alone in its batch too: the lanes then work on
    copies of its state as well, never on the state it is replayed from."""
    raw = load_raw(CONFIG)
    sets = [trip] + (["safety.following_error.per_speed_s=0.0"] if code == "following_error" else [])

    def runners() -> list:
        out = _runners([], 3, raw)
        cfg = load_config(CONFIG, SHORT + sets + ["controller.network.seed=1", "controller.pid.kp=[0.55, 0.1]",
                                                  "driver.options.initial_deg=[1, 0.0]"], raw=raw)
        out[1] = build_runner(cfg)           # robot 1 as _runners makes it, but for the tight limit
        out[1].keep_records = True
        return out[1:2] if alone else out
    _calls, replayed = _watch_lanes(monkeypatch)
    on_lanes = runners()
    run_trials(on_lanes, 1)
    assert replayed == [0 if alone else 1]          # the lanes flagged robot 1, and only it
    monkeypatch.setattr(engine, "LANES", False)
    robot_after_robot = runners()
    run_trials(robot_after_robot, 1)
    faulted = on_lanes[0 if alone else 1]
    assert faulted.faults and faulted.faults[0].as_dict()["code"] == code
    assert sum(1 for r in on_lanes if r.faults) == 1
    for a, b in zip(on_lanes, robot_after_robot):
        _close(a, b, 0.0)
