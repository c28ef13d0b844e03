"""Identification on SimServoIO: the dead band, the friction fit, and the YAML fragment."""
from __future__ import annotations

import numpy as np
import pytest

from drivers.sim.servo import SimServoIO
from stack.config import load_config
from stack.errors import ConfigError, FaultStop
from stack.identify import MOTION_COUNTS, identify_deadzone, identify_friction, write_fragment
from stack.servoio import FaultCode
from stack.testing.faults import FaultInjectingServoIO, FaultPlan


@pytest.fixture(scope="module")
def cfg() -> dict:
    return load_config("configs/paper_experiment.yaml")


@pytest.fixture(scope="module")
def deadzone_result(cfg: dict) -> dict:
    io = SimServoIO(cfg["robot"], noise_counts=0.5, seed=11)
    return identify_deadzone(cfg, io, ramp_V_per_s=0.2, positions_deg=[-10.0, 15.0], repeats=1)


def test_identification_recovers_the_simulated_dead_band_within_10_percent(cfg: dict,
                                                                         deadzone_result: dict) -> None:
    band = cfg["robot"]["deadband"]
    found = deadzone_result["deadzone"]
    for j in range(2):
        assert found["right_V"][j] == pytest.approx(band["right_V"][j], rel=0.10)
        assert found["left_V"][j] == pytest.approx(band["left_V"][j], rel=0.10)


def test_break_away_is_dead_band_plus_coulomb(cfg: dict, deadzone_result: dict) -> None:
    band, act = cfg["robot"]["deadband"], cfg["robot"]["actuator"]
    for j, joint in enumerate(deadzone_result["joints"]):
        total_r = band["right_V"][j] + act["coulomb_V"][j] / band["slope_right"][j]
        total_l = band["left_V"][j] - act["coulomb_V"][j] / band["slope_left"][j]
        assert joint["breakaway_right_V"]["mean"] == pytest.approx(total_r, rel=0.15)
        assert joint["breakaway_left_V"]["mean"] == pytest.approx(total_l, rel=0.15)
        assert len(joint["band_right_V"]["samples"]) == 2      # one per position


def _true_viscous(act: dict, j: int) -> float:
    """The friction fit's f_v of joint j: back-EMF (volts) + viscous torque / (K r), V·s/rad."""
    return act["back_emf_V_s_per_rad"][j] + act["viscous_Nms_per_rad"][j] / (
        act["torque_per_volt_Nm_per_V"][j] * act["gear_ratio"][j])


def test_friction_fit_gives_the_intercepts_and_viscous_slope(cfg: dict) -> None:
    io = SimServoIO(cfg["robot"])
    result = identify_friction(cfg, io, speeds_rad_s=[0.3, 0.6, 1.0])
    band, act = cfg["robot"]["deadband"], cfg["robot"]["actuator"]
    for j, joint in enumerate(result["joints"]):
        assert joint["intercept_right_V"] == pytest.approx(band["right_V"][j] + act["coulomb_V"][j], rel=0.05)
        assert joint["intercept_left_V"] == pytest.approx(band["left_V"][j] - act["coulomb_V"][j], rel=0.05)
        assert joint["viscous_V_s_per_rad"] == pytest.approx(_true_viscous(act, j), rel=0.15)


def test_fragment_is_extendable_and_sets_the_compensation(tmp_path, deadzone_result: dict) -> None:
    fragment = write_fragment(deadzone_result, tmp_path / "dz.yaml", source="test")
    child = tmp_path / "child.yaml"
    child.write_text(f"extends: [{(tmp_path / 'dz.yaml').name}]\n", encoding="utf-8")
    cfg = load_config(child)
    dz = cfg["controller"]["deadzone"]
    assert fragment.exists() and dz["enabled"] is True
    assert dz["right_V"] == pytest.approx(deadzone_result["deadzone"]["right_V"], abs=1e-4)
    assert dz["left_V"] == pytest.approx(deadzone_result["deadzone"]["left_V"], abs=1e-4)


def test_positions_near_the_joint_limits_are_refused(cfg: dict) -> None:
    with pytest.raises(ConfigError, match="--positions"):
        identify_deadzone(cfg, SimServoIO(cfg["robot"]), positions_deg=[140.0])


class _TracedSim(SimServoIO):
    """The simulated servo, logging joint 1's encoder counts at every read."""

    def __init__(self, robot: dict) -> None:
        super().__init__(robot)
        self.trace: list[int] = []

    def _read(self):
        fb = super()._read()
        self.trace.append(int(fb.counts[0]))
        return fb


