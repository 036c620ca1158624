"""The CAN message catalog's ids and codes, and the integer codec that reads and writes its frames.

Ids are 11 bits, CANopen-like: ``can_id = base + node``, base = function code << 7, node 1..127
(0 for the broadcasts NMT and the plant's SYNC; a robot body's own SYNC carries its node id:
lcn bridge --robot-ids). Every signal is byte-aligned, little-endian (Intel), an
integer with scale 1 and offset 0; every message has a fixed DLC. The logical messages (`M_*`,
indices into hal.catalog.LAYOUT) and their signals, in value order (offset and size in bytes):

    M_NMT        NMT 0x000, dlc 2, plant -> all    command u8 @0 (1 start, 2 stop,
                                                   128 pre_operational, 129 reset_node,
                                                   130 reset_comm); node u8 @1 0..127 (0 = all)
    M_SYNC       SYNC 0x080, dlc 4, plant          tick u32 @0; at node 0 the plant's broadcast, at
                                                   0x080 + node a robot body's own (lcn bridge)
    M_FLOOR      FLOOR 0x180, dlc 8, plant         seq u8 @0 (tick & 255); floor_a, floor_b,
                                                   floor_c u16 @1, @3, @5 0..1023; obstacle u8 @7 0..3
    M_POSE       POSE 0x200, dlc 7, plant          seq u8 @0; x u16 @1 mm; y u16 @3 mm;
                                                   heading u16 @5 0..6282 mrad
    M_TRACK      TRACK 0x280, dlc 5, plant         seq u8 @0; cluster_size u16 @1 1..65535;
                                                   coverage u16 @3 0..1024 (1024 = 1.0)
    M_NEIGHBORS  NEIGHBORS 0x300, dlc 7, plant     seq u8 @0; count u8 @1; first u8 @2;
                                                   dist0 u16 @3 mm; dist1 u16 @5 mm
    M_DRIVE      DRIVE 0x380, dlc 8, node          v i16 @0 mm/s; w i16 @2 mrad/s; led u8 @4 0..7;
                                                   state u8 @5; tick16 u16 @6 (tick & 0xFFFF)
    M_HEARTBEAT  HEARTBEAT 0x700, dlc 6, node      status u8 @0 0..4 (0 boot, 1 ready, 2 running,
                                                   3 fault, 4 stopped); code u8 @1; tick u32 @2
    M_MSG_TX     MSG_TX 0x400, dlc 1..8, node      a radio message the node's step sent (hal.contract
                                                   send): d0..d(n-1) u8, the payload as is
    M_MSG_FROM   MSG_FROM 0x480, dlc 3, plant      header of the next MSG_RX for this node: sender u8
                                                   @0 0..126 (its radio_id, node id - 1); dist u16 @1 mm
    M_MSG_RX     MSG_RX 0x500, dlc 1..8, plant     a radio message delivered to this node: the payload
    M_MSG_DELIVER MSG_DELIVER 0x100, dlc 2..8,      which of the tick's MSG_TX frames (read off the bus
                 plant                             by the node itself) reach this node: mask u8 @0,
                                                   bit r = rank r of this node's NEIGHBORS set of the
                                                   send tick (the distance); who0..who6 u8 @1..@7, one
                                                   per message in rank order: sender radio id | index
                                                   of the message in its sender's step << 7
    M_TRACK_DELIVER TRACK_DELIVER 0x680, dlc 7..8,  TRACK and a MSG_DELIVER of 1..2 messages in one frame,
                 plant                             sent in TRACK's place: seq u8 @0; cluster_size u16 @1;
                                                   coverage u16 @3 (TRACK's); mask u8 @5; who0, who1 u8
                                                   @6, @7 (MSG_DELIVER's mask and who bytes)
    XFER_TX 0x580 (node -> host) and XFER_RX 0x600 (host -> node), dlc 8, multiplexed on byte 0
    `cmd`, which encode writes and decode checks (it is not among the values):
    M_XFER_BEGIN   cmd 1   kind u8 @1 1..2 (1 config, 2 store); length u16 @2 bytes;
                           crc_lo u16 @4; crc_hi u16 @6 (zlib's CRC-32 of the payload, in halves)
    M_XFER_DATA    cmd 2   seq u8 @1 (segment index & 255); d0..d5 u8 @2..@7 (the last pads with 0)
    M_XFER_UPLOAD  cmd 3   kind u8 @1 1..2; bytes 2..7 zero ("send me your store")
    M_XFER_ACK     cmd 4   kind u8 @1 1..2; status u8 @2 (0 ok, else a refusal code);
                           length u16 @3 bytes received; bytes 5..7 zero

MSG_TX and MSG_RX have a variable length (1..8, the message's): decode takes any n in 1..8 and
returns n values (the bytes); encode writes all 8 (send the first n). A delivered message is the
pair MSG_FROM, MSG_RX, back to back, before the SYNC of the tick it is delivered at, or (on a CAN
bus, where every node hears its peers' MSG_TX: hal.link) one `who` entry of a MSG_DELIVER; that
one is variable-length too (2..8: the mask and one who byte per message), decoded as its n bytes.
Its id is below FLOOR's so that a controller that reorders by priority cannot put the next tick's
NEIGHBORS before it (its ranks refer to the set of the send tick). A receiver of one or two
messages gets them named in TRACK_DELIVER instead (7..8 bytes: TRACK's 5, the mask and the who
bytes), in TRACK's place among the readings: one frame where TRACK + MSG_DELIVER were two, which
saves a frame's overhead (about 47 bits) per receiver and tick. TRACK itself stays fixed at 5
bytes, so ordinary runs' logs and the C codec (tools.export) never see a short frame. Its id sorts
after NEIGHBORS' (every code below it is taken; 0x780 is the one left): the plant sends it before NEIGHBORS(t) (a FIFO,
as it sends SYNC after the readings), and a node refuses it once NEIGHBORS(t) has begun.

A tick's NEIGHBORS set of `count` distances, nearest first, travels in `neighbor_frames(count)`
= max(1, (count + 1) // 2) frames with first = 0, 2, 4...; unused slots are 0.

The codec never raises on a bad frame and never allocates: the caller owns a bytearray(8) and a
list of >= 8 ints. `encode(msg, values, buf)` returns the DLC or ERR_RANGE/ERR_UNKNOWN (buf is
then untouched); `decode(msg, data, n, values)` returns the number of values or
ERR_LENGTH/ERR_RANGE/ERR_MUX (values then hold garbage); `classify(can_id, data, n)` says which
logical message a received frame is. `ERROR_NAMES[-code]` names a code for log lines.
Too short a `values` or `buf` is the caller's bug, not a bad frame: it raises IndexError.

Integer widths: a u32 is assembled as b0 | b1 << 8 | b2 << 16 | b3 << 24. On a 32-bit port
small ints have 31 bits, so a u32 value >= 2**30 (SYNC or HEARTBEAT tick, at 30 Hz after about
414 days) is a heap-allocated big int there: only such values make encode/decode allocate.

hal/lcn.dbc is generated from hal.catalog.LAYOUT (``python -m tools.gen_dbc``; ``--check`` in the tests),
with each per-node message at its base id (node 0). Decoders load it with
``cantools.database.load_file("hal/lcn.dbc", frame_id_mask=0x780)`` so any node's frame
decodes through ``db.get_message_by_frame_id(can_id)`` (cantools' ``decode_message(can_id, ...)``
does not apply the mask: give it ``can_id & 0x780``), and candump output through
``python -m cantools decode -m 0x780 hal/lcn.dbc``; ``python -m tools.gen_dbc --nodes N --out FILE``
writes a DBC with every node's ids spelled out (FLOOR_3 at 0x183...) for tools that cannot mask.

The codec reads constant tables (`_MSG`, `_SIG`, `_LO`, `_HI`): importing this module on a
MicroPython board leaves 4-7 KB of heap in use (the catalog as tuples of names and comments left
20.6 KB; lcn export's size report measures it); hosts read the names and comments from hal.catalog.
The receiving half (`classify`, `length_fits`, `min_length`, `decode`, `neighbor_frames`, the tables,
the messages a receiver dispatches on and the error codes) is hal.wire_rx, re-exported here: a board
that only receives (lcn export's main.py) imports that alone (2.9 KB), not the ids, the encoder and
the 40-odd catalog constants (each public name is RAM on a board).

MicroPython-compatible: imports only hal.compat and hal.wire_rx.
"""

