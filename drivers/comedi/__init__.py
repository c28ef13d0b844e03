"""The Comedi driver (``driver: {name: comedi}``): D/A cards and quadrature counters through
comedilib (``libcomedi.so.0`` over ctypes, ``lib.py``), and the loopback HIL fixture for cards
without counters such as the kernel's ``comedi_test`` (``loopback.py``).  docs/comedi.md."""
from __future__ import annotations

from drivers.comedi.options import OPTIONS, validate
from drivers.comedi.servo import ComediServoIO

__all__ = ["ComediServoIO", "OPTIONS", "create"]


def create(robot: dict, **options: object) -> ComediServoIO:
    """Entry point ``servostack.drivers: comedi``: ``create(robot=..., **driver.options)``."""
    return ComediServoIO(robot, validate(dict(options), robot))
