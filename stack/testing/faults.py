"""Seeded, deterministic fault injection around ANY :class:`~stack.servoio.ServoIO`.

``FaultInjectingServoIO(io, plan, seed=...)`` forwards every call to the wrapped ``io`` and, inside
the plan's tick window, injects one or more of the faults a real installation sees:

=============  ===========================================================================================
kind           what the core receives
=============  ===========================================================================================
``drop``       feedback missing (``drop_percent`` of the ticks): the counts of the last good reading are
               held; after ``missed_ticks_fault`` consecutive misses the wrapper reports a DRIVE_TIMEOUT
               Fault, as a driver does after its deadline (the CAN driver: ``missed_ticks_fault``)
``delay``      the feedback of ``delay_ticks`` ticks ago (stale counts and time stamp)
``corrupt``    garbage counts (uniform over the counter's range) on ``corrupt_percent`` of the ticks
``duplicate``  the previous reading delivered again instead of the fresh one (``duplicate_percent``)
``drive_fault`` ``Feedback.fault`` set from ``start_tick`` on (latched until ``reset_fault()``), with the code a
               driver maps the drive's own fault into (``drive_fault_code``, e.g. OVER_VOLTAGE)
``glitch``     an encoder count jump of ``glitch_counts`` on joint ``joint`` at ``start_tick`` (persistent:
               the counter lost or gained counts)
``bus_error``  the command of ``bus_error_percent`` of the writes is not delivered: either ``write()``
               raises :class:`~stack.errors.BusError` (``bus_error_mode="raise"``) or, as the CAN driver
               does after its retries, the next ``read()`` reports a BUS Fault (``"report"``)
=============  ===========================================================================================

Stale or missing feedback (``drop``, ``delay``, ``duplicate``) is recognised the way a driver with a
deadline and a sequence check recognises it (the CAN driver's tick echo): with ``driver_checks``
(the default) a reading whose time stamp is not the fresh one counts as a missed tick, and
``missed_ticks_fault`` consecutive misses report DRIVE_TIMEOUT.  With ``driver_checks=False`` the
stale data is handed to the core unflagged, to test what the core alone makes of it.

Ticks are counted by ``read()`` calls since the wrapper was created (``ControlLoop.enable`` reads
once, so tick 0 is that read).  Every injection is logged in :attr:`injected`; every write is
checked against the voltage limit (:attr:`limit_violations`); the tick of the first safe stop
after an injection is :attr:`safe_tick`, so :meth:`ticks_to_safe_state` measures detection.
Randomness comes from one ``numpy.random.Generator`` seeded by ``seed``: a run is reproducible.
"""
from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from stack.errors import BusError
from stack.servoio import Fault, FaultCode, Feedback, ServoIO

KINDS = ("drop", "delay", "corrupt", "duplicate", "drive_fault", "glitch", "bus_error")


@dataclasses.dataclass(frozen=True)
class FaultPlan:
    """Which faults to inject, when (ticks ``start_tick`` <= k < ``stop_tick``) and how hard."""

    drop_percent: float = 0.0
    delay_ticks: int = 0
    corrupt_percent: float = 0.0
    duplicate_percent: float = 0.0
    drive_fault: bool = False
    drive_fault_code: FaultCode = FaultCode.OVER_VOLTAGE
    glitch_counts: int = 0
    bus_error_percent: float = 0.0
    bus_error_mode: str = "report"
    joint: int | None = None          # None: every joint (drop, corrupt); joint 0 for a glitch
    start_tick: int = 0
    stop_tick: int | None = None      # exclusive; None = until the end
    missed_ticks_fault: int = 2
    driver_checks: bool = True

    def __post_init__(self) -> None:
        for name in ("drop_percent", "corrupt_percent", "duplicate_percent", "bus_error_percent"):
            value = getattr(self, name)
            if not 0.0 <= value <= 100.0:
                raise ValueError(f"FaultPlan.{name}: expected 0..100, got {value}")
        if self.delay_ticks < 0:
            raise ValueError(f"FaultPlan.delay_ticks: expected >= 0, got {self.delay_ticks}")
        if self.bus_error_mode not in ("report", "raise"):
            raise ValueError(f"FaultPlan.bus_error_mode: expected 'report' or 'raise', got {self.bus_error_mode!r}")
        if self.missed_ticks_fault < 1:
            raise ValueError(f"FaultPlan.missed_ticks_fault: expected >= 1, got {self.missed_ticks_fault}")
        if self.start_tick < 0 or (self.stop_tick is not None and self.stop_tick < self.start_tick):
            raise ValueError(f"FaultPlan: bad tick window [{self.start_tick}, {self.stop_tick})")

    @classmethod
    def single(cls, kind: str, start_tick: int, **params: Any) -> "FaultPlan":
        """A plan for one ``kind`` of :data:`KINDS`, sustained from ``start_tick`` (all at 100 %)."""
        defaults: dict[str, dict[str, Any]] = {
            "drop": {"drop_percent": 100.0}, "delay": {"delay_ticks": 3},
            "corrupt": {"corrupt_percent": 100.0, "stop_tick": start_tick + 1},
            "duplicate": {"duplicate_percent": 100.0}, "drive_fault": {"drive_fault": True},
            "glitch": {"glitch_counts": 20_000}, "bus_error": {"bus_error_percent": 100.0},
        }
        if kind not in defaults:
            raise ValueError(f"unknown fault kind {kind!r}; expected one of {', '.join(KINDS)}")
        return cls(start_tick=start_tick, **{**defaults[kind], **params})


