"""python-can plumbing: opening a bus (a missing interface becomes one clear :class:`BusError`) and
the :class:`Frame` message type every servostack sender uses."""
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


class Frame(can.Message):
    """A :class:`can.Message` whose copy is cheap: python-can's ``virtual`` bus deep-copies every
    frame once per receiver, and the generic deep copy of the ``bytearray`` payload dominated a
    lockstep tick.  The copy is a plain ``can.Message`` with its own payload, as a deep copy is."""

    __slots__ = ()

    def __deepcopy__(self, memo: dict | None) -> can.Message:
        return can.Message(timestamp=self.timestamp, arbitration_id=self.arbitration_id,
                           is_extended_id=self.is_extended_id, is_remote_frame=self.is_remote_frame,
                           is_error_frame=self.is_error_frame, channel=self.channel, dlc=self.dlc,
                           data=bytearray(self.data), is_fd=self.is_fd, is_rx=self.is_rx,
                           bitrate_switch=self.bitrate_switch,
                           error_state_indicator=self.error_state_indicator)
