"""The CAN catalog: hal.wire's integer codec against cantools and the committed hal/lcn.dbc.

Every logical message round-trips 300 seeded random value sets plus its edges through both
codecs, byte for byte; out-of-range values are refused by both; malformed frames get the
documented error codes; classify() names every valid frame and refuses the rest; the DBC
decodes any node's frame under the 0x780 mask, and the expanded `--nodes` DBC without one.
"""

from __future__ import annotations

import random
import subprocess
import sys

import cantools
import pytest
from cantools.database.errors import EncodeError

from hal import catalog, wire
from hal.wire import (
    ERR_LENGTH, ERR_MUX, ERR_RANGE, ERR_UNKNOWN, M_DRIVE, M_FLOOR, M_HEARTBEAT, M_NEIGHBORS, M_NMT, M_POSE,
    M_SYNC, M_TRACK, M_XFER_ACK, M_XFER_BEGIN, M_XFER_DATA, M_XFER_UPLOAD,
)
from tools import gen_dbc
from tools.gen_dbc import FRAME_ID_MASK, OUTPUT, dbc_message_names, dbc_signal_name, to_dbc_dict

MESSAGES = list(range(wire.MESSAGE_COUNT))
RANDOM_SETS = 300


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_file(str(OUTPUT))


def signals(msg):
    return catalog.LAYOUT[msg][5]


def value_sets(msg, n=RANDOM_SETS, seed=None):
    """All-min, all-max, then n seeded random in-range value sets for logical message msg."""
    rng = random.Random(1000 + msg if seed is None else seed)
    sigs = signals(msg)
    yield [s[3] for s in sigs]
    yield [s[4] for s in sigs]
    for _ in range(n):
        yield [rng.randint(s[3], s[4]) for s in sigs]


def frame_ids(msg, node=1):
    """The (DBC name, can id) pairs a logical message travels under for `node`."""
    if catalog.LAYOUT[msg][2] >= 0:
        return [("XFER_TX", wire.can_id(wire.XFER_TX, node)), ("XFER_RX", wire.can_id(wire.XFER_RX, node))]
    node = 0 if msg in (M_NMT, M_SYNC) else node
    return [(catalog.MESSAGE_NAMES[msg], wire.can_id(wire.base_of(msg), node))]


# -- the DBC file ------------------------------------------------------------------------------

def test_committed_dbc_is_current():
    assert gen_dbc.stale() == ""
    assert gen_dbc.main(["--check"]) == 0


def test_check_notices_a_stale_dbc(tmp_path, capsys):
    path = tmp_path / "lcn.dbc"
    text = gen_dbc.dbc_text()
    path.write_text(text)
    assert gen_dbc.stale(path) == ""
    assert "[0|1023]" in text
    path.write_text(text.replace("[0|1023]", "[0|1022]", 1))
    assert "1022" in gen_dbc.stale(path)
    assert gen_dbc.main(["--check", "--out", str(path)]) == 1
    assert "stale" in capsys.readouterr().err
    path.write_text(text.replace("BO_ 640 TRACK: 5", "BO_ 640 TRACK: 6"))
    assert gen_dbc.stale(path)
    assert "missing" in gen_dbc.stale(tmp_path / "none.dbc")
    path.write_text("BO_ nonsense")
    assert "does not load" in gen_dbc.stale(path)


