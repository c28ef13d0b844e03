"""The simulated drive: watchdog, state machine and standalone serving, over python-can's virtual bus."""
from __future__ import annotations

from pathlib import Path

import itertools
import threading
import time

import can
import numpy as np
import pytest

from drivers.can import codec
from drivers.can.protocol import (ESTOP_ALL_ID, SYNC_ID, Cause, Command, DriveState, WatchdogResult,
                                  arbitration_id)
from drivers.can.simdrive import SimulatedDrive, serve
from drivers.serving import DriveThread
from stack.config import load_config
from stack.errors import BusError
from stack.servoio import FaultCode

ROOT = Path(__file__).resolve().parents[1]
CFG = load_config(ROOT / "configs/paper_simulation.yaml")
ROBOT = CFG["robot"]
OWNER = 17
_channels = itertools.count()


class Controller:
    """A bare controller speaking the protocol frame by frame (no CanServoIO)."""

    def __init__(self, channel: str, owner: int = OWNER) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel, ignore_config=True)
        self.tick = 0
        self.owner = owner

    def send(self, command: Command, node: int, **signals: int) -> None:
        if command in (Command.ENABLE, Command.DISABLE, Command.COMMAND):
            signals.setdefault("Owner", self.owner)
        if command in (Command.SET_WATCHDOG, Command.GET_WATCHDOG, Command.GET_CONFIG):
            signals.setdefault("Seq", 0)
        frame_id, data = codec.encode(command, node, **signals)
        self.bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))

    def raw(self, arbitration: int, data: bytes = b"") -> None:
        self.bus.send(can.Message(arbitration_id=arbitration, data=data, is_extended_id=False))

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
    ctl.send(Command.GET_WATCHDOG, 1, Seq=1)
    ctl.send(Command.SET_WATCHDOG, 2, WatchdogMs=25, Seq=2)
    ctl.send(Command.ENABLE, 2)
    ctl.send(Command.SET_WATCHDOG, 2, WatchdogMs=40, Seq=3)  # refused while enabled
    drive.service()
    replies = [(n, f["WatchdogMs"], f["Seq"], f["Result"]) for c, n, f in ctl.received() if c is Command.WATCHDOG]
    assert replies == [(1, 100, 1, WatchdogResult.OK), (2, 25, 2, WatchdogResult.OK),
                       (2, 25, 3, WatchdogResult.WRONG_STATE)]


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
    ctl.sync()                                        # the malformed COMMAND is reported to node 1
    drive.service()
    status = {n: f["Refused"] for c, n, f in ctl.received() if c is Command.FEEDBACK}
    assert status == {1: 1, 2: 0}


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


# ---------------------------------------------------------------- what the drive enforces on its own

def _enable(ctl: Controller, drive: SimulatedDrive, nodes=(1, 2)) -> None:
    for node in nodes:
        ctl.send(Command.ENABLE, node)
    ctl.send(Command.SYNC, 0, Tick=0)
    drive.service()


def _robot(**changes) -> dict:
    robot = {**ROBOT, **changes}
    return robot


def test_a_command_above_the_drive_volt_limit_is_clipped_and_reported() -> None:
    channel = f"test-can-simdrive-{next(_channels)}"
    robot = _robot(volt_limit_V=[6.0, 6.0])
    bus = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    drive = SimulatedDrive(robot, bus, [1, 2])
    ctl = Controller(channel)
    try:
        drive.start()
        _enable(ctl, drive)
        ctl.received()
        for _ in range(5):
            ctl.send(Command.COMMAND, 1, DacCounts=2047)       # 9.995 V: a spoofed COMMAND
            ctl.send(Command.COMMAND, 2, DacCounts=-2048)
            ctl.sync()
            drive.service()
            assert max(abs(drive.applied_volts)) <= 6.0 + drive.dac.lsb / 2
        feedback = [f for c, n, f in ctl.received() if c is Command.FEEDBACK]
        assert feedback and all(f["Limited"] == 1 for f in feedback)
        assert drive.counters["commands_clipped"] == 10
        assert drive.state == [DriveState.ENABLED] * 2          # clipped, not tripped
    finally:
        ctl.bus.shutdown()
        bus.shutdown()


