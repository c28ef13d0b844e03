"""The CiA 402 driver against the emulated CiA 402 drive on python-can's virtual bus.

* a run gives the same per-trial RMS errors as ``sim`` within the per-mille quantisation bound;
* the driver's configuration, PDO mapping, scaling and bus-load figures;
* faults over the bus (EMCY, dropping out of OPERATION ENABLED, heartbeat loss, a silent drive, an
  SDO write that does not stick, a following-error trip, a quick stop): each reported within its
  documented bound, the drives left torque-free (quick stop / disabled), results written.
"""
from __future__ import annotations

import copy
import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("canopen")

from drivers.cia402 import create, objects as ob  # noqa: E402
from drivers.cia402 import servo as cia402_servo  # noqa: E402
from drivers.cia402.busload import cyclic_load  # noqa: E402
from drivers.cia402.drive import default_rated_torque_mNm  # noqa: E402
from drivers.dac import DacQuantizer  # noqa: E402
from stack.cli import main  # noqa: E402
from stack.config import load_config  # noqa: E402
from stack.errors import ConfigError, DriveError  # noqa: E402
from stack.runner import run_experiment  # noqa: E402
from stack.servoio import FaultCode  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CFG = load_config(ROOT / "configs/paper_simulation.yaml")
_channels = itertools.count()
SHORT = {"trajectory": {"period_s": 0.5, "amplitude_deg": [4.5, 3.0], "feasibility": "warn"}, "trials": {"count": 0, "lead_in_periods": 0},
         "output": {"figures": False, "timeseries": False}}


def _cfg(name: str = "cia402", base: dict = CFG, **options: object) -> dict:
    cfg = copy.deepcopy(base)
    if name == "cia402":
        options.setdefault("channel", f"test-cia402-{next(_channels)}")
    cfg["driver"] = {"name": name, "options": dict(options)}
    return cfg


def quantisation_bound_deg(cfg: dict) -> list[float]:
    """|RMS_cia402 − RMS_sim| per joint, from the two command quantisers.

    Both drivers round the same command u: the D/A to its step Δ_dac, the CiA 402 driver to one per
    mille of the rated torque, Δ_pm = 0x6076 / (1000 K) volts.  Per tick the applied voltages differ by
    at most d = (Δ_dac + Δ_pm)/2.  Linearised per joint, L θ̈ + (c + kv') θ̇ + kp' θ = d, with the
    paper's PD gains the loop is over-damped at every arm configuration (checked below), so its
    impulse response is positive and its ℓ1 gain from an input voltage to the position equals the DC
    gain 1/kp.  Hence |δθ| ≤ d / kp and, by Minkowski, |RMS(e_a) − RMS(e_b)| ≤ RMS(δθ) ≤ d / kp
    (kp in V/deg gives degrees).  Derived for the PD loop; for the learning trials it is checked as
    measured (the network's gains are small)."""
    robot, pid = cfg["robot"], cfg["controller"]["pid"]
    dac = DacQuantizer(robot["dac"]["range_V"], robot["dac"]["bits"])
    k = np.asarray(robot["actuator"]["torque_per_volt_Nm_per_V"])
    step_pm = np.asarray(default_rated_torque_mNm(robot)) * 1e-3 / 1000.0 / k
    d = (dac.lsb + step_pm) / 2
    deg = 180 / math.pi
    dyn = robot["dynamics"]
    a = robot["actuator"]
    for j in range(2):
        kp, kv = pid["kp"][j] * deg, pid["kv"][j] * deg                     # V/rad, V·s/rad
        c = a["viscous_Nms_per_rad"][j] / k[j] + a["back_emf_V_s_per_rad"][j]
        inertias = ([dyn["a1_kgm2"] - 2 * dyn["a3_kgm2"], dyn["a1_kgm2"] + 2 * dyn["a3_kgm2"]] if j == 0
                    else [dyn["a2_kgm2"]])
        for inertia in inertias:
            zeta = (kv + c) / (2 * math.sqrt(inertia / k[j] * kp))
            assert zeta > 1.0, f"joint {j + 1}: the bound assumes an over-damped loop, ζ = {zeta:.2f}"
    return list(d / np.asarray(pid["kp"]))


