"""The ServoIO contract: the only way the controller core talks to hardware.

It stands in for the Adept Advanced Servo Library's direct D/A and encoder access: one channel per
joint, a D/A voltage out and an encoder count in.  Drivers (``drivers/``) implement it; the core
(``stack/``) only ever calls these methods.

One control tick is ``fb = io.read()`` -> the core computes ``u`` -> ``io.write(u)``.  For a simulated
backend ``write()`` advances simulated time by one period; for a real drive the loop paces on the
clock.  Counts are raw encoder counts with the counter's own width and wrap-around; conversion to
radians and velocity estimation belong to the core.
"""
from __future__ import annotations

import abc
import dataclasses
import enum
import math
from typing import Sequence

import numpy as np

from stack.errors import DriveError
from stack.jit import njit

__all__ = ["ServoIO", "ServoSpec", "Feedback", "Fault", "FaultCode", "FaultLatched", "DriveError"]


class FaultCode(enum.IntEnum):
    """One fault enumeration for every driver; drive-reported faults are mapped into it.

    The numeric values are also the fault codes carried on the CAN heartbeat frame.
    """

    NONE = 0
    DRIVE_TIMEOUT = 1          # feedback missing past its deadline (drive silent)
    WATCHDOG = 2               # the drive's command watchdog tripped
    ESTOP = 3                  # emergency stop requested, latched until cleared
    OVER_VOLTAGE = 4           # commanded voltage outside the drive's range
    ENCODER = 5                # encoder glitch or implausible jump
    BUS = 6                    # transport failure (send failed after retries, bus-off)
    POSITION_LIMIT = 7         # soft joint-position limit exceeded
    VELOCITY_LIMIT = 8         # velocity limit exceeded
    FOLLOWING_ERROR = 9        # following error beyond its (speed-dependent) bound
    NON_FINITE = 10            # NaN or inf in a measurement, a command or the network
    PROTOCOL = 11              # tick echo mismatch or other protocol violation
    DRIVE_INTERNAL = 12        # a drive-specific fault with no closer match
    INTERRUPTED = 13           # the run was interrupted by a signal (SIGINT, SIGTERM)


@dataclasses.dataclass(frozen=True)
class Fault:
    """A fault reported by a driver or raised by the core's safety supervisor."""

    code: FaultCode
    joint: int | None = None          # 0-based joint index, None for the whole drive
    detail: str = ""

    def __str__(self) -> str:
        where = f" joint {self.joint + 1}" if self.joint is not None else ""
        text = f": {self.detail}" if self.detail else ""
        return f"{self.code.name.lower()}{where}{text}"

    def as_dict(self) -> dict:
        """For summary.json: ``joint`` is numbered from 1 as in the paper (null: the whole drive)."""
        return {"code": self.code.name.lower(), "joint": None if self.joint is None else self.joint + 1,
                "detail": self.detail, "message": str(self)}


@dataclasses.dataclass(frozen=True)
class ServoSpec:
    """What the core needs to know about the servo channels it drives."""

    joints: int
    counts_per_rev: Sequence[int]
    volt_limit: Sequence[float]
    period_s: float
    counter_bits: int

    @classmethod
    def from_robot(cls, robot: dict) -> "ServoSpec":
        """The ServoSpec of a validated ``robot`` config section (what a driver's factory receives)."""
        return cls(joints=robot["joints"], counts_per_rev=list(robot["encoder"]["counts_per_rev"]),
                   volt_limit=list(robot["volt_limit_V"]), period_s=robot["period_s"],
                   counter_bits=robot["encoder"]["counter_bits"])

    def __post_init__(self) -> None:
        if self.joints < 1:
            raise ValueError(f"ServoSpec.joints: expected at least 1, got {self.joints}")
        for name in ("counts_per_rev", "volt_limit"):
            value = getattr(self, name)
            if len(value) != self.joints:
                raise ValueError(
                    f"ServoSpec.{name}: expected {self.joints} values (one per joint), got {len(value)}")
        if not self.period_s > 0:
            raise ValueError(f"ServoSpec.period_s: expected a positive number, got {self.period_s}")
        if not 2 <= self.counter_bits <= 64:
            raise ValueError(f"ServoSpec.counter_bits: expected 2..64, got {self.counter_bits}")


@dataclasses.dataclass
class Feedback:
    """One reading: the time stamp, the raw encoder counts, a fault if the driver has one, and
    which joints' counts are new this tick (``fresh``, a bool per joint; ``None``: all of them)."""

    time_s: float
    counts: np.ndarray
    fault: Fault | None = None
    fresh: np.ndarray | None = None


class FaultLatched(DriveError):
    """``enable()`` was refused because a fault is latched: call ``reset_fault()`` first."""

    def __init__(self, fault: Fault) -> None:
        self.fault = fault
        super().__init__(f"a fault is latched ({fault}): call reset_fault() before enable()")


