"""Opening a python-can bus, with a missing interface turned into one clear :class:`BusError`."""
from __future__ import annotations

import can

from stack.errors import BusError

HINT = {
    97: "this kernel has no CAN support; use interface 'virtual' or see 'Running over CAN' in the README",
    19: "no such CAN device; create it first (sudo ip link add dev vcan0 type vcan && sudo ip link set up vcan0)",
}


def open_bus(interface: str, channel: str, bitrate: int | None) -> can.BusABC:
    """``can.Bus(..., ignore_config=True)``; :class:`BusError` with a one-line message if unavailable."""
    kwargs = {"bitrate": bitrate} if bitrate and interface not in ("virtual", "socketcan") else {}
    try:
        return can.Bus(interface=interface, channel=channel, ignore_config=True, **kwargs)
    except Exception as exc:  # python-can raises OSError, CanError, NotImplementedError, ValueError...
        errno = getattr(exc, "errno", None)
        hint = HINT.get(errno, "")
        text = f"CAN interface {interface!r} channel {channel!r} unavailable: {exc}"
        raise BusError(text + (f" ({hint})" if hint else "")) from None