def test_run_gives_the_same_rms_errors_as_sim_within_the_per_mille_quantisation() -> None:
    bound = quantisation_bound_deg(CFG)
    cia = run_experiment(_cfg(), trials=1)
    sim = run_experiment(_cfg("sim"), trials=1)
    assert cia["completed"] and sim["completed"], cia["faults"]
    assert len(cia["trials"]) == len(sim["trials"]) == 2
    for a, b in zip(cia["trials"], sim["trials"]):
        assert a["ticks"] == b["ticks"]
        diff = np.abs(np.subtract(a["rms_position_error_deg"], b["rms_position_error_deg"]))
        assert np.all(diff <= bound), (diff, bound)
        assert np.all(diff > 0)          # two different quantisers: equal to the bit would be suspicious
    stats = cia["trials"][-1]["driver_stats"]
    assert stats["bus_load_pct"] < 50.0 and stats["sdo_writes_verified"] >= 2 * 14
    assert stats["rated_torque_mNm"] == [75000, 25000]


def test_quantisation_bound_is_what_the_docs_state() -> None:
    # Δ_dac = 20 V / 4096 = 4.883 mV, Δ_pm = 75 Nm / 1000 / 15 Nm/V = 25 Nm / 1000 / 5 Nm/V = 5 mV
    assert quantisation_bound_deg(CFG) == pytest.approx([0.004941 / 0.6, 0.004941 / 0.1], rel=1e-3)


def test_bus_load_of_2_and_6_joints_at_1_kHz() -> None:
    # per SYNC: 55 + n (95 + 115 + 95 / every) bit-times; heartbeats 65 bits every 50 ms per node
    two = cyclic_load(2, 0.001, 1_000_000, velocity_every=10)
    assert two.load_pct == pytest.approx((55 + 2 * (95 + 115 + 9.5)) / 10 + 3 * 65 * 20 / 1e4, abs=0.01)
    assert two.load_pct < 50.0
    assert cyclic_load(2, 0.001, 1_000_000, velocity_every=1).load_pct == pytest.approx(66.9, abs=0.1)
    six = cyclic_load(6, 0.001, 1_000_000, velocity_every=10)
    assert six.load_pct > 100.0 and six.warning                 # 6 joints at 1 kHz do not fit one bus
    assert cyclic_load(6, 0.002, 1_000_000, velocity_every=10).load_pct < 70.0


def test_interpolation_period_and_emcy_mapping() -> None:
    assert ob.interpolation_period(0.001) == (1, -3)
    assert ob.interpolation_period(0.0005) == (5, -4)
    assert ob.interpolation_period(0.25) == (25, -2)
    assert ob.fault_code_from_emcy(0x8611) is FaultCode.FOLLOWING_ERROR
    assert ob.fault_code_from_emcy(0x8612) is FaultCode.POSITION_LIMIT
    assert ob.fault_code_from_emcy(0x8130) is FaultCode.WATCHDOG
    assert ob.fault_code_from_emcy(0x8110) is FaultCode.BUS
    assert ob.fault_code_from_emcy(0x3210) is FaultCode.OVER_VOLTAGE
    assert ob.fault_code_from_emcy(0x7305) is FaultCode.ENCODER
    assert ob.fault_code_from_emcy(0x2310) is FaultCode.DRIVE_INTERNAL


@pytest.mark.parametrize("options, key", [
    ({"node_ids": [1, 1]}, "driver.options.node_ids"),
    ({"node_ids": [1, 2], "master_node_id": 2}, "driver.options.master_node_id"),
    ({"heartbeat_ms": 50, "heartbeat_timeout_s": 0.04}, "driver.options.heartbeat_timeout_s"),
    ({"drive_fault": "explode"}, "driver.options.drive_fault"),
    ({"eds": ["a.eds"]}, "driver.options.eds"),
    ({"velocity_every_syncs": 0}, "driver.options.velocity_every_syncs"),
])
def test_bad_options_name_their_key(options: dict, key: str) -> None:
    with pytest.raises(ConfigError) as err:
        create(CFG["robot"], **options)
    assert str(err.value).startswith(key)


