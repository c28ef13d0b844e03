"""The simulated drive: the plant of ``drivers/sim`` behind the CAN drive protocol, one node per joint.

One :class:`SimulatedDrive` answers for every joint (the arm is coupled, so there is one plant), each
joint on its own node id.  Physics advance one period per SYNC (lost SYNCs, up to 16, are made up
from the tick numbers; a bigger jump resynchronizes without stepping), so a CAN run is as
deterministic as the in-process simulation and returns exactly the same counts: the same
:class:`SimPlant`, and the D/A counts turned back into volts with the same arithmetic as
``drivers.dac.quantize_to_volts``.

Three ways to run it:

* lockstep, in the controller's thread: :meth:`SimulatedDrive.service` drains the drive's own bus
  (on the same channel) and answers; clocks (heartbeat, watchdog) run on simulated time;
* on its own thread in process (``--realtime``): :meth:`run` with a stop event, wall-clock timers;
* standalone, as its own process: :func:`serve` (entry point ``servostack.simulated_drives: can``,
  used by ``servostack drive``), stepping on every SYNC it receives until SIGINT or SIGTERM.

The drive trusts nothing it receives (docs/protocol.md, "What the drive enforces"): it never applies
more than its own voltage limit whatever a COMMAND says (CiA 402 max torque 0x6072: clipped, counted,
``Limited`` status bit); it watches its own encoder against its position limits with a braking
envelope (CiA 402 software position limits 0x607D, moteus ``servopos.position_min/max``) and its
velocity limit, and on either it latches a fault after a quick stop (CiA 402 quick stop: brake to
standstill at the voltage limit, then 0 V); one controller owns it from ENABLE to DISABLE (the owner
token), others are refused and reported (``Refused`` status bit); a SYNC out of sequence while
ENABLED (a second SYNC source) trips it; ENABLE needs a watchdog; SET_WATCHDOG is bounded and refused
while ENABLED or in FAULT; any frame on an ESTOP identifier stops it.

State machine per node: BOOT -> DISABLED <-> ENABLED; ESTOP, the command watchdog, an out-of-range
command, a limit or a SYNC out of sequence -> FAULT (output 0 V), latched until CLEAR_FAULT
(-> DISABLED, the CiA 402 fault-reset transition).
"""
from __future__ import annotations

import threading
import time
from typing import Callable

import can
import numpy as np

from drivers.can import codec
from drivers.can.bus import Frame, open_bus
from drivers.can.options import validate as validate_options
from drivers.can.protocol import (ANY_LENGTH_COMMANDS, DLC, ESTOP_ALL_ID, MAX_SYNC_GAP, NO_OWNER, SYNC_ID,
                                  TICK_MODULUS, WATCHDOG_MAX_MS, WATCHDOG_MIN_MS, Cause, Command,
                                  DriveState, WatchdogResult, arbitration_id, status_byte)
from drivers.dac import DacQuantizer
from drivers.drive_limits import DriveLimits
from drivers.serving import serve_until_stopped
from drivers.sim.plant import plant_for_driver
from stack.encoder import EncoderDecoder
from stack.servoio import FaultCode

HEARTBEAT_PERIOD_S = 0.1          # 10 Hz
QUICK_STOP_CODES = frozenset({FaultCode.POSITION_LIMIT, FaultCode.VELOCITY_LIMIT})


