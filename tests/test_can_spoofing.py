"""Hostile and confused senders on the bus (issue 9): every scenario ends in a fault that names it
within 2 ticks, or is clipped by the drive with no joint past its limit and no voltage above it.

All over python-can's ``virtual`` bus with the simulated drive in process (lockstep); the rogue is a
second python-can bus object on the same channel, so the controller hears it as it would on a wire.
"""
from __future__ import annotations

import copy
import itertools
import threading
import time
from pathlib import Path

import can
import numpy as np
import pytest

from drivers.can import codec, create
from drivers.can.protocol import ESTOP_ALL_ID, SYNC_ID, Cause, Command, DriveState, arbitration_id
from stack.config import load_config
from stack.errors import DriveError
from stack.servoio import FaultCode, FaultLatched

ROOT = Path(__file__).resolve().parents[1]
ROBOT = load_config(ROOT / "configs/adeptone_xl.yaml")["robot"]
_channels = itertools.count()
DETECT_TICKS = 2


@pytest.fixture
def channel() -> str:
    return f"test-can-spoof-{next(_channels)}"


@pytest.fixture
def rogue(channel: str):
    bus = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    yield bus
    bus.shutdown()


def send(bus: can.BusABC, command: Command, node: int, **signals: int) -> None:
    frame_id, data = codec.encode(command, node, **signals)
    bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))


def run(io, ticks: int, volts=(0.5, -0.5), inject=None, at: int = 50) -> tuple[int | None, object]:
    """Tick ``io``; ``inject(k)`` from tick ``at`` on.  Returns (ticks from the injection to the
    first fault, that fault); (None, None) if no fault."""
    u = np.asarray(volts, dtype=float)
    for k in range(ticks):
        if inject is not None and k >= at:
            inject(k)
        fb = io.read()
        if fb.fault is not None:
            assert k >= at, f"fault before the injection at tick {k}: {fb.fault}"
            print(f"\n  detected {k - at} ticks after the injection: {fb.fault}")
            return k - at, fb.fault
        io.write(u)
    return None, None


def test_a_second_sender_winning_the_feedback_race_is_a_protocol_fault(channel: str, rogue) -> None:
    io = create(ROBOT, channel=channel, seed=2)
    fake = codec.FEEDBACK_RAW.pack(50_000, 0, 2)            # joint 1 said to be at +69 deg, ENABLED

    def spoof(tick: int) -> None:                           # sniffs SYNC, answers before the drive
        if armed:
            data = bytearray(fake)
            data[4:6] = tick.to_bytes(2, "little")
            rogue.send(can.Message(arbitration_id=arbitration_id(1, Command.FEEDBACK), data=bytes(data),
                                   is_extended_id=False))

    armed = False
    with io:
        io.enable()
        io.drive.before_feedback = spoof

        def arm(k: int) -> None:
            nonlocal armed
            armed = True

        ticks, fault = run(io, 200, inject=arm)
        stats = io.stats()
    assert fault is not None and fault.code is FaultCode.PROTOCOL and "second FEEDBACK" in fault.detail
    assert ticks <= DETECT_TICKS and stats["frames_duplicate"] >= 1


def test_a_spoofed_command_above_the_limit_is_clipped_by_the_drive_and_detected(channel: str, rogue) -> None:
    robot = copy.deepcopy(ROBOT)
    robot["volt_limit_V"] = [6.0, 6.0]
    io = create(robot, channel=channel)
    worst = [0.0]
    with io:
        io.enable()
        real_send = io.bus.send
        owner = io.owner                                    # sniffed from the controller's COMMANDs

        def send_with_rogue(msg: can.Message, timeout: float | None = None) -> None:
            if msg.arbitration_id == SYNC_ID and armed[0]:  # the rogue's COMMAND lands just before SYNC
                send(rogue, Command.COMMAND, 1, DacCounts=2047, Owner=owner)      # 9.995 V
            real_send(msg, timeout)
            if io.drive is not None:
                worst[0] = max(worst[0], float(np.max(np.abs(io.drive.applied_volts))))

        armed = [False]
        io.bus.send = send_with_rogue
        ticks, fault = run(io, 200, inject=lambda k: armed.__setitem__(0, True))
        drive_counters = dict(io.drive.counters)
    assert fault is not None and fault.code in (FaultCode.PROTOCOL, FaultCode.OVER_VOLTAGE), fault
    assert "COMMAND" in fault.detail and ticks <= DETECT_TICKS
    assert drive_counters["commands_clipped"] >= 1
    lsb = 20.0 / 4096
    assert worst[0] <= 6.0 + lsb / 2                        # never more than the drive's own limit


