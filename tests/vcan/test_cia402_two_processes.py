"""The CiA 402 driver and the emulated CiA 402 drive as two OS processes on a real SocketCAN vcan0.

``servostack drive configs/cia402_vcan.yaml --protocol cia402`` is the drive; ``servostack run
configs/cia402_vcan.yaml`` the controller (python-canopen's notifier thread, the wall clock).
Checked: the run gives the per-trial RMS errors of the in-process simulation within the per-mille
quantisation bound (tests/test_cia402.py derives it); SIGKILL of the controller makes every drive
detect the lost master heartbeat (EMCY 0x8130) and fault; SIGKILL of the drive makes the controller
fault (drive_timeout) and exit 1.  Python under TCG emulation is slow: behaviour, not speed.
"""
from __future__ import annotations

import json
import math
import signal
import struct
from collections.abc import Callable
from pathlib import Path

import can
import pytest

from .conftest import REPO, STARTUP_S, Process, wait_for_frame

pytestmark = pytest.mark.vcan

CONFIG = REPO / "configs" / "cia402_vcan.yaml"
NODES = (1, 2)
SHORT = ["--trials", "1", "--set", "trajectory.period_s=0.5", "--set", "trials.lead_in_periods=0",
         "--set", "trajectory.amplitude_deg=[4.5,3.0]", "--set", "trajectory.feasibility=warn", "--set", "output.figures=false",
         "--set", "output.timeseries=false"]
LONG = ["--trials", "50", "--set", "trajectory.period_s=5.0", "--set", "output.figures=false",
        "--set", "output.timeseries=false"]
TOLERANT = ["--set", "driver.options.feedback_timeout_s=5.0",     # processes under emulation: a late
                                                                    # TPDO would be taken for the next SYNC's
            "--set", "driver.options.heartbeat_timeout_s=5.0",
            "--set", "driver.options.master_timeout_ms=2000",
            "--set", "driver.options.sdo_timeout_s=2.0",
            "--set", "driver.options.presence_timeout_s=30"]
RUN_S = 600.0


@pytest.fixture(scope="module")
def canopen_importable() -> None:
    pytest.importorskip("canopen", reason="python-canopen (servostack[cia402]) is not installed")


def drive_argv(servostack: list[str]) -> list[str]:
    return [*servostack, "drive", str(CONFIG), "--protocol", "cia402", "--interface", "socketcan",
            "--channel", "vcan0"]


def run_argv(servostack: list[str], out: Path, extra: list[str]) -> list[str]:
    return [*servostack, "run", str(CONFIG), "--out", str(out), *TOLERANT, *extra]


def heartbeat_of(nodes: tuple[int, ...]) -> Callable[[can.Message], bool]:
    return lambda m: m.arbitration_id in {0x700 + n for n in nodes}


def enabled_tpdo(m: can.Message) -> bool:
    """TPDO1 (statusword + position) of a drive in OPERATION ENABLED: the controller is running."""
    return m.arbitration_id in {0x180 + n for n in NODES} and len(m.data) == 6 and m.data[0] & 0x6F == 0x27


def bound_deg(cfg: dict) -> list[float]:
    """(Δ_dac + Δ_pm) / (2 kp) per joint, as derived in tests/test_cia402.py: the emulated motors'
    rated torque is K · volt_limit / 2, so one per mille of it is volt_limit / 2000 volts."""
    robot = cfg["robot"]
    lo, hi = robot["dac"]["range_V"]
    lsb = (hi - lo) / 2 ** robot["dac"]["bits"]
    return [(lsb + v / 2000) / 2 / kp for v, kp in zip(robot["volt_limit_V"], cfg["controller"]["pid"]["kp"])]


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory, servostack: list[str], canopen_importable: None) -> dict:
    base = tmp_path_factory.mktemp("cia402")
    sim = Process([*servostack, "run", str(CONFIG), "--driver", "sim", "--out", str(base / "sim"), *SHORT],
                  base / "sim.out")
    assert sim.wait(RUN_S) == 0, sim.describe()
    sim.stop()
    observer = can.Bus(interface="socketcan", channel="vcan0", ignore_config=True)
    drive = Process(drive_argv(servostack), base / "drive.out")
    try:
        assert wait_for_frame(observer, heartbeat_of(NODES), STARTUP_S, drive.alive) is not None, drive.describe()
        controller = Process(run_argv(servostack, base / "cia402", SHORT), base / "cia402.out")
        status = controller.wait(RUN_S)
        controller.stop()
        assert status == 0, controller.describe()
    finally:
        observer.shutdown()
        drive.stop()
    read = lambda p: json.loads((p / "summary.json").read_text())  # noqa: E731
    return {"sim": read(base / "sim"), "cia402": read(base / "cia402")}


