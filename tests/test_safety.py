"""The safety envelope: voltage limit, soft limits, following error, NN budget, weight norm, NaN, e-stop.

Every claim is exercised by injecting the fault (stack.testing.faults or non-finite weights) and
observing what is written to the ServoIO, through the public interfaces (ControlLoop, run_experiment,
the CLI's main()).
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from drivers.sim import SimServoIO
from stack import cli
from stack.config import load_config
from stack.loop import SIGNALS, ControlLoop
from stack.runner import TrialRunner, run_experiment
from stack.safety import SafetySupervisor, check_state, project_weights
from stack.servoio import Fault, FaultCode, FaultLatched
from stack.testing.faults import FaultInjectingServoIO, FaultPlan
from stack.weights import save_weights

from conftest import CONFIGS

FAST = ["output.figures=false", "trials.lead_in_periods=0"]
PAPER = CONFIGS / "paper_simulation.yaml"


def sine(ticks: int, amp_deg=(45.0, 30.0), period_s: float = 2.0, dt: float = 0.001, offset_deg=(0.0, 0.0)):
    t = np.arange(ticks)[:, None] * dt
    w = 2 * np.pi / period_s
    amp, off = np.radians(amp_deg)[None, :], np.radians(offset_deg)[None, :]
    return off + amp * np.sin(w * t), amp * w * np.cos(w * t)


def column(record: np.ndarray, name: str, joint: int, n: int = 2) -> np.ndarray:
    return record[:, 1 + SIGNALS.index(name) * n + joint]


def started_loop(cfg: dict, plan: FaultPlan | None = None, seed: int = 0, **sim_options):
    io = FaultInjectingServoIO(SimServoIO(cfg["robot"], **sim_options), plan, seed=seed)
    loop = ControlLoop(cfg, io)
    loop.start()
    return loop, io


# ---------------------------------------------------------------------------- property: |u| <= limit

finite_or_not = st.floats(allow_nan=True, allow_infinity=True, width=64)
huge = st.floats(min_value=-1e300, max_value=1e300, allow_nan=False)
_base_cfg = load_config(PAPER, [*FAST, "controller.pid.ki=[0.01, 0.01]"])


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(w_scale=st.one_of(huge, finite_or_not), v_scale=st.one_of(huge, finite_or_not),
       seed=st.integers(0, 2 ** 16), kp=st.floats(0, 1e6), kv=st.floats(0, 1e6), ki=st.floats(0, 1e4),
       offset=st.tuples(huge, huge), amp=st.tuples(st.floats(0, 1e4), st.floats(0, 1e4)),
       initial=st.tuples(st.floats(-140, 140), st.floats(-140, 140)))
def test_written_voltage_never_exceeds_the_limit_and_is_never_nan(w_scale, v_scale, seed, kp, kv, ki,
                                                                 offset, amp, initial):
    cfg = json.loads(json.dumps(_base_cfg))
    pid = cfg["controller"]["pid"]
    pid["kp"], pid["kv"], pid["ki"] = [kp, kp / 3], [kv, kv / 3], [ki, ki]
    loop, io = started_loop(cfg, initial_deg=list(initial))
    rng = np.random.default_rng(seed)
    net = loop.network
    with np.errstate(all="ignore"):
        net.set_weights(rng.standard_normal(net.W.shape) * w_scale, rng.standard_normal(net.V.shape) * v_scale)
    pos, vel = sine(300, amp, 2.0, offset_deg=offset)
    loop.run_segment(pos, vel, nn_output=True, learning=True)
    assert io.writes > 0 or io.reads > 0
    # what the driver APPLIED, at the plant (the simulated D/A's output), every tick
    assert io.applied_violations == []
    assert np.isfinite(io.io.applied_volts).all()
    assert io.max_applied_volts <= 10.0 * (1 + 1e-3) and io.max_abs_volts <= 10.0


@settings(max_examples=40, deadline=None)
@given(limit=st.floats(0.5, 9.5), volts=st.lists(st.one_of(huge, finite_or_not), min_size=2, max_size=2),
       enabled=st.booleans())
def test_servoio_write_applies_at_most_the_limit_whatever_is_written(limit, volts, enabled):
    """Straight through ServoIO.write (no control loop in front): the plant never sees more than
    ``robot.volt_limit_V``, below the D/A's own range, and never NaN."""
    cfg = load_config(PAPER, [*FAST, f"robot.volt_limit_V=[{limit}, {limit}]"])
    io = SimServoIO(cfg["robot"])
    io.open()
    if enabled:
        io.enable()
    io.read()
    with np.errstate(all="ignore"):
        io.write(np.array(volts, dtype=np.float64))
    applied = io.applied_volts
    assert np.isfinite(applied).all()
    assert np.all(np.abs(applied) <= limit + 0.01)          # one D/A step of slack
    if enabled and np.isfinite(volts).all():
        np.testing.assert_allclose(applied, np.clip(volts, -limit, limit), atol=0.01)