@pytest.mark.parametrize("sniffed_owner", [False, True])
def test_a_spoofed_disable_is_a_fault_within_two_ticks(channel: str, rogue, sniffed_owner: bool) -> None:
    io = create(ROBOT, channel=channel, owner_token=7)
    with io:
        io.enable()
        token = 7 if sniffed_owner else 99
        ticks, fault = run(io, 200, inject=lambda k: send(rogue, Command.DISABLE, 1, Owner=token) if k == 50 else None)
    assert fault is not None and fault.code is FaultCode.PROTOCOL and ticks <= DETECT_TICKS, fault
    assert "DISABLE" in fault.detail


def test_a_drive_that_falls_out_of_enabled_on_its_own_is_a_fault_within_two_ticks(channel: str) -> None:
    io = create(ROBOT, channel=channel)
    with io:
        io.enable()

        def drop_out(k: int) -> None:
            if k == 50:
                io.drive.state[1] = DriveState.DISABLED     # the drive's word: DISABLED in its FEEDBACK
        ticks, fault = run(io, 200, inject=drop_out)
    assert fault is not None and fault.code is FaultCode.PROTOCOL and fault.joint == 1
    assert "reports DISABLED" in fault.detail and ticks <= DETECT_TICKS


def test_a_watchdog_frame_queued_before_enable_is_not_taken_as_the_read_back(channel: str, rogue) -> None:
    io = create(ROBOT, channel=channel, drive_watchdog_s=0.0, watchdog_s=None)
    with io:
        for node in (1, 2):
            for seq in range(256):                          # every sequence number, queued before
                send(rogue, Command.WATCHDOG, node, WatchdogMs=50, Seq=seq, Result=0)
        with pytest.raises(DriveError, match="watchdog off"):
            io.enable()
        assert io.stats()["frames_stale_reply"] >= 512
        assert io.drive.state == [DriveState.DISABLED] * 2


@pytest.mark.parametrize("node, length", [(0, 8), (1, 3)])
def test_a_wrong_length_estop_stops_the_drive_and_the_run(channel: str, rogue, node: int, length: int) -> None:
    io = create(ROBOT, channel=channel)
    with io:
        io.enable()

        def estop(k: int) -> None:
            if k == 50:
                rogue.send(can.Message(arbitration_id=arbitration_id(node, Command.ESTOP), data=bytes(length),
                                       is_extended_id=False))
        ticks, fault = run(io, 200, inject=estop)
        assert FaultCode.ESTOP in io.drive.fault
    assert fault is not None and fault.code is FaultCode.ESTOP and ticks <= DETECT_TICKS


def test_an_out_of_range_set_watchdog_while_running_is_refused_and_a_fault(channel: str, rogue) -> None:
    io = create(ROBOT, channel=channel, watchdog_s=0.05)
    with io:
        io.enable()
        ticks, fault = run(io, 200, inject=lambda k: send(rogue, Command.SET_WATCHDOG, 2, WatchdogMs=38967, Seq=0)
                           if k == 50 else None)
        assert io.drive.watchdog_ms == [50, 50]
    assert fault is not None and fault.code is FaultCode.PROTOCOL and ticks <= DETECT_TICKS


