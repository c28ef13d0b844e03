"""The emulated CiA 402 servo drive: one python-canopen ``LocalNode`` per joint on one bus, closing the
loop through the same simulated plant as the ``sim`` driver (``drivers.sim.plant.AdeptPlant``).

What it implements (CiA 301 / CiA 402-2), with the shipped EDS ``servostack_cia402.eds``:

* NMT (python-canopen's ``NmtSlave``): boot-up, PRE-OPERATIONAL, OPERATIONAL; PDOs flow only in
  OPERATIONAL; the producer heartbeat 0x1017 and the consumer heartbeat 0x1016 of the master, whose
  loss triggers the abort-connection reaction 0x6007 (1 fault, 2 disable voltage, 3 quick stop);
* SDO (python-canopen's ``SdoServer``) for every object, PDO remaps written over SDO applied
  (python-canopen's ``LocalNode`` does not: :meth:`Axis.rebuild_pdos`), mapping entries checked
  (mappable, byte-aligned, at most 64 bits);
* the drive state machine, transitions 2-16 from the controlword 0x6040, shown in the statusword 0x6041;
* cyclic synchronous torque (0x6060 = 10, the only mode in 0x6502): synchronous RPDOs are applied at
  SYNC, target torque 0x6071 in per mille of the rated torque 0x6076, clipped to the max torque 0x6072;
* EMCY on every fault (following error 0x8611 from 0x6065/0x6066, software position limit 0x8612 from
  0x607D, master heartbeat lost 0x8130), the fault latched until a fault-reset edge (bit 7).

Time: physics advances one period per SYNC received in OPERATIONAL, except the first SYNC after the
bus was not OPERATIONAL, which only samples: the RPDO sent before a SYNC acts over the period that SYNC
closes, with no transport delay (as the ``sim`` driver's D/A does), so a lockstep run matches ``sim``
up to the per-mille torque quantisation.  The torque demand τ = 0x6071/1000 · 0x6076 is put into the
voltage-driven plant as u = τ / K (K = robot.actuator.torque_per_volt_Nm_per_V): the emulated drive's
current loop is ideal.  A real CST drive applies the target at the next SYNC (one period later).
"""
from __future__ import annotations

import math
import struct
import threading
import time
from pathlib import Path
from typing import Callable

import can
import numpy as np
from canopen import LocalNode, objectdictionary
from canopen.sdo import SdoAbortedError

from drivers.can.bus import Frame, open_bus
from drivers.cia402 import objects as ob
from drivers.cia402.network import ClockedNetwork
from drivers.drive_limits import DriveLimits
from drivers.serving import serve_until_stopped
from drivers.sim.plant import plant_for_driver
from stack.errors import ConfigError
from stack.servoio import FaultCode

EDS_PATH = Path(__file__).with_name("servostack_cia402.eds")
S = ob.State

PDO_FORMAT = {objectdictionary.INTEGER8: "b", objectdictionary.UNSIGNED8: "B",
              objectdictionary.INTEGER16: "h", objectdictionary.UNSIGNED16: "H",
              objectdictionary.INTEGER32: "i", objectdictionary.UNSIGNED32: "I"}
ABORT_CANNOT_MAP, ABORT_PDO_LENGTH, ABORT_VALUE_RANGE = 0x06040041, 0x06040042, 0x06090030
ABORT_DEVICE_STATE = 0x08000022      # "data cannot be transferred ... because of the present device state"
# what a drive does not let anyone change while its power stage may drive the motor (CiA 402 states
# OPERATION ENABLED, QUICK STOP ACTIVE, FAULT REACTION ACTIVE): its safety settings, the mode, the
# PDO layout and the heartbeat watch (a rogue SDO client must not widen its limits mid-run)
LOCKED_WHILE_ENABLED = frozenset({
    ob.CONSUMER_HEARTBEAT, ob.ABORT_CONNECTION_OPTION, ob.QUICK_STOP_OPTION, ob.MODES_OF_OPERATION,
    ob.FOLLOWING_ERROR_WINDOW, ob.FOLLOWING_ERROR_TIMEOUT, ob.MAX_TORQUE, ob.RATED_TORQUE,
    ob.SOFTWARE_POSITION_LIMIT, ob.COB_ID_SYNC, *range(ob.RPDO_COMM, ob.RPDO_COMM + 4),
    *range(ob.RPDO_MAP, ob.RPDO_MAP + 4), *range(ob.TPDO_COMM, ob.TPDO_COMM + 4),
    *range(ob.TPDO_MAP, ob.TPDO_MAP + 4)})
