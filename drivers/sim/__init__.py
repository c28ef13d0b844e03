"""The in-process simulated servo backend (``driver: {name: sim}``)."""
from drivers.sim.servo import SimServoIO, create

__all__ = ["SimServoIO", "create"]
