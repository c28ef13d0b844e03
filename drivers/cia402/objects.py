"""CiA 301 / CiA 402 facts shared by the driver and the emulated drive: object indices, the
controlword commands, the statusword states of the drive state machine (CiA 402-2 / IEC 61800-7-201
§ "state machine"), EMCY codes and their mapping into servostack's :class:`FaultCode`.

Pure constants and small pure functions: no python-canopen import, so the bus-load arithmetic and the
docs can use them without the optional extra.
"""
from __future__ import annotations

import enum

from stack.servoio import FaultCode

# --- CiA 301 communication objects
DEVICE_TYPE = 0x1000              # low 16 bits 0x0192 (= 402) for a drive
ERROR_REGISTER = 0x1001
COB_ID_SYNC = 0x1005
COMM_CYCLE_PERIOD = 0x1006        # µs
COB_ID_EMCY = 0x1014
CONSUMER_HEARTBEAT = 0x1016       # sub1: node id << 16 | time (ms)
PRODUCER_HEARTBEAT = 0x1017       # ms
IDENTITY = 0x1018
RPDO_COMM, RPDO_MAP = 0x1400, 0x1600
TPDO_COMM, TPDO_MAP = 0x1800, 0x1A00

# --- CiA 402 objects
ABORT_CONNECTION_OPTION = 0x6007  # reaction to a lost master: 0 none, 1 fault, 2 disable voltage, 3 quick stop
ERROR_CODE = 0x603F
CONTROLWORD = 0x6040
STATUSWORD = 0x6041
QUICK_STOP_OPTION = 0x605A        # 5-8: stay in QUICK STOP ACTIVE
MODES_OF_OPERATION = 0x6060
MODES_DISPLAY = 0x6061
POSITION_DEMAND = 0x6062
POSITION_ACTUAL = 0x6064
FOLLOWING_ERROR_WINDOW = 0x6065   # counts; 0xFFFFFFFF = monitoring off
FOLLOWING_ERROR_TIMEOUT = 0x6066  # ms
VELOCITY_ACTUAL = 0x606C          # counts/s
TARGET_TORQUE = 0x6071            # per mille of 0x6076
MAX_TORQUE = 0x6072               # per mille of 0x6076
RATED_TORQUE = 0x6076             # mNm
TORQUE_ACTUAL = 0x6077            # per mille
TARGET_POSITION = 0x607A
SOFTWARE_POSITION_LIMIT = 0x607D  # sub1 min, sub2 max (counts)
INTERPOLATION_PERIOD = 0x60C2     # sub1 value, sub2 index: period = value · 10^index s
FOLLOWING_ERROR_ACTUAL = 0x60F4
SUPPORTED_DRIVE_MODES = 0x6502

DEVICE_PROFILE_402 = 0x0192
MODE_CST = 10                     # cyclic synchronous torque
SUPPORTED_CST = 1 << 9            # 0x6502 bit 9
FOLLOWING_ERROR_OFF = 0xFFFFFFFF

# --- COB-IDs (predefined connection set)
SYNC_COB_ID = 0x080
NMT_COB_ID = 0x000


def emcy_cob_id(node: int) -> int:
    return 0x080 + node


def heartbeat_cob_id(node: int) -> int:
    return 0x700 + node


def rpdo_cob_id(node: int, number: int) -> int:
    """RPDO1..4: 0x200, 0x300, 0x400, 0x500 + node."""
    return 0x100 + 0x100 * number + node


def tpdo_cob_id(node: int, number: int) -> int:
    """TPDO1..4: 0x180, 0x280, 0x380, 0x480 + node."""
    return 0x080 + 0x100 * number + node


# --- NMT states as carried on the heartbeat (CiA 301 § 7.2.8.3.2)
class Nmt(enum.IntEnum):
    BOOT_UP = 0
    STOPPED = 4
    OPERATIONAL = 5
    PRE_OPERATIONAL = 127


# --- the drive state machine (CiA 402 § "state machine"); controlword commands
CW_SHUTDOWN = 0x0006
CW_SWITCH_ON = 0x0007
CW_ENABLE_OPERATION = 0x000F
CW_DISABLE_VOLTAGE = 0x0000
CW_QUICK_STOP = 0x0002
CW_FAULT_RESET = 0x0080


