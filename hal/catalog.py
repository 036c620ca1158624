"""The CAN message catalog's documentation: `LAYOUT` (every message and signal with its names,
units, comments and choices), `MESSAGE_NAMES`, `SIGNAL_NAMES`; and `codec_columns()`, the
columns of `LAYOUT` that hal.wire's codec reads, as the bytes literals hal.wire_rx holds.

The robot does not import this module: hal.wire's codec reads its own bytes tables (hal.wire_rx's `_MSG`,
`_SIG`, `_BY_FUNCTION`, `_BY_CMD`), which tests/test_wire.py checks against `codec_columns()`.
Held as tuples and strings in hal.wire, the catalog left 20.6 KB of a MicroPython board's heap in
use after import; hosts (tools.gen_dbc, simhost.reading_range, the tests) read it from here.

The messages, their ids and signals are described in hal.wire's docstring.

MicroPython-compatible (tests/mpy/test_wire_mpy.py derives hal.wire's tables from it there): imports
only hal.wire.
"""

from hal.wire import (
    CMD_ACK, CMD_BEGIN, CMD_DATA, CMD_UPLOAD, DRIVE, FLOOR, HEARTBEAT, KIND_CONFIG, KIND_STORE, MESSAGE_COUNT,
    MSG_DELIVER, MSG_FROM, MSG_RX, MSG_TX, NEIGHBORS, NMT, NMT_PRE_OPERATIONAL, NMT_RESET_COMM,
    NMT_RESET_NODE, NMT_START, NMT_STOP, NODE_MAX, POSE, STATUS_BOOT, STATUS_FAULT, STATUS_READY,
    STATUS_RUNNING, STATUS_STOPPED, SYNC, TRACK, TRACK_DELIVER, XFER_RX, XFER_TX,
)

_VARLEN = -2  # LAYOUT's cmd for a message of variable length 1..dlc (MSG_TX, MSG_RX, MSG_DELIVER, TRACK_DELIVER)

_NMT_CHOICES = ((NMT_START, "start"), (NMT_STOP, "stop"), (NMT_PRE_OPERATIONAL, "pre_operational"),
                (NMT_RESET_NODE, "reset_node"), (NMT_RESET_COMM, "reset_comm"))
_STATUS_CHOICES = ((STATUS_BOOT, "boot"), (STATUS_READY, "ready"), (STATUS_RUNNING, "running"),
                   (STATUS_FAULT, "fault"), (STATUS_STOPPED, "stopped"))
_KIND_CHOICES = ((KIND_CONFIG, "config"), (KIND_STORE, "store"))
_SEQ = (0, 1, 0, 0, 255, "seq", "", "tick & 255 of the SYNC this frame belongs to", ())
_KIND = (1, 1, 0, 1, 2, "kind", "", "what is transferred: 1 config (parameters), 2 store (Q-table)",
         _KIND_CHOICES)


def _u8(off, name, comment, lo=0, hi=255, unit="", choices=()):
    return (off, 1, 0, lo, hi, name, unit, comment, choices)


def _u16(off, name, comment, lo=0, hi=65535, unit=""):
    return (off, 2, 0, lo, hi, name, unit, comment, ())


def _d(k):
    return _u8(2 + k, "d" + str(k), "payload byte " + str(k) + " of this segment (0 past the end)")


def _m(k):
    return _u8(k, "d" + str(k), "message byte " + str(k) + " (present when the frame's length > " + str(k) + ")")


def _who(k):
    return _u8(1 + k, "who" + str(k), "message " + str(k) + " in rank order: sender radio id (bits 0..6) | its "
               "index in the sender's step (bit 7); present when the frame's length > " + str(1 + k))


