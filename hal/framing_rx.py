"""The receiving half of hal.framing: `FrameDecoder`, the streaming receiver of COBS frames.

The frame format, the decoder's checks and its counters are hal.framing's (it re-exports this
module's names). Apart so that a board that only receives (lcn export's main.py: the tracker's
frames over the UART) does not load the sender's code (`encode_frame`, `cobs_encode`): on
MicroPython a module loaded from the file system keeps its bytecode on the heap (~700 B here).

MicroPython-compatible: imports only hal.compat, hal.crc and hal.wire_rx; integers only; neither
push nor feed allocates.
"""

from hal import wire_rx as wire
from hal.compat import const
from hal.crc import crc16_ccitt

_MAX_PAYLOAD = const(8)
MAX_RAW = const(12)  # id (2) + payload (8) + CRC (2)
_MIN_RAW = const(4)  # id + CRC, no payload

ERR_CRC = const(-5)
ERR_COBS = const(-6)
ERR_OVERFLOW = const(-7)
# Codes 0..7 (0 = ok, 1..4 hal.wire_rx's); hal.framing's ERROR_NAMES names them for log lines.
_ERROR_COUNT = const(8)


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
        if b == 0:  # the frame's end (inline: a method's name is heap on a board)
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
