"""The receiving half of hal.wire's codec: which message a frame is, whether its length fits, its values.

`classify(can_id, data, n)`, `length_fits(msg, n)`, `min_length(msg)`, `decode(msg, data, n,
values)` and `neighbor_frames(count)` are hal.wire's (it re-exports them, with the tables they
read, the logical messages a receiver dispatches on and the error codes): the catalog, the ids
and the encoder are documented there. They live apart so that a board that only receives the
tracker's frames (lcn export's main.py: hal.framing, hal.tracklink) loads this module alone: on
MicroPython every public module constant is a name in RAM and a dict entry (hal.wire's 61 took
1.9 KB of heap), so what only this module reads is `_`-prefixed const() (compile-time, free).

MicroPython-compatible: imports only hal.compat.
"""

from hal.compat import const

# -- logical messages a receiver dispatches on (hal.wire has them all) ---------------------------

M_NMT = const(0)
M_SYNC = const(1)
M_FLOOR = const(2)
M_POSE = const(3)
M_TRACK = const(4)
M_NEIGHBORS = const(5)
M_TRACK_DELIVER = const(16)
MESSAGE_COUNT = const(17)
#: TRACK_DELIVER's shortest length (TRACK's 5 bytes, the mask, one who byte).
TRACK_DELIVER_MIN = const(7)

# -- codes ---------------------------------------------------------------------------------------

ERR_LENGTH = const(-1)
ERR_RANGE = const(-2)
ERR_MUX = const(-3)
ERR_UNKNOWN = const(-4)
# Their names for log lines are hal.wire's ERROR_NAMES (host-side: a board logs no names).

_NODE_MASK = const(0x7F)
_ID_MAX = const(0x7FF)
_VARLEN = const(-2)  # hal.catalog.LAYOUT's cmd for a message of variable length 1..dlc (MSG_TX, MSG_RX, MSG_DELIVER)

# -- the codec's tables ------------------------------------------------------------------------

