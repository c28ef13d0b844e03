"""The fast ``struct`` codec of the drive protocol (the DBC file is the definition; tests compare).

Hot path: the precompiled :class:`struct.Struct` objects below, used with ``pack_into`` on
preallocated frame buffers and ``unpack_from`` on received data.  Everywhere else (tools, tests,
logs): :func:`encode` and :func:`decode`, which speak in the DBC's signal names.

Decoding never raises anything but :class:`FrameError` (a :class:`stack.errors.ServostackError`):
unknown identifiers, extended identifiers, wrong lengths and values outside their enumerations are
all reported that way, so a receiver can count and drop them.
"""
from __future__ import annotations

import struct
from typing import Any

from drivers.can.protocol import (BROADCAST_COMMANDS, BROADCAST_NODE, DLC, MAX_NODE, MIN_NODE,
                                  STATUS_FAULT, STATUS_FRESH, STATUS_STATE_MASK, Command,
                                  DriveState, arbitration_id, split_id)
from stack.errors import ServostackError

SYNC = struct.Struct("<H")            # Tick
COMMAND = struct.Struct("<h")         # DacCounts
FEEDBACK = struct.Struct("<IHB")      # Counts, Tick, status (State | Fault << 3 | CommandFresh << 4)
HEARTBEAT = struct.Struct("<BBH")     # State, FaultCode, WatchdogMs
WATCHDOG = struct.Struct("<H")        # WatchdogMs (SetWatchdog and Watchdog)
EMPTY = struct.Struct("")

STRUCTS: dict[Command, struct.Struct] = {
    Command.ESTOP: EMPTY, Command.SYNC: SYNC, Command.COMMAND: COMMAND, Command.FEEDBACK: FEEDBACK,
    Command.HEARTBEAT: HEARTBEAT, Command.ENABLE: EMPTY, Command.DISABLE: EMPTY,
    Command.CLEAR_FAULT: EMPTY, Command.SET_WATCHDOG: WATCHDOG, Command.GET_WATCHDOG: EMPTY,
    Command.WATCHDOG: WATCHDOG,
}

# the DBC signal names of each frame, in struct order (FEEDBACK's status byte is split)
SIGNALS: dict[Command, tuple[str, ...]] = {
    Command.ESTOP: (), Command.SYNC: ("Tick",), Command.COMMAND: ("DacCounts",),
    Command.FEEDBACK: ("Counts", "Tick", "State", "Fault", "CommandFresh"),
    Command.HEARTBEAT: ("State", "FaultCode", "WatchdogMs"), Command.ENABLE: (),
    Command.DISABLE: (), Command.CLEAR_FAULT: (), Command.SET_WATCHDOG: ("WatchdogMs",),
    Command.GET_WATCHDOG: (), Command.WATCHDOG: ("WatchdogMs",),
}

_DRIVE_STATES = frozenset(int(s) for s in DriveState)
_COMMANDS = {int(c): c for c in Command}


class FrameError(ServostackError):
    """A frame that is not a valid frame of the drive protocol (counted and dropped by receivers)."""


def classify(arbitration: int, is_extended: bool = False) -> tuple[int, Command]:
    """(node, command) of a protocol identifier; :class:`FrameError` if it is not one."""
    if is_extended or not 0 <= arbitration < (1 << 11):
        raise FrameError(f"not an 11-bit protocol identifier: {arbitration:#x}")
    node, raw = split_id(arbitration)
    command = _COMMANDS.get(raw)
    if command is None:
        raise FrameError(f"unknown command {raw:#04x} in identifier {arbitration:#05x}")
    if node == BROADCAST_NODE:
        if command not in BROADCAST_COMMANDS:
            raise FrameError(f"command {command.name} is not a broadcast command (id {arbitration:#05x})")
    elif command is Command.SYNC:
        raise FrameError(f"SYNC is broadcast only (id {arbitration:#05x})")
    return node, command


def encode(command: Command, node: int, **signals: int) -> tuple[int, bytes]:
    """(arbitration id, payload) of one frame, from its DBC signal values (all raw integers)."""
    command = Command(command)
    if not (node == BROADCAST_NODE and command in BROADCAST_COMMANDS) and not (
            MIN_NODE <= node <= MAX_NODE and command is not Command.SYNC):
        raise FrameError(f"node {node} cannot carry {command.name}")
    names = SIGNALS[command]
    if set(signals) != set(names):
        raise FrameError(f"{command.name} has the signals {', '.join(names) or 'none'}, got {sorted(signals)}")
    try:
        if command is Command.FEEDBACK:
            if signals["State"] not in _DRIVE_STATES:
                raise FrameError(f"unknown drive state {signals['State']}")
            status = (signals["State"] | (STATUS_FAULT if signals["Fault"] else 0)
                      | (STATUS_FRESH if signals["CommandFresh"] else 0))
            payload = FEEDBACK.pack(signals["Counts"], signals["Tick"], status)
        else:
            if command is Command.HEARTBEAT and signals["State"] not in _DRIVE_STATES:
                raise FrameError(f"unknown drive state {signals['State']}")
            payload = STRUCTS[command].pack(*(signals[name] for name in names))
    except struct.error as exc:
        raise FrameError(f"{command.name}: {exc}") from None
    return arbitration_id(node, command), payload


def decode(arbitration: int, data: bytes | bytearray, is_extended: bool = False) -> tuple[Command, int, dict[str, Any]]:
    """(command, node, {signal: raw value}) of one received frame; :class:`FrameError` if invalid."""
    node, command = classify(arbitration, is_extended)
    if len(data) != DLC[command]:
        raise FrameError(f"{command.name} from node {node}: expected {DLC[command]} data bytes, got {len(data)}")
    values = STRUCTS[command].unpack_from(data)
    if command is Command.FEEDBACK:
        counts, tick, status = values
        state = status & STATUS_STATE_MASK
        if state not in _DRIVE_STATES:
            raise FrameError(f"FEEDBACK from node {node}: unknown drive state {state}")
        fields = {"Counts": counts, "Tick": tick, "State": state,
                  "Fault": 1 if status & STATUS_FAULT else 0,
                  "CommandFresh": 1 if status & STATUS_FRESH else 0}
    else:
        fields = dict(zip(SIGNALS[command], values))
        if command is Command.HEARTBEAT and fields["State"] not in _DRIVE_STATES:
            raise FrameError(f"HEARTBEAT from node {node}: unknown drive state {fields['State']}")
    return command, node, fields
