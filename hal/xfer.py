"""Segmented transfers over the wire (Q-tables, boot configuration), and the configuration blob.

A transfer carries one payload of up to 65,535 bytes in CAN-sized frames (hal.wire XFER_RX to a
node, XFER_TX from it): BEGIN (kind, length, CRC-32 as two 16-bit halves), then DATA segments of
6 bytes, seq = segment index & 255. The receiver checks the order of the segments and the CRC
of the whole; the answer is an XFER_ACK with a status (XFER_OK or the refusal code below).
Kinds: KIND_CONFIG (the `pack_config` blob that boots a node) and KIND_STORE (the node's
non-volatile store image, e.g. a Q-table blob; also what an XFER_UPLOAD asks a node to send).

Configuration blob, little-endian:

    offset  size  field
    0       4     magic b"LCNC"
    4       1     version (1)
    5       1     controller name length L (1..32)
    6       L     controller name, ASCII
    6+L     2     robot index (node id - 1)
    8+L     8     trial seed, 4 x 16 bits, low word first (hosts seed rand() from it; boards may not)
    16+L    2     forward speed limit, mm/s
    18+L    2     turn rate limit, mrad/s
    20+L    2     store length that follows as a KIND_STORE transfer (0: none; boot now)
    22+L    1     P, parameter count
    23+L    4*P   the parameters, int32, in firmware.params.Params.FIELDS order

MicroPython-compatible: imports only hal; the receiver and sender allocate nothing after
construction (the receiver's buffer has a fixed capacity).
"""

from hal import wire
from hal.compat import const, zeros
from hal.crc import crc32_write

KIND_CONFIG = wire.KIND_CONFIG
KIND_STORE = wire.KIND_STORE

XFER_OK = const(0)
XFER_TOO_BIG = const(1)
XFER_SEQUENCE = const(2)
XFER_CRC = const(3)
XFER_NOT_STARTED = const(4)
XFER_BAD_CONFIG = const(5)
XFER_WRONG_CONTROLLER = const(6)
XFER_BAD_STORE = const(7)
#: Names of the status codes, for messages (index = code).
XFER_STATUS_NAMES = (
    "ok",
    "payload larger than the node's buffer",
    "a segment was lost or out of order",
    "CRC-32 mismatch",
    "data without a BEGIN",
    "malformed configuration blob",
    "configuration for another controller",
    "store refused by the controller",
)

CONFIG_MAGIC = b"LCNC"
CONFIG_VERSION = const(1)
CONFIG_HEADER = const(23)  # bytes before the parameters, less the name
NAME_MAX = const(32)


class XferReceiver:
    """Reassembles one transfer at a time into a buffer of fixed capacity."""

    def __init__(self, capacity):
        self.buf = bytearray(capacity)
        self.crc = bytearray(4)
        self.active = 0
        self.kind = 0
        self.length = 0
        self.got = 0
        self.seq = 0
        self.crc_lo = 0
        self.crc_hi = 0
        self.status = XFER_OK
        self.done = 0  # the kind of the transfer that just completed (status tells how), else 0

    def begin(self, kind, length, crc_lo, crc_hi):
        """A BEGIN frame: start over. Returns XFER_OK or XFER_TOO_BIG (then done = kind)."""
        self.done = 0
        self.kind = kind
        self.length = length
        self.got = 0
        self.seq = 0
        self.crc_lo = crc_lo
        self.crc_hi = crc_hi
        if length > len(self.buf):
            self.active = 0
            self.status = XFER_TOO_BIG
            self.done = kind
            return XFER_TOO_BIG
        self.active = 1
        self.status = XFER_OK
        if length == 0:
            self._finish()
        return XFER_OK

    def data(self, values):
        """A DATA frame as decoded by hal.wire: values[0] = seq, values[1..6] = bytes.

        Returns 1 when this segment completed the transfer (see status and done), else 0.
        """
        self.done = 0
        if not self.active:
            self.status = XFER_NOT_STARTED
            return 0
        if values[0] != self.seq:
            self.active = 0
            self.status = XFER_SEQUENCE
            self.done = self.kind
            return 1
        self.seq = (self.seq + 1) & 255
        n = self.length - self.got
        if n > wire.XFER_SEGMENT:
            n = wire.XFER_SEGMENT
        buf = self.buf
        p = self.got
        for k in range(n):
            buf[p + k] = values[1 + k]
        self.got = p + n
        if self.got >= self.length:
            self._finish()
            return 1
        return 0

    def _finish(self):
        self.active = 0
        crc32_write(self.buf, self.length, self.crc, 0)
        crc = self.crc
        if crc[0] | (crc[1] << 8) != self.crc_lo or crc[2] | (crc[3] << 8) != self.crc_hi:
            self.status = XFER_CRC
        else:
            self.status = XFER_OK
        self.done = self.kind


