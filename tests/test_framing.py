"""hal/framing.py and hal/crc.crc16_ccitt: COBS and CRC-16 against the PyPI `cobs` and `crc`
packages, the frame codec over every catalog message, and the streaming decoder under any
chunking, garbage, flipped bytes and refused frames."""

from __future__ import annotations

import random

import crc as crc_pkg
import pytest
from cobs import cobs as cobs_pkg

from hal import catalog, framing, wire
from hal.crc import crc16_ccitt

CRC16 = crc_pkg.Calculator(crc_pkg.Crc16.IBM_3740)  # CRC-16/CCITT-FALSE


def our_cobs(data: bytes) -> bytes:
    out = bytearray(len(data) + len(data) // 254 + 2)
    n = framing.cobs_encode(data, len(data), out)
    return bytes(out[:n])


def our_uncobs(data: bytes) -> bytes | int:
    out = bytearray(len(data) + 1)
    n = framing.cobs_decode(data, len(data), out)
    return n if n < 0 else bytes(out[:n])


EDGES = [
    b"", b"\x00", b"\x00\x00", b"\x00" * 300, b"\x01", b"\x11\x00", b"\x00\x11",
    bytes(range(1, 255)),                 # exactly 254 non-zero bytes: one full block
    bytes(range(1, 255)) + b"\x00",       # ... then a zero
    bytes(range(1, 256)),                 # 255 non-zero bytes: a block boundary inside
    bytes([7] * 253), bytes([7] * 254), bytes([7] * 255), bytes([7] * 508), bytes([7] * 509),
    b"\x00" + bytes([9] * 254) + b"\x00",
]


@pytest.mark.parametrize("data", EDGES, ids=lambda d: f"{len(d)}B")
def test_cobs_edges_match_the_pypi_package(data):
    assert our_cobs(data) == cobs_pkg.encode(data)
    assert our_uncobs(cobs_pkg.encode(data)) == data
    assert 0 not in our_cobs(data)


def test_cobs_random_payloads_match_the_pypi_package():
    rng = random.Random(11)
    for _ in range(2000):
        n = rng.choice([rng.randint(0, 16), rng.randint(0, 700)])
        zeros = rng.random()
        data = bytes(0 if rng.random() < zeros * 0.5 else rng.randint(1, 255) for _ in range(n))
        enc = cobs_pkg.encode(data)
        assert our_cobs(data) == enc
        assert our_uncobs(enc) == data


def test_cobs_decode_refuses_what_the_pypi_package_refuses():
    for bad in (b"\x00", b"\x05\x01\x02", b"\x03\x01\x00", b"\x02"):
        with pytest.raises(cobs_pkg.DecodeError):
            cobs_pkg.decode(bad)
        assert our_uncobs(bad) == framing.ERR_COBS


def test_crc16_matches_the_pypi_package():
    assert crc16_ccitt(b"123456789", 0, 9) == 0x29B1 == CRC16.checksum(b"123456789")
    assert crc16_ccitt(b"", 0, 0) == CRC16.checksum(b"") == 0xFFFF
    rng = random.Random(3)
    for _ in range(1000):
        data = bytes(rng.randint(0, 255) for _ in range(rng.randint(0, 40)))
        assert crc16_ccitt(data, 0, len(data)) == CRC16.checksum(data)
        cut = rng.randint(0, len(data))  # chaining: the register continues
        assert crc16_ccitt(data, cut, len(data) - cut, crc16_ccitt(data, 0, cut)) == CRC16.checksum(data)


def reference_frame(can_id: int, payload: bytes) -> bytes:
    """The documented layout, built with the PyPI packages only."""
    raw = bytes([can_id >> 8, can_id & 0xFF]) + payload
    raw += CRC16.checksum(raw).to_bytes(2, "big")
    return cobs_pkg.encode(raw) + b"\x00"


def catalog_frames(rng: random.Random, count: int) -> list[tuple[int, bytes]]:
    """(can_id, payload) of random valid messages from every part of the catalog."""
    out = []
    buf = bytearray(8)
    for _ in range(count):
        msg = rng.randrange(wire.MESSAGE_COUNT)
        sigs = catalog.LAYOUT[msg][5]
        values = [rng.randint(s[3], s[4]) for s in sigs]
        n = wire.encode(msg, values, buf)
        assert n >= 0
        node = 0 if msg in (wire.M_NMT, wire.M_SYNC) else rng.randint(1, wire.NODE_MAX)
        base = wire.base_of(msg)
        if catalog.LAYOUT[msg][2] >= 0 and rng.random() < 0.5:
            base = wire.XFER_TX
        out.append((wire.can_id(base, node), bytes(buf[:n])))
    return out


def encode(can_id: int, payload: bytes) -> bytes:
    out = bytearray(framing.MAX_WIRE)
    n = framing.encode_frame(can_id, payload, len(payload), out)
    assert n > 0
    return bytes(out[:n])


class Sink:
    def __init__(self) -> None:
        self.got: list[tuple[int, bytes]] = []

    def __call__(self, can_id: int, data, n: int) -> None:
        self.got.append((can_id, bytes(data[:n])))


def test_frames_of_every_message_are_the_documented_bytes_and_decode_back():
    rng = random.Random(5)
    frames = catalog_frames(rng, 600)
    dec = framing.FrameDecoder()
    sink = Sink()
    for can_id, payload in frames:
        wire_bytes = encode(can_id, payload)
        assert wire_bytes == reference_frame(can_id, payload)
        assert len(wire_bytes) <= framing.MAX_WIRE and wire_bytes.count(0) == 1
        dec.feed(wire_bytes, len(wire_bytes), sink)
    assert sink.got == frames
    assert dec.frames == len(frames) and dec.refused() == 0


def test_any_chunking_gives_the_same_frames():
    rng = random.Random(8)
    frames = catalog_frames(rng, 300)
    stream = b"".join(encode(i, p) for i, p in frames)
    for trial in range(20):
        dec = framing.FrameDecoder()
        sink = Sink()
        pos = 0
        while pos < len(stream):
            size = rng.choice([1, 1, 2, 3, 7, 13, 14, 15, 64, 1000])
            chunk = stream[pos:pos + size]
            dec.feed(chunk, len(chunk), sink)
            pos += size
        assert sink.got == frames, trial


def test_push_reports_each_frame_and_each_refusal_where_it_ends():
    dec = framing.FrameDecoder()
    good = encode(0x385, bytes([1, 0, 2, 0, 3, 4, 5, 0]))
    results = [dec.push(b) for b in good]
    assert results[-1] == 1 and set(results[:-1]) == {0}
    assert (dec.can_id, bytes(dec.data[:dec.length]), dec.message) == (0x385, bytes([1, 0, 2, 0, 3, 4, 5, 0]), wire.M_DRIVE)
    bad = bytearray(good)
    bad[3] ^= 0x40
    assert [dec.push(b) for b in bad][-1] == framing.ERR_CRC


def mk(can_id: int, payload: bytes, crc_ok: bool = True) -> bytes:
    raw = bytes([can_id >> 8, can_id & 0xFF]) + payload
    crc = CRC16.checksum(raw) ^ (0 if crc_ok else 0x0100)
    return cobs_pkg.encode(raw + crc.to_bytes(2, "big")) + b"\x00"


REFUSED = [
    ("bad CRC", mk(0x180 + 3, bytes(8), crc_ok=False), framing.ERR_CRC),
    ("FLOOR with 7 bytes", mk(0x180 + 3, bytes(7)), wire.ERR_LENGTH),
    ("DRIVE with 9 bytes", mk(0x380 + 3, bytes(9)), framing.ERR_OVERFLOW),
    ("only 3 raw bytes", cobs_pkg.encode(b"\x01\x83\x00") + b"\x00", wire.ERR_LENGTH),
    ("unknown function code 0x780", mk(0x780 + 3, bytes(8)), wire.ERR_UNKNOWN),
    ("radio message of no bytes", mk(0x400 + 3, b""), wire.ERR_LENGTH),
    ("MSG_FROM with 8 bytes", mk(0x480 + 3, bytes(8)), wire.ERR_LENGTH),
    ("per-node message from node 0", mk(0x180, bytes(8)), wire.ERR_UNKNOWN),
    ("id past 11 bits", mk(0x983, bytes(8)), wire.ERR_UNKNOWN),
    ("XFER with cmd 9", mk(0x603, bytes([9]) + bytes(7)), wire.ERR_UNKNOWN),
    ("truncated COBS block", bytes([9, 1, 2, 3, 0]), framing.ERR_COBS),
    ("300 bytes of garbage", bytes(random.Random(2).randint(1, 255) for _ in range(300)) + b"\x00",
     framing.ERR_OVERFLOW),
]


@pytest.mark.parametrize("why, frame, code", REFUSED, ids=[r[0] for r in REFUSED])
def test_refused_frames_are_counted_and_the_next_frame_still_decodes(why, frame, code):
    dec = framing.FrameDecoder()
    sink = Sink()
    after = encode(0x205, bytes([1, 2, 3, 4, 5, 6, 7]))
    stream = frame + after
    dec.feed(stream, len(stream), sink)
    assert dec.errors[-code] == 1 and dec.refused() == 1, why
    assert sink.got == [(0x205, bytes([1, 2, 3, 4, 5, 6, 7]))]
    assert framing.ERROR_NAMES[-code]


def test_resynchronises_after_garbage_and_mid_frame_joins():
    rng = random.Random(4)
    frames = catalog_frames(rng, 200)
    enc = [encode(i, p) for i, p in frames]
    # Start in the middle of a frame, and put garbage (no zeros) between some frames.
    stream = bytearray(enc[0][3:])
    kept = []
    for k, e in enumerate(enc[1:], 1):
        if k % 10 == 0:
            stream += bytes(rng.randint(1, 255) for _ in range(rng.randint(1, 40))) + b"\x00"
        if k % 7 == 0:
            stream += b"\x00\x00"  # empty frames are skipped, not errors
        stream += e
        kept.append(frames[k])
    dec = framing.FrameDecoder()
    sink = Sink()
    dec.feed(stream, len(stream), sink)
    # Every frame after the first (cut) one arrives; garbage either fails a check or is
    # (with odds 2^-16 per chunk) a valid-looking frame: never one of ours lost.
    assert [g for g in sink.got if g in kept] == kept
    assert dec.refused() >= 1 + 19 - (len(sink.got) - len(kept))


def test_one_percent_flipped_bytes_never_deliver_a_corrupt_frame():
    rng = random.Random(9)
    frames = catalog_frames(rng, 3000)
    stream = bytearray(b"".join(encode(i, p) for i, p in frames))
    flips = 0
    for i in range(len(stream)):
        if rng.random() < 0.01:
            stream[i] ^= 1 << rng.randrange(8)
            flips += 1
    dec = framing.FrameDecoder()
    sink = Sink()
    dec.feed(stream, len(stream), sink)
    sent = set(frames)
    wrong = [g for g in sink.got if g not in sent]
    assert not wrong  # a 16-bit CRC over <= 12 bytes catches every 1-2 bit error
    assert len(sink.got) >= len(frames) - 2 * flips  # one flip costs at most the frames it touches
    assert dec.refused() > 0 and len(sink.got) < len(frames)


def test_the_decoder_holds_one_frame_at_most():
    dec = framing.FrameDecoder()
    raw_len = len(dec._raw)
    junk = bytes([0xFF] * 5000)
    dec.feed(junk, len(junk), Sink())
    assert len(dec._raw) == raw_len == framing.MAX_RAW
    assert dec.skipped > 4000
    assert dec.push(0) == framing.ERR_OVERFLOW


def test_encode_frame_refuses_what_cannot_be_a_frame():
    out = bytearray(framing.MAX_WIRE)
    assert framing.encode_frame(0x800, b"", 0, out) == wire.ERR_UNKNOWN
    assert framing.encode_frame(-1, b"", 0, out) == wire.ERR_UNKNOWN
    assert framing.encode_frame(0x181, bytes(9), 9, out) == wire.ERR_LENGTH
    assert out == bytearray(framing.MAX_WIRE)  # untouched
