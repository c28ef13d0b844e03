"""``CanServoIO``: the ServoIO contract over any python-can bus, speaking the servostack drive protocol.

Life cycle: ``open()`` (bus up, every node's heartbeat within ``presence_timeout_s``, SYNC 0 sent:
the drives sample) -> ``enable()`` (watchdog set, read back and checked, faults cleared, ENABLE
acknowledged by heartbeat) -> cyclic ``read()`` / ``write()`` -> ``disable()`` -> ``close()``.

One tick: ``read()`` collects the feedback answering the newest SYNC (deadline
``feedback_timeout_s``); ``write(volts)`` quantizes through the D/A exactly as ``SimServoIO`` does,
sends one COMMAND per node and then the next SYNC.  With the simulated drive in process and
lockstep (the default on the ``virtual`` bus), ``write()`` then services the drive in this same
thread, so no thread hand-off sits on a tick; with ``realtime`` the drive runs on its own thread and
the core loop paces.

During the cyclic phase faults are reported in ``Feedback.fault``, never raised: no feedback for
``missed_ticks_fault`` consecutive ticks -> DRIVE_TIMEOUT; a drive that latched a fault -> its
code; a send that still fails after ``send_retries`` back-offs -> BUS.  Unknown, malformed, late,
duplicated and reordered frames are counted (``stats()``) and dropped.
"""
from __future__ import annotations

import time
from typing import Callable

import can
import numpy as np

from drivers.can import codec
from drivers.can.bus import Frame, open_bus
from drivers.can.busload import cyclic_load, require_capacity
from drivers.can.log import CanLog
from drivers.can.protocol import (DLC, SYNC_ID, TICK_MODULUS, STATUS_FAULT, STATUS_STATE_MASK, Command,
                                  DriveState, arbitration_id, fault_code_from_drive)
from drivers.can.simdrive import DriveThread, SimulatedDrive
from drivers.dac import DacQuantizer
from stack.errors import BusError, DriveError
from stack.servoio import Fault, FaultCode, Feedback, ServoIO, ServoSpec

_FEEDBACK, _HEARTBEAT, _WATCHDOG = 0, 1, 2
_HALF_TICKS = TICK_MODULUS // 2


