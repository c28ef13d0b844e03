"""A hardware-in-the-loop FIXTURE for the Comedi driver: the loop closed through the real kernel D/A ABI.

Not an encoder.  For test rigs whose card has no counters (the kernel's ``comedi_test`` device: an
AI and an AO subdevice, AO channel k reads back on AI channel k), ``encoder: {source:
loopback_fixture}`` makes the chain core → driver → comedilib → kernel → read-back → plant real:
after every D/A write the fixture reads each joint's voltage back through the card's analog input
(``comedi_data_read`` + ``comedi_to_phys``), holds it for one period on the simulated AdeptOne
(``drivers/sim/plant.py``: ``SimPlant``, eqs. (1)-(3)) and returns the plant's encoder counts.  Time is the plant's
(simulated: one period per write), so a run is deterministic and comparable with ``--driver sim``.

Every tick the read-back is compared with the command: more than ``max_readback_error_lsb`` LSBs
of the D/A apart is a fault.  ``stats()`` reports the worst difference of the trial, in LSBs.
"""
from __future__ import annotations

import time

import numpy as np

from drivers.comedi import lib as comedi
from drivers.comedi.convert import ChannelTable
from drivers.comedi.lib import ComediError, Comedilib
from drivers.comedi.source import EncoderSource
from drivers.comedi.subdevice import check_channels, resolve_subdevice
from drivers.sim.plant import SimPlant
from stack.errors import ConfigError, DriveError
from stack.servoio import Fault, FaultCode, Feedback


class LoopbackFixture(EncoderSource):
    """AO read back through AI each tick, integrated by the simulated plant into encoder counts."""

    def __init__(self, options: dict, robot: dict, device: str, ao_channels: list[int]) -> None:
        self.options = options
        self.path = device
        self.channels = list(options["ai_channels"] or ao_channels)
        try:
            self.plant = SimPlant(robot, options["substeps"], options["noise_counts"], options["seed"],
                                    options["initial_deg"])
        except ValueError as exc:
            raise ConfigError(str(exc), "driver.options.encoder.substeps") from None
        n = robot["joints"]
        self.readback = np.zeros(n)              # the voltage read back this tick [V]
        self._codes = np.zeros(n, dtype=np.int64)
        self._error = np.zeros(n)
        self._lib: Comedilib | None = None
        self._handle = None
        self.subdevice = -1
        self._ao: ChannelTable | None = None
        self._ai: ChannelTable | None = None
        self._reset_stats()

    def _reset_stats(self) -> None:
        self.ticks = 0
        self.worst_lsb = 0.0
        self.io_s = 0.0
        self.io_max_s = 0.0

    def open(self, lib: Comedilib, handle: int, ao: ChannelTable) -> None:
        self._lib, self._handle, self._ao = lib, handle, ao
        subdevice = resolve_subdevice(lib, handle, self.path, self.options["ai_subdevice"], comedi.SUBD_AI,
                                      "driver.options.encoder.ai_subdevice",
                                      "no analog-input subdevice to read the outputs back")
        check_channels(lib, handle, self.path, subdevice, self.channels, "analog-input",
                       "driver.options.encoder.ai_channels[{}]")
        rng_index = self.options["ai_range"]
        ranges, maxdata = [], []
        for joint, channel in enumerate(self.channels):
            if rng_index >= lib.n_ranges(handle, subdevice, channel):
                raise DriveError(f"{self.path}: analog-input channel {channel} has no range {rng_index} "
                                 "(driver.options.encoder.ai_range)")
            r = lib.get_range(handle, subdevice, channel, rng_index)
            ranges.append((r.min, r.max))
            maxdata.append(lib.maxdata(handle, subdevice, channel))
        self.subdevice = subdevice
        self._ai = ChannelTable(ranges, maxdata, [max(abs(lo), abs(hi)) for lo, hi in ranges])
        self._reset_stats()

    def after_write(self, volts: np.ndarray, codes: np.ndarray) -> Fault | None:
        lib, handle, subdevice, rng = self._lib, self._handle, self.subdevice, self.options["ai_range"]
        t0 = time.perf_counter()
        try:
            for joint, channel in enumerate(self.channels):
                self._codes[joint] = lib.data_read(handle, subdevice, channel, rng, 0)
        except ComediError as exc:
            return Fault(FaultCode.BUS, joint, f"{self.path}: read-back failed: {exc.strerror}")
        spent = time.perf_counter() - t0
        self.io_s += spent
        self.io_max_s = max(self.io_max_s, spent)
        self._ai.volts(self._codes, self.readback)
        np.subtract(self.readback, volts, out=self._error)
        np.abs(self._error, out=self._error)
        np.divide(self._error, self._ao.lsb, out=self._error)
        worst = float(self._error.max())
        self.plant.step(self.readback)
        self.ticks += 1
        if worst > self.worst_lsb:
            self.worst_lsb = worst
        if worst > self.options["max_readback_error_lsb"]:
            joint = int(self._error.argmax())
            return Fault(FaultCode.DRIVE_INTERNAL, joint,
                         f"{self.path}: read back {self.readback[joint]:.6f} V for {volts[joint]:.6f} V "
                         f"commanded ({worst:.2f} LSB apart)")
        return None

    def read(self, fb: Feedback) -> None:
        fb.time_s = self.plant.time_s
        self.plant.read_counts(fb.counts)

    def stats(self) -> dict:
        out = {"loopback_ticks": self.ticks, "readback_max_error_lsb": self.worst_lsb,
               "readback_us_per_tick": 1e6 * self.io_s / self.ticks if self.ticks else None,
               "readback_max_us": 1e6 * self.io_max_s}
        self._reset_stats()
        return out