# ---------------------------------------------------------------------------- non-finite

def test_non_finite_weights_freeze_learning_zero_the_network_and_write_zero_volts(paper_cfg):
    cfg = paper_cfg(*FAST)
    loop, io = started_loop(cfg)
    pos, vel = sine(200)
    assert loop.run_segment(pos, vel, nn_output=False, learning=False).fault is None
    W, V = loop.network.W.copy(), loop.network.V.copy()
    V[1, 0] = np.nan
    loop.network.set_weights(W, V)
    seg = loop.run_segment(*sine(200), nn_output=True, learning=True)
    assert seg.fault.code == FaultCode.NON_FINITE
    assert loop.learning_frozen and np.all(loop.u_n == 0.0)
    assert not io.io.enabled and np.all(io.io.applied_volts == 0.0) and io.limit_violations == []
    # frozen: a new segment after re-enable neither learns nor ... until explicitly unfrozen
    with pytest.raises(FaultLatched):
        loop.enable()                                      # the fault is latched in the ServoIO
    loop.reset_fault()
    loop.enable()
    before = loop.network.W.copy()
    loop.run_segment(*sine(50), nn_output=False, learning=True)
    assert np.array_equal(before, loop.network.W)


def test_weights_overflowing_to_inf_stop_the_cli_run_with_exit_1_and_a_summary(paper_cfg, tmp_path, capsys):
    cfg = paper_cfg(*FAST)
    loop = ControlLoop(cfg, SimServoIO(cfg["robot"]))
    net = loop.network
    weights = tmp_path / "huge.json"
    save_weights(weights, net.W, np.full(net.V.shape, 1e308), shape=net.shape, bias=net.bias,
                 config_hash="x", trials_learned=0)
    out = tmp_path / "out"
    status = cli.main(["run", str(PAPER), "--trials", "1", "--out", str(out), "--weights", str(weights),
                       "--quiet", *sum((["--set", s] for s in FAST), [])])
    assert status == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["faults"][0]["code"] == "non_finite"
    assert summary["trials"][0]["faults"] == [] and summary["trials"][1]["faults"]
    assert not (out / "weights.json").exists()
    assert "stopped on fault: non_finite" in capsys.readouterr().err


# ---------------------------------------------------------------------------- limits and following error

def test_encoder_glitch_beyond_the_soft_limit_trips_position_limit(paper_cfg):
    cfg = paper_cfg(*FAST)
    jump = int(200 / 360 * cfg["robot"]["encoder"]["counts_per_rev"][1])   # +200 deg on joint 1
    loop, io = started_loop(cfg, FaultPlan(glitch_counts=jump, joint=1, start_tick=150))
    seg = loop.run_segment(*sine(1000), nn_output=False, learning=False)
    assert (seg.fault.code, seg.fault.joint) == (FaultCode.POSITION_LIMIT, 1)
    assert io.ticks_to_safe_state() == 0 and not io.io.enabled and np.all(io.io.applied_volts == 0)


def test_commanding_past_the_soft_limit_trips_position_limit_before_the_joint_limit(paper_cfg):
    cfg = paper_cfg(*FAST)
    loop, io = started_loop(cfg)
    seg = loop.run_segment(*sine(3000, amp_deg=(0.0, 170.0), period_s=8.0), nn_output=False, learning=False)
    assert (seg.fault.code, seg.fault.joint) == (FaultCode.POSITION_LIMIT, 1)
    theta = column(seg.record, "theta", 1)
    assert math.degrees(theta.max()) < 147.0 - 2.0 + 0.5
    assert np.all(io.io.applied_volts == 0.0)


def test_velocity_limit_trips(paper_cfg):
    cfg = paper_cfg(*FAST, "safety.velocity_limit_deg_s=[60, 400]")
    loop, io = started_loop(cfg)
    seg = loop.run_segment(*sine(2000), nn_output=False, learning=False)
    assert (seg.fault.code, seg.fault.joint) == (FaultCode.VELOCITY_LIMIT, 0)
    assert math.degrees(abs(column(seg.record, "theta_dot", 0)).max()) <= 60.0
    assert not io.io.enabled and np.all(io.io.applied_volts == 0.0)


