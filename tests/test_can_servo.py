"""CanServoIO over python-can's virtual bus with the simulated drive in process (lockstep)."""
from __future__ import annotations

from pathlib import Path

import itertools
import subprocess
import sys

import can
import cantools
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from drivers.can import create
from drivers.can.protocol import SYNC_ID, Command, arbitration_id, dbc_path
from drivers.sim import create as create_sim
from stack.config import load_config
from stack.errors import BusError, ConfigError, DriveError
from stack.servoio import FaultCode

ROOT = Path(__file__).resolve().parents[1]
ROBOT = load_config(ROOT / "configs/adeptone_xl.yaml")["robot"]
_channels = itertools.count()


@pytest.fixture
def channel() -> str:
    return f"test-can-servo-{next(_channels)}"


def _volts(seed: int, ticks: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-12.0, 12.0, size=(ticks, 2))   # beyond the D/A range too


def _run_pair(io, sim, volts: np.ndarray, inject=None) -> None:
    """Drive both backends with the same voltages; counts and time must agree at every tick."""
    for k, u in enumerate(volts):
        if inject is not None:
            inject(k)
        a, b = io.read(), sim.read()
        assert a.fault is None, f"tick {k}: {a.fault}"
        assert a.time_s == b.time_s
        assert np.array_equal(a.counts, b.counts), f"tick {k}: {a.counts} != {b.counts}"
        io.write(u)
        sim.write(u)


def test_counts_identical_to_the_in_process_simulation(channel: str) -> None:
    plant = dict(seed=3, noise_counts=0.7, initial_deg=[5.0, -3.0])
    io = create(ROBOT, channel=channel, **plant)
    sim = create_sim(ROBOT, **plant)
    with io, sim:
        io.enable()
        sim.enable()
        _run_pair(io, sim, _volts(11, 1500))
        io.disable()             # disabled: both hold 0 V and keep stepping
        sim.disable()
        _run_pair(io, sim, _volts(12, 50))
        io.enable()
        sim.enable()
        _run_pair(io, sim, _volts(13, 300))
        stats = io.stats()
    assert stats["frames_lost"] == stats["frames_late"] == stats["frames_malformed"] == 0
    # commands go only to enabled drives: 3 frames a tick enabled, the SYNC alone while disabled
    assert stats["frames_sent"] > 3 * 1800 + 50 and stats["heartbeats"] > 0


def test_drive_silent_reports_drive_timeout_within_three_ticks(channel: str) -> None:
    io = create(ROBOT, channel=channel, feedback_timeout_s=0.001)
    with io:
        io.enable()
        for _ in range(20):
            assert io.read().fault is None
            io.write(np.array([1.0, -1.0]))
        assert io.read().fault is None
        io.drive.mute = True                       # from the next SYNC on, no answer
        for silent_ticks in range(1, 5):
            io.write(np.array([1.0, -1.0]))
            fb = io.read()
            if fb.fault is not None:
                break
            assert not fb.fresh.any()              # stale, counts held: never presented as fresh
        assert fb.fault is not None and fb.fault.code is FaultCode.DRIVE_TIMEOUT
        assert silent_ticks == 3                   # missed_ticks_fault: 1 or 2 stale ticks are tolerated
        assert io.stats()["frames_lost"] == 2 * 3


