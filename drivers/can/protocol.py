"""The servostack CAN drive protocol: identifiers, frames, drive states and fault codes.

The protocol itself is defined once, in ``servostack.dbc`` (shipped beside this module); this module
names its pieces for Python, and ``codec.py`` packs them with ``struct``.  Tests check both against
the DBC through cantools, frame for frame.  ``docs/protocol.md`` documents every field.

Identifiers are 11-bit, ``node_id << 5 | command`` (the ODrive convention): node 0 is the broadcast
address (SYNC, broadcast e-stop), drive nodes are 1..63.  Every frame is sent with
``is_extended_id=False`` set explicitly.  All multi-byte fields are little-endian.
"""
from __future__ import annotations

import enum
from importlib import resources
from pathlib import Path

from stack.servoio import FaultCode

BROADCAST_NODE = 0
MIN_NODE, MAX_NODE = 1, 63
COMMAND_BITS = 5
DBC_NODES = tuple(range(1, 9))          # the node ids the shipped DBC lists

TICK_MODULUS = 1 << 16                  # SYNC tick counter and feedback echo are uint16
MAX_SYNC_GAP = 16                       # a drive makes up at most this many lost SYNCs


class Command(enum.IntEnum):
    """The low five bits of an identifier: what the frame is."""

    ESTOP = 0x00          # controller -> drive (node 0: every drive)      DLC 0
    SYNC = 0x01           # controller -> all (node 0 only)                 DLC 2  tick u16
    COMMAND = 0x02        # controller -> drive                            DLC 2  D/A counts i16
    FEEDBACK = 0x03       # drive -> controller                            DLC 7  counts u32, tick u16, status u8
    HEARTBEAT = 0x04      # drive -> controller, 10 Hz and on every change DLC 4  state, fault, watchdog ms
    ENABLE = 0x05         # controller -> drive                            DLC 0
    DISABLE = 0x06        # controller -> drive                            DLC 0
    CLEAR_FAULT = 0x07    # controller -> drive                            DLC 0
    SET_WATCHDOG = 0x08   # controller -> drive                            DLC 2  timeout ms u16 (0 = off)
    GET_WATCHDOG = 0x09   # controller -> drive                            DLC 0
    WATCHDOG = 0x0A       # drive -> controller, reply to SET/GET          DLC 2  timeout ms u16


DLC = {
    Command.ESTOP: 0, Command.SYNC: 2, Command.COMMAND: 2, Command.FEEDBACK: 7,
    Command.HEARTBEAT: 4, Command.ENABLE: 0, Command.DISABLE: 0, Command.CLEAR_FAULT: 0,
    Command.SET_WATCHDOG: 2, Command.GET_WATCHDOG: 0, Command.WATCHDOG: 2,
}

BROADCAST_COMMANDS = frozenset({Command.SYNC, Command.ESTOP})   # valid with node 0


class DriveState(enum.IntEnum):
    """The drive's state machine (see docs/protocol.md): BOOT -> DISABLED <-> ENABLED, any -> FAULT."""

    BOOT = 0
    DISABLED = 1
    ENABLED = 2
    FAULT = 3


# feedback status byte: bits 0-2 drive state, bit 3 fault latched, bit 4 a command arrived this period
STATUS_STATE_MASK = 0x07
STATUS_FAULT = 0x08
STATUS_FRESH = 0x10

# drive fault codes carried on the heartbeat: the numeric values of stack.servoio.FaultCode
DRIVE_FAULT_CODES = frozenset(int(code) for code in FaultCode)


def arbitration_id(node: int, command: int) -> int:
    """The 11-bit identifier of ``command`` for ``node``."""
    return (node << COMMAND_BITS) | int(command)


def split_id(arbitration: int) -> tuple[int, int]:
    """(node, command) of an 11-bit identifier."""
    return arbitration >> COMMAND_BITS, arbitration & ((1 << COMMAND_BITS) - 1)


SYNC_ID = arbitration_id(BROADCAST_NODE, Command.SYNC)
ESTOP_ALL_ID = arbitration_id(BROADCAST_NODE, Command.ESTOP)


def fault_code_from_drive(code: int) -> FaultCode:
    """Map a drive's heartbeat fault code onto :class:`FaultCode` (unknown codes -> DRIVE_INTERNAL)."""
    return FaultCode(code) if code in DRIVE_FAULT_CODES else FaultCode.DRIVE_INTERNAL


def status_byte(state: DriveState, fault: bool, fresh: bool) -> int:
    return int(state) | (STATUS_FAULT if fault else 0) | (STATUS_FRESH if fresh else 0)


def dbc_path() -> Path:
    """The shipped DBC file (package data ``drivers/can/servostack.dbc``)."""
    return Path(str(resources.files("drivers.can").joinpath("servostack.dbc")))