def test_a_motor_wired_backwards_stops_identify_within_half_a_second(cfg: dict) -> None:
    sim = _TracedSim(cfg["robot"])
    io = FaultInjectingServoIO(sim, FaultPlan.single("reverse", 0, joint=0))
    with pytest.raises(FaultStop) as info:
        identify_deadzone(cfg, io, positions_deg=[10.0], repeats=1)
    fault = info.value.fault
    assert fault.code == FaultCode.ENCODER and fault.joint == 0
    assert "sign looks wrong" in fault.detail and "backwards" in fault.detail
    moved = next(k for k, c in enumerate(sim.trace) if abs(c - sim.trace[0]) > MOTION_COUNTS)
    stopped_after_s = (io.safe_tick - moved) * cfg["robot"]["period_s"]
    assert 0.0 <= stopped_after_s <= 0.5
    assert not sim.enabled and np.all(sim.applied_volts == 0.0)
    assert sim.latched_fault is None and io.latched_fault.code == FaultCode.ENCODER


def test_identify_with_a_motor_wired_backwards_exits_1_saying_the_sign_looks_wrong(monkeypatch, capsys) -> None:
    import drivers.registry as registry
    from stack import cli

    monkeypatch.setattr(registry, "create_driver", lambda name, robot, options: FaultInjectingServoIO(
        SimServoIO(robot), FaultPlan.single("reverse", 0, joint=1)))
    status = cli.main(["identify", "friction", "configs/paper_experiment.yaml", "--speeds", "0.5"])
    err = capsys.readouterr().err
    assert status == 1 and "sign looks wrong" in err and "joint 2" in err and "Traceback" not in err


def test_a_held_joint_dragged_by_the_tested_one_is_not_taken_for_a_reversed_motor() -> None:
    """paper_simulation's weak PD lets joint 1's band test drag the held joint 2 faster than its
    voltage brakes it: its velocity speeds up against its voltage although its own motion,
    (M θ̇)_2 / M_22, does not.  Before the check asked both, this stopped with "the sign looks
    wrong" on joint 2."""
    cfg = load_config("configs/paper_simulation.yaml")
    result = identify_deadzone(cfg, SimServoIO(cfg["robot"]), positions_deg=[0.0], repeats=1)
    assert result["deadzone"]["right_V"] == pytest.approx([0.0, 0.0], abs=0.01)    # no band in that plant
    assert result["deadzone"]["left_V"] == pytest.approx([0.0, 0.0], abs=0.01)


def test_identify_has_a_time_limit(cfg: dict, monkeypatch) -> None:
    import stack.identify as ident

    monkeypatch.setattr(ident, "TIME_LIMIT_S", 0.5)
    io = SimServoIO(cfg["robot"])
    with pytest.raises(FaultStop, match="time limit of 0.5 s"):
        identify_friction(cfg, io, speeds_rad_s=[0.3])
    assert not io.enabled and np.all(io.applied_volts == 0.0)


def test_identify_stops_at_the_soft_position_limit(cfg: dict) -> None:
    counts = cfg["robot"]["encoder"]["counts_per_rev"][0]
    io = FaultInjectingServoIO(SimServoIO(cfg["robot"]),
                               FaultPlan(glitch_counts=int(160 / 360 * counts), joint=0, start_tick=50))
    with pytest.raises(FaultStop) as info:
        identify_friction(cfg, io, speeds_rad_s=[0.3])
    assert (info.value.fault.code, info.value.fault.joint) == (FaultCode.POSITION_LIMIT, 0)
    assert io.safe_tick == 50 and np.all(io.io.applied_volts == 0.0)


def test_identify_stops_at_the_velocity_limit(cfg: dict) -> None:
    tight = load_config("configs/paper_experiment.yaml", ["safety.velocity_limit_deg_s=[8, 8]"])
    io = SimServoIO(tight["robot"])
    with pytest.raises(FaultStop) as info:
        identify_friction(tight, io, speeds_rad_s=[0.3])              # 17 deg/s wanted, 8 allowed
    assert info.value.fault.code == FaultCode.VELOCITY_LIMIT and "identify" in info.value.fault.detail
    assert not io.enabled and np.all(io.applied_volts == 0.0)


