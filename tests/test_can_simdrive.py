"""The simulated drive: watchdog, state machine and standalone serving, over python-can's virtual bus."""
from __future__ import annotations

from pathlib import Path

import itertools
import threading
import time

import can
import pytest

from drivers.can import codec
from drivers.can.protocol import SYNC_ID, Command, DriveState, arbitration_id
from drivers.can.simdrive import DriveThread, SimulatedDrive, serve
from stack.config import load_config
from stack.errors import BusError
from stack.servoio import FaultCode

ROOT = Path(__file__).resolve().parents[1]
CFG = load_config(ROOT / "configs/paper_simulation.yaml")
ROBOT = CFG["robot"]
_channels = itertools.count()


class Controller:
    """A bare controller speaking the protocol frame by frame (no CanServoIO)."""

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel, ignore_config=True)
        self.tick = 0

    def send(self, command: Command, node: int, **signals: int) -> None:
        frame_id, data = codec.encode(command, node, **signals)
        self.bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))

    def sync(self) -> None:
        self.tick += 1
        self.send(Command.SYNC, 0, Tick=self.tick % 65536)

    def received(self) -> list[tuple[Command, int, dict]]:
        out = []
        while (msg := self.bus.recv(0.0)) is not None:
            out.append(codec.decode(msg.arbitration_id, msg.data))
        return out


@pytest.fixture
def rig():
    channel = f"test-can-simdrive-{next(_channels)}"
    drive_bus = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    controller = Controller(channel)
    made: list[SimulatedDrive] = []

    def make(**kwargs) -> SimulatedDrive:
        drive = SimulatedDrive(ROBOT, drive_bus, [1, 2], **kwargs)
        made.append(drive)
        return drive

    yield make, controller
    controller.bus.shutdown()
    drive_bus.shutdown()


def test_controller_silent_in_simulated_time_zeroes_output_and_latches(rig) -> None:
    make, ctl = rig
    drive = make(watchdog_s=0.02)
    drive.start()
    for node in (1, 2):
        ctl.send(Command.ENABLE, node)
    drive.service()
    for _ in range(10):                       # a live controller: commands before every SYNC
        ctl.send(Command.COMMAND, 1, DacCounts=400)
        ctl.send(Command.COMMAND, 2, DacCounts=-300)
        ctl.sync()
        drive.service()
    assert drive.applied_volts[0] > 1.0 and drive.state == [DriveState.ENABLED] * 2
    held = 0
    while drive.state[0] is DriveState.ENABLED:  # commands stop, SYNCs go on
        ctl.sync()
        drive.service()
        held += 1 if drive.applied_volts[0] != 0.0 else 0
        assert held <= 20
    assert held + 1 == 20        # with the period it was sent in, the last command was held for 20 ms
    assert drive.applied_volts.tolist() == [0.0, 0.0]
    assert drive.fault == [FaultCode.WATCHDOG] * 2
    heartbeats = [f for c, n, f in ctl.received() if c is Command.HEARTBEAT and f["State"] == DriveState.FAULT]
    assert heartbeats and heartbeats[-1]["FaultCode"] == FaultCode.WATCHDOG
    # latched: commands and ENABLE do nothing until CLEAR_FAULT
    ctl.send(Command.ENABLE, 1)
    ctl.send(Command.COMMAND, 1, DacCounts=400)
    ctl.sync()
    drive.service()
    assert drive.state[0] is DriveState.FAULT and drive.applied_volts[0] == 0.0
    ctl.send(Command.CLEAR_FAULT, 1)
    ctl.send(Command.ENABLE, 1)
    ctl.send(Command.COMMAND, 1, DacCounts=400)
    ctl.sync()
    drive.service()
    assert drive.state[0] is DriveState.ENABLED and drive.applied_volts[0] > 1.0
    assert drive.state[1] is DriveState.FAULT


def test_controller_silent_on_the_wall_clock_trips_the_threaded_drive(rig) -> None:
    make, ctl = rig
    drive = make(watchdog_s=0.03, wall_clock=True)
    runner = DriveThread(drive)
    runner.start()
    try:
        for node in (1, 2):
            ctl.send(Command.ENABLE, node)
        for _ in range(5):
            ctl.send(Command.COMMAND, 1, DacCounts=600)
            ctl.send(Command.COMMAND, 2, DacCounts=600)
            ctl.sync()
        give_up = time.monotonic() + 5.0      # the controller dies: no more frames at all
        while drive.state != [DriveState.FAULT] * 2 and time.monotonic() < give_up:
            time.sleep(0.005)
    finally:
        runner.stop()
    assert drive.state == [DriveState.FAULT] * 2 and drive.fault == [FaultCode.WATCHDOG] * 2
    assert drive.command_counts == [0, 0] and drive.applied_volts.tolist() == [0.0, 0.0]