def test_dbc_has_the_catalog_names_senders_and_choices(db):
    assert {n.name for n in db.nodes} == {"PLANT", "NODE"}
    assert "frame_id_mask=0x780" in db.buses[0].comment
    want = {"NMT": (0x000, 2), "SYNC": (0x080, 4), "FLOOR": (0x180, 8), "POSE": (0x200, 7), "TRACK": (0x280, 5),
            "NEIGHBORS": (0x300, 7), "DRIVE": (0x380, 8), "XFER_TX": (0x580, 8), "XFER_RX": (0x600, 8),
            "HEARTBEAT": (0x700, 6), "MSG_TX": (0x400, 8), "MSG_FROM": (0x480, 3), "MSG_RX": (0x500, 8),
            "MSG_DELIVER": (0x100, 8), "TRACK_DELIVER": (0x680, 8)}
    assert {m.name: (m.frame_id, m.length) for m in db.messages} == want
    assert db.get_message_by_name("MSG_TX").senders == ["NODE"]
    assert db.get_message_by_name("MSG_RX").senders == ["PLANT"]
    assert db.get_message_by_name("MSG_DELIVER").senders == ["PLANT"]
    assert db.get_message_by_name("TRACK_DELIVER").senders == ["PLANT"]
    assert db.get_message_by_name("DRIVE").senders == ["NODE"]
    assert db.get_message_by_name("XFER_TX").senders == ["NODE"]
    assert db.get_message_by_name("XFER_RX").senders == ["PLANT"]
    assert db.get_message_by_name("FLOOR").senders == ["PLANT"]
    nmt = db.get_message_by_name("NMT").get_signal_by_name("command")
    assert {int(k): str(v) for k, v in nmt.choices.items()} == {
        1: "start", 2: "stop", 128: "pre_operational", 129: "reset_node", 130: "reset_comm"}
    status = db.get_message_by_name("HEARTBEAT").get_signal_by_name("status")
    assert [str(status.choices[k]) for k in range(5)] == ["boot", "ready", "running", "fault", "stopped"]
    for name in ("XFER_TX", "XFER_RX"):
        m = db.get_message_by_name(name)
        cmd = m.get_signal_by_name("cmd")
        assert cmd.is_multiplexer and {int(k): str(v) for k, v in cmd.choices.items()} == {
            1: "begin", 2: "data", 3: "upload", 4: "ack"}
        for sig in ("begin_kind", "upload_kind", "ack_kind"):
            assert {int(k): str(v) for k, v in m.get_signal_by_name(sig).choices.items()} == {1: "config", 2: "store"}
    assert db.get_message_by_name("POSE").get_signal_by_name("heading").unit == "mrad"


# -- the layout table --------------------------------------------------------------------------

def test_layout_table_is_consistent():
    assert len(catalog.LAYOUT) == len(catalog.MESSAGE_NAMES) == len(catalog.SIGNAL_NAMES) == wire.MESSAGE_COUNT
    assert catalog.MESSAGE_NAMES == ("NMT", "SYNC", "FLOOR", "POSE", "TRACK", "NEIGHBORS", "DRIVE", "HEARTBEAT",
                                  "XFER_BEGIN", "XFER_DATA", "XFER_UPLOAD", "XFER_ACK", "MSG_TX", "MSG_FROM", "MSG_RX",
                                  "MSG_DELIVER", "TRACK_DELIVER")
    for msg, (base, dlc, cmd, _sender, comment, sigs) in enumerate(catalog.LAYOUT):
        assert 0 <= base <= 0x7FF and base & 0x7F == 0 and 1 <= dlc <= 8 and comment
        pos = 1 if cmd >= 0 else 0  # cmd occupies byte 0
        for off, size, signed, lo, hi, name, _unit, _comment, _choices in sigs:
            assert off == pos, (catalog.MESSAGE_NAMES[msg], name)
            assert size in (1, 2, 4)
            bits = 8 * size
            lo_ok, hi_ok = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
            assert lo_ok <= lo <= hi <= hi_ok, name
            pos = off + size
        assert pos <= dlc
        assert catalog.SIGNAL_NAMES[msg] == tuple(s[5] for s in sigs)
    assert catalog.SIGNAL_NAMES[M_XFER_DATA] == ("seq", "d0", "d1", "d2", "d3", "d4", "d5")
    assert catalog.SIGNAL_NAMES[M_DRIVE] == ("v", "w", "led", "state", "tick16")