def test_identify_stops_on_a_following_error(cfg: dict) -> None:
    tight = load_config("configs/paper_experiment.yaml", ["safety.following_error.min_deg=[0.001, 0.001]",
                                                          "safety.following_error.per_speed_s=0"])
    io = SimServoIO(tight["robot"])
    with pytest.raises(FaultStop) as info:
        identify_friction(tight, io, speeds_rad_s=[0.3])
    assert info.value.fault.code == FaultCode.FOLLOWING_ERROR and "identify" in info.value.fault.detail
    assert not io.enabled and np.all(io.applied_volts == 0.0)


_VERTICAL_BAND = {"right_V": [0.5, 0.4, 0.3], "left_V": [-0.6, -0.35, -0.3]}


_WIDE_BAND = {"right_V": [1.2, 1.0, 0.8], "left_V": [-1.2, -1.0, -0.8]}


def _vertical_three_link(band: dict = _VERTICAL_BAND) -> dict:
    """The shipped 3-link arm (vertical: gravity loads every joint, 3.7 / 1.7 / 0.5 V at q = 0)
    with a dead band per joint."""
    pytest.importorskip("pinocchio")                 # the URDF arms (the urdf extra)
    return load_config("configs/three_link.yaml", [f"robot.deadband.{k}={v}" for k, v in band.items()])


@pytest.mark.parametrize("band", [_VERTICAL_BAND, _WIDE_BAND], ids=["band", "wide-band"])
def test_identify_finds_the_band_of_a_gravity_loaded_arm(band: dict) -> None:
    """Identification under gravity: the weight's g(θ)/(K r) fed forward in every PD move and hold,
    ramps from the voltage that held the joint, band tests fast enough not to stop under the weight
    (``band_speed``), the hinge fit's constant per direction taking up the weight.  Before,
    identify refused this arm (exit 2).  Measured at q = 0 (the links horizontal, the heaviest load): right
    0.466 / 0.394 / 0.312 V, left -0.630 / -0.368 / -0.276 V (at most 8 % off, joint 3's left edge).
    The wide band (0.8-1.2 V, wider than friction + the direction check's 0.3 V): 1.324 / 0.958 /
    0.795 and -1.210 / -0.964 / -0.801 V (at most 10.4 %); without ``GRAVITY_BAND_ALLOWANCE_V`` joint 2, held by PD
    through its band, stopped with "the sign looks wrong" (-0.69 V net, 0.13 rad/s the other way)."""
    cfg = _vertical_three_link(band)
    result = identify_deadzone(cfg, SimServoIO(cfg["robot"]), positions_deg=[0.0], repeats=1)
    assert result["gravity_feed_forward"] is True
    for key, true in band.items():
        assert result["deadzone"][key] == pytest.approx(true, rel=0.15), key
    for joint in result["joints"]:                  # each ramp started from the voltage that held the joint
        assert joint["hold_V"]["mean"] < 0.0         # the weight pulls every joint the same way at q = 0


def test_identify_friction_of_a_gravity_loaded_arm_takes_the_weight_off() -> None:
    """Steady-velocity tests under gravity fit the command minus the feed-forward g(θ)/(K r) and minus
    the mean inertial share (M Δθ̇)_j / (K r Δt) of the PD's transient.  At q = 0 the total command is
    negative in both directions, so the offset is the band's left edge.  Measured: offset
    -0.600 / -0.350 / -0.300 V, Coulomb 0.198 / 0.199 / 0.200 V, viscous 0.358 / 0.244 / 0.134 V·s/rad
    (true 0.350 / 0.242 / 0.133); without the inertial share joint 1 gave Coulomb 0.319, viscous 0.054."""
    cfg = _vertical_three_link()
    act = cfg["robot"]["actuator"]
    result = identify_friction(cfg, SimServoIO(cfg["robot"]), speeds_rad_s=[0.3, 0.6, 1.0])
    for j, joint in enumerate(result["joints"]):
        assert joint["offset_V"] == pytest.approx(_VERTICAL_BAND["left_V"][j], rel=0.05)
        assert joint["coulomb_V"] == pytest.approx(act["coulomb_V"][j], rel=0.05)
        assert joint["viscous_V_s_per_rad"] == pytest.approx(_true_viscous(act, j), rel=0.05)