class SimulatedDrive:
    """A multi-node simulated drive on one python-can bus."""

    def __init__(self, robot: dict, bus: can.BusABC, node_ids: list[int], *, substeps: int = 4,
                 noise_counts: float = 0.0, seed: int = 0, initial_deg: list[float] | None = None,
                 watchdog_s: float = 0.1, wall_clock: bool = False,
                 silent_after_s: float | None = None, limits: DriveLimits | None = None) -> None:
        self.bus = bus
        self.robot = robot
        self.node_ids = list(node_ids)
        self.wall_clock = wall_clock
        self.plant = plant_for_driver(robot, substeps, noise_counts, seed, initial_deg)
        self.period_s = self.plant.period_s
        self.dac = DacQuantizer(robot["dac"]["range_V"], robot["dac"]["bits"])
        self.limits = limits or DriveLimits(robot, self.dac)
        n = len(self.node_ids)
        self.state = [DriveState.BOOT] * n
        self.fault = [FaultCode.NONE] * n
        self.owner = [NO_OWNER] * n
        self.watchdog_ms = [int(round(watchdog_s * 1000))] * n
        self.command_counts = [0] * n
        self.applied_volts = np.zeros(n)           # what the amplifier put out over the last period
        self._since_command_s = [0.0] * n
        self._last_command_wall = [0.0] * n
        self._fresh = [False] * n
        self._limited = [False] * n                # a command was clipped since the last SYNC
        self._refused = [False] * n                # a frame to this node was refused since the last SYNC
        self._quick_stop = [False] * n
        self._brake = np.zeros(n)
        self._armed = [False] * n                  # the watchdog runs from the first COMMAND after ENABLE
        self._counts = np.zeros(n, dtype=np.int64)
        self._encoder = EncoderDecoder(robot["encoder"]["counts_per_rev"], robot["encoder"]["counter_bits"])
        self._theta = np.zeros(n)
        self._encoder_ready = False                # reset on the first SYNC's sample (no extra noise draw)
        self._omega = np.zeros(n)
        self._last_tick: int | None = None
        self._heartbeat_ticks = max(1, int(round(HEARTBEAT_PERIOD_S / self.period_s)))
        self._ticks_since_heartbeat = 0
        self._next_heartbeat_wall = 0.0
        # fault injection
        self.mute = False                          # the drive goes silent
        self.drop_feedback: set[int] = set()       # plant ticks whose FEEDBACK frames are not sent
        self.before_feedback: Callable[[int], None] | None = None   # called with the tick before answering
        self._silent_after_ticks = (None if silent_after_s is None
                                    else int(round(silent_after_s / self.period_s)))
        self.counters = {"frames_received": 0, "frames_sent": 0, "frames_unknown": 0,
                         "frames_malformed": 0, "send_failures": 0, "syncs": 0, "resyncs": 0,
                         "syncs_out_of_sequence": 0, "commands_clipped": 0, "frames_refused": 0,
                         "feedback_dropped": 0, "quick_stops": 0}
        self._feedback = [self._message(arbitration_id(node, Command.FEEDBACK), DLC[Command.FEEDBACK])
                          for node in self.node_ids]
        self._heartbeat = [self._message(arbitration_id(node, Command.HEARTBEAT), DLC[Command.HEARTBEAT])
                           for node in self.node_ids]
        self._handlers: dict[int, tuple[Callable[[int, bytearray], None], int, int]] = {}
        self._build_dispatch()

    # ------------------------------------------------------------------ set-up

    @staticmethod
    def _message(arbitration: int, dlc: int) -> can.Message:
        return Frame(arbitration_id=arbitration, is_extended_id=False, data=bytearray(dlc))

    def _build_dispatch(self) -> None:
        per_node = {Command.COMMAND: self._on_command, Command.ENABLE: self._on_enable,
                    Command.DISABLE: self._on_disable, Command.CLEAR_FAULT: self._on_clear_fault,
                    Command.ESTOP: self._on_estop, Command.SET_WATCHDOG: self._on_set_watchdog,
                    Command.GET_WATCHDOG: self._on_get_watchdog, Command.GET_CONFIG: self._on_get_config}
        for joint, node in enumerate(self.node_ids):
            for command, handler in per_node.items():
                dlc = -1 if command in ANY_LENGTH_COMMANDS else DLC[command]
                self._handlers[arbitration_id(node, command)] = (handler, joint, dlc)
        self._handlers[SYNC_ID] = (self._on_sync, -1, DLC[Command.SYNC])
        self._handlers[ESTOP_ALL_ID] = (self._on_estop, -1, -1)

    def start(self) -> None:
        """Boot: every node goes to DISABLED and announces itself with a heartbeat."""
        for joint in range(len(self.node_ids)):
            self.state[joint] = DriveState.DISABLED
            self._send_heartbeat(joint, Cause.BOOT)
        self._next_heartbeat_wall = time.monotonic() + HEARTBEAT_PERIOD_S

    # ------------------------------------------------------------------ running

    def service(self) -> int:
        """Handle every frame waiting on the bus (lockstep: called from the controller's thread)."""
        handled = 0
        recv = self.bus.recv
        msg = recv(0.0)
        while msg is not None:
            self.handle(msg)
            handled += 1
            msg = recv(0.0)
        if self.wall_clock:
            self.check_clocks(time.monotonic())
        return handled

    def run(self, stop: threading.Event, poll_s: float = 0.005) -> None:
        """Serve until ``stop`` is set, with wall-clock heartbeat and watchdog (thread or process)."""
        recv = self.bus.recv
        while not stop.is_set():
            msg = recv(poll_s)
            while msg is not None:        # everything already received first: a stall of this
                self.handle(msg)          # process must not look like a silent controller
                msg = recv(0.0)
            self.check_clocks(time.monotonic())

    def check_clocks(self, now: float) -> None:
        """Wall-clock duties: trip the command watchdog of silent controllers, 10 Hz heartbeats."""
        for joint in range(len(self.node_ids)):
            if (self.state[joint] is DriveState.ENABLED and self._armed[joint] and self.watchdog_ms[joint] > 0
                    and now - self._last_command_wall[joint] > self.watchdog_ms[joint] * 1e-3):
                self._trip(joint, FaultCode.WATCHDOG)
        if now >= self._next_heartbeat_wall:
            self._next_heartbeat_wall = now + HEARTBEAT_PERIOD_S
            for joint in range(len(self.node_ids)):
                self._send_heartbeat(joint, Cause.PERIODIC)

    def handle(self, msg: can.Message) -> None:
        """Dispatch one received frame; unknown and malformed frames are counted and dropped, and a
        malformed frame addressed to a node is reported to its owner (``Refused`` status bit)."""
        self.counters["frames_received"] += 1
        if msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame:
            self.counters["frames_unknown"] += 1
            return
        entry = self._handlers.get(msg.arbitration_id)
        if entry is None:
            try:      # another drive's frames are valid protocol frames, just not for us
                codec.classify(msg.arbitration_id)
            except codec.FrameError:
                self.counters["frames_unknown"] += 1
            return
        handler, joint, dlc = entry
        if dlc >= 0 and len(msg.data) != dlc:     # every other frame's length is fixed by the protocol
            self.counters["frames_malformed"] += 1
            if joint >= 0:
                self._refuse(joint)
            return
        try:
            handler(joint, msg.data)
        except (codec.FrameError, ValueError, IndexError):
            self.counters["frames_malformed"] += 1

    # ------------------------------------------------------------------ frame handlers

    def _on_sync(self, _joint: int, data: bytearray) -> None:
        (tick,) = codec.SYNC.unpack_from(data)
        self.counters["syncs"] += 1
        last = self._last_tick
        gap = 0 if last is None else (tick - last) % TICK_MODULUS
        if last is not None and (gap == 0 or gap > MAX_SYNC_GAP):
            self.counters["resyncs"] += 1
            if any(state is DriveState.ENABLED for state in self.state):
                self.counters["syncs_out_of_sequence"] += 1          # a second SYNC source?
                for joint in range(len(self.node_ids)):
                    if self.state[joint] is DriveState.ENABLED:
                        self._trip(joint, FaultCode.PROTOCOL)
            gap = 0                                  # (re)start of a cycle: sample only
        elif last is None:
            gap = 0
        for _ in range(gap):
            self._step()
        self._last_tick = tick
        if self._silent_after_ticks is not None and self.plant.ticks >= self._silent_after_ticks:
            self.mute = True
        self.plant.read_counts(self._counts)
        self._watch_limits(gap)
        if self.before_feedback is not None:
            self.before_feedback(tick)
        dropped = self.plant.ticks in self.drop_feedback
        for joint in range(len(self.node_ids)):
            state = self.state[joint]
            msg = self._feedback[joint]
            codec.FEEDBACK_RAW.pack_into(msg.data, 0, int(self._counts[joint]) & 0xFFFFFFFF, tick,
                                         status_byte(state, state is DriveState.FAULT, self._fresh[joint],
                                                     self._limited[joint], self._refused[joint]))
            self._fresh[joint] = self._limited[joint] = self._refused[joint] = False
            if dropped:
                self.counters["feedback_dropped"] += 1
            else:
                self._send(msg)
        if not self.wall_clock:                      # lockstep: 10 Hz of simulated time
            self._ticks_since_heartbeat += gap
            if self._ticks_since_heartbeat >= self._heartbeat_ticks:
                self._ticks_since_heartbeat = 0
                for joint in range(len(self.node_ids)):
                    self._send_heartbeat(joint, Cause.PERIODIC)

    def _watch_limits(self, gap: int) -> None:
        """The drive's own encoder against its limits (0x607D with a braking envelope, a velocity
        limit); the quick-stop braking voltage for the next period."""
        if not self._encoder_ready:
            self._encoder.reset(self._counts)
            self._encoder_ready = True
        theta = self._encoder.update(self._counts)
        if gap > 0:
            self._omega[:] = (theta - self._theta) / (gap * self.period_s)
        self._theta[:] = theta
        limits = self.limits
        for joint in range(len(self.node_ids)):
            w = float(self._omega[joint])
            if self.state[joint] is DriveState.ENABLED:
                code = limits.breach(joint, float(theta[joint]), w)
                if code is not None:
                    self._trip(joint, code)
            if self._quick_stop[joint]:
                brake = limits.braking_volts(joint, w)
                self._quick_stop[joint] = brake is not None
                self._brake[joint] = brake or 0.0

    def _step(self) -> None:
        """One period of physics under the held commands; the command watchdog runs on simulated time."""
        period = self.period_s
        volts = self.applied_volts
        for joint in range(len(self.node_ids)):
            if self.state[joint] is DriveState.ENABLED and self._armed[joint]:
                limit_s = self.watchdog_ms[joint] * 1e-3
                if limit_s > 0.0 and self._since_command_s[joint] + period > limit_s + 1e-9:
                    self._trip(joint, FaultCode.WATCHDOG)
            if self.state[joint] is DriveState.ENABLED:
                volts[joint] = self.dac.volts(self.command_counts[joint])
            elif self._quick_stop[joint]:
                volts[joint] = self._brake[joint]
            else:
                volts[joint] = 0.0
            self._since_command_s[joint] += period
        self.plant.step(volts)

    def _on_command(self, joint: int, data: bytearray) -> None:
        counts, owner = codec.COMMAND.unpack_from(data)
        if self.state[joint] is not DriveState.ENABLED or owner != self.owner[joint]:
            self._refuse(joint)                      # not enabled, or not from the owner
            return
        if not self.dac.in_range(counts):
            self._trip(joint, FaultCode.OVER_VOLTAGE)
            return
        limits = self.limits
        if counts > limits.hi_count[joint] or counts < limits.lo_count[joint]:
            counts = min(limits.hi_count[joint], max(limits.lo_count[joint], counts))    # 0x6072
            self.counters["commands_clipped"] += 1
            self._limited[joint] = True
        self.command_counts[joint] = counts
        self._armed[joint] = True
        self._since_command_s[joint] = 0.0
        if self.wall_clock:
            self._last_command_wall[joint] = time.monotonic()
        self._fresh[joint] = True

    def _on_enable(self, joint: int, data: bytearray) -> None:
        (owner,) = codec.OWNER.unpack_from(data)
        state = self.state[joint]
        if state is DriveState.ENABLED and owner == self.owner[joint]:
            self._send_heartbeat(joint, Cause.ENABLE, owner)            # a repeated ENABLE: acknowledged
            return
        if state is not DriveState.DISABLED or owner == NO_OWNER or self.watchdog_ms[joint] == 0:
            self._refuse(joint)
            self._send_heartbeat(joint, Cause.ENABLE_REFUSED, owner)
            return
        self.state[joint] = DriveState.ENABLED
        self.owner[joint] = owner
        self.command_counts[joint] = 0              # the output starts at 0 V
        self._armed[joint] = False
        self._since_command_s[joint] = 0.0
        self._last_command_wall[joint] = time.monotonic()
        self._send_heartbeat(joint, Cause.ENABLE, owner)

    def _on_disable(self, joint: int, data: bytearray) -> None:
        (owner,) = codec.OWNER.unpack_from(data)
        if self.state[joint] is DriveState.ENABLED:
            if owner != self.owner[joint]:
                self._refuse(joint)                  # a second controller cannot take the drive away
                self._send_heartbeat(joint, Cause.DISABLE_REFUSED, owner)
                return
            self.state[joint] = DriveState.DISABLED
            self.owner[joint] = NO_OWNER
        self.command_counts[joint] = 0
        self._send_heartbeat(joint, Cause.DISABLE, owner)

    def _on_clear_fault(self, joint: int, data: bytearray) -> None:
        if self.state[joint] is DriveState.FAULT:
            self.state[joint] = DriveState.DISABLED
            self.fault[joint] = FaultCode.NONE
            self.owner[joint] = NO_OWNER
            self._quick_stop[joint] = False
            self._brake[joint] = 0.0
        self._send_heartbeat(joint, Cause.CLEAR_FAULT)

    def _on_estop(self, joint: int, data: bytearray) -> None:
        for j in (range(len(self.node_ids)) if joint < 0 else (joint,)):
            self._trip(j, FaultCode.ESTOP)

    def _on_set_watchdog(self, joint: int, data: bytearray) -> None:
        ms, seq = codec.SET_WATCHDOG.unpack_from(data)
        if self.state[joint] in (DriveState.ENABLED, DriveState.FAULT):   # never weakened while moving
            result = WatchdogResult.WRONG_STATE
        elif not WATCHDOG_MIN_MS <= ms <= WATCHDOG_MAX_MS:
            result = WatchdogResult.OUT_OF_RANGE
        else:
            result = WatchdogResult.OK
            self.watchdog_ms[joint] = ms
        if result is not WatchdogResult.OK:
            self._refuse(joint)
        self._send_watchdog(joint, seq, result)

    def _on_get_watchdog(self, joint: int, data: bytearray) -> None:
        (seq,) = codec.SEQ.unpack_from(data)
        self._send_watchdog(joint, seq, WatchdogResult.OK)

    def _on_get_config(self, joint: int, data: bytearray) -> None:
        (seq,) = codec.SEQ.unpack_from(data)
        robot, node = self.robot, self.node_ids[joint]
        lo, hi = robot["dac"]["range_V"]
        config = self._message(arbitration_id(node, Command.CONFIG), DLC[Command.CONFIG])
        codec.CONFIG.pack_into(config.data, 0, int(round(self.period_s * 1e6)),
                               int(robot["encoder"]["counts_per_rev"][joint]),
                               int(robot["encoder"]["counter_bits"]), seq)
        dac = self._message(arbitration_id(node, Command.DAC_CONFIG), DLC[Command.DAC_CONFIG])
        codec.DAC_CONFIG.pack_into(dac.data, 0, int(round(lo * 1000)), int(round(hi * 1000)),
                                   int(round(self.limits.volt_limit[joint] * 1000)), int(robot["dac"]["bits"]), seq)
        self._send(config)
        self._send(dac)

    # ------------------------------------------------------------------ outputs

    def _refuse(self, joint: int) -> None:
        self.counters["frames_refused"] += 1
        self._refused[joint] = True

    def _trip(self, joint: int, code: FaultCode) -> None:
        """Latch a fault: output 0 V until CLEAR_FAULT (after a quick stop for the drive's own limits).
        An ESTOP always latches ESTOP, also over an older fault."""
        self.command_counts[joint] = 0
        self.applied_volts[joint] = 0.0
        if self.state[joint] is not DriveState.FAULT or (code is FaultCode.ESTOP
                                                        and self.fault[joint] is not FaultCode.ESTOP):
            self.state[joint] = DriveState.FAULT
            self.fault[joint] = code
            self.owner[joint] = NO_OWNER
            self._quick_stop[joint] = code in QUICK_STOP_CODES
            if self._quick_stop[joint]:
                self.counters["quick_stops"] += 1
            else:
                self._brake[joint] = 0.0
            self._send_heartbeat(joint, Cause.TRIP)

    def _send_heartbeat(self, joint: int, cause: Cause, owner: int | None = None) -> None:
        msg = self._heartbeat[joint]
        codec.HEARTBEAT.pack_into(msg.data, 0, int(self.state[joint]), int(self.fault[joint]),
                                  self.watchdog_ms[joint], int(cause),
                                  self.owner[joint] if owner is None else owner)
        self._send(msg)

    def _send_watchdog(self, joint: int, seq: int, result: WatchdogResult) -> None:
        msg = self._message(arbitration_id(self.node_ids[joint], Command.WATCHDOG), DLC[Command.WATCHDOG])
        codec.WATCHDOG.pack_into(msg.data, 0, self.watchdog_ms[joint], seq, int(result))
        self._send(msg)

    def _send(self, msg: can.Message) -> None:
        if self.mute:
            return
        try:
            self.bus.send(msg)
            self.counters["frames_sent"] += 1
        except can.CanError:
            self.counters["send_failures"] += 1


