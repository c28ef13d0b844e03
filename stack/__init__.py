"""servostack controller core.

The core implements Jiang (2010)'s PD/PID + neural-network trajectory controller and talks to
hardware only through the :class:`ServoIO` contract.  It imports no CAN code.
"""
from stack.errors import (BusError, ConfigError, DriveError, FaultStop, ServostackError,
                          WeightsError)
from stack.servoio import Fault, FaultCode, FaultLatched, Feedback, ServoIO, ServoSpec

__version__ = "0.1.0"

__all__ = ["ServoIO", "ServoSpec", "Feedback", "Fault", "FaultCode", "FaultLatched", "DriveError", "ConfigError",
           "WeightsError", "BusError", "FaultStop", "ServostackError", "__version__"]