def test_unknown_malformed_and_reordered_frames_are_counted_and_ignored(channel: str) -> None:
    io = create(ROBOT, channel=channel, seed=1)
    sim = create_sim(ROBOT, seed=1)
    rogue = can.Bus(interface="virtual", channel=channel, ignore_config=True, receive_own_messages=False)
    spy = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    feedback_1 = arbitration_id(1, Command.FEEDBACK)
    seen: dict[int, bytes] = {}                  # tick echo -> the drive's feedback of node 1
    expected = {"frames_unknown": 0, "frames_malformed": 0, "frames_late": 0}

    def send(arbitration: int, data: bytes, extended: bool = False, counter: str | None = None) -> None:
        rogue.send(can.Message(arbitration_id=arbitration, data=data, is_extended_id=extended))
        if counter:
            expected[counter] += 1

    def inject(k: int) -> None:
        while (msg := spy.recv(0.0)) is not None:
            if msg.arbitration_id == feedback_1 and len(msg.data) == 7:
                echo = int.from_bytes(msg.data[4:6], "little")
                if echo <= k + 1:                          # the drive's, not our own injected ones
                    seen.setdefault(echo, bytes(msg.data))
        if k % 7 == 3:
            send(0x555 & ~0x1F | 0x1F, b"\x01", counter="frames_unknown")           # unknown command
            send(0x1ABCDEF, b"\x00" * 8, extended=True, counter="frames_unknown")    # 29-bit id
            send(feedback_1, b"\x00\x01", counter="frames_malformed")                # wrong length
            send(arbitration_id(2, Command.HEARTBEAT), b"\x09\x00\x00\x00", counter="frames_malformed")
        if k % 11 == 5 and len(seen) >= 3:
            newest = max(seen)
            late = bytearray(seen[newest])                 # a tick long gone (beyond the 64 remembered)
            late[4:6] = ((newest - 100) % 65536).to_bytes(2, "little")
            send(feedback_1, bytes(late), counter="frames_late")
        if k % 13 == 6:
            rogue.send(can.Message(arbitration_id=SYNC_ID, is_remote_frame=True, is_extended_id=False))
            expected["frames_unknown"] += 1

    try:
        with io, sim:
            io.enable()
            sim.enable()
            _run_pair(io, sim, _volts(5, 400), inject)
            stats = io.stats()
    finally:
        rogue.shutdown()
        spy.shutdown()
    for key, count in expected.items():
        assert stats[key] == count, key
    assert stats["frames_lost"] == 0 and all(count > 0 for count in expected.values())
    assert stats["frames_duplicate"] == 0


def test_send_failure_is_retried_then_reported_as_bus_fault(channel: str) -> None:
    io = create(ROBOT, channel=channel, send_retries=3, send_backoff_s=0.0)
    with io:
        io.enable()
        real_send = io.bus.send
        failures = iter([True, True])            # two failures, then the send goes through

        def flaky(msg: can.Message, timeout: float | None = None) -> None:
            if next(failures, False):
                raise can.CanOperationError("No buffer space available [Error Code 105]")
            real_send(msg, timeout)

        io.bus.send = flaky
        io.write(np.zeros(2))
        assert io.read().fault is None and io.stats()["send_retries"] == 2

        def dead(msg: can.Message, timeout: float | None = None) -> None:
            raise can.CanOperationError("No buffer space available [Error Code 105]")

        io.bus.send = dead
        io.write(np.zeros(2))
        assert io.stats()["send_retries"] == 2 + 3 * 3      # two commands and the SYNC, 3 retries each
        fb = io.read()
        assert fb.fault is not None and fb.fault.code is FaultCode.BUS
        assert not io.enabled                            # the latched fault disabled the servo at once
        io.disable()                                     # safe even on a dead bus
        io.bus.send = real_send


def test_presence_check_at_open_fails_with_drive_error(channel: str) -> None:
    io = create(ROBOT, channel=channel, simulated_drive=False, presence_timeout_s=0.05)
    with pytest.raises(DriveError, match="no heartbeat from drive nodes 1, 2"):
        io.open()
    io.close()


def test_missing_interface_is_a_bus_error() -> None:
    io = create(ROBOT, interface="socketcan", channel="vcan-does-not-exist")
    with pytest.raises(BusError, match="socketcan"):
        io.open()


def test_enable_refused_when_the_drive_watchdog_is_off(channel: str) -> None:
    io = create(ROBOT, channel=channel, drive_watchdog_s=0.0, watchdog_s=None)
    with io:
        with pytest.raises(DriveError, match="watchdog off"):
            io.enable()
        assert all(state.name == "DISABLED" for state in io.drive.state)


def test_enable_refused_when_the_drive_watchdog_is_too_long(channel: str) -> None:
    io = create(ROBOT, channel=channel, drive_watchdog_s=0.5, watchdog_s=None, watchdog_max_s=0.1)
    with io:
        with pytest.raises(DriveError, match="longer than"):
            io.enable()


def test_enable_sets_and_reads_back_the_requested_watchdog(channel: str) -> None:
    io = create(ROBOT, channel=channel, drive_watchdog_s=0.0, watchdog_s=0.02)
    with io:
        io.enable()
        assert io.drive.watchdog_ms == [20, 20]