def drive_from_options(robot: dict, bus: can.BusABC, opts: dict, *, wall_clock: bool,
                       silent_after_s: float | None = None) -> SimulatedDrive:
    """The simulated drive configured by validated ``driver.options`` (in process or standalone)."""
    dac = DacQuantizer(robot["dac"]["range_V"], robot["dac"]["bits"])
    limits = DriveLimits.from_options(robot, dac, opts, volt_limit_V=opts["drive_volt_limit_V"])
    return SimulatedDrive(robot, bus, opts["node_ids"], substeps=opts["substeps"],
                          noise_counts=opts["noise_counts"], seed=opts["seed"],
                          initial_deg=opts["initial_deg"], watchdog_s=opts["drive_watchdog_s"],
                          wall_clock=wall_clock, silent_after_s=silent_after_s, limits=limits)


def serve(cfg: dict, interface: str | None = None, channel: str | None = None, bitrate: int | None = None,
          stop: threading.Event | None = None) -> int:
    """Entry point ``servostack.simulated_drives: can``: run the simulated drive until SIGINT/SIGTERM.

    ``cfg`` is a validated config; its ``driver.options`` (when ``driver.name`` is ``can``) give the
    node ids, plant options and the power-on watchdog; ``interface``/``channel``/``bitrate`` override
    them.  Raises :class:`stack.errors.BusError` if the bus is unavailable.  Returns 0.
    """
    robot = cfg["robot"]
    raw = cfg.get("driver", {}).get("options", {}) if cfg.get("driver", {}).get("name") == "can" else {}
    opts = validate_options(raw, robot)
    interface = interface or opts["interface"]
    channel = channel or opts["channel"]
    bus = open_bus(interface, channel, bitrate or opts["bitrate"])
    return serve_until_stopped(
        bus, lambda b: drive_from_options(robot, b, opts, wall_clock=True),
        lambda drive: (f"simulated drive: nodes {', '.join(map(str, drive.node_ids))} on {interface} {channel}, "
                       f"watchdog {drive.watchdog_ms[0]} ms"), stop)