from hal.compat import const
from hal.wire_rx import (  # noqa: F401  (the receiving half, re-exported: see hal.wire_rx)
    _BY_CMD,
    _BY_FUNCTION,
    _HI,
    _LO,
    _MSG,
    _SIG,
    ERR_LENGTH,
    ERR_MUX,
    ERR_RANGE,
    ERR_UNKNOWN,
    M_FLOOR,
    M_NEIGHBORS,
    M_NMT,
    M_POSE,
    M_SYNC,
    M_TRACK,
    M_TRACK_DELIVER,
    MESSAGE_COUNT,
    TRACK_DELIVER_MIN,
    _known,
    classify,
    decode,
    length_fits,
    min_length,
    neighbor_frames,
)

# -- ids ---------------------------------------------------------------------------------------

NMT = const(0x000)
SYNC = const(0x080)
FLOOR = const(0x180)
POSE = const(0x200)
TRACK = const(0x280)
NEIGHBORS = const(0x300)
DRIVE = const(0x380)
XFER_TX = const(0x580)  # node -> host
XFER_RX = const(0x600)  # host -> node
HEARTBEAT = const(0x700)
MSG_TX = const(0x400)  # node -> plant: a radio message sent
MSG_FROM = const(0x480)  # plant -> node: sender and distance of the MSG_RX that follows
MSG_RX = const(0x500)  # plant -> node: a radio message delivered
MSG_DELIVER = const(0x100)  # plant -> node: which peers' MSG_TX of the last tick reach the node
TRACK_DELIVER = const(0x680)  # plant -> node: TRACK and a MSG_DELIVER of 1..2 messages in one frame
NODE_MAX = const(127)
_FUNCTION_MASK = const(0x780)