def test_stuck_feedback_is_a_drive_timeout_within_3_ticks(paper_cfg):
    cfg = paper_cfg(*FAST)   # the same feedback again, nobody says so: the base class's staleness rule
    loop, io = started_loop(cfg, FaultPlan(drop_percent=100.0, start_tick=100))
    seg = loop.run_segment(*sine(2000), nn_output=False, learning=False)
    assert seg.fault.code == FaultCode.DRIVE_TIMEOUT and "no fresh feedback" in seg.fault.detail
    assert 100 <= seg.ticks <= 103
    assert np.all(io.io.applied_volts == 0.0) and io.limit_violations == []


@pytest.mark.parametrize("speed_deg_s", [0.0, 50.0, 200.0])
def test_following_error_bound_grows_with_demanded_speed(paper_cfg, speed_deg_s):
    cfg = paper_cfg()
    sup = SafetySupervisor(cfg["safety"], cfg["robot"], np.array([10.0, 10.0]))
    fe = cfg["safety"]["following_error"]
    bound = fe["min_deg"][0] + fe["per_speed_s"] * speed_deg_s
    zeros, vel_d = np.zeros(2), np.radians([speed_deg_s, 0.0])
    for error_deg, expect in ((bound - 0.5, 0), (bound + 0.5, 4)):
        e = np.radians([error_deg, 0.0])
        code = check_state(zeros, zeros, e, vel_d, zeros, zeros, sup.limits, sup.where)
        assert code == expect
        if code:
            assert sup.fault_code(code) == FaultCode.FOLLOWING_ERROR and sup.where[0] == 0


# ---------------------------------------------------------------------------- network budget and norm

def test_network_output_stays_within_its_budget(paper_cfg):
    cfg = paper_cfg(*FAST, "safety.nn_budget_fraction=0.05")
    loop, io = started_loop(cfg)
    net = loop.network
    net.set_weights(net.W, np.full(net.V.shape, 50.0))     # would ask for far more than 0.5 V
    seg = loop.run_segment(*sine(1000), nn_output=True, learning=True)
    for j in range(2):
        u_n = np.abs(column(seg.record, "u_n", j))
        assert u_n.max() <= 0.05 * 10.0 + 1e-12
        assert u_n.max() == pytest.approx(0.5)             # the budget was actually reached


def test_learning_keeps_the_weight_norm_within_its_bound(paper_cfg):
    cfg = paper_cfg(*FAST, "safety.weight_norm_max=0.8")
    loop, _ = started_loop(cfg)
    net = loop.network
    net.set_weights(net.W * 5, np.full(net.V.shape, 3.0))
    assert net.weight_norm() > 0.8
    loop.run_segment(*sine(500), nn_output=True, learning=True)
    assert net.weight_norm() <= 0.8 * (1 + 1e-12)


@settings(max_examples=60, deadline=None)
@given(scale=st.floats(1e-3, 1e150), norm_max=st.floats(1e-3, 1e6), seed=st.integers(0, 999))
def test_projection_scales_into_the_ball_and_keeps_direction(scale, norm_max, seed):
    rng = np.random.default_rng(seed)
    W, V = rng.standard_normal((5, 4)) * scale, rng.standard_normal((5, 2)) * scale
    W0, V0 = W.copy(), V.copy()
    assert project_weights(W, V, norm_max)
    norm = math.sqrt((W ** 2).sum() + (V ** 2).sum())
    assert norm <= norm_max * (1 + 1e-9)
    ratio = W.ravel()[0] / W0.ravel()[0]
    assert np.allclose(W, W0 * ratio) and np.allclose(V, V0 * ratio)
    W[0, 0] = np.inf
    assert not project_weights(W, V, norm_max)


# ---------------------------------------------------------------------------- e-stop and re-enable

def test_estop_latches_in_the_servoio_and_only_an_explicit_reset_clears_it(paper_cfg):
    cfg = paper_cfg(*FAST)
    loop, io = started_loop(cfg)
    loop.run_segment(*sine(100), nn_output=False, learning=False)
    loop.estop()
    assert io.latched_fault.code == FaultCode.ESTOP           # latched at once, in the ServoIO
    seg = loop.run_segment(*sine(100), nn_output=False, learning=False)
    assert seg.fault.code == FaultCode.ESTOP and seg.ticks == 0
    assert not io.io.enabled and np.all(io.io.applied_volts == 0.0)
    for _ in range(2):                                        # ESTOP followed by enable: refused
        with pytest.raises(FaultLatched, match="estop"):
            loop.enable()
        with pytest.raises(FaultLatched):
            io.enable()                                       # also straight at the ServoIO
    assert loop.run_segment(*sine(10), nn_output=False, learning=False).ticks == 0
    assert not io.io.enabled
    loop.reset_fault()                                        # the explicit fault reset ...
    assert io.latched_fault is None and not io.enabled        # ... leaves the servo disabled
    loop.enable()
    assert loop.run_segment(*sine(100), nn_output=False, learning=False).fault is None