# The catalog's codec columns, as bytes literals and tuples of ints (constants in the .mpy: one
# object each on a MicroPython heap, in flash when frozen), where the catalog as tuples of names and
# comments left 20.6 KB in use after import. The catalog itself (names, units, comments, choices:
# what tools.gen_dbc writes to hal/lcn.dbc) is hal.catalog.LAYOUT, and hal.catalog.codec_columns()
# derives these from it (tests/test_wire.py checks they agree; hal.catalog.render_codec() writes
# these lines).
# _MSG, 5 bytes a message (index M_*): function code (base >> 7), dlc, cmd + 2 (0: variable length
# 1..dlc, 1: not multiplexed, 3..6: XFER cmd 1..4), its first signal's index, signal count.
# _SIG, 3 bytes a signal (every message's, in value order): offset, size (bytes, little-endian),
# signed; _LO, _HI: its valid range (the tuples keep encode as fast on a host as the catalog did).
# _BY_FUNCTION: function code (id >> 7) -> M_*, _XFER (multiplexed on byte 0: see _BY_CMD) or
# ERR_UNKNOWN; _BY_CMD: XFER cmd -> M_* or ERR_UNKNOWN.
_MSG = (
    b"\x00\x02\x01\x00\x02\x01\x04\x01\x02\x01\x03\x08\x01\x03\x05"
    b"\x04\x07\x01\x08\x04\x05\x05\x01\x0c\x03\x06\x07\x01\x0f\x05"
    b"\x07\x08\x01\x14\x05\x0e\x06\x01\x19\x03\x0c\x08\x03\x1c\x04"
    b"\x0c\x08\x04\x20\x07\x0c\x08\x05\x27\x01\x0c\x08\x06\x28\x03"
    b"\x08\x08\x00\x2b\x08\x09\x03\x01\x33\x02\x0a\x08\x00\x35\x08"
    b"\x02\x08\x00\x3d\x08\x0d\x08\x00\x45\x06"
)
_SIG = (
    b"\x00\x01\x00\x01\x01\x00\x00\x04\x00\x00\x01\x00\x01\x02\x00\x03\x02\x00\x05\x02\x00"
    b"\x07\x01\x00\x00\x01\x00\x01\x02\x00\x03\x02\x00\x05\x02\x00\x00\x01\x00\x01\x02\x00"
    b"\x03\x02\x00\x00\x01\x00\x01\x01\x00\x02\x01\x00\x03\x02\x00\x05\x02\x00\x00\x02\x01"
    b"\x02\x02\x01\x04\x01\x00\x05\x01\x00\x06\x02\x00\x00\x01\x00\x01\x01\x00\x02\x04\x00"
    b"\x01\x01\x00\x02\x02\x00\x04\x02\x00\x06\x02\x00\x01\x01\x00\x02\x01\x00\x03\x01\x00"
    b"\x04\x01\x00\x05\x01\x00\x06\x01\x00\x07\x01\x00\x01\x01\x00\x01\x01\x00\x02\x01\x00"
    b"\x03\x02\x00\x00\x01\x00\x01\x01\x00\x02\x01\x00\x03\x01\x00\x04\x01\x00\x05\x01\x00"
    b"\x06\x01\x00\x07\x01\x00\x00\x01\x00\x01\x02\x00\x00\x01\x00\x01\x01\x00\x02\x01\x00"
    b"\x03\x01\x00\x04\x01\x00\x05\x01\x00\x06\x01\x00\x07\x01\x00\x00\x01\x00\x01\x01\x00"
    b"\x02\x01\x00\x03\x01\x00\x04\x01\x00\x05\x01\x00\x06\x01\x00\x07\x01\x00\x00\x01\x00"
    b"\x01\x02\x00\x03\x02\x00\x05\x01\x00\x06\x01\x00\x07\x01\x00"
)
_LO = (
    0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0,
    0, 0, 0, 0, -32768, -32768, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0,
    0, 0, 0, 0, 0, 0, 0, 1, 1, 0, 0, 0, 0, 0, 0, 0,
    0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
    0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0,
)
_HI = (
    255, 127, 4294967295, 255, 1023, 1023, 1023, 3, 255, 65535,
    65535, 6282, 255, 65535, 1024, 255, 255, 255, 65535, 65535,
    32767, 32767, 7, 255, 65535, 4, 255, 4294967295, 2, 65535,
    65535, 65535, 255, 255, 255, 255, 255, 255, 255, 2,
    2, 255, 65535, 255, 255, 255, 255, 255, 255, 255,
    255, 126, 65535, 255, 255, 255, 255, 255, 255, 255,
    255, 255, 255, 255, 255, 255, 255, 255, 255, 255,
    65535, 1024, 255, 255, 255,
)
_BY_FUNCTION = (0, 1, 15, 2, 3, 4, 5, 6, 12, 13, 14, 17, 17, 16, 7, -4)
_BY_CMD = (-4, 8, 9, 10, 11)
_XFER = const(17)  # _BY_FUNCTION marker (MESSAGE_COUNT): multiplexed on byte 0, see _BY_CMD


def _known(msg):
    return type(msg) is int and 0 <= msg < MESSAGE_COUNT



def min_length(msg):
    """Shortest frame of logical message `msg`: its DLC, 1 for MSG_TX, MSG_RX and MSG_DELIVER,
    TRACK_DELIVER_MIN for TRACK_DELIVER (TRACK's 5 bytes, the mask, one who byte); ERR_UNKNOWN."""
    if not _known(msg):
        return ERR_UNKNOWN
    if _MSG[5 * msg + 2]:
        return _MSG[5 * msg + 1]
    return TRACK_DELIVER_MIN if msg == M_TRACK_DELIVER else 1


