"""``CanServoIO``: the ServoIO contract over any python-can bus, speaking the servostack drive protocol.

The public methods are :class:`stack.servoio.ServoIO`'s (gating, NaN → 0 V + fault, clipping, fault
latching, per-joint freshness); this module fills the protected hooks.  The frame sequences are in
docs/protocol.md ("Start-up", "Shut-down").

* ``_open()``: bus up, a heartbeat from every node within ``presence_timeout_s`` and no other
  controller on the bus (no SYNC or COMMAND heard that this controller did not send), SYNC 0 (the
  drives sample).
* ``_enable()``: refused with :class:`FaultLatched` if a drive is in FAULT (only ``reset_fault()``
  clears it: it sends CLEAR_FAULT, the CiA 402 fault-reset transition; ``enable()`` never does);
  GET_CONFIG, the drive's period and scaling checked against the robot config; the watchdog set or
  read and checked; ENABLE with this controller's owner token.  Every answer must carry this
  request's sequence number (or cause and owner): frames queued before are drained and ignored.
* cyclic ``_read()`` / ``_write()``: ``_read`` collects the FEEDBACK answering the newest SYNC
  (deadline ``feedback_timeout_s``); a joint whose FEEDBACK did not arrive keeps its last counts and
  is marked not fresh (``Feedback.fresh``): the base class turns ``missed_ticks_fault`` consecutive
  stale ticks of a joint into DRIVE_TIMEOUT, the one rule for a silent drive (the driver counts,
  ``frames_lost``, but does not judge).  ``_write`` quantizes through the D/A exactly as
  ``SimServoIO`` does, sends one COMMAND per owned node and then the next SYNC; with the simulated
  drive in process and lockstep (the default on the ``virtual`` bus) it then services the drive in
  this same thread; with ``realtime`` the drive runs on its own thread on the wall clock.
* ``_disable()``: COMMAND 0 and DISABLE to every node this controller enabled, then the heartbeats
  answering DISABLE are awaited (and logged).

While enabled the drive's word counts and anything another sender does is a fault, latched through
the base class within the tick it is seen (docs/protocol.md, "What the controller detects"): a
drive state other than ENABLED in FEEDBACK or a heartbeat; a second FEEDBACK for a tick; a
SYNC, COMMAND, ENABLE, DISABLE or SET_WATCHDOG this controller did not send; a drive that reports a
refused or clipped frame.  Unknown, malformed and late frames are counted (``stats()``) and dropped.
"""
from __future__ import annotations

import os
import time
from typing import Callable

import can
import numpy as np

from drivers.can import codec
from drivers.can.bus import Frame, open_bus
from drivers.can.busload import cyclic_load
from drivers.can.log import CanLog
from drivers.can.protocol import (DLC, STATUS_FAULT, STATUS_FRESH, STATUS_LIMITED, STATUS_REFUSED, STATUS_STATE_MASK,
                                  SYNC_ID, TICK_MODULUS, Cause, Command, DriveState, WatchdogResult,
                                  arbitration_id, fault_code_from_drive)
from drivers.can.simdrive import SimulatedDrive, drive_from_options
from drivers.dac import DacQuantizer
from drivers.serving import DriveThread
from stack.errors import BusError, DriveError
from stack.servoio import Fault, FaultCode, FaultLatched, Feedback, ServoIO, ServoSpec

_FEEDBACK, _HEARTBEAT, _WATCHDOG, _CONFIG, _DAC_CONFIG, _FOREIGN, _SYNC = range(7)
_HALF_TICKS = TICK_MODULUS // 2
_SEEN = 64                                   # feedback ticks remembered per joint (duplicate check)
_DISABLE_WAIT_S = 0.05                        # how long disable() waits for the drives' answers
_MAX_CAUSE = max(Cause)
_MAX_RESULT = max(WatchdogResult)
# the heartbeat causes that answer each request (any other heartbeat answers something else)
_ENABLE_ANSWERS = (Cause.ENABLE, Cause.ENABLE_REFUSED)
_DISABLE_ANSWERS = (Cause.DISABLE, Cause.DISABLE_REFUSED)
_CLEAR_FAULT_ANSWERS = (Cause.CLEAR_FAULT,)
_FOREIGN_COMMANDS = (Command.COMMAND, Command.ENABLE, Command.DISABLE, Command.SET_WATCHDOG,
                     Command.CLEAR_FAULT)