class XferSender:
    """Turns one payload into BEGIN + DATA frames, one `next_frame` call per frame."""

    def __init__(self):
        self.values = [0] * 8
        self.crc = bytearray(4)
        self.src = None
        self.kind = 0
        self.length = 0
        self.sent = -1  # -1: BEGIN not sent yet; then bytes sent so far
        self.seq = 0

    def start(self, kind, src, length):
        """Send src[0:length] as a transfer of `kind`."""
        self.src = src
        self.kind = kind
        self.length = length
        self.sent = -1
        self.seq = 0
        crc32_write(src, length, self.crc, 0)

    def pending(self):
        """1 while frames remain."""
        return 1 if self.src is not None and self.sent < self.length else 0

    def next_frame(self, buf):
        """Encode the next frame into buf (8 bytes); return its length, or 0 when done."""
        if not self.pending():
            return 0
        v = self.values
        if self.sent < 0:
            c = self.crc
            v[0] = self.kind
            v[1] = self.length
            v[2] = c[0] | (c[1] << 8)
            v[3] = c[2] | (c[3] << 8)
            self.sent = 0
            if self.length == 0:
                self.src = None
            return wire.encode(wire.M_XFER_BEGIN, v, buf)
        n = self.length - self.sent
        if n > wire.XFER_SEGMENT:
            n = wire.XFER_SEGMENT
        v[0] = self.seq
        for k in range(wire.XFER_SEGMENT):
            v[1 + k] = self.src[self.sent + k] if k < n else 0
        self.seq = (self.seq + 1) & 255
        self.sent += n
        return wire.encode(wire.M_XFER_DATA, v, buf)


def config_size(name_len, count):
    """Bytes of a configuration blob for a name of name_len bytes and count parameters."""
    return CONFIG_HEADER + name_len + 4 * count


def pack_config(buf, name, index, seed_words, v_limit, w_limit, store_len, values):
    """Write a configuration blob into buf; return its length.

    :param name: controller name, bytes (1..32).
    :param seed_words: the trial seed as 4 16-bit words, low first.
    :param values: the parameters in Params.FIELDS order (ints that fit int32).
    """
    L = len(name)
    for k in range(4):
        buf[k] = CONFIG_MAGIC[k]
    buf[4] = CONFIG_VERSION
    buf[5] = L
    for k in range(L):
        buf[6 + k] = name[k]
    p = 6 + L
    p = _put16(buf, p, index)
    for k in range(4):
        p = _put16(buf, p, seed_words[k])
    p = _put16(buf, p, v_limit)
    p = _put16(buf, p, w_limit)
    p = _put16(buf, p, store_len)
    buf[p] = len(values)
    p += 1
    for k in range(len(values)):
        v = values[k]
        buf[p] = v & 0xFF
        buf[p + 1] = (v >> 8) & 0xFF
        buf[p + 2] = (v >> 16) & 0xFF
        buf[p + 3] = (v >> 24) & 0xFF
        p += 4
    return p


def _put16(buf, p, v):
    buf[p] = v & 0xFF
    buf[p + 1] = (v >> 8) & 0xFF
    return p + 2


def _get16(buf, p):
    return buf[p] | (buf[p + 1] << 8)


class Config:
    """A parsed configuration blob (see the module docstring)."""

    def __init__(self, max_params):
        self.name = bytearray(NAME_MAX)
        self.name_len = 0
        self.index = 0
        self.seed_words = zeros("H", 4)
        self.v_limit = 0
        self.w_limit = 0
        self.store_len = 0
        self.count = 0
        self.values = zeros("i", max_params)

    def parse(self, buf, n):
        """Parse buf[0:n]; XFER_OK or XFER_BAD_CONFIG."""
        if n < CONFIG_HEADER + 1:
            return XFER_BAD_CONFIG
        for k in range(4):
            if buf[k] != CONFIG_MAGIC[k]:
                return XFER_BAD_CONFIG
        L = buf[5]
        if buf[4] != CONFIG_VERSION or L < 1 or L > NAME_MAX or n < CONFIG_HEADER + L:
            return XFER_BAD_CONFIG
        p = 6 + L
        count = buf[p + 16]
        if count > len(self.values) or n != config_size(L, count):
            return XFER_BAD_CONFIG
        for k in range(L):
            self.name[k] = buf[6 + k]
        self.name_len = L
        self.index = _get16(buf, p)
        for k in range(4):
            self.seed_words[k] = _get16(buf, p + 2 + 2 * k)
        self.v_limit = _get16(buf, p + 10)
        self.w_limit = _get16(buf, p + 12)
        self.store_len = _get16(buf, p + 14)
        self.count = count
        q = p + 17
        for k in range(count):
            v = buf[q] | (buf[q + 1] << 8) | (buf[q + 2] << 16) | ((buf[q + 3] & 0x7F) << 24)
            if buf[q + 3] & 0x80:
                v -= 0x80000000
            self.values[k] = v
            q += 4
        return XFER_OK

    def name_is(self, name):
        """1 when the blob names controller `name` (bytes)."""
        if len(name) != self.name_len:
            return 0
        for k in range(self.name_len):
            if self.name[k] != name[k]:
                return 0
        return 1

    def apply_params(self, params, fields):
        """Set params' attributes named by `fields` (Params.FIELDS); 0 if the counts differ."""
        if len(fields) != self.count:
            return 0
        for k in range(self.count):
            setattr(params, fields[k], self.values[k])
        return 1