def test_a_second_controllers_start_up_frames_are_refused_and_a_fault(channel: str, rogue) -> None:
    """An outside controller's start-up as docs/protocol.md gives it: SYNC 0, DISABLE, ENABLE."""
    io = create(ROBOT, channel=channel, owner_token=5)

    def start_up(k: int) -> None:
        if k == 50:
            send(rogue, Command.SYNC, 0, Tick=0)
            for node in (1, 2):
                send(rogue, Command.DISABLE, node, Owner=9)
                send(rogue, Command.ENABLE, node, Owner=9)
    with io:
        io.enable()
        ticks, fault = run(io, 200, inject=start_up)
        owners = list(io.drive.owner)
    assert fault is not None and fault.code is FaultCode.PROTOCOL and ticks <= DETECT_TICKS, fault
    assert 9 not in owners                                  # the drive never went to the second controller


def test_a_second_servostack_controller_refuses_to_start_on_a_busy_bus(channel: str) -> None:
    first = create(ROBOT, channel=channel, realtime=True, feedback_timeout_s=0.5, owner_token=3)
    second = create(ROBOT, channel=channel, simulated_drive=False, presence_timeout_s=2.0, owner_token=4)
    stop = threading.Event()
    faults: list = []

    def loop() -> None:
        while not stop.is_set():
            fb = first.read()
            if fb.fault is not None:
                faults.append(fb.fault)
                return
            first.write(np.zeros(2))
            time.sleep(0.001)
    with first:
        first.enable()
        thread = threading.Thread(target=loop)
        thread.start()
        try:
            with pytest.raises(DriveError, match="another controller is on the bus"):
                second.open()
        finally:
            stop.set()
            thread.join(5.0)
            second.close()
        assert first.drive.owner == [3, 3]
    assert faults == []                                     # the second one kept off: nothing disturbed


def test_a_rogue_sync_and_command_source_is_detected_by_controller_and_drive(channel: str, rogue) -> None:
    io = create(ROBOT, channel=channel, owner_token=11)
    rng = np.random.default_rng(0)

    def rogue_tick(k: int) -> None:                          # 1 kHz: a SYNC and COMMAND(0) every tick
        send(rogue, Command.SYNC, 0, Tick=int(rng.integers(0, 65536)))
        for node in (1, 2):
            send(rogue, Command.COMMAND, node, DacCounts=0, Owner=11)
    with io:
        io.enable()
        ticks, fault = run(io, 200, inject=rogue_tick)
        drive_counters = dict(io.drive.counters)
        drive_fault = list(io.drive.fault)
    assert fault is not None and fault.code is FaultCode.PROTOCOL and ticks <= DETECT_TICKS
    assert "SYNC" in fault.detail or "COMMAND" in fault.detail
    assert drive_counters["syncs_out_of_sequence"] >= 1 and drive_fault == [FaultCode.PROTOCOL] * 2


def test_enable_never_clears_a_drive_fault_only_reset_fault_does(channel: str, rogue) -> None:
    spy = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    try:
        io = create(ROBOT, channel=channel)
        with io:
            rogue.send(can.Message(arbitration_id=ESTOP_ALL_ID, data=b"", is_extended_id=False))
            io.drive.service()
            with pytest.raises(FaultLatched, match="reset_fault"):
                io.enable()
            with pytest.raises(FaultLatched):                # still latched: a second try changes nothing
                io.enable()
            assert io.drive.fault == [FaultCode.ESTOP] * 2
            frames = []
            while (msg := spy.recv(0.0)) is not None:
                frames.append(msg.arbitration_id & 0x1F)
            assert Command.CLEAR_FAULT not in frames
            io.reset_fault()
            assert io.drive.state == [DriveState.DISABLED] * 2
            io.enable()
            assert io.drive.state == [DriveState.ENABLED] * 2
    finally:
        spy.shutdown()


