"""comedilib through ctypes: the few calls the Comedi driver uses, over ``libcomedi.so.0``.

Why ctypes and not Debian's ``python3-comedilib`` (SWIG) bindings: those are built for Debian's own
``/usr/bin/python3`` and its ``dist-packages``; servostack runs in any Python and any venv (ours are
not Debian's Python), while ``libcomedi.so.0`` (``apt-get install libcomedi0``) is a plain C library
that every Python can load.  The calls and structures below are comedilib's public API
(``comedilib.h``, ``comedi.h``; https://www.comedi.org/doc/).

:class:`Comedilib` is the seam the driver talks to.  Tests put a Python stand-in with the same
methods behind it (``drivers.comedi.fake.FakeComedilib``) by replacing :func:`load`.  Every method
raises :class:`ComediError` (with comedilib's errno and message) where the C call reports an error.
"""
from __future__ import annotations

import ctypes
import ctypes.util
from typing import NamedTuple

from stack.errors import DriveError

LIBRARY = "libcomedi.so.0"

# comedi.h: subdevice types, units, analog references
SUBD_AI, SUBD_AO, SUBD_COUNTER = 1, 2, 6
SUBDEVICE_TYPES = {0: "unused", 1: "analog input", 2: "analog output", 3: "digital input",
                   4: "digital output", 5: "digital I/O", 6: "counter", 7: "timer", 8: "memory",
                   9: "calibration", 10: "processor", 11: "serial", 12: "PWM"}
UNIT_VOLT, UNIT_MA, UNIT_NONE = 0, 1, 2
AREF = {"ground": 0, "common": 1, "diff": 2, "other": 3}

# comedi.h: instructions and configuration ids (NI general-purpose counters, "GPCT")
INSN_CONFIG = 3 | 0x4000000 | 0x8000000
INSN_CONFIG_ARM = 31
INSN_CONFIG_RESET = 34
INSN_CONFIG_SET_GATE_SRC = 2001
INSN_CONFIG_SET_OTHER_SRC = 2005
INSN_CONFIG_SET_COUNTER_MODE = 4097
NI_GPCT_COUNTING_MODE = {"x1": 0x1 << 16, "x2": 0x2 << 16, "x4": 0x3 << 16}
NI_GPCT_COUNTING_DIRECTION_HW_UP_DOWN_BITS = 0x2 << 24
NI_GPCT_INDEX_ENABLE_BIT = 0x400000
NI_GPCT_INDEX_PHASE_HIGH_A_HIGH_B_BITS = 0x3 << 20
NI_GPCT_DISABLED_GATE_SELECT = 0x8000
NI_GPCT_DISABLED_OTHER_SELECT = 0x8000
NI_GPCT_SOURCE_ENCODER_A, NI_GPCT_SOURCE_ENCODER_B, NI_GPCT_SOURCE_ENCODER_Z = 0, 1, 2
NI_GPCT_ARM_IMMEDIATE = 0


def ni_pfi_select(pfi: int) -> int:
    """``NI_GPCT_PFI_OTHER_SELECT(n)`` of comedi.h (NI_USUAL_PFI_SELECT)."""
    return 0x1 + pfi if pfi < 10 else 0xB + pfi


class ComediError(OSError):
    """A comedilib call failed; ``errno`` and the message are comedilib's."""


class Range(NamedTuple):
    """One entry of a channel's range table (comedilib's ``comedi_range``)."""

    min: float
    max: float
    unit: int


class _CRange(ctypes.Structure):
    _fields_ = [("min", ctypes.c_double), ("max", ctypes.c_double), ("unit", ctypes.c_uint)]


class _CInsn(ctypes.Structure):
    _fields_ = [("insn", ctypes.c_uint), ("n", ctypes.c_uint), ("data", ctypes.POINTER(ctypes.c_uint)),
                ("subdev", ctypes.c_uint), ("chanspec", ctypes.c_uint), ("unused", ctypes.c_uint * 3)]


def cr_pack(chan: int, rng: int, aref: int) -> int:
    """``CR_PACK`` of comedi.h: channel, range and analog reference in one chanspec."""
    return ((aref & 0x3) << 24) | ((rng & 0xFF) << 16) | chan


