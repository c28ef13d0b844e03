"""A Python stand-in for comedilib (the methods of :class:`drivers.comedi.lib.Comedilib`), for tests.

By default it looks like the kernel's ``comedi_test`` device: subdevice 0 analog input and
subdevice 1 analog output, 8 channels each, 16 bits, ranges ±10 V and ±5 V (both), and
AO channel k reads back on AI channel k.  Counter subdevices can be added (``counters=2``: NI-style,
32 bits, 3 channels).  It keeps every code written (``writes``), every configuration instruction
(``configs``), and :meth:`vanish` makes every later call fail with ENODEV, as a card that is
unplugged or detached does.  Use it by replacing :func:`drivers.comedi.lib.load`, or pass it as
``ComediServoIO(..., lib=FakeComedilib())``.
"""
from __future__ import annotations

import errno
import os
from dataclasses import dataclass, field

from drivers.comedi import lib as comedi
from drivers.comedi.lib import ComediError, Range


@dataclass
class FakeSubdevice:
    kind: int
    channels: int
    maxdata: int
    ranges: list[Range] = field(default_factory=list)
    values: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not self.values:
            self.values = [0] * self.channels


def comedi_test_subdevices(ao_ranges: list[Range] | None = None, counters: int = 0) -> list[FakeSubdevice]:
    """The subdevices of ``comedi_test`` (plus ``counters`` NI-style 32-bit counter subdevices)."""
    ai = FakeSubdevice(comedi.SUBD_AI, 8, 0xFFFF, [Range(-10.0, 10.0, 0), Range(-5.0, 5.0, 0)])
    ao = FakeSubdevice(comedi.SUBD_AO, 8, 0xFFFF, ao_ranges or [Range(-10.0, 10.0, 0), Range(-5.0, 5.0, 0)])
    return [ai, ao] + [FakeSubdevice(comedi.SUBD_COUNTER, 3, 0xFFFFFFFF, [Range(0, 1, 2)])
                       for _ in range(counters)]


class FakeComedilib:
    """comedilib for one device file, in Python; ``ai_follows_ao`` is comedi_test's loopback."""

    def __init__(self, path: str = "/dev/comedi0", subdevices: list[FakeSubdevice] | None = None,
                 ai_follows_ao: bool = True) -> None:
        self.path = path
        self.subdevices = subdevices if subdevices is not None else comedi_test_subdevices()
        self.ai_follows_ao = ai_follows_ao
        self.writes: list[tuple[int, int, int]] = []      # (subdevice, channel, code), in order
        self.configs: list[tuple[int, list[int]]] = []
        self.opened = 0
        self.gone = False
        self._next = 100

    def vanish(self) -> None:
        """From now on every call fails with ENODEV (the device was unplugged or detached)."""
        self.gone = True

    def _check(self, call: str) -> None:
        if self.gone:
            raise ComediError(errno.ENODEV, f"{call}: {os.strerror(errno.ENODEV)}")

    def _sub(self, subdevice: int, call: str) -> FakeSubdevice:
        self._check(call)
        if not 0 <= subdevice < len(self.subdevices):
            raise ComediError(errno.EINVAL, f"{call}: {os.strerror(errno.EINVAL)}")
        return self.subdevices[subdevice]

    def open(self, path: str) -> int:
        if path != self.path or self.gone:
            raise ComediError(errno.ENOENT, f"comedi_open({path}): {os.strerror(errno.ENOENT)}")
        self.opened += 1
        self._next += 1
        return self._next

    def close(self, handle: int) -> None:
        self.opened -= 1

    def board(self, handle: int) -> str:
        return "comedi_test/comedi_test"

    def n_subdevices(self, handle: int) -> int:
        self._check("comedi_get_n_subdevices")
        return len(self.subdevices)

    def subdevice_type(self, handle: int, subdevice: int) -> int:
        return self._sub(subdevice, "comedi_get_subdevice_type").kind

    def find_subdevice_by_type(self, handle: int, kind: int, start: int = 0) -> int | None:
        self._check("comedi_find_subdevice_by_type")
        for index in range(start, len(self.subdevices)):
            if self.subdevices[index].kind == kind:
                return index
        return None

    def n_channels(self, handle: int, subdevice: int) -> int:
        return self._sub(subdevice, "comedi_get_n_channels").channels

    def maxdata(self, handle: int, subdevice: int, channel: int) -> int:
        return self._sub(subdevice, "comedi_get_maxdata").maxdata

    def n_ranges(self, handle: int, subdevice: int, channel: int) -> int:
        return len(self._sub(subdevice, "comedi_get_n_ranges").ranges)

    def get_range(self, handle: int, subdevice: int, channel: int, index: int) -> Range:
        return self._sub(subdevice, "comedi_get_range").ranges[index]

    def data_write(self, handle: int, subdevice: int, channel: int, rng: int, aref: int, code: int) -> None:
        sub = self._sub(subdevice, "comedi_data_write")
        if not 0 <= code <= sub.maxdata or channel >= sub.channels:
            raise ComediError(errno.EINVAL, f"comedi_data_write: {os.strerror(errno.EINVAL)}")
        sub.values[channel] = code
        self.writes.append((subdevice, channel, code))
        if self.ai_follows_ao and sub.kind == comedi.SUBD_AO:
            ai = self.find_subdevice_by_type(handle, comedi.SUBD_AI)
            if ai is not None and channel < self.subdevices[ai].channels:
                self.subdevices[ai].values[channel] = code

    def data_read(self, handle: int, subdevice: int, channel: int, rng: int, aref: int) -> int:
        sub = self._sub(subdevice, "comedi_data_read")
        return sub.values[channel]

    def config(self, handle: int, subdevice: int, channel: int, data: list[int]) -> list[int]:
        self._sub(subdevice, "comedi_do_insn")
        self.configs.append((subdevice, list(data)))
        return list(data)

    def ao_volts(self, channel: int, subdevice: int = 1) -> float:
        """The voltage the fake AO channel puts out now (comedi_to_phys of its code, range 0)."""
        sub = self.subdevices[subdevice]
        r = sub.ranges[0]
        return r.min + sub.values[channel] * (r.max - r.min) / sub.maxdata