def test_codec_tables_are_the_catalogs_columns():
    # wire's codec reads bytes tables (small on a MicroPython heap); they must say what the catalog says.
    assert (wire._MSG, wire._SIG, wire._LO, wire._HI, wire._BY_FUNCTION, wire._BY_CMD) == catalog.codec_columns(), (
        "hal/wire_rx.py's codec tables differ from hal.catalog.LAYOUT: paste hal.catalog.render_codec()'s lines over them")
    for m, (base, dlc, cmd, *_rest) in enumerate(catalog.LAYOUT):
        assert (wire.base_of(m), wire.dlc_of(m), wire.cmd_of(m)) == (base, dlc, cmd)
    assert wire.cmd_of(wire.MESSAGE_COUNT) == ERR_UNKNOWN


def test_ids_and_helpers():
    assert wire.can_id(wire.FLOOR, 37) == 0x1A5
    assert wire.function_of(0x1A5) == wire.FLOOR
    assert wire.function_of(wire.can_id(wire.HEARTBEAT, wire.NODE_MAX)) == wire.HEARTBEAT
    assert [wire.base_of(m) for m in MESSAGES] == [0x000, 0x080, 0x180, 0x200, 0x280, 0x300, 0x380, 0x700,
                                                    0x600, 0x600, 0x600, 0x600, 0x400, 0x480, 0x500, 0x100, 0x680]
    assert [wire.dlc_of(m) for m in MESSAGES] == [2, 4, 8, 7, 5, 7, 8, 6, 8, 8, 8, 8, 8, 3, 8, 8, 8]
    assert wire.base_of(wire.MESSAGE_COUNT) == wire.dlc_of(-1) == wire.base_of("FLOOR") == ERR_UNKNOWN
    assert [wire.neighbor_frames(c) for c in (0, 1, 2, 3, 4, 5, 255)] == [1, 1, 1, 2, 2, 3, 128]
    assert wire.ERROR_NAMES[-ERR_LENGTH] == "wrong length" and wire.ERROR_NAMES[-ERR_RANGE] == "value out of range"
    assert wire.ERROR_NAMES[-ERR_MUX] == "wrong multiplexer" and wire.ERROR_NAMES[-ERR_UNKNOWN] == "unknown id"
    assert wire.ERROR_NAMES[0] == "ok" and wire.XFER_SEGMENT == 6


# -- encode/decode against cantools ------------------------------------------------------------

@pytest.mark.parametrize("msg", MESSAGES, ids=catalog.MESSAGE_NAMES)
def test_round_trip_equals_cantools(msg, db):
    dlc = wire.dlc_of(msg)
    buf = bytearray(8)
    out = [None] * 8
    count = 0
    for values in value_sets(msg):
        buf[:] = b"\xa5" * 8
        assert wire.encode(msg, values, buf) == dlc
        assert buf[dlc:] == b"\xa5" * (8 - dlc), "encode wrote past the dlc"
        data = bytes(buf[:dlc])
        ref = to_dbc_dict(msg, values)
        for name, fid in frame_ids(msg, node=1 + count % wire.NODE_MAX):
            assert db.encode_message(name, ref) == data, (name, values)
            assert db.decode_message(name, data, decode_choices=False) == ref
        assert wire.decode(msg, data, dlc, out) == len(values)
        assert out[:len(values)] == values
        count += 1
    assert count == RANDOM_SETS + 2


def test_known_bytes():
    buf = bytearray(8)
    assert wire.encode(M_DRIVE, [-1, -32768, 7, 2, 0xBEEF], buf) == 8
    assert bytes(buf) == bytes([0xFF, 0xFF, 0x00, 0x80, 7, 2, 0xEF, 0xBE])
    assert wire.encode(M_SYNC, [0x12345678], buf) == 4 and bytes(buf[:4]) == bytes([0x78, 0x56, 0x34, 0x12])
    assert wire.encode(M_XFER_UPLOAD, [2], buf) == 8 and bytes(buf) == bytes([3, 2, 0, 0, 0, 0, 0, 0])
    assert wire.encode(M_XFER_ACK, [1, 7, 300], buf) == 8 and bytes(buf) == bytes([4, 1, 7, 44, 1, 0, 0, 0])
    out = [0] * 8
    assert wire.decode(M_HEARTBEAT, bytes([2, 9, 0xFF, 0xFF, 0xFF, 0xFF]), 6, out) == 3
    assert out[:3] == [2, 9, 0xFFFFFFFF]


