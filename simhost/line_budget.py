"""What `lcn bridge`'s traffic costs its line: frames, CAN bits and serial bytes per tick, and what fits.

`LineCount` adds up the frames of one line, per direction (`IN`: from the robots, `OUT`: to
them), as both links would carry them: CAN bits as simhost.canbits counts a classic data frame
(stuff bits computed, intermission included) and serial bytes as hal.framing frames a message
(id 2 + data n + CRC-16 2 + COBS 1 + delimiter 1 = n + 6 bytes; 8N1: 10 bits a byte). The frames
are the catalog's on either link, so one run measures both. `per_tick(ticks)` turns the totals
into a tick's worth; `can_ticks_per_s` and `serial_ticks_per_s` say how many such ticks a second
fit a line: a CAN bus is one shared medium (both directions), a serial line full duplex (a UART
pair: the busier direction bounds) or half duplex (a radio dongle, two-wire RS-485: the sum).

Must not import tools.
"""

from __future__ import annotations

from dataclasses import dataclass

from hal.framing import MAX_WIRE
from simhost.canbits import frame_bits
from simhost.serial_link import BITS_PER_BYTE

IN, OUT = 0, 1
#: Serial bytes of a frame beyond its data: MAX_WIRE (14) is 8 data bytes' frame.
SERIAL_OVERHEAD = MAX_WIRE - 8


@dataclass
class TickLoad:
    """One tick's traffic on the line, both directions (floats: a mean over the ticks counted)."""

    frames_in: float
    frames_out: float
    can_bits: float  # both directions: a bus is one medium
    serial_in: float  # bytes, robots -> laptop
    serial_out: float  # bytes, laptop -> robots


class LineCount:
    """Frames, CAN bits and serial bytes of a line, per direction.

    :param can_bits: count the CAN bits too (a CRC-15 and the stuffing per frame, about 4 us; a
        serial line's bridge leaves it out, its load is the bytes).
    """

    def __init__(self, can_bits: bool = True) -> None:
        self.frames = [0, 0]
        self.can_bits = [0, 0]
        self.serial_bytes = [0, 0]
        self.count_bits = can_bits

    def add(self, direction: int, can_id: int, data: bytes) -> None:
        self.frames[direction] += 1
        if self.count_bits:
            self.can_bits[direction] += frame_bits(can_id, data, can_id > 0x7FF)
        self.serial_bytes[direction] += len(data) + SERIAL_OVERHEAD

    def per_tick(self, ticks: int) -> TickLoad | None:
        """The mean tick's load over `ticks` ticks; None for none."""
        if ticks <= 0:
            return None
        return TickLoad(self.frames[IN] / ticks, self.frames[OUT] / ticks, sum(self.can_bits) / ticks,
                        self.serial_bytes[IN] / ticks, self.serial_bytes[OUT] / ticks)


def can_ticks_per_s(load: TickLoad, bitrate: int = 1_000_000) -> float:
    """Ticks a second that fit a CAN bus of `bitrate` bit/s (at 100% load: keep well below)."""
    return bitrate / load.can_bits if load.can_bits else float("inf")


def serial_ticks_per_s(load: TickLoad, baud: int, half_duplex: bool = False) -> float:
    """Ticks a second that fit a serial line of `baud` (8N1)."""
    per_tick = load.serial_in + load.serial_out if half_duplex else max(load.serial_in, load.serial_out)
    return baud / BITS_PER_BYTE / per_tick if per_tick else float("inf")
