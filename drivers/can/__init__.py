"""The CAN driver (``driver: {name: can}``): ``CanServoIO`` over python-can, the drive protocol
(``servostack.dbc``, ``protocol.py``, ``codec.py``) and a simulated drive on the bus (``simdrive.py``)."""
from __future__ import annotations

from drivers.can.options import OPTIONS, validate
from drivers.can.servo import CanServoIO

__all__ = ["CanServoIO", "OPTIONS", "create"]


def create(robot: dict, **options: object) -> CanServoIO:
    """Entry point ``servostack.drivers: can``: ``create(robot=..., **driver.options)``."""
    return CanServoIO(robot, validate(dict(options), robot))


create.validate_options = validate      # type: ignore[attr-defined]   (drivers.registry)
create.simulator = lambda options: bool(options.get("simulated_drive"))   # type: ignore[attr-defined]