def test_every_fault_the_loop_stops_on_is_latched_until_reset(paper_cfg):
    cfg = paper_cfg(*FAST, "safety.velocity_limit_deg_s=[60, 400]")
    loop, io = started_loop(cfg)
    seg = loop.run_segment(*sine(2000), nn_output=False, learning=False)
    assert seg.fault.code == FaultCode.VELOCITY_LIMIT and io.latched_fault.code == FaultCode.VELOCITY_LIMIT
    with pytest.raises(FaultLatched):
        loop.enable()
    loop.reset_fault()
    loop.enable()
    assert loop.enabled


def test_a_stop_request_survives_enable_and_the_servo_is_never_enabled(paper_cfg):
    cfg = paper_cfg(*FAST)
    io = FaultInjectingServoIO(SimServoIO(cfg["robot"]), None)
    loop = ControlLoop(cfg, io)
    loop.request_stop(Fault(FaultCode.INTERRUPTED, None, "SIGTERM"))   # a signal during start-up
    loop.start()
    assert not loop.enabled and not io.enabled and io.writes == 0
    assert loop.faults[-1].code == FaultCode.INTERRUPTED
    loop.reset_fault()                                        # a signal's stop is not a fault to reset
    loop.enable()
    assert not loop.enabled and loop.stop_requested.code == FaultCode.INTERRUPTED


class _RecordingSim(SimServoIO):
    """A simulated servo that logs every command the driver receives and every disable."""

    def __init__(self, robot: dict) -> None:
        super().__init__(robot)
        self.log: list[tuple[str, np.ndarray | None]] = []

    def _write(self, volts: np.ndarray) -> None:
        self.log.append(("write", volts.copy()))
        super()._write(volts)

    def _disable(self) -> None:
        self.log.append(("disable", None))
        super()._disable()


@pytest.mark.parametrize("plan", [FaultPlan(glitch_counts=60_000, joint=0, start_tick=700),
                                  FaultPlan(corrupt_percent=100.0, joint=1, start_tick=900, stop_tick=901)],
                         ids=["glitch", "corrupt"])
def test_safe_stop_writes_zero_volts_before_it_disables(paper_cfg, plan):
    """A fault the core finds itself (the supervisor's limits): its own 0 V write comes before
    disable(), so a drive that ignores DISABLE (or acts on it a tick late) still gets 0 V.  (A fault
    the ServoIO latches, it stops at once in read().)"""
    cfg = paper_cfg(*FAST)
    sim = _RecordingSim(cfg["robot"])
    loop = ControlLoop(cfg, FaultInjectingServoIO(sim, plan))
    loop.start()
    seg = loop.run_segment(*sine(1500), nn_output=False, learning=False)
    assert seg.fault is not None
    first_disable = next(i for i, (what, _) in enumerate(sim.log) if what == "disable" and i > 0)
    kind, last = sim.log[first_disable - 1]
    assert kind == "write" and np.all(last == 0.0)
    assert np.abs(sim.log[first_disable - 2][1]).max() > 0.1      # it was working before the stop


def test_each_learning_trial_restarts_the_sensitivity_sum(paper_cfg):
    """Eq. (27) is summed from the start of each trial: when trial 2's first learning step runs, the
    sum is empty again, not what trial 1 left in it."""
    cfg = paper_cfg(*FAST)
    runner = TrialRunner(cfg, SimServoIO(cfg["robot"]))
    ctl = runner.loop.controller
    adapt, before = ctl._adapt, []

    def recording_adapt(k, theta, vel, dt, norm_max):
        before.append(float(np.abs(ctl.sensitivity.acc).sum()))     # the sum this step starts from
        return adapt(k, theta, vel, dt, norm_max)

    ctl._adapt = recording_adapt
    runner.run(2)
    ticks = runner.ticks_per_trial
    assert len(before) == 2 * ticks
    assert before[ticks - 1] > 0.0                         # the sum had grown through trial 1 ...
    assert before[0] == 0.0 and before[ticks] == 0.0       # ... and trial 2 starts it afresh