FAULT_KINDS = ("none", "emcy", "drop_out", "quick_stop", "heartbeat_loss", "silent")


def default_rated_torque_mNm(robot: dict) -> list[int]:
    """The emulated motors' rated torque: what K·(volt_limit/2) gives (so 0x6072 = 2000 ‰ is the limit)."""
    return [int(round(k * v / 2 * 1000)) for k, v in zip(robot["actuator"]["torque_per_volt_Nm_per_V"],
                                                          robot["volt_limit_V"])]


_STATE_BITS = {state: ob.state_bits(state) for state in S}


class DriveNode(LocalNode):
    """One axis' CANopen node: python-canopen's LocalNode, whose SDO writes the axis acts on."""

    def __init__(self, node_id: int, eds: str, axis: "Axis") -> None:
        super().__init__(node_id, eds)
        self.axis = axis
        self.add_read_callback(axis.on_read)

    def set_data(self, index: int, subindex: int, data: bytes, check_writable: bool = False) -> None:
        if check_writable and index in self.axis.ignore_writes:
            return                   # fault injection: the SDO write is acknowledged but not kept
        self.axis.check_write(index, subindex, bytes(data))
        super().set_data(index, subindex, data, check_writable)
        self.axis.after_write(index, subindex, bytes(data))


class PdoLayout:
    """One PDO as the drive has it mapped: COB-ID, transmission type, the objects and their codec."""

    def __init__(self, cob_id: int, enabled: bool, trans_type: int, entries: list[tuple[int, int]],
                 codec: struct.Struct) -> None:
        self.cob_id, self.enabled, self.trans_type = cob_id, enabled, trans_type
        self.entries, self.codec = entries, codec
        self.frame = Frame(arbitration_id=cob_id, is_extended_id=False, data=bytearray(codec.size))
        self.pending: bytes | None = None          # an RPDO received, applied at the next SYNC
        self.syncs = 0
        self.getters: list[Callable[[], int]] = []


