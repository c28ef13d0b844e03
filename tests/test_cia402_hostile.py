"""The CiA 402 path on the user's ground: a host that misbehaves, a second sender on the bus, frames
that cannot be decoded (lockstep, the emulated drive on python-can's virtual bus).

* the drive enforces its own limits whatever the host sends: full voltage from a host with no
  supervisor is stopped (braking envelope, then braking) inside the robot's joint limits;
* a rogue SDO client cannot widen the drive's safety settings while it is enabled;
* a SYNC or an RPDO from another sender, a second TPDO1 for one SYNC (spoofed feedback), and a PDO,
  EMCY or heartbeat too short to decode each stop the run with a PROTOCOL fault that names them.
"""
from __future__ import annotations

import itertools
import struct
from collections.abc import Callable

import numpy as np
import pytest

can = pytest.importorskip("can")
pytest.importorskip("canopen")
from drivers.cia402 import create, objects as ob  # noqa: E402
from stack.config import load_config  # noqa: E402
from stack.runner import build_runner, execute  # noqa: E402
from stack.servoio import FaultCode  # noqa: E402
from tests.conftest import CONFIGS  # noqa: E402

_channels = itertools.count()
AT = 100                       # the tick the rogue acts at


def _io(channel: str, overrides: list[str] = ()) -> tuple[dict, object]:
    cfg = load_config(CONFIGS / "cia402_virtual.yaml",
                      ["output.figures=false", "output.timeseries=false", f"driver.options.channel={channel}",
                       "trials.lead_in_periods=0", *overrides])
    return cfg, create(cfg["robot"], **dict(cfg["driver"]["options"]))


def _run_with_rogue(act: Callable[[can.BusABC, object, int], None]) -> tuple[dict, object]:
    """Trial 0 of the paper case with ``act(rogue_bus, io, tick)`` called after each of the master's
    SYNCs (so what it sends is in the bus before the drive's next answers are read)."""
    channel = f"test-cia402-hostile-{next(_channels)}"
    cfg, io = _io(channel)
    rogue = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    real_send_sync = io._send_sync

    def send_sync() -> None:
        tick = io._tick
        real_send_sync()
        act(rogue, io, tick)
    io._send_sync = send_sync
    try:
        summary = execute(build_runner(cfg, io), 0)
    finally:
        rogue.shutdown()
    return summary, io


def _frame(bus: can.BusABC, can_id: int, data: bytes) -> None:
    bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))


def test_full_voltage_from_a_host_without_supervisor_is_stopped_inside_the_joint_limits() -> None:
    cfg, io = _io(f"test-cia402-hostile-{next(_channels)}", ["driver.options.initial_deg=[100, -100]"])
    limits = np.asarray(cfg["robot"]["kinematics"]["joint_limits_deg"])
    worst = np.array([-np.inf, np.inf])
    with io:
        io.enable()
        for _ in range(1500):
            fault = io.read().fault
            io.write(np.array([10.0, -10.0]))       # the host ignores every fault (0 V goes out then)
            theta = np.degrees(io.drive.plant.theta)
            worst = np.array([max(worst[0], theta[0]), min(worst[1], theta[1])])
        states = [axis.state for axis in io.drive.axes]
        speed = np.degrees(np.abs(io.drive.plant.velocity))
        io.reset_fault()                # lockstep: the braking axis gets the SYNCs to stand first
        io.enable()
        again = [axis.state for axis in io.drive.axes]
    assert fault is not None and fault.code is FaultCode.POSITION_LIMIT, fault
    assert worst[0] < limits[0][1] and worst[1] > limits[1][0], (worst, limits)   # braked before them
    assert ob.State.FAULT in states and speed.max() < 1.0, (states, speed)       # and stands
    assert again == [ob.State.OPERATION_ENABLED] * 2, again


def test_a_trip_of_the_drives_own_limits_can_be_reset_right_away_in_lockstep() -> None:
    """reset_fault() just after the trip, the joint still braking (FAULT REACTION ACTIVE ignores a
    fault reset): it lets the drive's time run until the joint stands, then resets; enable works."""
    cfg, io = _io(f"test-cia402-hostile-{next(_channels)}", ["driver.options.initial_deg=[100, -100]"])
    with io:
        io.enable()
        for _ in range(400):
            if io.read().fault is not None:
                break
            io.write(np.array([10.0, -10.0]))
        assert ob.State.FAULT_REACTION_ACTIVE in [axis.state for axis in io.drive.axes]
        io.reset_fault()
        io.enable()
        assert [axis.state for axis in io.drive.axes] == [ob.State.OPERATION_ENABLED] * 2


@pytest.mark.parametrize("index, sub, data", [
    (ob.MAX_TORQUE, 0, struct.pack("<H", 32767)),
    (ob.SOFTWARE_POSITION_LIMIT, 1, struct.pack("<i", -12345)),
    (ob.CONSUMER_HEARTBEAT, 1, struct.pack("<I", 0)),
])
def test_a_rogue_sdo_write_of_a_safety_setting_is_refused_while_enabled(index: int, sub: int, data: bytes) -> None:
    before: dict = {}

    def act(rogue: can.BusABC, io: object, tick: int) -> None:
        if tick == AT:
            axis = io.drive.axes[0]
            before["value"] = axis.raw(index, sub)
            size = {2: 0x2B, 4: 0x23}[len(data)]
            _frame(rogue, 0x601, bytes([size, index & 0xFF, index >> 8, sub]) + data.ljust(4, b"\0"))
        if tick == AT + 2:
            before["after"] = io.drive.axes[0].raw(index, sub)
            before["answer"] = io.drive.axes[0].state
    summary, io = _run_with_rogue(act)
    assert summary["completed"] and not summary["faults"], summary["faults"]
    assert before["after"] == before["value"], before                # not applied
    assert before["answer"] is ob.State.OPERATION_ENABLED


@pytest.mark.parametrize("name, can_id, data, says", [
    ("a rogue RPDO", 0x201, struct.pack("<Hh", 0x000F, 2000), "RPDO1 of node 1 (0x201) from another sender"),
    ("a second SYNC", 0x080, b"", "SYNC (0x080) from another sender"),
    ("spoofed feedback", 0x181, struct.pack("<Hi", 0x0227, 360), "two TPDO1 from node 1 for one SYNC"),
    ("a short TPDO1", 0x181, b"\x27\x02", "TPDO1 from node 1 has 2 bytes (27 02), its mapping 6"),
    ("a short EMCY", 0x081, b"\x10", "malformed frame 0x081 (1 bytes: 10)"),
    ("an empty heartbeat", 0x701, b"", "malformed frame 0x701 (0 bytes: none)"),
])
def test_a_second_sender_or_an_undecodable_frame_is_a_protocol_fault(name: str, can_id: int, data: bytes,
                                                                     says: str) -> None:
    summary, io = _run_with_rogue(lambda rogue, io, tick: _frame(rogue, can_id, data) if tick == AT else None)
    [fault] = summary["faults"]
    assert fault["code"] == "protocol" and says in fault["detail"], fault
    assert summary["trials"][0]["ticks"] <= AT + 2, summary["trials"][0]["ticks"]   # the next tick or so
