"""Exact length on the wire of classic CAN data frames, and bus-load accounting for a run.

Holds `frame_bits` (the bits one data frame occupies on the bus, stuff bits and the 3-bit
intermission included, with its CRC-15 computed), `crc15`, `bus_time_s`, and `BusStats`, which
adds up frames and bits per message name over a run and turns them into frames/s and bus load.

A classic data frame, standard (11-bit) id, n data bytes::

    SOF | ID 11 | RTR IDE r0 | DLC 4 | DATA 8n | CRC 15 || CRC-del | ACK ACK-del | EOF 7 | IFS 3
    <---------------- stuffed: 34 + 8n bits --------------->  <--------- 13 bits, fixed ------->

The extended (29-bit) frame has SOF | base id 11 | SRR IDE | id extension 18 | RTR r1 r0 | DLC |
DATA | CRC (54 + 8n stuffed bits). The transmitter inserts one complementary stuff bit after every
five equal bits from SOF through the CRC sequence; a stuff bit counts toward the next run, and one
after the last CRC bit counts too. So a standard frame takes 47 + 8n bits plus 0..(33 + 8n)//4
stuff bits: 135 bits at most with 8 bytes.

Remote frames and CAN FD are out of scope. Standard library only; it must not import `tools`
(the arrows run tools -> simhost), and has no need of `firmware` or `hal`.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Callable, Union

__all__ = ["BusStats", "bus_time_s", "crc15", "frame_bits", "max_frame_bits", "CRC15_POLY"]

#: The CAN CRC-15 generator polynomial x^15+x^14+x^10+x^8+x^7+x^4+x^3+1, top bit left out.
CRC15_POLY = 0x4599
#: CRC delimiter, ACK slot, ACK delimiter, 7 bits of EOF and the 3-bit intermission.
_TAIL_BITS = 13


def _crc15_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte << 7
        for _ in range(8):
            crc = ((crc << 1) ^ CRC15_POLY) if crc & 0x4000 else (crc << 1)
        table.append(crc & 0x7FFF)
    return table


_CRC_TABLE = _crc15_table()


def crc15(data: bytes, crc: int = 0) -> int:
    """CRC-15/CAN (poly 0x4599, init 0, no reflection, no final xor) of whole bytes, MSB first.

    `crc15(b"123456789") == 0x059E`, the catalogue's check value. The frame's CRC covers a bit
    string that is not a whole number of bytes; `frame_bits` pads it with leading zero bits,
    which leave a zero-initialised CRC unchanged.
    """
    table = _CRC_TABLE
    for byte in data:
        crc = ((crc << 8) & 0x7FFF) ^ table[((crc >> 7) ^ byte) & 0xFF]
    return crc


# Bit-stuffing state: the value of the current run and its length (1..4; at 5 a stuff bit is
# inserted at once and the run restarts at length 1 with the stuff bit's value), encoded as
# value * 4 + (length - 1). _STUFF[state * 256 + byte] = (stuff bits in those 8 bits) << 3 | new state.
def _stuff_step(state: int, bit: int) -> tuple[int, int]:
    value, length = state >> 2, (state & 3) + 1
    if bit == value:
        length += 1
        if length == 5:
            return 1, (value ^ 1) << 2  # the stuff bit starts a run of length 1
        return 0, (value << 2) | (length - 1)
    return 0, bit << 2


def _stuff_table() -> list[int]:
    table = []
    for state in range(8):
        for byte in range(256):
            s, n = state, 0
            for k in range(7, -1, -1):
                added, s = _stuff_step(s, (byte >> k) & 1)
                n += added
            table.append((n << 3) | s)
    return table


_STUFF = _stuff_table()


def _stuff_count(stream: int, nbits: int) -> int:
    """Stuff bits a transmitter inserts into the `nbits`-bit string `stream` (MSB first, SOF first)."""
    # Before SOF the idle bus is recessive: state "run of one 1" makes SOF (0) start a fresh run.
    state = (1 << 2) | 0
    stuffed = 0
    head = nbits & 7
    for k in range(nbits - 1, nbits - 1 - head, -1):
        added, state = _stuff_step(state, (stream >> k) & 1)
        stuffed += added
    table = _STUFF
    for shift in range(nbits - head - 8, -1, -8):
        got = table[(state << 8) | ((stream >> shift) & 0xFF)]
        stuffed += got >> 3
        state = got & 7
    return stuffed


@lru_cache(maxsize=1 << 16)
def _frame_bits(can_id: int, data: bytes, extended: bool) -> int:
    n = len(data)
    if n > 8:
        raise ValueError(f"a classic CAN frame carries at most 8 data bytes, not {n}")
    if extended:
        if not 0 <= can_id <= 0x1FFFFFFF:
            raise ValueError(f"extended CAN id {can_id:#x} is not in 0..0x1FFFFFFF")
        # SOF(0) base(11) SRR(1) IDE(1) ext(18) RTR(0) r1(0) r0(0) DLC(4): 39 bits
        head = ((can_id >> 18) << 27) | (0b11 << 25) | ((can_id & 0x3FFFF) << 7) | n
        head_bits = 39
    else:
        if not 0 <= can_id <= 0x7FF:
            raise ValueError(f"standard CAN id {can_id:#x} is not in 0..0x7FF")
        # SOF(0) ID(11) RTR(0) IDE(0) r0(0) DLC(4): 19 bits
        head = (can_id << 7) | n
        head_bits = 19
    body = (head << (8 * n)) | int.from_bytes(data, "big")
    body_bits = head_bits + 8 * n
    crc = crc15(body.to_bytes((body_bits + 7) >> 3, "big"))
    stuffed_bits = body_bits + 15
    return stuffed_bits + _stuff_count((body << 15) | crc, stuffed_bits) + _TAIL_BITS


def frame_bits(can_id: int, data: bytes, extended: bool = False) -> int:
    """Bits a classic CAN data frame occupies on the bus, from SOF through the 3-bit intermission.

    :param can_id: 11-bit id (0..0x7FF), or 29-bit (0..0x1FFFFFFF) when `extended`.
    :param data: 0..8 data bytes (bytes, bytearray, memoryview or a list of ints); DLC = len(data).
    :param extended: True for a 29-bit identifier (IDE = 1).
    :return: 47 + 8n + stuff bits for a standard frame, 67 + 8n + stuff bits for an extended one.
    :raises ValueError: an id out of range or more than 8 data bytes.

    Results are cached by (id, data, extended), so a run that repeats frames pays once per frame.
    """
    if type(data) is not bytes:
        data = bytes(data)
    return _frame_bits(can_id, data, extended)


def max_frame_bits(dlc: int, extended: bool = False) -> int:
    """The longest a frame with `dlc` data bytes can be: every possible stuff bit present."""
    if not 0 <= dlc <= 8:
        raise ValueError(f"a classic CAN DLC is 0..8, not {dlc}")
    stuffed = (54 if extended else 34) + 8 * dlc
    return stuffed + (stuffed - 1) // 4 + _TAIL_BITS


def bus_time_s(bits: int, bitrate: int = 1_000_000) -> float:
    """Seconds of bus time `bits` take at `bitrate` bit/s."""
    if bitrate <= 0:
        raise ValueError(f"bitrate must be positive, not {bitrate}")
    return bits / bitrate


class BusStats:
    """Frames and bits on one CAN bus over a run, per message name, for load and JSON summaries.

    :param namer: maps a CAN id to the message's name (e.g. from the DBC); called once per id.

    `add` takes the frame's data when it is known (exact bit count) or only its DLC (then the
    worst case, `max_frame_bits`, is counted and the frame is tallied in `estimated`). Per-tick
    peaks assume the frames of one tick are added together, as a lockstep plant does.
    """

    def __init__(self, namer: Callable[[int], str]) -> None:
        self.namer = namer
        #: Frames added.
        self.frames = 0
        #: Bits those frames occupy on the bus (stuff bits and intermission included).
        self.bits = 0
        #: Frames added by DLC only, counted at their worst-case length.
        self.estimated = 0
        #: The most bits added within one tick, and that tick (None before the first add).
        self.peak_tick_bits = 0
        self.peak_tick: int | None = None
        self.first_tick: int | None = None
        self.last_tick: int | None = None
        self._tick_bits = 0
        self._names: dict[tuple[int, bool], str] = {}
        #: name -> [frames, bits]
        self._per: dict[str, list[int]] = {}

    def add(self, can_id: int, dlc_or_data: Union[int, bytes, bytearray, memoryview], tick: int,
            extended: bool = False) -> int:
        """Count one frame sent at `tick`; returns its length in bits."""
        if isinstance(dlc_or_data, int):
            bits = max_frame_bits(dlc_or_data, extended)
            self.estimated += 1
        else:
            bits = frame_bits(can_id, dlc_or_data, extended)
        self.frames += 1
        self.bits += bits
        key = (can_id, extended)
        name = self._names.get(key)
        if name is None:
            name = self._names[key] = str(self.namer(can_id))
        per = self._per.get(name)
        if per is None:
            per = self._per[name] = [0, 0]
        per[0] += 1
        per[1] += bits
        if tick != self.last_tick:
            if self.first_tick is None:
                self.first_tick = tick
            self.last_tick = tick
            self._tick_bits = 0
        self._tick_bits += bits
        if self._tick_bits > self.peak_tick_bits:
            self.peak_tick_bits = self._tick_bits
            self.peak_tick = tick
        return bits

    def frames_per_s(self, sim_seconds: float) -> float:
        """Mean frame rate over `sim_seconds` of simulated time."""
        if sim_seconds <= 0:
            raise ValueError(f"sim_seconds must be positive, not {sim_seconds}")
        return self.frames / sim_seconds

    def load(self, *, sim_seconds: float, bitrate: int = 1_000_000) -> float:
        """Fraction of the bus's capacity used: bits / (bitrate * sim_seconds); above 1.0 cannot fit."""
        if sim_seconds <= 0:
            raise ValueError(f"sim_seconds must be positive, not {sim_seconds}")
        return bus_time_s(self.bits, bitrate) / sim_seconds

    def summary(self, sim_seconds: float | None = None, bitrate: int | None = 1_000_000) -> dict:
        """A JSON-ready dict: totals, mean bits per frame, per-message frames and bits, the per-tick
        peak, and (given `sim_seconds`) frames/s and load at `bitrate`. `bitrate=None`: the
        frames did not cross a CAN bus (a serial line), so only the frame counts are given."""
        if bitrate is None:
            out: dict = {"frames": self.frames, "estimated_frames": self.estimated,
                         "messages": {name: {"frames": f} for name, (f, _) in sorted(self._per.items())}}
            if sim_seconds is not None:
                out["sim_seconds"] = sim_seconds
                out["frames_per_s"] = self.frames_per_s(sim_seconds)
            return out
        out = {
            "frames": self.frames,
            "bits": self.bits,
            "mean_bits_per_frame": (self.bits / self.frames) if self.frames else 0.0,
            "estimated_frames": self.estimated,
            "peak_tick_bits": self.peak_tick_bits,
            "peak_tick": self.peak_tick,
            "messages": {name: {"frames": f, "bits": b} for name, (f, b) in sorted(self._per.items())},
        }
        if sim_seconds is not None:
            out["sim_seconds"] = sim_seconds
            out["bitrate"] = bitrate
            out["frames_per_s"] = self.frames_per_s(sim_seconds)
            out["load"] = self.load(sim_seconds=sim_seconds, bitrate=bitrate)
        return out
