"""Bus load of servostack's CiA 402 cyclic exchange, worst-case bit stuffing (``drivers.can.busload``).

Per SYNC period: one SYNC (0 bytes) and, per joint, RPDO1 (controlword + target torque, 4 bytes),
TPDO1 (statusword + position actual, 6 bytes) and TPDO2 (velocity actual, 4 bytes) on every
``velocity_every``-th SYNC; per second, each drive's heartbeat (1 byte) every ``heartbeat_ms`` and the
master's every ``master_heartbeat_ms``.  At 1 Mbit/s, worst case: SYNC 55, RPDO1 95, TPDO1 115,
TPDO2 95, heartbeat 65 bit-times.
"""
from __future__ import annotations

from drivers.can.busload import BusLoad, frame_bits

RPDO1_BYTES, TPDO1_BYTES, TPDO2_BYTES, HEARTBEAT_BYTES = 4, 6, 4, 1


def cyclic_load(joints: int, period_s: float, bitrate: int, velocity_every: int = 1,
                heartbeat_ms: int = 50, master_heartbeat_ms: int = 50) -> BusLoad:
    """The steady-state load of ``joints`` CST drives exchanged at every SYNC of ``period_s``."""
    per_tick = frame_bits(0) + joints * (frame_bits(RPDO1_BYTES) + frame_bits(TPDO1_BYTES)
                                         + frame_bits(TPDO2_BYTES) / velocity_every)
    heartbeat = frame_bits(HEARTBEAT_BYTES)
    bits_per_s = (per_tick / period_s + joints * heartbeat * 1000.0 / heartbeat_ms
                  + heartbeat * 1000.0 / master_heartbeat_ms)
    return BusLoad(joints, period_s, bitrate, int(round(per_tick)), bits_per_s, 100.0 * bits_per_s / bitrate)
