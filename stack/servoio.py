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
from typing import Sequence

import numpy as np

from stack.errors import DriveError

__all__ = ["ServoIO", "ServoSpec", "Feedback", "Fault", "FaultCode", "DriveError"]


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
    """One reading: the time stamp, the raw encoder counts and a fault if the driver has one."""

    time_s: float
    counts: np.ndarray
    fault: Fault | None = None


class ServoIO(abc.ABC):
    """Abstract servo interface: D/A voltage out, encoder count in, one channel per joint.

    Implementations must guarantee:

    * ``open()`` connects, raising :class:`DriveError` with a clear message if the drive does not answer;
    * ``enable()`` turns the servo on with the output at 0 V;
    * ``read()`` returns the newest :class:`Feedback`; a fault is reported in ``Feedback.fault``,
      not raised;
    * ``write(volts)`` commands this tick's voltages, held (zero-order hold) until the next write;
    * ``disable()`` puts out 0 V and turns the servo off; safe in any state, more than once;
    * ``close()`` releases the resources; idempotent.

    Used as a context manager, ``__exit__`` always disables and closes, whatever raised.
    """

    spec: ServoSpec

    @abc.abstractmethod
    def open(self) -> None: ...

    @abc.abstractmethod
    def enable(self) -> None: ...

    @abc.abstractmethod
    def read(self) -> Feedback: ...

    @abc.abstractmethod
    def write(self, volts: np.ndarray) -> None: ...

    @abc.abstractmethod
    def disable(self) -> None: ...

    @abc.abstractmethod
    def close(self) -> None: ...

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