def test_a_drive_whose_scaling_differs_from_the_config_is_not_enabled(channel: str) -> None:
    io = create(ROBOT, channel=channel)
    with io:
        io.drive.robot = copy.deepcopy(io.drive.robot)
        io.drive.robot["encoder"]["counts_per_rev"] = [131072, 262144]
        with pytest.raises(DriveError, match=r"counts per revolution 131072.*robot\.encoder\.counts_per_rev"):
            io.enable()
        io.drive.robot["encoder"]["counts_per_rev"] = [262144, 262144]
        io.drive.period_s = 0.002
        with pytest.raises(DriveError, match=r"period 2000us.*robot\.period_s"):
            io.enable()


def test_a_plausible_command_with_a_sniffed_owner_token_is_caught_by_the_controller(channel: str, rogue) -> None:
    """In range and from the right token, the drive would take it: only the controller, which hears a
    COMMAND to its node that it did not send, can tell."""
    io = create(ROBOT, channel=channel, owner_token=21)
    with io:
        io.enable()
        ticks, fault = run(io, 200, inject=lambda k: send(rogue, Command.COMMAND, 2, DacCounts=100, Owner=21)
                           if k == 50 else None)
        assert io.drive.counters["frames_refused"] == 0 and io.drive.counters["commands_clipped"] == 0
    assert fault is not None and fault.code is FaultCode.PROTOCOL and "COMMAND to drive node 2" in fault.detail
    assert ticks <= DETECT_TICKS


def test_a_watchdog_reply_with_the_wrong_sequence_number_is_not_the_read_back(channel: str, rogue) -> None:
    """A second sender answers GET_WATCHDOG before the drive does, with a plausible 50 ms but not the
    request's sequence number: only the drive's own answer (watchdog off) counts."""
    io = create(ROBOT, channel=channel, drive_watchdog_s=0.0, watchdog_s=None)
    with io:
        real_send = io.bus.send

        def send_with_rogue(msg: can.Message, timeout: float | None = None) -> None:
            real_send(msg, timeout)
            if msg.arbitration_id & 0x1F == Command.GET_WATCHDOG:          # the rogue answers first
                send(rogue, Command.WATCHDOG, msg.arbitration_id >> 5, WatchdogMs=50,
                     Seq=(msg.data[0] + 1) & 0xFF, Result=0)
        io.bus.send = send_with_rogue
        with pytest.raises(DriveError, match="has its command watchdog off"):
            io.enable()
        assert io.stats()["frames_stale_reply"] >= 2
        assert io.drive.state == [DriveState.DISABLED] * 2


def test_a_single_foreign_sync_is_named_by_the_controller_itself(channel: str, rogue) -> None:
    """A SYNC with the next tick number looks valid to the drive (it steps once more and trips only
    at the controller's own next SYNC): the controller must name the second SYNC source itself."""
    io = create(ROBOT, channel=channel)
    with io:
        io.enable()
        ticks, fault = run(io, 200, inject=lambda k: send(rogue, Command.SYNC, 0, Tick=(io._tick + 1) % 65536)
                           if k == 50 else None)
    assert fault is not None and fault.code is FaultCode.PROTOCOL and ticks <= 1, fault
    assert "second SYNC source" in fault.detail


def test_a_late_disable_answer_is_not_taken_as_the_answer_to_enable(channel: str, rogue) -> None:
    """A DISABLE answer (cause DISABLE, this controller's token) that arrives while ENABLE is awaited
    (late from a previous shut-down, or replayed) answers a different request: it is not taken."""
    io = create(ROBOT, channel=channel, owner_token=13)
    with io:
        real_send = io.bus.send

        def send_with_rogue(msg: can.Message, timeout: float | None = None) -> None:
            if msg.arbitration_id & 0x1F == Command.ENABLE:                 # lands before the drive's answer
                send(rogue, Command.HEARTBEAT, msg.arbitration_id >> 5, State=int(DriveState.DISABLED),
                     FaultCode=0, WatchdogMs=50, Cause=int(Cause.DISABLE), Owner=13)
            real_send(msg, timeout)
        io.bus.send = send_with_rogue
        io.enable()
        assert io.drive.state == [DriveState.ENABLED] * 2
        ticks, fault = run(io, 20)
    assert fault is None