def test_configuration_is_written_read_back_and_the_scaling_follows_the_rated_torque() -> None:
    io = create(CFG["robot"], **_cfg()["driver"]["options"])
    with io:
        io.enable()
        drive = io.drive
        for joint, axis in enumerate(drive.axes):
            assert axis.mode == ob.MODE_CST and axis.state is ob.State.OPERATION_ENABLED
            assert axis.raw(ob.COMM_CYCLE_PERIOD) == 1000
            assert (axis.raw(ob.INTERPOLATION_PERIOD, 1), axis.raw(ob.INTERPOLATION_PERIOD, 2)) == (1, -3)
            assert axis.raw(ob.PRODUCER_HEARTBEAT) == 50
            assert axis.raw(ob.CONSUMER_HEARTBEAT, 1) == 127 << 16 | 150
            assert axis.max_torque == 2000                 # 10 V = 2000 ‰ of K · 5 V
            assert [e for e in axis.rpdos[0].entries] == [(ob.CONTROLWORD, 0), (ob.TARGET_TORQUE, 0)]
            assert [e for e in axis.tpdos[0].entries] == [(ob.STATUSWORD, 0), (ob.POSITION_ACTUAL, 0)]
            assert [e for e in axis.tpdos[1].entries] == [(ob.VELOCITY_ACTUAL, 0)]
            assert axis.tpdos[1].trans_type == 10
        io.read()
        io.write(np.array([1.0, -2.0]))                  # volts → ‰: round(1000 K u / rated)
        assert [a.target_torque for a in drive.axes] == [200, -400]
        io.write(np.array([0.0024, 0.0026]))             # half a per-mille step either side
        assert [a.target_torque for a in drive.axes] == [0, 1]
        io.write(np.array([50.0, -50.0]))                # clipped to volt_limit, then to 0x6072
        assert [a.target_torque for a in drive.axes] == [2000, -2000]


def test_a_drive_write_that_does_not_stick_refuses_enable_and_names_the_object() -> None:
    io = create(CFG["robot"], **_cfg(drive_ignore_writes=[ob.MAX_TORQUE])["driver"]["options"])
    with io:
        with pytest.raises(DriveError, match=r"0x6072:00 max torque \(‰\) written 2000, reads 3000"):
            io.enable()


def test_a_pdo_map_that_does_not_stick_refuses_enable() -> None:
    io = create(CFG["robot"], **_cfg(drive_ignore_writes=[ob.TPDO_MAP])["driver"]["options"])
    with io:
        with pytest.raises(DriveError, match=r"TPDO1 reads back .* map \['0x6041:00/16'\]"):
            io.enable()


def test_fault_reset_is_explicit_and_only_through_reset_fault() -> None:
    from stack.errors import DriveError as Base
    io = create(CFG["robot"], **_cfg()["driver"]["options"])
    with io:
        io.enable()
        io.read()
        io.drive.axes[1].trip(0x4310)                     # over-temperature, in the drive
        io.write(np.zeros(2))
        fault = io.read().fault
        assert fault.code is FaultCode.DRIVE_INTERNAL and fault.joint == 1 and "EMCY 0x4310" in fault.detail
        with pytest.raises(Base):
            io.enable()                                   # latched: enable never clears it
        assert io.drive.axes[1].state is ob.State.FAULT
        io.reset_fault()
        assert io.drive.axes[1].state is ob.State.SWITCH_ON_DISABLED
        io.enable()
        io.write(np.zeros(2))
        assert io.read().fault is None
        assert all(a.state is ob.State.OPERATION_ENABLED for a in io.drive.axes)
    assert io.drive is None                               # closed: the emulated drive went with it


# ---------------------------------------------------------------------------- faults in whole runs

@pytest.fixture
def captured(monkeypatch: pytest.MonkeyPatch) -> list:
    """The emulated drives the driver builds (so a test can look at them after the run)."""
    built: list = []
    original = cia402_servo.drive_from_options

    def capture(*args: object, **kwargs: object) -> object:
        drive = original(*args, **kwargs)
        built.append(drive)
        return drive

    monkeypatch.setattr(cia402_servo, "drive_from_options", capture)
    return built


def _faulted_run(tmp_path: Path, **options: object) -> tuple[int, dict]:
    config = tmp_path / "fault.yaml"
    config.write_text(json.dumps({"extends": str(ROOT / "configs/paper_simulation.yaml"), **SHORT,
                                  "driver": {"name": "cia402", "options": {
                                      "channel": f"test-cia402-{next(_channels)}", **options}}}))
    out = tmp_path / "out"
    status = main(["run", str(config), "--out", str(out), "--quiet"])
    return status, json.loads((out / "summary.json").read_text())


