"""The controller and the simulated drive as two OS processes on a real SocketCAN vcan0.

Contracts under test (DESIGN.md, docs/protocol.md): a ``servostack run --driver can`` against a
``servostack drive`` process gives the same metrics as the in-process simulation; its CAN log decodes
against the shipped DBC; SIGKILL of the controller trips the drive's command watchdog (latched FAULT,
output 0 V); SIGKILL of the drive makes the controller fault and exit 1; no drive at all: exit 3.

Python under TCG emulation is slow, so runs are short and the controller's deadlines are generous
(``TOLERANT``); what is checked is behaviour, never speed.
"""
from __future__ import annotations

import json
import signal
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import can
import pytest

from .conftest import CONFIG, STARTUP_S, Process, wait_for_frame

pytestmark = pytest.mark.vcan

SHORT = ["--trials", "1", "--set", "trajectory.period_s=0.5", "--set", "trials.lead_in_periods=0",
         "--set", "trajectory.amplitude_deg=[4.5,3.0]", "--set", "trajectory.feasibility=warn",   # the paper's 45/30 deg in 0.5 s: following error
         "--set", "output.figures=false", "--set", "output.timeseries=false"]
LONG = ["--trials", "50", "--set", "trajectory.period_s=5.0", "--set", "output.figures=false",
        "--set", "output.timeseries=false"]          # killed long before it could finish
TOLERANT = ["--set", "driver.options.feedback_timeout_s=0.5",    # a drive process under emulation
            "--set", "driver.options.presence_timeout_s=10",
            "--set", "driver.options.watchdog_s=2.0",
            "--set", "driver.options.watchdog_max_s=2.0"]
RUN_S = 600.0
STATE_ENABLED, STATE_FAULT = 2, 3          # drivers.can.protocol.DriveState
WATCHDOG_FAULT = 2                         # stack.servoio.FaultCode.WATCHDOG


def can_run(servostack: list[str], out: Path, extra: list[str]) -> list[str]:
    return [*servostack, "run", str(CONFIG), "--driver", "can", "--out", str(out), *TOLERANT, *extra]


def summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def enabled_feedback(node_ids: list[int]) -> Callable[[can.Message], bool]:
    """Accepts a feedback frame whose status says the drive is ENABLED (the controller is running)."""
    from drivers.can.protocol import STATUS_STATE_MASK, Command, split_id

    wanted = {(node, int(Command.FEEDBACK)) for node in node_ids}
    return lambda m: (split_id(m.arbitration_id) in wanted and len(m.data) == 7
                      and m.data[6] & STATUS_STATE_MASK == STATE_ENABLED)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory, servostack: list[str]) -> dict:
    """One short in-process sim run and the same run over vcan0 against a drive process."""
    from .conftest import CHANNEL

    base = tmp_path_factory.mktemp("runs")
    sim = Process([*servostack, "run", str(CONFIG), "--driver", "sim", "--out", str(base / "sim"), *SHORT],
                  base / "sim.out")
    sim_status = sim.wait(RUN_S)
    sim.stop()
    assert sim_status == 0, sim.describe()

    observer = can.Bus(interface="socketcan", channel=CHANNEL, ignore_config=True)
    drive = Process([*servostack, "drive", str(CONFIG), "--interface", "socketcan", "--channel", CHANNEL],
                    base / "drive.out")
    try:
        from drivers.can.protocol import Command, split_id
        heard = wait_for_frame(observer, lambda m: split_id(m.arbitration_id)[1] == Command.HEARTBEAT,
                               STARTUP_S, drive.alive)
        assert heard is not None, f"no heartbeat from the drive process:\n{drive.describe()}"
        log = base / "can.log"
        controller = Process(can_run(servostack, base / "can", [*SHORT, "--can-log", str(log)]),
                             base / "can.out")
        can_status = controller.wait(RUN_S)
        controller.stop()
        assert can_status == 0, controller.describe()
    finally:
        observer.shutdown()
        drive.stop()
    return {"sim": summary(base / "sim"), "can": summary(base / "can"), "log": log}


def test_can_run_between_two_processes_matches_the_in_process_simulation(runs: dict) -> None:
    sim, over_can = runs["sim"]["trials"], runs["can"]["trials"]
    assert [t["trial"] for t in over_can] == [t["trial"] for t in sim]
    for sim_trial, can_trial in zip(sim, over_can):
        assert can_trial["faults"] == [], can_trial["faults"]
        assert can_trial["ticks"] == sim_trial["ticks"]
        assert can_trial["rms_position_error_deg"] == pytest.approx(sim_trial["rms_position_error_deg"],
                                                                    rel=0, abs=1e-9)