class Axis:
    """One joint of the emulated drive: its node, its state machine, its PDOs and its supervision."""

    def __init__(self, drive: "EmulatedDrive", joint: int, node_id: int, eds: str, rated_torque_mNm: int,
                 torque_constant: float, counts_per_rad: float, heartbeat_ms: int,
                 ignore_writes: set[int]) -> None:
        self.drive, self.joint = drive, joint
        self.torque_constant = float(torque_constant)
        self.counts_per_rad = float(counts_per_rad)
        self.ignore_writes = ignore_writes
        self.state = S.NOT_READY_TO_SWITCH_ON
        self.controlword = 0
        self.target_torque = 0
        self.target_position = 0
        self.torque_actual = 0
        self.limited = False
        self.error_code = 0
        self.position = 0                           # 0x6064, the wrapped encoder counter as INTEGER32
        self.position_unwrapped = 0
        self.velocity = 0
        self.following_s = 0.0
        self.quick_stops = 0
        self.tripped_at_s: float | None = None      # the drive's time of its latest trip (tests, stats)
        self.master_heartbeat_at: float | None = None
        self.master_lost = False
        self.rpdos: list[PdoLayout] = []
        self.tpdos: list[PdoLayout] = []
        self._subscribed: list[int] = []
        self._building = True
        self.node = DriveNode(node_id, eds, self)
        store = self.node.data_store
        store.setdefault(ob.RATED_TORQUE, {})[0] = struct.pack("<I", rated_torque_mNm)
        store.setdefault(ob.PRODUCER_HEARTBEAT, {})[0] = struct.pack("<H", heartbeat_ms)
        self._building = False
        self.refresh()

    # ------------------------------------------------------------------ object dictionary

    def raw(self, index: int, subindex: int = 0) -> int:
        obj = self.node._find_object(index, subindex)
        return obj.decode_raw(self.node.get_data(index, subindex))

    def on_read(self, index: int, subindex: int, od: objectdictionary.ODVariable) -> int | None:
        """Live objects, computed from the axis (python-canopen read callback)."""
        live = self._live.get(index)
        return live() if live is not None else None

    @property
    def _live(self) -> dict[int, Callable[[], int]]:
        return {ob.STATUSWORD: self.statusword, ob.MODES_DISPLAY: lambda: self.mode,
                ob.POSITION_ACTUAL: lambda: self.position, ob.VELOCITY_ACTUAL: lambda: self.velocity,
                ob.TORQUE_ACTUAL: lambda: self.torque_actual, ob.ERROR_CODE: lambda: self.error_code,
                ob.ERROR_REGISTER: lambda: ob.ERR_GENERIC | ob.ERR_PROFILE if self.error_code else 0,
                ob.POSITION_DEMAND: lambda: self.target_position,
                ob.FOLLOWING_ERROR_ACTUAL: lambda: self.position_unwrapped - self.target_position}

    def check_write(self, index: int, subindex: int, data: bytes) -> None:
        """Refuse what a drive refuses (SDO abort): a safety setting while the motor may be driven,
        an unsupported mode, a mapping it cannot do."""
        if index in LOCKED_WHILE_ENABLED and self.state in (S.OPERATION_ENABLED, S.QUICK_STOP_ACTIVE,
                                                            S.FAULT_REACTION_ACTIVE):
            raise SdoAbortedError(ABORT_DEVICE_STATE)
        if index == ob.MODES_OF_OPERATION:
            mode = struct.unpack("<b", data)[0]
            if mode not in (0, ob.MODE_CST):
                raise SdoAbortedError(ABORT_VALUE_RANGE)
        elif (ob.RPDO_MAP <= index < ob.RPDO_MAP + 4 or ob.TPDO_MAP <= index < ob.TPDO_MAP + 4) \
                and subindex == 0 and data and data[0]:
            bits = 0
            for sub in range(1, data[0] + 1):
                entry = self.raw(index, sub)
                target, tsub, length = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
                try:
                    obj = self.node._find_object(target, tsub)
                except SdoAbortedError:
                    raise SdoAbortedError(ABORT_CANNOT_MAP) from None
                if not obj.pdo_mappable or obj.data_type not in PDO_FORMAT or length != len(obj):
                    raise SdoAbortedError(ABORT_CANNOT_MAP)
                bits += length
            if bits > 64:
                raise SdoAbortedError(ABORT_PDO_LENGTH)

    def after_write(self, index: int, subindex: int, data: bytes) -> None:
        if self._building:
            return
        if index == ob.CONTROLWORD:
            self.command(struct.unpack("<H", data)[0])
        elif index == ob.TARGET_TORQUE:
            self.target_torque = struct.unpack("<h", data)[0]
        elif index == ob.TARGET_POSITION:
            self.target_position = struct.unpack("<i", data)[0]
        elif ob.RPDO_COMM <= index < ob.RPDO_COMM + 4 or ob.RPDO_MAP <= index < ob.RPDO_MAP + 4 \
                or ob.TPDO_COMM <= index < ob.TPDO_COMM + 4 or ob.TPDO_MAP <= index < ob.TPDO_MAP + 4:
            self.rebuild_pdos()
        else:
            self.refresh()

    def refresh(self) -> None:
        """Re-read the parameters the cyclic code uses (after any SDO write)."""
        self.mode = self.raw(ob.MODES_OF_OPERATION)
        self.rated_torque_Nm = self.raw(ob.RATED_TORQUE) / 1000.0
        self.max_torque = self.raw(ob.MAX_TORQUE)
        self.position_min = self.raw(ob.SOFTWARE_POSITION_LIMIT, 1)
        self.position_max = self.raw(ob.SOFTWARE_POSITION_LIMIT, 2)
        self.following_window = self.raw(ob.FOLLOWING_ERROR_WINDOW)
        self.following_timeout_s = self.raw(ob.FOLLOWING_ERROR_TIMEOUT) * 1e-3
        self.quick_stop_option = self.raw(ob.QUICK_STOP_OPTION)
        self.abort_option = self.raw(ob.ABORT_CONNECTION_OPTION)
        consumer = self.raw(ob.CONSUMER_HEARTBEAT, 1)
        self.master_id, self.master_timeout_s = (consumer >> 16) & 0x7F, (consumer & 0xFFFF) * 1e-3
        self.drive.watch_master(self)
        self.rebuild_pdos()

    def rebuild_pdos(self) -> None:
        """Apply the PDO communication and mapping parameters (python-canopen's LocalNode does not)."""
        network = self.drive.network
        for cob_id in self._subscribed:
            network.fast.pop(cob_id, None)
        self._subscribed = []
        self.rpdos = [self._layout(ob.RPDO_COMM + i, ob.RPDO_MAP + i) for i in range(2)]
        self.tpdos = [self._layout(ob.TPDO_COMM + i, ob.TPDO_MAP + i) for i in range(2)]
        for pdo in self.rpdos:
            if pdo.enabled and pdo.entries and pdo.cob_id not in self._subscribed:
                network.fast[pdo.cob_id] = lambda data, cob=pdo.cob_id: self.on_rpdo(cob, data)
                self._subscribed.append(pdo.cob_id)

    def _layout(self, comm: int, mapping: int) -> PdoLayout:
        cob = self.raw(comm, 1)
        entries, fmt = [], "<"
        for sub in range(1, self.raw(mapping, 0) + 1):
            entry = self.raw(mapping, sub)
            index, subindex = entry >> 16, (entry >> 8) & 0xFF
            entries.append((index, subindex))
            fmt += PDO_FORMAT[self.node._find_object(index, subindex).data_type]
        pdo = PdoLayout(cob & 0x7FF, not cob & 0x80000000, self.raw(comm, 2), entries, struct.Struct(fmt))
        live = self._live
        pdo.getters = [live[index] if index in live else (lambda i=index, s=sub: self.raw(i, s))
                       for index, sub in entries]
        return pdo

    # ------------------------------------------------------------------ state machine

    def statusword(self) -> int:
        word = _STATE_BITS[self.state] | ob.SW_REMOTE
        if self.limited:
            word |= ob.SW_INTERNAL_LIMIT
        if self.master_lost:
            word |= ob.SW_WARNING
        return word

    def boot(self) -> None:
        """Power on: NOT READY TO SWITCH ON → SWITCH ON DISABLED (transition 1)."""
        self.state = S.SWITCH_ON_DISABLED

    def command(self, cw: int) -> None:
        """A controlword (by SDO at once, by a synchronous RPDO at SYNC): CiA 402 transitions 2-16."""
        previous, self.controlword = self.controlword, cw
        state = self.state
        if state is S.OPERATION_ENABLED and cw & 0x8F == 0x0F:
            return                                                            # the cyclic case: stay
        if state is S.FAULT:
            if cw & ob.CW_FAULT_RESET and not previous & ob.CW_FAULT_RESET:
                self.fault_reset()                                            # 15
            return
        if state in (S.FAULT_REACTION_ACTIVE, S.NOT_READY_TO_SWITCH_ON) or cw & ob.CW_FAULT_RESET:
            return
        if not cw & 0x02:                                                     # disable voltage
            if state in (S.READY_TO_SWITCH_ON, S.SWITCHED_ON, S.OPERATION_ENABLED, S.QUICK_STOP_ACTIVE):
                self.state = S.SWITCH_ON_DISABLED                             # 7, 9, 10, 12
            return
        if not cw & 0x04:                                                     # quick stop
            if state in (S.READY_TO_SWITCH_ON, S.SWITCHED_ON):
                self.state = S.SWITCH_ON_DISABLED                             # 7, 10
            elif state is S.OPERATION_ENABLED:
                self.quick_stop()                                             # 11
            return
        if not cw & 0x01:                                                     # shutdown
            if state in (S.SWITCH_ON_DISABLED, S.SWITCHED_ON, S.OPERATION_ENABLED):
                self.state = S.READY_TO_SWITCH_ON                             # 2, 6, 8
            return
        enable = bool(cw & 0x08)
        if state is S.READY_TO_SWITCH_ON:
            self._enter(S.OPERATION_ENABLED if enable else S.SWITCHED_ON)     # 3 (+ 4)
        elif state is S.SWITCHED_ON and enable:
            self._enter(S.OPERATION_ENABLED)                                  # 4
        elif state is S.OPERATION_ENABLED and not enable:
            self.state = S.SWITCHED_ON                                        # 5
        elif state is S.QUICK_STOP_ACTIVE and enable and 5 <= self.quick_stop_option <= 8:
            self._enter(S.OPERATION_ENABLED)                                  # 16

    def _enter(self, state: S) -> None:
        if state is S.OPERATION_ENABLED:
            self.following_s = 0.0
        self.state = state

    def quick_stop(self) -> None:
        """Torque to zero; stay in QUICK STOP ACTIVE for option codes 5-8, else on to SWITCH ON DISABLED."""
        self.quick_stops += 1
        self.state = S.QUICK_STOP_ACTIVE if 5 <= self.quick_stop_option <= 8 else S.SWITCH_ON_DISABLED

    def trip(self, code: int, register: int = ob.ERR_GENERIC | ob.ERR_PROFILE, *, brake: bool = False) -> None:
        """Fault (transitions 13, 14): the error code latched, an EMCY sent, torque off - or, for
        the drive's own limits (``brake``), FAULT REACTION ACTIVE first: braking to standstill
        (``drivers.drive_limits``), then FAULT."""
        if self.state in (S.FAULT, S.FAULT_REACTION_ACTIVE):
            return
        self.state = S.FAULT_REACTION_ACTIVE if brake else S.FAULT
        self.error_code = code
        self.tripped_at_s = self.drive.now()
        self.node.emcy.send(code, register)

    def fault_reset(self) -> None:
        self.state = S.SWITCH_ON_DISABLED
        self.error_code = 0
        self.master_lost = False
        self.node.emcy.reset()

    # ------------------------------------------------------------------ cyclic

    @property
    def operational(self) -> bool:
        return self.node.nmt.state == "OPERATIONAL"

    def on_rpdo(self, can_id: int, data: bytearray) -> None:
        if not self.operational:
            return                                   # PDOs only in OPERATIONAL
        for pdo in self.rpdos:
            if pdo.cob_id == can_id and pdo.enabled and len(data) >= pdo.codec.size:
                if pdo.trans_type <= 240:
                    pdo.pending = bytes(data)          # synchronous: acted on at the next SYNC
                else:
                    self._apply(pdo, bytes(data))

    def apply_pending(self) -> None:
        for pdo in self.rpdos:
            if pdo.pending is not None:
                data, pdo.pending = pdo.pending, None
                self._apply(pdo, data)

    def _apply(self, pdo: PdoLayout, data: bytes) -> None:
        for (index, subindex), value in zip(pdo.entries, pdo.codec.unpack_from(data)):
            if index == ob.CONTROLWORD:
                self.command(value)
            elif index == ob.TARGET_TORQUE:
                self.target_torque = value
            elif index == ob.TARGET_POSITION:
                self.target_position = value

    def demand_volts(self) -> float:
        """The voltage the plant gets over the next period: u = τ/K, τ = clip(0x6071, ±0x6072)‰ · 0x6076;
        in FAULT REACTION ACTIVE the braking voltage, until the joint stands (then FAULT, 0 V)."""
        if self.state is S.FAULT_REACTION_ACTIVE:
            brake = self.drive.limits.braking_volts(self.joint, self.omega)
            self.torque_actual = 0
            if brake is None:
                self.state = S.FAULT                                      # transition 14
                return 0.0
            return brake
        if self.state is not S.OPERATION_ENABLED or self.mode != ob.MODE_CST:
            self.torque_actual = 0
            self.limited = False
            return 0.0
        demand = self.target_torque
        limit = self.max_torque
        self.limited = abs(demand) > limit
        demand = max(-limit, min(limit, demand))
        self.torque_actual = demand
        return demand * 1e-3 * self.rated_torque_Nm / self.torque_constant

    def supervise(self, period_s: float, now: float) -> None:
        """After a period: the drive's own limits (braking envelope, velocity: ``drivers.drive_limits``),
        software position limits 0x607D, the following error, the master's heartbeat."""
        if self.state is S.OPERATION_ENABLED:
            pos = self.position_unwrapped
            breach = self.drive.limits.breach(self.joint, self.theta, self.omega)
            if breach is FaultCode.VELOCITY_LIMIT:
                self.trip(ob.EMCY_VELOCITY, brake=True)
            elif breach is not None or (self.position_min < self.position_max
                                        and not self.position_min <= pos <= self.position_max):
                self.trip(ob.EMCY_REFERENCE_LIMIT, brake=True)
            elif self.following_window != ob.FOLLOWING_ERROR_OFF:
                if abs(pos - self.target_position) > self.following_window:
                    self.following_s += period_s
                    if self.following_s >= self.following_timeout_s - 1e-9:
                        self.trip(ob.EMCY_FOLLOWING_ERROR)
                else:
                    self.following_s = 0.0
        self.check_master(now)

    def check_master(self, now: float) -> None:
        seen = self.master_heartbeat_at
        if seen is None or self.master_timeout_s <= 0.0 or self.master_lost:
            return
        if now - seen > self.master_timeout_s + 1e-9:
            self.master_lost = True
            if self.state is S.OPERATION_ENABLED and self.abort_option == 1:
                self.trip(ob.EMCY_HEARTBEAT, ob.ERR_GENERIC | ob.ERR_COMMUNICATION)
                return
            self.node.emcy.send(ob.EMCY_HEARTBEAT, ob.ERR_GENERIC | ob.ERR_COMMUNICATION)
            if self.state is S.OPERATION_ENABLED and self.abort_option == 2:
                self.state = S.SWITCH_ON_DISABLED
            elif self.state is S.OPERATION_ENABLED and self.abort_option == 3:
                self.quick_stop()

    @property
    def theta(self) -> float:
        """The drive's own position reading (rad), from its encoder count."""
        return self.position_unwrapped / self.counts_per_rad

    @property
    def omega(self) -> float:
        """The drive's own velocity reading (rad/s), at the resolution of 0x606C."""
        return self.velocity / self.counts_per_rad

    def sample(self, counts: int, theta: float, omega: float) -> None:
        self.position = counts - (1 << 32) if counts >= 1 << 31 else counts
        self.position_unwrapped = int(math.floor(theta * self.counts_per_rad))
        self.velocity = int(round(omega * self.counts_per_rad))


    def send_tpdos(self) -> None:
        for pdo in self.tpdos:
            if not (pdo.enabled and pdo.entries and 1 <= pdo.trans_type <= 240):
                continue
            pdo.syncs += 1
            if pdo.syncs < pdo.trans_type:
                continue
            pdo.syncs = 0
            pdo.codec.pack_into(pdo.frame.data, 0, *[get() for get in pdo.getters])
            self.drive.send(pdo.frame)


