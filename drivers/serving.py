"""Serving a simulated drive: standalone (``servostack drive``) or on a thread of the run's process.

:func:`serve_until_stopped` is what the entry points ``servostack.simulated_drives`` (``can``:
``drivers.can.simdrive.serve``, ``cia402``: ``drivers.cia402.drive.serve``) share: SIGINT and
SIGTERM set the stop event (when called from the main thread; the previous handlers come back
afterwards), the drive announces itself on stderr, starts and runs on the wall clock until stopped,
and the bus is shut down whatever happened.  :class:`DriveThread` serves a drive on its own thread
(the CAN and CiA 402 drivers' real-time runs in one process).
"""
from __future__ import annotations

import signal
import sys
import threading
from typing import Callable, Protocol

import can


class ServedDrive(Protocol):
    def start(self) -> None: ...
    def run(self, stop: threading.Event) -> None: ...


class DriveThread:
    """A simulated drive served on its own daemon thread until :meth:`stop`."""

    def __init__(self, drive: ServedDrive, name: str = "simulated-drive") -> None:
        self.drive = drive
        self._stop = threading.Event()
        self._thread = threading.Thread(target=drive.run, args=(self._stop,), name=name, daemon=True)

    def start(self) -> None:
        self.drive.start()
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)


def serve_until_stopped(bus: can.BusABC, make_drive: Callable[[can.BusABC], ServedDrive],
                        describe: Callable[[ServedDrive], str], stop: threading.Event | None = None) -> int:
    """Build the drive on ``bus`` and run it until ``stop`` is set (or SIGINT/SIGTERM).  Returns 0."""
    stop = stop or threading.Event()
    previous: dict[int, object] = {}
    if threading.current_thread() is threading.main_thread():
        for signum in (signal.SIGINT, signal.SIGTERM):
            previous[signum] = signal.signal(signum, lambda *_: stop.set())
    try:
        drive = make_drive(bus)
        print(f"{describe(drive)}; Ctrl-C to stop", file=sys.stderr, flush=True)
        drive.start()
        drive.run(stop)
    finally:
        bus.shutdown()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    return 0