@pytest.mark.parametrize("volts", [10.0, -10.0])
def test_a_fooled_host_cannot_push_a_joint_past_the_drive_limits(rig, volts: float) -> None:
    """A host believing spoofed feedback drives full voltage for 3 s: the drive's own encoder and its
    braking envelope stop every joint inside its limits (quick stop, then FAULT POSITION_LIMIT or
    VELOCITY_LIMIT), and no output ever exceeds the drive's voltage limit."""
    make, ctl = rig
    drive = make(initial_deg=[100.0, -100.0] if volts > 0 else [-100.0, 100.0])
    drive.start()
    _enable(ctl, drive)
    counts = drive.dac.hi_count if volts > 0 else -drive.dac.hi_count      # full scale, both signs in range
    lo = np.radians(np.asarray(ROBOT["kinematics"]["joint_limits_deg"], dtype=float))
    worst = 0.0
    for _ in range(3000):
        ctl.send(Command.COMMAND, 1, DacCounts=counts)
        ctl.send(Command.COMMAND, 2, DacCounts=-counts)
        ctl.sync()
        drive.service()
        theta = drive.plant.theta
        assert np.all(theta >= lo[:, 0]) and np.all(theta <= lo[:, 1]), np.degrees(theta)
        worst = max(worst, float(np.max(np.abs(drive.applied_volts))))
        ctl.received()
    assert worst <= 10.0 + 1e-9
    assert set(drive.fault) <= {FaultCode.POSITION_LIMIT, FaultCode.VELOCITY_LIMIT}
    assert drive.state == [DriveState.FAULT] * 2 and drive.counters["quick_stops"] == 2
    assert np.all(np.abs(drive.plant.velocity) < 0.05)        # standing still after the quick stop


def test_enable_is_refused_with_the_watchdog_off_and_answered_as_such(rig) -> None:
    make, ctl = rig
    drive = make(watchdog_s=0.0)
    drive.start()
    ctl.received()
    ctl.send(Command.ENABLE, 1)
    drive.service()
    assert drive.state[0] is DriveState.DISABLED
    (beat,) = [f for c, n, f in ctl.received() if c is Command.HEARTBEAT]
    assert beat["Cause"] == Cause.ENABLE_REFUSED and beat["WatchdogMs"] == 0 and beat["Owner"] == OWNER


@pytest.mark.parametrize("ms", [0, 1, 4, 2001, 38967, 65535])
def test_out_of_range_set_watchdog_is_refused(rig, ms: int) -> None:
    make, ctl = rig
    drive = make(watchdog_s=0.1)
    drive.start()
    ctl.received()
    ctl.send(Command.SET_WATCHDOG, 2, WatchdogMs=ms, Seq=9)
    drive.service()
    assert drive.watchdog_ms == [100, 100]
    (reply,) = [f for c, n, f in ctl.received() if c is Command.WATCHDOG]
    assert reply == {"WatchdogMs": 100, "Seq": 9, "Result": WatchdogResult.OUT_OF_RANGE}


def test_set_watchdog_is_refused_in_fault(rig) -> None:
    make, ctl = rig
    drive = make(watchdog_s=0.1)
    drive.start()
    ctl.send(Command.ESTOP, 2)
    ctl.send(Command.SET_WATCHDOG, 2, WatchdogMs=2000, Seq=4)
    drive.service()
    reply = [f for c, n, f in ctl.received() if c is Command.WATCHDOG]
    assert reply == [{"WatchdogMs": 100, "Seq": 4, "Result": WatchdogResult.WRONG_STATE}]


@pytest.mark.parametrize("node, length", [(0, 8), (0, 1), (1, 8), (2, 3), (1, 0)])
def test_any_frame_on_an_estop_identifier_stops_the_drive(rig, node: int, length: int) -> None:
    make, ctl = rig
    drive = make()
    drive.start()
    _enable(ctl, drive)
    ctl.raw(arbitration_id(node, Command.ESTOP), bytes(range(length)))
    drive.service()
    stopped = [0, 1] if node == 0 else [node - 1]
    for joint in range(2):
        expected = DriveState.FAULT if joint in stopped else DriveState.ENABLED
        assert drive.state[joint] is expected
    assert all(drive.fault[j] is FaultCode.ESTOP for j in stopped)


