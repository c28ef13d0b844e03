"""python-canopen networks for the two clocks servostack runs a CANopen bus on.

* :class:`ClockedNetwork`: periodic frames (heartbeats) are sent by whoever owns the clock, through
  :meth:`ClockedNetwork.run_clock` -- on simulated time in lockstep, on the monotonic clock in a drive
  process -- instead of by python-can's background threads.  ``send_periodic`` returns a
  :class:`ClockedTask`, which has the interface python-canopen's NMT slave uses for its heartbeat.
* :class:`LockstepNetwork`: the master's network when the emulated drive runs in the same thread.
  No notifier thread: every frame the master sends is followed by one service of the drive and one
  drain of the master's receive queue (:meth:`LockstepNetwork.pump`), so python-canopen's blocking
  SDO client finds its answer already queued and a run is deterministic.

On a real bus the master uses python-canopen's own ``Network.connect()`` (a notifier thread).
"""
from __future__ import annotations

import struct
from typing import Callable

import can
import canopen


class ClockedTask:
    """A periodic frame sent from :meth:`ClockedNetwork.run_clock` (python-canopen's
    ``PeriodicMessageTask`` interface: ``stop()`` and ``update(data)``).  Sent once at creation, as
    python-can's cyclic tasks are, then every ``period`` of the owner's clock."""

    def __init__(self, network: "ClockedNetwork", can_id: int, data: bytes, period: float) -> None:
        self.network = network
        self.can_id = can_id
        self.data = bytes(data or b"")
        self.period = float(period)
        self.active = True
        self.next_due = network.now + self.period
        network.send_message(can_id, self.data)

    def due(self, now: float) -> None:
        if self.active and now + 1e-12 >= self.next_due:
            self.next_due += self.period
            if self.next_due <= now:                   # fell far behind: no burst of stale frames
                self.next_due = now + self.period
            self.network.send_message(self.can_id, self.data)

    def stop(self) -> None:
        self.active = False
        if self in self.network.tasks:
            self.network.tasks.remove(self)

    def update(self, data: bytes) -> None:
        self.data = bytes(data)


class ClockedNetwork(canopen.Network):
    """A python-canopen network polled by its owner, with periodic frames on the owner's clock."""

    def __init__(self, bus: can.BusABC) -> None:
        super().__init__(bus)
        self.tasks: list[ClockedTask] = []
        self.now = 0.0
        self.mute = False                      # fault injection: nothing leaves this network
        self.fast: dict[int, Callable[[bytearray], None]] = {}
        # a frame its decoder cannot parse (struct.error: too short): handed here; None: raised
        self.on_bad_frame: Callable[[int, bytes, Exception], None] | None = None

    def send_periodic(self, can_id: int, data: bytes, period: float, remote: bool = False) -> ClockedTask:
        task = ClockedTask(self, can_id, data, period)
        self.tasks.append(task)
        return task

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        if not self.mute:
            super().send_message(can_id, data, remote)

    def run_clock(self, now: float) -> None:
        self.now = now
        for task in list(self.tasks):
            task.due(now)

    def poll(self, timeout: float = 0.0, limit: int = 0) -> int:
        """Dispatch every frame waiting on the bus (the first wait up to ``timeout``; at most
        ``limit`` frames if given, so that a busy bus cannot starve the owner's clock) to the
        subscribers, as python-canopen's notifier would; the cyclic frames registered in ``fast``
        (SYNC, PDOs: the hot path) go straight to their handler with their data."""
        handled = 0
        recv, notify, fast = self.bus.recv, self.notify, self.fast
        msg = recv(timeout)
        while msg is not None:
            if not (msg.is_error_frame or msg.is_remote_frame):
                handler = fast.get(msg.arbitration_id)
                try:
                    if handler is not None:
                        handler(msg.data)
                    else:
                        notify(msg.arbitration_id, msg.data, msg.timestamp)
                except (struct.error, IndexError) as exc:
                    if self.on_bad_frame is None:
                        raise
                    self.on_bad_frame(msg.arbitration_id, bytes(msg.data), exc)
            handled += 1
            if handled == limit:
                break
            msg = recv(0.0)
        return handled


class LockstepNetwork(ClockedNetwork):
    """The master's network in lockstep with an in-process drive: each send is answered at once."""

    def __init__(self, bus: can.BusABC, service: Callable[[], object]) -> None:
        super().__init__(bus)
        self.service = service

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        super().send_message(can_id, data, remote)
        self.pump()

    def pump(self) -> None:
        """Let the drive handle what was sent, then dispatch its answers."""
        self.service()
        self.poll(0.0)