def _within_a_tick_of_the_trip(summary: dict, axis: object) -> None:
    """The controller stopped at most one tick after the drive tripped (its EMCY and statusword
    answer the next SYNC): the trip's drive time in ticks against the faulted trial's ticks."""
    assert axis.tripped_at_s is not None
    trip_tick = round(axis.tripped_at_s / summary["resolved_config"]["robot"]["period_s"])
    ticks = summary["trials"][0]["ticks"]
    assert trip_tick <= ticks <= trip_tick + 1, (trip_tick, ticks)


def _torque_free(drive: object) -> None:
    """After the safe stop every axis is in FAULT, QUICK STOP ACTIVE or SWITCH ON DISABLED, with no
    torque demanded - or, an axis that tripped on the drive's own limits, in FAULT REACTION ACTIVE,
    braking against its motion (lockstep: the drive's time stops with the master's SYNCs); those that
    were enabled got a quick stop first."""
    for axis in drive.axes:
        if axis.state is ob.State.FAULT_REACTION_ACTIVE:
            assert axis.demand_volts() * axis.omega < 0.0, (axis.demand_volts(), axis.omega)
            continue
        assert axis.state in (ob.State.FAULT, ob.State.SWITCH_ON_DISABLED, ob.State.QUICK_STOP_ACTIVE), axis.state
        assert axis.demand_volts() == 0.0
    assert any(axis.quick_stops for axis in drive.axes)


@pytest.mark.parametrize("kind, code, detail, bound_ticks", [
    ("emcy", "drive_internal", "EMCY 0x2310", 1),
    ("drop_out", "drive_internal", "left OPERATION ENABLED: statusword 0x0240 (SWITCH ON DISABLED)", 1),
    ("quick_stop", "estop", "QUICK STOP ACTIVE", 1),
    ("silent", "drive_timeout", "", 3),                 # the base class: 3 stale reads
])
def test_a_drive_fault_stops_the_run_within_its_bound(tmp_path: Path, captured: list, kind: str, code: str,
                                                      detail: str, bound_ticks: int) -> None:
    status, summary = _faulted_run(tmp_path, drive_fault=kind, drive_fault_joint=2, drive_fault_at_s=0.2)
    assert status == 1
    [fault] = summary["faults"]
    assert fault["code"] == code and detail in fault["detail"]
    if kind != "silent":
        assert fault["joint"] == 2
    ticks = summary["trials"][0]["ticks"]
    assert 200 <= ticks <= 200 + bound_ticks, ticks
    _torque_free(captured[0])


def test_heartbeat_loss_is_a_drive_timeout_within_the_consumer_time(tmp_path: Path, captured: list) -> None:
    status, summary = _faulted_run(tmp_path, drive_fault="heartbeat_loss", drive_fault_at_s=0.2,
                                   heartbeat_ms=20, heartbeat_timeout_s=0.05)
    assert status == 1
    [fault] = summary["faults"]
    assert fault["code"] == "drive_timeout" and fault["joint"] == 1 and "no heartbeat from node 1" in fault["detail"]
    # the last heartbeat came at most one producer period before the loss; + timeout + 1 tick
    assert 200 + 50 - 20 <= summary["trials"][0]["ticks"] <= 200 + 50 + 1
    _torque_free(captured[0])


def test_following_error_trips_in_the_drive(tmp_path: Path, captured: list) -> None:
    window = 2000                                          # counts: 2.75° at 2^18 counts/rev
    status, summary = _faulted_run(tmp_path, following_error_window_counts=[window, window],
                                   following_error_timeout_ms=10)
    assert status == 1
    [fault] = summary["faults"]
    assert fault["code"] == "following_error" and "EMCY 0x8611" in fault["detail"], fault
    drive = captured[0]
    axis = drive.axes[fault["joint"] - 1]
    assert axis.state is ob.State.FAULT and axis.error_code == ob.EMCY_FOLLOWING_ERROR
    _within_a_tick_of_the_trip(summary, axis)
    _torque_free(drive)


