"""Serial framing of the message catalog: one CAN-catalog message per COBS frame, 0x00-delimited.

A frame before stuffing is

    id_hi id_lo  payload (0..8 bytes)  crc_hi crc_lo

with the 11-bit CAN id big-endian in two bytes, the payload exactly as on CAN (hal.wire), and
CRC-16/CCITT-FALSE (hal.crc.crc16_ccitt) over id and payload, big-endian. It is COBS-encoded
(Consistent Overhead Byte Stuffing: no 0x00 inside) and ends with one 0x00. A frame is 4..12
bytes raw, at most 13 stuffed, `MAX_WIRE` = 14 on the line with its delimiter. A sender may put
an extra 0x00 before a frame (an empty frame is skipped): a receiver that joins mid-stream, or
sees garbage, loses at most the frame it was in.

`cobs_encode(src, n, dst)` / `cobs_decode(src, n, dst)` are plain COBS for any length (the
tests check them against the PyPI `cobs` package). `encode_frame(can_id, data, n, out)` writes one
frame, delimiter included, and returns its length. `FrameDecoder` is the streaming receiver:
`push(byte)` takes the line a byte at a time, whatever the chunking, unstuffing as it goes into a
fixed 12-byte buffer; `feed(buf, n, sink)` pushes a chunk and calls `sink(can_id, data, length)`
for every good frame. A frame with a bad CRC, a bad COBS code, too many bytes, an unknown id
(`hal.wire.classify`) or a payload length its message cannot have (`hal.wire.length_fits`: the
DLC; 1..8 for the radio's MSG_TX, MSG_RX and MSG_DELIVER, 7..8 for TRACK_DELIVER) is refused and counted in
`errors[-code]` (names in `ERROR_NAMES`); nothing is raised, and the decoder is back in step at
the next 0x00. It never holds more than one maximum frame. The receiver (`FrameDecoder`, the
codes and their names) is hal.framing_rx, re-exported here: a board that only receives loads that.

MicroPython-compatible: imports only hal.compat, hal.crc, hal.framing_rx and hal.wire_rx (hal.wire's
receiving half); integers only; neither encode_frame nor push nor feed allocates.
"""

from hal import wire_rx as wire
from hal.compat import const
from hal.crc import CRC16_NIBBLE, crc16_ccitt
from hal.framing_rx import (  # noqa: F401  (the receiving half, re-exported: see hal.framing_rx)
    ERR_COBS,
    ERR_CRC,
    ERR_OVERFLOW,
    MAX_RAW,
    FrameDecoder,
)
from hal.wire import ERROR_NAMES as _WIRE_ERROR_NAMES

#: Names of every code FrameDecoder counts (hal.wire's, then the framing's own), indexed by -code.
ERROR_NAMES = _WIRE_ERROR_NAMES + ("bad CRC", "bad COBS code", "frame too long")

_MAX_PAYLOAD = const(8)
MAX_WIRE = const(14)  # COBS adds one byte to <= 254 bytes, plus the delimiter

_ID_MAX = const(0x7FF)


def cobs_encode(src, n, dst):
    """COBS-encode src[0:n] into dst (>= n + n // 254 + 1 bytes); return the encoded length.
    No delimiter is written."""
    code_at = 0
    code = 1
    o = 1
    for i in range(n):
        b = src[i]
        if b == 0:
            dst[code_at] = code
            code_at = o
            o += 1
            code = 1
        else:
            dst[o] = b
            o += 1
            code += 1
            if code == 0xFF:  # a full block; the next one starts only if a byte is left
                dst[code_at] = code
                if i == n - 1:
                    return o
                code_at = o
                o += 1
                code = 1
    dst[code_at] = code
    return o


def cobs_decode(src, n, dst):
    """Decode the COBS bytes src[0:n] (no delimiter) into dst; return the decoded length, or
    ERR_COBS for a 0x00 inside or a code that runs past the end."""
    i = 0
    o = 0
    while i < n:
        code = src[i]
        if code == 0 or i + code > n:
            return ERR_COBS
        i += 1
        for _ in range(code - 1):
            b = src[i]
            if b == 0:
                return ERR_COBS
            dst[o] = b
            o += 1
            i += 1
        if code < 0xFF and i < n:
            dst[o] = 0
            o += 1
    return o


def _crc16_byte(crc, b):
    """The CRC-16/CCITT-FALSE register after one more byte b (hal.crc's step: here, the sender's
    only use, so that a board's receiver does not load it)."""
    crc = ((crc << 4) & 0xFFFF) ^ CRC16_NIBBLE[(crc >> 12) ^ (b >> 4)]
    return ((crc << 4) & 0xFFFF) ^ CRC16_NIBBLE[(crc >> 12) ^ (b & 0x0F)]


def encode_frame(can_id, data, n, out):
    """Write the frame of one message (id, data[0:n]) into out (>= MAX_WIRE bytes), delimiter
    included; return its length, or ERR_UNKNOWN for an id past 11 bits, ERR_LENGTH for n > 8."""
    if can_id < 0 or can_id > _ID_MAX:
        return wire.ERR_UNKNOWN
    if n < 0 or n > _MAX_PAYLOAD:
        return wire.ERR_LENGTH
    hi = can_id >> 8
    lo = can_id & 0xFF
    crc = crc16_ccitt(data, 0, n, _crc16_byte(_crc16_byte(0xFFFF, hi), lo))
    # Stuff on the fly: raw byte k is id_hi, id_lo, data[0..n-1], crc_hi, crc_lo. At most 12
    # bytes, so a block's code never reaches 0xFF.
    code_at = 0
    code = 1
    o = 1
    for k in range(n + 4):
        if k == 0:
            b = hi
        elif k == 1:
            b = lo
        elif k < n + 2:
            b = data[k - 2]
        elif k == n + 2:
            b = crc >> 8
        else:
            b = crc & 0xFF
        if b == 0:
            out[code_at] = code
            code_at = o
            code = 1
        else:
            out[o] = b
            code += 1
        o += 1
    out[code_at] = code
    out[o] = 0
    return o + 1
