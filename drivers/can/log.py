"""CAN traffic logging in python-can's file formats, chosen by suffix (.log candump, .asc, .blf)."""
from __future__ import annotations

import time

import can

from stack.errors import ConfigError


class CanLog:
    """Writes every frame the controller sends or receives; ``close()`` flushes (idempotent)."""

    def __init__(self, path: str, channel: str) -> None:
        try:
            self._writer = can.Logger(path)
        except (OSError, ValueError) as exc:
            raise ConfigError(f"cannot write the CAN log {path!r}: {exc}", "driver.options.log_file") from None
        self.channel = channel

    def sent(self, msg: can.Message) -> None:
        copy = can.Message(timestamp=time.time(), arbitration_id=msg.arbitration_id,
                           is_extended_id=msg.is_extended_id, data=bytes(msg.data), channel=self.channel,
                           is_rx=False)
        self._writer.on_message_received(copy)

    def received(self, msg: can.Message) -> None:
        if msg.channel is None or not isinstance(msg.channel, str):
            msg.channel = self.channel
        self._writer.on_message_received(msg)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.stop()
            self._writer = None