@pytest.mark.parametrize("msg", MESSAGES, ids=catalog.MESSAGE_NAMES)
def test_out_of_range_values_are_refused_by_both(msg, db):
    buf = bytearray(b"\x5a" * 8)
    sigs = signals(msg)
    name = dbc_message_names(msg)[0]
    for i, s in enumerate(sigs):
        for bad in (s[3] - 1, s[4] + 1):
            values = [x[3] for x in sigs]
            values[i] = bad
            assert wire.encode(msg, values, buf) == ERR_RANGE, (catalog.MESSAGE_NAMES[msg], s[5], bad)
            assert buf == b"\x5a" * 8, "a refused encode must leave buf untouched"
            with pytest.raises(EncodeError):
                db.encode_message(name, to_dbc_dict(msg, values))
        for bad in (float(s[3]), str(s[3]), None, True):
            values = [x[3] for x in sigs]
            values[i] = bad
            assert wire.encode(msg, values, buf) == ERR_RANGE
    assert buf == b"\x5a" * 8


def test_encode_refuses_unknown_messages():
    buf = bytearray(8)
    assert wire.encode(-1, [0], buf) == ERR_UNKNOWN
    assert wire.encode(wire.MESSAGE_COUNT, [0] * 8, buf) == ERR_UNKNOWN
    assert wire.decode(99, bytes(8), 8, [0] * 8) == ERR_UNKNOWN
    assert buf == bytes(8)


# -- decoding bad frames -----------------------------------------------------------------------

def encoded(msg, values):
    buf = bytearray(8)
    n = wire.encode(msg, values, buf)
    assert n > 0
    return buf, n


@pytest.mark.parametrize("msg", MESSAGES, ids=catalog.MESSAGE_NAMES)
def test_decode_refuses_a_wrong_length(msg):
    buf, n = encoded(msg, [s[3] for s in signals(msg)])
    out = [0] * 8
    variable = msg in (wire.M_MSG_TX, wire.M_MSG_RX, wire.M_MSG_DELIVER)  # any length 1..8: only 0 and 9 are wrong
    # TRACK_DELIVER: 7..8 (TRACK's 5 bytes, the mask, one or two who bytes); TRACK's own 5 is wrong
    joint = (0, 5, 6, 9) if msg == wire.M_TRACK_DELIVER else None
    for bad in joint or ((0, 9) if variable else (0, n - 1, n + 1, 9)):
        if bad != n:
            assert wire.decode(msg, bytes(buf) + b"\0", bad, out) == ERR_LENGTH


def test_a_radio_message_frame_decodes_at_its_own_length():
    data = bytes([9, 8, 7, 6, 5, 4, 3, 2])
    for msg in (wire.M_MSG_TX, wire.M_MSG_RX, wire.M_MSG_DELIVER):  # (hal.link wants 2..8 of MSG_DELIVER)
        for n in range(1, 9):
            out = [-1] * 8
            assert wire.decode(msg, data, n, out) == n
            assert out[:n] == list(data[:n]) and out[n:] == [-1] * (8 - n)
    out = [0] * 8
    assert wire.decode(wire.M_MSG_FROM, bytes([126, 0x2C, 0x01]), 3, out) == 2 and out[:2] == [126, 300]
    assert wire.decode(wire.M_MSG_FROM, bytes([127, 0, 0]), 3, out) == ERR_RANGE  # no radio id 127
    assert wire.classify(wire.can_id(wire.MSG_TX, 0), data, 8) == ERR_UNKNOWN  # a node's message, node 0


