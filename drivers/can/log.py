"""CAN traffic logging in python-can's file formats, chosen by suffix (.log candump, .asc, .blf).

One clock stamps every frame, sent and received alike:

* lockstep (simulated time): SYNC k is stamped ``t0 + k * period`` exactly, and every other frame
  after the frame before it by its worst-case bit time on the configured bit rate (capped inside
  the period, strictly increasing), so ``cantools`` and ``python -m can.player`` see the run as it
  would happen on a bus: 1 ms SYNC spacing, 12 s of control replayed in 12 s;
* real time: the wall clock (``time.time()``) at the moment the controller sends or handles a frame.
"""
from __future__ import annotations

import math
import time

import can

from drivers.can.busload import frame_bits
from stack.errors import ConfigError

_CAP = 0.9                  # frames after a SYNC are stamped within 90 % of the period


class CanLog:
    """Writes every frame the controller sends or receives; ``close()`` flushes (idempotent)."""

    def __init__(self, path: str, channel: str, *, period_s: float = 0.001, bitrate: int = 1_000_000,
                 simulated_time: bool = True) -> None:
        try:
            self._writer = can.Logger(path)
        except (OSError, ValueError) as exc:
            raise ConfigError(f"cannot write the CAN log {path!r}: {exc}", "driver.options.log_file") from None
        self.channel = channel
        self.simulated_time = simulated_time
        # simulated time in whole microseconds (candump's resolution), as integers: no rounding drift
        self._period_us = max(1, int(round(period_s * 1e6)))
        self._us_per_bit = 1e6 / bitrate
        self._t0_us = int(time.time()) * 1_000_000    # whole seconds: SYNC stamps stay exact multiples
        self._base_us = self._t0_us - self._period_us  # frames before SYNC 0 belong to the period before
        self._offset_us = 0
        self._last_us = -1
        self._last = -1.0

    def sync(self, tick: int) -> None:
        """The next frame is SYNC ``tick`` (the controller's unwrapped tick count): the clock is at
        ``tick`` periods."""
        self._base_us = self._t0_us + tick * self._period_us
        self._offset_us = 0

    def _stamp(self, msg: can.Message) -> float:
        if not self.simulated_time:
            t = time.time()
            if t <= self._last:
                t = self._last + 1e-6
            self._last = t
            return t
        us = self._base_us + self._offset_us
        bits = frame_bits(min(len(msg.data), 8), msg.is_extended_id)
        self._offset_us = min(self._offset_us + int(math.ceil(bits * self._us_per_bit)),
                              int(_CAP * self._period_us))
        if us <= self._last_us:
            us = self._last_us + 1
        self._last_us = us
        return us / 1_000_000

    def sent(self, msg: can.Message) -> None:
        copy = can.Message(timestamp=self._stamp(msg), arbitration_id=msg.arbitration_id,
                           is_extended_id=msg.is_extended_id, data=bytes(msg.data), channel=self.channel,
                           is_rx=False)
        self._writer.on_message_received(copy)

    def received(self, msg: can.Message) -> None:
        copy = can.Message(timestamp=self._stamp(msg), arbitration_id=msg.arbitration_id,
                           is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                           is_error_frame=msg.is_error_frame, dlc=msg.dlc, data=bytes(msg.data),
                           channel=self.channel, is_rx=True)
        self._writer.on_message_received(copy)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.stop()
            self._writer = None