def test_an_estop_latches_estop_over_an_older_fault(rig) -> None:
    make, ctl = rig
    drive = make()
    drive.start()
    _enable(ctl, drive, nodes=(1,))
    ctl.send(Command.COMMAND, 1, DacCounts=5000)           # beyond the 12-bit converter: OVER_VOLTAGE
    drive.service()
    assert drive.fault[0] is FaultCode.OVER_VOLTAGE
    ctl.raw(ESTOP_ALL_ID, bytes(8))
    drive.service()
    assert drive.fault == [FaultCode.ESTOP, FaultCode.ESTOP]
    trips = [f for c, n, f in ctl.received() if c is Command.HEARTBEAT and f["Cause"] == Cause.TRIP]
    assert [t["FaultCode"] for t in trips][-2:] == [FaultCode.ESTOP, FaultCode.ESTOP]


def test_a_second_controller_can_neither_command_disable_nor_enable_an_owned_drive(rig) -> None:
    make, ctl = rig
    drive = make()
    drive.start()
    _enable(ctl, drive)
    ctl.send(Command.COMMAND, 1, DacCounts=300)
    ctl.send(Command.COMMAND, 2, DacCounts=300)
    ctl.sync()
    drive.service()
    ctl.received()
    # the second controller shares the first one's bus object here: its frames carry its own token
    second = Controller.__new__(Controller)
    second.bus, second.tick, second.owner = ctl.bus, 0, 99
    second.send(Command.DISABLE, 1)                         # its start-up: DISABLE, then ENABLE
    second.send(Command.ENABLE, 1)
    second.send(Command.COMMAND, 2, DacCounts=-2000)
    ctl.send(Command.COMMAND, 1, DacCounts=300)
    ctl.send(Command.COMMAND, 2, DacCounts=300)
    ctl.sync()
    drive.service()
    assert drive.state == [DriveState.ENABLED] * 2 and drive.owner == [OWNER, OWNER]
    assert drive.command_counts == [300, 300] and drive.counters["frames_refused"] == 3
    frames = ctl.received()
    causes = [f["Cause"] for c, n, f in frames if c is Command.HEARTBEAT]
    assert causes == [Cause.DISABLE_REFUSED, Cause.ENABLE_REFUSED]
    assert {n: f["Refused"] for c, n, f in frames if c is Command.FEEDBACK} == {1: 1, 2: 1}


def test_a_sync_out_of_sequence_while_enabled_trips_the_drive(rig) -> None:
    make, ctl = rig
    drive = make()
    drive.start()
    _enable(ctl, drive)
    for _ in range(3):
        ctl.sync()
        drive.service()
    ctl.send(Command.SYNC, 0, Tick=0)                      # a rogue source's SYNC 0
    drive.service()
    assert drive.state == [DriveState.FAULT] * 2 and drive.fault == [FaultCode.PROTOCOL] * 2
    assert drive.counters["syncs_out_of_sequence"] == 1


def test_heartbeats_say_why_they_were_sent(rig) -> None:
    make, ctl = rig
    drive = make()
    drive.start()
    ctl.send(Command.ENABLE, 1)
    ctl.send(Command.SYNC, 0, Tick=0)
    for _ in range(100):
        ctl.sync()
    ctl.send(Command.DISABLE, 1)
    drive.service()
    beats = [(n, f["Cause"], f["State"]) for c, n, f in ctl.received() if c is Command.HEARTBEAT]
    assert beats == [(1, Cause.BOOT, DriveState.DISABLED), (2, Cause.BOOT, DriveState.DISABLED),
                     (1, Cause.ENABLE, DriveState.ENABLED),
                     (1, Cause.PERIODIC, DriveState.ENABLED), (2, Cause.PERIODIC, DriveState.DISABLED),
                     (1, Cause.DISABLE, DriveState.DISABLED)]


def test_get_config_reports_period_and_scaling(rig) -> None:
    make, ctl = rig
    drive = make()
    drive.start()
    ctl.send(Command.GET_CONFIG, 2, Seq=77)
    drive.service()
    replies = {c: f for c, n, f in ctl.received() if n == 2 and c in (Command.CONFIG, Command.DAC_CONFIG)}
    assert replies[Command.CONFIG] == {"PeriodUs": 1000, "CountsPerRev": 262144, "CounterBits": 32, "Seq": 77}
    assert replies[Command.DAC_CONFIG] == {"DacLoMv": -10000, "DacHiMv": 10000, "VoltLimitMv": 10000,
                                           "DacBits": 12, "Seq": 77}