@dataclasses.dataclass(frozen=True)
class Injection:
    """One injected fault event."""

    tick: int
    kind: str
    detail: str = ""


class FaultInjectingServoIO(ServoIO):
    """Wraps a ServoIO and injects the faults of a :class:`FaultPlan`, seeded and deterministic."""

    def __init__(self, io: ServoIO, plan: FaultPlan | None = None, *, seed: int = 0,
                 history: int = 64) -> None:
        self.io = io
        self.spec = io.spec
        self.plan = plan or FaultPlan()
        if self.plan.delay_ticks >= history:
            raise ValueError(f"delay_ticks {self.plan.delay_ticks} needs history > {self.plan.delay_ticks}")
        self.rng = np.random.default_rng(seed)
        n, bits = self.spec.joints, self.spec.counter_bits
        self._bits = bits
        self._modulus = 1 << bits
        self._limit = np.asarray(self.spec.volt_limit, dtype=np.float64)
        self._hist_t = np.zeros(history)
        self._hist_c = np.zeros((history, n), dtype=np.int64)
        self._fb = Feedback(time_s=0.0, counts=np.zeros(n, dtype=np.int64), fault=None)
        self._delivered_t = -np.inf
        self._offset = np.zeros(n, dtype=np.int64)
        self._glitched = False
        self._held = np.zeros(n)
        self._missed = 0
        self._latched: Fault | None = None
        self._pending_bus: Fault | None = None
        self.reads = 0
        self.writes = 0
        self._live = False                        # between _enable() and _disable()
        self.injected: list[Injection] = []
        self.limit_violations: list[int] = []     # ticks whose written |u| exceeded the limit or was NaN
        self.max_abs_volts = 0.0
        self.safe_tick: int | None = None         # tick of the first disable() after an injection
        self.nonzero_writes_after_safe = 0

    # ------------------------------------------------------------------ plan helpers

    def _active(self, tick: int) -> bool:
        p = self.plan
        return tick >= p.start_tick and (p.stop_tick is None or tick < p.stop_tick)

    def _chance(self, percent: float) -> bool:
        return percent > 0.0 and (percent >= 100.0 or self.rng.random() * 100.0 < percent)

    def _inject(self, tick: int, kind: str, detail: str = "") -> None:
        self.injected.append(Injection(tick, kind, detail))

    @property
    def first_injection_tick(self) -> int | None:
        return self.injected[0].tick if self.injected else None

    def ticks_to_safe_state(self) -> int | None:
        """Ticks from the first injection to the safe stop (None if either did not happen)."""
        first = self.first_injection_tick
        return None if first is None or self.safe_tick is None else self.safe_tick - first

    def injected_kinds(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for event in self.injected:
            out[event.kind] = out.get(event.kind, 0) + 1
        return out

    # ------------------------------------------------------------------ ServoIO

    def _open(self) -> None:
        self.io.open()

    def _enable(self) -> None:
        self.io.enable()
        self._live = True
        self._missed = 0
        self._held[:] = 0.0

    def _reset_fault(self) -> None:
        self.io.reset_fault()
        self._latched = None            # the explicit reset clears the injected drive faults
        self._pending_bus = None

    def _read(self) -> Feedback:
        tick = self.reads
        self.reads += 1
        p = self.plan
        inner = self.io.read()
        size = self._hist_t.shape[0]
        slot = tick % size
        self._hist_t[slot] = inner.time_s
        self._hist_c[slot] = inner.counts
        fb, fresh_t = self._fb, inner.time_s
        active = self._active(tick)
        source_t, source_c = inner.time_s, inner.counts
        missing = False
        if active and self._chance(p.drop_percent):
            self._inject(tick, "drop")
            missing = True
        elif active and p.delay_ticks > 0:
            self._inject(tick, "delay", f"{p.delay_ticks} ticks")
            if tick >= p.delay_ticks:
                old = (tick - p.delay_ticks) % size
                source_t, source_c = float(self._hist_t[old]), self._hist_c[old]
            else:
                missing = True
        elif active and tick > 0 and self._chance(p.duplicate_percent):
            self._inject(tick, "duplicate")
            source_t, source_c = self._delivered_t, fb.counts
        if not missing and p.driver_checks and source_t < fresh_t:
            missing = True                   # stale: dropped, as a driver's sequence check drops it
        if missing:
            self._missed += 1
            fb.time_s = fresh_t if p.driver_checks else self._delivered_t     # counts held
            if p.driver_checks and self._missed >= p.missed_ticks_fault and self._latched is None:
                self._latched = Fault(FaultCode.DRIVE_TIMEOUT, p.joint,
                                      f"no fresh feedback for {self._missed} ticks (injected)")
        else:
            self._missed = 0
            fb.time_s = source_t
            if source_c is not fb.counts:
                fb.counts[:] = source_c
            if active and p.glitch_counts and not self._glitched:
                j = 0 if p.joint is None else p.joint
                self._offset[j] += p.glitch_counts
                self._glitched = True
                self._inject(tick, "glitch", f"joint {j}: {p.glitch_counts:+d} counts")
            if self._glitched:
                self._apply_offset(fb.counts)
            if active and self._chance(p.corrupt_percent):
                for j in (range(self.spec.joints) if p.joint is None else (p.joint,)):
                    fb.counts[j] = self._garbage()
                self._inject(tick, "corrupt")
        if active and p.drive_fault and self._latched is None:
            self._latched = Fault(p.drive_fault_code, 0 if p.joint is None else p.joint,
                                  "drive reported a fault (injected)")
            self._inject(tick, "drive_fault", p.drive_fault_code.name.lower())
        self._delivered_t = fb.time_s
        fb.fault = inner.fault or self._latched or self._pending_bus
        return fb

    def _garbage(self) -> int:
        if self._bits >= 63:
            return int(self.rng.integers(-(1 << 62), 1 << 62))
        return int(self.rng.integers(0, self._modulus))

    def _apply_offset(self, counts: np.ndarray) -> None:
        if self._bits >= 63:
            counts += self._offset
        else:
            np.bitwise_and(counts + self._offset, self._modulus - 1, out=counts)

    def write(self, volts: np.ndarray) -> None:
        """Record what the core commands (before the base class's clip), then write it."""
        self._record_command(volts)
        super().write(volts)

    def _record_command(self, volts: np.ndarray) -> None:
        tick = self.reads - 1
        self.writes += 1
        v = np.asarray(volts, dtype=np.float64)
        peak = float(np.max(np.abs(v))) if v.size else 0.0
        if not np.isfinite(v).all() or (np.abs(v) > self._limit * (1 + 1e-12)).any():
            self.limit_violations.append(tick)
        elif peak > self.max_abs_volts:
            self.max_abs_volts = peak
        if self.safe_tick is not None and peak > 0.0:
            self.nonzero_writes_after_safe += 1

    def _write(self, v: np.ndarray) -> None:
        tick = self.reads - 1
        p = self.plan
        if self.enabled and self._active(tick) and self._chance(p.bus_error_percent):
            self._inject(tick, "bus_error", p.bus_error_mode)
            if p.bus_error_mode == "raise":
                raise BusError(f"send failed (injected bus error at tick {tick})")
            if self._pending_bus is None:
                self._pending_bus = Fault(FaultCode.BUS, None, "command send failed (injected)")
            self.io.write(self._held)          # the drive holds its last command
            return
        self._held[:] = v
        self.io.write(v)

    def _disable(self) -> None:
        # the first safe stop after an injection (ServoIO.disable, or the base class's own stop
        # when a fault latches) is the tick detection is measured to
        if self._live and self.injected and self.safe_tick is None:
            self.safe_tick = self.reads - 1
        self._live = False
        self.io.disable()

    def _close(self) -> None:
        self.io.close()

    def stats(self) -> dict:
        out = dict(self.io.stats())
        out["fault_injection"] = {"injected": self.injected_kinds(),
                                  "first_tick": self.first_injection_tick,
                                  "safe_tick": self.safe_tick,
                                  "limit_violations": len(self.limit_violations)}
        return out

    def __getattr__(self, name: str) -> Any:
        # driver-specific extras (applied_volts, counters, drive ...) of the wrapped io
        if name == "io":
            raise AttributeError(name)
        return getattr(self.io, name)