_FLOOD_FRAMES = 64            # frames in one read beyond which the bus counts as flooded


class CanServoIO(ServoIO):
    """ServoIO over CAN: one drive node per joint, SYNC-driven cyclic exchange."""

    def __init__(self, robot: dict, options: dict) -> None:
        self.robot = robot
        self.options = options
        self.spec = ServoSpec.from_robot(robot)
        self.stale_ticks_fault = options["missed_ticks_fault"]     # one rule: the base class's
        n = self.spec.joints
        self.node_ids: list[int] = list(options["node_ids"])
        self.dac = DacQuantizer(robot["dac"]["range_V"], robot["dac"]["bits"])
        self.load = cyclic_load(n, self.spec.period_s, options["bitrate"])   # capacity: options.validate
        self.owner = options["owner_token"] or (int.from_bytes(os.urandom(1), "little") % 255) + 1
        self._seq = int.from_bytes(os.urandom(1), "little")
        self.bus: can.BusABC | None = None
        self.drive: SimulatedDrive | None = None
        self._drive_thread: DriveThread | None = None
        self._service: Callable[[], int] | None = None
        self._log: CanLog | None = None
        # options read on every tick or frame, looked up once
        self._feedback_timeout_s = options["feedback_timeout_s"]
        self._send_retries = options["send_retries"]
        self._send_backoff_s = options["send_backoff_s"]
        self._feedback = Feedback(time_s=0.0, counts=np.zeros(n, dtype=np.int64), fault=None)
        self._fresh = np.zeros(n, dtype=np.bool_)
        self._pending = 0
        self._owned = [False] * n                 # ENABLE sent and not yet DISABLE: this controller's
        self._reset_session()
        self._dac_counts = np.zeros(n, dtype=np.int64)
        self._volts = np.zeros(n)
        self._command = [Frame(arbitration_id=arbitration_id(node, Command.COMMAND), is_extended_id=False,
                               data=bytearray(DLC[Command.COMMAND])) for node in self.node_ids]
        self._sync = Frame(arbitration_id=SYNC_ID, is_extended_id=False, data=bytearray(2))
        self._rx: dict[int, tuple[int, int]] = {SYNC_ID: (_SYNC, -1)}
        for joint, node in enumerate(self.node_ids):
            self._rx[arbitration_id(node, Command.FEEDBACK)] = (_FEEDBACK, joint)
            self._rx[arbitration_id(node, Command.HEARTBEAT)] = (_HEARTBEAT, joint)
            self._rx[arbitration_id(node, Command.WATCHDOG)] = (_WATCHDOG, joint)
            self._rx[arbitration_id(node, Command.CONFIG)] = (_CONFIG, joint)
            self._rx[arbitration_id(node, Command.DAC_CONFIG)] = (_DAC_CONFIG, joint)
            for command in _FOREIGN_COMMANDS:
                self._rx[arbitration_id(node, command)] = (_FOREIGN, joint)
        self.counters = {"frames_sent": 0, "frames_received": 0, "frames_lost": 0, "frames_late": 0,
                         "frames_duplicate": 0, "frames_unknown": 0, "frames_malformed": 0,
                         "frames_foreign": 0, "frames_stale_reply": 0, "foreign_sync": 0,
                         "foreign_commands": 0, "error_frames": 0, "send_retries": 0, "send_failures": 0,
                         "heartbeats": 0, "commands_lost": 0}

    # ------------------------------------------------------------------ life cycle

    def _open(self) -> None:
        opts = self.options
        self._reset_session()
        self.bus = open_bus(opts["interface"], opts["channel"], opts["bitrate"])
        try:
            if opts["log_file"]:
                self._log = CanLog(opts["log_file"], opts["channel"], period_s=self.spec.period_s,
                                   bitrate=opts["bitrate"], simulated_time=not opts["realtime"])
            if opts["simulated_drive"]:
                self._start_simulated_drive()
            self._wait_for(lambda: all(self._heard) or self._intruder is not None, opts["presence_timeout_s"])
            self._refuse_if_intruded()
            silent = [node for node, heard in zip(self.node_ids, self._heard) if not heard]
            if silent:
                raise DriveError(
                    f"no heartbeat from drive node{'s' if len(silent) > 1 else ''} "
                    f"{', '.join(map(str, silent))} on {opts['interface']} {opts['channel']} within "
                    f"{opts['presence_timeout_s']:g} s (is the drive running? try 'servostack drive CONFIG')")
            for joint, node in enumerate(self.node_ids):
                if self._drive_state[joint] is DriveState.ENABLED:
                    raise DriveError(f"drive node {node} is already enabled by another controller "
                                     f"(owner token {self._drive_owner[joint]}); refusing to start")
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
        self._drive_owner = [0] * n
        self._got_tick = [-1] * n                 # the tick each joint's feedback last answered
        self._commands_missed = [0] * n           # consecutive FEEDBACKs without CommandFresh
        self._seen = [[-1] * _SEEN for _ in range(n)]
        self._tick = 0
        self._enable_tick = 0
        self._resolved_tick = -1
        self._intruder: str | None = None         # another controller heard on the bus (why)
        self._replies: dict[int, dict] = {}
        # (kind, seq or owner, the heartbeat causes that answer it) of the answers now awaited
        self._expect: tuple[int, int, tuple[int, ...]] | None = None
        self._answers: dict[int, dict] = {}
        self._owned = [False] * n

    def _start_simulated_drive(self) -> None:
        opts = self.options
        drive_bus = open_bus(opts["interface"], opts["channel"], opts["bitrate"])
        realtime = opts["realtime"]
        self.drive = drive_from_options(self.robot, drive_bus, opts, wall_clock=realtime,
                                        silent_after_s=opts["drive_silent_after_s"])
        self.drive.drop_feedback = set(opts["drive_drop_feedback_ticks"])
        if realtime:
            self._drive_thread = DriveThread(self.drive)
            self._drive_thread.start()
        else:
            self.drive.start()
            self._service = self.drive.service

    def _refuse_if_intruded(self) -> None:
        if self._intruder is not None:
            raise DriveError(f"another controller is on the bus ({self._intruder}); refusing to start")

    def _enable(self) -> None:
        opts = self.options
        self._drain()
        self._refuse_if_intruded()
        for joint, node in enumerate(self.node_ids):
            if self._drive_state[joint] is DriveState.FAULT:
                code = self._drive_fault[joint]
                fault = Fault(code if code is not FaultCode.NONE else FaultCode.DRIVE_INTERNAL, joint,
                              f"drive node {node} is in FAULT ({code.name.lower()}); enable() never "
                              "clears it: reset_fault() first")
                self._latch(fault)
                raise FaultLatched(fault)
        self._check_config()
        self._check_watchdog(opts["watchdog_s"], opts["watchdog_max_s"])
        self._answers = {}
        self._expect = (_HEARTBEAT, self.owner, _ENABLE_ANSWERS)
        for joint, node in enumerate(self.node_ids):
            self._owned[joint] = True
            self._send_checked(self._frame(node, Command.ENABLE, codec.OWNER, self.owner))
        self._await_answers(_HEARTBEAT, "ENABLE")
        for joint, node in enumerate(self.node_ids):
            answer = self._answers[joint]
            if answer["Cause"] != Cause.ENABLE or answer["State"] != DriveState.ENABLED:
                code = fault_code_from_drive(answer["FaultCode"])
                why = (f"state {DriveState(answer['State']).name.lower()}"
                       + (f", fault {code.name.lower()}" if code is not FaultCode.NONE else "")
                       + (", watchdog off" if answer["WatchdogMs"] == 0 else ""))
                raise DriveError(f"drive node {node} refused to enable ({why})")
        self._enable_tick = self._tick
        self._forget_seen()

    def _forget_seen(self) -> None:
        for seen in self._seen:
            seen[:] = [-1] * _SEEN

    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFF
        return self._seq

    def _frame(self, node: int, command: Command, packer=None, *values: int) -> Frame:
        data = bytearray(DLC[command])
        if packer is not None:
            packer.pack_into(data, 0, *values)
        return Frame(arbitration_id=arbitration_id(node, command), is_extended_id=False, data=data)

    def _await_answers(self, kind: int, what: str) -> None:
        """Receive until every node answered the request now awaited (``self._expect``)."""
        timeout = self.options["presence_timeout_s"]
        self._wait_for(lambda: len(self._answers) == len(self.node_ids) or self._intruder is not None, timeout)
        self._expect = None
        self._refuse_if_intruded()
        missing = [node for joint, node in enumerate(self.node_ids) if joint not in self._answers]
        if missing:
            raise DriveError(f"drive node{'s' if len(missing) > 1 else ''} {', '.join(map(str, missing))} "
                             f"did not answer {what} within {timeout:g} s")

    def _check_config(self) -> None:
        """GET_CONFIG: the drive's period, encoder and D/A scaling must be the robot config's."""
        seq = self._next_seq()
        self._answers, self._replies = {}, {}
        self._expect = (_CONFIG, seq, ())
        for node in self.node_ids:
            self._send_checked(self._frame(node, Command.GET_CONFIG, codec.SEQ, seq))
        self._await_answers(_CONFIG, "GET_CONFIG")
        robot, spec = self.robot, self.spec
        lo, hi = robot["dac"]["range_V"]
        for joint, node in enumerate(self.node_ids):
            config, dac = self._answers[joint]
            wanted = {"period": (config["PeriodUs"], int(round(spec.period_s * 1e6)), "robot.period_s", "us"),
                      "counts per revolution": (config["CountsPerRev"], int(spec.counts_per_rev[joint]),
                                                "robot.encoder.counts_per_rev", ""),
                      "counter width": (config["CounterBits"], spec.counter_bits, "robot.encoder.counter_bits",
                                        " bit"),
                      "D/A low end": (dac["DacLoMv"], int(round(lo * 1000)), "robot.dac.range_V", " mV"),
                      "D/A high end": (dac["DacHiMv"], int(round(hi * 1000)), "robot.dac.range_V", " mV"),
                      "D/A width": (dac["DacBits"], int(robot["dac"]["bits"]), "robot.dac.bits", " bit")}
            for name, (theirs, ours, key, unit) in wanted.items():
                if theirs != ours:
                    raise DriveError(f"drive node {node} reports {name} {theirs}{unit}, the config ({key}) "
                                     f"says {ours}{unit}; refusing to enable")
            limit_mv = int(round(spec.volt_limit[joint] * 1000))
            if dac["VoltLimitMv"] < limit_mv:
                raise DriveError(f"drive node {node} limits its output to {dac['VoltLimitMv'] / 1000:g} V, "
                                 f"below robot.volt_limit_V = {spec.volt_limit[joint]:g} V (it would clip "
                                 "this controller's commands); refusing to enable")

    def _check_watchdog(self, requested: float | None, max_s: float) -> None:
        """SET_WATCHDOG (or GET_WATCHDOG) with a fresh sequence number; only the answer carrying it counts."""
        seq = self._next_seq()
        self._answers = {}
        self._expect = (_WATCHDOG, seq, ())
        for node in self.node_ids:
            if requested is not None:
                self._send_checked(self._frame(node, Command.SET_WATCHDOG, codec.SET_WATCHDOG,
                                               int(round(requested * 1000)), seq))
            else:
                self._send_checked(self._frame(node, Command.GET_WATCHDOG, codec.SEQ, seq))
        self._await_answers(_WATCHDOG, "SET_WATCHDOG" if requested is not None else "GET_WATCHDOG")
        max_ms = max_s * 1000
        for joint, node in enumerate(self.node_ids):
            answer = self._answers[joint]
            ms = answer["WatchdogMs"]
            if answer["Result"] != WatchdogResult.OK:
                asked = f"SET_WATCHDOG {int(round(requested * 1000))} ms" if requested is not None else "GET_WATCHDOG"
                raise DriveError(f"drive node {node} refused {asked} "
                                 f"({WatchdogResult(answer['Result']).name.lower()}); refusing to enable")
            if ms == 0:
                raise DriveError(f"drive node {node} has its command watchdog off; refusing to enable "
                                 "(set driver.options.watchdog_s)")
            if ms > max_ms + 1e-9:
                raise DriveError(f"drive node {node} watchdog is {ms} ms, longer than driver.options."
                                 f"watchdog_max_s = {max_s:g} s; refusing to enable")

    def _disable(self) -> None:
        """COMMAND 0 and DISABLE to every node this controller enabled; await the answers. Never raises."""
        self._volts[:] = 0.0
        if self.bus is None or not any(self._owned):
            return
        self._answers = {}
        self._expect = (_HEARTBEAT, self.owner, _DISABLE_ANSWERS)
        for joint, node in enumerate(self.node_ids):
            if self._owned[joint]:
                codec.COMMAND.pack_into(self._command[joint].data, 0, 0, self.owner)
                self._send(self._command[joint], report_fault=False)
                self._send(self._frame(node, Command.DISABLE, codec.OWNER, self.owner), report_fault=False)
        if self._service is not None:
            self._service()
        owned = [joint for joint in range(len(self.node_ids)) if self._owned[joint]]
        try:
            self._wait_for(lambda: all(j in self._answers for j in owned), _DISABLE_WAIT_S)
        except can.CanError:
            pass
        self._expect = None
        self._owned = [False] * len(self.node_ids)

    def _reset_fault(self) -> None:
        """CLEAR_FAULT (the CiA 402 fault reset) to every node in FAULT; the answers are awaited."""
        if self.bus is None:
            return
        self._drain()
        faulted = [j for j, state in enumerate(self._drive_state) if state is DriveState.FAULT]
        self._answers = {}
        self._expect = (_HEARTBEAT, -1, _CLEAR_FAULT_ANSWERS)
        for joint in faulted:
            self._send_checked(self._frame(self.node_ids[joint], Command.CLEAR_FAULT))
        self._wait_for(lambda: all(j in self._answers for j in faulted), self.options["presence_timeout_s"])
        self._expect = None
        self._forget_seen()
        still = [self.node_ids[j] for j in faulted if self._drive_state[j] is DriveState.FAULT]
        if still:
            raise DriveError(f"drive node{'s' if len(still) > 1 else ''} {', '.join(map(str, still))} "
                             "did not leave FAULT on CLEAR_FAULT")
        self._intruder = None

    def _close(self) -> None:
        if self.bus is None:
            return
        try:
            self._drain()                                  # the last frames into the log
        except can.CanError:
            pass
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
        fb.fault = None
        if self.bus is None:
            fb.fault = Fault(FaultCode.BUS, None, "bus not open")
            return fb
        if self._resolved_tick == self._tick:
            self._drain()                     # this tick is settled: pick up stragglers only
        else:
            self._collect()
        if self._pending:
            fb.fresh = self._fresh
        else:
            fb.fresh = None                   # all fresh: the base class's fast path
        return fb

    def _collect(self) -> None:
        """Wait for this tick's feedback from every node until the deadline; mark what is missing."""
        tick, got = self._tick, self._got_tick
        self._pending = sum(1 for t in got if t != tick)
        if self._pending:
            deadline = time.perf_counter() + self._feedback_timeout_s
            recv, handle = self.bus.recv, self._handle
            handled = 0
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
                handled += 1
                # a bus flooded with other frames: past the deadline the read gives up (not for a
                # few frames, so that a lockstep run stays deterministic on a preempted machine)
                if handled > _FLOOD_FRAMES and time.perf_counter() > deadline:
                    break
        self._resolved_tick = tick
        if self._pending:
            fresh = self._fresh
            for joint in range(len(got)):
                fresh[joint] = got[joint] == tick
                if not fresh[joint]:
                    self.counters["frames_lost"] += 1        # counts held, joint not fresh

    def _drain(self, limit: int = 4 * _FLOOD_FRAMES) -> None:
        """Handle what is queued, at most ``limit`` frames (a flooded bus cannot stall a tick)."""
        recv = self.bus.recv
        for _ in range(limit):
            msg = recv(0.0)
            if msg is None:
                return
            self._handle(msg)

    def _write(self, volts: np.ndarray) -> None:
        # volts are finite and clipped by ServoIO.write (0 V when disabled or faulted)
        if self.bus is None:
            return
        self.dac.quantize(volts, self._dac_counts, self._volts)
        pack, counts, owner, owned = codec.COMMAND.pack_into, self._dac_counts, self.owner, self._owned
        for joint, msg in enumerate(self._command):
            if owned[joint]:
                pack(msg.data, 0, int(counts[joint]), owner)
                self._send(msg)
        self._tick += 1
        self._send_sync()

    def _send_sync(self) -> None:
        codec.SYNC.pack_into(self._sync.data, 0, self._tick % TICK_MODULUS)
        if self._log is not None:
            self._log.sync(self._tick)
        self._send(self._sync)
        if self._service is not None:
            self._service()

    @property
    def applied_volts(self) -> np.ndarray:
        """The D/A voltage commanded on the last write (quantized, saturated)."""
        return self._volts

    # ------------------------------------------------------------------ receiving

    def _fault(self, fault: Fault) -> None:
        """A fault seen while enabled: latched by the base class (0 V, disabled, reported)."""
        if self.enabled:
            self._latch(fault)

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
            if len(data) != 7:
                counters["frames_malformed"] += 1
                return
            raw_counts, echo, status = codec.FEEDBACK_RAW.unpack_from(data)
            state = status & STATUS_STATE_MASK
            if state > DriveState.FAULT:
                counters["frames_malformed"] += 1
                return
            seen = self._seen[joint]
            slot = echo % _SEEN
            if seen[slot] == echo:                 # this tick's feedback from this node, again
                counters["frames_duplicate"] += 1
                self._fault(Fault(FaultCode.PROTOCOL, joint,
                                  f"second FEEDBACK for tick {echo} from drive node {self.node_ids[joint]} "
                                  "(a second sender on the bus?)"))
                return
            expected = self._tick % TICK_MODULUS
            if echo != expected:
                if (expected - echo) % TICK_MODULUS < _HALF_TICKS:
                    counters["frames_late"] += 1
                    seen[slot] = echo
                else:
                    counters["frames_malformed"] += 1    # echo of a tick not sent yet: protocol violation
                return
            seen[slot] = echo
            self._got_tick[joint] = self._tick
            self._pending -= 1
            self._feedback.counts[joint] = raw_counts
            if self.enabled and self._tick > self._enable_tick:
                if state != DriveState.ENABLED or status & (STATUS_FAULT | STATUS_LIMITED | STATUS_REFUSED):
                    self._drive_says(joint, state, status)
                elif self._tick > self._enable_tick + 1:
                    self._command_fresh(joint, bool(status & STATUS_FRESH))
        elif kind == _HEARTBEAT:
            if len(data) != DLC[Command.HEARTBEAT]:
                counters["frames_malformed"] += 1
                return
            state, code, ms, cause, owner = codec.HEARTBEAT.unpack_from(data)
            if state > DriveState.FAULT or cause > _MAX_CAUSE:
                counters["frames_malformed"] += 1
                return
            counters["heartbeats"] += 1
            self._heard[joint] = True
            self._drive_state[joint] = DriveState(state)
            self._drive_fault[joint] = fault_code_from_drive(code)
            self._drive_owner[joint] = owner
            expect = self._expect
            if expect is not None and expect[0] == _HEARTBEAT and joint not in self._answers:
                if cause in expect[2] and (expect[1] < 0 or expect[1] == owner):     # this request's answer
                    self._answers[joint] = {"State": state, "FaultCode": code, "WatchdogMs": ms, "Cause": cause}
                    return
            if self.enabled:
                if cause in (Cause.DISABLE_REFUSED, Cause.ENABLE_REFUSED) and owner != self.owner:
                    self._fault(Fault(FaultCode.PROTOCOL, joint,
                                      f"drive node {self.node_ids[joint]} refused a "
                                      f"{'DISABLE' if cause == Cause.DISABLE_REFUSED else 'ENABLE'} from another "
                                      f"controller (owner token {owner})"))
                elif state != DriveState.ENABLED:
                    self._drive_says(joint, state, STATUS_FAULT if state == DriveState.FAULT else 0)
        elif kind == _WATCHDOG or kind == _CONFIG or kind == _DAC_CONFIG:
            self._reply(kind, joint, data)
        elif kind == _SYNC:
            counters["foreign_sync"] += 1
            self._intruder = self._intruder or "a SYNC this controller did not send"
            self._fault(Fault(FaultCode.PROTOCOL, None, "a second SYNC source on the bus"))
        else:                                             # a request to one of our nodes, not from us
            counters["foreign_commands"] += 1
            command = Command(msg.arbitration_id & 0x1F)
            self._intruder = self._intruder or f"a {command.name} to node {self.node_ids[joint]}"
            self._fault(Fault(FaultCode.PROTOCOL, joint,
                              f"a {command.name} to drive node {self.node_ids[joint]} that this controller "
                              "did not send (a second controller on the bus?)"))

    def _reply(self, kind: int, joint: int, data: bytearray) -> None:
        """WATCHDOG / CONFIG / DAC_CONFIG: taken only as the answer to the request now awaited."""
        command = {_WATCHDOG: Command.WATCHDOG, _CONFIG: Command.CONFIG, _DAC_CONFIG: Command.DAC_CONFIG}[kind]
        if len(data) != DLC[command]:
            self.counters["frames_malformed"] += 1
            return
        fields = dict(zip(codec.SIGNALS[command], codec.STRUCTS[command].unpack_from(data)))
        expect = self._expect
        awaited = _CONFIG if kind == _DAC_CONFIG else kind        # GET_CONFIG is answered by both
        if expect is None or expect[0] != awaited or fields["Seq"] != expect[1]:
            self.counters["frames_stale_reply"] += 1      # queued before, or nobody asked: ignored
            return
        if kind == _WATCHDOG:
            if fields["Result"] > _MAX_RESULT:
                self.counters["frames_malformed"] += 1
                return
            self._answers.setdefault(joint, fields)
            return
        parts = self._replies.setdefault(joint, {})
        parts.setdefault(kind, fields)
        if len(parts) == 2:
            self._answers.setdefault(joint, (parts[_CONFIG], parts[_DAC_CONFIG]))

    def _command_fresh(self, joint: int, fresh: bool) -> None:
        """The drive's CommandFresh bit: did this tick's COMMAND reach it?  Each miss is counted
        (``commands_lost``); ``missed_ticks_fault`` in a row - the drive holding an old voltage that
        long - is a BUS fault (the drive's own watchdog trips only after ``watchdog_s``)."""
        if fresh:
            self._commands_missed[joint] = 0
            return
        self.counters["commands_lost"] += 1
        self._commands_missed[joint] += 1
        if self._commands_missed[joint] >= self.stale_ticks_fault:
            self._fault(Fault(FaultCode.BUS, joint, f"drive node {self.node_ids[joint]} got no COMMAND for "
                                                    f"{self._commands_missed[joint]} ticks in a row (lost on the bus?)"))

    def _drive_says(self, joint: int, state: int, status: int) -> None:
        """The drive's own word while this controller has it enabled."""
        node = self.node_ids[joint]
        if state == DriveState.FAULT or status & STATUS_FAULT:
            code = self._drive_fault[joint]
            self._fault(Fault(code if code is not FaultCode.NONE else FaultCode.DRIVE_INTERNAL, joint,
                              f"drive node {node} latched a fault"))
        elif state != DriveState.ENABLED:
            self._fault(Fault(FaultCode.PROTOCOL, joint,
                              f"drive node {node} reports {DriveState(state).name} while this controller has it "
                              "enabled (a DISABLE it did not send?)"))
        elif status & STATUS_REFUSED:
            self._fault(Fault(FaultCode.PROTOCOL, joint,
                              f"drive node {node} refused a frame this controller did not send "
                              "(a second controller on the bus?)"))
        else:
            self._fault(Fault(FaultCode.OVER_VOLTAGE, joint,
                              f"drive node {node} clipped a command to its own voltage limit "
                              "(a COMMAND this controller did not send?)"))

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
        """Send with retries and doubling back-off; after the last failure latch a BUS fault
        (during the cyclic phase) unless ``report_fault`` is false."""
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
                if report_fault:
                    self._latch(Fault(FaultCode.BUS, None, f"CAN send failed after {retries} retries: {exc}"))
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

    # ------------------------------------------------------------------ figures

    def stats(self) -> dict:
        out = {"bus_load_pct": round(self.load.load_pct, 3), "bus_load_warning": self.load.warning,
               "bus_bitrate": self.load.bitrate, "bus_bits_per_tick": self.load.bits_per_tick,
               "owner_token": self.owner}
        out.update(self.counters)
        if self.drive is not None:
            out.update({f"drive_{key}": value for key, value in self.drive.counters.items()})
        return out