class Comedilib:
    """comedilib's calls used by servostack, typed once; a device handle is an opaque pointer."""

    def __init__(self, cdll: ctypes.CDLL) -> None:
        c = self._c = cdll
        u, i, p = ctypes.c_uint, ctypes.c_int, ctypes.c_void_p
        for name, restype, argtypes in (
                ("comedi_open", p, [ctypes.c_char_p]),
                ("comedi_close", i, [p]),
                ("comedi_errno", i, []),
                ("comedi_strerror", ctypes.c_char_p, [i]),
                ("comedi_get_driver_name", ctypes.c_char_p, [p]),
                ("comedi_get_board_name", ctypes.c_char_p, [p]),
                ("comedi_get_n_subdevices", i, [p]),
                ("comedi_get_subdevice_type", i, [p, u]),
                ("comedi_find_subdevice_by_type", i, [p, i, u]),
                ("comedi_get_n_channels", i, [p, u]),
                ("comedi_get_maxdata", u, [p, u, u]),
                ("comedi_get_n_ranges", i, [p, u, u]),
                ("comedi_get_range", ctypes.POINTER(_CRange), [p, u, u, u]),
                ("comedi_data_write", i, [p, u, u, u, u, u]),
                ("comedi_data_read", i, [p, u, u, u, u, ctypes.POINTER(u)]),
                ("comedi_do_insn", i, [p, ctypes.POINTER(_CInsn)])):
            function = getattr(c, name)
            function.restype, function.argtypes = restype, argtypes
        self._write = c.comedi_data_write
        self._read = c.comedi_data_read
        self._sample = ctypes.c_uint(0)
        self._sample_ref = ctypes.byref(self._sample)

    def _error(self, call: str) -> ComediError:
        number = self._c.comedi_errno()
        text = (self._c.comedi_strerror(number) or b"unknown error").decode(errors="replace")
        return ComediError(number, f"{call}: {text}")

    # -- device ----------------------------------------------------------------------------------
    def open(self, path: str) -> int:
        handle = self._c.comedi_open(path.encode())
        if not handle:
            raise self._error(f"comedi_open({path})")
        return handle

    def close(self, handle: int) -> None:
        if self._c.comedi_close(handle) < 0:
            raise self._error("comedi_close")

    def board(self, handle: int) -> str:
        driver = (self._c.comedi_get_driver_name(handle) or b"?").decode(errors="replace")
        board = (self._c.comedi_get_board_name(handle) or b"?").decode(errors="replace")
        return f"{driver}/{board}"

    def n_subdevices(self, handle: int) -> int:
        n = self._c.comedi_get_n_subdevices(handle)
        if n < 0:
            raise self._error("comedi_get_n_subdevices")
        return n

    def subdevice_type(self, handle: int, subdevice: int) -> int:
        kind = self._c.comedi_get_subdevice_type(handle, subdevice)
        if kind < 0:
            raise self._error(f"comedi_get_subdevice_type({subdevice})")
        return kind

    def find_subdevice_by_type(self, handle: int, kind: int, start: int = 0) -> int | None:
        found = self._c.comedi_find_subdevice_by_type(handle, kind, start)
        return None if found < 0 else found

    def n_channels(self, handle: int, subdevice: int) -> int:
        n = self._c.comedi_get_n_channels(handle, subdevice)
        if n < 0:
            raise self._error(f"comedi_get_n_channels({subdevice})")
        return n

    def maxdata(self, handle: int, subdevice: int, channel: int) -> int:
        value = self._c.comedi_get_maxdata(handle, subdevice, channel)
        if value == 0:
            raise self._error(f"comedi_get_maxdata({subdevice}, {channel})")
        return value

    def n_ranges(self, handle: int, subdevice: int, channel: int) -> int:
        n = self._c.comedi_get_n_ranges(handle, subdevice, channel)
        if n < 0:
            raise self._error(f"comedi_get_n_ranges({subdevice}, {channel})")
        return n

    def get_range(self, handle: int, subdevice: int, channel: int, index: int) -> Range:
        pointer = self._c.comedi_get_range(handle, subdevice, channel, index)
        if not pointer:
            raise self._error(f"comedi_get_range({subdevice}, {channel}, {index})")
        entry = pointer.contents
        return Range(entry.min, entry.max, entry.unit)

    # -- the hot path: one call per channel and tick ---------------------------------------------
    def data_write(self, handle: int, subdevice: int, channel: int, rng: int, aref: int, code: int) -> None:
        if self._write(handle, subdevice, channel, rng, aref, code) < 0:
            raise self._error(f"comedi_data_write({subdevice}, {channel})")

    def data_read(self, handle: int, subdevice: int, channel: int, rng: int, aref: int) -> int:
        if self._read(handle, subdevice, channel, rng, aref, self._sample_ref) < 0:
            raise self._error(f"comedi_data_read({subdevice}, {channel})")
        return self._sample.value

    # -- configuration instructions ---------------------------------------------------------------
    def config(self, handle: int, subdevice: int, channel: int, data: list[int]) -> list[int]:
        """An ``INSN_CONFIG`` instruction (``data[0]`` is the configuration id); returns ``data``
        as the driver left it."""
        buffer = (ctypes.c_uint * len(data))(*data)
        insn = _CInsn(insn=INSN_CONFIG, n=len(data), data=buffer, subdev=subdevice,
                      chanspec=cr_pack(channel, 0, 0))
        if self._c.comedi_do_insn(handle, ctypes.byref(insn)) < 0:
            raise self._error(f"INSN_CONFIG {data[0]} on subdevice {subdevice}")
        return list(buffer)


_loaded: Comedilib | None = None


def load() -> Comedilib:
    """The process's :class:`Comedilib` over ``libcomedi.so.0``; DriveError (exit 3) if it is missing."""
    global _loaded
    if _loaded is None:
        try:
            cdll = ctypes.CDLL(LIBRARY, use_errno=True)
        except OSError:
            found = ctypes.util.find_library("comedi")
            if found is None:
                raise DriveError(f"comedilib is not installed: cannot load {LIBRARY} "
                                 "(Debian/Ubuntu: apt-get install libcomedi0)") from None
            cdll = ctypes.CDLL(found, use_errno=True)
        _loaded = Comedilib(cdll)
    return _loaded