def test_lost_commands_are_counted_and_three_in_a_row_are_a_bus_fault(channel: str) -> None:
    """The drive's CommandFresh bit says whether this tick's COMMAND arrived: every other one lost is
    counted (the drive holds the previous voltage one tick), ``missed_ticks_fault`` in a row - the
    drive holding an old voltage that long - stops the run before its own watchdog would."""
    for every, expect_fault in ((2, False), (20, True)):
        io = create(ROBOT, channel=f"{channel}-{every}")
        with io:
            io.enable()
            real_send = io.bus.send
            sent = itertools.count()

            def lossy(msg: can.Message, timeout: float | None = None) -> None:
                is_command = msg.arbitration_id & 0x1F == Command.COMMAND and msg.arbitration_id >> 5 == 1
                if is_command and io._tick >= 50 and next(sent) % every:
                    return                                          # lost on the wire
                real_send(msg, timeout)
            io.bus.send = lossy
            ticks, fault = run(io, 200)
            lost = io.stats()["commands_lost"]
        if expect_fault:
            assert fault is not None and fault.code is FaultCode.BUS and fault.joint == 0, fault
            assert "no COMMAND for 3 ticks" in fault.detail and lost == 3
        else:
            assert fault is None and 70 <= lost <= 76, (fault, lost)     # about half of 150 ticks


def test_feedback_with_the_fault_bit_set_is_a_fault_even_in_state_enabled(channel: str, rogue) -> None:
    io = create(ROBOT, channel=channel)
    with io:
        io.enable()
        io.drive.before_feedback = None
        real = io.drive._send

        def fault_bit(msg: can.Message) -> None:
            if msg.arbitration_id == arbitration_id(1, Command.FEEDBACK) and io.drive.plant.ticks >= 50:
                msg.data[6] |= 0x08                                    # Fault, state still ENABLED
            real(msg)
        io.drive._send = fault_bit
        ticks, fault = run(io, 100)
    assert fault is not None and fault.joint == 0 and ticks <= DETECT_TICKS, fault


def test_a_refused_get_watchdog_is_a_drive_error_that_names_it(channel: str, rogue) -> None:
    """watchdog_s null: the drive's watchdog is read (GET_WATCHDOG); an answer with Result not OK
    refuses enable with a DriveError naming the request (was a TypeError formatting None)."""
    io = create(ROBOT, channel=channel, watchdog_s=None)
    with io:
        real_send = io.bus.send

        def send_with_rogue(msg: can.Message, timeout: float | None = None) -> None:
            if msg.arbitration_id & 0x1F == Command.GET_WATCHDOG:          # answered first, this Seq
                send(rogue, Command.WATCHDOG, msg.arbitration_id >> 5, WatchdogMs=50, Seq=msg.data[0], Result=2)
            real_send(msg, timeout)
        io.bus.send = send_with_rogue
        with pytest.raises(DriveError, match="refused GET_WATCHDOG"):
            io.enable()


def test_a_backlog_of_foreign_frames_does_not_stall_a_read_far_past_its_deadline(channel: str, rogue) -> None:
    """20,000 frames of another node queued ahead of this tick's FEEDBACK: the read stops at its
    deadline (the joint stale this tick) instead of working through the whole backlog first."""
    io = create(ROBOT, channel=channel)
    with io:
        io.enable()
        run(io, 5)
        io.read()
        for _ in range(20_000):                        # another node's traffic, queued for this bus
            rogue.send(can.Message(arbitration_id=0x503, data=b"\0" * 8, is_extended_id=False))
        io.write(np.zeros(2))                          # this tick's FEEDBACK lands behind them
        fb = io.read()
        left = io.bus.recv(0.0) is not None
    assert left, "the whole backlog was handled in one read"
    assert fb.fresh is not None and not any(fb.fresh), fb.fresh