class EmulatedDrive:
    """The emulated CiA 402 drive: n axes (nodes) on one bus around one simulated plant."""

    def __init__(self, robot: dict, bus: can.BusABC, node_ids: list[int], *, eds: str | None = None,
                 rated_torque_mNm: list[int] | None = None, substeps: int = 4, noise_counts: float = 0.0,
                 seed: int = 0, initial_deg: list[float] | None = None, heartbeat_ms: int = 100,
                 wall_clock: bool = False, ignore_writes: list[int] | None = None,
                 fault: str = "none", fault_joint: int = 1, fault_at_s: float = 1.0,
                 fault_emcy_code: int = 0x2310, limits: DriveLimits | None = None) -> None:
        if robot["encoder"]["counter_bits"] > 32:
            raise ConfigError("position actual 0x6064 is INTEGER32: counters of up to 32 bits, got "
                              f"{robot['encoder']['counter_bits']}", "robot.encoder.counter_bits")
        self.bus = bus
        self.limits = limits or DriveLimits(robot)      # enforced whatever the master configures
        self.network = ClockedNetwork(bus)
        self.wall_clock = wall_clock
        self.plant = plant_for_driver(robot, substeps, noise_counts, seed, initial_deg)
        self.period_s = self.plant.period_s
        rated = rated_torque_mNm or default_rated_torque_mNm(robot)
        cpr = np.asarray(robot["encoder"]["counts_per_rev"], dtype=np.float64) / (2 * math.pi)
        self._watch: dict[int, list[Axis]] = {}
        self.axes: list[Axis] = []
        for joint, node_id in enumerate(node_ids):
            axis = Axis(self, joint, node_id, str(eds or EDS_PATH), rated[joint],
                        robot["actuator"]["torque_per_volt_Nm_per_V"][joint], cpr[joint], heartbeat_ms,
                        set(ignore_writes or ()))
            self.axes.append(axis)
            self.network.add_node(axis.node)
        self.network.fast[ob.SYNC_COB_ID] = self.on_sync
        self.network.on_bad_frame = self._on_bad_frame      # a drive ignores what it cannot decode
        self._volts = np.zeros(len(self.axes))
        self._counts = np.zeros(len(self.axes), dtype=np.int64)
        self._stepping = False
        self.fault = fault
        self.fault_joint = fault_joint - 1
        self.fault_at_ticks = int(round(fault_at_s / self.period_s))
        self.fault_emcy_code = fault_emcy_code
        self.fault_done = False
        self.counters = {"syncs": 0, "steps": 0, "frames_sent": 0, "send_failures": 0, "frames_malformed": 0}

    # ------------------------------------------------------------------ set-up

    def start(self) -> None:
        """Power on every axis: boot-up message, PRE-OPERATIONAL, its heartbeat, SWITCH ON DISABLED."""
        for axis in self.axes:
            axis.node.nmt.state = "INITIALISING"        # sends the boot-up message
            axis.node.nmt.state = "PRE-OPERATIONAL"     # starts the producer heartbeat 0x1017
            axis.boot()

    def watch_master(self, axis: Axis) -> None:
        """(Re)subscribe the consumer heartbeat 0x1016 of ``axis``."""
        for cob, axes in list(self._watch.items()):
            if axis in axes:
                axes.remove(axis)
                if not axes:
                    self.network.unsubscribe(cob, self._on_master_heartbeat)
                    del self._watch[cob]
        if axis.master_id and axis.master_timeout_s > 0:
            cob = ob.heartbeat_cob_id(axis.master_id)
            if cob not in self._watch:
                self._watch[cob] = []
                self.network.subscribe(cob, self._on_master_heartbeat)
            self._watch[cob].append(axis)
            axis.master_heartbeat_at = None

    def _on_master_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        now = self.now()
        for axis in self._watch.get(can_id, ()):
            axis.master_heartbeat_at = now
            axis.master_lost = False

    def _on_bad_frame(self, can_id: int, data: bytes, exc: Exception) -> None:
        self.counters["frames_malformed"] += 1

    def now(self) -> float:
        return time.monotonic() if self.wall_clock else self.plant.time_s

    # ------------------------------------------------------------------ running

    def service(self) -> int:
        """Handle every frame waiting (lockstep: called from the controller's thread)."""
        return self.network.poll(0.0)

    def run(self, stop: threading.Event, poll_s: float = 0.002) -> None:
        """Serve on the wall clock until ``stop`` is set (own thread or process)."""
        while not stop.is_set():
            self.network.poll(poll_s, limit=32)        # a controller sending flat out must not starve
            now = time.monotonic()                     # the heartbeat and the master watch
            self.network.run_clock(now)
            for axis in self.axes:
                axis.check_master(now)

    def on_sync(self, data: bytearray) -> None:
        self.counters["syncs"] += 1
        axes = [axis for axis in self.axes if axis.operational]
        for axis in axes:
            axis.apply_pending()
        stepping = bool(axes)
        if stepping and self._stepping:
            volts = self._volts
            for j, axis in enumerate(self.axes):
                volts[j] = axis.demand_volts()
            self.plant.step(volts)
            self.counters["steps"] += 1
            now = self.now()
            for axis in axes:
                axis.supervise(self.period_s, now)
            self._inject()
        self._stepping = stepping
        self.plant.read_counts(self._counts)
        theta, omega = self.plant.theta, self.plant.velocity
        for j, axis in enumerate(self.axes):
            axis.sample(int(self._counts[j]), float(theta[j]), float(omega[j]))
        for axis in axes:
            axis.send_tpdos()
        if not self.wall_clock:
            self.network.run_clock(self.plant.time_s)

    def _inject(self) -> None:
        """Seeded fault injection at a simulated time (tests and demonstrations)."""
        if self.fault == "none" or self.fault_done or self.plant.ticks < self.fault_at_ticks:
            return
        self.fault_done = True
        axis = self.axes[self.fault_joint]
        if self.fault == "emcy":
            axis.trip(self.fault_emcy_code)
        elif self.fault == "drop_out":
            axis.state = S.SWITCH_ON_DISABLED           # e.g. safe torque off: no EMCY, just gone
        elif self.fault == "quick_stop":
            axis.quick_stop()                          # the drive's own quick-stop input
        elif self.fault == "heartbeat_loss":
            axis.node.nmt.stop_heartbeat()
        elif self.fault == "silent":
            self.network.mute = True

    def send(self, frame: can.Message) -> None:
        if self.network.mute:
            return
        try:
            self.bus.send(frame)
            self.counters["frames_sent"] += 1
        except can.CanError:
            self.counters["send_failures"] += 1

    def shutdown(self) -> None:
        for task in list(self.network.tasks):
            task.stop()
        self.bus.shutdown()