# -- logical messages (indices into hal.catalog.LAYOUT) -------------------------------------------------

M_DRIVE = const(6)
M_HEARTBEAT = const(7)
M_XFER_BEGIN = const(8)
M_XFER_DATA = const(9)
M_XFER_UPLOAD = const(10)
M_XFER_ACK = const(11)
M_MSG_TX = const(12)
M_MSG_FROM = const(13)
M_MSG_RX = const(14)
M_MSG_DELIVER = const(15)
# M_NMT, M_SYNC, M_FLOOR, M_POSE, M_TRACK, M_NEIGHBORS (0..5), M_TRACK_DELIVER (16) and MESSAGE_COUNT
# (17) are hal.wire_rx's, imported above, as are the codes ERR_LENGTH, ERR_RANGE, ERR_MUX,
# ERR_UNKNOWN (-1..-4).

#: Names of the codec's results for log lines, indexed by -code (0 = ok). Here, not in hal.wire_rx:
#: a board's TrackLink counts refusals by code and logs no names (each string would be its RAM).
ERROR_NAMES = ("ok", "wrong length", "value out of range", "wrong multiplexer", "unknown id")

# -- codes ---------------------------------------------------------------------------------------

#: Payload bytes per M_XFER_DATA segment.
XFER_SEGMENT = const(6)

NMT_START = const(1)
NMT_STOP = const(2)
NMT_PRE_OPERATIONAL = const(128)
NMT_RESET_NODE = const(129)
NMT_RESET_COMM = const(130)

STATUS_BOOT = const(0)
STATUS_READY = const(1)
STATUS_RUNNING = const(2)
STATUS_FAULT = const(3)
STATUS_STOPPED = const(4)

KIND_CONFIG = const(1)
KIND_STORE = const(2)

CMD_BEGIN = const(1)
CMD_DATA = const(2)
CMD_UPLOAD = const(3)
CMD_ACK = const(4)
#: MSG_DELIVER: the who byte's message-index bit (the rest is the sender's radio id, 0..126); one
#: bit, since a step sends at most hal.contract.OUTBOX_SIZE = 2 messages.
WHO_INDEX = const(0x80)
#: MSG_DELIVER: who bytes in one frame, and ranks its mask can name.
DELIVER_MAX = const(7)
DELIVER_RANKS = const(8)
#: TRACK_DELIVER: who bytes in one frame (after TRACK's 5 bytes and the mask), and its shortest length.
TRACK_WHO = const(2)
#: TRACK_DELIVER: the mask's byte, after TRACK's 5 (the who bytes follow it).
TRACK_DELIVER_MASK = const(5)

# -- ids -----------------------------------------------------------------------------------------

def can_id(base, node):
    """The 11-bit id of function `base` (NMT, SYNC, FLOOR...) for `node` (1..127; 0 for NMT/SYNC)."""
    return base + node


def function_of(can_id):
    """The function code's base id (NMT, SYNC, FLOOR...) of an 11-bit id."""
    return can_id & _FUNCTION_MASK


def base_of(msg):
    """Base id of logical message `msg` (XFER ones: XFER_RX; a node sends them at XFER_TX)."""
    if not _known(msg):
        return ERR_UNKNOWN
    return _MSG[5 * msg] << 7


def dlc_of(msg):
    """Data length of logical message `msg`, or ERR_UNKNOWN."""
    if not _known(msg):
        return ERR_UNKNOWN
    return _MSG[5 * msg + 1]


def cmd_of(msg):
    """The XFER multiplexer value (byte 0) of logical message `msg`: CMD_* (>= 0); -1 for a message
    that is not multiplexed, -2 for one of variable length (MSG_TX...); ERR_UNKNOWN for a bad `msg`."""
    if not _known(msg):
        return ERR_UNKNOWN
    return _MSG[5 * msg + 2] - 2


# -- codec ---------------------------------------------------------------------------------------

def encode(msg, values, buf):
    """Write logical message `msg` with `values` (ints, in signal order) into buf[0:dlc].

    :param values: any indexable of Python ints (not bools, not floats), at least as many as the
        message's signals.
    :param buf: caller-owned bytearray of >= 8 bytes; bytes past dlc are left as they are.
    :return: the dlc (> 0); ERR_RANGE when a value is not an int or lies outside its range,
        ERR_UNKNOWN for a bad `msg` (buf untouched in both cases).
    """
    if not _known(msg):
        return ERR_UNKNOWN
    p = 5 * msg
    first = _MSG[p + 3]
    count = _MSG[p + 4]
    for i in range(count):
        v = values[i]
        if type(v) is not int or v < _LO[first + i] or v > _HI[first + i]:
            return ERR_RANGE
    cmd = _MSG[p + 2] - 2
    if cmd >= 0:
        buf[0] = cmd
    end = 0
    for i in range(count):
        j = 3 * (first + i)
        v = values[i]
        off = _SIG[j]
        end = off + _SIG[j + 1]
        for k in range(off, end):
            buf[k] = v & 0xFF
            v >>= 8
    dlc = _MSG[p + 1]
    for k in range(end, dlc):
        buf[k] = 0
    return dlc