@pytest.mark.parametrize("joint", [0, 1, 2])
def test_a_motor_wired_backwards_on_a_gravity_loaded_arm_stops_identify_at_once(joint: int) -> None:
    """With the weight fed forward, a reversed motor is still caught: measured 60, 58 and 65 ms after
    the start (joint 1 by the direction check, the lighter joints 2 and 3 at the velocity limit first),
    then 0 V and the servo disabled."""
    cfg = _vertical_three_link()
    sim = SimServoIO(cfg["robot"])
    io = FaultInjectingServoIO(sim, FaultPlan.single("reverse", 0, joint=joint))
    with pytest.raises(FaultStop) as info:
        identify_deadzone(cfg, io, positions_deg=[0.0], repeats=1)
    fault = info.value.fault
    assert fault.joint == joint and fault.code in (FaultCode.ENCODER, FaultCode.VELOCITY_LIMIT), fault
    assert io.safe_tick * cfg["robot"]["period_s"] <= 0.1
    assert not sim.enabled and np.all(sim.applied_volts == 0.0)


def test_identify_finds_the_band_of_a_horizontal_three_joint_urdf_arm(tmp_path) -> None:
    """Identification for n joints: the 3-link arm turned horizontal (its joint axes vertical, so
    gravity loads no joint) with a dead band per joint; every joint's band within 15 %.  Measured:
    right 0.507 / 0.395 / 0.333 V, left -0.603 / -0.370 / -0.339 V (the light distal joint is the
    worst, 11-13 %; with the AdeptOne's fixed 60 ms band window joints 2 and 3 were 18 % and 51 % off)."""
    pytest.importorskip("pinocchio")
    from tests.conftest import CONFIGS

    urdf = (CONFIGS / "robots" / "three_link.urdf").read_text(encoding="utf-8")
    (tmp_path / "flat3.urdf").write_text(urdf.replace('<axis xyz="0 1 0"/>', '<axis xyz="0 0 1"/>'),
                                         encoding="utf-8")
    robot = (CONFIGS / "robots" / "three_link.yaml").read_text(encoding="utf-8")
    (tmp_path / "flat3.yaml").write_text(robot.replace("urdf: three_link.urdf", f"urdf: {tmp_path / 'flat3.urdf'}"),
                                         encoding="utf-8")
    run = CONFIGS / "three_link.yaml"
    (tmp_path / "run.yaml").write_text(run.read_text(encoding="utf-8").replace(
        "extends: robots/three_link.yaml", "extends: flat3.yaml"), encoding="utf-8")
    band = {"right_V": [0.5, 0.4, 0.3], "left_V": [-0.6, -0.35, -0.3]}
    cfg = load_config(tmp_path / "run.yaml", [f"robot.deadband.{k}={v}" for k, v in band.items()])
    result = identify_deadzone(cfg, SimServoIO(cfg["robot"]), positions_deg=[0.0], repeats=1)
    for key, true in band.items():
        assert result["deadzone"][key] == pytest.approx(true, rel=0.15), key


