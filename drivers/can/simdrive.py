"""The simulated drive: the plant of ``drivers/sim`` behind the CAN drive protocol, one node per joint.

One :class:`SimulatedDrive` answers for every joint (the arm is coupled, so there is one plant), each
joint on its own node id.  Physics advance one period per SYNC (lost SYNCs, up to 16, are made up
from the tick numbers; a bigger jump resynchronizes without stepping), so a CAN run is as
deterministic as the in-process simulation and returns exactly the same counts: the same
:class:`AdeptPlant`, and the D/A counts turned back into volts with the same arithmetic as
``drivers.dac.quantize_to_volts``.

Three ways to run it:

* lockstep, in the controller's thread: :meth:`SimulatedDrive.service` drains the drive's own bus
  (on the same channel) and answers; clocks (heartbeat, watchdog) run on simulated time;
* on its own thread in process (``--realtime``): :meth:`run` with a stop event, wall-clock timers;
* standalone, as its own process: :func:`serve` (entry point ``servostack.simulated_drives: can``,
  used by ``servostack drive``), stepping on every SYNC it receives until SIGINT or SIGTERM.

State machine per node: BOOT -> DISABLED <-> ENABLED; ESTOP, the command watchdog or an
out-of-range command -> FAULT (output 0 V), latched until CLEAR_FAULT (-> DISABLED).
"""
from __future__ import annotations

import signal
import sys
import threading
import time
from typing import Callable

import can
import numpy as np

from drivers.can import codec
from drivers.can.bus import Frame, open_bus
from drivers.can.options import validate as validate_options
from drivers.can.protocol import (DLC, ESTOP_ALL_ID, MAX_SYNC_GAP, SYNC_ID, TICK_MODULUS,
                                  Command, DriveState, arbitration_id, status_byte)
from drivers.dac import DacQuantizer
from drivers.sim.plant import AdeptPlant
from stack.errors import ConfigError
from stack.servoio import FaultCode

HEARTBEAT_PERIOD_S = 0.1          # 10 Hz