def test_options_are_validated_with_key_paths() -> None:
    with pytest.raises(ConfigError, match=r"driver\.options\.node_ids"):
        create(ROBOT, node_ids=[1, 1])
    with pytest.raises(ConfigError, match=r"driver\.options\.watchdog_s"):
        create(ROBOT, watchdog_s=0.5, watchdog_max_s=0.1)
    with pytest.raises(ConfigError, match=r"driver\.options\.log_file"):
        create(ROBOT, log_file="run.txt")
    with pytest.raises(ConfigError, match=r"driver\.options\.bitrat"):
        create(ROBOT, bitrat=500_000)


def test_log_file_decodes_completely_against_the_dbc(channel: str, tmp_path) -> None:
    path = tmp_path / "run.log"
    io = create(ROBOT, channel=channel, log_file=str(path))
    with io:
        io.enable()
        for u in _volts(2, 250):
            io.read()
            io.write(u)
        sent = io.stats()["frames_sent"]
    db = cantools.database.load_file(str(dbc_path()))
    frames = list(can.LogReader(str(path)))
    assert len(frames) >= sent
    names = set()
    for msg in frames:
        assert not msg.is_extended_id
        names.add(db.decode_message(msg.arbitration_id, msg.data, decode_choices=False) is not None
                  and db.get_message_by_frame_id(msg.arbitration_id).name)
    assert {"Sync", "N1_Command", "N2_Feedback", "N1_Heartbeat", "N2_Enable", "N1_Watchdog"} <= names
    # and the cantools command line decodes every line of the candump log
    out = subprocess.run([sys.executable, "-m", "cantools", "decode", "--single-line", str(dbc_path())],
                         input=path.read_text(), capture_output=True, text=True, check=True).stdout
    lines = out.splitlines()
    assert len(lines) == len(frames) and not any("Unknown frame id" in line for line in lines)
    # and python-can's player replays it, every frame
    played = subprocess.run([sys.executable, "-m", "can.player", "-i", "virtual", "-c", f"{channel}-replay",
                             "-v", "--ignore-timestamps", str(path)], capture_output=True, text=True,
                            check=True, timeout=120).stdout
    assert sum(1 for line in played.splitlines() if "ID:" in line) == len(frames)


def test_realtime_mode_with_the_drive_on_its_own_thread_gives_the_same_counts(channel: str) -> None:
    io = create(ROBOT, channel=channel, realtime=True, feedback_timeout_s=1.0, seed=4)
    sim = create_sim(ROBOT, seed=4)
    with io, sim:
        assert io.drive is not None and io.drive.wall_clock      # on its own thread, wall-clock timers
        io.enable()
        sim.enable()
        _run_pair(io, sim, _volts(9, 200))
    assert io.drive is None and io.bus is None      # closed: thread stopped, buses shut down


def test_close_is_idempotent_and_a_reopen_checks_presence_again(channel: str) -> None:
    io = create(ROBOT, channel=channel, presence_timeout_s=0.05)
    io.open()
    io.enable()
    io.close()
    io.close()
    io.disable()                                    # safe after close too
    io.options["simulated_drive"] = False           # nobody answers the second time
    with pytest.raises(DriveError, match="no heartbeat"):
        io.open()
    io.close()


_arbitrary_frames = st.lists(st.tuples(st.integers(0, (1 << 29) - 1), st.binary(max_size=8), st.booleans()),
                             max_size=12)


@pytest.fixture(scope="module")
def live_io():
    name = f"test-can-servo-fuzz-{next(_channels)}"
    io = create(ROBOT, channel=name, feedback_timeout_s=0.0005)
    rogue = can.Bus(interface="virtual", channel=name, ignore_config=True)
    io.open()
    io.enable()
    yield io, rogue
    rogue.shutdown()
    io.close()


@settings(max_examples=150, deadline=None)
@given(frames=_arbitrary_frames)
def test_arbitrary_frames_never_crash_the_controller(live_io, frames) -> None:
    io, rogue = live_io
    before = io.stats()["frames_received"]
    for frame_id, data, extended in frames:
        if not extended:
            frame_id &= 0x7FF
        rogue.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=extended))
    for _ in range(2):            # the rogue frames queue ahead of the next tick's feedback
        fb = io.read()
        io.write(np.zeros(2))
    fb = io.read()
    assert io.stats()["frames_received"] >= before + len(frames)
    assert fb.counts.dtype == np.int64 and fb.time_s > 0.0
