"""Checks that any ServoIO keeps the whole contract of DESIGN.md (usable from an adapter's tests).

:func:`check_servo_contract` drives the servo through its life and watches what reaches the
driver's ``_write`` hook - the D/A - by wrapping it on the instance (and, where the driver has
one, its ``applied_volts``):

1. ``spec`` is a ServoSpec (an adapter must set ``self.spec`` in ``__init__``);
2. ``disable()`` before ``open()`` is safe; ``open()`` is idempotent;
3. 0 V at enable: after ``enable()`` the output is 0 V until a command is written;
4. ``ticks`` reads at 0 V: a Feedback, int64 counts (one per joint), time never going back, no fault;
5. every write reaches the hook; a command within range goes out unchanged;
6. clipping: a command beyond ``spec.volt_limit`` goes out as ±limit;
7. nothing out after ``disable()``: a command written while disabled goes out as 0 V;
8. NaN → 0 V + a NON_FINITE fault reported by ``read()``, the servo disabled;
9. the fault is latched until ``reset_fault()``: ``enable()`` raises ``FaultLatched``, every
   ``read()`` reports it, writes go out as 0 V; after ``reset_fault()`` the servo enables again;
10. ``disable()`` twice and ``close()`` twice are safe.

Each failed check raises AssertionError naming the rule.  A driver built on ``ServoIO``'s public
methods (only the protected hooks filled in) passes 3 and 5-9 by construction; the checker is
there for the ones that override a public method, or wrap another servo.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from stack.errors import DriveError
from stack.servoio import FaultCode, FaultLatched, Feedback, ServoIO, ServoSpec


class _HookRecorder:
    """Wraps ``io._write`` on the instance: the last array the driver was asked to put out."""

    def __init__(self, io: ServoIO) -> None:
        self.io = io
        self.inner = io._write
        self.calls = 0
        self.last: np.ndarray | None = None
        io._write = self          # type: ignore[method-assign]

    def __call__(self, volts: np.ndarray) -> None:
        self.calls += 1
        self.last = np.array(volts, dtype=np.float64, copy=True)
        self.inner(volts)

    def remove(self) -> None:
        if self.io.__dict__.get("_write") is self:
            del self.io.__dict__["_write"]


def _applied(io: ServoIO) -> np.ndarray | None:
    try:
        v = getattr(io, "applied_volts", None)
    except Exception:        # a wrapper's __getattr__ without the attribute underneath
        return None
    return None if v is None or callable(v) else np.asarray(v, dtype=np.float64)


def _read(io: ServoIO, n: int, last: list[float]) -> Feedback:
    fb = io.read()
    assert isinstance(fb, Feedback), f"read() must return a Feedback, got {type(fb).__name__}"
    counts = np.asarray(fb.counts)
    assert counts.shape == (n,) and counts.dtype == np.int64, \
        f"counts: an int64 array, one per joint; got dtype {counts.dtype}, shape {counts.shape}"
    assert fb.time_s >= last[0], "time_s must not go backwards"
    last[0] = fb.time_s
    return fb


def _write(io: ServoIO, rec: _HookRecorder, volts: Any, what: str) -> np.ndarray:
    before = rec.calls
    io.write(np.asarray(volts, dtype=np.float64))
    assert rec.calls == before + 1, f"write() must call the driver's _write hook once ({what})"
    assert rec.last is not None
    return rec.last


def check_servo_contract(io: ServoIO, ticks: int = 20) -> None:
    """Run the checks listed in this module's docstring against ``io`` (see docs/adapters.md)."""
    assert isinstance(io, ServoIO), f"the driver must be a stack.ServoIO, got {type(io).__name__}"
    spec = getattr(io, "spec", None)
    assert isinstance(spec, ServoSpec), \
        "ServoIO.spec must be a ServoSpec: set self.spec = ServoSpec(...) (or ServoSpec.from_robot(robot)) " \
        "in the adapter's __init__"
    n = spec.joints
    limit = np.asarray(spec.volt_limit, dtype=np.float64)
    zero = np.zeros(n)
    io.disable()                          # safe in any state, even before open()
    io.open()
    io.open()                             # idempotent
    rec = _HookRecorder(io)
    last = [-np.inf]
    try:
        io.enable()
        applied = _applied(io)
        assert applied is None or not applied.any(), f"0 V at enable: the drive puts out {applied}"
        for _ in range(ticks):
            fb = _read(io, n, last)
            assert fb.fault is None, f"unexpected fault at 0 V: {fb.fault}"
            out = _write(io, rec, zero, "0 V")
            assert not out.any(), f"a 0 V command went out as {out}"
        half = 0.25 * limit * np.where(np.arange(n) % 2, -1.0, 1.0)
        _read(io, n, last)
        out = _write(io, rec, half, "in range")
        np.testing.assert_allclose(out, half, err_msg="a command within the voltage limit must go out unchanged")
        _read(io, n, last)
        out = _write(io, rec, -3.0 * limit, "beyond the limit")
        np.testing.assert_allclose(out, -limit, err_msg="clipping: a command beyond spec.volt_limit must go "
                                                        "out as the limit")
        _read(io, n, last)
        _write(io, rec, zero, "0 V")
        io.disable()
        out = _write(io, rec, half, "after disable")
        assert not out.any(), f"nothing out after disable(): {out} went out"
        _read(io, n, last)
        io.enable()
        _read(io, n, last)
        nan = half.copy()
        nan[0] = np.nan
        out = _write(io, rec, nan, "NaN")
        assert np.isfinite(out).all() and not out.any(), f"NaN must go out as 0 V on every joint, went out as {out}"
        fb = _read(io, n, last)
        assert fb.fault is not None and fb.fault.code == FaultCode.NON_FINITE, \
            f"NaN must be reported as a NON_FINITE fault by the next read(), got {fb.fault}"
        assert not io.enabled, "a latched fault must disable the servo"
        try:
            io.enable()
        except FaultLatched:
            pass
        except DriveError as exc:
            raise AssertionError(f"enable() with a latched fault must raise FaultLatched, raised {exc!r}") from None
        else:
            raise AssertionError("enable() must be refused (FaultLatched) while a fault is latched")
        out = _write(io, rec, half, "while faulted")
        assert not out.any(), f"while a fault is latched the output must be 0 V, went out as {out}"
        fb = _read(io, n, last)
        assert fb.fault is not None and fb.fault.code == FaultCode.NON_FINITE, \
            f"the fault must stay latched (reported on every read) until reset_fault(), got {fb.fault}"
        io.reset_fault()
        assert io.latched_fault is None, "reset_fault() must clear the latch"
        _write(io, rec, zero, "after reset")
        fb = _read(io, n, last)
        assert fb.fault is None, f"after reset_fault() no fault may remain, got {fb.fault}"
        io.enable()
        _read(io, n, last)
        out = _write(io, rec, half, "re-enabled")
        np.testing.assert_allclose(out, half, err_msg="after reset_fault() and enable() commands must go out again")
        _read(io, n, last)
        _write(io, rec, zero, "0 V")
        io.disable()
        io.disable()                      # safe more than once
    finally:
        rec.remove()
        io.close()
        io.close()                        # idempotent
