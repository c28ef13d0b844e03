"""The fast ``struct`` codec of the drive protocol (the DBC file is the definition; tests compare).

Hot path: the precompiled :class:`struct.Struct` objects below, used with ``pack_into`` on
preallocated frame buffers and ``unpack_from`` on received data.  Everywhere else (tools, tests,
logs): :func:`encode` and :func:`decode`, which speak in the DBC's signal names.

Decoding never raises anything but :class:`FrameError` (a :class:`stack.errors.ServostackError`):
unknown identifiers, extended identifiers, wrong lengths and values outside their enumerations are
all reported that way, so a receiver can count and drop them.  A frame on an ESTOP identifier is
valid with any length 0..8 (the drive stops whatever it carries).
"""
from __future__ import annotations

import struct
from typing import Any

from drivers.can.protocol import (ANY_LENGTH_COMMANDS, BROADCAST_COMMANDS, BROADCAST_NODE, DLC, MAX_NODE,
                                  MIN_NODE, STATUS_FAULT, STATUS_FRESH, STATUS_LIMITED, STATUS_REFUSED,
                                  STATUS_STATE_MASK, Cause, Command, DriveState, WatchdogResult,
                                  arbitration_id, split_id)
from stack.errors import ServostackError

SYNC = struct.Struct("<H")            # Tick
COMMAND = struct.Struct("<hB")        # DacCounts, Owner
FEEDBACK = struct.Struct("<iHB")      # Counts (signed in the DBC), Tick, status (State | Fault << 3 | ...)
FEEDBACK_RAW = struct.Struct("<IHB")  # the same layout with the counter read unsigned (the hot path)
HEARTBEAT = struct.Struct("<BBHBB")   # State, FaultCode, WatchdogMs, Cause, Owner
OWNER = struct.Struct("<B")           # Owner (Enable, Disable)
SET_WATCHDOG = struct.Struct("<HB")   # WatchdogMs, Seq
WATCHDOG = struct.Struct("<HBB")      # WatchdogMs, Seq, Result
SEQ = struct.Struct("<B")             # Seq (GetWatchdog, GetConfig)
CONFIG = struct.Struct("<HIBB")       # PeriodUs, CountsPerRev, CounterBits, Seq
DAC_CONFIG = struct.Struct("<hhHBB")  # DacLoMv, DacHiMv, VoltLimitMv, DacBits, Seq
EMPTY = struct.Struct("")

STRUCTS: dict[Command, struct.Struct] = {
    Command.ESTOP: EMPTY, Command.SYNC: SYNC, Command.COMMAND: COMMAND, Command.FEEDBACK: FEEDBACK,
    Command.HEARTBEAT: HEARTBEAT, Command.ENABLE: OWNER, Command.DISABLE: OWNER,
    Command.CLEAR_FAULT: EMPTY, Command.SET_WATCHDOG: SET_WATCHDOG, Command.GET_WATCHDOG: SEQ,
    Command.WATCHDOG: WATCHDOG, Command.GET_CONFIG: SEQ, Command.CONFIG: CONFIG,
    Command.DAC_CONFIG: DAC_CONFIG,
}

# the DBC signal names of each frame, in struct order (FEEDBACK's status byte is split)
SIGNALS: dict[Command, tuple[str, ...]] = {
    Command.ESTOP: (), Command.SYNC: ("Tick",), Command.COMMAND: ("DacCounts", "Owner"),
    Command.FEEDBACK: ("Counts", "Tick", "State", "Fault", "CommandFresh", "Limited", "Refused"),
    Command.HEARTBEAT: ("State", "FaultCode", "WatchdogMs", "Cause", "Owner"),
    Command.ENABLE: ("Owner",), Command.DISABLE: ("Owner",), Command.CLEAR_FAULT: (),
    Command.SET_WATCHDOG: ("WatchdogMs", "Seq"), Command.GET_WATCHDOG: ("Seq",),
    Command.WATCHDOG: ("WatchdogMs", "Seq", "Result"), Command.GET_CONFIG: ("Seq",),
    Command.CONFIG: ("PeriodUs", "CountsPerRev", "CounterBits", "Seq"),
    Command.DAC_CONFIG: ("DacLoMv", "DacHiMv", "VoltLimitMv", "DacBits", "Seq"),
}

# signals whose raw value must be one of an enumeration (anything else makes the frame malformed)
ENUMERATIONS: dict[str, frozenset[int]] = {
    "State": frozenset(int(s) for s in DriveState),
    "Cause": frozenset(int(c) for c in Cause),
    "Result": frozenset(int(r) for r in WatchdogResult),
}
_FLAGS = (("Fault", STATUS_FAULT), ("CommandFresh", STATUS_FRESH), ("Limited", STATUS_LIMITED),
          ("Refused", STATUS_REFUSED))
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
    for name in names:
        allowed = ENUMERATIONS.get(name)
        if allowed is not None and signals[name] not in allowed:
            raise FrameError(f"{command.name}: unknown {name} {signals[name]}")
    try:
        if command is Command.FEEDBACK:
            status = signals["State"]
            for name, bit in _FLAGS:
                status |= bit if signals[name] else 0
            payload = FEEDBACK.pack(signals["Counts"], signals["Tick"], status)
        else:
            payload = STRUCTS[command].pack(*(signals[name] for name in names))
    except struct.error as exc:
        raise FrameError(f"{command.name}: {exc}") from None
    return arbitration_id(node, command), payload


def decode(arbitration: int, data: bytes | bytearray, is_extended: bool = False) -> tuple[Command, int, dict[str, Any]]:
    """(command, node, {signal: raw value}) of one received frame; :class:`FrameError` if invalid."""
    node, command = classify(arbitration, is_extended)
    if command in ANY_LENGTH_COMMANDS:
        if len(data) > 8:
            raise FrameError(f"{command.name} to node {node}: more than 8 data bytes")
        return command, node, {}
    if len(data) != DLC[command]:
        raise FrameError(f"{command.name} from node {node}: expected {DLC[command]} data bytes, got {len(data)}")
    values = STRUCTS[command].unpack_from(data)
    if command is Command.FEEDBACK:
        counts, tick, status = values
        fields = {"Counts": counts, "Tick": tick, "State": status & STATUS_STATE_MASK}
        for name, bit in _FLAGS:
            fields[name] = 1 if status & bit else 0
    else:
        fields = dict(zip(SIGNALS[command], values))
    for name, value in fields.items():
        allowed = ENUMERATIONS.get(name)
        if allowed is not None and value not in allowed:
            raise FrameError(f"{command.name} from node {node}: unknown {name} {value}")
    return command, node, fields