def test_estop_latches_and_enable_is_refused_until_cleared(rig) -> None:
    make, ctl = rig
    drive = make()
    drive.start()
    ctl.send(Command.ENABLE, 1)
    ctl.send(Command.ENABLE, 2)
    ctl.send(Command.ESTOP, 0)                 # broadcast e-stop
    ctl.send(Command.ENABLE, 1)
    drive.service()
    assert drive.state == [DriveState.FAULT] * 2 and drive.fault == [FaultCode.ESTOP] * 2
    ctl.send(Command.CLEAR_FAULT, 2)
    drive.service()
    assert drive.state == [DriveState.FAULT, DriveState.DISABLED]


def test_out_of_range_command_latches_over_voltage(rig) -> None:
    make, ctl = rig
    drive = make()
    drive.start()
    ctl.send(Command.ENABLE, 1)
    ctl.send(Command.COMMAND, 1, DacCounts=5000)     # a 12-bit D/A ends at 2047
    drive.service()
    assert drive.state[0] is DriveState.FAULT and drive.fault[0] is FaultCode.OVER_VOLTAGE


def test_watchdog_is_read_and_set_but_not_while_enabled(rig) -> None:
    make, ctl = rig
    drive = make(watchdog_s=0.1)
    drive.start()
    ctl.send(Command.GET_WATCHDOG, 1)
    ctl.send(Command.SET_WATCHDOG, 2, WatchdogMs=25)
    ctl.send(Command.ENABLE, 2)
    ctl.send(Command.SET_WATCHDOG, 2, WatchdogMs=0)  # refused while enabled
    drive.service()
    replies = [(n, f["WatchdogMs"]) for c, n, f in ctl.received() if c is Command.WATCHDOG]
    assert replies == [(1, 100), (2, 25), (2, 25)]


def test_sync_steps_one_period_makes_up_lost_syncs_and_resyncs_on_a_jump(rig) -> None:
    make, ctl = rig
    drive = make()
    drive.start()
    ctl.send(Command.SYNC, 0, Tick=0)                 # start of a cycle: sample only
    drive.service()
    assert drive.plant.ticks == 0
    for tick in (1, 2, 5):                            # 3 and 4 lost: made up
        ctl.send(Command.SYNC, 0, Tick=tick)
        drive.service()
    assert drive.plant.ticks == 5
    ctl.send(Command.SYNC, 0, Tick=3000)              # a new controller session
    drive.service()
    assert drive.plant.ticks == 5 and drive.counters["resyncs"] == 1
    echoes = [f["Tick"] for c, n, f in ctl.received() if c is Command.FEEDBACK and n == 1]
    assert echoes == [0, 1, 2, 5, 3000]


def test_garbage_to_the_drive_is_counted_and_ignored(rig) -> None:
    make, ctl = rig
    drive = make()
    drive.start()
    for msg in (can.Message(arbitration_id=SYNC_ID, data=b"\x01", is_extended_id=False),
                can.Message(arbitration_id=arbitration_id(1, Command.COMMAND), data=b"", is_extended_id=False),
                can.Message(arbitration_id=0x1F, data=b"", is_extended_id=False),
                can.Message(arbitration_id=0x123456, data=b"", is_extended_id=True)):
        ctl.bus.send(msg)
    drive.service()
    assert drive.counters["frames_malformed"] == 2 and drive.counters["frames_unknown"] == 2


def test_serve_runs_standalone_until_stopped() -> None:
    channel = f"test-can-serve-{next(_channels)}"
    ctl = Controller(channel)
    stop = threading.Event()
    result: list[int] = []
    thread = threading.Thread(target=lambda: result.append(serve(CFG, "virtual", channel, None, stop=stop)))
    thread.start()
    try:
        give_up = time.monotonic() + 5.0
        beats: set[int] = set()
        while len(beats) < 2 and time.monotonic() < give_up:
            beats |= {n for c, n, f in ctl.received() if c is Command.HEARTBEAT}
            time.sleep(0.01)
        assert beats == {1, 2}
        ctl.send(Command.SYNC, 0, Tick=0)
        ctl.sync()
        feedback: list[int] = []
        while len(feedback) < 4 and time.monotonic() < give_up:
            feedback += [f["Tick"] for c, n, f in ctl.received() if c is Command.FEEDBACK]
            time.sleep(0.005)
        assert sorted(feedback) == [0, 0, 1, 1]
    finally:
        stop.set()
        thread.join(5.0)
        ctl.bus.shutdown()
    assert result == [0]


def test_serve_on_a_missing_interface_is_a_bus_error() -> None:
    with pytest.raises(BusError):
        serve(CFG, "socketcan", "vcan-does-not-exist", None, stop=threading.Event())
