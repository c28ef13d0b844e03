"""The servostack CAN drive protocol: identifiers, frames, drive states, causes and fault codes.

The protocol itself is defined once, in ``servostack.dbc`` (shipped beside this module); this module
names its pieces for Python, and ``codec.py`` packs them with ``struct``.  Tests check both against
the DBC through cantools, frame for frame.  ``docs/protocol.md`` documents every field, the start-up
and shut-down sequences frame by frame, what the drive does with every malformed frame, and the
threat model.

Identifiers are 11-bit, ``node_id << 5 | command`` (the ODrive convention): node 0 is the broadcast
address (SYNC, broadcast e-stop), drive nodes are 1..63.  Every frame is sent with
``is_extended_id=False`` set explicitly.  All multi-byte fields are little-endian.

Protocol version 2 (``PROTOCOL_VERSION``) makes the drive fail-safe on its own: an owner token binds a
drive to one controller from ENABLE to DISABLE (COMMAND and DISABLE carry it), request/answer pairs
carry a sequence number or a cause, the drive's period and scaling can be read back (GET_CONFIG), the
watchdog range is bounded, and any frame on an ESTOP identifier stops the drive.
"""
from __future__ import annotations

import enum
from importlib import resources
from pathlib import Path

from stack.servoio import FaultCode

PROTOCOL_VERSION = 2
BROADCAST_NODE = 0
MIN_NODE, MAX_NODE = 1, 63
COMMAND_BITS = 5
DBC_NODES = tuple(range(1, 9))          # the node ids the shipped DBC lists

TICK_MODULUS = 1 << 16                  # SYNC tick counter and feedback echo are uint16
MAX_SYNC_GAP = 16                       # a drive makes up at most this many lost SYNCs

# SET_WATCHDOG accepts WATCHDOG_MIN_MS..WATCHDOG_MAX_MS only (0 = off cannot be set over the bus);
# a drive whose power-on watchdog is off refuses ENABLE.
WATCHDOG_MIN_MS = 5
WATCHDOG_MAX_MS = 2000
NO_OWNER = 0                            # owner token 0: nobody owns the drive (ENABLE with 0 is refused)


class Command(enum.IntEnum):
    """The low five bits of an identifier: what the frame is."""

    ESTOP = 0x00          # controller -> drive (node 0: every drive)      DLC 0 (any length stops)
    SYNC = 0x01           # controller -> all (node 0 only)                 DLC 2  tick u16
    COMMAND = 0x02        # controller -> drive                            DLC 3  D/A counts i16, owner u8
    FEEDBACK = 0x03       # drive -> controller                            DLC 7  counts i32, tick u16, status u8
    HEARTBEAT = 0x04      # drive -> controller, 10 Hz and on every event  DLC 6  state, fault, watchdog ms, cause, owner
    ENABLE = 0x05         # controller -> drive                            DLC 1  owner u8
    DISABLE = 0x06        # controller -> drive                            DLC 1  owner u8
    CLEAR_FAULT = 0x07    # controller -> drive (fault reset)              DLC 0
    SET_WATCHDOG = 0x08   # controller -> drive                            DLC 3  timeout ms u16, seq u8
    GET_WATCHDOG = 0x09   # controller -> drive                            DLC 1  seq u8
    WATCHDOG = 0x0A       # drive -> controller, reply to SET/GET          DLC 4  timeout ms u16, seq u8, result u8
    GET_CONFIG = 0x0B     # controller -> drive                            DLC 1  seq u8
    CONFIG = 0x0C         # drive -> controller, reply to GET_CONFIG       DLC 8  period us, counts/rev, counter bits, seq
    DAC_CONFIG = 0x0D     # drive -> controller, reply to GET_CONFIG       DLC 8  D/A lo, hi, volt limit (mV), bits, seq


DLC = {
    Command.ESTOP: 0, Command.SYNC: 2, Command.COMMAND: 3, Command.FEEDBACK: 7,
    Command.HEARTBEAT: 6, Command.ENABLE: 1, Command.DISABLE: 1, Command.CLEAR_FAULT: 0,
    Command.SET_WATCHDOG: 3, Command.GET_WATCHDOG: 1, Command.WATCHDOG: 4,
    Command.GET_CONFIG: 1, Command.CONFIG: 8, Command.DAC_CONFIG: 8,
}

BROADCAST_COMMANDS = frozenset({Command.SYNC, Command.ESTOP})   # valid with node 0
ANY_LENGTH_COMMANDS = frozenset({Command.ESTOP})                 # every length 0..8 is valid (and stops)


class DriveState(enum.IntEnum):
    """The drive's state machine (see docs/protocol.md): BOOT -> DISABLED <-> ENABLED, any -> FAULT."""

    BOOT = 0
    DISABLED = 1
    ENABLED = 2
    FAULT = 3


class Cause(enum.IntEnum):
    """Why a heartbeat was sent: a periodic one is told apart from the answer to a request."""

    PERIODIC = 0
    BOOT = 1
    ENABLE = 2            # answers an accepted ENABLE (Owner: the new owner)
    DISABLE = 3           # answers a DISABLE (Owner: the token it carried)
    CLEAR_FAULT = 4       # answers a CLEAR_FAULT
    TRIP = 5              # the drive latched a fault on its own
    ENABLE_REFUSED = 6    # answers a refused ENABLE (Owner: the token it carried)
    DISABLE_REFUSED = 7   # answers a DISABLE from a controller that does not own the drive


class WatchdogResult(enum.IntEnum):
    """The WATCHDOG frame's answer to SET_WATCHDOG / GET_WATCHDOG."""

    OK = 0
    OUT_OF_RANGE = 1      # SET_WATCHDOG outside WATCHDOG_MIN_MS..WATCHDOG_MAX_MS: value unchanged
    WRONG_STATE = 2       # SET_WATCHDOG while ENABLED or in FAULT: value unchanged


# feedback status byte: bits 0-2 drive state, bit 3 fault latched, bit 4 a command arrived this period,
# bit 5 a command was clipped to the drive's limits since the previous SYNC, bit 6 a frame addressed to
# this node was refused (not its owner, wrong state, malformed) since the previous SYNC
STATUS_STATE_MASK = 0x07
STATUS_FAULT = 0x08
STATUS_FRESH = 0x10
STATUS_LIMITED = 0x20
STATUS_REFUSED = 0x40
STATUS_RESERVED = 0x80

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


def status_byte(state: DriveState, fault: bool, fresh: bool, limited: bool = False,
                refused: bool = False) -> int:
    return (int(state) | (STATUS_FAULT if fault else 0) | (STATUS_FRESH if fresh else 0)
            | (STATUS_LIMITED if limited else 0) | (STATUS_REFUSED if refused else 0))


def dbc_path() -> Path:
    """The shipped DBC file (package data ``drivers/can/servostack.dbc``)."""
    return Path(str(resources.files("drivers.can").joinpath("servostack.dbc")))
