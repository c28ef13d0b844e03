"""The CiA 402 driver (``driver: {name: cia402}``): ``Cia402ServoIO`` over python-canopen, in cyclic
synchronous torque mode, and an emulated CiA 402 drive (``drive.py``, ``servostack_cia402.eds``).

python-canopen is the optional extra ``servostack[cia402]``; it is imported only when the driver is
built, so ``OPTIONS`` and the bus-load arithmetic work without it.
"""
from __future__ import annotations

from drivers.cia402.options import OPTIONS, validate
from stack.errors import DriveError
from stack.servoio import ServoIO

__all__ = ["OPTIONS", "create"]


def create(robot: dict, **options: object) -> ServoIO:
    """Entry point ``servostack.drivers: cia402``: ``create(robot=..., **driver.options)``."""
    opts = validate(dict(options), robot)
    try:
        from drivers.cia402.servo import Cia402ServoIO
    except ImportError as exc:
        raise DriveError(f"driver 'cia402' needs python-canopen ({exc}): pip install 'servostack[cia402]'") from None
    return Cia402ServoIO(robot, opts)


create.validate_options = validate      # type: ignore[attr-defined]   (drivers.registry: check == run)
create.simulator = lambda options: bool(options.get("emulated_drive"))   # type: ignore[attr-defined]
