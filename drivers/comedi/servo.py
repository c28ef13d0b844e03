"""``ComediServoIO``: the ServoIO contract on a Comedi data-acquisition card (``driver: {name: comedi}``).

Per joint one analog-output channel (device, subdevice, channel, range) and one encoder source
(``drivers/comedi/counter.py``: a quadrature counter on the card; or, for test rigs, the
``loopback_fixture`` of ``drivers/comedi/loopback.py``).  What is checked at open, each failure a
:class:`DriveError` (exit 3) naming the option: the device opens; the AO subdevice exists and is
analog output; each channel and range exists; the range is in volts, contains 0 V and covers
±``robot.volt_limit_V[j]``; the encoder source's own subdevices (see its module).

Writes: the base class has already put out 0 V unless enabled, replaced NaN/inf by 0 V (fault) and
clipped to ``spec.volt_limit``; here the voltage becomes a raw code with ``comedi_from_phys``
arithmetic (``drivers/comedi/convert.py``), held inside the codes of ±limit, and is written with one
``comedi_data_write`` per joint.  Disable (and enable, open and close) write each range's 0 V code.
A failed call (the device vanished: ``ENODEV``) latches a BUS fault; the loop then stops safely.
"""
from __future__ import annotations

import time

import numpy as np

from drivers.comedi import lib as comedi
from drivers.comedi.convert import ChannelTable, to_phys
from drivers.comedi.counter import CounterSource
from drivers.comedi.lib import ComediError, Comedilib
from drivers.comedi.loopback import LoopbackFixture
from drivers.comedi.source import EncoderSource
from drivers.comedi.subdevice import check_channels, resolve_subdevice
from stack.errors import DriveError
from stack.servoio import Fault, FaultCode, Feedback, ServoIO, ServoSpec


def open_device(lib: Comedilib, path: str, key: str = "driver.options.device") -> int:
    """``comedi_open`` or a DriveError that says what to do."""
    try:
        return lib.open(path)
    except ComediError as exc:
        raise DriveError(f"Comedi device {path} cannot be opened: {exc.strerror} ({key}; is the card's "
                         "driver loaded and the device configured? see docs/comedi.md)") from None