@njit
def _sanitize(volts: np.ndarray, limit: np.ndarray, out: np.ndarray) -> bool:
    """Clip ``volts`` to ±``limit`` into ``out``; False (and ``out`` = 0 V) if any is not finite."""
    n = volts.shape[0]
    for j in range(n):
        v = volts[j]
        if not math.isfinite(v):
            for i in range(n):
                out[i] = 0.0
            return False
        lim = limit[j]
        out[j] = lim if v > lim else (-lim if v < -lim else v)
    return True


@njit
def _track_freshness(fresh: np.ndarray, stale: np.ndarray, limit: int) -> int:
    """Count consecutive stale reads per joint; the first joint at ``limit`` (or -1)."""
    worst = -1
    for j in range(fresh.shape[0]):
        if fresh[j]:
            stale[j] = 0
        else:
            stale[j] += 1
            if stale[j] >= limit and worst < 0:
                worst = j
    return worst


class ServoIO(abc.ABC):
    """Abstract servo interface: D/A voltage out, encoder count in, one channel per joint.

    The public methods hold the behaviour every driver shares, once (python-can's ``BusABC.recv``
    over ``_recv_internal`` is the model); a driver sets ``self.spec`` and fills the protected hooks:

    =================  ==========================================================  =================
    public method      what the base class does                                    hook
    =================  ==========================================================  =================
    ``open()``         idempotent                                                  ``_open()``
    ``enable()``       opens if needed; refused (:class:`FaultLatched`) while a    ``_enable()``
                       fault is latched; the command starts at 0 V
    ``read()``         fills ``fresh`` (all True if the driver left it ``None``);  ``_read()``
                       a time stamp that does not advance across a write makes
                       every joint stale; one that goes back is a PROTOCOL fault;
                       a joint stale for ``stale_ticks_fault`` consecutive ticks
                       is a DRIVE_TIMEOUT fault; any fault is latched and reported
                       on every read until :meth:`reset_fault`; a latched fault
                       disables the servo (``_disable()``) at once
    ``write(volts)``   0 V unless enabled and not faulted; NaN/inf → 0 V and a     ``_write(volts)``
                       NON_FINITE fault; clipped to ``spec.volt_limit``; the hook
                       is called on every write (a simulator advances time)
    ``disable()``      safe in any state, more than once                           ``_disable()``
    ``reset_fault()``  the only way out of a latched fault (drive-side clear,      ``_reset_fault()``
                       then the latch); the servo stays disabled
    ``close()``        idempotent; disables first if enabled                       ``_close()``
    =================  ==========================================================  =================

    A driver reports a fault found outside ``_read`` (a failed send) with :meth:`_latch`.  Used as a
    context manager, ``__exit__`` always disables and closes, whatever raised.  The returned
    :class:`Feedback` may be the driver's own object, valid until the next ``read()``.
    """

    spec: ServoSpec
    #: consecutive ticks a joint's counts may be stale before it is a DRIVE_TIMEOUT fault
    stale_ticks_fault: int = 3

    # state of the shared behaviour; class defaults so that a driver need not call super().__init__()
    _io_opened: bool = False
    _io_enabled: bool = False
    _io_latched: Fault | None = None
    _io_buffers: "_Buffers | None" = None

    # ------------------------------------------------------------------ hooks (drivers fill these)

    @abc.abstractmethod
    def _open(self) -> None:
        """Connect; raise :class:`DriveError` with a clear message if the drive does not answer."""

    @abc.abstractmethod
    def _enable(self) -> None:
        """Servo on, output at 0 V."""

    @abc.abstractmethod
    def _read(self) -> Feedback:
        """The newest reading (a fault in ``Feedback.fault``, never raised); set ``fresh`` per joint
        if the driver knows which counts are new."""

    @abc.abstractmethod
    def _write(self, volts: np.ndarray) -> None:
        """Command ``volts`` (finite, within ``spec.volt_limit``; 0 V when disabled or faulted)."""

    @abc.abstractmethod
    def _disable(self) -> None:
        """0 V, servo off; never raises."""

    def _reset_fault(self) -> None:
        """Clear the drive's own latched fault (a drive-side fault-reset request).  Optional."""

    def _close(self) -> None:
        """Release resources.  Optional."""

    # ------------------------------------------------------------------ public methods

    @property
    def latched_fault(self) -> Fault | None:
        """The fault latched until :meth:`reset_fault`, or None."""
        return self._io_latched

    @property
    def enabled(self) -> bool:
        """True between a successful ``enable()`` and the next ``disable()``."""
        return self._io_enabled

    @property
    def opened(self) -> bool:
        return self._io_opened

    def _buffers(self) -> "_Buffers":
        buf = self._io_buffers
        if buf is None:
            buf = self._io_buffers = _Buffers(self.spec)
        return buf

    def _latch(self, fault: Fault) -> None:
        """Latch ``fault`` (the first one stays): from now on 0 V out, reported on every read."""
        if self._io_latched is None:
            self._io_latched = fault

    def latch_fault(self, fault: Fault) -> None:
        """Latch ``fault`` from outside the driver (the core's safety supervisor, a software e-stop):
        0 V from the next write on, reported on every read, ``enable()`` refused until
        :meth:`reset_fault`.  The first latched fault stays."""
        self._latch(fault)

    def open(self) -> None:
        if self._io_opened:
            return
        buf = self._buffers()
        buf.last_time = -math.inf          # a new session: the drive's clock may start again
        buf.wrote = False
        self._open()
        self._io_opened = True

    def enable(self) -> None:
        if not self._io_opened:
            self.open()
        if self._io_latched is not None:
            raise FaultLatched(self._io_latched)
        buf = self._buffers()
        buf.command[:] = 0.0
        buf.stale[:] = 0
        buf.wrote = False
        self._enable()
        self._io_enabled = True

    def read(self) -> Feedback:
        buf = self._buffers()
        fb = self._read()
        if fb.fault is not None and fb.fault is buf.reported:
            fb.fault = None    # the driver's reused Feedback still holds what we reported last time
        fresh = fb.fresh
        if fresh is None or fresh is buf.all_fresh or fresh is buf.none_fresh:
            fresh = buf.all_fresh          # the driver did not say: all fresh (ours from last read)
        if buf.wrote:                      # a new tick: judge time order and freshness
            buf.wrote = False
            t = fb.time_s
            if t < buf.last_time:
                self._latch(Fault(FaultCode.PROTOCOL, None,
                                  f"feedback time went back from {buf.last_time:.6f} s to {t:.6f} s"))
            else:
                if t == buf.last_time:     # nothing new from the drive: every joint is stale
                    fresh = buf.none_fresh
                if fresh is not buf.all_fresh or buf.any_stale:
                    worst = _track_freshness(fresh, buf.stale, self.stale_ticks_fault)
                    buf.any_stale = bool(buf.stale.any())
                    if worst >= 0:
                        self._latch(Fault(FaultCode.DRIVE_TIMEOUT, worst,
                                          f"no fresh feedback for {int(buf.stale[worst])} ticks"))
                buf.last_time = t
        elif fb.time_s > buf.last_time:
            buf.last_time = fb.time_s
        fb.fresh = fresh
        if fb.fault is not None:
            self._latch(fb.fault)
        if self._io_latched is not None:
            if fb.fault is not self._io_latched:     # ours, written into the driver's Feedback
                fb.fault = buf.reported = self._io_latched
            if self._io_enabled:
                self._fault_stop()
        return fb

    def _fault_stop(self) -> None:
        """A fault is latched: servo off now (the core's own safe stop follows); only
        ``reset_fault()`` and then ``enable()`` bring it back."""
        self._io_enabled = False
        self._buffers().command[:] = 0.0
        self._disable()

    def write(self, volts: np.ndarray) -> None:
        buf = self._buffers()
        out = buf.command
        if self._io_enabled and self._io_latched is None:
            if not _sanitize(volts, buf.limit, out):
                self._latch(Fault(FaultCode.NON_FINITE, None, "non-finite command written"))
                self._fault_stop()
        else:
            out[:] = 0.0
        buf.wrote = True
        self._write(out)

    def disable(self) -> None:
        self._io_enabled = False
        buf = self._buffers()
        buf.command[:] = 0.0
        if self._io_opened:
            self._disable()

    def reset_fault(self) -> None:
        """Clear a latched fault (and the drive's own): the only way out of one.  Stays disabled."""
        if self._io_opened:
            self._reset_fault()
        self._io_latched = None
        buf = self._buffers()
        buf.stale[:] = 0
        buf.any_stale = False

    def close(self) -> None:
        if not self._io_opened:
            return
        try:
            if self._io_enabled:
                self.disable()
        finally:
            self._io_opened = False
            self._close()

    def stats(self) -> dict:
        """Driver-specific figures for ``summary.json`` (bus load, lost frames...).  Optional."""
        return {}

    def __enter__(self) -> "ServoIO":
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            self.disable()
        finally:
            self.close()


class _Buffers:
    """The base class's per-servo arrays, allocated once (no per-tick allocation)."""

    def __init__(self, spec: ServoSpec) -> None:
        n = spec.joints
        self.limit = np.asarray(spec.volt_limit, dtype=np.float64).copy()
        self.command = np.zeros(n)
        self.all_fresh = np.ones(n, dtype=np.bool_)
        self.none_fresh = np.zeros(n, dtype=np.bool_)
        self.stale = np.zeros(n, dtype=np.int64)
        self.any_stale = False
        self.last_time = -math.inf
        self.wrote = False
        self.reported: Fault | None = None     # the latched fault read() last put into a Feedback