def drive_from_options(robot: dict, bus: can.BusABC, opts: dict, *, wall_clock: bool) -> EmulatedDrive:
    """The emulated drive the validated ``driver.options`` of the cia402 driver describe."""
    return EmulatedDrive(robot, bus, opts["node_ids"], eds=opts["drive_eds"],
                         rated_torque_mNm=opts["drive_rated_torque_mNm"], substeps=opts["substeps"],
                         noise_counts=opts["noise_counts"], seed=opts["seed"], initial_deg=opts["initial_deg"],
                         heartbeat_ms=opts["drive_heartbeat_ms"], wall_clock=wall_clock,
                         ignore_writes=opts["drive_ignore_writes"], fault=opts["drive_fault"],
                         fault_joint=opts["drive_fault_joint"], fault_at_s=opts["drive_fault_at_s"],
                         fault_emcy_code=opts["drive_fault_emcy_code"],
                         limits=DriveLimits.from_options(robot, None, opts))


def serve(cfg: dict, interface: str | None = None, channel: str | None = None, bitrate: int | None = None,
          stop: threading.Event | None = None) -> int:
    """Entry point ``servostack.simulated_drives: cia402``: the emulated drive until SIGINT/SIGTERM.

    ``cfg`` is a validated config; its ``driver.options`` (when ``driver.name`` is ``cia402``) give the
    node ids, the plant and the drive's options; ``interface``/``channel``/``bitrate`` override them."""
    from drivers.cia402.options import validate

    robot = cfg["robot"]
    driver = cfg.get("driver", {})
    opts = validate(dict(driver.get("options", {})) if driver.get("name") == "cia402" else {}, robot)
    interface, channel = interface or opts["interface"], channel or opts["channel"]
    bus = open_bus(interface, channel, bitrate or opts["bitrate"])
    return serve_until_stopped(
        bus, lambda b: drive_from_options(robot, b, opts, wall_clock=True),
        lambda drive: (f"emulated CiA 402 drive: nodes {', '.join(str(a.node.id) for a in drive.axes)} on "
                       f"{interface} {channel}, heartbeat {opts['drive_heartbeat_ms']} ms"), stop)