class State(enum.Enum):
    """The eight states, each with the statusword mask and value that identify it."""

    NOT_READY_TO_SWITCH_ON = (0x4F, 0x00)
    SWITCH_ON_DISABLED = (0x4F, 0x40)
    READY_TO_SWITCH_ON = (0x6F, 0x21)
    SWITCHED_ON = (0x6F, 0x23)
    OPERATION_ENABLED = (0x6F, 0x27)
    QUICK_STOP_ACTIVE = (0x6F, 0x07)
    FAULT_REACTION_ACTIVE = (0x4F, 0x0F)
    FAULT = (0x4F, 0x08)

    @property
    def label(self) -> str:
        return self.name.replace("_", " ")


# statusword bits beyond the state
SW_VOLTAGE_ENABLED = 1 << 4
SW_WARNING = 1 << 7
SW_REMOTE = 1 << 9
SW_INTERNAL_LIMIT = 1 << 11
SW_FAULT = 1 << 3


def decode_state(statusword: int) -> State | None:
    """The state a statusword shows (None: no valid state pattern)."""
    for state in State:
        mask, value = state.value
        if statusword & mask == value:
            return state
    return None


def state_bits(state: State) -> int:
    """The statusword bits 0-6 of a state, with 'voltage enabled' where the power stage is on."""
    bits = state.value[1]
    if state in (State.SWITCHED_ON, State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE,
                 State.FAULT_REACTION_ACTIVE):
        bits |= SW_VOLTAGE_ENABLED
    return bits


# --- EMCY codes (CiA 301 Table 21 classes, CiA 402 drive codes)
EMCY_RESET = 0x0000
EMCY_GENERIC = 0x1000
EMCY_HEARTBEAT = 0x8130           # life guard / heartbeat error (the master went silent)
EMCY_FOLLOWING_ERROR = 0x8611
EMCY_REFERENCE_LIMIT = 0x8612     # software position limit 0x607D reached
EMCY_VELOCITY = 0x8400            # velocity speed controller: the drive's own velocity limit
EMCY_EXTERNAL = 0x9000            # e.g. the drive's own quick-stop / STO input

# error register 0x1001 bits
ERR_GENERIC, ERR_COMMUNICATION, ERR_PROFILE = 0x01, 0x10, 0x20

_EMCY_EXACT = {
    EMCY_FOLLOWING_ERROR: FaultCode.FOLLOWING_ERROR,
    EMCY_REFERENCE_LIMIT: FaultCode.POSITION_LIMIT,
    EMCY_HEARTBEAT: FaultCode.WATCHDOG,
    EMCY_EXTERNAL: FaultCode.ESTOP,
}
_EMCY_CLASS = [                   # (mask, value, code): first match wins
    (0xFF00, 0x8400, FaultCode.VELOCITY_LIMIT),   # velocity / speed controller
    (0xFF00, 0x8100, FaultCode.BUS),              # communication (overrun, passive, bus-off)
    (0xFF00, 0x7300, FaultCode.ENCODER),          # sensor
    (0xF000, 0x3000, FaultCode.OVER_VOLTAGE),     # voltage
]


def fault_code_from_emcy(code: int) -> FaultCode:
    """servostack's fault code for a CANopen EMCY error code (DRIVE_INTERNAL when nothing closer)."""
    if code in _EMCY_EXACT:
        return _EMCY_EXACT[code]
    for mask, value, fault in _EMCY_CLASS:
        if code & mask == value:
            return fault
    return FaultCode.DRIVE_INTERNAL


def interpolation_period(period_s: float) -> tuple[int, int]:
    """0x60C2 (value, index) with value · 10^index = ``period_s`` (value ≤ 255, index -6..0)."""
    for index in range(0, -7, -1):
        value = period_s / 10.0 ** index
        if abs(value - round(value)) < 1e-6 * max(1.0, value) and 1 <= round(value) <= 255:
            return int(round(value)), index
    raise ValueError(f"period {period_s} s has no 0x60C2 representation (value 1-255 × 10^-6..10^0 s)")
