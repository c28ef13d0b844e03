"""Classic-CAN bus load with worst-case bit stuffing.

python-can's ``virtual`` bus has no bit rate, so load is computed, never observed.  One frame is

    bits = stuff(header + 8·DLC + 16) + 12,  header = 19 (11-bit id) or 39 (29-bit id),

where stuffing adds at most ⌊(n − 1)/4⌋ bits over the n stuffed bits (SOF to CRC); the 12 are the
CRC delimiter, ACK slot and delimiter, end of frame and the 3-bit intermission.  An 11-bit frame
with 8 data bytes is 111 bit-times unstuffed, 135 worst case; a 0-byte frame 47 / 55.
"""
from __future__ import annotations

import dataclasses

from drivers.can.protocol import DLC, Command
from stack.errors import ConfigError

WARNING_PCT = 70.0
HEARTBEAT_HZ = 10.0


def frame_bits(dlc: int, extended: bool = False, stuffing: bool = True) -> int:
    """Bit-times of one classic data frame with ``dlc`` data bytes (worst-case stuffing by default)."""
    if not 0 <= dlc <= 8:
        raise ValueError(f"classic CAN carries 0..8 data bytes, got {dlc}")
    stuffed = (39 if extended else 19) + 8 * dlc + 16
    if stuffing:
        stuffed += (stuffed - 1) // 4
    return stuffed + 12


@dataclasses.dataclass(frozen=True)
class BusLoad:
    """The protocol's steady-state load: cyclic frames per tick plus the drives' heartbeats."""

    joints: int
    period_s: float
    bitrate: int
    bits_per_tick: int
    bits_per_s: float
    load_pct: float

    @property
    def warning(self) -> bool:
        return self.load_pct > WARNING_PCT

    def describe(self) -> str:
        text = (f"CAN bus load {self.load_pct:.1f} % of {self.bitrate / 1e6:g} Mbit/s "
                f"(worst-case stuffing; {self.bits_per_tick} bit-times per {self.period_s * 1e3:g} ms tick, "
                f"{self.joints} joints)")
        if self.warning:
            text += f" - WARNING: above {WARNING_PCT:g} %"
        return text


def cyclic_load(joints: int, period_s: float, bitrate: int) -> BusLoad:
    """Load of one SYNC, ``joints`` commands and ``joints`` feedbacks per period, heartbeats at 10 Hz."""
    per_tick = frame_bits(DLC[Command.SYNC]) + joints * (
        frame_bits(DLC[Command.COMMAND]) + frame_bits(DLC[Command.FEEDBACK]))
    bits_per_s = per_tick / period_s + joints * HEARTBEAT_HZ * frame_bits(DLC[Command.HEARTBEAT])
    return BusLoad(joints, period_s, bitrate, per_tick, bits_per_s, 100.0 * bits_per_s / bitrate)


def require_capacity(load: BusLoad, key: str = "driver.options.bitrate") -> None:
    """Refuse (ConfigError, exit 2) a set-up whose cyclic traffic does not fit the bus at all."""
    if load.load_pct > 100.0:
        fits = 0
        while cyclic_load(fits + 1, load.period_s, load.bitrate).load_pct <= 100.0:
            fits += 1
        raise ConfigError(f"{load.joints} joints every {load.period_s * 1e3:g} ms need {load.load_pct:.0f} % of "
                          f"{load.bitrate / 1e6:g} Mbit/s ({load.bits_per_tick} bit-times per tick, worst-case "
                          f"stuffing); at most {fits} joints fit: raise robot.period_s or the bit rate, or "
                          "split the joints over several buses", key)