def test_track_deliver_is_track_then_a_short_deliver(db):
    # TRACK's 5 bytes as TRACK encodes them, then MSG_DELIVER's mask and one or two who bytes.
    track, n = encoded(M_TRACK, [200, 3, 1024])
    out = [-1] * 8
    for tail in (bytes([0b10, 0x85]), bytes([0b101, 4, 0x81])):
        data = bytes(track[:n]) + tail
        assert wire.decode(wire.M_TRACK_DELIVER, data, len(data), out) == len(data) - 2
        assert out[:len(data) - 2] == [200, 3, 1024, *tail]
        m = db.get_message_by_name("TRACK_DELIVER")
        got = m.decode(data, decode_choices=False, allow_truncated=True)
        assert [got[k] for k in ("seq", "cluster_size", "coverage", "mask", "who0")] == [200, 3, 1024, *tail[:2]]
        assert wire.length_fits(wire.M_TRACK_DELIVER, len(data)) == 1
    assert [wire.length_fits(wire.M_TRACK_DELIVER, k) for k in (5, 6, 9)] == [0, 0, 0]
    assert wire.min_length(wire.M_TRACK_DELIVER) == 7 and wire.min_length(M_TRACK) == 5
    # the mask's offset (hal.link reads it there) is the layout's, right after TRACK's bytes
    assert wire.TRACK_DELIVER_MASK == signals(wire.M_TRACK_DELIVER)[3][0] == wire.dlc_of(M_TRACK)
    assert wire.TRACK_DELIVER_MIN == wire.TRACK_DELIVER_MASK + 2 and wire.TRACK_WHO == 8 - wire.TRACK_DELIVER_MASK - 1
    assert wire.min_length(wire.M_MSG_TX) == 1 and wire.min_length(-1) == ERR_UNKNOWN
    assert wire.decode(wire.M_TRACK_DELIVER, bytes([1, 0, 0, 0, 0, 1, 3]), 7, out) == ERR_RANGE  # no cluster of 0


@pytest.mark.parametrize("msg,index,raw", [
    (M_FLOOR, 1, 1024), (M_FLOOR, 3, 0xFFFF), (M_FLOOR, 4, 4),
    (M_POSE, 3, 6283), (M_TRACK, 1, 0), (M_TRACK, 2, 1025), (M_DRIVE, 2, 8),
    (M_HEARTBEAT, 0, 5), (M_NMT, 1, 128),
    (M_XFER_BEGIN, 0, 0), (M_XFER_BEGIN, 0, 3), (M_XFER_UPLOAD, 0, 0), (M_XFER_UPLOAD, 0, 3),
    (M_XFER_ACK, 0, 3),
])
def test_decode_refuses_out_of_range_fields(msg, index, raw):
    sigs = signals(msg)
    buf, n = encoded(msg, [s[3] for s in sigs])
    off, size = sigs[index][0], sigs[index][1]
    buf[off:off + size] = raw.to_bytes(size, "little")
    assert wire.decode(msg, buf, n, [0] * 8) == ERR_RANGE


@pytest.mark.parametrize("msg,pad", [(M_XFER_UPLOAD, 2), (M_XFER_UPLOAD, 7), (M_XFER_ACK, 5), (M_XFER_ACK, 7)])
def test_decode_refuses_nonzero_padding(msg, pad):
    buf, n = encoded(msg, [s[3] for s in signals(msg)])
    assert wire.decode(msg, buf, n, [0] * 8) >= 0
    buf[pad] = 1
    assert wire.decode(msg, buf, n, [0] * 8) == ERR_RANGE