#: The catalog, one entry per logical message (index = M_*):
#:   (base, dlc, cmd, sender, comment, signals)
#: base: the function code's id (node 0); XFER messages give XFER_RX (XFER_TX shares the layout).
#: cmd: the multiplexer value at byte 0 (-1: not multiplexed; -2: not multiplexed, length 1..dlc). sender: "PLANT" or "NODE" ("" for
#: XFER: both ways). Each signal, in value order:
#:   (offset, size, signed, lo, hi, name, unit, comment, choices)
#: bytes, little-endian; lo..hi the valid range; choices () or ((value, "name"), ...).
#: Signals are contiguous and in offset order; bytes after the last one, up to dlc, are zero.
#: The codec reads fields 0..4 of a signal; the rest is documentation that tools.gen_dbc writes.
LAYOUT = (
    (NMT, 2, -1, "PLANT", "Network management: a command for one node (1..127) or all (0).", (
        _u8(0, "command", "NMT command", choices=_NMT_CHOICES),
        _u8(1, "node", "target node id, 0 = all nodes", hi=NODE_MAX),
    )),
    (SYNC, 4, -1, "PLANT", "Lockstep tick: at node 0 the plant's, every node steps once and answers "
     "DRIVE(tick); at 0x080 + node id a robot body's own, its readings of tick are complete (lcn bridge).", (
        (0, 4, 0, 0, 4294967295, "tick", "tick", "plant tick the nodes step to", ()),
    )),
    (FLOOR, 8, -1, "PLANT", "Floor light under sensors A (centre), B (left), C (right), and sensor D.", (
        _SEQ,
        _u16(1, "floor_a", "sensor A, centre (1023 = field value 1.0)", hi=1023, unit="adc"),
        _u16(3, "floor_b", "sensor B, left, -45 deg", hi=1023, unit="adc"),
        _u16(5, "floor_c", "sensor C, right, +45 deg", hi=1023, unit="adc"),
        _u8(7, "obstacle", "contact bits: 1 left (-45 deg), 2 right (+45 deg)", hi=3, unit="bits"),
    )),
    (POSE, 7, -1, "PLANT", "Position sensor F: where the tracker sees the robot.", (
        _SEQ,
        _u16(1, "x", "x, origin top-left", unit="mm"),
        _u16(3, "y", "y, origin top-left, y down", unit="mm"),
        _u16(5, "heading", "heading, 0..6282", hi=6282, unit="mrad"),
    )),
    (TRACK, 5, -1, "PLANT", "Arena tracker: the robot's connected cluster.", (
        _SEQ,
        _u16(1, "cluster_size", "robots in my cluster, me included", lo=1, unit="robots"),
        _u16(3, "coverage", "cluster coverage union / best possible (1024 = 1.0)", hi=1024, unit="1/1024"),
    )),
    (NEIGHBORS, 7, -1, "PLANT",
     "Range sensor E: a tick's count distances, nearest first, two per frame (first = 0, 2, 4...).", (
         _SEQ,
         _u8(1, "count", "distances in this tick's set"),
         _u8(2, "first", "index of dist0 within the set"),
         _u16(3, "dist0", "distance number first (0 if unused)", unit="mm"),
         _u16(5, "dist1", "distance number first + 1 (0 if unused)", unit="mm"),
     )),
    (DRIVE, 8, -1, "NODE", "The node's answer to SYNC(tick): wheels, LED, controller state.", (
        (0, 2, 1, -32768, 32767, "v", "mm/s", "forward speed", ()),
        (2, 2, 1, -32768, 32767, "w", "mrad/s", "turn rate, positive = clockwise on screen", ()),
        _u8(4, "led", "LED palette index", hi=7),
        _u8(5, "state", "controller state"),
        _u16(6, "tick16", "tick & 0xFFFF of the SYNC answered"),
    )),
    (HEARTBEAT, 6, -1, "NODE", "Node status, sent on boot, on change and periodically.", (
        _u8(0, "status", "node state", hi=4, choices=_STATUS_CHOICES),
        _u8(1, "code", "last refusal or error code"),
        (2, 4, 0, 0, 4294967295, "tick", "tick", "last stepped tick", ()),
    )),
    (XFER_RX, 8, CMD_BEGIN, "", "Transfer start: kind, total length and CRC-32 of the payload.", (
        _KIND,
        _u16(2, "length", "payload bytes", unit="bytes"),
        _u16(4, "crc_lo", "CRC-32 (zlib) of the payload, low 16 bits"),
        _u16(6, "crc_hi", "CRC-32 (zlib) of the payload, high 16 bits"),
    )),
    (XFER_RX, 8, CMD_DATA, "", "Transfer segment: 6 payload bytes; the last segment pads with 0.", (
        _u8(1, "seq", "segment index & 255"),
        _d(0), _d(1), _d(2), _d(3), _d(4), _d(5),
    )),
    (XFER_RX, 8, CMD_UPLOAD, "", "Upload request: send me your store (bytes 2..7 zero).", (
        _KIND,
    )),
    (XFER_RX, 8, CMD_ACK, "", "Transfer answer: status and bytes received (bytes 5..7 zero).", (
        _KIND,
        _u8(2, "status", "0 ok, else a refusal code"),
        _u16(3, "length", "payload bytes received", unit="bytes"),
    )),
    (MSG_TX, 8, _VARLEN, "NODE", "A radio message sent by the node's step (1..8 bytes, the payload as is).", (
        _m(0), _m(1), _m(2), _m(3), _m(4), _m(5), _m(6), _m(7),
    )),
    (MSG_FROM, 3, -1, "PLANT", "Sender and distance of the MSG_RX that follows (same node).", (
        _u8(0, "sender", "the sender's radio id (its node id - 1)", hi=NODE_MAX - 1),
        _u16(1, "dist", "centre distance to the sender at the send tick", unit="mm"),
    )),
    (MSG_RX, 8, _VARLEN, "PLANT", "A radio message delivered to the node (1..8 bytes, as sent).", (
        _m(0), _m(1), _m(2), _m(3), _m(4), _m(5), _m(6), _m(7),
    )),
    (MSG_DELIVER, 8, _VARLEN, "PLANT",
     "Which MSG_TX frames of the last tick (heard off the bus) reach this node: 2..8 bytes.", (
         _u8(0, "mask", "bit r: a message from the sender at rank r of my NEIGHBORS set of the send tick",
             unit="bits"),
         _who(0), _who(1), _who(2), _who(3), _who(4), _who(5), _who(6),
     )),
    (TRACK_DELIVER, 8, _VARLEN, "PLANT",
     "TRACK and a MSG_DELIVER of 1..2 messages in one frame, in TRACK's place: 7..8 bytes.", (
         _SEQ,
         _u16(1, "cluster_size", "robots in my cluster, me included (TRACK's)", lo=1, unit="robots"),
         _u16(3, "coverage", "cluster coverage union / best possible, 1024 = 1.0 (TRACK's)", hi=1024,
              unit="1/1024"),
         _u8(5, "mask", "bit r: a message from the sender at rank r of my NEIGHBORS set of the send tick",
             unit="bits"),
         _u8(6, "who0", "message 0 in rank order: sender radio id (bits 0..6) | its index in the sender's "
             "step (bit 7)"),
         _u8(7, "who1", "message 1 in rank order, as who0; present when the frame's length is 8"),
     )),
)

