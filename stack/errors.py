"""The one exception hierarchy of servostack.

Every error the stack raises on purpose derives from :class:`ServostackError`, so a caller (the
CLI, a test, a user's script) can catch one class.  Each subclass maps to one exit status of the
command line (see ``stack.cli``):

* :class:`ConfigError` - bad input: a config file, a command-line value, a weights file (exit 2);
* :class:`DriveError` - a drive or bus that cannot be reached or refuses to start (exit 3);
* :class:`FaultStop` - a run stopped on a fault after the safe stop was done (exit 1).
"""
from __future__ import annotations


class ServostackError(Exception):
    """Base class of every error servostack raises on purpose."""

    exit_status = 1


class ConfigError(ServostackError):
    """Bad input: a config key, a command-line value or a file.  The message names the key path."""

    exit_status = 2

    def __init__(self, message: str, key: str | None = None) -> None:
        self.key = key
        super().__init__(f"{key}: {message}" if key else message)


class WeightsError(ConfigError):
    """A weights file that is missing, truncated, corrupted or does not match the network."""


class DriveError(ServostackError):
    """A drive or bus that does not answer, or refuses a request (for example enable)."""

    exit_status = 3


class BusError(DriveError):
    """The transport itself failed (CAN interface missing, send failed after retries)."""


class FaultStop(ServostackError):
    """A run stopped on a fault; the safe stop (0 V, learning frozen) has been done."""

    exit_status = 1

    def __init__(self, fault: "object") -> None:
        self.fault = fault
        super().__init__(f"stopped on fault: {fault}")
