"""Seeded, deterministic fault injection around ANY :class:`~stack.servoio.ServoIO`.

``FaultInjectingServoIO(io, plan, seed=...)`` forwards every call to the wrapped ``io`` and, inside
the plan's tick window ``start_tick <= k < stop_tick``, injects one or more of the faults a real
installation sees.  **For missing, late and repeated feedback the wrapper reports nothing itself**:
it hands the core exactly what a driver without checks would hand it, and the detection is the
core's (the :class:`~stack.servoio.ServoIO` base class's time-order and freshness rules, then the
loop's prediction of stale joints and its safety supervisor):

=============  ===========================================================================================
kind           what the core receives (and who must notice)
=============  ===========================================================================================
``drop``       feedback missing (``drop_percent`` of the ticks): the last delivered reading again, time
               stamp and counts unchanged (the base class: every joint stale; DRIVE_TIMEOUT after
               ``ServoIO.stale_ticks_fault`` stale ticks).  With ``joint=j`` only joint j's frame is
               missing: its counts are held and its ``Feedback.fresh`` entry is False, as a driver that
               knows which frame did not come (the CAN driver, per node) flags it
``delay``      the reading of ``delay_ticks`` ticks ago, with its own time stamp (the base class: a time
               stamp that goes back is a PROTOCOL fault, one that does not advance is stale)
``duplicate``  the previously delivered reading again instead of the fresh one (``duplicate_percent``;
               the base class: stale)
``corrupt``    garbage counts (uniform over the counter's range) on ``corrupt_percent`` of the ticks
``drive_fault`` ``Feedback.fault`` set from ``start_tick`` on, with the code a driver maps the drive's own
               fault into (``drive_fault_code``, e.g. OVER_VOLTAGE): the drive latches it until
               ``reset_fault()``
``glitch``     an encoder count jump of ``glitch_counts`` on joint ``joint`` at ``start_tick`` (persistent:
               the counter lost or gained counts)
``bus_error``  the command of ``bus_error_percent`` of the writes is not delivered: either ``write()``
               raises :class:`~stack.errors.BusError` (``bus_error_mode="raise"``) or, as the CAN driver
               does after its retries, the next ``read()`` reports a BUS Fault (``"report"``)
``reverse``    the motor of joint ``joint`` wired backwards: the sign of its command is flipped on the way
               to the drive from ``start_tick`` on (``reverse=True``)
=============  ===========================================================================================

A single event is a plan with a one-tick window: ``FaultPlan.single(kind, k, stop_tick=k + 1)``, or
``FaultPlan.burst(kind, k, ticks)``.  Ticks are counted by ``read()`` calls since the wrapper was
created (``ControlLoop.enable`` reads once, so tick 0 is that read).  Every injection is logged in
:attr:`injected`.  The wrapper measures what the servo **applied**, not only what was commanded:
after every write it reads the wrapped driver's ``applied_volts`` (the plant's input: the simulated
D/A's output; over CAN, the simulated drive's amplifier), or the ``plant_volts`` callable given,
and records every tick where it exceeded the spec's limit or was not finite
(:attr:`applied_violations`, :attr:`max_applied_volts`); :attr:`limit_violations` does the same for
the commanded voltage.  The tick of the first safe stop after an injection is :attr:`safe_tick`, so
:meth:`ticks_to_safe_state` measures detection.  Randomness comes from one
``numpy.random.Generator`` seeded by ``seed``: a run is reproducible.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Callable

import numpy as np

from stack.errors import BusError
from stack.servoio import Fault, FaultCode, Feedback, ServoIO

KINDS = ("drop", "delay", "corrupt", "duplicate", "drive_fault", "glitch", "bus_error", "reverse")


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
    reverse: bool = False
    joint: int | None = None          # None: every joint (drop, corrupt); joint 0 for a glitch / reverse
    start_tick: int = 0
    stop_tick: int | None = None      # exclusive; None = until the end

    def __post_init__(self) -> None:
        for name in ("drop_percent", "corrupt_percent", "duplicate_percent", "bus_error_percent"):
            value = getattr(self, name)
            if not 0.0 <= value <= 100.0:
                raise ValueError(f"FaultPlan.{name}: expected 0..100, got {value}")
        if self.delay_ticks < 0:
            raise ValueError(f"FaultPlan.delay_ticks: expected >= 0, got {self.delay_ticks}")
        if self.bus_error_mode not in ("report", "raise"):
            raise ValueError(f"FaultPlan.bus_error_mode: expected 'report' or 'raise', got {self.bus_error_mode!r}")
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
            "reverse": {"reverse": True},
        }
        if kind not in defaults:
            raise ValueError(f"unknown fault kind {kind!r}; expected one of {', '.join(KINDS)}")
        return cls(start_tick=start_tick, **{**defaults[kind], **params})

    @classmethod
    def burst(cls, kind: str, start_tick: int, ticks: int, **params: Any) -> "FaultPlan":
        """``kind`` on exactly ``ticks`` consecutive ticks from ``start_tick`` (e.g. one lost reading)."""
        return cls.single(kind, start_tick, stop_tick=start_tick + ticks, **params)


@dataclasses.dataclass(frozen=True)
class Injection:
    """One injected fault event."""

    tick: int
    kind: str
    detail: str = ""


class FaultInjectingServoIO(ServoIO):
    """Wraps a ServoIO and injects the faults of a :class:`FaultPlan`, seeded and deterministic."""

    def __init__(self, io: ServoIO, plan: FaultPlan | None = None, *, seed: int = 0, history: int = 64,
                 plant_volts: Callable[[], np.ndarray] | None = None) -> None:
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
        self._limits = self._limit.tolist()
        self._plant_volts = plant_volts
        self._hist_t = np.zeros(history)
        self._hist_c = np.zeros((history, n), dtype=np.int64)
        self._fb = Feedback(time_s=0.0, counts=np.zeros(n, dtype=np.int64), fault=None)
        self._fresh = np.ones(n, dtype=np.bool_)
        self._delivered_t = -np.inf
        self._offset = np.zeros(n, dtype=np.int64)
        self._glitched = False
        self._reversed = False
        self._was_enabled = False
        self._held = np.zeros(n)
        self._out = np.zeros(n)
        self._latched: Fault | None = None
        self._pending_bus: Fault | None = None
        self.reads = 0
        self.writes = 0
        self.injected: list[Injection] = []
        self.limit_violations: list[int] = []     # ticks whose commanded |u| exceeded the limit or was NaN
        self.applied_violations: list[int] = []   # ticks whose APPLIED |u| (at the plant) did
        self.max_abs_volts = 0.0
        self.max_applied_volts = 0.0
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

    # ------------------------------------------------------------------ ServoIO hooks

    def _open(self) -> None:
        self.io.open()

    def _enable(self) -> None:
        self.io.enable()
        self._held[:] = 0.0
        self._was_enabled = True

    def _reset_fault(self) -> None:
        self.io.reset_fault()
        self._latched = None            # the explicit reset clears the (emulated) drive's latch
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
        fb, fresh = self._fb, self._fresh
        fresh[:] = True if inner.fresh is None else inner.fresh
        active = self._active(tick)
        repeat = False                   # hand the last delivered reading again (nothing said)
        if active and self._chance(p.drop_percent):
            self._inject(tick, "drop", "" if p.joint is None else f"joint {p.joint}")
            if p.joint is None:
                repeat = True
            else:                        # one frame missing: a driver knows which, and flags it
                fb.time_s = inner.time_s
                for j in range(self.spec.joints):
                    if j != p.joint:
                        fb.counts[j] = inner.counts[j]
                fresh[p.joint] = False
        elif active and p.delay_ticks > 0:
            self._inject(tick, "delay", f"{p.delay_ticks} ticks")
            if tick >= p.delay_ticks:
                old = (tick - p.delay_ticks) % size
                fb.time_s = float(self._hist_t[old])
                fb.counts[:] = self._hist_c[old]
            else:
                repeat = True
        elif active and tick > 0 and self._chance(p.duplicate_percent):
            self._inject(tick, "duplicate")
            repeat = True
        else:
            fb.time_s = inner.time_s
            fb.counts[:] = inner.counts
        if repeat:
            fb.time_s = self._delivered_t                     # time stamp and counts unchanged
        else:
            if active and p.glitch_counts and not self._glitched:
                j = 0 if p.joint is None else p.joint
                self._offset[j] += p.glitch_counts
                self._glitched = True
                self._inject(tick, "glitch", f"joint {j}: {p.glitch_counts:+d} counts")
            if self._glitched:
                self._apply_offset(fb.counts, fresh)
            if active and self._chance(p.corrupt_percent):
                for j in (range(self.spec.joints) if p.joint is None else (p.joint,)):
                    fb.counts[j] = self._garbage()
                self._inject(tick, "corrupt")
        if active and p.drive_fault and self._latched is None:
            self._latched = Fault(p.drive_fault_code, 0 if p.joint is None else p.joint,
                                  "drive reported a fault (injected)")
            self._inject(tick, "drive_fault", p.drive_fault_code.name.lower())
        self._delivered_t = fb.time_s
        fb.fresh = fresh
        fb.fault = inner.fault or self._latched or self._pending_bus
        return fb

    def _garbage(self) -> int:
        if self._bits >= 63:
            return int(self.rng.integers(-(1 << 62), 1 << 62))
        return int(self.rng.integers(0, self._modulus))

    def _apply_offset(self, counts: np.ndarray, fresh: np.ndarray) -> None:
        for j in range(counts.shape[0]):          # a held (stale) count already carries the offset
            if fresh[j]:
                c = int(counts[j]) + int(self._offset[j])
                counts[j] = c if self._bits >= 63 else c & (self._modulus - 1)

    def write(self, volts: np.ndarray) -> None:
        """Record what the core commands (before the base class's clip), write it, then measure what
        the servo applied."""
        self._record_command(volts)
        super().write(volts)
        self._record_applied()

    def _record_command(self, volts: np.ndarray) -> None:
        tick = self.reads - 1
        self.writes += 1
        # a few joints: plain floats, no numpy reductions per tick (the campaign's hot path)
        peak, bad = 0.0, False
        for x, lim in zip(np.asarray(volts, dtype=np.float64).tolist(), self._limits):
            a = abs(x)
            if not a <= lim * (1 + 1e-12):          # over the limit, inf or NaN
                bad = True
            if a > peak:
                peak = a
        if bad:
            self.limit_violations.append(tick)
        elif peak > self.max_abs_volts:
            self.max_abs_volts = peak
        if self.safe_tick is not None and peak > 0.0:
            self.nonzero_writes_after_safe += 1

    def applied_volts_now(self) -> np.ndarray | None:
        """What the plant is driven with now (None when the wrapped driver cannot say)."""
        if self._plant_volts is not None:
            return self._plant_volts()
        return getattr(self.io, "applied_volts", None)

    def _record_applied(self) -> None:
        applied = self.applied_volts_now()
        if applied is None:
            return
        peak, bad = self.max_applied_volts, False
        for x, lim in zip(np.asarray(applied, dtype=np.float64).tolist(), self._limits):
            a = abs(x)
            if not a <= lim * (1 + 1e-3) + 1e-3:    # one D/A step of slack: the converter's own grid
                bad = True
            if a > peak:
                peak = a
        if bad:
            self.applied_violations.append(self.reads - 1)
        self.max_applied_volts = peak

    def _write(self, v: np.ndarray) -> None:
        tick = self.reads - 1
        p = self.plan
        out = self._out
        out[:] = v
        if self._active(tick) and p.reverse:
            j = 0 if p.joint is None else p.joint
            if not self._reversed:
                self._reversed = True
                self._inject(tick, "reverse", f"joint {j} wired backwards")
            out[j] = -out[j]
        if self.enabled and self._active(tick) and self._chance(p.bus_error_percent):
            self._inject(tick, "bus_error", p.bus_error_mode)
            if p.bus_error_mode == "raise":
                raise BusError(f"send failed (injected bus error at tick {tick})")
            if self._pending_bus is None:
                self._pending_bus = Fault(FaultCode.BUS, None, "command send failed (injected)")
            self.io.write(self._held)          # the drive holds its last command
            return
        self._held[:] = out
        self.io.write(out)

    def _disable(self) -> None:
        # the first stop of an enabled servo after an injection, whoever made it (the core's safe
        # stop, or the base class's own when it latched a fault)
        if self._was_enabled and self.injected and self.safe_tick is None:
            self.safe_tick = self.reads - 1
        self._was_enabled = False
        self.io.disable()

    def _close(self) -> None:
        self.io.close()

    def stats(self) -> dict:
        out = dict(self.io.stats())
        out["fault_injection"] = {"injected": self.injected_kinds(),
                                  "first_tick": self.first_injection_tick,
                                  "safe_tick": self.safe_tick,
                                  "limit_violations": len(self.limit_violations),
                                  "applied_violations": len(self.applied_violations),
                                  "max_applied_volts": self.max_applied_volts}
        return out

    def __getattr__(self, name: str) -> Any:
        # driver-specific extras (applied_volts, counters, drive ...) of the wrapped io
        if name == "io":
            raise AttributeError(name)
        return getattr(self.io, name)