def test_cia402_run_between_two_processes_matches_sim_within_the_quantisation_bound(runs: dict) -> None:
    from stack.config import load_config

    bound = bound_deg(load_config(CONFIG))
    sim, over = runs["sim"]["trials"], runs["cia402"]["trials"]
    assert [t["trial"] for t in over] == [t["trial"] for t in sim] == [0, 1]
    for a, b in zip(over, sim):
        assert a["faults"] == [] and a["ticks"] == b["ticks"]
        assert a["driver_stats"]["tpdos_missed"] == 0, a["driver_stats"]
        for j in range(2):
            assert math.isclose(a["rms_position_error_deg"][j], b["rms_position_error_deg"][j], rel_tol=0,
                                abs_tol=bound[j]), (a["rms_position_error_deg"], b["rms_position_error_deg"], bound)
    assert runs["cia402"]["driver"] == "cia402"


def test_killing_the_controller_makes_the_drives_fault_on_the_lost_heartbeat(
        servostack: list[str], canopen_importable: None, observer: can.BusABC,
        start: Callable[[str, list[str]], Process], tmp_path: Path) -> None:
    drive = start("drive", drive_argv(servostack))
    assert wait_for_frame(observer, heartbeat_of(NODES), STARTUP_S, drive.alive) is not None, drive.describe()
    controller = start("controller", run_argv(servostack, tmp_path / "out", LONG))
    assert wait_for_frame(observer, enabled_tpdo, STARTUP_S, controller.alive) is not None, controller.describe()
    controller.signal(signal.SIGKILL)
    controller.wait(30)
    lost: set[int] = set()

    def heartbeat_emcy(m: can.Message) -> bool:
        if m.arbitration_id in {0x80 + n for n in NODES} and len(m.data) == 8 \
                and struct.unpack_from("<H", m.data)[0] == 0x8130:
            lost.add(m.arbitration_id - 0x80)
        return lost == set(NODES)

    # the consumer time is 2 s (TOLERANT): each drive sends EMCY 0x8130 and faults (0x6007 = 1)
    assert wait_for_frame(observer, heartbeat_emcy, 30.0, drive.alive) is not None, \
        f"no EMCY 0x8130 from nodes {sorted(set(NODES) - lost)}:\n{drive.describe()}"
    assert drive.alive(), drive.describe()


def test_killing_the_drive_faults_the_controller_with_exit_1(
        servostack: list[str], canopen_importable: None, observer: can.BusABC,
        start: Callable[[str, list[str]], Process], tmp_path: Path) -> None:
    drive = start("drive", drive_argv(servostack))
    assert wait_for_frame(observer, heartbeat_of(NODES), STARTUP_S, drive.alive) is not None, drive.describe()
    out = tmp_path / "out"
    controller = start("controller", run_argv(servostack, out, LONG))
    assert wait_for_frame(observer, enabled_tpdo, STARTUP_S, controller.alive) is not None, controller.describe()
    drive.signal(signal.SIGKILL)
    assert controller.wait(120) == 1, controller.describe()
    codes = {f["code"] for f in json.loads((out / "summary.json").read_text())["faults"]}
    assert "drive_timeout" in codes, controller.describe()
