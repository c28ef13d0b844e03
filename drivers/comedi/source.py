"""Where the Comedi driver's encoder counts come from: the seam between the driver and its sources.

Two implementations: :class:`drivers.comedi.counter.CounterSource` (the driver's encoder path:
quadrature counters on the card) and :class:`drivers.comedi.loopback.LoopbackFixture` (a
hardware-in-the-loop test fixture: the AO voltages read back through the card's AI, a simulated plant).
"""
from __future__ import annotations

import abc

import numpy as np

from drivers.comedi.convert import ChannelTable
from drivers.comedi.lib import Comedilib
from stack.servoio import Fault, Feedback


class EncoderSource(abc.ABC):
    """One source of per-joint counts for :class:`drivers.comedi.servo.ComediServoIO`."""

    @abc.abstractmethod
    def open(self, lib: Comedilib, handle: int, ao: ChannelTable) -> None:
        """Find and check the subdevices, configure them; DriveError with a clear message if not."""

    @abc.abstractmethod
    def after_write(self, volts: np.ndarray, codes: np.ndarray) -> Fault | None:
        """Called once a tick after the D/A codes ``codes`` (for the commanded ``volts``) were written."""

    @abc.abstractmethod
    def read(self, fb: Feedback) -> None:
        """Fill ``fb.time_s`` and ``fb.counts``; a failed read sets ``fb.fault``."""

    def close(self) -> None:
        """Release what :meth:`open` took.  Optional."""

    def stats(self) -> dict:
        """Figures of the last trial for ``summary.json`` (reset by the call).  Optional."""
        return {}
