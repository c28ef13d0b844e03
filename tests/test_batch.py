"""The batch engine and the fused tick (stack.batch): the same results as the per-call path.

* the fused single-robot tick equals the per-call tick (ServoIO read/write, a dozen kernels) to
  the last digit, with encoder noise, dead-zone compensation, the desired-state network input and
  a lag-matched velocity error;
* a batch of 64 robots with varied gains, learning rates, seeds, noise, windows and start angles
  equals 64 single runs bit for bit (on the lanes kernel), a robot that faults stops at its safe state
  while the others go on, and robots the kernel does not cover run on the per-call path in the
  same batch.
"""
from __future__ import annotations

import numpy as np
import pytest

from stack.batch import engine
from stack.batch.engine import run_segments, run_trials
from stack.batch.pack import unfusable
from stack.config import load_config, load_raw
from stack.runner import build_runner

CONFIG = "configs/paper_simulation.yaml"
# short trials: a 0.5 s period, lead-in and trials of 500 ticks
SHORT = ["trajectory.period_s=0.5", "trajectory.amplitude_deg=[10.0, 8.0]", "trajectory.feasibility=warn"]
KEYS = ("ticks", "rms_position_error_deg", "max_position_error_deg", "rms_velocity_error_deg_s",
        "nn_effort_share", "rms_voltage", "learned_norm", "faults", "learning", "stale_readings")


def _runner(sets: list[str], fuse: bool = True, raw: dict | None = None):
    cfg = load_config(CONFIG, SHORT + sets, raw=raw)
    runner = build_runner(cfg)
    runner.keep_records = True
    runner.loop.fuse = fuse
    return runner


def _same(a, b, tol: float = 0.0) -> None:
    assert len(a.trials) == len(b.trials)
    for x, y in zip(a.trials, b.trials):
        for key in KEYS:
            if tol and key not in ("faults", "learning", "ticks", "stale_readings"):
                np.testing.assert_allclose(x.summary[key], y.summary[key], rtol=tol, atol=tol, err_msg=key)
            else:
                assert x.summary[key] == y.summary[key], key
        np.testing.assert_allclose(x.record, y.record, rtol=tol, atol=tol)
    for name, value in a.loop.controller.state().items():
        np.testing.assert_allclose(value, b.loop.controller.state()[name], rtol=tol, atol=tol)
    assert [f.as_dict() for f in a.faults] == [f.as_dict() for f in b.faults]


def _assert_fused_equals_per_call(fused, per_call, learning_trials: int, monkeypatch) -> None:
    """Run both; the fused runner takes one compiled call per segment (lead-in and each trial), the
    per-call runner none, and their results and plant states are the same to the last digit."""
    assert unfusable(fused.loop) is None
    calls = []
    monkeypatch.setattr(engine, "run_segments", lambda *a, **k: calls.append(1) or run_segments(*a, **k))
    fused.run(learning_trials)
    assert len(calls) == learning_trials + 2          # lead-in, trial 0 and the learning trials
    per_call.run(learning_trials)
    assert len(calls) == learning_trials + 2
    _same(fused, per_call)
    np.testing.assert_array_equal(fused.io.plant.x, per_call.io.plant.x)


@pytest.mark.parametrize("sets", [
    [],
    ["driver.options.noise_counts=3.0", "driver.options.seed=7"],
    ["controller.network.input=desired", "controller.velocity_error=lag_matched",
     "controller.deadzone.enabled=true", "controller.deadzone.right_V=[0.2, 0.1]",
     "controller.deadzone.left_V=[-0.2, -0.1]", "controller.sensitivity.kind=literal",
     "controller.network.linear=true", "controller.network.anneal_trials=1.0"],
    ["controller.velocity.kind=backward_difference", "controller.structure=fig3",
     "controller.pid.ki=[0.5, 0.2]", "controller.network.bias=true", "controller.network.activation=sigmoid"],
])
def test_fused_tick_equals_per_call_tick_to_the_last_digit(sets, monkeypatch):
    fused, per_call = _runner(sets, True), _runner(sets, False)
    _assert_fused_equals_per_call(fused, per_call, 2, monkeypatch)
    assert fused.io.plant.ticks == per_call.io.plant.ticks
    assert fused.io.plant._rng.random() == per_call.io.plant._rng.random()


def test_fused_tick_fault_is_the_per_call_fault():
    sets = ["safety.following_error.min_deg=[12.5, 20.0]", "safety.following_error.per_speed_s=0.0",
            "driver.options.noise_counts=2.0"]
    fused, per_call = _runner(sets, True), _runner(sets, False)
    fused.run(2)
    per_call.run(2)
    assert fused.faults and fused.faults[0].code.name == "FOLLOWING_ERROR" and fused.trials
    _same(fused, per_call)
    assert not fused.io.enabled and fused.io.latched_fault is not None
    assert fused.loop.learning_frozen
    # the noise generator is where the per-call path left it (one draw per read)
    assert fused.io.plant._rng.random() == per_call.io.plant._rng.random()