class SimulatedDrive:
    """A multi-node simulated drive on one python-can bus."""

    def __init__(self, robot: dict, bus: can.BusABC, node_ids: list[int], *, substeps: int = 4,
                 noise_counts: float = 0.0, seed: int = 0, initial_deg: list[float] | None = None,
                 watchdog_s: float = 0.1, wall_clock: bool = False,
                 silent_after_s: float | None = None) -> None:
        self.bus = bus
        self.node_ids = list(node_ids)
        self.wall_clock = wall_clock
        try:
            self.plant = AdeptPlant(robot, substeps, noise_counts, seed, initial_deg)
        except ValueError as exc:
            raise ConfigError(str(exc), "driver.options.substeps") from None
        self.period_s = self.plant.period_s
        self.dac = DacQuantizer(robot["dac"]["range_V"], robot["dac"]["bits"])
        n = len(self.node_ids)
        self.state = [DriveState.BOOT] * n
        self.fault = [FaultCode.NONE] * n
        self.watchdog_ms = [int(round(watchdog_s * 1000))] * n
        self.command_counts = [0] * n
        self.applied_volts = np.zeros(n)           # what the amplifier put out over the last period
        self._since_command_s = [0.0] * n
        self._last_command_wall = [0.0] * n
        self._fresh = [False] * n
        self._armed = [False] * n                  # the watchdog runs from the first COMMAND after ENABLE
        self._counts = np.zeros(n, dtype=np.int64)
        self._last_tick: int | None = None
        self._heartbeat_ticks = max(1, int(round(HEARTBEAT_PERIOD_S / self.period_s)))
        self._ticks_since_heartbeat = 0
        self._next_heartbeat_wall = 0.0
        self.mute = False                          # fault injection: the drive goes silent
        self._silent_after_ticks = (None if silent_after_s is None
                                    else int(round(silent_after_s / self.period_s)))
        self.counters = {"frames_received": 0, "frames_sent": 0, "frames_unknown": 0,
                         "frames_malformed": 0, "send_failures": 0, "syncs": 0, "resyncs": 0}
        self._feedback = [self._message(arbitration_id(node, Command.FEEDBACK), 7) for node in self.node_ids]
        self._heartbeat = [self._message(arbitration_id(node, Command.HEARTBEAT), 4) for node in self.node_ids]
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
                    Command.GET_WATCHDOG: self._on_get_watchdog}
        for joint, node in enumerate(self.node_ids):
            for command, handler in per_node.items():
                self._handlers[arbitration_id(node, command)] = (handler, joint, DLC[command])
        self._handlers[SYNC_ID] = (self._on_sync, -1, DLC[Command.SYNC])
        self._handlers[ESTOP_ALL_ID] = (self._on_estop, -1, DLC[Command.ESTOP])

    def start(self) -> None:
        """Boot: every node goes to DISABLED and announces itself with a heartbeat."""
        for joint in range(len(self.node_ids)):
            self.state[joint] = DriveState.DISABLED
            self._send_heartbeat(joint)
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
            if msg is not None:
                self.handle(msg)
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
                self._send_heartbeat(joint)

    def handle(self, msg: can.Message) -> None:
        """Dispatch one received frame; unknown and malformed frames are counted and dropped."""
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
        if len(msg.data) != dlc:                  # every frame's length is fixed by the protocol (DLC)
            self.counters["frames_malformed"] += 1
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
        if last is None or gap == 0 or gap > MAX_SYNC_GAP:
            if last is not None:
                self.counters["resyncs"] += 1
            gap = 0                                  # (re)start of a cycle: sample only
        for _ in range(gap):
            self._step()
        self._last_tick = tick
        if self._silent_after_ticks is not None and self.plant.ticks >= self._silent_after_ticks:
            self.mute = True
        self.plant.read_counts(self._counts)
        for joint in range(len(self.node_ids)):
            state = self.state[joint]
            msg = self._feedback[joint]
            codec.FEEDBACK.pack_into(msg.data, 0, int(self._counts[joint]) & 0xFFFFFFFF, tick,
                                     status_byte(state, state is DriveState.FAULT, self._fresh[joint]))
            self._fresh[joint] = False
            self._send(msg)
        if not self.wall_clock:                      # lockstep: 10 Hz of simulated time
            self._ticks_since_heartbeat += gap
            if self._ticks_since_heartbeat >= self._heartbeat_ticks:
                self._ticks_since_heartbeat = 0
                for joint in range(len(self.node_ids)):
                    self._send_heartbeat(joint)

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
            else:
                volts[joint] = 0.0
            self._since_command_s[joint] += period
        self.plant.step(volts)

    def _on_command(self, joint: int, data: bytearray) -> None:
        (counts,) = codec.COMMAND.unpack_from(data)
        if self.state[joint] is not DriveState.ENABLED:
            return
        if not self.dac.in_range(counts):
            self._trip(joint, FaultCode.OVER_VOLTAGE)
            return
        self.command_counts[joint] = counts
        self._armed[joint] = True
        self._since_command_s[joint] = 0.0
        if self.wall_clock:
            self._last_command_wall[joint] = time.monotonic()
        self._fresh[joint] = True

    def _on_enable(self, joint: int, data: bytearray) -> None:
        if self.state[joint] is DriveState.DISABLED:
            self.state[joint] = DriveState.ENABLED
            self.command_counts[joint] = 0              # the output starts at 0 V
            self._armed[joint] = False
            self._since_command_s[joint] = 0.0
            self._last_command_wall[joint] = time.monotonic()
        self._send_heartbeat(joint)                     # acknowledges (or shows the refusal)

    def _on_disable(self, joint: int, data: bytearray) -> None:
        if self.state[joint] is DriveState.ENABLED:
            self.state[joint] = DriveState.DISABLED
        self.command_counts[joint] = 0
        self._send_heartbeat(joint)

    def _on_clear_fault(self, joint: int, data: bytearray) -> None:
        if self.state[joint] is DriveState.FAULT:
            self.state[joint] = DriveState.DISABLED
            self.fault[joint] = FaultCode.NONE
        self._send_heartbeat(joint)

    def _on_estop(self, joint: int, data: bytearray) -> None:
        for j in (range(len(self.node_ids)) if joint < 0 else (joint,)):
            self._trip(j, FaultCode.ESTOP)

    def _on_set_watchdog(self, joint: int, data: bytearray) -> None:
        (ms,) = codec.WATCHDOG.unpack_from(data)
        if self.state[joint] is not DriveState.ENABLED:     # never weakened while moving
            self.watchdog_ms[joint] = ms
        self._send_watchdog(joint)

    def _on_get_watchdog(self, joint: int, data: bytearray) -> None:
        self._send_watchdog(joint)

    # ------------------------------------------------------------------ outputs

    def _trip(self, joint: int, code: FaultCode) -> None:
        """Latch a fault: output 0 V until CLEAR_FAULT."""
        self.command_counts[joint] = 0
        self.applied_volts[joint] = 0.0
        if self.state[joint] is not DriveState.FAULT:
            self.state[joint] = DriveState.FAULT
            self.fault[joint] = code
            self._send_heartbeat(joint)

    def _send_heartbeat(self, joint: int) -> None:
        msg = self._heartbeat[joint]
        codec.HEARTBEAT.pack_into(msg.data, 0, int(self.state[joint]), int(self.fault[joint]),
                                  self.watchdog_ms[joint])
        self._send(msg)

    def _send_watchdog(self, joint: int) -> None:
        msg = self._message(arbitration_id(self.node_ids[joint], Command.WATCHDOG), 2)
        codec.WATCHDOG.pack_into(msg.data, 0, self.watchdog_ms[joint])
        self._send(msg)

    def _send(self, msg: can.Message) -> None:
        if self.mute:
            return
        try:
            self.bus.send(msg)
            self.counters["frames_sent"] += 1
        except can.CanError:
            self.counters["send_failures"] += 1


class DriveThread:
    """A :class:`SimulatedDrive` served on its own thread (real-time mode in process)."""

    def __init__(self, drive: SimulatedDrive) -> None:
        self.drive = drive
        self._stop = threading.Event()
        self._thread = threading.Thread(target=drive.run, args=(self._stop,), name="simulated-drive",
                                        daemon=True)

    def start(self) -> None:
        self.drive.start()
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)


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
    stop = stop or threading.Event()
    previous: dict[int, object] = {}
    if threading.current_thread() is threading.main_thread():
        for signum in (signal.SIGINT, signal.SIGTERM):
            previous[signum] = signal.signal(signum, lambda *_: stop.set())
    try:
        drive = SimulatedDrive(robot, bus, opts["node_ids"], substeps=opts["substeps"],
                               noise_counts=opts["noise_counts"], seed=opts["seed"],
                               initial_deg=opts["initial_deg"], watchdog_s=opts["drive_watchdog_s"],
                               wall_clock=True)
        print(f"simulated drive: nodes {', '.join(map(str, drive.node_ids))} on {interface} {channel}, "
              f"watchdog {drive.watchdog_ms[0]} ms; Ctrl-C to stop", file=sys.stderr, flush=True)
        drive.start()
        drive.run(stop)
    finally:
        bus.shutdown()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    return 0