def length_fits(msg, n):
    """1 when a frame of logical message `msg` may have n data bytes: its DLC, or min_length..8 for
    the variable-length MSG_TX, MSG_RX, MSG_DELIVER and TRACK_DELIVER; 0 otherwise (and for a bad `msg`)."""
    if not _known(msg):
        return 0
    if _MSG[5 * msg + 2] == 0:
        return 1 if min_length(msg) <= n <= _MSG[5 * msg + 1] else 0
    return 1 if n == _MSG[5 * msg + 1] else 0


def neighbor_frames(count):
    """NEIGHBORS frames that carry a set of `count` distances: max(1, (count + 1) // 2)."""
    n = (count + 1) // 2
    return n if n > 1 else 1



# -- decoding ------------------------------------------------------------------------------------

def decode(msg, data, n, values):
    """Read logical message `msg` from data[0:n] into values[0:count].

    :param data: bytes, bytearray or memoryview holding the frame's data.
    :param values: caller-owned list of >= 8 entries.
    :return: the number of values written (>= 0; MSG_TX, MSG_RX, MSG_DELIVER: n; TRACK_DELIVER: n - 2);
        ERR_LENGTH when n is not the dlc (MSG_TX, MSG_RX, MSG_DELIVER: not 1..8; TRACK_DELIVER: not
        7..8), ERR_MUX when
        byte 0 is not the message's XFER cmd, ERR_RANGE when a field lies outside its range or a
        padding byte is not zero, ERR_UNKNOWN for a bad `msg`. After an error `values` is garbage.
    """
    if not _known(msg):
        return ERR_UNKNOWN
    p = 5 * msg
    dlc = _MSG[p + 1]
    cmd = _MSG[p + 2] - 2
    if cmd == _VARLEN and (TRACK_DELIVER_MIN if msg == M_TRACK_DELIVER else 1) <= n <= dlc:
        dlc = n  # the message's own length: the signals that fit in n bytes
    elif n != dlc:
        return ERR_LENGTH
    if cmd >= 0 and data[0] != cmd:
        return ERR_MUX
    first = _MSG[p + 3]
    count = _MSG[p + 4]
    end = 0
    for i in range(count):
        j = 3 * (first + i)
        off = _SIG[j]
        size = _SIG[j + 1]
        if off + size > dlc:
            return i  # a variable-length message ends here
        v = 0
        for k in range(size):
            v |= data[off + k] << (k << 3)
        if _SIG[j + 2] and v >= 1 << ((size << 3) - 1):
            v -= 1 << (size << 3)
        if v < _LO[first + i] or v > _HI[first + i]:
            return ERR_RANGE
        values[i] = v
        end = off + size
    for k in range(end, dlc):
        if data[k]:
            return ERR_RANGE
    return count


def classify(can_id, data, n):
    """Which logical message (M_*) a received frame is, from its id and (XFER) byte 0.

    :return: an M_* index; ERR_UNKNOWN for an id outside 11 bits, a function code not in the
        catalog, a per-node message from node 0, NMT with a node id, or an XFER cmd
        that does not exist; ERR_LENGTH for an XFER frame with n < 1. The length of the
        other messages is decode's to check.
    """
    if type(can_id) is not int or can_id < 0 or can_id > _ID_MAX:
        return ERR_UNKNOWN
    m = _BY_FUNCTION[can_id >> 7]
    node = can_id & _NODE_MASK
    if m == ERR_UNKNOWN:
        return ERR_UNKNOWN
    if m == M_SYNC:  # the plant's at node 0, a robot body's own at its node id (lcn bridge)
        return m
    if m == M_NMT:  # the broadcast: node 0 only
        return m if node == 0 else ERR_UNKNOWN
    if node == 0:
        return ERR_UNKNOWN
    if m != _XFER:
        return m
    if n < 1:
        return ERR_LENGTH
    cmd = data[0]
    if cmd >= len(_BY_CMD):
        return ERR_UNKNOWN
    return _BY_CMD[cmd]
