"""A second controller and a rogue SYNC source on a real SocketCAN vcan0 (issue 9), as OS processes.

* a second ``servostack run`` started while one runs hears the first one's SYNC, or the drives'
  heartbeats naming another owner, and refuses to start (exit 3, "another controller is on the bus"
  or "already enabled by another controller"), sending nothing; the first keeps running;
* an outside controller's start-up frames (SYNC 0, DISABLE, ENABLE with its own owner token) are
  refused by the drive and stop the running controller with a ``protocol`` fault (exit 1);
* a rogue SYNC + COMMAND(0) source at about 1 kHz stops the running controller with a ``protocol``
  fault (exit 1) and trips the drive (heartbeat FAULT / PROTOCOL).
"""
from __future__ import annotations

import json
import random
import signal
import time
from collections.abc import Callable
from pathlib import Path

import can
import pytest

from .conftest import STARTUP_S, Process, wait_for_frame
from .test_two_processes import LONG, SHORT, can_run, enabled_feedback

pytestmark = pytest.mark.vcan

PROTOCOL_FAULT = 11            # stack.servoio.FaultCode.PROTOCOL
STATE_FAULT = 3


def _send(bus: can.BusABC, command, node: int, **signals: int) -> None:
    from drivers.can import codec
    frame_id, data = codec.encode(command, node, **signals)
    bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))


def _faults(out: Path) -> list[dict]:
    return json.loads((out / "summary.json").read_text())["faults"]


def _running(servostack: list[str], start: Callable[[str, list[str]], Process], observer: can.BusABC,
             node_ids: list[int], out: Path) -> Process:
    controller = start("controller", can_run(servostack, out, LONG))
    running = wait_for_frame(observer, enabled_feedback(node_ids), STARTUP_S, controller.alive)
    assert running is not None, f"the controller never enabled the drive:\n{controller.describe()}"
    return controller


def test_a_second_controller_refuses_to_start_while_one_runs(
        servostack: list[str], drive: Process, observer: can.BusABC, node_ids: list[int],
        start: Callable[[str, list[str]], Process], tmp_path: Path) -> None:
    first = _running(servostack, start, observer, node_ids, tmp_path / "first")
    second = start("second", can_run(servostack, tmp_path / "second", SHORT))
    assert second.wait(STARTUP_S) == 3, second.describe()
    # it hears the first one's SYNC, or (when the drives' heartbeats come first, as under emulation)
    # the drives' heartbeats saying another owner enabled them: either way it refuses, sending nothing
    said = second.output()
    assert ("another controller is on the bus" in said
            or "already enabled by another controller" in said), second.describe()
    assert first.alive(), first.describe()                  # undisturbed: the second sent nothing
    first.signal(signal.SIGTERM)
    first.wait(120)
    assert "protocol" not in {f["code"] for f in _faults(tmp_path / "first")}


def test_an_outside_controllers_start_up_stops_the_running_one(
        servostack: list[str], drive: Process, observer: can.BusABC, node_ids: list[int],
        start: Callable[[str, list[str]], Process], tmp_path: Path) -> None:
    from drivers.can.protocol import Command

    out = tmp_path / "out"
    controller = _running(servostack, start, observer, node_ids, out)
    _send(observer, Command.SYNC, 0, Tick=0)
    for node in node_ids:
        _send(observer, Command.DISABLE, node, Owner=0)      # token 0 is never a controller's
        _send(observer, Command.ENABLE, node, Owner=0)
    assert controller.wait(120) == 1, controller.describe()
    faults = _faults(out)
    assert faults and faults[0]["code"] == "protocol", faults


def test_a_rogue_sync_source_stops_the_controller_and_trips_the_drive(
        servostack: list[str], drive: Process, observer: can.BusABC, node_ids: list[int],
        start: Callable[[str, list[str]], Process], tmp_path: Path) -> None:
    from drivers.can.protocol import Command, split_id

    out = tmp_path / "out"
    controller = _running(servostack, start, observer, node_ids, out)
    rng = random.Random(1)
    tripped: set[int] = set()
    deadline = time.monotonic() + 60.0
    while controller.alive() and time.monotonic() < deadline:     # about 1 kHz until it stops
        _send(observer, Command.SYNC, 0, Tick=rng.randrange(65536))
        for node in node_ids:
            _send(observer, Command.COMMAND, node, DacCounts=0, Owner=rng.randrange(1, 256))
        time.sleep(0.001)
        while (msg := observer.recv(0.0)) is not None:
            node, command = split_id(msg.arbitration_id)
            if command == Command.HEARTBEAT and len(msg.data) == 6 and msg.data[0] == STATE_FAULT \
                    and msg.data[1] == PROTOCOL_FAULT:
                tripped.add(node)
    assert controller.wait(120) == 1, controller.describe()
    faults = _faults(out)
    assert faults and faults[0]["code"] == "protocol", faults
    heard = wait_for_frame(observer, lambda m: split_id(m.arbitration_id)[1] == Command.HEARTBEAT
                           and len(m.data) == 6 and m.data[1] == PROTOCOL_FAULT, 5.0) if not tripped else True
    assert tripped or heard, "the drive never reported a PROTOCOL fault"