#: Names of the logical messages (index = M_*).
MESSAGE_NAMES = ("NMT", "SYNC", "FLOOR", "POSE", "TRACK", "NEIGHBORS", "DRIVE", "HEARTBEAT",
                 "XFER_BEGIN", "XFER_DATA", "XFER_UPLOAD", "XFER_ACK", "MSG_TX", "MSG_FROM", "MSG_RX",
                 "MSG_DELIVER", "TRACK_DELIVER")
#: Each logical message's signal names, in value order.
SIGNAL_NAMES = tuple(tuple(s[5] for s in m[5]) for m in LAYOUT)


def codec_columns():
    """(_MSG, _SIG, _LO, _HI, _BY_FUNCTION, _BY_CMD): what hal.wire's codec reads of LAYOUT, as hal.wire
    holds it.

    _MSG, 5 bytes a message: function code (base >> 7), dlc, cmd + 2 (0: variable length,
    1: not multiplexed, 3..6: XFER cmd 1..4), index of its first signal, signal count.
    _SIG, 3 bytes a signal (every message's, in order): offset, size, signed (0 or 1).
    _LO, _HI: each signal's valid range (ints). _BY_FUNCTION: function code -> M_*,
    MESSAGE_COUNT (XFER: multiplexed on byte 0) or -4 (ERR_UNKNOWN); _BY_CMD: XFER cmd -> M_* or -4.
    """
    msg, sig, lo_all, hi_all = bytearray(), bytearray(), [], []
    by_function, by_cmd = [-4] * 16, [-4] * (CMD_ACK + 1)
    for k, (base, dlc, cmd, _sender, _comment, sigs) in enumerate(LAYOUT):
        msg += bytes((base >> 7, dlc, cmd + 2, len(lo_all), len(sigs)))
        for off, size, signed, lo, hi, *_doc in sigs:
            sig += bytes((off, size, signed))
            lo_all.append(lo)
            hi_all.append(hi)
        if cmd >= 0:
            by_cmd[cmd] = k
        else:
            by_function[base >> 7] = k
    by_function[XFER_TX >> 7] = by_function[XFER_RX >> 7] = MESSAGE_COUNT
    return bytes(msg), bytes(sig), tuple(lo_all), tuple(hi_all), tuple(by_function), tuple(by_cmd)


def render_codec():
    """hal.wire_rx's source lines for codec_columns() (paste them over wire_rx's when LAYOUT changes)."""
    msg, sig, lo, hi, by_function, by_cmd = codec_columns()
    out = []
    for name, data, width in (("_MSG", msg, 15), ("_SIG", sig, 21)):
        rows = [data[k:k + width] for k in range(0, len(data), width)]
        out.append(name + " = (")
        out += ['    b"' + "".join("\\x%02x" % b for b in row) + '"' for row in rows]
        out.append(")")
    for name, values, width in (("_LO", lo, 16), ("_HI", hi, 10)):
        rows = [values[k:k + width] for k in range(0, len(values), width)]
        out.append(name + " = (")
        out += ["    " + ", ".join(str(v) for v in row) + "," for row in rows]
        out.append(")")
    out.append("_BY_FUNCTION = " + repr(by_function))
    out.append("_BY_CMD = " + repr(by_cmd))
    return "\n".join(out)
