"""``Cia402ServoIO``: the ServoIO contract over CiA 402 drives in cyclic synchronous torque mode,
built on python-canopen (``RemoteNode``: SDO client, PDO maps, NMT master, heartbeat and EMCY
consumers), one node per joint.

Life cycle (the hooks of :class:`stack.servoio.ServoIO`):

* ``_open``: bus and network up; each node answers an SDO read of 0x1000 (a CiA 402 device, 0x0192)
  and supports CST (0x6502 bit 9); NMT PRE-OPERATIONAL; SDO writes of 0x6060 = 10, 0x1006, 0x60C2,
  0x1017, 0x1016, 0x6007, 0x605A, 0x6072, 0x607D, 0x6065, 0x6066 (and 0x6076 if given); the PDO maps
  (RPDO1 = controlword + target torque, TPDO1 = statusword + position actual, TPDO2 = velocity
  actual, all synchronous); every write read back -- one that did not stick refuses ``enable``;
* ``_enable``: NMT OPERATIONAL, then the state machine walked by SDO, each step confirmed by the
  statusword: SWITCH ON DISABLED → READY TO SWITCH ON → SWITCHED ON → OPERATION ENABLED;
* ``_write(volts)``: per mille target torque = round(1000 · K · u / rated torque) in each node's
  RPDO1, then one SYNC: the drives apply the torque and answer with their TPDOs;
* ``_read``: the TPDOs answering the last SYNC (lockstep: already there; wall clock: waited for up to
  ``feedback_timeout_s``); statusword FAULT or leaving OPERATION ENABLED, any EMCY, a heartbeat
  silent for ``heartbeat_timeout_s`` (DRIVE_TIMEOUT) or an NMT state other than OPERATIONAL are
  reported as faults with the CANopen code in the detail;
* ``_disable``: quick stop (controlword 0x0002) then disable voltage, by SDO;
* ``_reset_fault``: a fault-reset edge (controlword bit 7) on every node in FAULT.

Clocks: with the emulated drive in process (the default on python-can's ``virtual`` bus) the
exchange is lockstep (:class:`drivers.cia402.network.LockstepNetwork`: deterministic, heartbeats on
simulated time); otherwise python-canopen's notifier thread receives and the loop paces on the clock.
"""
from __future__ import annotations

import math
import struct
import threading
import time

import can
import canopen
from can.broadcastmanager import ThreadBasedCyclicSendTask
import numpy as np
from canopen.sdo import SdoAbortedError, SdoCommunicationError

from drivers.can.bus import Frame, open_bus
from drivers.cia402 import objects as ob
from drivers.cia402.busload import cyclic_load
from drivers.cia402.drive import EDS_PATH, EmulatedDrive, drive_from_options
from drivers.cia402.network import LockstepNetwork
from drivers.serving import DriveThread
from stack.errors import ConfigError, DriveError
from stack.servoio import Fault, FaultCode, Feedback, ServoIO, ServoSpec

S = ob.State
RPDO1 = [(ob.CONTROLWORD, 0, 16), (ob.TARGET_TORQUE, 0, 16)]
TPDO1 = [(ob.STATUSWORD, 0, 16), (ob.POSITION_ACTUAL, 0, 32)]
TPDO2 = [(ob.VELOCITY_ACTUAL, 0, 32)]
RPDO1_CODEC, TPDO1_CODEC, TPDO2_CODEC = struct.Struct("<Hh"), struct.Struct("<Hi"), struct.Struct("<i")
WALK = [(ob.CW_SHUTDOWN, S.READY_TO_SWITCH_ON), (ob.CW_SWITCH_ON, S.SWITCHED_ON),
        (ob.CW_ENABLE_OPERATION, S.OPERATION_ENABLED)]


