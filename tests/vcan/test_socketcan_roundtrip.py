"""A python-can SocketCAN round trip on vcan0: two buses, one frame each way."""
from __future__ import annotations

import can
import pytest

pytestmark = pytest.mark.vcan

CHANNEL = "vcan0"


def open_bus() -> can.BusABC:
    return can.Bus(interface="socketcan", channel=CHANNEL, ignore_config=True,
                   receive_own_messages=False)


@pytest.mark.parametrize("is_extended_id, arbitration_id", [(False, 0x123), (True, 0x1ABCDE0)])
def test_frame_crosses_vcan0_both_ways(is_extended_id: bool, arbitration_id: int) -> None:
    with open_bus() as left, open_bus() as right:
        sent = can.Message(arbitration_id=arbitration_id, is_extended_id=is_extended_id,
                           data=bytes(range(8)))
        left.send(sent)
        received = right.recv(timeout=2.0)
        assert received is not None, "no frame arrived on vcan0"
        assert received.arbitration_id == arbitration_id
        assert received.is_extended_id is is_extended_id
        assert bytes(received.data) == bytes(range(8))

        reply = can.Message(arbitration_id=arbitration_id ^ 1, is_extended_id=is_extended_id,
                            data=b"\x01\x02")
        right.send(reply)
        echoed = left.recv(timeout=2.0)
        assert echoed is not None and echoed.arbitration_id == arbitration_id ^ 1
        assert bytes(echoed.data) == b"\x01\x02"
