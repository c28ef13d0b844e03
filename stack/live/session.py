"""The loop's side of the live view: the ring, the tap on the loop, the view's process.

``attach(runner, "127.0.0.1:0")`` creates the ring (once, sized for ``seconds`` of rows), installs
a tap on ``runner.loop`` that copies each recorded row and the pacer's lateness of that tick into
the ring, and starts the view (``python -m stack.live.server``) as its own process, which prints
its URL.  ``close()`` stops the view and frees the ring.  The tap costs one compiled call per tick.
"""
from __future__ import annotations

import logging
import subprocess
import sys
from typing import Callable

import numpy as np

from stack.errors import ConfigError, DriveError
from stack.jit import njit
from stack.live.ring import Ring

log = logging.getLogger(__name__)
_NO_LATENESS = np.zeros(1)


@njit
def push_row(data: np.ndarray, header: np.ndarray, rec: np.ndarray, k: int, lateness: np.ndarray,
             li: int) -> None:
    """Copy row ``k`` of the loop's record and the lateness ``lateness[li]`` (li < 0: none) into
    the ring's next slot, then publish it by incrementing the count (compiled: no allocation)."""
    cap = data.shape[0]
    count = int(header[4])
    slot = count % cap
    w = rec.shape[1]
    for i in range(w):
        data[slot, i] = rec[k, i]
    data[slot, w] = lateness[li] if li >= 0 else 0.0
    header[4] = count + 1


def parse_address(text: str) -> tuple[str, int]:
    """``HOST:PORT``, ``:PORT`` or ``HOST`` (port 0: any free port)."""
    host, _, port = text.rpartition(":") if ":" in text else (text, "", "0")
    host = host or "127.0.0.1"
    try:
        p = int(port or 0)
    except ValueError:
        raise ConfigError(f"expected HOST:PORT, got {text!r}", "--live") from None
    if not 0 <= p <= 65535:
        raise ConfigError(f"expected a port in 0..65535, got {p}", "--live")
    return host, p


class Tap:
    """``tap(rec, k)``: push row k and this tick's lateness (from the runner's pacer) into the ring."""

    def __init__(self, ring: Ring, runner) -> None:
        self.ring = ring
        self.runner = runner
        self.data, self.header = ring.data, ring.header

    def __call__(self, rec: np.ndarray, k: int) -> None:
        pacer = self.runner.pacer
        if pacer is None:
            push_row(self.data, self.header, rec, k, _NO_LATENESS, -1)
        else:
            push_row(self.data, self.header, rec, k, pacer.lateness_s,
                     min(pacer.count, pacer.lateness_s.shape[0]) - 1)


class LiveView:
    """A running view: ``url``, ``ring``; ``close()`` stops the view process and frees the ring."""

    def __init__(self, ring: Ring, proc: subprocess.Popen, url: str) -> None:
        self.ring, self.proc, self.url = ring, proc, url

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.ring.close()


def start_view(ring: Ring, address: str, title: str = "", linger_s: float = 0.0) -> LiveView:
    """Start the view process on ``ring`` and wait (≤ 20 s) for it to print its URL."""
    host, port = parse_address(address)
    cmd = [sys.executable, "-m", "stack.live.server", ring.name, "--host", host, "--port", str(port),
           "--title", title]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline() if proc.stdout else ""
    if not line.startswith("http://"):
        err = proc.stderr.read() if proc.stderr and proc.poll() is not None else ""
        proc.kill()
        ring.close()
        raise DriveError(f"live view did not start: {(err or line).strip().splitlines()[-1:] or 'no output'}")
    return LiveView(ring, proc, line.strip())


def attach(runner, address: str = "127.0.0.1:0", say: Callable[[str], None] | None = None,
           seconds: float = 10.0) -> LiveView:
    """Serve a live view of ``runner``'s loop at ``address``; returns the LiveView (close it)."""
    loop = runner.loop
    capacity = max(1024, int(round(seconds / loop.period_s)))
    ring = Ring.create(loop.n, capacity, loop.period_s)
    warm = np.zeros((1, ring.width - 1))
    push_row(ring.data, ring.header, warm, 0, _NO_LATENESS, -1)   # compile before the first tick
    ring.header[4] = 0
    view = start_view(ring, address, runner.cfg.get("name", ""))
    loop.tap = Tap(ring, runner)
    log.info("live view on %s (ring %s, %d rows)", view.url, ring.name, capacity)
    if say is not None:
        say(f"live view: {view.url}")
    return view