def _synthetic_friction(weight_v: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steady-velocity commands (weight off) of a joint with band 0.4 / -0.35 V, Coulomb 0.43 V and
    f_v 1.39 V·s/rad under ``weight_v`` of feed-forward, and each test's share of positive commands."""
    w = np.array([s * d for s in (0.3, 0.6, 1.0) for d in (1.0, -1.0)])
    net = 0.43 * np.sign(w) + 1.39 * w
    total = weight_v + net                    # the amplifier's output the joint needs (volts)
    shift = np.where(total > 0, 0.4, -0.35)   # its input lies beyond the band edge on that side
    return w, net + shift, (total > 0).astype(float)


def test_friction_fit_takes_the_band_width_when_the_command_changes_sign() -> None:
    """Under 1.5 V of weight the total command is negative at the slow speeds and positive at 1 rad/s
    of the same direction: the band's shift follows the command's sign, not the motion's, and the fit
    takes it as b_r − b_l.  On a horizontal arm the command has the motion's sign and the fit keeps
    its intercepts b_r + d_c and b_l − d_c (no band_width_V)."""
    from stack.identify import _friction_fit

    fit = _friction_fit(*_synthetic_friction(-1.5))
    assert fit["band_width_V"] == pytest.approx(0.75, abs=1e-9)
    assert fit["offset_V"] == pytest.approx(-0.35, abs=1e-9) and fit["coulomb_V"] == pytest.approx(0.43, abs=1e-9)
    assert fit["viscous_V_s_per_rad"] == pytest.approx(1.39, abs=1e-9) and fit["rms_residual_V"] < 1e-9
    flat = _friction_fit(*_synthetic_friction(0.0))
    assert "band_width_V" not in flat
    assert flat["intercept_right_V"] == pytest.approx(0.4 + 0.43)
    assert flat["intercept_left_V"] == pytest.approx(-0.35 - 0.43)


def test_identify_friction_on_the_six_axis_arm() -> None:
    """The PUMA 560 (6 joints, gravity on joints 2 and 3) with a dead band per joint.  Joint 2 carries
    1.5 V of weight at q = 0, so its command changes sign between 0.6 and 1 rad/s of one direction.
    Measured: joint 2 offset -0.350 (b_l), Coulomb 0.431 V (true 0.43), band width 0.747 V (0.75),
    viscous 1.382 V·s/rad (1.386); every joint's viscous within 2 %.  Without the band-width
    regressor joint 2 gave Coulomb 0.213 V and 0.19 V rms."""
    pytest.importorskip("pinocchio")
    band = {"right_V": [0.5, 0.4, 0.3, 0.3, 0.25, 0.2], "left_V": [-0.6, -0.35, -0.3, -0.25, -0.25, -0.2]}
    cfg = load_config("configs/puma560.yaml", [f"robot.deadband.{k}={v}" for k, v in band.items()])
    act = cfg["robot"]["actuator"]
    result = identify_friction(cfg, SimServoIO(cfg["robot"]), speeds_rad_s=[0.3, 0.6, 1.0])
    joint2 = result["joints"][1]
    assert joint2["offset_V"] == pytest.approx(-0.35, rel=0.05)
    assert joint2["coulomb_V"] == pytest.approx(act["coulomb_V"][1], rel=0.05)
    assert joint2["band_width_V"] == pytest.approx(0.75, rel=0.05)
    for j, joint in enumerate(result["joints"]):
        assert joint["viscous_V_s_per_rad"] == pytest.approx(_true_viscous(act, j), rel=0.05), j
        assert joint["rms_residual_V"] < 0.01, j


def test_the_band_test_reports_what_its_encoder_resolves() -> None:
    """``band_resolution``: one band-test point's voltage resolution under the encoder's quantization.
    It scales with the count size (2^14 counts/rev: 16 times 2^18) and flags the coarse encoder
    (0.21 V on the vertical 3-link arm's joint 1 over 28 ms; the shipped 2^18 give 0.013 V)."""
    from stack.identify import BAND_RESOLUTION_WARN_V, _Bench, band_resolution

    fine = _vertical_three_link()
    coarse = load_config("configs/three_link.yaml", ["robot.encoder.counts_per_rev=[16384,16384,16384]"])
    r_fine, r_coarse = (band_resolution(_Bench(c, SimServoIO(c["robot"])), 0, 0.028) for c in (fine, coarse))
    assert r_coarse == pytest.approx(16.0 * r_fine, rel=1e-9)
    assert r_fine < BAND_RESOLUTION_WARN_V < r_coarse
    assert r_fine == pytest.approx(0.0132, abs=5e-4)


def test_a_band_test_braked_by_the_weight_runs_fast_enough_to_stay_valid() -> None:
    """``band_speed``: on the vertical 3-link arm at q = 0 the weight brakes joint 3 moving down at
    0 V at tens of rad/s²; at the base 0.8 rad/s it slows below half its speed inside the test and
    the point is dropped (nan), at the speed ``band_speed`` gives it stays valid.  (At q = 0 the
    hinge fit still finds the band from the other points; at −30°/+30° with 2 repeats joint 2's right
    edge came out 21 % off at the base speed, 7.5 % with it.)"""
    import stack.identify as ident

    cfg = _vertical_three_link()
    bench = ident._Bench(cfg, SimServoIO(cfg["robot"]))
    bench.start()
    try:
        joint, direction, window = 2, -1, ident.BAND_MIN_WINDOW_S
        speed = ident.band_speed(bench, joint, direction, 0.3, window, 0.0)
        assert speed > 2.0 * ident.BAND_SPEED_RAD_S
        slow = ident._band_test(bench, joint, direction, 0.0, 0.0, window, ident.BAND_SPEED_RAD_S)
        fast = ident._band_test(bench, joint, direction, 0.0, 0.0, window, speed)
    finally:
        bench.stop()
    assert np.isnan(slow) and np.isfinite(fast)