class CanServoIO(ServoIO):
    """ServoIO over CAN: one drive node per joint, SYNC-driven cyclic exchange."""

    def __init__(self, robot: dict, options: dict) -> None:
        self.robot = robot
        self.options = options
        self.spec = ServoSpec.from_robot(robot)
        n = self.spec.joints
        self.node_ids: list[int] = list(options["node_ids"])
        self.dac = DacQuantizer(robot["dac"]["range_V"], robot["dac"]["bits"])
        self.load = cyclic_load(n, self.spec.period_s, options["bitrate"])
        require_capacity(self.load)
        self.bus: can.BusABC | None = None
        self.drive: SimulatedDrive | None = None
        self._drive_thread: DriveThread | None = None
        self._service: Callable[[], int] | None = None
        self._log: CanLog | None = None
        # options read on every tick or frame, looked up once
        self._feedback_timeout_s = options["feedback_timeout_s"]
        self._missed_ticks_fault = options["missed_ticks_fault"]
        self._send_retries = options["send_retries"]
        self._send_backoff_s = options["send_backoff_s"]
        self._feedback = Feedback(time_s=0.0, counts=np.zeros(n, dtype=np.int64), fault=None)
        self._pending = 0
        self._watchdog_ms: list[int | None] = [None] * n
        self._reset_session()
        self._dac_counts = np.zeros(n, dtype=np.int64)
        self._volts = np.zeros(n)
        self._command = [Frame(arbitration_id=arbitration_id(node, Command.COMMAND),
                                     is_extended_id=False, data=bytearray(2)) for node in self.node_ids]
        self._sync = Frame(arbitration_id=SYNC_ID, is_extended_id=False, data=bytearray(2))
        self._rx: dict[int, tuple[int, int]] = {}
        for joint, node in enumerate(self.node_ids):
            self._rx[arbitration_id(node, Command.FEEDBACK)] = (_FEEDBACK, joint)
            self._rx[arbitration_id(node, Command.HEARTBEAT)] = (_HEARTBEAT, joint)
            self._rx[arbitration_id(node, Command.WATCHDOG)] = (_WATCHDOG, joint)
        self.counters = {"frames_sent": 0, "frames_received": 0, "frames_lost": 0, "frames_late": 0,
                         "frames_duplicate": 0, "frames_unknown": 0, "frames_malformed": 0,
                         "frames_foreign": 0, "error_frames": 0, "send_retries": 0, "send_failures": 0,
                         "heartbeats": 0}

    # ------------------------------------------------------------------ life cycle

    def _open(self) -> None:
        opts = self.options
        self._reset_session()
        self.bus = open_bus(opts["interface"], opts["channel"], opts["bitrate"])
        try:
            if opts["log_file"]:
                self._log = CanLog(opts["log_file"], opts["channel"])
            if opts["simulated_drive"]:
                self._start_simulated_drive()
            self._wait_for(lambda: all(self._heard), opts["presence_timeout_s"])
            silent = [node for node, heard in zip(self.node_ids, self._heard) if not heard]
            if silent:
                raise DriveError(
                    f"no heartbeat from drive node{'s' if len(silent) > 1 else ''} "
                    f"{', '.join(map(str, silent))} on {opts['interface']} {opts['channel']} within "
                    f"{opts['presence_timeout_s']:g} s (is the drive running? try 'servostack drive CONFIG')")
            self._send_sync()                              # tick 0: the drives sample, nothing steps
        except BaseException:
            self._release()
            raise

    def _reset_session(self) -> None:
        """Forget everything heard from the drives (a re-open starts from scratch)."""
        n = len(self.node_ids)
        self._heard = [False] * n
        self._drive_state = [DriveState.BOOT] * n
        self._drive_fault = [FaultCode.NONE] * n
        self._got_tick = [-1] * n                 # the tick each joint's feedback last answered
        self._last_echo = [-1] * n
        self._missed = [0] * n
        self._tick = 0
        self._resolved_tick = -1
        self.fault: Fault | None = None

    def _start_simulated_drive(self) -> None:
        opts = self.options
        drive_bus = open_bus(opts["interface"], opts["channel"], opts["bitrate"])
        realtime = opts["realtime"]
        self.drive = SimulatedDrive(self.robot, drive_bus, self.node_ids, substeps=opts["substeps"],
                                    noise_counts=opts["noise_counts"], seed=opts["seed"],
                                    initial_deg=opts["initial_deg"], watchdog_s=opts["drive_watchdog_s"],
                                    wall_clock=realtime, silent_after_s=opts["drive_silent_after_s"])
        if realtime:
            self._drive_thread = DriveThread(self.drive)
            self._drive_thread.start()
        else:
            self.drive.start()
            self._service = self.drive.service

    def _enable(self) -> None:
        opts = self.options
        requested = opts["watchdog_s"]
        self._watchdog_ms = [None] * len(self.node_ids)
        for joint, node in enumerate(self.node_ids):
            if self._drive_state[joint] is DriveState.FAULT:
                self._send_control(node, Command.CLEAR_FAULT)
            if requested is not None:
                msg = Frame(arbitration_id=arbitration_id(node, Command.SET_WATCHDOG),
                                  is_extended_id=False, data=codec.WATCHDOG.pack(int(round(requested * 1000))))
                self._send_checked(msg)
            else:
                self._send_control(node, Command.GET_WATCHDOG)
        self._wait_for(lambda: all(ms is not None for ms in self._watchdog_ms), opts["presence_timeout_s"])
        max_ms = opts["watchdog_max_s"] * 1000
        for node, ms in zip(self.node_ids, self._watchdog_ms):
            if ms is None:
                raise DriveError(f"drive node {node} did not report its watchdog within "
                                 f"{opts['presence_timeout_s']:g} s")
            if ms == 0:
                raise DriveError(f"drive node {node} has its command watchdog off; refusing to enable "
                                 "(set driver.options.watchdog_s)")
            if ms > max_ms + 1e-9:
                raise DriveError(f"drive node {node} watchdog is {ms} ms, longer than driver.options."
                                 f"watchdog_max_s = {opts['watchdog_max_s']:g} s; refusing to enable")
        for node in self.node_ids:
            self._send_control(node, Command.ENABLE)
        self._wait_for(lambda: all(s is DriveState.ENABLED for s in self._drive_state), opts["presence_timeout_s"])
        for joint, node in enumerate(self.node_ids):
            if self._drive_state[joint] is not DriveState.ENABLED:
                code = self._drive_fault[joint]
                why = f" (fault {code.name.lower()})" if code is not FaultCode.NONE else ""
                raise DriveError(f"drive node {node} refused to enable: state "
                                 f"{self._drive_state[joint].name.lower()}{why}")
        self.fault = None
        self._missed = [0] * len(self.node_ids)

    def _disable(self) -> None:
        """0 V and DISABLE to every node; safe in any state, never raises."""
        self._volts[:] = 0.0
        if self.bus is None:
            return
        for joint, node in enumerate(self.node_ids):
            codec.COMMAND.pack_into(self._command[joint].data, 0, 0)
            self._send(self._command[joint])
            self._send(Frame(arbitration_id=arbitration_id(node, Command.DISABLE), is_extended_id=False))
        if self._service is not None:
            self._service()

    def _close(self) -> None:
        if self.bus is None:
            return
        self._release()

    def _release(self) -> None:
        if self._drive_thread is not None:
            self._drive_thread.stop()
            self._drive_thread = None
        if self.drive is not None:
            self.drive.bus.shutdown()
            self.drive = None
        self._service = None
        if self.bus is not None:
            self.bus.shutdown()
            self.bus = None
        if self._log is not None:
            self._log.close()
            self._log = None

    # ------------------------------------------------------------------ cyclic phase

    def _read(self) -> Feedback:
        fb = self._feedback
        fb.time_s = self._tick * self.spec.period_s
        if self.bus is None:
            fb.fault = self.fault or Fault(FaultCode.BUS, None, "bus not open")
            return fb
        if self._resolved_tick == self._tick:
            self._drain(0.0)                  # this tick is settled: pick up stragglers only
        else:
            self._collect()
        fb.fault = self.fault
        return fb

    def _collect(self) -> None:
        """Wait for this tick's feedback from every node until the deadline; book-keep what is missing."""
        tick, got = self._tick, self._got_tick
        self._pending = sum(1 for t in got if t != tick)
        deadline = time.perf_counter() + self._feedback_timeout_s
        recv, handle = self.bus.recv, self._handle
        while self._pending:
            msg = recv(0.0)
            if msg is None:
                remaining = deadline - time.perf_counter()
                if remaining <= 0.0:
                    break
                msg = recv(remaining)
                if msg is None:
                    break
            handle(msg)
        self._resolved_tick = self._tick
        for joint in range(len(got)):
            if got[joint] == tick:
                self._missed[joint] = 0
                continue
            self.counters["frames_lost"] += 1
            self._missed[joint] += 1
            if self._missed[joint] >= self._missed_ticks_fault and self.fault is None:
                self.fault = Fault(FaultCode.DRIVE_TIMEOUT, joint,
                                   f"no feedback from drive node {self.node_ids[joint]} for "
                                   f"{self._missed[joint]} ticks")

    def _drain(self, timeout: float) -> None:
        recv = self.bus.recv
        msg = recv(timeout)
        while msg is not None:
            self._handle(msg)
            msg = recv(0.0)

    def _write(self, volts: np.ndarray) -> None:
        # volts are finite and clipped by ServoIO.write (0 V when disabled or faulted)
        if self.bus is None:
            return
        self.dac.quantize(volts, self._dac_counts, self._volts)
        pack, counts = codec.COMMAND.pack_into, self._dac_counts
        for joint, msg in enumerate(self._command):
            pack(msg.data, 0, int(counts[joint]))
            self._send(msg)
        self._tick += 1
        self._send_sync()

    def _send_sync(self) -> None:
        codec.SYNC.pack_into(self._sync.data, 0, self._tick % TICK_MODULUS)
        self._send(self._sync)
        if self._service is not None:
            self._service()

    @property
    def applied_volts(self) -> np.ndarray:
        """The D/A voltage commanded on the last write (quantized, saturated)."""
        return self._volts

    # ------------------------------------------------------------------ receiving

    def _handle(self, msg: can.Message) -> None:
        counters = self.counters
        counters["frames_received"] += 1
        if self._log is not None:
            self._log.received(msg)
        if msg.is_error_frame:
            counters["error_frames"] += 1
            return
        entry = self._rx.get(msg.arbitration_id) if not (msg.is_extended_id or msg.is_remote_frame) else None
        if entry is None:
            try:
                if msg.is_remote_frame:
                    raise codec.FrameError("remote frame")
                codec.classify(msg.arbitration_id, msg.is_extended_id)
                counters["frames_foreign"] += 1          # valid protocol frame, not for this controller
            except codec.FrameError:
                counters["frames_unknown"] += 1
            return
        kind, joint = entry
        data = msg.data
        if kind == _FEEDBACK:
            if len(data) != DLC[Command.FEEDBACK]:
                counters["frames_malformed"] += 1
                return
            raw_counts, echo, status = codec.FEEDBACK.unpack_from(data)
            if status & STATUS_STATE_MASK > DriveState.FAULT:
                counters["frames_malformed"] += 1
                return
            expected = self._tick % TICK_MODULUS
            if echo != expected:
                if echo == self._last_echo[joint]:
                    counters["frames_duplicate"] += 1
                elif (expected - echo) % TICK_MODULUS < _HALF_TICKS:
                    counters["frames_late"] += 1
                else:
                    counters["frames_malformed"] += 1    # echo of a tick not sent yet: protocol violation
                return
            if self._got_tick[joint] == self._tick:
                counters["frames_duplicate"] += 1
                return
            self._got_tick[joint] = self._tick
            self._pending -= 1
            self._last_echo[joint] = echo
            self._feedback.counts[joint] = raw_counts
            if status & STATUS_FAULT and self.fault is None:
                self.fault = self._latched_fault(joint)
        elif kind == _HEARTBEAT:
            if len(data) != DLC[Command.HEARTBEAT]:
                counters["frames_malformed"] += 1
                return
            state, code, ms = codec.HEARTBEAT.unpack_from(data)
            if state > DriveState.FAULT:
                counters["frames_malformed"] += 1
                return
            counters["heartbeats"] += 1
            self._heard[joint] = True
            self._drive_state[joint] = DriveState(state)
            self._drive_fault[joint] = fault_code_from_drive(code)
            if state == DriveState.FAULT and self.enabled and self.fault is None:
                self.fault = self._latched_fault(joint)
        else:
            if len(data) != DLC[Command.WATCHDOG]:
                counters["frames_malformed"] += 1
                return
            (self._watchdog_ms[joint],) = codec.WATCHDOG.unpack_from(data)

    def _latched_fault(self, joint: int) -> Fault:
        """The fault a drive node latched (its heartbeat's code; DRIVE_INTERNAL if it gave none)."""
        code = self._drive_fault[joint]
        return Fault(code if code is not FaultCode.NONE else FaultCode.DRIVE_INTERNAL, joint,
                     f"drive node {self.node_ids[joint]} latched a fault")

    def _wait_for(self, done: Callable[[], bool], timeout_s: float) -> None:
        """Receive (servicing an in-process lockstep drive) until ``done()`` or the timeout."""
        deadline = time.monotonic() + timeout_s
        while not done():
            if self._service is not None:
                self._service()
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                return
            msg = self.bus.recv(min(remaining, 0.001 if self._service is not None else 0.05))
            if msg is not None:
                self._handle(msg)

    # ------------------------------------------------------------------ sending

    def _send(self, msg: can.Message, report_fault: bool = True) -> bool:
        """Send with retries and doubling back-off; after the last failure report a BUS fault
        (in ``Feedback.fault``, during the cyclic phase) unless ``report_fault`` is false."""
        retries, backoff = self._send_retries, self._send_backoff_s
        for attempt in range(retries + 1):
            try:
                self.bus.send(msg)
            except can.CanError as exc:
                if attempt < retries:
                    self.counters["send_retries"] += 1
                    if backoff > 0.0:
                        time.sleep(backoff * (1 << attempt))
                    continue
                self.counters["send_failures"] += 1
                if report_fault and self.fault is None:
                    self.fault = Fault(FaultCode.BUS, None, f"CAN send failed after {retries} retries: {exc}")
                return False
            self.counters["frames_sent"] += 1
            if self._log is not None:
                self._log.sent(msg)
            return True
        return False

    def _send_checked(self, msg: can.Message) -> None:
        """A send outside the cyclic phase: failure is a :class:`BusError`."""
        if not self._send(msg, report_fault=False):
            raise BusError(f"CAN send of {msg.arbitration_id:#05x} failed after {self._send_retries} retries")
        if self._service is not None:
            self._service()

    def _send_control(self, node: int, command: Command) -> None:
        self._send_checked(Frame(arbitration_id=arbitration_id(node, command), is_extended_id=False))

    # ------------------------------------------------------------------ figures

    def stats(self) -> dict:
        out = {"bus_load_pct": round(self.load.load_pct, 3), "bus_load_warning": self.load.warning,
               "bus_bitrate": self.load.bitrate, "bus_bits_per_tick": self.load.bits_per_tick}
        out.update(self.counters)
        if self.drive is not None:
            out.update({f"drive_{key}": value for key, value in self.drive.counters.items()})
        return out