def test_can_log_of_the_run_decodes_against_the_dbc(runs: dict, node_ids: list[int]) -> None:
    import cantools

    from drivers.can.protocol import dbc_path

    database = cantools.database.load_file(dbc_path())
    kinds: Counter[str] = Counter()
    sync_ticks, feedback_ticks = set(), set()
    with can.LogReader(str(runs["log"])) as reader:
        for msg in reader:
            assert msg.is_extended_id is False, msg
            definition = database.get_message_by_frame_id(msg.arbitration_id)
            signals = definition.decode(bytes(msg.data))          # raises on a malformed frame
            kind = definition.name.split("_", 1)[-1]
            kinds[kind] += 1
            if kind == "Sync":
                sync_ticks.add(signals["Tick"])
            elif kind == "Feedback":
                feedback_ticks.add(signals["Tick"])
    ticks = sum(trial["ticks"] for trial in runs["can"]["trials"])
    assert kinds["Sync"] >= ticks, kinds
    assert kinds["Command"] >= ticks * len(node_ids), kinds
    assert kinds["Feedback"] >= ticks * len(node_ids), kinds
    assert kinds["Heartbeat"] > 0 and kinds["Enable"] >= len(node_ids), kinds
    assert feedback_ticks <= sync_ticks
    # every SYNC got its feedback, bar the last one of each trial (sent after the final tick)
    assert len(sync_ticks - feedback_ticks) <= len(runs["can"]["trials"]) + 1, sync_ticks - feedback_ticks


def test_killing_the_controller_trips_the_drive_watchdog_to_zero_volts(
        servostack: list[str], drive: Process, observer: can.BusABC, node_ids: list[int],
        start: Callable[[str, list[str]], Process], tmp_path: Path) -> None:
    from drivers.can.protocol import Command, split_id

    controller = start("controller", can_run(servostack, tmp_path / "out", LONG))
    running = wait_for_frame(observer, enabled_feedback(node_ids), STARTUP_S, controller.alive)
    assert running is not None, f"the controller never enabled the drive:\n{controller.describe()}"
    controller.signal(signal.SIGKILL)
    controller.wait(30)

    tripped: set[int] = set()

    def watchdog_heartbeat(msg: can.Message) -> bool:
        node, command = split_id(msg.arbitration_id)
        if command == Command.HEARTBEAT and node in node_ids and len(msg.data) == 6 \
                and msg.data[0] == STATE_FAULT and msg.data[1] == WATCHDOG_FAULT:
            tripped.add(node)
        return tripped == set(node_ids)

    # the watchdog is 2 s (TOLERANT); FAULT latches 0 V out and is announced on the heartbeat
    assert wait_for_frame(observer, watchdog_heartbeat, 15.0, drive.alive) is not None, \
        f"no FAULT/WATCHDOG heartbeat from nodes {sorted(set(node_ids) - tripped)}:\n{drive.describe()}"
    assert drive.alive(), drive.describe()


def test_killing_the_drive_faults_the_controller_with_exit_1(
        servostack: list[str], drive: Process, observer: can.BusABC, node_ids: list[int],
        start: Callable[[str, list[str]], Process], tmp_path: Path) -> None:
    out = tmp_path / "out"
    controller = start("controller", can_run(servostack, out, LONG))
    running = wait_for_frame(observer, enabled_feedback(node_ids), STARTUP_S, controller.alive)
    assert running is not None, f"the controller never enabled the drive:\n{controller.describe()}"
    drive.signal(signal.SIGKILL)

    assert controller.wait(120) == 1, controller.describe()
    results = summary(out)
    codes = {fault["code"] for fault in results["faults"]}
    assert "drive_timeout" in codes, f"{results['faults']}\n{controller.describe()}"


def test_run_without_a_drive_on_the_bus_exits_3(servostack: list[str],
                                                 start: Callable[[str, list[str]], Process],
                                                 tmp_path: Path) -> None:
    controller = start("controller", [*servostack, "run", str(CONFIG), "--driver", "can",
                                      "--out", str(tmp_path / "out"), *SHORT])
    assert controller.wait(STARTUP_S) == 3, controller.describe()
    assert "drive" in controller.output().lower(), controller.describe()


def test_drive_process_stops_cleanly_on_sigterm(drive: Process) -> None:
    drive.signal(signal.SIGTERM)
    assert drive.wait(30) == 0, drive.describe()
