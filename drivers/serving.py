"""Serving a simulated drive standalone (``servostack drive``): one loop for every simulated drive.

:func:`serve_until_stopped` is what the entry points ``servostack.simulated_drives`` (``can``:
``drivers.can.simdrive.serve``, ``cia402``: ``drivers.cia402.drive.serve``) share: SIGINT and
SIGTERM set the stop event (when called from the main thread; the previous handlers come back
afterwards), the drive announces itself on stderr, starts and runs on the wall clock until stopped,
and the bus is shut down whatever happened.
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