def test_position_limit_trips_in_the_drive(tmp_path: Path, captured: list) -> None:
    limit = 2000                                           # counts: 2.75°, the trajectory goes to 4.5°
    status, summary = _faulted_run(tmp_path, position_limit_counts=[[-limit, limit], [-limit, limit]])
    assert status == 1
    [fault] = summary["faults"]
    assert fault["code"] == "position_limit" and "EMCY 0x8612" in fault["detail"], fault
    _within_a_tick_of_the_trip(summary, captured[0].axes[fault["joint"] - 1])
    _torque_free(captured[0])


def test_sdo_configuration_that_does_not_stick_exits_3_with_results_written(tmp_path: Path) -> None:
    status, summary = _faulted_run(tmp_path, drive_ignore_writes=[ob.FOLLOWING_ERROR_TIMEOUT])
    assert status == 3
    assert summary["trials"] == [] and not summary["completed"]
    assert "0x6066:00 following error time out (ms) written 10, reads 0" in summary["faults"][0]["detail"]


def test_cli_run_with_driver_cia402_against_paper_simulation(tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert main(["run", str(ROOT / "configs/paper_simulation.yaml"), "--driver", "cia402", "--out", str(out),
                 "--quiet", "--trials", "0", "--set", "trials.lead_in_periods=0",
                 "--set", "driver.options.channel=test-cia402-cli",
                 "--set", "output.figures=false"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["driver"] == "cia402" and summary["completed"]


def test_wall_clock_exchange_with_the_drive_on_its_own_thread() -> None:
    """The real-bus path: python-canopen's notifier receives, read() waits for the TPDOs."""
    io = create(CFG["robot"], **_cfg(realtime=True, feedback_timeout_s=0.5, heartbeat_timeout_s=2.0)
                ["driver"]["options"])
    assert not io.lockstep
    with io:
        io.enable()
        first = io.read()
        assert first.fault is None and first.fresh.all()
        start = first.counts.copy()
        for _ in range(100):
            fb = io.read()
            assert fb.fault is None and fb.fresh.all(), fb.fault
            io.write(np.array([2.0, 1.0]))
        fb = io.read()
        assert np.all(fb.counts != start)                # both joints moved under the torque
        assert io.counters["tpdos"] >= 2 * 100 and io.counters["heartbeats"] > 0


@pytest.mark.slow
def test_paper_simulation_all_trials_match_sim_through_the_cli(tmp_path: Path) -> None:
    """``servostack run configs/paper_simulation.yaml --driver cia402`` against ``--driver sim``:
    every trial (PD only, then the four learning trials) within the quantisation bound."""
    bound = quantisation_bound_deg(CFG)
    summaries = {}
    for name in ("sim", "cia402"):
        out = tmp_path / name
        assert main(["run", str(ROOT / "configs/paper_simulation.yaml"), "--driver", name, "--out", str(out),
                     "--quiet", "--set", "output.figures=false"]) == 0
        summaries[name] = json.loads((out / "summary.json").read_text())
    cia, sim = summaries["cia402"]["trials"], summaries["sim"]["trials"]
    assert [t["trial"] for t in cia] == [t["trial"] for t in sim] == [0, 1, 2, 3, 4]
    for a, b in zip(cia, sim):
        diff = np.abs(np.subtract(a["rms_position_error_deg"], b["rms_position_error_deg"]))
        assert np.all(diff <= bound), (a["trial"], diff, bound)


def test_a_fault_without_emcy_is_mapped_from_the_error_code_0x603f() -> None:
    io = create(CFG["robot"], **_cfg()["driver"]["options"])
    with io:
        io.enable()
        io.read()
        axis = io.drive.axes[0]
        axis.state, axis.error_code = ob.State.FAULT, ob.EMCY_FOLLOWING_ERROR   # the EMCY was lost
        io.write(np.zeros(2))
        fault = io.read().fault
        assert fault.code is FaultCode.FOLLOWING_ERROR and fault.joint == 0
        assert "error code 0x603F = 0x8611 (no EMCY)" in fault.detail


def test_drive_command_names_an_unknown_protocol() -> None:
    assert main(["drive", str(ROOT / "configs/cia402_virtual.yaml"), "--protocol", "profibus"]) == 2
