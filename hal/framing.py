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
the next 0x00. It never holds more than one maximum frame.

MicroPython-compatible: imports only hal.compat, hal.crc and hal.wire_rx (hal.wire's receiving half); integers only; neither
encode_frame nor push nor feed allocates.
"""

from hal import wire_rx as wire
from hal.compat import const
from hal.crc import crc16_byte, crc16_ccitt

_MAX_PAYLOAD = const(8)
MAX_RAW = const(12)  # id (2) + payload (8) + CRC (2)
_MIN_RAW = const(4)  # id + CRC, no payload
MAX_WIRE = const(14)  # COBS adds one byte to <= 254 bytes, plus the delimiter

ERR_CRC = const(-5)
ERR_COBS = const(-6)
ERR_OVERFLOW = const(-7)
#: Names of the framing's results for log lines, indexed by -code (0 = ok); 1..4 are hal.wire's.
ERROR_NAMES = wire.ERROR_NAMES + ("bad CRC", "bad COBS code", "frame too long")
_ERROR_COUNT = const(8)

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


def encode_frame(can_id, data, n, out):
    """Write the frame of one message (id, data[0:n]) into out (>= MAX_WIRE bytes), delimiter
    included; return its length, or ERR_UNKNOWN for an id past 11 bits, ERR_LENGTH for n > 8."""
    if can_id < 0 or can_id > _ID_MAX:
        return wire.ERR_UNKNOWN
    if n < 0 or n > _MAX_PAYLOAD:
        return wire.ERR_LENGTH
    hi = can_id >> 8
    lo = can_id & 0xFF
    crc = crc16_ccitt(data, 0, n, crc16_byte(crc16_byte(0xFFFF, hi), lo))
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


class FrameDecoder:
    """Streaming receiver of frames; see the module docstring.

    After push() returns 1: `can_id`, `data[0:length]` and `message` (the M_* index) hold the
    frame until the next push. `frames` counts good frames, `errors[-code]` refused ones,
    `skipped` the bytes thrown away while out of step (after a refused frame, up to its 0x00).
    """

    def __init__(self):
        self._raw = bytearray(MAX_RAW)
        self.data = bytearray(_MAX_PAYLOAD)
        self.can_id = -1
        self.length = 0
        self.message = -1
        self.frames = 0
        self.skipped = 0
        self.errors = [0] * _ERROR_COUNT
        self.reset()

    def reset(self):
        """Forget a partial frame (a reopened port, a resync); the counters are kept."""
        self._n = 0  # raw bytes so far
        self._left = 0  # data bytes still due in the current COBS block
        self._code = 0  # the current block's code; 0: none yet in this frame
        self._bad = 0  # 0, or the error this frame already has (then skip to its 0x00)

    def push(self, b):
        """Take one byte: 1 when it completed a good frame, 0 when none, a negative code when
        it ended a refused one."""
        if b == 0:
            return self._end()
        if self._bad:
            self.skipped += 1
            return 0
        if self._left:
            self._left -= 1
            self._store(b)
            return 0
        # A code byte: the block before it (if any, and not a full 254-byte one) ends in a zero.
        if self._code and self._code != 0xFF:
            self._store(0)
        self._code = b
        self._left = b - 1
        return 0

    def _store(self, b):
        if self._bad:
            return
        if self._n >= MAX_RAW:
            self._bad = ERR_OVERFLOW
            return
        self._raw[self._n] = b
        self._n += 1

    def _end(self):
        n = self._n
        bad = self._bad
        if self._code == 0 and not bad:
            return 0  # an empty frame: a delimiter before a frame, or two in a row
        if not bad and self._left:
            bad = ERR_COBS  # the last code promised more bytes than came
        self.reset()
        if not bad and n < _MIN_RAW:
            bad = wire.ERR_LENGTH
        raw = self._raw
        if not bad and crc16_ccitt(raw, 0, n - 2) != (raw[n - 2] << 8 | raw[n - 1]):
            bad = ERR_CRC
        if not bad:
            can_id = raw[0] << 8 | raw[1]
            length = n - 4
            data = self.data
            for i in range(length):
                data[i] = raw[2 + i]
            m = wire.classify(can_id, data, length)
            if m < 0:
                bad = m
            elif not wire.length_fits(m, length):
                bad = wire.ERR_LENGTH
            else:
                self.can_id = can_id
                self.length = length
                self.message = m
                self.frames += 1
                return 1
        self.errors[-bad] += 1
        return bad

    def feed(self, buf, n, sink):
        """Push buf[0:n]; call sink(can_id, data, length) for each good frame; return how many."""
        good = 0
        for i in range(n):
            if self.push(buf[i]) == 1:
                good += 1
                sink(self.can_id, self.data, self.length)
        return good

    def refused(self):
        """Frames refused so far, every code together."""
        total = 0
        for c in self.errors:
            total += c
        return total