def test_decode_refuses_the_wrong_multiplexer():
    buf, n = encoded(M_XFER_DATA, [5, 1, 2, 3, 4, 5, 6])
    out = [0] * 8
    assert wire.decode(M_XFER_DATA, buf, n, out) == 7 and out[:7] == [5, 1, 2, 3, 4, 5, 6]
    for other in (M_XFER_BEGIN, M_XFER_UPLOAD, M_XFER_ACK):
        assert wire.decode(other, buf, n, out) == ERR_MUX
    assert wire.classify(wire.can_id(wire.XFER_RX, 4), buf, n) == M_XFER_DATA


# -- classify ----------------------------------------------------------------------------------

@pytest.mark.parametrize("msg", MESSAGES, ids=catalog.MESSAGE_NAMES)
def test_classify_names_every_valid_frame(msg):
    for values in value_sets(msg, n=20):
        buf, n = encoded(msg, values)
        for node in (1, 37, wire.NODE_MAX):
            for _name, fid in frame_ids(msg, node):
                assert wire.classify(fid, buf, n) == msg, (hex(fid), values)


def test_classify_refuses_ids_outside_the_catalog():
    data = bytes([1, 1, 0, 0, 0, 0, 0, 0])
    for fc in (0x780,):
        for node in (0, 1, 127):
            assert wire.classify(fc + node, data, 8) == ERR_UNKNOWN, hex(fc + node)
    for base in (wire.FLOOR, wire.POSE, wire.TRACK, wire.NEIGHBORS, wire.DRIVE, wire.HEARTBEAT, wire.XFER_TX,
                 wire.XFER_RX, wire.MSG_TX, wire.MSG_FROM, wire.MSG_RX, wire.MSG_DELIVER, wire.TRACK_DELIVER):
        assert wire.classify(base, data, 8) == ERR_UNKNOWN, f"node 0 at {base:#x}"
    assert wire.classify(wire.can_id(wire.SYNC, 5), data, 4) == wire.M_SYNC  # robot 5's own (lcn bridge)
    assert wire.classify(wire.can_id(wire.NMT, 1), data, 2) == ERR_UNKNOWN
    for cmd in (0, 5, 9, 255):
        bad = bytes([cmd]) + data[1:]
        assert wire.classify(wire.can_id(wire.XFER_TX, 3), bad, 8) == ERR_UNKNOWN
        assert wire.classify(wire.can_id(wire.XFER_RX, 3), bad, 8) == ERR_UNKNOWN
    assert wire.classify(wire.can_id(wire.XFER_RX, 3), b"", 0) == ERR_LENGTH
    for fid in (-1, 0x800, 0x1FFFFFFF):
        assert wire.classify(fid, data, 8) == ERR_UNKNOWN


def test_neighbor_sets_travel_in_pairs():
    dists = [120, 250, 251, 400, 990]
    frames = []
    for f in range(wire.neighbor_frames(len(dists))):
        pair = (dists[2 * f:2 * f + 2] + [0, 0])[:2]
        buf, n = encoded(M_NEIGHBORS, [9, len(dists), 2 * f] + pair)
        frames.append(bytes(buf[:n]))
    assert len(frames) == 3
    got = [0] * 6
    out = [0] * 8
    for data in frames:
        assert wire.classify(wire.can_id(wire.NEIGHBORS, 2), data, len(data)) == M_NEIGHBORS
        assert wire.decode(M_NEIGHBORS, data, len(data), out) == 5
        got[out[2]:out[2] + 2] = out[3:5]
    assert got[:5] == dists and got[5] == 0
    buf, n = encoded(M_NEIGHBORS, [0, 0, 0, 0, 0])  # an empty set is still one frame
    assert wire.neighbor_frames(0) == 1 and bytes(buf[:n]) == bytes(7)


# -- DBC users: masked and expanded ------------------------------------------------------------

