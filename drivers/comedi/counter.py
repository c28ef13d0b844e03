"""The Comedi driver's encoder path: one counter subdevice per joint in quadrature mode.

Configured the way comedilib's ``demo/gpct_encoder.c`` does for National Instruments general-purpose
counters (NI 660x, M/X series through ``ni_tio``): reset, load the initial count (channel 0; on NI
also the load registers A and B, channels 1 and 2), gates disabled, A/B/Z routed to PFI lines when
given, ``INSN_CONFIG_SET_COUNTER_MODE`` = quadrature x1/x2/x4 with hardware up/down counting (and
index reset when ``index: true``), ``INSN_CONFIG_ARM`` immediately.  The counter width is the
subdevice's ``maxdata`` and must equal ``robot.encoder.counter_bits`` (the core unwraps with it).
Every tick each counter is read once (``comedi_data_read``); counts are raw, wrap-around included.
"""
from __future__ import annotations

import time

import numpy as np

from drivers.comedi import lib as comedi
from drivers.comedi.convert import ChannelTable
from drivers.comedi.lib import ComediError, Comedilib
from drivers.comedi.source import EncoderSource
from drivers.comedi.subdevice import check_channels, resolve_subdevice
from stack.errors import DriveError
from stack.servoio import Fault, FaultCode, Feedback


class CounterSource(EncoderSource):
    """Quadrature counters (NI GPCT style), one subdevice per joint, read every tick."""

    def __init__(self, options: dict, device: str, counter_bits: int, joints: int) -> None:
        self.options = options
        self.path = options["device"] or device
        self.counter_bits = counter_bits
        self.joints = joints
        self.subdevices: list[int] = []
        self.channel = options["channel"]
        self._lib: Comedilib | None = None
        self._handle = None
        self._own_handle = False
        self._t0 = 0.0

    def open(self, lib: Comedilib, handle: int, ao: ChannelTable) -> None:
        self._lib = lib
        if self.options["device"] not in (None, ""):
            from drivers.comedi.servo import open_device
            handle = open_device(lib, self.path, "driver.options.encoder.device")
            self._own_handle = True
        self._handle = handle
        self.subdevices = self._resolve(lib, handle)
        for joint, subdevice in enumerate(self.subdevices):
            self._configure(lib, handle, joint, subdevice)
        self._t0 = time.monotonic()

    def _resolve(self, lib: Comedilib, handle: int) -> list[int]:
        out: list[int] = []
        start = 0
        for joint, given in enumerate(self.options["subdevices"]):
            wanted = resolve_subdevice(
                lib, handle, self.path, given, comedi.SUBD_COUNTER, f"driver.options.encoder.subdevices[{joint}]",
                f"no counter subdevice for joint {joint + 1} ({len(out)} found); is this a card with quadrature "
                "counters? (a test rig without counters: encoder: {source: loopback_fixture})", start)
            if given is None:
                start = wanted + 1
            check_channels(lib, handle, self.path, wanted, [self.channel], "counter", "driver.options.encoder.channel")
            maxdata = lib.maxdata(handle, wanted, self.channel)
            bits = maxdata.bit_length()
            if maxdata != (1 << bits) - 1 or bits != self.counter_bits:
                raise DriveError(f"{self.path}: counter subdevice {wanted} is {bits} bits wide (maxdata {maxdata:#x}), "
                                 f"robot.encoder.counter_bits is {self.counter_bits}: set it to {bits}")
            out.append(wanted)
        if len(set(out)) != len(out):
            raise DriveError(f"{self.path}: two joints on one counter subdevice: {out} "
                             "(driver.options.encoder.subdevices)")
        return out

    def _configure(self, lib: Comedilib, handle: int, joint: int, subdevice: int) -> None:
        o = self.options
        mode = comedi.NI_GPCT_COUNTING_MODE[o["mode"]] | comedi.NI_GPCT_COUNTING_DIRECTION_HW_UP_DOWN_BITS
        if o["index"]:
            mode |= comedi.NI_GPCT_INDEX_ENABLE_BIT | comedi.NI_GPCT_INDEX_PHASE_HIGH_A_HIGH_B_BITS
        steps: list[tuple[str, list[int]]] = [("INSN_CONFIG_RESET", [comedi.INSN_CONFIG_RESET])]
        steps += [(f"INSN_CONFIG_SET_GATE_SRC {gate} disabled",
                   [comedi.INSN_CONFIG_SET_GATE_SRC, gate, comedi.NI_GPCT_DISABLED_GATE_SELECT]) for gate in (0, 1)]
        for name, index in (("a", comedi.NI_GPCT_SOURCE_ENCODER_A), ("b", comedi.NI_GPCT_SOURCE_ENCODER_B),
                            ("z", comedi.NI_GPCT_SOURCE_ENCODER_Z)):
            lines = o[f"pfi_{name}"]
            if lines is not None:
                steps.append((f"INSN_CONFIG_SET_OTHER_SRC {name.upper()} = PFI{lines[joint]}",
                              [comedi.INSN_CONFIG_SET_OTHER_SRC, index, comedi.ni_pfi_select(lines[joint])]))
        steps.append((f"INSN_CONFIG_SET_COUNTER_MODE quadrature {o['mode']}",
                       [comedi.INSN_CONFIG_SET_COUNTER_MODE, mode]))
        try:
            lib.config(handle, subdevice, self.channel, steps[0][1])
            for register in range(min(3, lib.n_channels(handle, subdevice))):   # count, load A, load B
                lib.data_write(handle, subdevice, register, 0, 0, o["initial_count"])
            for name, data in steps[1:]:
                lib.config(handle, subdevice, self.channel, data)
            lib.config(handle, subdevice, self.channel, [comedi.INSN_CONFIG_ARM, comedi.NI_GPCT_ARM_IMMEDIATE])
        except ComediError as exc:
            raise DriveError(f"{self.path}: counter subdevice {subdevice} (joint {joint + 1}) refused the "
                             f"quadrature set-up: {exc.strerror} (servostack configures NI GPCT-style "
                             "counters; see docs/comedi.md)") from None

    def after_write(self, volts: np.ndarray, codes: np.ndarray) -> Fault | None:
        return None

    def read(self, fb: Feedback) -> None:
        lib, handle, channel = self._lib, self._handle, self.channel
        fb.time_s = time.monotonic() - self._t0
        for joint, subdevice in enumerate(self.subdevices):
            try:
                fb.counts[joint] = lib.data_read(handle, subdevice, channel, 0, 0)
            except ComediError as exc:
                fb.fault = Fault(FaultCode.BUS, joint, f"{self.path}: counter read failed: {exc.strerror}")
                return

    def close(self) -> None:
        if self._own_handle and self._handle is not None:
            try:
                self._lib.close(self._handle)
            except ComediError:
                pass
        self._handle = None
