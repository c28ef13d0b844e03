"""What a simulated drive enforces on its own, whatever its host sends: one law for every drive.

The CAN drive (``drivers.can.simdrive``) and the emulated CiA 402 drive (``drivers.cia402.drive``)
both watch their own encoder against

* position limits with a **braking envelope**: a joint trips when the position it would stop at,
  braking at ``decel`` (θ + ω|ω| / 2a), or the position itself leaves [low, high] (CiA 402 software
  position limits 0x607D; moteus ``servopos.position_min/max``), so a joint driven flat out at a
  limit is stopped before it, not after;
* a velocity limit (CiA 402 max motor speed 0x6080);

and after either trip they **brake** to standstill (CiA 402 fault reaction / quick stop: a braking
voltage against the motion, at most the drive's voltage limit, then 0 V), instead of letting the
arm coast through its limit.  The options that set these (``drive_position_limits_deg``,
``drive_velocity_limit_deg_s``, ``drive_brake_decel_deg_s2``) are validated here for both drivers.
"""
from __future__ import annotations

import math

import numpy as np

from drivers.dac import DacQuantizer
from stack.config import Number, Optional_, Vector
from stack.errors import ConfigError
from stack.servoio import FaultCode

QUICK_STOP_GAIN_V_S = 50.0        # braking voltage per rad/s of the drive's own velocity estimate
QUICK_STOP_END_RAD_S = 0.02       # a quick stop ends (0 V, the fault stays latched) below this speed

# driver.options keys of both simulated drives (drivers.can.options, drivers.cia402.options)
LIMIT_OPTIONS = {
    "drive_position_limits_deg": Optional_(Vector(Vector(Number(), 2), "joints"),
                                           doc="the simulated drive's position limits (null: the robot's "
                                               "joint_limits_deg)"),
    "drive_velocity_limit_deg_s": Number(450.0, positive=True, doc="the simulated drive's velocity limit"),
    "drive_brake_decel_deg_s2": Number(300.0, positive=True,
                                       doc="deceleration the drive's braking envelope assumes (at most what "
                                           "a quick stop at the voltage limit achieves)"),
}


def check_options(options: dict, path: str) -> None:
    """[low, high] with low < high for every joint's position limits."""
    for j, (lo, hi) in enumerate(options["drive_position_limits_deg"] or []):
        if not lo < hi:
            raise ConfigError(f"expected low < high, got [{lo}, {hi}]", f"{path}.drive_position_limits_deg[{j}]")


class DriveLimits:
    """What the drive enforces on its own, per joint (rad, rad/s, rad/s², D/A counts)."""

    def __init__(self, robot: dict, dac: DacQuantizer | None = None, *, volt_limit_V: list[float] | None = None,
                 position_limits_deg: list[list[float]] | None = None, velocity_limit_deg_s: float = 450.0,
                 brake_decel_deg_s2: float = 300.0) -> None:
        n = robot["joints"]
        volts = np.asarray(volt_limit_V if volt_limit_V is not None else robot["volt_limit_V"], dtype=np.float64)
        self.volt_limit = volts
        # the count the controller's own quantizer gives for +-limit (drivers.dac): its saturated
        # commands are never clipped here, and nothing beyond them is ever put out (a drive with a
        # D/A command; the CiA 402 drive limits its torque by 0x6072 instead)
        hi, lo = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64)
        if dac is not None:
            dac.quantize(volts, hi, np.zeros(n))
            dac.quantize(-volts, lo, np.zeros(n))
        self.hi_count, self.lo_count = hi.tolist(), lo.tolist()
        pos = position_limits_deg if position_limits_deg is not None else robot["kinematics"]["joint_limits_deg"]
        self.position = np.radians(np.asarray(pos, dtype=np.float64))          # rows: joint, (lo, hi)
        self.velocity = math.radians(velocity_limit_deg_s)
        self.decel = math.radians(brake_decel_deg_s2)

    @classmethod
    def from_options(cls, robot: dict, dac: DacQuantizer | None, opts: dict, volt_limit_V: list[float] | None = None
                     ) -> "DriveLimits":
        """The limits validated ``driver.options`` set (either simulated drive's)."""
        return cls(robot, dac, volt_limit_V=volt_limit_V, position_limits_deg=opts["drive_position_limits_deg"],
                   velocity_limit_deg_s=opts["drive_velocity_limit_deg_s"],
                   brake_decel_deg_s2=opts["drive_brake_decel_deg_s2"])

    def breach(self, joint: int, theta: float, omega: float) -> FaultCode | None:
        """POSITION_LIMIT when the joint or the point it would stop at (braking at ``decel``: v|v|/2a)
        is outside its limits, VELOCITY_LIMIT above the velocity limit, else None."""
        stop_at = theta + omega * abs(omega) / (2.0 * self.decel)
        lo, hi = self.position[joint]
        if not lo <= stop_at <= hi or not lo <= theta <= hi:
            return FaultCode.POSITION_LIMIT
        if abs(omega) > self.velocity:
            return FaultCode.VELOCITY_LIMIT
        return None

    def braking_volts(self, joint: int, omega: float) -> float | None:
        """The quick stop's voltage against ``omega`` (within the voltage limit); None once stopped."""
        if abs(omega) < QUICK_STOP_END_RAD_S:
            return None
        v = float(self.volt_limit[joint])
        return min(v, max(-v, -QUICK_STOP_GAIN_V_S * omega))