class Cia402ServoIO(ServoIO):
    """ServoIO over CiA 402 drives (CST), one CANopen node per joint."""

    def __init__(self, robot: dict, options: dict) -> None:
        self.robot = robot
        self.options = options
        self.spec = ServoSpec.from_robot(robot)
        super().__init__()
        n = self.spec.joints
        self.node_ids: list[int] = list(options["node_ids"])
        k = options["torque_per_volt_Nm_per_V"] or robot["actuator"]["torque_per_volt_Nm_per_V"]
        self.torque_per_volt = np.asarray(k, dtype=np.float64)
        self.lockstep = options["emulated_drive"] and not options["realtime"]
        self.load = cyclic_load(n, self.spec.period_s, options["bitrate"], options["velocity_every_syncs"],
                                options["heartbeat_ms"], options["master_heartbeat_ms"])
        self.bus: can.BusABC | None = None
        self.network: canopen.Network | None = None
        self.nodes: list[canopen.RemoteNode] = []
        self.drive: EmulatedDrive | None = None
        self._drive_thread: DriveThread | None = None
        self._master_heartbeat: object | None = None
        self._mask = (1 << self.spec.counter_bits) - 1
        self.rated_torque_Nm = np.zeros(n)
        self.per_mille_per_volt = np.zeros(n)      # 1000 K / rated torque
        self.max_torque_per_mille = [0] * n
        self.statusword = [0] * n
        self.position = [0] * n                     # 0x6064 as received
        self.velocity_actual = np.zeros(n)          # 0x606C, counts/s, recorded
        self._got_tick = [-1] * n
        self._fresh = np.zeros(n, dtype=bool)
        self._feedback = Feedback(time_s=0.0, counts=np.zeros(n, dtype=np.int64), fault=None, fresh=self._fresh)
        self._rpdo = [Frame(arbitration_id=ob.rpdo_cob_id(node, 1), is_extended_id=False, data=bytearray(4))
                      for node in self.node_ids]
        self._sync = Frame(arbitration_id=ob.SYNC_COB_ID, is_extended_id=False, data=bytearray())
        self._heartbeat = Frame(arbitration_id=ob.heartbeat_cob_id(options["master_node_id"]),
                                is_extended_id=False, data=bytearray([int(ob.Nmt.OPERATIONAL)]))
        self._cw = [ob.CW_DISABLE_VOLTAGE] * n
        self._pm = [0] * n
        self._tick = 0
        self._syncs = 0
        self._heartbeat_every = max(1, int(round(options["master_heartbeat_ms"] * 1e-3 / self.spec.period_s)))
        self._hb_timeout_ticks = int(math.ceil(options["heartbeat_timeout_s"] / self.spec.period_s))
        self._arrived = threading.Event()
        self._pending = 0
        self._lock = threading.Lock()
        self._cyclic = False
        self._refused: list[str] = []
        self._reset_session()
        self.counters = {"syncs": 0, "tpdos": 0, "tpdos_missed": 0, "tpdos_extra": 0, "tpdos_malformed": 0,
                         "foreign_frames": 0, "emcy": 0, "heartbeats": 0, "sdo_writes_verified": 0,
                         "send_failures": 0}

    def _reset_session(self) -> None:
        n = self.spec.joints
        self._emcy: list[canopen.emcy.EmcyError | None] = [None] * n
        self._heard_tick = [0] * n
        self._heard_wall = [time.monotonic()] * n
        self._nmt_state = [int(ob.Nmt.PRE_OPERATIONAL)] * n
        self._drive_fault: Fault | None = None

    # ------------------------------------------------------------------ open: bus, presence, configuration

    def _open(self) -> None:
        opts = self.options
        self._reset_session()
        self.bus = open_bus(opts["interface"], opts["channel"], opts["bitrate"])
        try:
            self._start_network()
            for joint, node_id in enumerate(self.node_ids):
                eds = opts["eds"][joint] if opts["eds"] else str(EDS_PATH)
                try:
                    node = canopen.RemoteNode(node_id, eds)
                except Exception as exc:  # a missing or unreadable EDS
                    raise ConfigError(f"cannot read the EDS {eds!r}: {exc}",
                                      f"driver.options.eds[{joint}]") from None
                node.sdo.RESPONSE_TIMEOUT = opts["sdo_timeout_s"]
                self.network.add_node(node)
                self.nodes.append(node)
                node.emcy.add_callback(lambda emcy, j=joint: self._on_emcy(j, emcy))
                node.nmt.add_heartbeat_callback(lambda state, j=joint: self._on_heartbeat(j, state))
            for joint, node in enumerate(self.nodes):
                self._check_device(joint, node)
            for node in self.nodes:
                node.nmt.state = "PRE-OPERATIONAL"
            self._refused = []
            for joint, node in enumerate(self.nodes):
                self._configure(joint, node)
                self._map_pdos(joint, node)
            self._start_master_heartbeat()
        except BaseException:
            self._release()
            raise

    def _start_network(self) -> None:
        opts = self.options
        if opts["emulated_drive"]:
            drive_bus = open_bus(opts["interface"], opts["channel"], opts["bitrate"])
            try:
                self.drive = drive_from_options(self.robot, drive_bus, opts, wall_clock=not self.lockstep)
            except BaseException:
                drive_bus.shutdown()
                raise
        if self.lockstep:
            self.network = LockstepNetwork(self.bus, self.drive.service)
            self.network.on_bad_frame = self._on_bad_frame
            self.drive.start()
            self.network.pump()
        else:
            self.network = canopen.Network(self.bus)
            self.network.connect()
            if self.drive is not None:
                self._drive_thread = DriveThread(self.drive, name="cia402-drive")
                self._drive_thread.start()

    def _check_device(self, joint: int, node: canopen.RemoteNode) -> None:
        """Present (SDO answered within presence_timeout_s), a CiA 402 device, CST supported."""
        opts = self.options
        deadline = time.monotonic() + opts["presence_timeout_s"]
        while True:
            try:
                device = node.sdo[ob.DEVICE_TYPE].raw
                break
            except SdoCommunicationError:
                if time.monotonic() >= deadline:
                    raise DriveError(
                        f"CiA 402 node {node.id} does not answer SDO on {opts['interface']} {opts['channel']} "
                        f"within {opts['presence_timeout_s']:g} s (is the drive powered and its node id "
                        f"{node.id}? try 'servostack drive CONFIG --protocol cia402')") from None
        if device & 0xFFFF != ob.DEVICE_PROFILE_402:
            raise DriveError(f"node {node.id} is not a CiA 402 drive: device type 0x1000 = 0x{device:08X}")
        modes = self._sdo_read(node, ob.SUPPORTED_DRIVE_MODES)
        if not modes & ob.SUPPORTED_CST:
            raise DriveError(f"node {node.id} does not support cyclic synchronous torque (0x6502 = 0x{modes:08X})")

    def _configuration(self, joint: int) -> list[tuple[int, int, int, str]]:
        """(index, subindex, value, name) written to each node at open, then read back."""
        opts, spec = self.options, self.spec
        value, index = ob.interpolation_period(spec.period_s)
        window = opts["following_error_window_counts"]
        limits = opts["position_limit_counts"]
        lo, hi = limits[joint] if limits else (-(1 << 31), (1 << 31) - 1)
        writes = [
            (ob.MODES_OF_OPERATION, 0, ob.MODE_CST, "modes of operation (CST)"),
            (ob.COMM_CYCLE_PERIOD, 0, int(round(spec.period_s * 1e6)), "communication cycle period (µs)"),
            (ob.INTERPOLATION_PERIOD, 1, value, "interpolation time period value"),
            (ob.INTERPOLATION_PERIOD, 2, index, "interpolation time index"),
            (ob.PRODUCER_HEARTBEAT, 0, opts["heartbeat_ms"], "producer heartbeat time (ms)"),
            (ob.CONSUMER_HEARTBEAT, 1, opts["master_node_id"] << 16 | opts["master_timeout_ms"],
             "consumer heartbeat time (master id, ms)"),
            (ob.ABORT_CONNECTION_OPTION, 0, opts["abort_connection_option"], "abort connection option code"),
            (ob.QUICK_STOP_OPTION, 0, opts["quick_stop_option"], "quick stop option code"),
            (ob.SOFTWARE_POSITION_LIMIT, 1, lo, "software position limit min"),
            (ob.SOFTWARE_POSITION_LIMIT, 2, hi, "software position limit max"),
            (ob.FOLLOWING_ERROR_WINDOW, 0, window[joint] if window else ob.FOLLOWING_ERROR_OFF,
             "following error window"),
            (ob.FOLLOWING_ERROR_TIMEOUT, 0, opts["following_error_timeout_ms"], "following error time out (ms)"),
            (ob.TARGET_TORQUE, 0, 0, "target torque"),
        ]
        if opts["rated_torque_mNm"]:
            writes.insert(1, (ob.RATED_TORQUE, 0, opts["rated_torque_mNm"][joint], "motor rated torque (mNm)"))
        return writes

    def _configure(self, joint: int, node: canopen.RemoteNode) -> None:
        """SDO writes, each read back; the scaling from the rated torque the drive then reports."""
        for index, sub, value, name in self._configuration(joint):
            self._sdo_write(node, index, sub, value, name)
        rated = self._sdo_read(node, ob.RATED_TORQUE)
        if rated <= 0:
            self._refused.append(f"node {node.id}: motor rated torque 0x6076 is {rated} mNm")
            rated = 1
        self.rated_torque_Nm[joint] = rated * 1e-3
        self.per_mille_per_volt[joint] = 1000.0 * self.torque_per_volt[joint] / self.rated_torque_Nm[joint]
        self._scale = self.per_mille_per_volt.tolist()
        max_pm = int(math.ceil(self.spec.volt_limit[joint] * self.per_mille_per_volt[joint] - 1e-9))
        if self.options["max_torque_per_mille"]:
            max_pm = self.options["max_torque_per_mille"][joint]
        if max_pm > 32767:
            raise ConfigError(f"volt_limit_V[{joint}] = {self.spec.volt_limit[joint]:g} V maps to {max_pm} ‰ of "
                              f"the rated torque {rated} mNm, beyond the INTEGER16 target torque 0x6071",
                              "robot.volt_limit_V")
        self.max_torque_per_mille[joint] = max_pm
        self._sdo_write(node, ob.MAX_TORQUE, 0, max_pm, "max torque (‰)")
        display = self._sdo_read(node, ob.MODES_DISPLAY)
        if display != ob.MODE_CST:
            self._refused.append(f"node {node.id}: modes of operation display 0x6061 is {display}, not 10 (CST)")

    def _sdo_write(self, node: canopen.RemoteNode, index: int, sub: int, value: int, name: str) -> None:
        try:
            target = node.sdo[index][sub] if sub else node.sdo[index]
            target.raw = value
            back = target.raw
        except SdoAbortedError as exc:
            raise DriveError(f"node {node.id} refused 0x{index:04X}:{sub:02X} {name} = {value}: "
                             f"SDO abort 0x{exc.code:08X}") from None
        except SdoCommunicationError as exc:
            raise DriveError(f"node {node.id}: no SDO answer writing 0x{index:04X}:{sub:02X} {name}: {exc}") from None
        if back != value:
            self._refused.append(f"node {node.id}: 0x{index:04X}:{sub:02X} {name} written {value}, reads {back}")
        else:
            self.counters["sdo_writes_verified"] += 1

    def _sdo_read(self, node: canopen.RemoteNode, index: int, sub: int = 0) -> int:
        try:
            return (node.sdo[index][sub] if sub else node.sdo[index]).raw
        except SdoAbortedError as exc:
            raise DriveError(f"node {node.id}: SDO read of 0x{index:04X}:{sub:02X} aborted 0x{exc.code:08X}") from None
        except SdoCommunicationError as exc:
            raise DriveError(f"node {node.id}: no SDO answer reading 0x{index:04X}:{sub:02X}: {exc}") from None

    def _map_pdos(self, joint: int, node: canopen.RemoteNode) -> None:
        """RPDO1, TPDO1, TPDO2 written through python-canopen's PDO maps, then read back and compared."""
        id_ = node.id
        wanted = {("rpdo", 1): (ob.rpdo_cob_id(id_, 1), 1, RPDO1),
                  ("tpdo", 1): (ob.tpdo_cob_id(id_, 1), 1, TPDO1),
                  ("tpdo", 2): (ob.tpdo_cob_id(id_, 2), self.options["velocity_every_syncs"], TPDO2)}
        try:
            node.rpdo.read()
            node.tpdo.read()
            for (kind, number), (cob_id, trans_type, entries) in wanted.items():
                pdo = getattr(node, kind)[number]
                pdo.clear()
                for index, sub, bits in entries:
                    pdo.add_variable(index, sub, bits)
                pdo.cob_id, pdo.trans_type, pdo.enabled = cob_id, trans_type, True
                pdo.save()
            for pdo in node.rpdo.values():          # every other PDO off: nothing unplanned on the bus
                if pdo not in (node.rpdo[1],) and pdo.enabled:
                    pdo.enabled = False
                    pdo.save()
            for number, pdo in node.tpdo.items():
                if number not in (1, 2) and pdo.enabled:
                    pdo.enabled = False
                    pdo.save()
            node.rpdo.read()
            node.tpdo.read()                        # the read-back: save() can leave a map unchanged, silently
        except SdoAbortedError as exc:
            raise DriveError(f"node {id_} refused the PDO mapping: SDO abort 0x{exc.code:08X}") from None
        except SdoCommunicationError as exc:
            raise DriveError(f"node {id_}: no SDO answer while mapping PDOs: {exc}") from None
        for (kind, number), (cob_id, trans_type, entries) in wanted.items():
            pdo = getattr(node, kind)[number]
            got = [(v.index, v.subindex, v.length) for v in pdo.map]
            if got != entries or pdo.cob_id != cob_id or pdo.trans_type != trans_type or not pdo.enabled:
                self._refused.append(
                    f"node {id_}: {kind.upper()}{number} reads back COB-ID 0x{pdo.cob_id:X}, type {pdo.trans_type}, "
                    f"{'enabled' if pdo.enabled else 'disabled'}, map "
                    f"{[f'0x{i:04X}:{s:02X}/{b}' for i, s, b in got]}; wanted COB-ID 0x{cob_id:X}, type "
                    f"{trans_type}, map {[f'0x{i:04X}:{s:02X}/{b}' for i, s, b in entries]}")
        # what only this master sends - SYNC, this node's RPDO - heard on the bus is another sender's
        # (a bus does not hand a node its own frames back: python-can's receive_own_messages is off)
        foreign = {ob.SYNC_COB_ID: "SYNC", node.rpdo[1].cob_id: f"RPDO1 of node {id_}"}
        if self.lockstep:           # the hot path: straight from the poll, not through the PdoMap
            self.network.fast[node.tpdo[1].cob_id] = lambda data, j=joint: self._on_tpdo1(j, data)
            self.network.fast[node.tpdo[2].cob_id] = lambda data, j=joint: self._on_tpdo2(j, data)
            for cob_id, what in foreign.items():
                self.network.fast[cob_id] = lambda data, c=cob_id, w=what: self._on_foreign(w, c)
        else:
            node.tpdo[1].add_callback(lambda pdo, j=joint: self._on_tpdo1(j, pdo.data))
            node.tpdo[2].add_callback(lambda pdo, j=joint: self._on_tpdo2(j, pdo.data))
            for cob_id, what in foreign.items():
                self.network.subscribe(cob_id, lambda c, data, ts, w=what: self._on_foreign(w, c))

    def _start_master_heartbeat(self) -> None:
        if self.lockstep:
            self._send(self._heartbeat)
            self.network.pump()
        else:   # a thread, not the adapter's own cyclic sender (SocketCAN's needs the can-bcm module)
            self._master_heartbeat = ThreadBasedCyclicSendTask(
                self.bus, self.network.send_lock, self._heartbeat, self.options["master_heartbeat_ms"] * 1e-3,
                on_error=lambda exc: True)

    # ------------------------------------------------------------------ enable: the state machine, by SDO

    def _enable(self) -> None:
        if self._refused:
            raise DriveError("drive configuration did not stick, refusing to enable: " + "; ".join(self._refused))
        for node in self.nodes:
            state = ob.decode_state(self._sdo_read(node, ob.STATUSWORD))
            if state in (S.FAULT, S.FAULT_REACTION_ACTIVE):
                code = self._sdo_read(node, ob.ERROR_CODE)
                raise DriveError(f"node {node.id} is in FAULT (error code 0x603F = 0x{code:04X}); "
                                 "reset_fault() first")
        self._pm = [0] * len(self.nodes)
        for joint, node in enumerate(self.nodes):
            node.nmt.state = "OPERATIONAL"
            self._nmt_state[joint] = int(ob.Nmt.OPERATIONAL)
        for joint, node in enumerate(self.nodes):
            self._walk(joint, node)
        now = time.monotonic()
        self._heard_tick = [self._tick] * len(self.nodes)
        self._heard_wall = [now] * len(self.nodes)
        self._drive_fault = None
        self._emcy = [None] * len(self.nodes)
        self._cyclic = True
        if self._syncs == 0:
            self._send_sync()                 # the drives sample: the first read has its TPDOs

    def _walk(self, joint: int, node: canopen.RemoteNode) -> None:
        """SWITCH ON DISABLED → READY TO SWITCH ON → SWITCHED ON → OPERATION ENABLED, each confirmed."""
        state = ob.decode_state(self._sdo_read(node, ob.STATUSWORD))
        if state is S.OPERATION_ENABLED:
            self._cw[joint] = ob.CW_ENABLE_OPERATION
            return
        if state is S.QUICK_STOP_ACTIVE:
            self._command(joint, node, ob.CW_DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED)
        steps = WALK[[s for _, s in WALK].index(state) + 1:] if state in [s for _, s in WALK] else WALK
        for cw, target in steps:
            self._command(joint, node, cw, target)

    def _command(self, joint: int, node: canopen.RemoteNode, cw: int, target: ob.State) -> None:
        self._cw[joint] = cw
        try:
            node.sdo[ob.CONTROLWORD].raw = cw
        except (SdoAbortedError, SdoCommunicationError) as exc:
            raise DriveError(f"node {node.id}: controlword 0x{cw:04X} not accepted: {exc}") from None
        deadline = time.monotonic() + self.options["state_timeout_s"]
        while True:
            word = self._sdo_read(node, ob.STATUSWORD)
            if ob.decode_state(word) is target:
                return
            if time.monotonic() >= deadline:
                shown = ob.decode_state(word)
                raise DriveError(f"node {node.id} did not reach {target.label} after controlword 0x{cw:04X} "
                                 f"within {self.options['state_timeout_s']:g} s: statusword 0x{word:04X} "
                                 f"({shown.label if shown else 'no valid state'})")
            time.sleep(0.001)

    # ------------------------------------------------------------------ cyclic exchange

    def _write(self, volts: np.ndarray) -> None:
        if self.bus is None:
            return
        scale, limits, pm = self._scale, self.max_torque_per_mille, self._pm
        volts = volts.tolist()
        for joint, frame in enumerate(self._rpdo):
            value = round(volts[joint] * scale[joint])
            limit = limits[joint]
            value = limit if value > limit else -limit if value < -limit else value
            pm[joint] = value
            RPDO1_CODEC.pack_into(frame.data, 0, self._cw[joint], value)
            self._send(frame)
        self._tick += 1
        if self.lockstep and self._tick % self._heartbeat_every == 0:
            self._send(self._heartbeat)
        self._send_sync()

    def _send_sync(self) -> None:
        with self._lock:
            self._pending = len(self.nodes)
            self._arrived.clear()
        self._syncs += 1
        self.counters["syncs"] += 1
        self._send(self._sync)
        if self.lockstep:
            self.network.pump()

    def _send(self, frame: can.Message) -> None:
        try:
            self.bus.send(frame)
        except can.CanError as exc:
            self.counters["send_failures"] += 1
            self._latch(Fault(FaultCode.BUS, None, f"send of 0x{frame.arbitration_id:03X} failed: {exc}"))

    def _read(self) -> Feedback:
        fb = self._feedback
        fb.time_s = self._tick * self.spec.period_s
        if not self.lockstep and self._pending:
            self._arrived.wait(self.options["feedback_timeout_s"])
        tick, fresh, counts, mask = self._tick, self._fresh, fb.counts, self._mask
        for joint in range(len(self.nodes)):
            fresh[joint] = self._got_tick[joint] == tick
            counts[joint] = self.position[joint] & mask
            if not fresh[joint] and self._cyclic:
                self.counters["tpdos_missed"] += 1
        fb.fault = self._check() if self._cyclic else None
        return fb

    def _check(self) -> Fault | None:
        """The drives' own view, joint by joint: EMCY, statusword, heartbeat, NMT state."""
        if self._drive_fault is not None:
            return self._drive_fault
        tick, now = self._tick, time.monotonic()
        for joint, node in enumerate(self.nodes):
            fault = None
            emcy = self._emcy[joint]
            word = self.statusword[joint]
            if emcy is None and word & 0x6F == 0x27 and self._nmt_state[joint] == 5 and (
                    tick - self._heard_tick[joint] <= self._hb_timeout_ticks if self.lockstep
                    else now - self._heard_wall[joint] <= self.options["heartbeat_timeout_s"]):
                continue                              # the common case: enabled, heard, no EMCY
            state = ob.decode_state(word)
            if emcy is not None:
                fault = Fault(ob.fault_code_from_emcy(emcy.code), joint,
                              f"EMCY 0x{emcy.code:04X} ({emcy.get_desc() or 'no description'}), error register "
                              f"0x{emcy.register:02X}, from node {node.id}; statusword 0x{word:04X}")
            elif self._fresh[joint] and state in (S.FAULT, S.FAULT_REACTION_ACTIVE):
                fault = self._fault_without_emcy(joint, node, word)
            elif self._fresh[joint] and state is not S.OPERATION_ENABLED:
                code = FaultCode.ESTOP if state is S.QUICK_STOP_ACTIVE else FaultCode.DRIVE_INTERNAL
                fault = Fault(code, joint, f"node {node.id} left OPERATION ENABLED: statusword 0x{word:04X} "
                                           f"({state.label if state else 'no valid state'})")
            elif self._nmt_state[joint] != ob.Nmt.OPERATIONAL:
                nmt = self._nmt_state[joint]
                fault = Fault(FaultCode.PROTOCOL, joint, f"node {node.id} heartbeat reports NMT "
                              f"{'BOOT-UP' if nmt == 0 else ob.Nmt(nmt).name if nmt in ob.Nmt.__members__.values() else nmt}")
            elif (tick - self._heard_tick[joint] > self._hb_timeout_ticks if self.lockstep
                  else now - self._heard_wall[joint] > self.options["heartbeat_timeout_s"]):
                fault = Fault(FaultCode.DRIVE_TIMEOUT, joint,
                              f"no heartbeat from node {node.id} for "
                              f"{self.options['heartbeat_timeout_s'] * 1e3:g} ms (producer 0x1017 = "
                              f"{self.options['heartbeat_ms']} ms)")
            if fault is not None:
                self._drive_fault = fault
                return fault
        return None

    def _fault_without_emcy(self, joint: int, node: canopen.RemoteNode, word: int) -> Fault:
        """The statusword shows FAULT but no EMCY came: the error code 0x603F, read once by SDO."""
        try:
            code = node.sdo[ob.ERROR_CODE].raw
        except Exception as exc:  # noqa: BLE001 - the drive may not answer: report what we know
            return Fault(FaultCode.DRIVE_INTERNAL, joint, f"node {node.id} in FAULT: statusword 0x{word:04X}, "
                                                          f"error code 0x603F unreadable ({exc})")
        return Fault(ob.fault_code_from_emcy(code), joint,
                     f"node {node.id} in FAULT: statusword 0x{word:04X}, error code 0x603F = 0x{code:04X} (no EMCY)")

    # ------------------------------------------------------------------ callbacks (notifier thread or pump)

    def _on_tpdo1(self, joint: int, data: bytearray) -> None:
        if not self._pdo_length_ok(joint, "TPDO1", TPDO1_CODEC.size, data):
            return
        with self._lock:
            if self._got_tick[joint] == self._tick:
                # a second TPDO1 for one SYNC: someone else sends with the drive's COB-ID (spoofed
                # feedback).  Lockstep has no late frames, so it is a fault; on the wall clock a late
                # answer to the previous SYNC looks the same, so it is counted
                self.counters["tpdos_extra"] += 1
                if self.lockstep:
                    self._latch(Fault(FaultCode.PROTOCOL, joint, f"two TPDO1 from node {self.nodes[joint].id} "
                                                                 f"for one SYNC: another sender uses its COB-ID"))
                return
            word, position = TPDO1_CODEC.unpack_from(data)
            self.statusword[joint] = word
            self.position[joint] = position
            self.counters["tpdos"] += 1
            self._got_tick[joint] = self._tick
            self._pending -= 1
            if self._pending <= 0:
                self._arrived.set()

    def _on_tpdo2(self, joint: int, data: bytearray) -> None:
        if self._pdo_length_ok(joint, "TPDO2", TPDO2_CODEC.size, data):
            (self.velocity_actual[joint],) = TPDO2_CODEC.unpack_from(data)

    def _pdo_length_ok(self, joint: int, name: str, size: int, data: bytearray) -> bool:
        """A PDO shorter than its mapping cannot be decoded: PROTOCOL fault, naming the node and the
        bytes; a longer one is decoded from its mapped bytes and counted (CiA 301 EMCY 0x8220 case)."""
        if len(data) == size:
            return True
        self.counters["tpdos_malformed"] += 1
        if len(data) > size:
            return True
        self._latch(Fault(FaultCode.PROTOCOL, joint, f"{name} from node {self.nodes[joint].id} has {len(data)} "
                                                     f"bytes ({bytes(data).hex(' ') or 'none'}), its mapping {size}"))
        return False

    def _on_foreign(self, what: str, can_id: int) -> None:
        self.counters["foreign_frames"] += 1
        self._latch(Fault(FaultCode.PROTOCOL, None, f"a {what} (0x{can_id:03X}) from another sender on the bus: "
                                                    "a second master or a rogue node"))

    def _on_bad_frame(self, can_id: int, data: bytes, exc: Exception) -> None:
        """A frame python-canopen could not decode (a short EMCY, an empty heartbeat): PROTOCOL."""
        self._latch(Fault(FaultCode.PROTOCOL, None, f"malformed frame 0x{can_id:03X} ({len(data)} bytes: "
                                                    f"{bytes(data).hex(' ') or 'none'}): {exc}"))

    def _on_emcy(self, joint: int, emcy: canopen.emcy.EmcyError) -> None:
        self.counters["emcy"] += 1
        if emcy.code & 0xFF00 and self._emcy[joint] is None:
            self._emcy[joint] = emcy

    def _on_heartbeat(self, joint: int, state: int) -> None:
        self.counters["heartbeats"] += 1
        self._heard_tick[joint] = self._tick
        self._heard_wall[joint] = time.monotonic()
        self._nmt_state[joint] = state

    # ------------------------------------------------------------------ stop, reset, close

    def _disable(self) -> None:
        """Quick stop, then disable voltage, on every node by SDO; never raises (the drive may be gone)."""
        self._pm = [0] * len(self.nodes)
        self._cyclic = False
        for joint, node in enumerate(self.nodes):
            self._cw[joint] = ob.CW_DISABLE_VOLTAGE
            for cw in (ob.CW_QUICK_STOP, ob.CW_DISABLE_VOLTAGE):
                try:
                    node.sdo[ob.CONTROLWORD].raw = cw
                except Exception:  # noqa: BLE001 - a safe stop must not raise
                    break

    def _reset_fault(self) -> None:
        if self.lockstep:
            self._let_braking_axes_stand()
        for node in self.nodes:
            state = ob.decode_state(self._sdo_read(node, ob.STATUSWORD))
            if state is S.FAULT:
                node.sdo[ob.CONTROLWORD].raw = ob.CW_DISABLE_VOLTAGE
                node.sdo[ob.CONTROLWORD].raw = ob.CW_FAULT_RESET      # the rising edge of bit 7
                if ob.decode_state(self._sdo_read(node, ob.STATUSWORD)) is S.FAULT:
                    raise DriveError(f"node {node.id} stays in FAULT after a fault reset "
                                     f"(error code 0x{self._sdo_read(node, ob.ERROR_CODE):04X})")
        self._drive_fault = None
        self._emcy = [None] * len(self.nodes)

    def _let_braking_axes_stand(self, limit_s: float = 10.0) -> None:
        """Lockstep: the emulated drive's time runs on SYNC, so an axis braking after a trip of its
        own limits (FAULT REACTION ACTIVE, which ignores a fault reset) gets the SYNCs it needs to
        come to a stand - as a real drive's time runs on its own - before the fault-reset edge."""
        for _ in range(int(limit_s / self.spec.period_s)):     # each SYNC's TPDO1 brings the statusword
            if not any(ob.decode_state(word) is S.FAULT_REACTION_ACTIVE for word in self.statusword):
                return
            self._tick += 1                         # a SYNC period like any other (one TPDO each)
            self._send_sync()

    def _close(self) -> None:
        for node in self.nodes:
            try:
                node.sdo[ob.CONSUMER_HEARTBEAT][1].raw = 0    # a master leaving on purpose is not lost
                node.nmt.state = "PRE-OPERATIONAL"
            except Exception:  # noqa: BLE001 - closing must not raise
                pass
        self._release()

    def _release(self) -> None:
        if self._master_heartbeat is not None:
            self._master_heartbeat.stop()
            self._master_heartbeat = None
        if self._drive_thread is not None:
            self._drive_thread.stop()
            self._drive_thread = None
        if self.network is not None:
            try:
                self.network.disconnect()             # stops the notifier, shuts the bus down
            except Exception:  # noqa: BLE001
                pass
            self.network = None
        elif self.bus is not None:
            self.bus.shutdown()
        self.bus = None
        if self.drive is not None:
            self.drive.shutdown()
            self.drive = None
        self.nodes = []
        self._cyclic = False

    def stats(self) -> dict:
        return {"bus_load_pct": round(self.load.load_pct, 2), "bus_bits_per_tick": self.load.bits_per_tick,
                **self.counters, "velocity_actual_counts_per_s": [float(v) for v in self.velocity_actual],
                "rated_torque_mNm": [round(v * 1e3) for v in self.rated_torque_Nm],
                "torque_per_mille": list(self._pm)}
