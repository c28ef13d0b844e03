"""An example third-party servostack driver: ``LoopbackServoIO``, a toy drive behind ``ServoIO``.

The "drive" is simulated here (a rigid inertia with viscous friction per joint, integrated one
control period per ``write()``), but every method keeps the guarantees a real adapter must keep
(see servostack's ``docs/adapters.md``):

* ``open()`` raises ``DriveError`` when the drive does not answer; ``enable()`` starts at 0 V;
* ``read()`` never raises during the cyclic phase: drive faults come back in ``Feedback.fault``,
  mapped into servostack's one ``FaultCode`` enumeration;
* ``write()`` clips to the drive's range and holds the command until the next write;
* ``disable()`` puts out 0 V and is safe in any state, more than once; ``close()`` is idempotent.

Registered as ``servostack.drivers: example_loopback`` -> :func:`create`, called by servostack as
``create(robot=<validated robot section>, **driver.options)``.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from stack import DriveError, Fault, Feedback, ServoIO, ServoSpec
from stack.config import Any_, Mapping, Number, Vector, validate_options
from stack.servoio import FaultCode

__all__ = ["LoopbackServoIO", "create"]

# the toy drive's own fault numbers, mapped into servostack's enumeration (as a real adapter does)
DRIVE_FAULTS = {0x21: FaultCode.OVER_VOLTAGE, 0x31: FaultCode.ENCODER, 0x7F: FaultCode.DRIVE_INTERNAL}
OVER_CURRENT = 0x21


class LoopbackServoIO(ServoIO):
    """A toy drive: per joint J θ'' = k u − b θ', encoder counts with the counter's wrap-around."""

    def __init__(self, spec: ServoSpec, inertia: Sequence[float], torque_per_volt: Sequence[float],
                 viscous: Sequence[float], drive_fault_after_s: float | None = None) -> None:
        self.spec = spec
        n = spec.joints
        self._inertia = np.asarray(inertia, dtype=np.float64)
        self._gain = np.asarray(torque_per_volt, dtype=np.float64)
        self._viscous = np.asarray(viscous, dtype=np.float64)
        self._counts_per_rad = np.asarray(spec.counts_per_rev, dtype=np.float64) / (2 * math.pi)
        self._mask = (1 << spec.counter_bits) - 1
        self._theta = np.zeros(n)
        self._omega = np.zeros(n)
        self._volts = np.zeros(n)
        self._fb = Feedback(time_s=0.0, counts=np.zeros(n, dtype=np.int64), fault=None)
        self._time = 0.0
        self._fault_after = drive_fault_after_s
        self._drive_fault_code = 0

    # ServoIO's public methods do the shared work (gating, NaN -> 0 V + fault, clipping, fault
    # latching, freshness); an adapter fills these hooks.

    def _open(self) -> None:
        if not self._inertia.all():
            raise DriveError("example_loopback: the toy drive does not answer (zero inertia)")

    def _enable(self) -> None:
        self._volts[:] = 0.0

    def _reset_fault(self) -> None:
        self._drive_fault_code = 0            # only the explicit reset clears the drive's latched fault

    def _read(self) -> Feedback:
        fb = self._fb
        fb.time_s = self._time
        raw = np.floor(self._theta * self._counts_per_rad).astype(np.int64)
        np.bitwise_and(raw, self._mask, out=fb.counts)
        code = self._drive_fault_code
        fb.fault = (Fault(DRIVE_FAULTS.get(code, FaultCode.DRIVE_INTERNAL), 0,
                          f"toy drive fault 0x{code:02x}") if code else None)
        return fb

    def _write(self, volts: np.ndarray) -> None:
        # volts arrive finite and clipped (0 V when disabled or faulted): ServoIO.write did that
        if self._drive_fault_code == 0:
            self._volts[:] = volts
        else:
            self._volts[:] = 0.0
        dt = self.spec.period_s
        accel = (self._gain * self._volts - self._viscous * self._omega) / self._inertia
        self._omega += accel * dt                  # semi-implicit Euler, one control period
        self._theta += self._omega * dt
        self._time += dt
        if self._fault_after is not None and self._time >= self._fault_after and self.enabled:
            self._drive_fault_code = OVER_CURRENT

    def _disable(self) -> None:
        self._volts[:] = 0.0


OPTIONS = Mapping({
    "inertia_kgm2": Vector(Number(positive=True), "joints", [8.0, 1.3]),
    "torque_per_volt": Vector(Number(positive=True), "joints", [15.0, 5.0]),
    "viscous_Nms_per_rad": Vector(Number(positive=True), "joints", [2.0, 0.5]),
    "drive_fault_after_s": Any_(None, doc="report a drive fault after this many seconds (None: never)"),
})


def create(robot: dict, **options: object) -> LoopbackServoIO:
    """Entry point: ``create(robot=..., **driver.options)``; options are validated here."""
    opts = validate_options(OPTIONS, dict(options), robot)
    after = opts["drive_fault_after_s"]
    if after is not None:
        after = Number(min=0.0).validate(after, "driver.options.drive_fault_after_s", {})
    return LoopbackServoIO(ServoSpec.from_robot(robot), opts["inertia_kgm2"], opts["torque_per_volt"],
                           opts["viscous_Nms_per_rad"], after)