def test_re_enable_after_a_fault_resyncs_so_nothing_jumps(paper_cfg):
    cfg = paper_cfg(*FAST, "controller.pid.ki=[0.5, 0.2]")
    loop, io = started_loop(cfg, FaultPlan(drive_fault=True, start_tick=1500, stop_tick=1501))
    pos, vel = sine(3000)
    seg = loop.run_segment(pos, vel, nn_output=False, learning=False)
    assert seg.fault.code == FaultCode.OVER_VOLTAGE and seg.ticks == 1500 - 1
    last_u = np.abs(column(seg.record, "u", 0)[-1])
    assert last_u > 1.0                                     # it was working hard when it faulted
    for _ in range(200):                                    # the arm coasts at 0 V while disabled
        io.read()
        io.write(np.zeros(2))
    with pytest.raises(FaultLatched):
        loop.enable()                                       # enable() alone is refused
    loop.reset_fault()                                      # the explicit reset
    theta0 = loop.enable()
    hold = np.repeat(theta0[None, :], 200, axis=0)
    seg2 = loop.run_segment(hold, np.zeros_like(hold), nn_output=False, learning=False)
    assert seg2.fault is None
    u = column(seg2.record, "u", 0)
    assert abs(u[0]) < 0.5                                  # no jump: tracking the measured position
    assert np.max(np.abs(np.diff(u[:20]))) < 0.5            # and continuous from there


# ---------------------------------------------------------------------------- drive-reported fault

def test_drive_reported_fault_reaches_safe_state_in_one_tick_and_exits_1(paper_cfg, tmp_path, monkeypatch,
                                                                     capsys):
    import drivers.registry as registry
    made: list[FaultInjectingServoIO] = []

    def create_driver(name, robot, options):
        made.append(FaultInjectingServoIO(SimServoIO(robot), FaultPlan(drive_fault=True, start_tick=700,
                                                                       drive_fault_code=FaultCode.ENCODER)))
        return made[-1]

    monkeypatch.setattr(registry, "create_driver", create_driver)
    out = tmp_path / "out"
    status = cli.main(["run", str(PAPER), "--trials", "1", "--out", str(out), "--quiet",
                       *sum((["--set", s] for s in FAST), [])])
    assert status == 1
    io = made[0]
    assert io.ticks_to_safe_state() <= 1 and io.nonzero_writes_after_safe == 0
    assert not io.io.enabled and np.all(io.io.applied_volts == 0.0)
    summary = json.loads((out / "summary.json").read_text())
    [fault] = summary["faults"]
    assert (fault["code"], fault["joint"]) == ("encoder", 1)             # joints numbered from 1
    assert "drive reported a fault" in fault["detail"] and summary["completed"] is False
    assert "stopped on fault: encoder" in capsys.readouterr().err


def test_a_write_that_raises_is_a_bus_fault_with_safe_stop_and_no_weights(paper_cfg, tmp_path):
    cfg = paper_cfg(*FAST)
    io = FaultInjectingServoIO(SimServoIO(cfg["robot"]), FaultPlan.single("bus_error", 300, bus_error_mode="raise"))
    try:
        run_experiment(cfg, io, trials=1, out_dir=tmp_path)
    except Exception:
        pass
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["faults"] and summary["faults"][0]["code"] == "bus"
    assert not (tmp_path / "weights.json").exists()
    assert not io.io.enabled


def test_the_reset_command_clears_a_latched_fault_and_leaves_the_servo_disabled(paper_cfg, monkeypatch, capsys):
    import drivers.registry as registry
    made: list[FaultInjectingServoIO] = []

    def create_driver(name, robot, options):
        io = FaultInjectingServoIO(SimServoIO(robot))
        io.latch_fault(Fault(FaultCode.ESTOP, None, "e-stop button"))     # what a drive would report
        made.append(io)
        return io

    monkeypatch.setattr(registry, "create_driver", create_driver)
    assert cli.main(["reset", str(PAPER)]) == 0
    out = capsys.readouterr().out
    assert "latched before: estop" in out and "after: none" in out
    assert made[0].latched_fault is None and not made[0].enabled


def test_the_reset_command_exits_3_when_the_drive_cannot_be_reached(monkeypatch, capsys):
    import drivers.registry as registry

    class Absent(SimServoIO):
        def _open(self) -> None:
            from stack.errors import DriveError
            raise DriveError("no heartbeat from drive node 1")

    monkeypatch.setattr(registry, "create_driver", lambda name, robot, options: Absent(robot))
    assert cli.main(["reset", str(PAPER)]) == 3
    assert "no heartbeat" in capsys.readouterr().err