def _robot_sets(i: int) -> list[str]:
    """Robot i of the batch: its own gains, learning rates, seed, noise, window and start angle."""
    sets = [f"controller.pid.kp=[{0.4 + 0.05 * (i % 6)}, {0.08 + 0.01 * (i % 3)}]",
            f"controller.pid.kv=[{0.6 + 0.1 * (i % 4)}, 0.3]",
            f"controller.network.gamma=[{0.03 + 0.01 * (i % 5)}, 0.04]",
            f"controller.network.lambda={0.005 * (1 + i % 3)}",
            f"controller.network.seed={i}",
            f"controller.sensitivity.window_s={(0.1, 0.25)[i % 2]}",
            f"driver.options.initial_deg=[{i % 4}, 0.0]"]
    if i % 8 == 3:
        sets += ["driver.options.noise_counts=2.0", f"driver.options.seed={i}"]
    if i == 5:              # this one trips its following-error limit in trial 1
        sets += ["safety.following_error.min_deg=[12.9, 20.0]", "safety.following_error.per_speed_s=0.0"]
    if i == 6:              # not on the kernel (Kalman estimator): the per-call path, same batch
        sets += ["controller.velocity.kind=kalman"]
    return sets


def test_batch_of_64_equals_64_single_runs():
    raw = load_raw(CONFIG)
    batch = [_runner(_robot_sets(i), raw=raw) for i in range(64)]
    run_trials(batch, 2)
    assert batch[5].faults and batch[5].faults[0].code.name == "FOLLOWING_ERROR" and batch[5].trials
    assert unfusable(batch[6].loop) is not None
    assert sum(1 for r in batch if r.faults) == 1
    for i, runner in enumerate(batch):
        single = _runner(_robot_sets(i), raw=raw)     # what `servostack run` runs
        single.run(2)
        _same(runner, single)
        assert runner.summary()["trials"] and runner.summary()["trials"][-1]["rms_position_error_deg"] == \
            single.summary()["trials"][-1]["rms_position_error_deg"]
    # the faulted robot is at its safe state: 0 V, disabled, learning frozen
    assert not batch[5].io.enabled and batch[5].loop.learning_frozen and not batch[5].io.applied_volts.any()


def test_servostack_fuse_0_runs_the_per_call_tick(monkeypatch):
    monkeypatch.setenv("SERVOSTACK_FUSE", "0")
    runner = build_runner(load_config(CONFIG, SHORT))
    calls = []
    monkeypatch.setattr(engine, "run_segments", lambda *a, **k: calls.append(1) or run_segments(*a, **k))
    assert not runner.loop.fuse
    runner.run(0)
    assert not calls and len(runner.trials) == 1


def _urdf_runner(config: str, sets: list[str], fuse: bool = True, raw: dict | None = None):
    cfg = load_config(config, ["trajectory.period_s=1.0", "trajectory.feasibility=warn"] + sets, raw=raw)
    runner = build_runner(cfg)
    runner.keep_records = True
    runner.loop.fuse = fuse
    return runner


@pytest.mark.parametrize("config, sets", [
    ("configs/three_link.yaml", []),
    ("configs/three_link.yaml", ["driver.options.noise_counts=2.0", "driver.options.seed=3",
                                 "controller.network.input=desired", "controller.model_coupling=decoupled"]),
    ("configs/puma560.yaml", []),
])
def test_fused_tick_of_a_urdf_robot_equals_its_per_call_tick_to_the_last_digit(config, sets, monkeypatch):
    """A URDF robot's fused tick: its serial-chain plant (``step_chain``) and nominal model
    (``stack.robot.chain.inverse_inertia``) inside the segment kernel give the per-call numbers."""
    pytest.importorskip("pinocchio")
    fused, per_call = _urdf_runner(config, sets, True), _urdf_runner(config, sets, False)
    _assert_fused_equals_per_call(fused, per_call, 1, monkeypatch)


def test_batch_of_urdf_and_closed_form_robots_equals_single_runs():
    """Robots of different kinds and joint counts in one batch: each shape of state is one kernel
    call, and every robot's results are its single run's."""
    pytest.importorskip("pinocchio")
    kinds = [("configs/three_link.yaml", [f"controller.network.seed={i}"]) for i in range(3)]
    batch = [_urdf_runner(c, s) for c, s in kinds] + [_runner([]), _runner(["controller.network.seed=2"])]
    assert all(unfusable(r.loop) is None for r in batch)
    run_trials(batch, 1)
    singles = [_urdf_runner(c, s) for c, s in kinds] + [_runner([]), _runner(["controller.network.seed=2"])]
    for runner, single in zip(batch, singles):
        single.loop.fuse = False
        single.run(1)
        _same(runner, single, tol=1e-12)


def test_fused_tick_fault_of_a_urdf_robot_is_the_per_call_fault(monkeypatch):
    """A URDF robot that trips its following-error limit on the fused tick stops at the same tick,
    with the same fault and the same safe state, as on the per-call tick."""
    pytest.importorskip("pinocchio")
    sets = ["safety.following_error.min_deg=[0.3, 0.3, 0.3]", "safety.following_error.per_speed_s=0.0"]
    fused, per_call = _urdf_runner("configs/three_link.yaml", sets, True), \
        _urdf_runner("configs/three_link.yaml", sets, False)
    faulted = []
    monkeypatch.setattr(engine, "run_segments", lambda *a, **k: [
        faulted.append(seg.fault is not None and seg.ticks > 0) or seg for seg in run_segments(*a, **k)])
    fused.run(1)
    assert any(faulted)             # the fault came from inside a compiled segment, not before one
    per_call.run(1)
    assert fused.faults and fused.faults[0].code.name == "FOLLOWING_ERROR"
    _same(fused, per_call)
    np.testing.assert_array_equal(fused.io.plant.x, per_call.io.plant.x)
    assert not fused.io.enabled and fused.loop.learning_frozen and not fused.io.applied_volts.any()