class ComediServoIO(ServoIO):
    """D/A out through a Comedi AO subdevice, counts in from an :class:`EncoderSource`."""

    def __init__(self, robot: dict, options: dict, lib: Comedilib | None = None) -> None:
        self.robot = robot
        self.options = options
        self.spec = ServoSpec.from_robot(robot)
        self.path = options["device"]
        ao = options["ao"]
        self.channels: list[int] = list(ao["channels"])
        self.ranges: list[int] = list(ao["ranges"])
        self.aref = comedi.AREF[ao["aref"]]
        self.subdevice = -1
        encoder = options["encoder"]
        self.source: EncoderSource
        if encoder["source"] == "loopback_fixture":
            self.source = LoopbackFixture(encoder, robot, self.path, self.channels)
        else:
            self.source = CounterSource(encoder, self.path, self.spec.counter_bits, self.spec.joints)
        n = self.spec.joints
        self._given_lib = lib
        self._lib: Comedilib | None = None
        self._handle = None
        self.table: ChannelTable | None = None
        self.codes = np.zeros(n, dtype=np.int64)     # the codes of the last write (what the card holds)
        self._feedback = Feedback(time_s=0.0, counts=np.zeros(n, dtype=np.int64))
        self._lost: str | None = None                # why the device stopped answering
        self._write_s = 0.0
        self._write_max_s = 0.0
        self._writes = 0

    # ------------------------------------------------------------------ open: find and check
    def _open(self) -> None:
        lib = self._lib = self._given_lib if self._given_lib is not None else comedi.load()
        self._handle = open_device(lib, self.path)
        self._lost = None
        try:
            self.subdevice = self._find_ao(lib, self._handle)
            self.table = self._check_ranges(lib, self._handle)
            self._put_zero()
            self.source.open(lib, self._handle, self.table)
        except BaseException:
            handle, self._handle = self._handle, None
            try:
                lib.close(handle)
            except ComediError:
                pass
            raise

    def _find_ao(self, lib: Comedilib, handle: int) -> int:
        where = f"{self.path} ({lib.board(handle)})"
        subdevice = resolve_subdevice(lib, handle, where, self.options["ao"]["subdevice"], comedi.SUBD_AO,
                                      "driver.options.ao.subdevice", "no analog-output subdevice")
        check_channels(lib, handle, self.path, subdevice, self.channels, "analog-output",
                       "driver.options.ao.channels[{}]")
        return subdevice

    def _check_ranges(self, lib: Comedilib, handle: int) -> ChannelTable:
        ranges, maxdata = [], []
        for joint, (channel, index) in enumerate(zip(self.channels, self.ranges)):
            key = f"driver.options.ao.ranges[{joint}]"
            n_ranges = lib.n_ranges(handle, self.subdevice, channel)
            if index >= n_ranges:
                raise DriveError(f"{self.path}: analog-output channel {channel} has {n_ranges} ranges, "
                                 f"no range {index} ({key})")
            r = lib.get_range(handle, self.subdevice, channel, index)
            limit = float(self.spec.volt_limit[joint])
            if r.unit != comedi.UNIT_VOLT:
                raise DriveError(f"{self.path}: range {index} of analog-output channel {channel} is not in "
                                 f"volts (unit {r.unit}; {key})")
            if not r.min <= 0.0 <= r.max:
                raise DriveError(f"{self.path}: range {index} of analog-output channel {channel} is "
                                 f"[{r.min:g}, {r.max:g}] V: it cannot put out 0 V ({key})")
            if r.min > -limit or r.max < limit:
                raise DriveError(f"{self.path}: range {index} of analog-output channel {channel} is "
                                 f"[{r.min:g}, {r.max:g}] V, narrower than robot.volt_limit_V[{joint}] = ±{limit:g} V "
                                 f"(choose a wider range with {key}, or lower the limit)")
            ranges.append((r.min, r.max))
            maxdata.append(lib.maxdata(handle, self.subdevice, channel))
        return ChannelTable(ranges, maxdata, self.spec.volt_limit)

    # ------------------------------------------------------------------ the hooks
    def _enable(self) -> None:
        self._put_zero()
        if self._lost is not None:
            raise DriveError(f"{self.path}: cannot enable: {self._lost}")

    def _write(self, volts: np.ndarray) -> None:
        if self._lost is not None:
            return
        table, codes = self.table, self.codes
        table.codes(volts, codes)
        lib, handle, subdevice, aref = self._lib, self._handle, self.subdevice, self.aref
        t0 = time.perf_counter()
        joint = 0
        try:
            for joint, channel in enumerate(self.channels):
                lib.data_write(handle, subdevice, channel, self.ranges[joint], aref, int(codes[joint]))
        except ComediError as exc:
            self._device_lost(joint, f"D/A write failed: {exc.strerror}")
            return
        spent = time.perf_counter() - t0
        self._write_s += spent
        self._write_max_s = max(self._write_max_s, spent)
        self._writes += 1
        fault = self.source.after_write(volts, codes)
        if fault is not None:
            if fault.code == FaultCode.BUS:
                self._device_lost(fault.joint, fault.detail)
            else:
                self._latch(fault)

    def _read(self) -> Feedback:
        fb = self._feedback
        fb.fault = None
        fb.fresh = None
        if self._lost is None:
            self.source.read(fb)
            if fb.fault is not None and fb.fault.code == FaultCode.BUS:
                self._lost = fb.fault.detail
        return fb

    def _disable(self) -> None:
        self._put_zero(raise_errors=False)

    def _close(self) -> None:
        try:
            self._put_zero(raise_errors=False)
            self.source.close()
        finally:
            handle, self._handle = self._handle, None
            if handle is not None:
                try:
                    self._lib.close(handle)
                except ComediError:
                    pass

    # ------------------------------------------------------------------ helpers
    def _put_zero(self, raise_errors: bool = True) -> None:
        """Write every channel's 0 V code (the range's code nearest 0 V)."""
        if self._handle is None or self.table is None or self._lost is not None:
            return
        self.codes[:] = self.table.zero_code
        for joint, channel in enumerate(self.channels):
            try:
                self._lib.data_write(self._handle, self.subdevice, channel, self.ranges[joint], self.aref,
                                     int(self.table.zero_code[joint]))
            except ComediError as exc:
                self._device_lost(joint, f"writing 0 V failed: {exc.strerror}")
                if raise_errors:
                    raise DriveError(f"{self.path}: {self._lost}") from None
                return

    def _device_lost(self, joint: int | None, why: str) -> None:
        self._lost = f"{self.path}: {why}"
        self._latch(Fault(FaultCode.BUS, joint, self._lost))

    def zero_volts(self) -> list[float]:
        """The voltage each channel's 0 V code puts out (``comedi_to_phys``)."""
        t = self.table
        return [to_phys(int(c), lo, hi, int(m)) for c, lo, hi, m in zip(t.zero_code, t.lo, t.hi, t.maxdata)]

    def stats(self) -> dict:
        out = {"comedi_device": self.path,
               "dac_lsb_V": [float(x) for x in self.table.lsb] if self.table is not None else None,
               "dac_write_us_per_tick": 1e6 * self._write_s / self._writes if self._writes else None,
               "dac_write_max_us": 1e6 * self._write_max_s,
               **self.source.stats()}
        self._write_s = self._write_max_s = 0.0
        self._writes = 0
        return out