def test_masked_dbc_decodes_any_nodes_frame():
    values = [17, 1023, 0, 512, 3]
    buf, n = encoded(M_FLOOR, values)
    fid = wire.can_id(wire.FLOOR, 37)
    masked = cantools.database.load_file(str(OUTPUT), frame_id_mask=FRAME_ID_MASK)
    assert masked.get_message_by_frame_id(fid).name == "FLOOR"
    want = {dbc_signal_name(M_FLOOR, i): v for i, v in enumerate(values)}
    assert masked.get_message_by_frame_id(fid).decode(bytes(buf[:n])) == want
    assert masked.decode_message(fid & FRAME_ID_MASK, bytes(buf[:n])) == want
    xfer = wire.can_id(wire.XFER_TX, 37)
    ack, n_ack = encoded(M_XFER_ACK, [2, 0, 1234])
    msg = masked.get_message_by_frame_id(xfer)
    assert msg.name == "XFER_TX"
    assert msg.decode(bytes(ack[:n_ack]), decode_choices=False) == to_dbc_dict(M_XFER_ACK, [2, 0, 1234])
    plain = cantools.database.load_file(str(OUTPUT))
    with pytest.raises(KeyError):
        plain.get_message_by_frame_id(fid)
    # candump users: cantools' own command line, with the mask.
    line = f"  vcan0  {fid:03X}   [{n}]  " + " ".join(f"{b:02X}" for b in buf[:n]) + "\n"
    out = subprocess.run([sys.executable, "-m", "cantools", "decode", "-s", "-m", hex(FRAME_ID_MASK), str(OUTPUT)],
                         input=line, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert ":: FLOOR(seq: 17, floor_a: 1023 adc, floor_b: 0 adc, floor_c: 512 adc, obstacle: 3 bits)" in out.stdout
    # a short frame (TRACK_DELIVER of one message, 7 of its 8 bytes) with --no-strict, as the README says
    track, n = encoded(M_TRACK, [9, 2, 512])
    data = bytes(track[:n]) + bytes([0b1, 3])
    line = f"  vcan0  {wire.can_id(wire.TRACK_DELIVER, 4):03X}   [7]  " + " ".join(f"{b:02X}" for b in data) + "\n"
    out = subprocess.run([sys.executable, "-m", "cantools", "decode", "--no-strict", "-s", "-m", hex(FRAME_ID_MASK),
                          str(OUTPUT)], input=line, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert ":: TRACK_DELIVER(seq: 9, cluster_size: 2 robots, coverage: 512 1/1024, mask: 1 bits, who0: 3)" in out.stdout


def test_expanded_dbc_decodes_node_3_without_a_mask(tmp_path):
    path = tmp_path / "lcn_5.dbc"
    assert gen_dbc.main(["--nodes", "5", "--out", str(path)]) == 0
    db5 = cantools.database.load_file(str(path))
    names = {m.name for m in db5.messages}
    assert len(db5.messages) == 2 + 14 * 5 and {"NMT", "SYNC", "SYNC_3", "FLOOR_1", "FLOOR_5", "XFER_RX_5"} <= names
    assert db5.get_message_by_name("SYNC_3").frame_id == 0x083  # robot 3's body's own SYNC
    assert db5.get_message_by_name("FLOOR_3").frame_id == 0x183
    values = [200, 1, 2, 1023, 1]
    buf, n = encoded(M_FLOOR, values)
    got = db5.decode_message(0x183, bytes(buf[:n]))
    assert got == {dbc_signal_name(M_FLOOR, i): v for i, v in enumerate(values)}
    buf, n = encoded(M_XFER_DATA, [1, 2, 3, 4, 5, 6, 7])
    assert db5.decode_message(0x583, bytes(buf[:n]), decode_choices=False) == to_dbc_dict(
        M_XFER_DATA, [1, 2, 3, 4, 5, 6, 7])
    with pytest.raises(KeyError):
        db5.get_message_by_frame_id(0x186)  # node 6 is not in a 5-node file
    assert gen_dbc.main(["--check", "--nodes", "5", "--out", str(path)]) == 0
    assert gen_dbc.main(["--check", "--nodes", "6", "--out", str(path)]) == 1
